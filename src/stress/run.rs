//! Running a sweep into an output directory, and merging shard outputs.
//!
//! Files under `DIR` (every one written to a temporary name and renamed):
//! * `summary.json` — [`Summary`], rewritten after every chunk with `mdps_covered`, so an
//!   interrupted sweep leaves a readable partial result; `complete: true` at the end;
//! * `rates-FAMILY.npy` — float64 [MDPs, points], the growth rate per update of MDP
//!   `index_range[0] + row` at point `column` (the order of `config.points`); while the
//!   sweep runs, the finished chunks are `rates-chunks/FAMILY-LO-HI.npy` instead;
//! * `counterexamples/FAMILY-iINDEX.json` — MDP files (the `mdps/` format) of MDPs that
//!   diverge at a normalized point, each reloaded and re-checked with
//!   [`crate::linear::growth_rate`] before it is kept; `counterexamples/index.json` lists them;
//! * `stress.png` — divergence fractions per point and family, and growth-rate histograms.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::{
    families::Family,
    summary::{family_stats_with, FamilyStats, Summary, Timing, KIND},
    sweep::{run_range_full, SweepConfig},
};
use crate::linear::Verdict;

/// One saved counterexample (an entry of `counterexamples/index.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Counterexample {
    pub file: String,
    pub family: Family,
    pub index: u64,
    /// Names of the normalized points where it diverges, with their growth rates.
    pub points: Vec<String>,
    pub rates: Vec<f64>,
}

/// Per-family state of a running sweep.
struct FamilyRun {
    family: Family,
    lo: u64,
    rates: Vec<f64>,
    /// λ* per MDP and point (empty unless the config asks for it).
    lambdas: Vec<f64>,
    saved: Vec<Counterexample>,
}

pub fn counterexample_name(family: Family, index: u64) -> String {
    format!("{}-i{}.json", family.name(), index)
}

/// Save the MDPs of `rows` (rates row-major, MDPs lo..) that diverge at a normalized point,
/// up to `config.max_counterexamples` per family; each is reloaded from its file and kept
/// only if `growth_rate` confirms the divergence.
fn save_counterexamples(
    config: &SweepConfig,
    family: Family,
    lo: u64,
    rates: &[f64],
    dir: &Path,
    saved: &mut Vec<Counterexample>,
) -> Result<()> {
    let np = config.points.len();
    let settings = config.solve_settings();
    let spec = config.spec(family);
    for (r, row) in rates.chunks(np).enumerate() {
        if saved.len() >= config.max_counterexamples {
            break;
        }
        let bad: Vec<usize> = (0..np)
            .filter(|&p| {
                !config.points[p].is_none()
                    && crate::linear::solve::verdict_of(row[p], config.marginal_tol)
                        == Verdict::Diverges
            })
            .collect();
        if bad.is_empty() {
            continue;
        }
        let index = lo + r as u64;
        let mut mdp = spec.generate(config.seed, index);
        let at: Vec<String> = bad
            .iter()
            .map(|&p| {
                let pt = &config.points[p];
                format!(
                    "{} (α = {}, β = {}) with growth rate {:.3e} per update",
                    pt.name, pt.alpha, pt.beta, row[p]
                )
            })
            .collect();
        mdp.comment = Some(format!(
            "crossnorm stress counterexample: family {}, {} ({}), concentration {}, \
             reach {}, mix {}; root seed {}, MDP index {}. Diverges at η = {}: {}. \
             Draw it: crossnorm phase-diagram --problem THIS_FILE --eta {}{}",
            family.name(),
            config.mdp.sizes_text(),
            config.mdp.features_text(),
            config.mdp.concentration,
            config.mdp.reach,
            config.mdp.mix,
            config.seed,
            index,
            config.eta,
            at.join("; "),
            config.eta,
            config.variant.map_or(String::new(), |v| format!(
                " --scale {} --feature-norm {} --norm-eps {} --l2 {}",
                v.scale.name(),
                v.feature_norm.name(),
                v.norm_eps,
                v.l2
            )) + &config.algorithm.map_or(String::new(), |a| a.flags())
        ));
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create directory", dir.display()))?;
        let name = counterexample_name(family, index);
        let path = dir.join(&name);
        crate::io::write_json(&path, &mdp)?;
        // Reload through the phase-diagram loader and confirm with the reference rate.
        let problem = config
            .problems(&crate::linear::load::load_mdp(&path)?)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
            .0;
        let confirmed = bad.iter().all(|&p| {
            let pt = &config.points[p];
            config.rate(&problem, pt.alpha, pt.beta, &settings).2 == Verdict::Diverges
        });
        if !confirmed {
            std::fs::remove_file(&path)
                .with_context(|| format!("{}: cannot remove", path.display()))?;
            continue;
        }
        saved.push(Counterexample {
            file: name,
            family,
            index,
            points: bad.iter().map(|&p| config.points[p].name.clone()).collect(),
            rates: bad.iter().map(|&p| row[p]).collect(),
        });
    }
    Ok(())
}

