//! The files of a stress output (written as a sweep runs: [`SweepDir`]; the sweep itself
//! is [`crate::run::stress`]), its counterexamples, and merging shard outputs.
//!
//! Files under `DIR` (every one written to a temporary name and renamed):
//! * `summary.json` — [`Summary`], rewritten after every chunk with `mdps_covered`, so an
//!   interrupted sweep leaves a readable partial result; `complete: true` at the end;
//! * `rates-FAMILY.npy` — float64 [MDPs, points], the growth rate per update of MDP
//!   `index_range[0] + row` at point `column` (the order of `config.points`); while the
//!   sweep runs, the finished chunks are `rates-chunks/FAMILY-LO-HI.npy` instead;
//! * `counterexamples/FAMILY-iINDEX.json` — MDP files (the `mdps/` format) of MDPs that
//!   diverge at a normalized point, each read back from its bytes and re-checked with
//!   the config's growth rate ([`SweepConfig::rate`]) before it is kept;
//!   `counterexamples/index.json` lists them;
//! * `stress.png` — divergence fractions per point and family, and growth-rate histograms.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::{
    families::Family,
    summary::{family_stats_with, FamilyStats, Summary, Timing, KIND},
    sweep::SweepConfig,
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

pub fn counterexample_name(family: Family, index: u64) -> String {
    format!("{}-i{}.json", family.name(), index)
}

/// The normalized points (columns of `row`, one MDP's growth rates) where the MDP
/// diverges: the candidates of a counterexample.
pub fn diverging_points(config: &SweepConfig, row: &[f64]) -> Vec<usize> {
    (0..config.points.len())
        .filter(|&p| {
            !config.points[p].is_none()
                && crate::linear::solve::verdict_of(row[p], config.marginal_tol)
                    == Verdict::Diverges
        })
        .collect()
}

