//! End-to-end tests of `crossnorm stress` (the real binary, fresh temporary directories).
use std::path::Path;

use serde_json::Value;

mod common;
use common::{crossnorm, summary};

/// The summary without what legitimately differs between runs (wall-clock timing).
fn comparable(mut s: Value) -> Value {
    s.as_object_mut().unwrap().remove("timing");
    s
}

const SWEEP: [&str; 10] = [
    "stress",
    "--family",
    "dense,sparse",
    "--states",
    "6",
    "--features",
    "6",
    "--count",
    "300",
    "--seed",
];

fn sweep(out: &Path, extra: &[&str]) {
    crossnorm()
        .args(SWEEP)
        .arg("7")
        .args(["--concentration", "0.1", "--out"])
        .arg(out)
        .args(extra)
        .assert()
        .success();
}

#[test]
fn same_seed_same_summary_for_any_thread_count() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    sweep(&a, &["--threads", "1"]);
    sweep(&b, &["--threads", "2"]);
    assert_eq!(comparable(summary(&a)), comparable(summary(&b)));
    assert_eq!(
        std::fs::read(a.join("rates-dense.npy")).unwrap(),
        std::fs::read(b.join("rates-dense.npy")).unwrap()
    );
    let s = summary(&a);
    assert_eq!(s["complete"], true);
    assert_eq!(s["mdps_covered"], 600);
    assert!(a.join("stress.png").exists());
}

#[test]
fn shards_merge_into_the_one_run_summary() {
    let t = tempfile::tempdir().unwrap();
    let whole = t.path().join("whole");
    sweep(&whole, &[]);
    let shards: Vec<_> = (0..3).map(|i| t.path().join(format!("shard{i}"))).collect();
    for (i, dir) in shards.iter().enumerate() {
        sweep(dir, &["--shard", &format!("{i}/3")]);
        assert_eq!(summary(dir)["shard"], format!("{i}/3"));
    }
    let merged = t.path().join("merged");
    // Given out of order on purpose.
    crossnorm()
        .args(["stress", "merge"])
        .arg(&shards[2])
        .arg(&shards[0])
        .arg(&shards[1])
        .arg("--out")
        .arg(&merged)
        .assert()
        .success();
    assert_eq!(comparable(summary(&whole)), comparable(summary(&merged)));
    assert_eq!(
        std::fs::read(whole.join("rates-sparse.npy")).unwrap(),
        std::fs::read(merged.join("rates-sparse.npy")).unwrap()
    );
    let names = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d.join("counterexamples"))
            .map_or(vec![], |r| r.map(|e| e.unwrap().file_name()).collect());
        v.sort();
        v
    };
    assert_eq!(names(&whole), names(&merged));
}