fn build_summary(
    config: &SweepConfig,
    shard: Option<String>,
    range: (u64, u64),
    fams: &[(FamilyStats, usize)],
    planned: u64,
    timing: Timing,
) -> Summary {
    let covered: u64 = fams.iter().map(|(f, _)| f.mdps).sum();
    Summary {
        kind: KIND.into(),
        config: config.clone(),
        shard,
        index_range: [range.0, range.1],
        mdps_covered: covered,
        mdps_planned: planned,
        complete: covered == planned,
        families: fams.iter().map(|(f, _)| f.clone()).collect(),
        counterexamples_saved: fams.iter().map(|(_, s)| *s as u64).sum(),
        timing,
        crossnorm_version: env!("CARGO_PKG_VERSION").into(),
    }
}

fn rates_npy(rows: usize, cols: usize, rates: &[f64]) -> Vec<u8> {
    crate::io::npy_f64_2d(rows, cols, rates)
}

/// What a sweep or a merge produced: the summary as written to summary.json, and the
/// growth rates of every family (row-major, one row per MDP, one column per point) for
/// the caller to draw.
pub struct SweepOutput {
    pub summary: Summary,
    pub rates: Vec<(Family, Vec<f64>)>,
}

/// Run the sweep over MDPs `range` of every family into `out`: rates-FAMILY.npy,
/// counterexamples/ and summary.json (rewritten after every chunk).
pub fn run_sweep(
    config: &SweepConfig,
    shard: Option<String>,
    range: (u64, u64),
    out: &Path,
) -> Result<SweepOutput> {
    let out = crate::io::create_out_dir(out)?;
    let chunks_dir = out.join("rates-chunks");
    let cx_dir = out.join("counterexamples");
    // A killed run's temporaries and chunks, and a previous run's counterexamples,
    // would stay behind or mix into this one's results.
    clean_leftovers(&out)?;
    if cx_dir.exists() {
        std::fs::remove_dir_all(&cx_dir)
            .with_context(|| format!("{}: cannot remove old results", cx_dir.display()))?;
    }
    std::fs::create_dir_all(&chunks_dir)
        .with_context(|| format!("{}: cannot create", chunks_dir.display()))?;
    let np = config.points.len();
    let per_family = range.1 - range.0;
    let planned = per_family * config.families.len() as u64;
    let bar = indicatif::ProgressBar::new(planned).with_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} MDPs, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let threads = rayon::current_num_threads();
    let timing = |done: u64| {
        let s = t0.elapsed().as_secs_f64();
        Timing {
            seconds: s,
            mdps_per_second: if s > 0.0 { done as f64 / s } else { 0.0 },
            threads,
        }
    };
    let mut runs: Vec<FamilyRun> = Vec::new();
    let mut done = 0u64;
    let mut chunk = 2048u64;
    for &family in &config.families {
        bar.set_message(format!("stress {}", family.name()));
        runs.push(FamilyRun {
            family,
            lo: range.0,
            rates: Vec::new(),
            lambdas: Vec::new(),
            saved: Vec::new(),
        });
        let mut at = range.0;
        while at < range.1 {
            let hi = (at + chunk).min(range.1);
            let tc = Instant::now();
            let (rates, lambdas) = run_range_full(config, family, at, hi);
            let elapsed = tc.elapsed().as_secs_f64();
            crate::io::write_atomic(
                &chunks_dir.join(format!("{}-{:012}-{:012}.npy", family.name(), at, hi)),
                &rates_npy((hi - at) as usize, np, &rates),
            )?;
            let run = runs.last_mut().expect("pushed above");
            if let Some(l) = lambdas {
                crate::io::write_atomic(
                    &chunks_dir.join(format!(
                        "lambda-{}-{:012}-{:012}.npy",
                        family.name(),
                        at,
                        hi
                    )),
                    &rates_npy((hi - at) as usize, np, &l),
                )?;
                run.lambdas.extend_from_slice(&l);
            }
            save_counterexamples(config, family, at, &rates, &cx_dir, &mut run.saved)?;
            run.rates.extend_from_slice(&rates);
            done += hi - at;
            at = hi;
            bar.set_position(done);
            // Aim at ~1 s chunks: summary.json stays fresh without costing throughput.
            chunk = ((chunk as f64 * 1.0 / elapsed.max(1e-3)) as u64).clamp(256, 1 << 20);
            write_partial(config, &shard, range, &runs, planned, timing(done), &out)?;
        }
    }
    bar.finish_and_clear();
    // Consolidate the chunks into one array per family, then drop them.
    for run in &runs {
        let rows = run.rates.len() / np;
        crate::io::write_atomic(
            &out.join(format!("rates-{}.npy", run.family.name())),
            &rates_npy(rows, np, &run.rates),
        )?;
        if config.lambda_star {
            crate::io::write_atomic(
                &out.join(format!("lambda-{}.npy", run.family.name())),
                &rates_npy(rows, np, &run.lambdas),
            )?;
        }
    }
    let summary = write_partial(config, &shard, range, &runs, planned, timing(done), &out)?;
    std::fs::remove_dir_all(&chunks_dir)
        .with_context(|| format!("{}: cannot remove", chunks_dir.display()))?;
    Ok(SweepOutput {
        summary,
        rates: runs.into_iter().map(|r| (r.family, r.rates)).collect(),
    })
}

