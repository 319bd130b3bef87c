//! Helpers shared by the end-to-end tests: the binary under test, the short training
//! runs several tests record, and readers for the files those runs write.
//!
//! Each test file that needs them declares `mod common;`; a file uses only some of the
//! helpers, hence the `dead_code` allowance.
#![allow(dead_code)]

pub mod critic;

use std::ffi::OsString;
use std::path::Path;

use assert_cmd::assert::Assert;
use assert_cmd::Command;

/// The `crossnorm` binary built for this test run.
pub fn crossnorm() -> Command {
    Command::cargo_bin("crossnorm").unwrap()
}

/// `crossnorm train --quiet --preset P --env E --steps N --out DIR` and whatever flags
/// are added before it runs. A flag given twice keeps its last value (clap's rule), so
/// a test may override a default set here.
pub struct Train {
    args: Vec<OsString>,
}

impl Train {
    pub fn new(preset: &str, env: &str, steps: usize, out: &Path) -> Self {
        let mut args: Vec<OsString> = ["train", "--quiet", "--preset", preset, "--env", env]
            .iter()
            .map(OsString::from)
            .collect();
        args.extend(["--steps".into(), steps.to_string().into()]);
        args.extend(["--out".into(), out.as_os_str().to_owned()]);
        Train { args }
    }

    /// `--actor-hidden ACTOR --critic-hidden CRITIC` (comma-separated widths).
    pub fn hidden(self, actor: &str, critic: &str) -> Self {
        self.args(&["--actor-hidden", actor, "--critic-hidden", critic])
    }

    /// `--start-steps START --eval-every EVERY --eval-episodes EPISODES`.
    pub fn schedule(self, start: usize, eval_every: usize, eval_episodes: usize) -> Self {
        self.args(&[
            "--start-steps",
            &start.to_string(),
            "--eval-every",
            &eval_every.to_string(),
            "--eval-episodes",
            &eval_episodes.to_string(),
        ])
    }

    /// Further flags, as they would be typed.
    pub fn args(mut self, extra: &[&str]) -> Self {
        self.args.extend(extra.iter().map(OsString::from));
        self
    }

    pub fn command(&self) -> Command {
        let mut cmd = crossnorm();
        cmd.args(&self.args);
        cmd
    }

    pub fn assert(&self) -> Assert {
        self.command().assert()
    }
}

/// The file's text; a missing file fails the test with its path.
pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// DIR/evaluations.csv as (step, mean return, std return) rows, the header checked.
pub fn evaluations(dir: &Path) -> Vec<(usize, f64, f64)> {
    let text = read(&dir.join("evaluations.csv"));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("step,mean_return,std_return"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
            )
        })
        .collect()
}

/// DIR/summary.json, parsed.
pub fn summary(dir: &Path) -> serde_json::Value {
    let path = dir.join("summary.json");
    serde_json::from_str(&read(&path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
