//! Sampled TD over an (α, β) grid as a typed request (`crossnorm sampled`): S seeds
//! per pixel of minibatch TD(0) with estimated recentering ([`crate::linear::sampled`]),
//! the divergence fraction with its Wilson interval, the quartiles of ln V̄ at T, and
//! the expected update's verdict at the same parameters beside them.
use std::path::Path;

use anyhow::{bail, Result};
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::linear::sampled::{stream_seed, wilson, Recenter, SampledSettings, Sampler};
use crate::linear::{Prepared, Problem, Scale, SolveSettings, Variant, Verdict};

/// Everything a sampled grid is run with, apart from the problem.
#[derive(Clone, Debug)]
pub struct SampledGridSettings {
    pub alpha: Vec<f64>,
    pub beta: Vec<f64>,
    pub run: SampledSettings,
    pub seeds: u64,
    pub seed: u64,
}

/// The largest number of seeds per pixel.
pub const MAX_SEEDS: u64 = 100_000;

/// The defaults of `crossnorm sampled` and the Python `sampled()`.
pub const DEFAULT_AXIS: &str = "-1:2:31";
pub const DEFAULT_ITERS: u64 = 20_000;
pub const DEFAULT_ETA: f64 = 1e-3;
pub const DEFAULT_BATCH: u64 = 256;
pub const DEFAULT_SEEDS: u64 = 16;
pub const DEFAULT_RECENTER: &str = "batch";
pub const DEFAULT_MOMENTUM: f64 = 0.01;
pub const DEFAULT_THRESHOLD: f64 = 10.0;

impl SampledGridSettings {
    pub fn validate(&self) -> Result<()> {
        crate::run::phase::check_axis("alpha", &self.alpha)?;
        crate::run::phase::check_axis("beta", &self.beta)?;
        crate::limits::product_at_most(
            "--alpha/--beta",
            "the grid (α × β)",
            &[self.alpha.len(), self.beta.len()],
            crate::limits::MAX_GRID_PIXELS,
        )?;
        let r = &self.run;
        if !(r.eta.is_finite() && r.eta > 0.0) {
            bail!(
                "--eta: value {} is invalid, expected a finite step size > 0",
                r.eta
            );
        }
        if r.iters == 0 {
            bail!("--iters: value 0 is invalid, expected a positive number of updates");
        }
        if r.batch == 0 {
            bail!("--batch: value 0 is invalid, expected B ≥ 1 rows");
        }
        crate::limits::at_most("--batch", r.batch, crate::linear::sampled::MAX_BATCH)?;
        if self.seeds == 0 {
            bail!("--seeds: value 0 is invalid, expected S ≥ 1 seeds per pixel");
        }
        crate::limits::at_most("--seeds", self.seeds, MAX_SEEDS)?;
        if !(r.threshold.is_finite() && r.threshold > 0.0) {
            bail!(
                "--threshold: value {} is invalid, expected a finite growth of ln V̄ > 0",
                r.threshold
            );
        }
        if r.scale == Scale::JointStd && !(r.norm_eps.is_finite() && r.norm_eps > 0.0) {
            bail!(
                "--norm-eps: value {} is invalid with --scale joint-std, expected a finite eps > 0",
                r.norm_eps
            );
        }
        if !(r.renorm.r_max >= 1.0) {
            bail!(
                "--r-max: value {} is invalid, expected r_max ≥ 1 (inf: no clipping)",
                r.renorm.r_max
            );
        }
        if !(r.renorm.d_max >= 0.0) {
            bail!(
                "--d-max: value {} is invalid, expected d_max ≥ 0 (inf: no clipping)",
                r.renorm.d_max
            );
        }
        Ok(())
    }
}

/// Per pixel (row-major, β rows): what `crossnorm sampled` writes.
pub struct SampledOutput {
    pub alpha: Vec<f64>,
    pub beta: Vec<f64>,
    pub divergence: Vec<f64>,
    pub divergence_lo: Vec<f64>,
    pub divergence_hi: Vec<f64>,
    pub ln_v_q25: Vec<f64>,
    pub ln_v_median: Vec<f64>,
    pub ln_v_q75: Vec<f64>,
    /// The expected update's verdict code (0 converges, 1 diverges, 2 marginal): its
    /// asymptotic rate's sign.
    pub expected_verdict: Vec<f64>,
    /// The expected update's ln V̄ after the same T updates.
    pub expected_ln_v: Vec<f64>,
    /// Whether the expected update diverges by the sampled runs' rule (ln V̄_T above
    /// ln V̄(θ₀) + threshold): the like-for-like comparison at finite T.
    pub expected_exceeds: Vec<bool>,
    pub summary: Value,
}

