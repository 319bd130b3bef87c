//! The Slurm executor: one job array whose element I runs `crossnorm sweep task DIR
//! --index I`, and the queue's view of it (`squeue`; there may be no `sacct`).
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use super::{array_spec, Kind, TaskState};
use crate::signal::EXIT_INTERRUPTED;

/// What the sbatch script asks for besides the array itself.
#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    /// `--time` (HH:MM:SS, D-HH:MM:SS, ...).
    pub time: Option<String>,
    /// `--mem` (e.g. 4G).
    pub mem: Option<String>,
    /// `--cpus-per-task` (every task is single-threaded; more only reserves cores).
    pub cpus: usize,
    /// At most this many elements at once (`--array=...%MAX`).
    pub max_running: Option<usize>,
    /// Further sbatch arguments, one `#SBATCH` line each.
    pub extra: Vec<String>,
}

/// `program` on PATH, if there.
pub fn which(program: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

/// A value that goes into sweep.json, a printed command line or the batch script may
/// hold no control character (below U+0020, or U+007F): a newline would start a new
/// line of the script. The error names `flag` and shows the value escaped.
pub fn check_no_control(flag: &str, value: &str) -> Result<()> {
    if let Some(c) = value.chars().find(|c| c.is_ascii_control()) {
        bail!(
            "{flag} {:?}: holds the control character {:?}, expected printable text",
            value,
            c
        );
    }
    Ok(())
}

/// `s` as one word of an `#SBATCH` line, quoted the way sbatch reads those lines (its
/// `_get_argument`): double quotes group, a backslash escapes the next character, an
/// unescaped `#` starts a comment, and single quotes are ordinary characters. So a word
/// that needs quoting is written `"…"` with `"`, `\` and `#` escaped.
pub fn sbatch_word(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,@%+".contains(c))
    {
        return s.to_string();
    }
    let mut out = String::from("\"");
    for c in s.chars() {
        if matches!(c, '"' | '\\' | '#') {
            out.push('\\');
        }
        out.push(c);
    }
    out.push('"');
    out
}

/// The words of one `--slurm-arg` value (split at whitespace, as sbatch splits an
/// `#SBATCH` line), each quoted with [`sbatch_word`]: the value's own quotes, `#` and
/// backslashes are kept as written.
fn quoted_words(value: &str) -> String {
    value
        .split_whitespace()
        .map(sbatch_word)
        .collect::<Vec<_>>()
        .join(" ")
}

/// Checks `--slurm-time`: Slurm's [D-]HH:MM:SS, MM:SS or minutes.
pub fn check_time(s: &str) -> Result<()> {
    let (days, rest) = match s.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, s),
    };
    let fields: Vec<&str> = rest.split(':').collect();
    let numeric = |t: &str| !t.is_empty() && t.chars().all(|c| c.is_ascii_digit());
    if days.is_some_and(|d| !numeric(d)) || fields.len() > 3 || !fields.iter().all(|f| numeric(f)) {
        bail!("--slurm-time {s:?}: not a Slurm time limit, expected HH:MM:SS (or D-HH:MM:SS, MM:SS, minutes)");
    }
    Ok(())
}

/// Checks `--slurm-mem`: a number with an optional K, M, G or T suffix.
pub fn check_mem(s: &str) -> Result<()> {
    let digits = s.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    if digits.is_empty()
        || !digits.chars().all(|c| c.is_ascii_digit())
        || s.len() - digits.len() > 1
    {
        bail!("--slurm-mem {s:?}: not a Slurm memory size, expected a number with an optional K, M, G or T suffix (e.g. 4G)");
    }
    Ok(())
}

