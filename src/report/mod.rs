//! `crossnorm report`: statistics of training runs that a reviewer accepts (rliable's
//! protocol), beside the paper's mean ± ½ std curves.
//!
//! Per run (its evaluations (tₖ, Rₖ), k = 0..K, t₀ = 0, T = t_K the last evaluated step):
//!
//! * **final** = mean of Rₖ over the evaluations in the last 10 % of the run's steps,
//!   10·tₖ ≥ 9·T;
//! * **auc** = (1/T) Σₖ (tₖ − tₖ₋₁)(Rₖ + Rₖ₋₁)/2, the trapezoidal area under the
//!   evaluation curve over the run's length (a time-averaged return, in return units).
//!
//! Per (preset, env) and metric: the mean, the IQM ([`stats::iqm`]) and a 95 % percentile
//! interval of the IQM from a bootstrap over the runs (for one env the stratified
//! bootstrap is the plain one). Across envs, for each preset with `--reference R`: every
//! run's score divided by R's mean score on that env, the IQM over all those normalized
//! runs, and its interval from the stratified bootstrap (runs resampled within each env;
//! R's means stay fixed, as rliable normalizes before bootstrapping). For `--pair A:B`:
//! P(A > B) per env ([`stats::prob_greater`]) and its mean over the envs both have, with
//! a stratified-bootstrap interval (A's and B's runs resampled independently in each env).
//!
//! Every interval has its own SplitMix64 stream, seeded from `--seed` and a label naming
//! it (`iqm/final/ENV/PRESET`, `normalized/final/PRESET`, `poi/final/A:B`).
//!
//! Files: `report.csv` (`preset,env,metric,runs,mean,iqm,iqm_low,iqm_high`), `report.md`,
//! `report.json` (everything, with the settings), `intervals.png` / `.svg`; all written
//! atomically.

pub mod plot;
pub mod stats;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use serde::Serialize;

use crate::plot::curves::Run;
use stats::SplitMix64;

/// The two per-run metrics.
pub const METRICS: [&str; 2] = ["final", "auc"];

/// Settings of a report.
#[derive(Clone, Debug, Serialize)]
pub struct Options {
    /// Bootstrap resamples per interval.
    pub reps: usize,
    /// Root seed of the bootstrap streams.
    pub seed: u64,
    /// Confidence level of the intervals.
    pub level: f64,
    /// Preset whose per-env mean normalizes the across-env aggregate.
    pub reference: Option<String>,
    /// (A, B) pairs for the probability of improvement P(A > B).
    pub pairs: Vec<(String, String)>,
    /// Cut every run at this step (every run must have reached it).
    pub at_step: Option<usize>,
}

/// One run's metrics.
#[derive(Clone, Debug, Serialize)]
pub struct RunScore {
    pub dir: PathBuf,
    pub preset: String,
    pub env: String,
    pub seed: u64,
    /// The last evaluated step T.
    pub steps: usize,
    pub final_return: f64,
    pub auc: f64,
}

impl RunScore {
    fn metric(&self, metric: &str) -> f64 {
        match metric {
            "final" => self.final_return,
            _ => self.auc,
        }
    }
}

/// One row of report.csv.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub preset: String,
    pub env: String,
    pub metric: String,
    pub runs: usize,
    pub mean: f64,
    pub iqm: f64,
    pub iqm_low: f64,
    pub iqm_high: f64,
}

/// The across-env IQM of one preset's normalized scores.
#[derive(Clone, Debug, Serialize)]
pub struct Normalized {
    pub preset: String,
    pub metric: String,
    /// Envs that both this preset and the reference have.
    pub envs: Vec<String>,
    pub runs: usize,
    pub iqm: f64,
    pub iqm_low: f64,
    pub iqm_high: f64,
}

/// The probability of improvement of one pair.
#[derive(Clone, Debug, Serialize)]
pub struct Improvement {
    pub a: String,
    pub b: String,
    pub metric: String,
    /// (env, P(A > B)) for each env both have.
    pub per_env: Vec<(String, f64)>,
    pub p: f64,
    pub low: f64,
    pub high: f64,
}

/// Everything a report shows.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub options: Options,
    pub runs: Vec<RunScore>,
    pub rows: Vec<Row>,
    pub normalized: Vec<Normalized>,
    pub improvements: Vec<Improvement>,
}