/// Every saved counterexample reloads through `phase-diagram` and diverges again at its point.
#[test]
fn counterexamples_reload_and_diverge_in_phase_diagram() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    sweep(&out, &["--max-counterexamples", "4"]);
    let index: Vec<Value> = serde_json::from_str(
        &std::fs::read_to_string(out.join("counterexamples/index.json")).unwrap(),
    )
    .unwrap();
    assert!(
        !index.is_empty(),
        "the sweep found no counterexample to check"
    );
    let points: Vec<Value> = summary(&out)["config"]["points"]
        .as_array()
        .unwrap()
        .clone();
    for (n, c) in index.iter().enumerate() {
        let file = out
            .join("counterexamples")
            .join(c["file"].as_str().unwrap());
        for name in c["points"].as_array().unwrap() {
            let p = points.iter().find(|p| &p["name"] == name).unwrap();
            let (a, b) = (p["alpha"].as_f64().unwrap(), p["beta"].as_f64().unwrap());
            let pd = t.path().join(format!(
                "pd{n}-{}",
                name.as_str().unwrap().replace(':', "_")
            ));
            crossnorm()
                .args(["phase-diagram", "--problem"])
                .arg(&file)
                .args([
                    "--alpha",
                    &format!("{a}:{a}:1"),
                    "--beta",
                    &format!("{b}:{b}:1"),
                    "--iters",
                    "1000",
                    "--out",
                ])
                .arg(&pd)
                .assert()
                .success();
            assert_eq!(summary(&pd)["diverging"], 1, "{} at {name}", file.display());
        }
    }
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    let base = [
        "stress",
        "--states",
        "5",
        "--features",
        "3",
        "--count",
        "10",
    ];
    let cases: [(&[&str], &str); 7] = [
        (&["--family", "circle"], "--family"),
        (
            &["--family", "dense", "--points", "0.5:0.5,oops"],
            "--points",
        ),
        (&["--family", "dense", "--points", "0.5"], "--points"),
        (&["--family", "dense", "--shard", "3/3"], "--shard"),
        (&["--family", "dense", "--shard", "1/0"], "--shard"),
        (&["--family", "star", "--actions", "3"], "--actions"),
        (
            &["--family", "dense", "--concentration", "0"],
            "--concentration",
        ),
    ];
    for (extra, flag) in cases {
        let a = crossnorm()
            .args(base)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .assert()
            .code(2);
        let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(flag), "{flag}: {err}");
        assert!(!out.exists(), "bad input must leave nothing behind");
    }
    for (flag, value) in [("--states", "0"), ("--features", "0")] {
        let mut args: Vec<&str> = vec![
            "stress",
            "--family",
            "dense",
            "--states",
            "5",
            "--features",
            "3",
            "--count",
            "10",
        ];
        let at = args.iter().position(|a| *a == flag).unwrap();
        args[at + 1] = value;
        let a = crossnorm()
            .args(&args)
            .arg("--out")
            .arg(&out)
            .assert()
            .code(2);
        let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
        assert!(
            err.contains(flag) && err.trim().lines().count() == 1,
            "{err}"
        );
    }
}

#[test]
fn merging_different_settings_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    crossnorm()
        .args([
            "stress",
            "--family",
            "dense",
            "--states",
            "5",
            "--features",
            "3",
            "--count",
            "20",
            "--seed",
            "1",
            "--shard",
            "0/2",
            "--out",
        ])
        .arg(&a)
        .assert()
        .success();
    crossnorm()
        .args([
            "stress",
            "--family",
            "dense",
            "--states",
            "5",
            "--features",
            "3",
            "--count",
            "20",
            "--seed",
            "2",
            "--shard",
            "1/2",
            "--out",
        ])
        .arg(&b)
        .assert()
        .success();
    let r = crossnorm()
        .args(["stress", "merge"])
        .arg(&a)
        .arg(&b)
        .arg("--out")
        .arg(t.path().join("m"))
        .assert()
        .code(2);
    let err = String::from_utf8(r.get_output().stderr.clone()).unwrap();
    assert!(
        err.contains("config.seed") && err.trim().lines().count() == 1,
        "{err}"
    );
    // Overlapping (the same shard twice) is refused too.
    let r = crossnorm()
        .args(["stress", "merge"])
        .arg(&a)
        .arg(&a)
        .arg("--out")
        .arg(t.path().join("m2"))
        .assert()
        .code(2);
    assert!(String::from_utf8(r.get_output().stderr.clone())
        .unwrap()
        .contains("index range"));
}

/// An interrupted sweep leaves a readable partial summary.json that says how many MDPs it covers.
#[test]
fn interrupted_sweep_leaves_a_readable_partial_result() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("big");
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("crossnorm"))
        .args([
            "stress",
            "--family",
            "dense",
            "--states",
            "30",
            "--features",
            "10",
            "--count",
            "100000000",
            "--out",
        ])
        .arg(&out)
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !out.join("summary.json").exists() && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    let s = summary(&out);
    assert_eq!(s["complete"], false);
    let covered = s["mdps_covered"].as_u64().unwrap();
    assert!(covered > 0 && covered < 100_000_000);
    assert_eq!(s["families"][0]["mdps"].as_u64().unwrap(), covered);
}

