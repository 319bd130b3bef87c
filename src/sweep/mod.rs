//! Sweeps: many independent tasks (training runs, stress shards, phase-diagram tiles),
//! described once in `DIR/sweep.json` and each run by `crossnorm sweep task DIR --index I`,
//! on this machine ([`local`]) or as the elements of a Slurm job array ([`slurm`]).
//!
//! # The sweep directory
//!
//! * `sweep.json` — [`SweepFile`]: the kind, every task (its arguments after
//!   `crossnorm`, run from DIR, and its output directory relative to DIR), and every
//!   submission (executor, indices, Slurm job id). Paths inside are relative to DIR,
//!   so the directory can be copied or moved as a unit.
//! * `inputs/` — copies of input files (a phase diagram's problem file).
//! * `runs/`, `shards/` or `tiles/` — the tasks' output directories.
//! * `logs/I.log` — task I's stdout and stderr, appended across attempts.
//! * `status/I.running` (JSON: pid, host, Slurm job), `status/I.done`, `status/I.failed`
//!   (JSON: the error) — written by the task itself, so both executors report the same.
//! * `merged/` — what `sweep collect` writes.
//!
//! A task's state ([`TaskState`]): done if `I.done` exists; else queued or running if
//! the Slurm queue (or a live local process) says so; else failed if `I.failed` exists
//! or `I.running` names a process that is gone; else pending.
pub mod local;
pub mod slurm;

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// Format tag of sweep.json.
pub const FORMAT: &str = "crossnorm-sweep/1";

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    Train,
    Stress,
    PhaseDiagram,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Train => "train",
            Kind::Stress => "stress",
            Kind::PhaseDiagram => "phase-diagram",
        }
    }
}

/// One task: one `crossnorm` invocation, run with DIR as working directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Task {
    pub index: usize,
    pub name: String,
    /// Output directory, relative to DIR.
    pub out: String,
    /// The arguments after `crossnorm`.
    pub argv: Vec<String>,
    /// The same as one shell command line (for people; `argv` is what runs).
    pub command: String,
}

impl Task {
    pub fn new(index: usize, name: String, out: String, argv: Vec<String>) -> Task {
        let command = std::iter::once("crossnorm".to_string())
            .chain(argv.iter().map(|a| shell_quote(a)))
            .collect::<Vec<_>>()
            .join(" ");
        Task {
            index,
            name,
            out,
            argv,
            command,
        }
    }
}

/// `s` quoted for a POSIX shell where it needs quoting.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,@%+".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// One `crossnorm sweep KIND` that started or submitted tasks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    /// `local` or `slurm`.
    pub executor: String,
    pub indices: Vec<usize>,
    /// The Slurm array job id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub job_id: Option<String>,
    /// The local runner's process and host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pid: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host: Option<String>,
    /// Seconds since the Unix epoch.
    pub time: u64,
}

/// DIR/sweep.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepFile {
    pub format: String,
    pub kind: Kind,
    /// The sweep's arguments as given (without executor options).
    pub spec: Vec<String>,
    pub tasks: Vec<Task>,
    #[serde(default)]
    pub submissions: Vec<Submission>,
}

pub const SWEEP_FILE: &str = "sweep.json";

impl SweepFile {
    pub fn load(dir: &Path) -> Result<SweepFile> {
        let path = dir.join(SWEEP_FILE);
        let bytes = fs::read(&path).with_context(|| {
            format!(
                "{}: cannot read (is {} a sweep directory?)",
                path.display(),
                dir.display()
            )
        })?;
        let file: SweepFile = serde_json::from_slice(&bytes)
            .with_context(|| format!("{}: not a sweep file", path.display()))?;
        if file.format != FORMAT {
            bail!(
                "{}: field `format` is {:?}, expected {FORMAT:?}",
                path.display(),
                file.format
            );
        }
        if let Some((i, t)) = file.tasks.iter().enumerate().find(|(i, t)| t.index != *i) {
            bail!(
                "{}: field `tasks[{i}].index` is {}, expected {i}",
                path.display(),
                t.index
            );
        }
        Ok(file)
    }

