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
use crate::linear::{growth_rate, Verdict};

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
            ))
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
            growth_rate(&problem, pt.alpha, pt.beta, &settings).2 == Verdict::Diverges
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
    // A previous run's leftovers would mix into this one's results.
    for stale in [&chunks_dir, &cx_dir] {
        if stale.exists() {
            std::fs::remove_dir_all(stale)
                .with_context(|| format!("{}: cannot remove old results", stale.display()))?;
        }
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

/// Merge complete outputs of the same settings over disjoint index ranges into `out`
/// (rates, counterexamples, and summary.json last).
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<SweepOutput> {
    if dirs.is_empty() {
        bail!("stress merge: no input directories given, expected DIR...");
    }
    crate::io::check_out_dir(out)?;
    let mut parts: Vec<(PathBuf, Summary)> = Vec::new();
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
        if let Some((first_dir, first)) = parts.first() {
            if let Some(diff) = config_difference(&s.config, &first.config) {
                bail!(
                    "{}: {diff} ({}); outputs of different settings cannot be merged",
                    d.join("summary.json").display(),
                    first_dir.display()
                );
            }
        }
        parts.push((d.clone(), s));
    }
    parts.sort_by_key(|(_, s)| s.index_range[0]);
    for w in parts.windows(2) {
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
    let config = parts[0].1.config.clone();
    let range = (
        parts[0].1.index_range[0],
        parts.last().expect("non-empty").1.index_range[1],
    );
    let np = config.points.len();
    let out = crate::io::create_out_dir(out)?;
    let cx_dir = out.join("counterexamples");
    let mut stats = Vec::new();
    let mut rates_all = Vec::new();
    let mut index_all: Vec<Counterexample> = Vec::new();
    for &family in &config.families {
        let mut rates = Vec::new();
        let mut lambdas = Vec::new();
        let mut saved: Vec<Counterexample> = Vec::new();
        for (dir, s) in &parts {
            let rows = s.index_range[1] - s.index_range[0];
            rates.extend(read_rates(dir, "rates", family, rows, np)?);
            if config.lambda_star {
                lambdas.extend(read_rates(dir, "lambda", family, rows, np)?);
            }
            let index = dir.join("counterexamples").join("index.json");
            if index.exists() {
                let text = std::fs::read_to_string(&index)
                    .with_context(|| format!("{}: cannot read", index.display()))?;
                let list: Vec<Counterexample> = serde_json::from_str(&text)
                    .with_context(|| format!("{}: malformed", index.display()))?;
                for c in list.into_iter().filter(|c| c.family == family) {
                    if saved.len() < config.max_counterexamples {
                        std::fs::create_dir_all(&cx_dir)
                            .with_context(|| format!("{}: cannot create", cx_dir.display()))?;
                        let src = dir.join("counterexamples").join(&c.file);
                        let bytes = std::fs::read(&src)
                            .with_context(|| format!("{}: cannot read", src.display()))?;
                        crate::io::write_atomic(&cx_dir.join(&c.file), &bytes)?;
                        saved.push(c);
                    }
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
    let seconds: f64 = parts.iter().map(|(_, s)| s.timing.seconds).sum();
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
            .map(|(_, s)| s.timing.threads)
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