/// The final return and the AUC of one run's evaluations (see the module doc).
pub fn score(run: &Run, at_step: Option<usize>) -> Result<RunScore> {
    let evals: Vec<(usize, f64)> = match at_step {
        Some(cut) => {
            let last = run.evals.last().map_or(0, |e| e.0);
            if last < cut {
                bail!(
                    "{}: the run's last evaluation is at step {last}, before --at-step {cut}",
                    run.dir.join("evaluations.csv").display()
                );
            }
            run.evals.iter().copied().filter(|e| e.0 <= cut).collect()
        }
        None => run.evals.clone(),
    };
    let path = || run.dir.join("evaluations.csv");
    // Steps from 0, increasing, finite returns: checked by the reader
    // (crate::rl::evaluations::read); a Run made otherwise must hold to it too.
    if evals.is_empty()
        || evals[0].0 != 0
        || evals.windows(2).any(|w| w[1].0 <= w[0].0)
        || evals.iter().any(|e| !e.1.is_finite())
    {
        bail!(
            "{}: expected finite returns at increasing steps from step 0 (read it with crate::rl::evaluations::read)",
            path().display()
        );
    }
    let t = evals.last().expect("read_run rejects empty files").0;
    if t == 0 {
        bail!(
            "{}: only the step-0 evaluation; a report needs a trained run",
            path().display()
        );
    }
    let tail: Vec<f64> = evals
        .iter()
        .filter(|e| 10 * e.0 >= 9 * t)
        .map(|e| e.1)
        .collect();
    let area: f64 = evals
        .windows(2)
        .map(|w| (w[1].0 - w[0].0) as f64 * (w[1].1 + w[0].1) / 2.0)
        .sum();
    Ok(RunScore {
        dir: run.dir.clone(),
        preset: run.preset.clone(),
        env: run.env.clone(),
        seed: run.seed,
        steps: t,
        final_return: stats::mean(&tail),
        auc: area / t as f64,
    })
}

/// Position of a preset in the table: Table 1 order first, then by name.
fn preset_rank(name: &str) -> (usize, String) {
    let i = crate::rl::presets::PRESETS
        .iter()
        .position(|p| p.name == name)
        .unwrap_or(usize::MAX);
    (i, name.to_owned())
}