/// Write counterexamples/index.json and summary.json for what is done so far.
fn write_partial(
    config: &SweepConfig,
    shard: &Option<String>,
    range: (u64, u64),
    runs: &[FamilyRun],
    planned: u64,
    timing: Timing,
    out: &Path,
) -> Result<Summary> {
    let stats: Vec<(FamilyStats, usize)> = runs
        .iter()
        .map(|r| {
            (
                family_stats_with(
                    config,
                    r.family,
                    r.lo,
                    &r.rates,
                    config.lambda_star.then_some(&r.lambdas[..]),
                ),
                r.saved.len(),
            )
        })
        .collect();
    let all: Vec<&Counterexample> = runs.iter().flat_map(|r| r.saved.iter()).collect();
    if !all.is_empty() {
        crate::io::write_json(&out.join("counterexamples").join("index.json"), &all)?;
    }
    let summary = build_summary(config, shard.clone(), range, &stats, planned, timing);
    crate::io::write_json(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

/// Read a summary.json (any output of `stress`).
pub fn read_summary(dir: &Path) -> Result<Summary> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let summary: Summary = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a crossnorm stress summary", path.display()))?;
    if summary.kind != KIND {
        bail!(
            "{}: field \"kind\" is {:?}, expected {KIND:?}",
            path.display(),
            summary.kind
        );
    }
    Ok(summary)
}

/// The first field where two configs differ, as `name: a vs b`.
fn config_difference(a: &SweepConfig, b: &SweepConfig) -> Option<String> {
    let (va, vb) = (serde_json::to_value(a).ok()?, serde_json::to_value(b).ok()?);
    let (oa, ob) = (va.as_object()?, vb.as_object()?);
    // Both ways: a field one config has and the other lacks (a variant) differs too.
    let absent = serde_json::Value::String("absent".into());
    oa.keys()
        .chain(ob.keys())
        .find(|k| oa.get(*k) != ob.get(*k))
        .map(|k| {
            format!(
                "config.{k} is {} here but {} in the first",
                oa.get(k).unwrap_or(&absent),
                ob.get(k).unwrap_or(&absent)
            )
        })
}

/// `PREFIX-FAMILY.npy` of an output (`rates` or `lambda`), of the shape its summary says.
fn read_rates(dir: &Path, prefix: &str, family: Family, rows: u64, np: usize) -> Result<Vec<f64>> {
    let path = dir.join(format!("{prefix}-{}.npy", family.name()));
    crate::io::check_npy_size(&path, rows, np as u64)?;
    let bytes = std::fs::read(&path).with_context(|| format!("{}: cannot read", path.display()))?;
    let arr: ndarray::Array2<f64> = ndarray_npy::ReadNpyExt::read_npy(&bytes[..])
        .map_err(|e| anyhow::anyhow!("{}: not a float64 2-D .npy: {e}", path.display()))?;
    if arr.nrows() as u64 != rows || arr.ncols() != np {
        bail!(
            "{}: shape {:?}, expected [{rows}, {np}] as its summary.json says",
            path.display(),
            arr.shape()
        );
    }
    Ok(arr.iter().copied().collect())
}

/// Remove what a killed writer left in a stress output `out`: temporaries of dead
/// processes (in `out` and `out/counterexamples`) and the chunk directory of an
/// unfinished sweep (`rates-chunks/`, empty or not: its chunks belong to a run that
/// ended, and the next run starts them over).
pub fn clean_leftovers(out: &Path) -> Result<()> {
    crate::io::remove_stale_temps(out);
    crate::io::remove_stale_temps(&out.join("counterexamples"));
    let chunks = out.join("rates-chunks");
    if chunks.is_dir() {
        std::fs::remove_dir_all(&chunks)
            .with_context(|| format!("{}: cannot remove the leftover chunks", chunks.display()))?;
    }
    Ok(())
}

/// The first place where two JSON values differ: (path, this, that).
fn json_difference(
    path: &str,
    a: &serde_json::Value,
    b: &serde_json::Value,
) -> Option<(String, serde_json::Value, serde_json::Value)> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => x.keys().chain(y.keys()).find_map(|k| {
            let (u, v) = (
                x.get(k).unwrap_or(&Value::Null),
                y.get(k).unwrap_or(&Value::Null),
            );
            json_difference(&format!("{path}.{k}"), u, v)
        }),
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (u, v))| json_difference(&format!("{path}[{i}]"), u, v)),
        _ if a == b => None,
        _ => Some((path.to_string(), a.clone(), b.clone())),
    }
}