    pub fn save(&self, dir: &Path) -> Result<()> {
        crate::io::write_json(&dir.join(SWEEP_FILE), self)
    }

    /// The first difference between this sweep's definition and `other`'s, if any.
    pub fn difference(&self, other: &SweepFile) -> Option<String> {
        if self.kind != other.kind {
            return Some(format!(
                "it is a {} sweep, not {}",
                self.kind.name(),
                other.kind.name()
            ));
        }
        if self.tasks.len() != other.tasks.len() {
            return Some(format!(
                "it has {} tasks, not {}",
                self.tasks.len(),
                other.tasks.len()
            ));
        }
        self.tasks
            .iter()
            .zip(&other.tasks)
            .find(|(a, b)| a.argv != b.argv)
            .map(|(a, b)| format!("task {} is `{}`, not `{}`", a.index, a.command, b.command))
    }

    pub fn task(&self, index: usize) -> Result<&Task> {
        self.tasks.get(index).with_context(|| {
            format!(
                "--index {index}: the sweep has {} tasks, expected 0..={}",
                self.tasks.len(),
                self.tasks.len().saturating_sub(1)
            )
        })
    }
}

pub fn now_secs() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

pub fn hostname() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// Whether process `pid` exists on this machine.
pub fn pid_alive(pid: u32) -> bool {
    // Signal 0 checks existence and permission without signalling.
    unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
}

// ---------------------------------------------------------------- status markers

pub fn status_dir(dir: &Path) -> PathBuf {
    dir.join("status")
}

pub fn log_path(dir: &Path, index: usize) -> PathBuf {
    dir.join("logs").join(format!("{index}.log"))
}

fn marker(dir: &Path, index: usize, what: &str) -> PathBuf {
    status_dir(dir).join(format!("{index}.{what}"))
}

/// What `status/I.running` holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Running {
    pub pid: u32,
    pub host: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
    pub started: u64,
}

/// What `status/I.failed` holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Failed {
    pub error: String,
    pub ended: u64,
}

pub fn mark_running(dir: &Path, index: usize) -> Result<()> {
    let slurm_job = std::env::var("SLURM_ARRAY_JOB_ID")
        .ok()
        .zip(std::env::var("SLURM_ARRAY_TASK_ID").ok())
        .map(|(j, t)| format!("{j}_{t}"));
    crate::io::write_json(
        &marker(dir, index, "running"),
        &Running {
            pid: std::process::id(),
            host: hostname(),
            slurm_job,
            started: now_secs(),
        },
    )
}

pub fn mark_done(dir: &Path, index: usize) -> Result<()> {
    crate::io::write_atomic(
        &marker(dir, index, "done"),
        format!("{}\n", now_secs()).as_bytes(),
    )?;
    let _ = fs::remove_file(marker(dir, index, "failed"));
    let _ = fs::remove_file(marker(dir, index, "running"));
    Ok(())
}

pub fn mark_failed(dir: &Path, index: usize, error: &str) -> Result<()> {
    crate::io::write_json(
        &marker(dir, index, "failed"),
        &Failed {
            error: error.to_string(),
            ended: now_secs(),
        },
    )?;
    let _ = fs::remove_file(marker(dir, index, "running"));
    Ok(())
}

/// A task that stopped on request leaves no failure behind: it is pending again.
pub fn mark_interrupted(dir: &Path, index: usize) {
    let _ = fs::remove_file(marker(dir, index, "running"));
    let _ = fs::remove_file(marker(dir, index, "failed"));
}

/// Forget an earlier failure (the task is about to run again).
pub fn clear_failed(dir: &Path, index: usize) {
    let _ = fs::remove_file(marker(dir, index, "failed"));
}