/// The batch script of a sweep in `dir` (an absolute path) whose elements run `exe`.
///
/// The script runs the task in the background and forwards SIGTERM to it: with
/// `--signal=B:TERM@120` Slurm signals only the batch shell, 120 s before the time
/// limit. A task that saved its state exits with [`EXIT_INTERRUPTED`] and the script
/// requeues its own element (`--requeue` keeps it requeueable); when Slurm itself
/// preempts or requeues the element, every process gets SIGTERM directly and the
/// element goes back to the queue without the script's help.
/// Every value written into it is checked for control characters first (the error
/// names the flag), so no value can start a line of its own.
pub fn script(
    kind: Kind,
    dir: &Path,
    exe: &Path,
    indices: &[usize],
    o: &SlurmOptions,
) -> Result<String> {
    check_no_control("--out", &dir.to_string_lossy())?;
    check_no_control("the crossnorm binary's path", &exe.to_string_lossy())?;
    for (flag, v) in [
        ("--slurm-partition", &o.partition),
        ("--slurm-time", &o.time),
        ("--slurm-mem", &o.mem),
    ] {
        if let Some(v) = v {
            check_no_control(flag, v)?;
        }
    }
    for a in &o.extra {
        check_no_control("--slurm-arg", a)?;
    }
    let q = |p: &Path| super::shell_quote(&p.to_string_lossy());
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(
        "# Written by `crossnorm sweep`: element I runs task I of sweep.json beside this file.\n",
    );
    s.push_str(&format!("#SBATCH --job-name=crossnorm-{}\n", kind.name()));
    let throttle = o.max_running.map(|m| format!("%{m}")).unwrap_or_default();
    s.push_str(&format!(
        "#SBATCH --array={}{throttle}\n",
        array_spec(indices)
    ));
    s.push_str(&format!(
        "#SBATCH {}\n",
        sbatch_word(&format!(
            "--output={}",
            dir.join("logs").join("%a.log").to_string_lossy()
        ))
    ));
    s.push_str("#SBATCH --open-mode=append\n");
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", o.cpus));
    s.push_str("#SBATCH --signal=B:TERM@120\n");
    s.push_str("#SBATCH --requeue\n");
    // Every value is one quoted word of sbatch's own syntax ([`sbatch_word`]); control
    // characters were refused when the flags were parsed.
    let w = sbatch_word;
    if let Some(p) = &o.partition {
        s.push_str(&format!("#SBATCH {}\n", w(&format!("--partition={p}"))));
    }
    if let Some(t) = &o.time {
        s.push_str(&format!("#SBATCH {}\n", w(&format!("--time={t}"))));
    }
    if let Some(m) = &o.mem {
        s.push_str(&format!("#SBATCH {}\n", w(&format!("--mem={m}"))));
    }
    for a in &o.extra {
        let words = quoted_words(a);
        if !words.is_empty() {
            s.push_str(&format!("#SBATCH {words}\n"));
        }
    }
    s.push_str(&format!(
        r#"
echo "== $(date -u +%FT%TZ) element ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}} (job $SLURM_JOB_ID, restart ${{SLURM_RESTART_COUNT:-0}}) on $(hostname)"
{exe} sweep task {dir} --index "$SLURM_ARRAY_TASK_ID" &
child=$!
trap 'kill -TERM "$child" 2>/dev/null' TERM
# The trap cuts `wait` short; wait again until the task itself has exited.
while :; do
  wait "$child"
  rc=$?
  kill -0 "$child" 2>/dev/null || break
done
if [ "$rc" -eq {EXIT_INTERRUPTED} ]; then
  echo "== task stopped after saving its state; requeueing $SLURM_JOB_ID"
  scontrol requeue "$SLURM_JOB_ID" || true
fi
exit "$rc"
"#,
        exe = q(exe),
        dir = q(dir),
    ));
    Ok(s)
}

/// Submit `script_path` with sbatch; the array job id.
pub fn submit(script_path: &Path) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(script_path)
        .output()
        .context("sbatch: cannot run")?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!(
            "sbatch {}: {} ({})",
            script_path.display(),
            err.trim().lines().last().unwrap_or("failed"),
            out.status
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // --parsable prints `JOBID` or `JOBID;CLUSTER`.
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!(
            "sbatch {}: unexpected output {:?}, expected a job id",
            script_path.display(),
            text.trim()
        );
    }
    Ok(id)
}

/// Queued or running elements of the array jobs `job_ids`, by task index, from
/// `squeue` (finished elements are not in the queue; the task markers say how they ended).
pub fn queue_states(job_ids: &[&str]) -> Result<HashMap<usize, TaskState>> {
    let mut states = HashMap::new();
    if which("squeue").is_none() {
        eprintln!("warning: squeue is not on PATH; Slurm elements are reported from their status files only");
        return Ok(states);
    }
    let out = Command::new("squeue")
        .args(["--me", "--noheader", "--array", "--format=%F|%K|%T"])
        .output()
        .context("squeue: cannot run")?;
    if !out.status.success() {
        bail!(
            "squeue: {}",
            String::from_utf8_lossy(&out.stderr)
                .trim()
                .lines()
                .last()
                .unwrap_or("failed")
        );
    }
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let f: Vec<&str> = line.trim().split('|').collect();
        let [job, task, state] = f[..] else { continue };
        if !job_ids.contains(&job) {
            continue;
        }
        let Ok(task) = task.parse::<usize>() else {
            continue;
        };
        let s = match state {
            "RUNNING" | "COMPLETING" | "CONFIGURING" | "SIGNALING" | "STAGE_OUT" => {
                TaskState::Running
            }
            "PENDING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "SUSPENDED" | "STOPPED"
            | "PREEMPTED" | "RESIZING" => TaskState::Queued,
            _ => continue,
        };
        states.insert(task, s);
    }
    Ok(states)
}