/// Builds the report of `runs`.
pub fn build(runs: &[Run], options: Options) -> Result<Report> {
    if options.reps < 2000 {
        bail!(
            "--reps {}: expected at least 2000 bootstrap resamples",
            options.reps
        );
    }
    crate::limits::at_most("--reps", options.reps, crate::limits::MAX_REPS)?;
    let scores = runs
        .iter()
        .map(|r| score(r, options.at_step))
        .collect::<Result<Vec<_>>>()?;
    // env → preset → runs, presets in Table 1 order.
    let mut groups: BTreeMap<String, BTreeMap<(usize, String), Vec<&RunScore>>> = BTreeMap::new();
    for s in &scores {
        groups
            .entry(s.env.clone())
            .or_default()
            .entry(preset_rank(&s.preset))
            .or_default()
            .push(s);
    }
    // Runs in seed order within each group, so the bootstrap's resamples (drawn by
    // position) do not depend on the order of the inputs.
    for presets in groups.values_mut() {
        for rs in presets.values_mut() {
            rs.sort_by_key(|r| r.seed);
        }
    }
    for (env, presets) in &groups {
        for ((_, preset), rs) in presets {
            let seeds: Vec<u64> = rs.iter().map(|r| r.seed).collect();
            if let Some(w) = seeds.windows(2).find(|w| w[0] == w[1]) {
                bail!(
                    "preset {preset} on {env}: seed {} appears twice (the same run given twice?)",
                    w[0]
                );
            }
            if let Some(r) = rs.iter().find(|r| r.steps != rs[0].steps) {
                bail!(
                    "preset {preset} on {env}: {} ends at step {} but {} at step {}; compare \
                     finished runs of one length (or cut them with --at-step)",
                    r.dir.display(),
                    r.steps,
                    rs[0].dir.display(),
                    rs[0].steps
                );
            }
        }
    }
    let known = |p: &str| groups.values().any(|g| g.keys().any(|k| k.1 == p));
    if let Some(r) = &options.reference {
        if !known(r) {
            bail!("--reference {r}: no run of that preset among the inputs");
        }
    }
    for (a, b) in &options.pairs {
        for p in [a, b] {
            if !known(p) {
                bail!("--pair {a}:{b}: no run of preset {p} among the inputs");
            }
        }
    }
    let values = |rs: &[&RunScore], metric: &str| -> Vec<f64> {
        rs.iter().map(|r| r.metric(metric)).collect()
    };

    let mut rows = Vec::new();
    for (env, presets) in &groups {
        for ((_, preset), rs) in presets {
            for metric in METRICS {
                let x = values(rs, metric);
                let mut rng = SplitMix64::new(stats::stream_seed(
                    options.seed,
                    &format!("iqm/{metric}/{env}/{preset}"),
                ));
                let dist = stats::stratified_bootstrap(&[&x], options.reps, &mut rng, |s| {
                    stats::iqm(&s[0])
                });
                let (lo, hi) = stats::percentile_interval(dist, options.level);
                rows.push(Row {
                    preset: preset.clone(),
                    env: env.clone(),
                    metric: metric.into(),
                    runs: x.len(),
                    mean: stats::mean(&x),
                    iqm: stats::iqm(&x),
                    iqm_low: lo,
                    iqm_high: hi,
                });
            }
        }
    }

    let mut normalized = Vec::new();
    if let Some(reference) = &options.reference {
        let mut names: Vec<(usize, String)> =
            groups.values().flat_map(|g| g.keys().cloned()).collect();
        names.sort();
        names.dedup();
        for metric in METRICS {
            // The reference's mean per env (the denominators).
            let mut denom: BTreeMap<&str, f64> = BTreeMap::new();
            for (env, presets) in &groups {
                if let Some(rs) = presets.get(&preset_rank(reference)) {
                    let m = stats::mean(&values(rs, metric));
                    if !(m > 0.0) {
                        bail!(
                            "--reference {reference}: its mean {metric} on {env} is {m}; \
                             normalizing needs a positive reference"
                        );
                    }
                    denom.insert(env, m);
                }
            }
            for key in &names {
                let mut envs = Vec::new();
                let mut strata: Vec<Vec<f64>> = Vec::new();
                for (env, presets) in &groups {
                    if let (Some(rs), Some(&d)) = (presets.get(key), denom.get(env.as_str())) {
                        envs.push(env.clone());
                        strata.push(values(rs, metric).iter().map(|v| v / d).collect());
                    }
                }
                if envs.is_empty() {
                    continue;
                }
                let flat: Vec<f64> = strata.concat();
                let refs: Vec<&[f64]> = strata.iter().map(Vec::as_slice).collect();
                let mut rng = SplitMix64::new(stats::stream_seed(
                    options.seed,
                    &format!("normalized/{metric}/{}", key.1),
                ));
                let dist = stats::stratified_bootstrap(&refs, options.reps, &mut rng, |s| {
                    stats::iqm(&s.concat())
                });
                let (lo, hi) = stats::percentile_interval(dist, options.level);
                normalized.push(Normalized {
                    preset: key.1.clone(),
                    metric: metric.into(),
                    envs,
                    runs: flat.len(),
                    iqm: stats::iqm(&flat),
                    iqm_low: lo,
                    iqm_high: hi,
                });
            }
        }
    }

    let mut improvements = Vec::new();
    for (a, b) in &options.pairs {
        for metric in METRICS {
            let mut per_env = Vec::new();
            let mut strata: Vec<Vec<f64>> = Vec::new();
            let mut sizes = Vec::new();
            for (env, presets) in &groups {
                if let (Some(ra), Some(rb)) =
                    (presets.get(&preset_rank(a)), presets.get(&preset_rank(b)))
                {
                    let (x, y) = (values(ra, metric), values(rb, metric));
                    per_env.push((env.clone(), stats::prob_greater(&x, &y)));
                    sizes.push(x.len());
                    strata.push(x);
                    strata.push(y);
                }
            }
            if per_env.is_empty() {
                bail!("--pair {a}:{b}: the two presets share no env");
            }
            let p = stats::mean(&per_env.iter().map(|e| e.1).collect::<Vec<_>>());
            // Strata alternate A, B per env: each resampled on its own.
            let refs: Vec<&[f64]> = strata.iter().map(Vec::as_slice).collect();
            let mut rng = SplitMix64::new(stats::stream_seed(
                options.seed,
                &format!("poi/{metric}/{a}:{b}"),
            ));
            let dist = stats::stratified_bootstrap(&refs, options.reps, &mut rng, |s| {
                let per: Vec<f64> = s
                    .chunks(2)
                    .map(|xy| stats::prob_greater(&xy[0], &xy[1]))
                    .collect();
                stats::mean(&per)
            });
            let (low, high) = stats::percentile_interval(dist, options.level);
            improvements.push(Improvement {
                a: a.clone(),
                b: b.clone(),
                metric: metric.into(),
                per_env,
                p,
                low,
                high,
            });
        }
    }
    Ok(Report {
        options,
        runs: scores,
        rows,
        normalized,
        improvements,
    })
}