pub fn is_done(dir: &Path, index: usize) -> bool {
    marker(dir, index, "done").exists()
}

fn read_marker<T: serde::de::DeserializeOwned>(dir: &Path, index: usize, what: &str) -> Option<T> {
    fs::read(marker(dir, index, what))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
}

/// The last non-empty line of task `index`'s log.
pub fn last_log_line(dir: &Path, index: usize) -> Option<String> {
    let text = fs::read(log_path(dir, index)).ok()?;
    String::from_utf8_lossy(&text)
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .map(str::to_string)
}

// ---------------------------------------------------------------- task states

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TaskState {
    /// Not started, or stopped on request and not queued again.
    Pending,
    /// Waiting in the Slurm queue, or for a slot of a live local runner.
    Queued,
    Running,
    Done,
    /// With the reason: the error, or the log's last line.
    Failed(String),
}

impl TaskState {
    pub fn label(&self) -> &'static str {
        match self {
            TaskState::Pending | TaskState::Queued => "pending",
            TaskState::Running => "running",
            TaskState::Done => "done",
            TaskState::Failed(_) => "failed",
        }
    }
    /// Will this task still change without anyone doing anything?
    pub fn is_active(&self) -> bool {
        matches!(self, TaskState::Queued | TaskState::Running)
    }
}

/// The state of every task of the sweep in `dir`.
pub fn states(dir: &Path, file: &SweepFile) -> Result<Vec<TaskState>> {
    let job_ids: Vec<&str> = file
        .submissions
        .iter()
        .filter_map(|s| s.job_id.as_deref())
        .collect();
    let queue = if job_ids.is_empty() {
        None
    } else {
        Some(slurm::queue_states(&job_ids)?)
    };
    let host = hostname();
    // Tasks handed to a local runner that is still alive.
    let mut local_queued = vec![false; file.tasks.len()];
    for s in &file.submissions {
        if s.executor == "local"
            && s.host.as_deref() == Some(host.as_str())
            && s.pid.is_some_and(pid_alive)
        {
            for &i in &s.indices {
                if let Some(q) = local_queued.get_mut(i) {
                    *q = true;
                }
            }
        }
    }
    Ok((0..file.tasks.len())
        .map(|i| {
            if is_done(dir, i) {
                return TaskState::Done;
            }
            if let Some(state) = queue.as_ref().and_then(|q| q.get(&i)) {
                return state.clone();
            }
            if let Some(r) = read_marker::<Running>(dir, i, "running") {
                let alive = r.slurm_job.is_none() && r.host == host && pid_alive(r.pid);
                if alive {
                    return TaskState::Running;
                }
                if local_queued[i] {
                    return TaskState::Queued;
                }
                return TaskState::Failed(
                    last_log_line(dir, i)
                        .unwrap_or_else(|| "ended without recording an exit (killed?)".to_string()),
                );
            }
            if let Some(f) = read_marker::<Failed>(dir, i, "failed") {
                return TaskState::Failed(last_log_line(dir, i).unwrap_or(f.error));
            }
            if local_queued[i] {
                return TaskState::Queued;
            }
            TaskState::Pending
        })
        .collect())
}

/// The status table: a count line, then one line per task.
pub fn status_table(dir: &Path, file: &SweepFile, states: &[TaskState]) -> String {
    let count = |l: &str| states.iter().filter(|s| s.label() == l).count();
    let mut out = format!(
        "{}: {} sweep, {} tasks: {} done, {} running, {} pending, {} failed\n",
        dir.display(),
        file.kind.name(),
        states.len(),
        count("done"),
        count("running"),
        count("pending"),
        count("failed")
    );
    for (t, s) in file.tasks.iter().zip(states) {
        let why = match s {
            TaskState::Failed(line) => format!("  {line}"),
            TaskState::Queued => "  (queued)".to_string(),
            _ => String::new(),
        };
        out.push_str(&format!(
            "{:>5}  {:<8} {}{why}\n",
            t.index,
            s.label(),
            t.name
        ));
    }
    out
}