/// A summary's settings as the sweep that wrote it would have accepted them: every
/// family's sizes and knobs, the count, η, the tolerance, the points (finite, named,
/// (0, 0) first, no duplicates) and the variant. Errors name the file and the field.
fn check_config(path: &Path, c: &SweepConfig) -> Result<()> {
    use crate::limits::{MAX_COUNT, MAX_POINTS};
    let p = path.display();
    if c.families.is_empty() {
        bail!("{p}: field `config.families` is empty, expected one family or more");
    }
    for (i, f) in c.families.iter().enumerate() {
        if c.families[..i].contains(f) {
            bail!("{p}: field `config.families` lists {} twice", f.name());
        }
        c.spec(*f)
            .validate()
            .map_err(|e| anyhow::anyhow!("{p}: field `config` is invalid: {e}"))?;
    }
    if c.count == 0 || c.count > MAX_COUNT {
        bail!(
            "{p}: field `config.count` is {}, expected 1 to {MAX_COUNT}",
            c.count
        );
    }
    if !(c.eta.is_finite() && c.eta > 0.0) {
        bail!(
            "{p}: field `config.eta` is {}, expected a finite step size > 0",
            c.eta
        );
    }
    if !(c.marginal_tol.is_finite() && c.marginal_tol >= 0.0) {
        bail!(
            "{p}: field `config.marginal_tol` is {}, expected a finite number ≥ 0",
            c.marginal_tol
        );
    }
    if c.points.is_empty() || c.points.len() > MAX_POINTS || !c.points[0].is_none() {
        bail!(
            "{p}: field `config.points` has {} points{}, expected (0, 0) first and at most {MAX_POINTS}",
            c.points.len(),
            c.points
                .first()
                .map_or(String::new(), |q| format!(" starting at {}", q.name))
        );
    }
    let mut seen = std::collections::HashSet::new();
    for (i, q) in c.points.iter().enumerate() {
        if !q.alpha.is_finite() || !q.beta.is_finite() {
            bail!(
                "{p}: field `config.points[{i}]` is ({}, {}), expected finite α and β",
                q.alpha,
                q.beta
            );
        }
        let name = crate::linear::points::point_name(q.alpha, q.beta);
        if q.name != name {
            bail!(
                "{p}: field `config.points[{i}].name` is {:?}, expected {name:?} for (α, β) = ({}, {})",
                q.name,
                q.alpha,
                q.beta
            );
        }
        if !seen.insert(((q.alpha + 0.0).to_bits(), (q.beta + 0.0).to_bits())) {
            bail!(
                "{p}: field `config.points[{i}]` repeats the point {}",
                q.name
            );
        }
    }
    if let Some(v) = &c.variant {
        v.validate()
            .map_err(|e| anyhow::anyhow!("{p}: field `config` has an invalid variant: {e}"))?;
    }
    Ok(())
}

