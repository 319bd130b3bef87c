//! `--search`: hunting counterexamples on purpose.
//!
//! From each of `count` family MDPs, greedy hill climbing on the MDP itself maximizes the
//! growth rate at one point (default CrossNorm, (½, ½)). A step perturbs one of
//! * a transition row P(·|s, a): entries multiplied by exp(σ z), z ~ N(0, 1), renormalized
//!   (zeros stay zero, so a family's support — sparse rows, Baird's star — is kept);
//! * a feature vector φ(s) or φ(s, a): σ z added (clamped at 0 for non-negative feature
//!   distributions);
//! * the behaviour's state distribution d, or a behaviour row μ(·|s) (state-action
//!   features): multiplied by exp(σ z), renormalized;
//!
//! with σ drawn from {0.05, 0.3, 1}, and keeps it when the rate increases. Every start
//! that ends diverging is saved as a counterexample (reloaded and re-checked like the
//! sweep's), and [`Diagnostics`] of the starts and of the found MDPs are compared, to say
//! what the found MDPs have in common.
use std::path::Path;

use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    families::{chain, mdp_seed, stationary, Family},
    sweep::{Point, SweepConfig},
};
use crate::linear::{
    growth_rate,
    load::{load_file, load_mdp},
    mdp::MdpFile,
    random::FeatureDist,
    solve::verdict_of,
    Problem, Verdict,
};

/// Descriptive statistics of one MDP, to compare found counterexamples with their starts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// ½ Σ |d(s) − d_π(s)|: how far the behaviour's state distribution is from the target's
    /// stationary distribution (0 = on-policy states).
    pub off_policy_tv: f64,
    /// n · min d(s): 1 for uniform d, → 0 when some state is almost never visited.
    pub min_state_weight_times_n: f64,
    /// Mean entropy of the transition rows over ln n: 1 uniform, 0 deterministic.
    pub transition_entropy: f64,
    /// ‖μ − μ'‖ / ‖μ‖: how far the next-feature mean is from the feature mean.
    pub mean_shift: f64,
    /// ‖μ‖² / tr C: the share of feature energy in the mean (what recentering removes).
    pub mean_energy: f64,
    /// Growth rate per update at each of the sweep's points.
    pub rates: Vec<f64>,
}

