//! `phase-diagram merge` as a typed job: the N outputs of `phase-diagram --tile I/N`
//! read into [`PhaseSummary`]s and arrays, validated, and joined into the files of one
//! run (the very same arrays: every pixel was solved alone, from the same α and β).
//!
//! ```text
//! let request = MergeRequest { dirs };
//! let merged = request.execute()?;   // reads and validates every tile: no writing
//! merged.write(out)?;                // the run directory, all at once
//! ```
//!
//! [`merge`] is the command: `--out` checked apart from the tiles, then both steps.
//!
//! Each tile is validated as its writer would have written it before anything is
//! written: summary.json complete and of the right schema (the one-line error names the
//! file, the field and the value), arrays of the stated shapes, finite where the writer
//! writes finite values, verdicts and counts consistent with the values.
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::io::{check_npy_size, out_apart_from_inputs};
use crate::linear::{solve::verdict_of, GridResult, Param, PixelResult, Verdict};
use crate::phase_diagram::{
    verdict_code, verdict_from_code, write_run, AlgorithmSummary, AxisSummary, ContractionSummary,
    Extras, LambdaStarSummary, ParamValue, PhaseSummary, PointSummary, RunMeta,
};

/// Field getters of a summary.json's JSON that name the file, the field and the value
/// (before it is read into a [`PhaseSummary`], so that a field of the wrong type or
/// range is reported by name).
struct Fields<'a> {
    file: &'a Path,
    v: &'a Value,
}

impl Fields<'_> {
    fn get(&self, key: &str) -> &Value {
        match key.split_once('.') {
            Some((a, b)) => &self.v[a][b],
            None => &self.v[key],
        }
    }

    fn bad(&self, key: &str, expected: &str) -> anyhow::Error {
        let value = self.get(key);
        let shown = if value.is_null() {
            "missing".to_string()
        } else {
            let t = value.to_string();
            if t.chars().count() > 80 {
                format!("{}…", t.chars().take(80).collect::<String>())
            } else {
                t
            }
        };
        anyhow::anyhow!(
            "{}: field `{key}` is {shown}, expected {expected}",
            self.file.display()
        )
    }

    fn uint(&self, key: &str) -> Result<u64> {
        self.get(key)
            .as_u64()
            .ok_or_else(|| self.bad(key, "a non-negative integer"))
    }

    fn num(&self, key: &str, ok: impl Fn(f64) -> bool, expected: &str) -> Result<f64> {
        match self.get(key).as_f64() {
            Some(x) if ok(x) => Ok(x),
            _ => Err(self.bad(key, expected)),
        }
    }

    fn finite_list(&self, key: &str) -> Result<Vec<f64>> {
        let bad = || self.bad(key, "a list of finite numbers");
        self.get(key)
            .as_array()
            .ok_or_else(bad)?
            .iter()
            .map(|x| x.as_f64().filter(|f| f.is_finite()).ok_or_else(bad))
            .collect()
    }

    /// `value` (the field `key`, or a part of it) as a `T`; serde's reason in the error.
    fn typed<T: DeserializeOwned>(&self, key: &str, value: &Value, expected: &str) -> Result<T> {
        serde_json::from_value(value.clone()).map_err(|e| {
            let shown = value.to_string();
            let shown = if shown.chars().count() > 80 {
                format!("{}…", shown.chars().take(80).collect::<String>())
            } else {
                shown
            };
            anyhow::anyhow!(
                "{}: field `{key}` is {shown}, expected {expected} ({e})",
                self.file.display()
            )
        })
    }

    /// An optional field: absent or null is None.
    fn optional<T: DeserializeOwned>(&self, key: &str, expected: &str) -> Result<Option<T>> {
        match self.get(key) {
            Value::Null => Ok(None),
            v => self.typed(key, v, expected).map(Some),
        }
    }
}

/// A float64 2-D array of `shape`, read from `dir/name`.
fn read_array(dir: &Path, name: &str, shape: [usize; 2]) -> Result<Vec<f64>> {
    let p = dir.join(name);
    check_npy_size(&p, shape[0] as u64, shape[1] as u64)?;
    let a: ndarray::Array2<f64> = ndarray_npy::read_npy(&p)
        .with_context(|| format!("{}: cannot read as a float64 2-D .npy array", p.display()))?;
    if a.shape() != shape {
        bail!(
            "{}: shape {:?}, expected {shape:?} as its summary.json says",
            p.display(),
            a.shape()
        );
    }
    Ok(a.iter().copied().collect())
}