/// A complete summary's own bookkeeping: its range within the count (and its shard's
/// slice), what it covers, one entry per family of its config over that range, and its
/// timing. Errors name the file and the field.
fn check_summary(path: &Path, s: &Summary) -> Result<()> {
    let p = path.display();
    check_config(path, &s.config)?;
    let c = &s.config;
    let [lo, hi] = s.index_range;
    if lo > hi || hi > c.count {
        bail!(
            "{p}: field `index_range` is [{lo}, {hi}], expected a range within 0..{}",
            c.count
        );
    }
    if let Some(shard) = &s.shard {
        let parsed = super::sweep::parse_shard(shard)
            .map_err(|e| anyhow::anyhow!("{p}: field `shard`: {e}"))?;
        let want = super::sweep::shard_range(c.count, parsed);
        if want != (lo, hi) {
            bail!(
                "{p}: field `index_range` is [{lo}, {hi}], but shard {shard} of {} MDPs is [{}, {}]",
                c.count,
                want.0,
                want.1
            );
        }
    }
    let planned = (hi - lo) as u128 * c.families.len() as u128;
    if s.mdps_planned as u128 != planned || s.mdps_covered != s.mdps_planned {
        bail!(
            "{p}: fields `mdps_planned` and `mdps_covered` are {} and {}, expected {planned} ({} families × {} MDPs)",
            s.mdps_planned,
            s.mdps_covered,
            c.families.len(),
            hi - lo
        );
    }
    let names: Vec<&str> = s.families.iter().map(|f| f.family.name()).collect();
    let want: Vec<&str> = c.families.iter().map(|f| f.name()).collect();
    if names != want {
        bail!(
            "{p}: field `families` is for {names:?}, expected {want:?} as `config.families` says"
        );
    }
    let t = &s.timing;
    if !(t.seconds.is_finite() && t.seconds >= 0.0)
        || !(t.mdps_per_second.is_finite() && t.mdps_per_second >= 0.0)
        || t.threads == 0
    {
        bail!(
            "{p}: field `timing` is {{seconds: {}, mdps_per_second: {}, threads: {}}}, expected finite non-negative times and ≥ 1 thread",
            t.seconds,
            t.mdps_per_second,
            t.threads
        );
    }
    Ok(())
}