/// The q-quantile (linear interpolation) of sorted `v`.
fn quantile(v: &[f64], q: f64) -> f64 {
    let x = q * (v.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < v.len() {
        if f == 0.0 {
            v[i]
        } else {
            v[i] + f * (v[i + 1] - v[i])
        }
    } else {
        v[i]
    }
}

/// Run every (pixel, seed) of `settings` on `problem`; `progress(pixels done)`.
pub fn execute(
    problem: &Problem,
    settings: &SampledGridSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<SampledOutput> {
    settings.validate()?;
    let sampler = Sampler::new(problem).map_err(anyhow::Error::msg)?;
    sampler.check(&settings.run).map_err(anyhow::Error::msg)?;
    let (na, nb) = (settings.alpha.len(), settings.beta.len());
    let done = std::sync::atomic::AtomicUsize::new(0);
    let t0 = std::time::Instant::now();
    let pixels: Vec<(u64, [f64; 3])> = (0..na * nb)
        .into_par_iter()
        .map(|idx| {
            let ab = (settings.alpha[idx % na], settings.beta[idx / na]);
            let mut lns = Vec::with_capacity(settings.seeds as usize);
            let mut diverged = 0u64;
            for s in 0..settings.seeds {
                let r = sampler.run(
                    ab,
                    &settings.run,
                    stream_seed(settings.seed, idx as u64, s),
                    None,
                );
                diverged += u64::from(r.diverged);
                lns.push(r.ln_vbar);
            }
            lns.sort_by(f64::total_cmp);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if d.is_multiple_of(16) || d == na * nb {
                progress(d);
            }
            (
                diverged,
                [
                    quantile(&lns, 0.25),
                    quantile(&lns, 0.5),
                    quantile(&lns, 0.75),
                ],
            )
        })
        .collect();
    let seconds = t0.elapsed().as_secs_f64();
    // The expected verdict at the same (α, β), η and T.
    let solve = SolveSettings {
        eta: settings.run.eta,
        iters: settings.run.iters,
        ..SolveSettings::default()
    };
    let pts: Vec<(f64, f64)> = (0..na * nb)
        .map(|idx| (settings.alpha[idx % na], settings.beta[idx / na]))
        .collect();
    // joint-std: the expected update of the problem scaled by the exact joint std.
    let variant = Variant {
        scale: settings.run.scale,
        norm_eps: settings.run.norm_eps,
        ..Variant::default()
    };
    let expected_problem = variant.apply(problem)?;
    let expected = Prepared::new(&expected_problem).solve_many(&pts, &solve);
    let n = settings.seeds;
    let frac: Vec<f64> = pixels.iter().map(|p| p.0 as f64 / n as f64).collect();
    let ci: Vec<(f64, f64)> = pixels.iter().map(|p| wilson(p.0, n)).collect();
    let expected_code: Vec<f64> = expected
        .iter()
        .map(|p| crate::run::phase::verdict_code(p.verdict))
        .collect();
    let expected_exceeds: Vec<bool> = expected
        .iter()
        .zip(&pts)
        .map(|(e, &(a, b))| {
            !(e.ln_vbar <= sampler.ln_v0(a, b, &settings.run) + settings.run.threshold)
        })
        .collect();
    let (mut agree, mut sampled_only, mut expected_only) = (0, 0, 0);
    for (f, x) in frac.iter().zip(&expected_exceeds) {
        match (*f > 0.5, *x) {
            (true, false) => sampled_only += 1,
            (false, true) => expected_only += 1,
            _ => agree += 1,
        }
    }
    let r = &settings.run;
    let (rec, momentum) = match r.recenter {
        Recenter::Running { momentum } => (r.recenter.name(), Some(momentum)),
        _ => (r.recenter.name(), None),
    };
    let mut summary = json!({
        "problem": problem.name,
        "features": problem.k(),
        "rows": problem.rows.as_ref().map(|r| r.phi.nrows()),
        "alpha": settings.alpha,
        "beta": settings.beta,
        "iters": r.iters,
        "eta": r.eta,
        "gamma": problem.gamma,
        "batch": r.batch,
        "recenter": rec,
        "seeds": n,
        "seed": settings.seed,
        "threshold": r.threshold,
        "divergence_rule": "θ not finite, or ln V̄_T > ln V̄(θ₀) + threshold (V̄ with the exact m)",
        "sampled_diverging_pixels": frac.iter().filter(|f| **f > 0.5).count(),
        "expected_diverging_pixels": expected.iter().filter(|p| p.verdict == Verdict::Diverges).count(),
        "expected_exceeding_pixels": expected_exceeds.iter().filter(|x| **x).count(),
        "agree": agree,
        "sampled_diverges_expected_not": sampled_only,
        "expected_diverges_sampled_not": expected_only,
        "seconds": seconds,
        "threads": rayon::current_num_threads(),
        "crossnorm_version": env!("CARGO_PKG_VERSION"),
    });
    if let Some(m) = momentum {
        summary["momentum"] = json!(m);
    }
    summary["scale"] = json!(r.scale.name());
    if r.scale == Scale::JointStd {
        summary["norm_eps"] = json!(r.norm_eps);
        if momentum.is_some() {
            // inf (no clipping) as the string "inf": JSON has no infinity.
            let num = |v: f64| {
                if v.is_finite() {
                    json!(v)
                } else {
                    json!("inf")
                }
            };
            summary["r_max"] = num(r.renorm.r_max);
            summary["d_max"] = num(r.renorm.d_max);
        }
    }
    Ok(SampledOutput {
        alpha: settings.alpha.clone(),
        beta: settings.beta.clone(),
        divergence: frac,
        divergence_lo: ci.iter().map(|c| c.0).collect(),
        divergence_hi: ci.iter().map(|c| c.1).collect(),
        ln_v_q25: pixels.iter().map(|p| p.1[0]).collect(),
        ln_v_median: pixels.iter().map(|p| p.1[1]).collect(),
        ln_v_q75: pixels.iter().map(|p| p.1[2]).collect(),
        expected_verdict: expected_code,
        expected_ln_v: expected.iter().map(|p| p.ln_vbar).collect(),
        expected_exceeds,
        summary,
    })
}

/// Every file a sampled run writes (a new run into a used directory removes them all).
pub const FILES: [&str; 11] = [
    "expected_ln_v.npy",
    "divergence.npy",
    "divergence_lo.npy",
    "divergence_hi.npy",
    "ln_v_q25.npy",
    "ln_v_median.npy",
    "ln_v_q75.npy",
    "expected_verdict.npy",
    "divergence.png",
    "agreement.png",
    "summary.json",
];

impl SampledOutput {
    /// The run directory, staged and published at once (summary.json last).
    pub fn write(&self, out: &Path) -> Result<()> {
        let staging = crate::io::Staging::new(out)?;
        let dir = staging.path();
        let (nb, na) = (self.beta.len(), self.alpha.len());
        for (name, v) in [
            ("divergence.npy", &self.divergence),
            ("divergence_lo.npy", &self.divergence_lo),
            ("divergence_hi.npy", &self.divergence_hi),
            ("ln_v_q25.npy", &self.ln_v_q25),
            ("ln_v_median.npy", &self.ln_v_median),
            ("ln_v_q75.npy", &self.ln_v_q75),
            ("expected_verdict.npy", &self.expected_verdict),
            ("expected_ln_v.npy", &self.expected_ln_v),
        ] {
            crate::io::write_atomic(&dir.join(name), &crate::io::npy_f64_2d(nb, na, v))?;
        }
        let s = &self.summary;
        let expected_div: Vec<bool> = self.expected_verdict.iter().map(|v| *v == 1.0).collect();
        let exceeds = &self.expected_exceeds;
        let scale = match s["scale"].as_str() {
            Some("joint-std") => " ÷ joint std",
            _ => "",
        };
        let subtitle = format!(
            "minibatch TD(0), B = {}, recenter {}{scale}, {} seeds, T = {}, η = {}; divergence: ln V̄ grows by > {} (or overflows)",
            s["batch"], s["recenter"].as_str().unwrap_or(""), s["seeds"], s["iters"], s["eta"], s["threshold"]
        );
        crate::plot::heatmap::write_value_map(
            &dir.join("divergence.png"),
            &crate::plot::heatmap::ValueMap {
                alpha: &self.alpha,
                beta: &self.beta,
                values: &self.divergence,
                range: (0.0, 1.0),
                title: &format!(
                    "{} — fraction of seeds that diverge",
                    s["problem"].as_str().unwrap_or("")
                ),
                subtitle: &subtitle,
                bar_label: "fraction diverging",
                boundary: Some((&expected_div, "expected TD(0): converge | diverge")),
                legend: &[],
            },
        )?;
        // 0: neither diverges, 1: sampled only, 2: expected only, 3: both (the expected
        // update judged by the same rule at the same T).
        let agreement: Vec<f64> = self
            .divergence
            .iter()
            .zip(exceeds)
            .map(|(f, e)| match (*f > 0.5, *e) {
                (false, false) => 0.0,
                (true, false) => 1.0,
                (false, true) => 2.0,
                (true, true) => 3.0,
            })
            .collect();
        crate::plot::heatmap::write_value_map(
            &dir.join("agreement.png"),
            &crate::plot::heatmap::ValueMap {
                alpha: &self.alpha,
                beta: &self.beta,
                values: &agreement,
                range: (0.0, 3.0),
                title: &format!(
                    "{} — sampled (majority of seeds) against expected verdict",
                    s["problem"].as_str().unwrap_or("")
                ),
                subtitle: &subtitle,
                bar_label: "agreement class",
                boundary: None,
                legend: &[
                    ("neither diverges", 0.0),
                    ("only sampled diverges", 1.0),
                    ("only the expected update diverges", 2.0),
                    ("both diverge", 3.0),
                ],
            },
        )?;
        crate::io::write_json(&dir.join("summary.json"), s)?;
        staging.publish(&FILES, "summary.json")
    }
}
