//! The stress sweep as a typed request (`crossnorm::run::stress`): executed in memory
//! and written in one step, it leaves the directory `crossnorm stress` leaves, byte for
//! byte apart from the timing in summary.json; the settings' one-line errors name the
//! flag.
use std::path::Path;

use crossnorm::run::stress::{Shard, StressRequest, StressSettings};
use crossnorm::stress::families::Family;
use crossnorm::stress::summary::Summary;

mod common;
use common::crossnorm;

/// Every file under `dir`, relative, sorted.
fn files(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().display().to_string());
            }
        }
    }
    out.sort();
    out
}

/// `a` and `b` hold the same files with the same bytes; summary.json the same apart from
/// `timing`.
fn same_output(a: &Path, b: &Path) {
    assert_eq!(files(a), files(b));
    for f in files(a) {
        let (x, y) = (
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
        );
        if f == "summary.json" {
            // The bytes of `a`'s summary with `b`'s timing are `b`'s bytes.
            let mut v: Summary = serde_json::from_slice(&x).unwrap();
            let other: Summary = serde_json::from_slice(&y).unwrap();
            v.timing = other.timing;
            let mut bytes = serde_json::to_vec_pretty(&v).unwrap();
            bytes.push(b'\n');
            assert!(bytes == y, "summary.json differs apart from timing");
        } else {
            assert!(x == y, "{f} differs");
        }
    }
}

#[test]
fn executed_and_written_request_is_the_clis_output() {
    let dir = tempfile::tempdir().unwrap();
    // Two families with counterexamples, a variant and λ*, points given and on the line,
    // a shard: every part of the output.
    let cli = dir.path().join("cli");
    crossnorm()
        .args([
            "stress",
            "--family=dense,star",
            "--states=6",
            "--features=4",
            "--count=120",
            "--seed=3",
            "--points=0.5:0.5,2:-1",
            "--line=3",
            "--l2=1e-4",
            "--lambda-star",
            "--max-counterexamples=4",
            "--shard=1/2",
            "--out",
        ])
        .arg(&cli)
        .assert()
        .success();
    let mut settings = StressSettings::new(vec![Family::Dense, Family::Star], 6, 4, 120);
    settings.seed = 3;
    settings.points = vec![(0.5, 0.5), (2.0, -1.0)];
    settings.line = 3;
    settings.variant.l2 = 1e-4;
    settings.lambda_star = true;
    settings.max_counterexamples = 4;
    settings.shard = Some(Shard { index: 1, count: 2 });
    let output = StressRequest { settings }.execute().unwrap();
    assert!(!output.counterexamples.is_empty());
    assert_eq!(output.summary.index_range, [60, 120]);
    let lib = dir.path().join("lib");
    output.write(&lib).unwrap();
    same_output(&cli, &lib);
    // Writing again over it leaves the same files (an earlier run's are replaced).
    output.write(&lib).unwrap();
    same_output(&cli, &lib);
}

#[test]
fn settings_errors_name_the_flag() {
    let base = || StressSettings::new(vec![Family::Dense], 5, 3, 10);
    let error = |s: StressSettings| {
        StressRequest { settings: s }
            .prepare()
            .err()
            .unwrap()
            .to_string()
    };
    let mut s = base();
    s.families.clear();
    assert!(error(s).starts_with("--family: no family given"));
    let mut s = base();
    s.count = 0;
    assert_eq!(
        error(s),
        "--count: value 0 is invalid, expected at least 1 MDP"
    );
    let mut s = base();
    s.points = vec![(f64::NAN, 0.0)];
    assert_eq!(
        error(s),
        "--points[0]: (α, β) = (NaN, 0) is not finite, expected finite numbers"
    );
    let mut s = base();
    s.line = 1;
    assert!(error(s).starts_with("--line: value 1 is invalid"));
    let mut s = base();
    s.mdp.mix = 2.0;
    assert_eq!(error(s), "--mix: value 2 is outside [0, 1]");
    let mut s = base();
    s.variant.l2 = -1.0;
    assert!(error(s).starts_with("--l2"));
    let mut s = base();
    s.shard = Some(Shard { index: 2, count: 2 });
    assert!(error(s).starts_with("--shard \"2/2\""));
    let mut s = base();
    s.count = 1 << 29;
    s.lambda_star = true;
    assert!(error(s).contains("above the limit"));
}
