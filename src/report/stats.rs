//! The statistics of `crossnorm report`, after rliable (Agarwal et al. 2021, "Deep RL
//! at the edge of the statistical precipice"): interquartile mean, stratified
//! bootstrap percentile intervals and the probability of improvement.
//!
//! The bootstrap's random stream is SplitMix64 with multiply-shift index draws, simple
//! enough that the golden script (tests/data/golden/report_golden.py) replays it draw
//! for draw: the golden intervals are the same resamples, not a Monte-Carlo estimate
//! of them.

/// SplitMix64 (Steele, Lea, Flood 2014): state += 0x9E37_79B9_7F4A_7C15, then the
/// finalizer z ← (z ⊕ z≫30)·0xBF58_476D_1CE4_E5B9, z ← (z ⊕ z≫27)·0x94D0_49BB_1331_11EB,
/// z ⊕ z≫31.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// An index in 0..n: ⌊x·n / 2⁶⁴⌋ for the next word x (Lemire's multiply-shift
    /// without rejection; the bias is below n / 2⁶⁴, far under any Monte-Carlo error).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
}

/// The seed of one bootstrap: the root seed XOR the 64-bit FNV-1a hash of `label`, so
/// each interval has its own stream whatever the order of the inputs.
pub fn stream_seed(root: u64, label: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in label.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    root ^ h
}

/// Arithmetic mean (NaN for no values).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Interquartile mean: the mean of the values left after cutting ⌊n/4⌋ of the smallest
/// and ⌊n/4⌋ of the largest, as `scipy.stats.trim_mean(x, 0.25)` (which rliable's IQM
/// is). For n < 4 nothing is cut.
pub fn iqm(x: &[f64]) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    mean(&v[cut..v.len() - cut])
}

/// The q-th percentile (q in [0, 100]) of `sorted` by linear interpolation between
/// closest ranks, as NumPy's default: h = (n − 1)·q/100, a[⌊h⌋] + (h − ⌊h⌋)(a[⌊h⌋+1] − a[⌊h⌋]).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q / 100.0;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The stratified bootstrap distribution of `stat`: `reps` times, every stratum (an env's
/// runs) is resampled with replacement to its own size, independently, and `stat` is
/// applied to the resampled strata. Draw order: resample by resample, stratum by stratum
/// in the given order, index by index.
pub fn stratified_bootstrap(
    strata: &[&[f64]],
    reps: usize,
    rng: &mut SplitMix64,
    stat: impl Fn(&[Vec<f64>]) -> f64,
) -> Vec<f64> {
    let mut sample: Vec<Vec<f64>> = strata.iter().map(|s| vec![0.0; s.len()]).collect();
    (0..reps)
        .map(|_| {
            for (dst, src) in sample.iter_mut().zip(strata) {
                for d in dst.iter_mut() {
                    *d = src[rng.below(src.len())];
                }
            }
            stat(&sample)
        })
        .collect()
}

/// The central `level` percentile interval of a bootstrap distribution (rliable's
/// default method): the (1 − level)/2 and (1 + level)/2 quantiles.
pub fn percentile_interval(mut dist: Vec<f64>, level: f64) -> (f64, f64) {
    dist.sort_by(f64::total_cmp);
    let tail = 50.0 * (1.0 - level);
    (percentile(&dist, tail), percentile(&dist, 100.0 - tail))
}

/// P(X > Y) on one task: the Mann–Whitney U statistic over n·m,
/// (1/nm) Σᵢ Σⱼ [xᵢ > yⱼ] + ½ [xᵢ = yⱼ].
pub fn prob_greater(x: &[f64], y: &[f64]) -> f64 {
    let mut u = 0.0;
    for &a in x {
        for &b in y {
            u += if a > b {
                1.0
            } else if a == b {
                0.5
            } else {
                0.0
            };
        }
    }
    u / (x.len() * y.len()) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iqm_cuts_a_quarter_at_each_end() {
        // n = 8: cut 2 and 2, mean of the middle four (3, 5, 6, 7).
        assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 100.0]), 5.25);
        // n = 3: nothing cut.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), 3.0);
        // n = 5: cut 1 and 1.
        assert_eq!(iqm(&[-50.0, 1.0, 2.0, 3.0, 50.0]), 2.0);
    }

    #[test]
    fn percentile_interpolates_like_numpy() {
        let a = [1.0, 2.0, 4.0, 8.0];
        assert_eq!(percentile(&a, 0.0), 1.0);
        assert_eq!(percentile(&a, 100.0), 8.0);
        assert_eq!(percentile(&a, 50.0), 3.0);
        // h = 3·0.9 = 2.7: 4 + 0.7·4.
        assert!((percentile(&a, 90.0) - 6.8).abs() < 1e-12);
    }

    #[test]
    fn splitmix_matches_the_reference_stream() {
        // First outputs of SplitMix64 seeded 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn probability_of_improvement_counts_ties_as_half() {
        assert_eq!(prob_greater(&[2.0, 3.0], &[1.0, 2.0]), 0.875);
        assert_eq!(prob_greater(&[1.0], &[1.0]), 0.5);
    }

    #[test]
    fn a_constant_sample_has_a_zero_width_interval() {
        let x = [4.0; 6];
        let dist = stratified_bootstrap(&[&x], 500, &mut SplitMix64::new(3), |s| iqm(&s[0]));
        assert_eq!(percentile_interval(dist, 0.95), (4.0, 4.0));
    }
}
