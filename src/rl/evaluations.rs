//! `evaluations.csv` of a run directory: `step,mean_return,std_return`, one row per
//! evaluation. [`format`] is what `train` writes and [`read`] the one reader of it
//! (`report`, `plot curves`, `sweep collect`), so every command accepts and refuses the
//! same files.
//!
//! Columns are found by their header names (any order; further columns are ignored);
//! `step` and `mean_return` must be there. A file is refused (the message names it, the
//! line and the value) unless it has at least one row, every row has the header's
//! number of fields, the first evaluation is at step 0, the steps increase strictly
//! (no duplicates) and every return is finite.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context, Result};

/// The file's name in a run directory.
pub const FILE: &str = "evaluations.csv";

/// The header `train` writes.
pub const HEADER: &str = "step,mean_return,std_return";

/// The text of `evaluations.csv` for these (step, mean, std) rows.
pub fn format(evals: &[(usize, f64, f64)]) -> String {
    let mut s = format!("{HEADER}\n");
    for (step, mean, std) in evals {
        writeln!(s, "{step},{mean},{std}").expect("writing to a String");
    }
    s
}

/// The (step, mean return) rows of the evaluations file `path`, checked (see the
/// module docs).
pub fn read(path: &Path) -> Result<Vec<(usize, f64)>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    parse(path, &text)
}

/// [`read`] of the text `text` of `path`.
pub fn parse(path: &Path, text: &str) -> Result<Vec<(usize, f64)>> {
    let mut lines = text.lines().enumerate();
    let Some((_, header)) = lines.next() else {
        bail!("{}: empty, expected the header {HEADER}", path.display());
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    if let Some(dup) = names
        .iter()
        .enumerate()
        .find(|(i, n)| names[..*i].contains(n))
        .map(|(_, n)| n)
    {
        bail!(
            "{}: column `{dup}` appears twice in the header `{header}`",
            path.display()
        );
    }
    let column = |name: &str| -> Result<usize> {
        names.iter().position(|n| *n == name).with_context(|| {
            format!(
                "{}: no column `{name}` in the header `{header}` (expected {HEADER})",
                path.display()
            )
        })
    };
    let (step_col, mean_col) = (column("step")?, column("mean_return")?);
    let mut evals: Vec<(usize, f64)> = Vec::new();
    for (i, line) in lines {
        let line_no = i + 1;
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            bail!(
                "{}: line {line_no}: {} fields, but the header has {}",
                path.display(),
                fields.len(),
                names.len()
            );
        }
        let (s, m) = (fields[step_col], fields[mean_col]);
        let step: usize = s.parse().with_context(|| {
            format!(
                "{}: line {line_no}: step `{s}` is not a non-negative integer",
                path.display()
            )
        })?;
        let mean: f64 = m.parse().with_context(|| {
            format!(
                "{}: line {line_no}: mean_return `{m}` is not a number",
                path.display()
            )
        })?;
        if !mean.is_finite() {
            bail!(
                "{}: line {line_no}: mean_return at step {step} is {mean}; expected a finite number",
                path.display()
            );
        }
        match evals.last() {
            None if step != 0 => bail!(
                "{}: line {line_no}: first evaluation at step {step}, expected step 0",
                path.display()
            ),
            Some(&(prev, _)) if step <= prev => bail!(
                "{}: line {line_no}: step {step} follows step {prev}; expected increasing steps",
                path.display()
            ),
            _ => {}
        }
        evals.push((step, mean));
    }
    if evals.is_empty() {
        bail!("{}: no evaluations", path.display());
    }
    Ok(evals)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        parse(Path::new("r/evaluations.csv"), text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn columns_are_found_by_name() {
        let p = Path::new("e.csv");
        let rows = parse(p, "std_return,step,mean_return\n0.5,0,1\n0.1,10,2.5\n").unwrap();
        assert_eq!(rows, [(0, 1.0), (10, 2.5)]);
        let written = format(&[(0, 1.0, 0.5), (10, 2.5, 0.1)]);
        assert_eq!(parse(p, &written).unwrap(), rows);
    }

    #[test]
    fn bad_files_are_refused_naming_the_file() {
        for (text, needle) in [
            ("step,std_return\n0,1\n", "no column `mean_return`"),
            ("", "empty"),
            ("step,mean_return,std_return\n", "no evaluations"),
            ("step,mean_return,step\n0,1,0\n", "`step` appears twice"),
            ("step,mean_return\n0,1,2\n", "line 2: 3 fields"),
            ("step,mean_return\n0,inf\n", "is inf"),
            ("step,mean_return\n5,1\n", "expected step 0"),
            (
                "step,mean_return\n0,1\n10,1\n10,2\n",
                "step 10 follows step 10",
            ),
            (
                "step,mean_return\n0,1\n10,1\n5,2\n",
                "step 5 follows step 10",
            ),
        ] {
            let e = err(text);
            assert!(e.starts_with("r/evaluations.csv: "), "{e}");
            assert!(e.contains(needle), "`{needle}` not in `{e}`");
        }
    }
}