/// What one merge input holds, validated: its summary, the rates (and λ*) of each
/// family of its config (in that order), and its counterexamples with their files.
struct Part {
    summary: Summary,
    rates: Vec<Vec<f64>>,
    lambdas: Vec<Vec<f64>>,
    counterexamples: Vec<(Counterexample, Vec<u8>)>,
}

/// The arrays and counterexamples of the output `dir` with the (checked) summary `s`,
/// validated as `stress` writes them: growth rates finite, λ* ≥ 0, +∞ or NaN, the
/// statistics recomputed from them equal to summary.json's, and every counterexample
/// listed in counterexamples/index.json a complete MDP file of the sweep's sizes that
/// diverges at the points and rates listed (the rates of rates-FAMILY.npy).
fn read_part(dir: &Path, s: Summary) -> Result<Part> {
    let c = &s.config;
    let np = c.points.len();
    let [lo, hi] = s.index_range;
    let rows = hi - lo;
    let summary_path = dir.join("summary.json");
    let mut rates_of = Vec::new();
    let mut lambdas_of = Vec::new();
    for (fi, &family) in c.families.iter().enumerate() {
        let rates_path = dir.join(format!("rates-{}.npy", family.name()));
        let rates = read_rates(dir, "rates", family, rows, np)?;
        if let Some((i, v)) = rates.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            bail!(
                "{}: value {v} at row {} (MDP {}), column {} (point {}), expected a finite growth rate",
                rates_path.display(),
                i / np,
                lo + (i / np) as u64,
                i % np,
                c.points[i % np].name
            );
        }
        let lambdas = if c.lambda_star {
            let path = dir.join(format!("lambda-{}.npy", family.name()));
            let l = read_rates(dir, "lambda", family, rows, np)?;
            if let Some((i, v)) = l
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_nan() || *v >= &0.0))
            {
                bail!(
                    "{}: value {v} at row {}, column {} (point {}), expected λ* ≥ 0, inf or NaN",
                    path.display(),
                    i / np,
                    i % np,
                    c.points[i % np].name
                );
            }
            Some(l)
        } else {
            None
        };
        // The statistics of these arrays must be the ones summary.json states.
        let stats = family_stats_with(c, family, lo, &rates, lambdas.as_deref());
        let (mine, theirs) = (
            serde_json::to_value(&stats)?,
            serde_json::to_value(&s.families[fi])?,
        );
        if let Some((field, a, b)) = json_difference(&format!("families[{fi}]"), &theirs, &mine) {
            bail!(
                "{}: field `{field}` is {a}, but the arrays (rates-{}.npy{}) give {b}; the output is corrupted",
                summary_path.display(),
                family.name(),
                if c.lambda_star { ", lambda-*.npy" } else { "" }
            );
        }
        rates_of.push(rates);
        lambdas_of.push(lambdas.unwrap_or_default());
    }
    let cx_dir = dir.join("counterexamples");
    let index = cx_dir.join("index.json");
    let list: Vec<Counterexample> = if index.exists() {
        let text = std::fs::read_to_string(&index)
            .with_context(|| format!("{}: cannot read", index.display()))?;
        serde_json::from_str(&text).with_context(|| {
            format!(
                "{}: not a list of counterexamples (malformed or truncated)",
                index.display()
            )
        })?
    } else {
        Vec::new()
    };
    if list.len() as u64 != s.counterexamples_saved {
        bail!(
            "{}: field `counterexamples_saved` is {}, but {} lists {}",
            summary_path.display(),
            s.counterexamples_saved,
            index.display(),
            list.len()
        );
    }
    let mut counterexamples = Vec::new();
    let mut files = std::collections::HashSet::new();
    for (i, cx) in list.into_iter().enumerate() {
        let at = |field: &str| format!("{}: entry {i}, field `{field}`", index.display());
        let Some(fi) = c.families.iter().position(|f| *f == cx.family) else {
            bail!(
                "{} is {}, not a family of this sweep",
                at("family"),
                cx.family.name()
            );
        };
        if cx.index < lo || cx.index >= hi {
            bail!(
                "{} is {}, outside this output's MDPs {lo}..{hi}",
                at("index"),
                cx.index
            );
        }
        let name = counterexample_name(cx.family, cx.index);
        if cx.file != name {
            bail!("{} is {:?}, expected {name:?}", at("file"), cx.file);
        }
        if !files.insert(name.clone()) {
            bail!("{} is {name:?} a second time", at("file"));
        }
        if cx.points.is_empty() || cx.points.len() != cx.rates.len() {
            bail!(
                "{} has {} points and {} rates, expected as many of each, at least one",
                at("points"),
                cx.points.len(),
                cx.rates.len()
            );
        }
        let row = (cx.index - lo) as usize;
        for (j, (pname, rate)) in cx.points.iter().zip(&cx.rates).enumerate() {
            let Some(col) = c
                .points
                .iter()
                .position(|q| &q.name == pname && !q.is_none())
            else {
                bail!(
                    "{} is {pname:?}, not a normalized point of this sweep",
                    at(&format!("points[{j}]"))
                );
            };
            let want = rates_of[fi][row * np + col];
            if *rate != want
                || crate::linear::solve::verdict_of(want, c.marginal_tol) != Verdict::Diverges
            {
                bail!(
                    "{} is {rate}, but rates-{}.npy has {want} for MDP {} at {pname}, expected the same diverging rate",
                    at(&format!("rates[{j}]")),
                    cx.family.name(),
                    cx.index
                );
            }
        }
        let file = cx_dir.join(&cx.file);
        let mdp = crate::linear::load::load_mdp(&file)?;
        if (mdp.states, mdp.actions, mdp.theta0.len())
            != (c.mdp.states, c.mdp.actions, c.mdp.features)
        {
            bail!(
                "{}: n = {}, A = {}, k = {}, expected the sweep's {}",
                file.display(),
                mdp.states,
                mdp.actions,
                mdp.theta0.len(),
                c.mdp.sizes_text()
            );
        }
        let bytes =
            std::fs::read(&file).with_context(|| format!("{}: cannot read", file.display()))?;
        counterexamples.push((cx, bytes));
    }
    for &family in &c.families {
        let n = counterexamples
            .iter()
            .filter(|(x, _)| x.family == family)
            .count();
        if n > c.max_counterexamples {
            bail!(
                "{}: lists {n} counterexamples of family {}, more than `config.max_counterexamples` = {}",
                index.display(),
                family.name(),
                c.max_counterexamples
            );
        }
    }
    Ok(Part {
        summary: s,
        rates: rates_of,
        lambdas: lambdas_of,
        counterexamples,
    })
}

