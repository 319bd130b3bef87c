//! Running a peer script of benches/peers: its Python, its `--hidden` flag, and the
//! `KEY value` lines it prints. A leaf: every benchmark with a peer uses it.

use std::path::Path;
use std::process::Command as Process;

use anyhow::{bail, Context, Result};

/// The peer's Python: the flag, else $CROSSNORM_PEER_PYTHON, else `python3`.
pub fn peer_python(flag: &Option<String>) -> String {
    flag.clone()
        .or_else(|| std::env::var("CROSSNORM_PEER_PYTHON").ok())
        .unwrap_or_else(|| "python3".into())
}

/// Hidden widths as the peers' `--hidden` flag takes them: "400,300".
pub fn widths(hidden: &[usize]) -> String {
    hidden
        .iter()
        .map(|h| h.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// Run a peer script and read `KEY value` from its stdout.
pub fn run_peer(python: &str, script: &Path, args: &[String], key: &str) -> Result<f64> {
    Ok(run_peer_keys(python, script, args, &[key])?[0])
}

/// [`run_peer`] for a peer that prints several `KEY VALUE` lines: the values of `keys`,
/// in that order, each required.
pub fn run_peer_keys(
    python: &str,
    script: &Path,
    args: &[String],
    keys: &[&str],
) -> Result<Vec<f64>> {
    if !script.is_file() {
        bail!("peer {}: not found (pass --peer PATH)", script.display());
    }
    let out = Process::new(python)
        .arg(script)
        .args(args)
        .output()
        .with_context(|| format!("--python {python}: cannot run"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!(
            "peer {} failed: {}",
            script.display(),
            err.lines().last().unwrap_or("(no output)")
        );
    }
    keys.iter()
        .map(|key| {
            stdout
                .lines()
                .find_map(|l| l.strip_prefix(key).and_then(|v| v.trim().parse().ok()))
                .with_context(|| {
                    format!("peer {}: no `{key}` line in its output", script.display())
                })
        })
        .collect()
}