#[test]
fn search_finds_crossnorm_counterexamples_that_reload() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("s");
    crossnorm()
        .args([
            "stress",
            "--family",
            "sparse",
            "--states",
            "5",
            "--features",
            "4",
            "--count",
            "6",
            "--seed",
            "3",
            "--search",
            "--steps",
            "400",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .stdout(predicates::str::contains("search at crossnorm"));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("search.json")).unwrap()).unwrap();
    for r in report["results"].as_array().unwrap() {
        assert!(r["final_rate"].as_f64().unwrap() >= r["start_rate"].as_f64().unwrap());
        if let Some(f) = r["file"].as_str() {
            let pd = t.path().join(format!("pd-{f}"));
            crossnorm()
                .args(["phase-diagram", "--problem"])
                .arg(out.join("counterexamples").join(f))
                .args([
                    "--alpha",
                    "0.5:0.5:1",
                    "--beta",
                    "0.5:0.5:1",
                    "--iters",
                    "1000",
                    "--out",
                ])
                .arg(&pd)
                .assert()
                .success();
            assert_eq!(summary(&pd)["diverging"], 1);
        }
    }
}

/// `stress --sampled batch`: sampled TD per MDP and point against the exact mean on the
/// same minibatches. The same bytes on one and two threads; at (0, 0) both recenter by
/// 0, so the two columns agree; the summary's counts are those of sampled-FAMILY.npy;
/// bad combinations are exit 2.
#[test]
fn sampled_stress_counts_what_the_estimate_breaks() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, threads: &str| {
        let out = dir.path().join(name);
        crossnorm()
            .args(["--threads", threads])
            .args([
                "stress",
                "--family",
                "dense",
                "--states",
                "5",
                "--features",
                "4",
            ])
            .args([
                "--count",
                "12",
                "--points",
                "0.5:0.5,1:0",
                "--sampled",
                "batch",
            ])
            .args([
                "--sampled-batch",
                "16",
                "--sampled-seeds",
                "3",
                "--sampled-iters",
                "3000",
            ])
            .args(["--eta", "0.01", "--out"])
            .arg(&out)
            .assert()
            .success();
        out
    };
    let (a, b) = (run("a", "1"), run("b", "2"));
    let bytes = |d: &Path| std::fs::read(d.join("sampled-dense.npy")).unwrap();
    assert_eq!(bytes(&a), bytes(&b));
    let s = summary(&a);
    assert_eq!(comparable(s.clone()), comparable(summary(&b)));
    assert_eq!(s["config"]["sampled"]["recenter"], "batch");
    let x: ndarray::Array2<f64> = ndarray_npy::read_npy(a.join("sampled-dense.npy")).unwrap();
    // Points: none, (½, ½), (1, 0); columns exact, estimated per point.
    assert_eq!(x.shape(), &[12, 6]);
    for i in 0..12 {
        assert_eq!(x[(i, 0)], x[(i, 1)], "MDP {i} at (0, 0)");
    }
    let fam = &s["sampled"][0];
    assert_eq!(fam["mdps"], 12);
    for (p, pt) in fam["points"].as_array().unwrap().iter().enumerate() {
        let (e, est) = (x.column(2 * p), x.column(2 * p + 1));
        let stable = e.iter().filter(|v| **v <= 0.5).count() as u64;
        let broken = e
            .iter()
            .zip(est.iter())
            .filter(|(e, x)| **e <= 0.5 && **x > 0.5)
            .count() as u64;
        assert_eq!(pt["exact_stable"], stable, "{pt}");
        assert_eq!(pt["broken"], broken, "{pt}");
    }
    for (args, want) in [
        (vec!["--sampled", "exact"], "error: --sampled \"exact\""),
        (vec!["--sampled", "median"], "error: --sampled \"median\""),
        (
            vec!["--sampled", "batch", "--shard", "0/2"],
            "error: --shard 0/2: a sampled sweep",
        ),
        (
            vec!["--sampled", "batch", "--l2", "0.1"],
            "error: --sampled: not combined with",
        ),
        (
            vec!["--sampled", "batch", "--sampled-seeds", "0"],
            "error: --sampled-seeds: value 0",
        ),
    ] {
        let out = dir.path().join("bad");
        let o = crossnorm()
            .args([
                "stress",
                "--family",
                "dense",
                "--states",
                "5",
                "--features",
                "4",
                "--count",
                "3",
            ])
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.starts_with(want), "{args:?}: {err}");
        assert!(!out.exists());
    }
}