/// Indices as sbatch's `--array` list: `0-3,5,7-9`.
pub fn array_spec(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            indices[i].to_string()
        } else {
            format!("{}-{}", indices[i], indices[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// Parse sbatch's array syntax: `0-9` (inclusive), `0,3,5`, `3`, or a mix (`0-2,7`).
/// Sorted, without repeats.
pub fn parse_array(flag: &str, s: &str) -> Result<Vec<u64>> {
    let bad = |why: &str| {
        anyhow::anyhow!(
            "{flag} {s:?}: {why}, expected sbatch array syntax: 0-9 (inclusive), 0,3,5 or 3"
        )
    };
    let mut out = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let num = |t: &str| {
            t.trim()
                .parse::<u64>()
                .map_err(|_| bad(&format!("{t:?} is not a non-negative integer")))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(bad(&format!("the range {a}-{b} is reversed")));
                }
                if b - a >= 1_000_000 {
                    return Err(bad("the range holds more than a million values"));
                }
                if out.len() as u64 + (b - a + 1) > 1_000_000 {
                    return Err(bad("the list holds more than a million values"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_syntax_roundtrip() {
        assert_eq!(
            parse_array("--seeds", "0-9").unwrap(),
            (0..10).collect::<Vec<_>>()
        );
        assert_eq!(parse_array("--seeds", "0,3,5").unwrap(), vec![0, 3, 5]);
        assert_eq!(parse_array("--seeds", "3").unwrap(), vec![3]);
        assert_eq!(parse_array("--seeds", "5,0-2,1").unwrap(), vec![0, 1, 2, 5]);
        let many = (0..3).map(|i| format!("{}-{}", i * 500_000, i * 500_000 + 499_999));
        let e = parse_array("--seeds", &many.collect::<Vec<_>>().join(","))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the list holds more than a million values"),
            "{e}"
        );
        for bad in ["", "a", "3-1", "1-", "-1", "1,,2"] {
            let e = parse_array("--seeds", bad).unwrap_err().to_string();
            assert!(e.starts_with("--seeds"), "{e}");
        }
        assert_eq!(array_spec(&[0, 1, 2, 3, 5, 7, 8, 9]), "0-3,5,7-9");
        assert_eq!(array_spec(&[4]), "4");
    }

    #[test]
    fn control_characters_are_refused_and_sbatch_words_quoted() {
        for c in ['\0', '\n', '\r', '\t', '\u{1b}', '\u{7f}'] {
            let v = format!("--qos=low{c}rm -rf /");
            let e = slurm::check_no_control("--slurm-arg", &v)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("--slurm-arg \"--qos=low"), "{e}");
            let opts = slurm::SlurmOptions {
                cpus: 1,
                extra: vec![v],
                ..Default::default()
            };
            let dir = Path::new("/sweeps/a");
            assert!(slurm::script(Kind::Stress, dir, Path::new("/bin/x"), &[0], &opts).is_err());
            let bad_dir = PathBuf::from(format!("/sweeps/a{c}b"));
            let plain = slurm::SlurmOptions {
                cpus: 1,
                ..Default::default()
            };
            assert!(
                slurm::script(Kind::Stress, &bad_dir, Path::new("/bin/x"), &[0], &plain).is_err()
            );
        }
        assert!(slurm::check_no_control("--slurm-arg", "--comment=é ü ∞").is_ok());
        assert_eq!(slurm::sbatch_word("--qos=low"), "--qos=low");
        assert_eq!(slurm::sbatch_word("a b"), "\"a b\"");
        assert_eq!(slurm::sbatch_word(r#"x"y\z#w'v"#), r#""x\"y\\z\#w'v""#);
    }

    #[test]
    fn shell_quoting() {
        assert_eq!(shell_quote("--alpha=-1:2:7"), "--alpha=-1:2:7");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
