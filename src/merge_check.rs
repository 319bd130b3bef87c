//! What `phase-diagram merge` checks before it writes anything: that `--out` is apart
//! from its inputs ([`crate::io::out_apart_from_inputs`], shared with every merge) and
//! that each tile is what `phase-diagram --tile` writes. `stress merge` validates its shards in [`crate::stress::run`].
//!
//! A merge reads its inputs whole, validates each as its writer would have written it
//! (JSON complete and of the right schema, arrays of the stated shapes, finite where the
//! writer writes finite values, verdicts and counts consistent with the values) and
//! only then creates `--out`: a corrupted input is a one-line error naming the file,
//! the field and the value, and leaves nothing behind.
use std::path::{Path, PathBuf};

pub use crate::io::{check_npy_size, out_apart_from_inputs};

use anyhow::{bail, Context, Result};
use serde_json::Value;

use crate::linear::{solve::verdict_of, Verdict};

/// Before `phase-diagram merge` reads its tiles: `--out` apart from them, every tile
/// valid ([`check_tile`]) and problem.json the same in all of them; then the
/// temporaries a killed earlier merge left in `--out` are removed.
pub fn prepare_tile_merge(dirs: &[PathBuf], out: &Path) -> Result<()> {
    out_apart_from_inputs(out, dirs)?;
    let mut first: Option<(PathBuf, Vec<u8>)> = None;
    for d in dirs {
        check_tile(d)?;
        let p = d.join("problem.json");
        let bytes = std::fs::read(&p).with_context(|| format!("{}: cannot read", p.display()))?;
        match &first {
            None => {
                crate::linear::load::load_file(&p)?;
                first = Some((p, bytes));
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
    }
    crate::io::remove_stale_temps(out);
    Ok(())
}

/// Field getters of a summary.json that name the file, the field and the value.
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

/// One output of `phase-diagram --tile I/N`, as that run writes it: summary.json
/// complete with every field the merge uses (of the right type and range), the tile's
/// rows within `tile.beta_all` and its `beta` those rows; grid.npy, rate.npy and
/// pixels.npy of the tile's shape, ln V̄ finite (+∞ allowed for `iterate`), rates finite,
/// each pixel's verdict the one its rate gives, and the verdict counts those of
/// summary.json; lambda_star.npy ≥ 0, +∞ or NaN and contraction.npy 0 or 1 where present.
pub fn check_tile(dir: &Path) -> Result<()> {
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
    let axes = crate::linear::ParamAxes::from_summary(v.get("axes"))
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let on_axis = |p: crate::linear::Param| axes.as_ref().is_some_and(|a| a.has(p));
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
    let beta = if axes.is_some() {
        Vec::new()
    } else {
        f.finite_list("beta")?
    };
    if f.uint("iters")? == 0 {
        return Err(f.bad("iters", "at least 1"));
    }
    if on_axis(crate::linear::Param::Eta) {
        f.finite_list("eta")?;
    } else {
        f.num(
            "eta",
            |x| x.is_finite() && x > 0.0,
            "a finite step size > 0",
        )?;
    }
    if on_axis(crate::linear::Param::Gamma) {
        f.finite_list("gamma")?;
    } else {
        f.num(
            "gamma",
            |x| (0.0..=1.0).contains(&x),
            "a discount in [0, 1]",
        )?;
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
    if !v["points"].is_array() {
        return Err(f.bad("points", "a list of solved points"));
    }
    if !on_axis(crate::linear::Param::L2) {
        crate::phase_diagram::variant_of(&v, &file)?
            .validate()
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    }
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
            return Err(f.bad("tile.beta_all", "the values of the second axis (`axes[1].values`)"));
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
    let px = read_array(dir, "pixels.npy", [nb * na, 3])?;
    check_values(
        dir,
        "pixels.npy",
        &px,
        3,
        |x| !x.is_nan(),
        "a number (raw rate, floor, verdict code), not NaN",
    )?;
    let mut counts = [0u64; 3];
    for (j, r) in rate.iter().enumerate() {
        let code = px[j * 3 + 2];
        let want = match verdict_of(*r, tol) {
            Verdict::Converges => 0,
            Verdict::Diverges => 1,
            Verdict::Marginal => 2,
        };
        if code != want as f64 {
            bail!(
                "{}: value {code} at row {j}, column 2 (the verdict code), but rate.npy's {r} at row {}, column {} gives {want}",
                dir.join("pixels.npy").display(),
                j / na,
                j % na
            );
        }
        counts[want] += 1;
    }
    for (key, n) in ["converging", "diverging", "marginal"].iter().zip(counts) {
        if f.uint(key)? != n {
            return Err(f.bad(key, &format!("{n}, the count of pixels.npy's verdicts")));
        }
    }
    if dir.join("lambda_star.npy").is_file() {
        let l = read_array(dir, "lambda_star.npy", [nb, na])?;
        check_values(
            dir,
            "lambda_star.npy",
            &l,
            na,
            |x| x.is_nan() || x >= 0.0,
            "λ* ≥ 0, inf or NaN",
        )?;
    }
    if dir.join("contraction.npy").is_file() {
        let c = read_array(dir, "contraction.npy", [nb, na])?;
        check_values(
            dir,
            "contraction.npy",
            &c,
            na,
            |x| x == 0.0 || x == 1.0,
            "0 or 1",
        )?;
    }
    Ok(())
}