/// MDP `index` of `family` as its counterexample file holds it: the MDP and a comment
/// saying where it comes from, where it diverges (`bad`: point columns and their growth
/// rates) and how to draw it. Its bytes: [`counterexample_bytes`].
pub fn counterexample_mdp(
    config: &SweepConfig,
    family: Family,
    index: u64,
    bad: &[(usize, f64)],
) -> crate::linear::mdp::MdpFile {
    let mut mdp = config.spec(family).generate(config.seed, index);
    let at: Vec<String> = bad
        .iter()
        .map(|&(p, rate)| {
            let pt = &config.points[p];
            format!(
                "{} (α = {}, β = {}) with growth rate {:.3e} per update",
                pt.name, pt.alpha, pt.beta, rate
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
    mdp
}

/// The bytes of counterexample `cx`'s file (what [`crate::io::write_json`] writes).
pub fn counterexample_bytes(config: &SweepConfig, cx: &Counterexample) -> Result<Vec<u8>> {
    let bad: Vec<(usize, f64)> = cx
        .points
        .iter()
        .zip(&cx.rates)
        .map(|(name, &rate)| {
            config
                .points
                .iter()
                .position(|q| &q.name == name)
                .map(|p| (p, rate))
                .with_context(|| format!("counterexample {}: no point {name:?}", cx.file))
        })
        .collect::<Result<_>>()?;
    let mdp = counterexample_mdp(config, cx.family, cx.index, &bad);
    let mut bytes = serde_json::to_vec_pretty(&mdp)?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// The counterexamples among MDPs `lo..` of `family` (`rates` row-major, one row per
/// MDP), up to `room` of them: each MDP diverging at a normalized point, its file's
/// bytes read back as the phase-diagram loader reads a file and the divergence
/// confirmed with the config's rate ([`SweepConfig::rate`]) on that reloaded MDP (an MDP the confirmation refutes
/// is no counterexample). Returns each with its file's bytes.
pub fn find_counterexamples(
    config: &SweepConfig,
    family: Family,
    lo: u64,
    rates: &[f64],
    room: usize,
) -> Result<Vec<(Counterexample, Vec<u8>)>> {
    let np = config.points.len();
    let settings = config.solve_settings();
    let mut found = Vec::new();
    for (r, row) in rates.chunks(np).enumerate() {
        if found.len() >= room {
            break;
        }
        let bad = diverging_points(config, row);
        if bad.is_empty() {
            continue;
        }
        let index = lo + r as u64;
        let cx = Counterexample {
            file: counterexample_name(family, index),
            family,
            index,
            points: bad.iter().map(|&p| config.points[p].name.clone()).collect(),
            rates: bad.iter().map(|&p| row[p]).collect(),
        };
        let bytes = counterexample_bytes(config, &cx)?;
        // Reload the file's bytes as `load_mdp` reads a file, and confirm.
        let named = |e: String| anyhow::anyhow!("counterexamples/{}: {e}", cx.file);
        let mdp: crate::linear::mdp::MdpFile =
            serde_json::from_slice(&bytes).map_err(|e| named(e.to_string()))?;
        mdp.validate().map_err(|e| named(e.to_string()))?;
        let problem = config.problems(&mdp).map_err(named)?.0;
        let confirmed = bad.iter().all(|&p| {
            let pt = &config.points[p];
            config.rate(&problem, pt.alpha, pt.beta, &settings).2 == Verdict::Diverges
        });
        if confirmed {
            found.push((cx, bytes));
        }
    }
    Ok(found)
}

/// The summary of a sweep over MDPs `range` of every family of `config` (the families
/// run so far: `fams`, each with the number of counterexamples it saved).
pub fn build_summary(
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
        sampled: None,
        timing,
        crossnorm_version: env!("CARGO_PKG_VERSION").into(),
    }
}

fn rates_npy(rows: usize, cols: usize, rates: &[f64]) -> Vec<u8> {
    crate::io::npy_f64_2d(rows, cols, rates)
}

/// What a merge produced: the summary as written to summary.json, and the growth rates
/// of every family (row-major, one row per MDP, one column per point) for the caller to
/// draw.
pub struct SweepOutput {
    pub summary: Summary,
    pub rates: Vec<(Family, Vec<f64>)>,
}

/// Where a sweep writes while it runs ([`SweepDir::create`]), chunk by chunk, so that an
/// interrupted sweep leaves a readable partial result; [`SweepDir::finish`] consolidates.
pub struct SweepDir {
    out: PathBuf,
}

impl SweepDir {
    /// `out` (created if absent) made ready for a sweep: what a killed run left
    /// (temporaries, chunks) and a previous run's counterexamples removed, so none of
    /// them mixes into this run's results.
    pub fn create(out: &Path) -> Result<SweepDir> {
        let out = crate::io::create_out_dir(out)?;
        clean_leftovers(&out)?;
        let cx_dir = out.join("counterexamples");
        if cx_dir.exists() {
            std::fs::remove_dir_all(&cx_dir)
                .with_context(|| format!("{}: cannot remove old results", cx_dir.display()))?;
        }
        let chunks = out.join("rates-chunks");
        std::fs::create_dir_all(&chunks)
            .with_context(|| format!("{}: cannot create", chunks.display()))?;
        Ok(SweepDir { out })
    }

    pub fn path(&self) -> &Path {
        &self.out
    }

    /// One evaluated chunk, MDPs `lo..hi` of `family`: its rates (and λ*) as
    /// `rates-chunks/FAMILY-LO-HI.npy` (`lambda-FAMILY-LO-HI.npy`).
    pub fn chunk(
        &self,
        family: Family,
        (lo, hi): (u64, u64),
        np: usize,
        rates: &[f64],
        lambdas: Option<&[f64]>,
    ) -> Result<()> {
        let chunks = self.out.join("rates-chunks");
        let rows = (hi - lo) as usize;
        crate::io::write_atomic(
            &chunks.join(format!("{}-{:012}-{:012}.npy", family.name(), lo, hi)),
            &rates_npy(rows, np, rates),
        )?;
        if let Some(l) = lambdas {
            crate::io::write_atomic(
                &chunks.join(format!(
                    "lambda-{}-{:012}-{:012}.npy",
                    family.name(),
                    lo,
                    hi
                )),
                &rates_npy(rows, np, l),
            )?;
        }
        Ok(())
    }

    /// Counterexample files, into `counterexamples/`.
    pub fn counterexamples(&self, files: &[(Counterexample, Vec<u8>)]) -> Result<()> {
        let dir = self.out.join("counterexamples");
        for (cx, bytes) in files {
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("{}: cannot create directory", dir.display()))?;
            crate::io::write_atomic(&dir.join(&cx.file), bytes)?;
        }
        Ok(())
    }

    /// counterexamples/index.json (when any is saved) and summary.json of what is done
    /// so far.
    pub fn progress(&self, saved: &[&Counterexample], summary: &Summary) -> Result<()> {
        if !saved.is_empty() {
            crate::io::write_json(&self.out.join("counterexamples").join("index.json"), &saved)?;
        }
        crate::io::write_json(&self.out.join("summary.json"), summary)
    }

    /// The finished sweep: rates-FAMILY.npy (and lambda-FAMILY.npy) of every family
    /// (`np` points), index.json and the complete summary.json, then the chunks removed.
    pub fn finish(
        self,
        np: usize,
        rates: &[(Family, Vec<f64>)],
        lambdas: Option<&[(Family, Vec<f64>)]>,
        saved: &[&Counterexample],
        summary: &Summary,
    ) -> Result<()> {
        for (family, r) in rates {
            crate::io::write_atomic(
                &self.out.join(format!("rates-{}.npy", family.name())),
                &rates_npy(r.len() / np, np, r),
            )?;
            if let Some((_, l)) = lambdas.and_then(|l| l.iter().find(|(f, _)| f == family)) {
                crate::io::write_atomic(
                    &self.out.join(format!("lambda-{}.npy", family.name())),
                    &rates_npy(l.len() / np, np, l),
                )?;
            }
        }
        self.progress(saved, summary)?;
        let chunks = self.out.join("rates-chunks");
        std::fs::remove_dir_all(&chunks)
            .with_context(|| format!("{}: cannot remove", chunks.display()))
    }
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
    let time_ok = |x: f64| x.is_finite() && x >= 0.0;
    if !time_ok(t.seconds) || !time_ok(t.mdps_per_second) || t.threads == 0 {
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
        if s.config.sampled.is_some() {
            bail!(
                "{}: a sampled sweep (--sampled), which is run whole, never sharded: nothing to merge",
                d.join("summary.json").display()
            );
        }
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