/// Merge complete outputs of the same settings over disjoint index ranges into `out`
/// (rates, counterexamples, and summary.json last). Every input is validated first, as
/// the sweep would have written it ([`read_part`]); `out` may not be, hold or lie inside
/// an input. Nothing is written unless every input is sound.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<SweepOutput> {
    if dirs.is_empty() {
        bail!("stress merge: no input directories given, expected DIR...");
    }
    crate::io::check_out_dir(out)?;
    crate::io::out_apart_from_inputs(out, dirs)?;
    let mut summaries: Vec<(PathBuf, Summary)> = Vec::new();
    for d in dirs {
        let s = read_summary(d)?;
        if !s.complete {
            bail!(
                "{}: a partial result (covers {} of {} MDPs); finish or rerun it before merging",
                d.join("summary.json").display(),
                s.mdps_covered,
                s.mdps_planned
            );
        }
        check_summary(&d.join("summary.json"), &s)?;
        if let Some((first_dir, first)) = summaries.first() {
            if let Some(diff) = config_difference(&s.config, &first.config) {
                bail!(
                    "{}: {diff} ({}); outputs of different settings cannot be merged",
                    d.join("summary.json").display(),
                    first_dir.display()
                );
            }
        }
        summaries.push((d.clone(), s));
    }
    summaries.sort_by_key(|(_, s)| s.index_range[0]);
    for w in summaries.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if b.1.index_range[0] != a.1.index_range[1] {
            bail!(
                "{}: index range {:?} does not continue {:?} of {}; merged outputs must be disjoint and contiguous",
                b.0.display(),
                b.1.index_range,
                a.1.index_range,
                a.0.display()
            );
        }
    }
    let config = summaries[0].1.config.clone();
    let range = (
        summaries[0].1.index_range[0],
        summaries.last().expect("non-empty").1.index_range[1],
    );
    config
        .check_values("stress merge", range.1 - range.0)
        .map_err(anyhow::Error::msg)?;
    let parts = summaries
        .into_iter()
        .map(|(d, s)| read_part(&d, s))
        .collect::<Result<Vec<Part>>>()?;
    let np = config.points.len();
    // Every input is sound: now write.
    let out = crate::io::create_out_dir(out)?;
    clean_leftovers(&out)?;
    let cx_dir = out.join("counterexamples");
    // An earlier result's counterexamples would mix into this one's.
    if cx_dir.exists() {
        std::fs::remove_dir_all(&cx_dir)
            .with_context(|| format!("{}: cannot remove old results", cx_dir.display()))?;
    }
    let mut stats = Vec::new();
    let mut rates_all = Vec::new();
    let mut index_all: Vec<Counterexample> = Vec::new();
    for (fi, &family) in config.families.iter().enumerate() {
        let mut rates = Vec::new();
        let mut lambdas = Vec::new();
        let mut saved: Vec<Counterexample> = Vec::new();
        for part in &parts {
            rates.extend_from_slice(&part.rates[fi]);
            lambdas.extend_from_slice(&part.lambdas[fi]);
            for (c, bytes) in part
                .counterexamples
                .iter()
                .filter(|(c, _)| c.family == family)
            {
                if saved.len() < config.max_counterexamples {
                    std::fs::create_dir_all(&cx_dir)
                        .with_context(|| format!("{}: cannot create", cx_dir.display()))?;
                    crate::io::write_atomic(&cx_dir.join(&c.file), bytes)?;
                    saved.push(c.clone());
                }
            }
        }
        let rows = rates.len() / np;
        crate::io::write_atomic(
            &out.join(format!("rates-{}.npy", family.name())),
            &rates_npy(rows, np, &rates),
        )?;
        if config.lambda_star {
            crate::io::write_atomic(
                &out.join(format!("lambda-{}.npy", family.name())),
                &rates_npy(rows, np, &lambdas),
            )?;
        }
        let l = config.lambda_star.then_some(&lambdas[..]);
        stats.push((
            family_stats_with(&config, family, range.0, &rates, l),
            saved.len(),
        ));
        index_all.extend(saved);
        rates_all.push((family, rates));
    }
    if !index_all.is_empty() {
        crate::io::write_json(&cx_dir.join("index.json"), &index_all)?;
    }
    let seconds: f64 = parts.iter().map(|p| p.summary.timing.seconds).sum();
    let covered: u64 = stats.iter().map(|(f, _)| f.mdps).sum();
    let timing = Timing {
        seconds,
        mdps_per_second: if seconds > 0.0 {
            covered as f64 / seconds
        } else {
            0.0
        },
        threads: parts
            .iter()
            .map(|p| p.summary.timing.threads)
            .max()
            .unwrap_or(1),
    };
    let planned = (range.1 - range.0) * config.families.len() as u64;
    let summary = build_summary(&config, None, range, &stats, planned, timing);
    crate::io::write_json(&out.join("summary.json"), &summary)?;
    Ok(SweepOutput {
        summary,
        rates: rates_all,
    })
}