/// The first value of `values` (row-major, `cols` columns) that `ok` refuses, as
/// "FILE: value V at row R, column C, expected WHAT".
fn check_values(
    dir: &Path,
    name: &str,
    values: &[f64],
    cols: usize,
    ok: impl Fn(f64) -> bool,
    expected: &str,
) -> Result<()> {
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !ok(**v)) {
        bail!(
            "{}: value {v} at row {}, column {}, expected {expected}",
            dir.join(name).display(),
            i / cols,
            i % cols
        );
    }
    Ok(())
}

/// One output of `phase-diagram --tile I/N`, read and validated ([`read_tile`]).
#[derive(Clone, Debug)]
pub struct TileInput {
    pub dir: PathBuf,
    /// Its summary.json; `tile` is always present.
    pub summary: PhaseSummary,
    /// grid.npy, rate.npy (row-major, the tile's rows × α) and pixels.npy (per pixel
    /// raw rate, floor, verdict code).
    pub grid: Vec<f64>,
    pub rate: Vec<f64>,
    pub pixels: Vec<f64>,
    /// lambda_star.npy and contraction.npy where the tile has them.
    pub lambda_star: Option<Vec<f64>>,
    pub contraction: Option<Vec<f64>>,
}

impl TileInput {
    fn file(&self) -> PathBuf {
        self.dir.join("summary.json")
    }

    fn tile(&self) -> &crate::phase_diagram::TileSummary {
        self.summary
            .tile
            .as_ref()
            .expect("read_tile requires `tile`")
    }
}