pub fn diagnostics(
    mdp: &MdpFile,
    problem: &Problem,
    points: &[Point],
    settings: &crate::linear::SolveSettings,
) -> Diagnostics {
    let n = mdp.states;
    let d = mdp
        .behaviour_distribution()
        .unwrap_or_else(|_| vec![1.0 / n as f64; n]);
    let d_pi = stationary(&chain(&mdp.transitions, &mdp.target_policy));
    let off_policy_tv = 0.5 * d.iter().zip(&d_pi).map(|(a, b)| (a - b).abs()).sum::<f64>();
    let min_w = d.iter().copied().fold(f64::INFINITY, f64::min) * n as f64;
    let ln_n = (n as f64).ln().max(1e-12);
    let rows: Vec<&Vec<f64>> = mdp.transitions.iter().flatten().collect();
    let entropy = rows
        .iter()
        .map(|r| {
            -r.iter()
                .filter(|p| **p > 0.0)
                .map(|p| p * p.ln())
                .sum::<f64>()
                / ln_n
        })
        .sum::<f64>()
        / rows.len() as f64;
    let m = &problem.moments;
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = m.mu.iter().zip(&m.mu_next).map(|(a, b)| a - b).collect();
    let trace: f64 = (0..problem.k()).map(|i| m.c[(i, i)]).sum();
    Diagnostics {
        off_policy_tv,
        min_state_weight_times_n: min_w,
        transition_entropy: entropy,
        mean_shift: norm(&diff) / norm(&m.mu).max(1e-300),
        mean_energy: norm(&m.mu).powi(2) / trace.max(1e-300),
        rates: points
            .iter()
            .map(|p| growth_rate(problem, p.alpha, p.beta, settings).0)
            .collect(),
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SearchResult {
    pub family: Family,
    pub start_index: u64,
    pub start_rate: f64,
    pub final_rate: f64,
    pub accepted_steps: usize,
    pub diverges: bool,
    /// Counterexample file (under counterexamples/) when the final MDP diverges.
    pub file: Option<String>,
    pub start: Diagnostics,
    #[serde(rename = "final")]
    pub found: Diagnostics,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SearchReport {
    pub kind: String,
    pub config: SweepConfig,
    pub point: Point,
    pub steps: usize,
    pub results: Vec<SearchResult>,
    pub seconds: f64,
}

fn renormalize(v: &mut [f64]) {
    let s: f64 = v.iter().sum();
    v.iter_mut().for_each(|x| *x /= s);
}

fn lognormal_scale(v: &mut [f64], sigma: f64, rng: &mut impl Rng) {
    for x in v.iter_mut() {
        if *x > 0.0 {
            let z: f64 = StandardNormal.sample(rng);
            *x = (*x * (sigma * z).exp()).max(1e-12);
        }
    }
    renormalize(v);
}

/// One random perturbation of `m` (see the module docs).
fn perturb(m: &mut MdpFile, dist: FeatureDist, rng: &mut impl Rng) {
    let sigma = [0.05, 0.3, 1.0][rng.random_range(0..3)];
    let (n, na) = (m.states, m.actions);
    let kinds = if m.state_action_features.is_some() {
        4
    } else {
        3
    };
    match rng.random_range(0..kinds) {
        0 => {
            let (s, a) = (rng.random_range(0..n), rng.random_range(0..na));
            lognormal_scale(&mut m.transitions[s][a], sigma, rng);
        }
        1 => {
            let row: &mut Vec<f64> = match (&mut m.state_features, &mut m.state_action_features) {
                (Some(f), _) => &mut f[rng.random_range(0..n)],
                (_, Some(f)) => {
                    let s = rng.random_range(0..n);
                    &mut f[s][rng.random_range(0..na)]
                }
                _ => unreachable!("generated MDPs have features"),
            };
            for x in row.iter_mut() {
                let z: f64 = StandardNormal.sample(rng);
                *x += sigma * z;
                if dist != FeatureDist::Gaussian {
                    *x = x.max(0.0);
                }
            }
        }
        2 => lognormal_scale(
            m.state_distribution
                .as_mut()
                .expect("generated MDPs have d"),
            sigma,
            rng,
        ),
        _ => {
            let s = rng.random_range(0..n);
            lognormal_scale(
                &mut m.behaviour_policy.as_mut().expect("generated MDPs have μ")[s],
                sigma,
                rng,
            );
        }
    }
}

/// Hill-climb from every start, save the diverging results, write `search.json`.
pub fn run_search(
    config: &SweepConfig,
    point: &Point,
    steps: usize,
    out: &Path,
) -> Result<SearchReport> {
    let out = crate::io::create_out_dir(out)?;
    super::run::clean_leftovers(&out)?;
    let cx_dir = out.join("counterexamples");
    let settings = config.solve_settings();
    let t0 = std::time::Instant::now();
    let starts: Vec<(Family, u64)> = config
        .families
        .iter()
        .flat_map(|&f| (0..config.count).map(move |i| (f, i)))
        .collect();
    let bar = indicatif::ProgressBar::new(starts.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "search [{bar:40}] {pos}/{len} starts, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let climbed: Vec<(Family, u64, MdpFile, f64, f64, usize)> = starts
        .par_iter()
        .map(|&(family, index)| {
            let spec = config.spec(family);
            let mut rng = ChaCha8Rng::seed_from_u64(mdp_seed(config.seed ^ 0x5EA2_C4ED, index));
            let mut best = spec.generate(config.seed, index);
            // The rate under the config's variant (recentering alone by default).
            let rate_of = |m: &MdpFile| match config.problems(m) {
                Ok((p, _)) => growth_rate(&p, point.alpha, point.beta, &settings).0,
                Err(_) => f64::NEG_INFINITY,
            };
            let start_rate = rate_of(&best);
            let mut best_rate = start_rate;
            let mut accepted = 0;
            for _ in 0..steps {
                let mut cand = best.clone();
                perturb(&mut cand, config.mdp.feature_dist, &mut rng);
                let r = rate_of(&cand);
                if r > best_rate {
                    best = cand;
                    best_rate = r;
                    accepted += 1;
                }
            }
            bar.inc(1);
            (family, index, best, start_rate, best_rate, accepted)
        })
        .collect();
    bar.finish_and_clear();
    let mut results = Vec::new();
    for (family, index, mut mdp, start_rate, final_rate, accepted) in climbed {
        let start_mdp = config.spec(family).generate(config.seed, index);
        let problem_of = |m: &MdpFile| -> Result<Problem> {
            config
                .problems(m)
                .map(|(p, _)| p)
                .map_err(|e| anyhow::anyhow!("MDP {index} of family {}: {e}", family.name()))
        };
        let start = diagnostics(
            &start_mdp,
            &problem_of(&start_mdp)?,
            &config.points,
            &settings,
        );
        let problem = problem_of(&mdp)?;
        let flags = config.variant.map_or(String::new(), |v| v.flags());
        let diverges = verdict_of(final_rate, config.marginal_tol) == Verdict::Diverges;
        let mut file = None;
        if diverges {
            let name = format!("search-{}-i{}.json", family.name(), index);
            mdp.name = format!("search-{}-{}", point.name, mdp.name);
            mdp.comment = Some(format!(
                "crossnorm stress --search counterexample: hill climbing ({steps} steps, {accepted} accepted) from MDP {index} \
                 of family {} ({}, {}, seed {}) to maximize the growth rate at {} \
                 (α = {}, β = {}){}: {:.3e} → {:.3e} per update at η = {}. Draw it: crossnorm phase-diagram --problem THIS_FILE{flags}",
                family.name(),
                config.mdp.sizes_text(),
                config.mdp.features_text(),
                config.seed,
                point.name,
                point.alpha,
                point.beta,
                config
                    .variant
                    .map_or(String::new(), |v| format!(" under {}", v.label())),
                start_rate,
                final_rate,
                config.eta
            ));
            std::fs::create_dir_all(&cx_dir)
                .with_context(|| format!("{}: cannot create", cx_dir.display()))?;
            let path = cx_dir.join(&name);
            crate::io::write_json(&path, &mdp)?;
            // The file as written, read back and reduced under the same variant.
            let reloaded = match &config.variant {
                None => load_file(&path)?,
                Some(_) => problem_of(&load_mdp(&path)?)?,
            };
            if growth_rate(&reloaded, point.alpha, point.beta, &settings).2 == Verdict::Diverges {
                file = Some(name);
            } else {
                std::fs::remove_file(&path)
                    .with_context(|| format!("{}: cannot remove", path.display()))?;
            }
        }
        let found = diagnostics(&mdp, &problem, &config.points, &settings);
        results.push(SearchResult {
            family,
            start_index: index,
            start_rate,
            final_rate,
            accepted_steps: accepted,
            diverges: file.is_some(),
            file,
            start,
            found,
        });
    }
    let report = SearchReport {
        kind: "crossnorm-stress-search".into(),
        config: config.clone(),
        point: point.clone(),
        steps,
        results,
        seconds: t0.elapsed().as_secs_f64(),
    };
    crate::io::write_json(&out.join("search.json"), &report)?;
    Ok(report)
}

/// What the found counterexamples have in common: diagnostics averaged over the starts
/// and over the found MDPs, and how the found MDPs fare at every point.
pub fn report_table(report: &SearchReport) -> String {
    let found: Vec<&SearchResult> = report.results.iter().filter(|r| r.diverges).collect();
    let mut s = format!(
        "search at {} (α = {}, β = {}): {} of {} starts end diverging ({} steps each, {:.1} s)\n",
        report.point.name,
        report.point.alpha,
        report.point.beta,
        found.len(),
        report.results.len(),
        report.steps,
        report.seconds
    );
    let mean = |f: &dyn Fn(&SearchResult) -> f64, set: &[&SearchResult]| {
        if set.is_empty() {
            f64::NAN
        } else {
            set.iter().map(|r| f(r)).sum::<f64>() / set.len() as f64
        }
    };
    let all: Vec<&SearchResult> = report.results.iter().collect();
    s.push_str(&format!(
        "{:<34} {:>14} {:>14}\n",
        "diagnostic (mean)", "all starts", "found"
    ));
    type Getter = fn(&Diagnostics) -> f64;
    let rows: [(&str, Getter); 5] = [
        ("off-policy TV(d, d_π)", |d| d.off_policy_tv),
        ("n · min d(s)", |d| d.min_state_weight_times_n),
        ("transition entropy / ln n", |d| d.transition_entropy),
        ("‖μ − μ'‖ / ‖μ‖", |d| d.mean_shift),
        ("‖μ‖² / tr C", |d| d.mean_energy),
    ];
    for (name, g) in rows {
        s.push_str(&format!(
            "{:<34} {:>14.4} {:>14.4}\n",
            name,
            mean(&|r| g(&r.start), &all),
            mean(&|r| g(&r.found), &found)
        ));
    }
    for (p, point) in report.config.points.iter().enumerate() {
        let div = |set: &[&SearchResult], pick: fn(&SearchResult) -> &Diagnostics| {
            set.iter()
                .filter(|r| {
                    verdict_of(pick(r).rates[p], report.config.marginal_tol) == Verdict::Diverges
                })
                .count()
        };
        s.push_str(&format!(
            "{:<34} {:>8} / {:<4} {:>8} / {:<4}\n",
            format!("diverging at {}", point.name),
            div(&all, |r| &r.start),
            all.len(),
            div(&found, |r| &r.found),
            found.len()
        ));
    }
    s
}