/// report.csv: one row per (preset, env, metric); floats in Rust's shortest round-trip
/// form.
pub fn csv(report: &Report) -> String {
    let mut s = String::from("preset,env,metric,runs,mean,iqm,iqm_low,iqm_high\n");
    for r in &report.rows {
        writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            r.preset, r.env, r.metric, r.runs, r.mean, r.iqm, r.iqm_low, r.iqm_high
        )
        .expect("writing to a String");
    }
    s
}

/// report.md: per metric a preset × env table of "IQM [low, high] (n)", then the
/// normalized aggregate and the probabilities of improvement.
pub fn markdown(report: &Report) -> String {
    let level = (report.options.level * 100.0).round();
    let mut s = String::from("# Training report\n\n");
    let mut envs: Vec<&str> = report.rows.iter().map(|r| r.env.as_str()).collect();
    envs.sort();
    envs.dedup();
    let mut presets: Vec<(usize, String)> =
        report.rows.iter().map(|r| preset_rank(&r.preset)).collect();
    presets.sort();
    presets.dedup();
    let _ = writeln!(
        s,
        "IQM over seeds with a {level} % stratified-bootstrap percentile interval \
         ({} resamples, seed {}), runs in parentheses; mean below. \
         *final*: mean evaluation return over the last 10 % of the run's steps; *auc*: \
         area under the evaluation curve divided by the run's steps.{}\n",
        report.options.reps,
        report.options.seed,
        match report.options.at_step {
            Some(t) => format!(" Runs cut at step {t}."),
            None => String::new(),
        }
    );
    for metric in METRICS {
        let _ = writeln!(s, "## {metric}\n");
        let _ = writeln!(s, "| preset | {} |", envs.join(" | "));
        let _ = writeln!(s, "|---|{}", "---|".repeat(envs.len()));
        for (_, p) in &presets {
            let cells: Vec<String> = envs
                .iter()
                .map(|e| {
                    report
                        .rows
                        .iter()
                        .find(|r| r.metric == metric && r.env == *e && r.preset == *p)
                        .map_or("–".into(), |r| {
                            format!(
                                "{:.1} [{:.1}, {:.1}] ({})<br>mean {:.1}",
                                r.iqm, r.iqm_low, r.iqm_high, r.runs, r.mean
                            )
                        })
                })
                .collect();
            let _ = writeln!(s, "| {p} | {} |", cells.join(" | "));
        }
        s.push('\n');
    }
    if let Some(reference) = &report.options.reference {
        let _ = writeln!(
            s,
            "## Across envs, normalized by {reference}\n\nEach run's score divided by \
             {reference}'s mean on that env; IQM over all runs of the envs both have, \
             {level} % stratified-bootstrap interval.\n"
        );
        let _ = writeln!(s, "| preset | metric | envs | runs | IQM | interval |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for n in &report.normalized {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.3} | [{:.3}, {:.3}] |",
                n.preset,
                n.metric,
                n.envs.len(),
                n.runs,
                n.iqm,
                n.iqm_low,
                n.iqm_high
            );
        }
        s.push('\n');
    }
    if !report.improvements.is_empty() {
        let _ = writeln!(
            s,
            "## Probability of improvement\n\nP(A > B): the chance that a run of A scores \
             above a run of B on the same env (ties ½), averaged over the envs both have; \
             {level} % stratified-bootstrap interval.\n"
        );
        let _ = writeln!(s, "| A | B | metric | P(A > B) | interval | per env |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for i in &report.improvements {
            let per: Vec<String> = i
                .per_env
                .iter()
                .map(|(e, p)| format!("{e} {p:.2}"))
                .collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.3} | [{:.3}, {:.3}] | {} |",
                i.a,
                i.b,
                i.metric,
                i.p,
                i.low,
                i.high,
                per.join(", ")
            );
        }
        s.push('\n');
    }
    s
}

/// Writes report.csv, report.md, report.json and the interval plot into `out`; returns
/// the paths.
pub fn write(out: &Path, report: &Report) -> Result<Vec<PathBuf>> {
    let csv_path = out.join("report.csv");
    crate::io::write_atomic(&csv_path, csv(report).as_bytes())?;
    let md_path = out.join("report.md");
    crate::io::write_atomic(&md_path, markdown(report).as_bytes())?;
    let json_path = out.join("report.json");
    crate::io::write_json(&json_path, report)?;
    let mut paths = vec![csv_path, md_path, json_path];
    paths.extend(plot::write_intervals(out, report)?);
    Ok(paths)
}