/// Read one output of `phase-diagram --tile I/N`, as that run writes it: summary.json
/// complete with every field (of the right type and range), the tile's rows within
/// `tile.beta_all` and its `beta` those rows; grid.npy, rate.npy and pixels.npy of the
/// tile's shape, ln V̄ finite (+∞ allowed for `iterate`), rates finite, each pixel's
/// verdict the one its rate gives, and the verdict counts those of summary.json;
/// lambda_star.npy ≥ 0, +∞ or NaN and contraction.npy 0 or 1 where present.
pub fn read_tile(dir: &Path) -> Result<TileInput> {
    let file = dir.join("summary.json");
    let bytes = std::fs::read(&file).with_context(|| {
        format!(
            "{}: cannot read (not a finished phase-diagram tile)",
            file.display()
        )
    })?;
    let v: Value = serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: not valid JSON (truncated?)", file.display()))?;
    let f = Fields { file: &file, v: &v };
    if !v.is_object() {
        bail!(
            "{}: not a JSON object, expected a phase-diagram summary",
            file.display()
        );
    }
    if !v.get("tile").is_some_and(|t| t.is_object()) {
        bail!(
            "{}: field `tile` is missing; not the output of `phase-diagram --tile I/N`",
            file.display()
        );
    }
    if !v["problem"].is_string() {
        return Err(f.bad("problem", "the problem's name"));
    }
    let features = f.uint("features")?;
    if features == 0 {
        return Err(f.bad("features", "at least 1"));
    }
    if f.uint("inert_features")? > features {
        return Err(f.bad("inert_features", "at most `features`"));
    }
    if !(v["rows"].is_null() || v["rows"].is_u64()) {
        return Err(f.bad("rows", "null or a non-negative integer"));
    }
    // A grid over two other parameters: its columns and rows are `axes`, and a
    // parameter on an axis holds the axis's values in place of one number.
    let axes_entries = f.optional::<Vec<AxisSummary>>("axes", "the grid's two axes")?;
    let axes = axes_entries
        .as_deref()
        .map(AxisSummary::axes)
        .transpose()
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let on_axis = |p: Param| axes.as_ref().is_some_and(|a| a.has(p));
    let alpha = match &axes {
        Some(a) => a.x_values.clone(),
        None => f.finite_list("alpha")?,
    };
    if alpha.is_empty() || alpha.len() > crate::limits::MAX_AXIS_POINTS {
        return Err(f.bad(
            "alpha",
            &format!("1 to {} α values", crate::limits::MAX_AXIS_POINTS),
        ));
    }
    let beta = match &axes {
        Some(_) => Vec::new(),
        None => f.finite_list("beta")?,
    };
    if f.uint("iters")? == 0 {
        return Err(f.bad("iters", "at least 1"));
    }
    if on_axis(Param::Eta) {
        f.finite_list("eta")?;
    } else {
        f.num(
            "eta",
            |x| x.is_finite() && x > 0.0,
            "a finite step size > 0",
        )?;
    }
    if on_axis(Param::Gamma) {
        f.finite_list("gamma")?;
    } else {
        f.num(
            "gamma",
            |x| (0.0..=1.0).contains(&x),
            "a discount in [0, 1]",
        )?;
    }
    for p in [Param::Alpha, Param::Beta] {
        if axes.is_some() && !on_axis(p) {
            f.num(
                p.name(),
                f64::is_finite,
                "a finite number (the fixed value)",
            )?;
        }
    }
    let iterate = match v["method"].as_str() {
        Some("power") => false,
        Some("iterate") => true,
        _ => return Err(f.bad("method", "\"power\" or \"iterate\"")),
    };
    let tol = f.num(
        "marginal_tol",
        |x| x.is_finite() && x >= 0.0,
        "a finite number ≥ 0",
    )?;
    f.num("vmax", f64::is_finite, "a finite number")?;
    f.num(
        "solve_seconds",
        |x| x.is_finite() && x >= 0.0,
        "a finite number of seconds ≥ 0",
    )?;
    f.uint("threads")?;
    f.uint("below_floor")?;
    if !(v["floor"].is_null() || v["floor"].is_number()) {
        return Err(f.bad("floor", "a number (null where not finite)"));
    }
    if !v["crossnorm_version"].is_string() {
        return Err(f.bad("crossnorm_version", "the writer's version"));
    }
    let Some(points) = v["points"].as_array() else {
        return Err(f.bad("points", "a list of solved points"));
    };
    for (i, p) in points.iter().enumerate() {
        f.typed::<PointSummary>(&format!("points[{i}]"), p, "a solved point")?;
    }
    f.optional::<LambdaStarSummary>("lambda_star", "the λ* counts")?;
    f.optional::<ContractionSummary>("contraction", "the contraction counts")?;
    // The variant: each field alone, so that the error names it.
    f.optional::<crate::linear::Scale>("scale", "a --scale value")?;
    f.optional::<crate::linear::FeatureNorm>("feature_norm", "a --feature-norm value")?;
    f.optional::<f64>("norm_eps", "a number")?;
    f.optional::<ParamValue>("l2", "a number, or the values of the ℓ2 axis")?;
    f.optional::<AlgorithmSummary>("algorithm", "an algorithm's record")?;
    let (index, count) = (f.uint("tile.index")?, f.uint("tile.count")?);
    if count == 0 || index >= count {
        return Err(f.bad(
            "tile.index",
            &format!("an index below `tile.count` ({count})"),
        ));
    }
    let beta_all = f.finite_list("tile.beta_all")?;
    let rows = v["tile"]["rows"].as_array().and_then(|r| match r[..] {
        [ref a, ref b] => a.as_u64().zip(b.as_u64()),
        _ => None,
    });
    let (lo, hi) = match rows {
        Some((lo, hi)) if lo < hi && hi as usize <= beta_all.len() => (lo as usize, hi as usize),
        _ => {
            return Err(f.bad(
                "tile.rows",
                &format!(
                    "[LO, HI] with LO < HI ≤ {} (the β rows of `tile.beta_all`)",
                    beta_all.len()
                ),
            ))
        }
    };
    match &axes {
        Some(a) if a.y_values != beta_all => {
            return Err(f.bad(
                "tile.beta_all",
                "the values of the second axis (`axes[1].values`)",
            ));
        }
        Some(_) => {}
        None if beta != beta_all[lo..hi] => {
            return Err(f.bad(
                "beta",
                &format!("the β values of rows {lo}..{hi} of `tile.beta_all`"),
            ));
        }
        None => {}
    }
    // Every field has been checked: the typed summary.
    let summary: PhaseSummary = serde_json::from_value(v.clone())
        .with_context(|| format!("{}: not a phase-diagram summary", file.display()))?;
    summary
        .variant()
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    summary
        .algorithm()
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;

    let (nb, na) = (hi - lo, alpha.len());
    let grid = read_array(dir, "grid.npy", [nb, na])?;
    let (ln_ok, ln_expected) = if iterate {
        (
            (|x: f64| x.is_finite() || x == f64::INFINITY) as fn(f64) -> bool,
            "a finite ln V̄ or +inf (method iterate)",
        )
    } else {
        (
            f64::is_finite as fn(f64) -> bool,
            "a finite ln V̄ (method power)",
        )
    };
    check_values(dir, "grid.npy", &grid, na, ln_ok, ln_expected)?;
    let rate = read_array(dir, "rate.npy", [nb, na])?;
    check_values(
        dir,
        "rate.npy",
        &rate,
        na,
        f64::is_finite,
        "a finite growth rate",
    )?;
    let pixels = read_array(dir, "pixels.npy", [nb * na, 3])?;
    check_values(
        dir,
        "pixels.npy",
        &pixels,
        3,
        |x| !x.is_nan(),
        "a number (raw rate, floor, verdict code), not NaN",
    )?;
    let mut counts = [0usize; 3];
    for (j, r) in rate.iter().enumerate() {
        let code = pixels[j * 3 + 2];
        let want = verdict_code(verdict_of(*r, tol));
        if code != f64::from(want) {
            bail!(
                "{}: value {code} at row {j}, column 2 (the verdict code), but rate.npy's {r} at row {}, column {} gives {want}",
                dir.join("pixels.npy").display(),
                j / na,
                j % na
            );
        }
        counts[usize::from(want)] += 1;
    }
    for (key, verdict, stated) in [
        ("converging", Verdict::Converges, summary.converging),
        ("diverging", Verdict::Diverges, summary.diverging),
        ("marginal", Verdict::Marginal, summary.marginal),
    ] {
        let n = counts[usize::from(verdict_code(verdict))];
        if stated != n {
            return Err(f.bad(key, &format!("{n}, the count of pixels.npy's verdicts")));
        }
    }
    let lambda_star = match dir.join("lambda_star.npy").is_file() {
        false => None,
        true => {
            let l = read_array(dir, "lambda_star.npy", [nb, na])?;
            check_values(
                dir,
                "lambda_star.npy",
                &l,
                na,
                |x| x.is_nan() || x >= 0.0,
                "λ* ≥ 0, inf or NaN",
            )?;
            Some(l)
        }
    };
    let contraction = match dir.join("contraction.npy").is_file() {
        false => None,
        true => {
            let c = read_array(dir, "contraction.npy", [nb, na])?;
            check_values(
                dir,
                "contraction.npy",
                &c,
                na,
                |x| x == 0.0 || x == 1.0,
                "0 or 1",
            )?;
            Some(c)
        }
    };
    Ok(TileInput {
        dir: dir.to_path_buf(),
        summary,
        grid,
        rate,
        pixels,
        lambda_star,
        contraction,
    })
}

/// A `phase-diagram merge` job: the tiles' directories (any order, each tile once).
#[derive(Clone, Debug)]
pub struct MergeRequest {
    pub dirs: Vec<PathBuf>,
}

/// The merged diagram: everything the run directory holds, in memory.
pub struct MergedDiagram {
    pub result: GridResult,
    pub extras: Extras,
    pub meta: RunMeta,
    /// summary.json: the tiles' settings, counts, floor and points of the whole grid,
    /// `solve_seconds` summed, `threads` the largest, `tiles` their number.
    pub summary: PhaseSummary,
    /// problem.json, the same bytes in every tile.
    pub problem_json: Vec<u8>,
}

impl MergeRequest {
    /// Read and validate every tile ([`read_tile`]; problem.json loadable and the same in
    /// all of them; the same settings; each tile of the count once, rows contiguous) and
    /// join them. Nothing is written.
    pub fn execute(&self) -> Result<MergedDiagram> {
        let Some(first_dir) = self.dirs.first() else {
            bail!("phase-diagram merge: no tile directories given, expected DIR...");
        };
        let mut tiles: Vec<TileInput> = Vec::with_capacity(self.dirs.len());
        let mut problem_json: Option<(PathBuf, Vec<u8>)> = None;
        let mut problem_gamma = 0.0;
        for d in &self.dirs {
            let tile = read_tile(d)?;
            let p = d.join("problem.json");
            let bytes =
                std::fs::read(&p).with_context(|| format!("{}: cannot read", p.display()))?;
            match &problem_json {
                None => {
                    problem_gamma = crate::linear::load::load_file(&p)?.gamma;
                    problem_json = Some((p, bytes));
                }
                Some((p0, b0)) => {
                    if &bytes != b0 {
                        bail!(
                            "{}: differs from {}; tiles of one diagram share their problem",
                            p.display(),
                            p0.display()
                        );
                    }
                }
            }
            tiles.push(tile);
        }
        // The first tile given decides the settings, and which extras every tile has.
        let first = &tiles[0];
        for t in &tiles[1..] {
            if let Some((key, here, there)) = t.summary.tile_difference(&first.summary) {
                bail!(
                    "{}: field `{key}` is {here} but {there} in {}; tiles of different diagrams cannot be merged",
                    t.file().display(),
                    first.file().display()
                );
            }
            for (name, present, first_present) in [
                (
                    "lambda_star.npy",
                    t.lambda_star.is_some(),
                    first.lambda_star.is_some(),
                ),
                (
                    "contraction.npy",
                    t.contraction.is_some(),
                    first.contraction.is_some(),
                ),
            ] {
                if present != first_present {
                    bail!(
                        "{}: {} in this tile but {} in {}; tiles of different diagrams cannot be merged",
                        t.dir.join(name).display(),
                        if first_present { "missing" } else { "present" },
                        if first_present { "present" } else { "absent" },
                        first_dir.display()
                    );
                }
            }
        }
        let s0 = first.summary.clone();
        let t0 = first.tile().clone();
        let count = t0.count;
        let mut order: Vec<&TileInput> = tiles.iter().collect();
        order.sort_by_key(|t| t.tile().index);
        let indices: Vec<usize> = order.iter().map(|t| t.tile().index).collect();
        if indices != (0..count).collect::<Vec<_>>() {
            bail!(
                "{}: field `tile.count` is {count}, but the tiles given have indices {indices:?}; expected each of 0..{count} once",
                first.file().display()
            );
        }
        // The columns: α, or the first axis of a grid over other parameters; the rows:
        // β or the second axis, whole.
        let (alpha, beta) = (s0.columns(), t0.beta_all.clone());
        let na = alpha.len();
        let mut pixels = Vec::with_capacity(na * beta.len());
        let (mut lambda_star, mut contraction) = (Vec::new(), Vec::new());
        let (mut solve_seconds, mut threads, mut next_row) = (0.0, 0, 0);
        for t in &order {
            let [lo, hi] = t.tile().rows;
            if lo != next_row {
                bail!(
                    "{}: field `tile.rows` is [{lo},{hi}], expected to start at row {next_row}",
                    t.file().display()
                );
            }
            next_row = hi;
            for (j, (g, r)) in t.grid.iter().zip(&t.rate).enumerate() {
                let code = t.pixels[j * 3 + 2];
                let verdict = verdict_from_code(code).with_context(|| {
                    format!(
                        "{}: row {j}: verdict code {code} is not 0, 1 or 2",
                        t.dir.join("pixels.npy").display()
                    )
                })?;
                pixels.push(PixelResult {
                    ln_vbar: *g,
                    rate: *r,
                    raw_rate: t.pixels[j * 3],
                    floor: t.pixels[j * 3 + 1],
                    verdict,
                });
            }
            lambda_star.extend(t.lambda_star.iter().flatten());
            contraction.extend(t.contraction.iter().flatten().map(|v| *v == 1.0));
            solve_seconds += t.summary.solve_seconds;
            threads = threads.max(t.summary.threads);
        }
        if next_row != beta.len() {
            bail!(
                "{}: the tiles cover β rows 0..{next_row} of {}",
                first_dir.display(),
                beta.len()
            );
        }
        let result = GridResult {
            alpha,
            beta,
            pixels,
            inert_features: s0.inert_features,
        };
        let extras = Extras {
            lambda_star: first.lambda_star.is_some().then_some(lambda_star),
            contraction: first.contraction.is_some().then_some(contraction),
        };
        let meta = s0
            .meta(problem_gamma)
            .map_err(|e| anyhow::anyhow!("{}: {e}", first.file().display()))?;
        let mut summary = PhaseSummary::new(&meta, &result, solve_seconds, threads);
        extras.summarize(&result, &mut summary);
        summary.tiles = Some(count);
        let (_, problem_json) = problem_json.expect("one tile at least");
        Ok(MergedDiagram {
            result,
            extras,
            meta,
            summary,
            problem_json,
        })
    }
}

impl MergedDiagram {
    /// Write the run directory `out` (created if absent), staged and published at once as
    /// a run's ([`write_run`]).
    pub fn write(&self, out: &Path) -> Result<()> {
        write_run(
            out,
            &self.result,
            &self.problem_json,
            &self.meta,
            &self.extras,
            &self.summary,
        )
    }
}

/// `phase-diagram merge DIR... --out OUT`: `out` a new place apart from every tile, every
/// tile validated before anything is written, then the merged run directory. The
/// temporaries a killed earlier merge left in `out` are removed.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(MergedDiagram, PathBuf)> {
    crate::io::check_out_dir(out)?;
    out_apart_from_inputs(out, dirs)?;
    let merged = MergeRequest {
        dirs: dirs.to_vec(),
    }
    .execute()?;
    crate::io::remove_stale_temps(out);
    let out = crate::io::create_out_dir(out)?;
    merged.write(&out)?;
    Ok((merged, out))
}
