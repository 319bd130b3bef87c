//! Regression tests of the linear half's hostile-input defects (issue 34): each makes
//! a small input, runs the real binary, and asserts the exit code, the first line of
//! stderr and what the output directory holds afterwards.
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use assert_cmd::Command;

mod common;
use common::crossnorm;

/// The first line of a finished command's stderr.
fn first_line(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .next()
        .unwrap_or("")
        .to_string()
}

/// Run `cmd`, expect exit code 2 and return the first line of stderr.
fn fails_with_2(cmd: &mut Command) -> String {
    let out = cmd.timeout(Duration::from_secs(60)).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "expected exit 2, got {:?}; stderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    first_line(&out)
}

/// The names in `dir`, sorted (hidden ones included).
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// mdps/baird.json with `edit` applied, written into `dir`.
fn baird_with(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/mdps/baird.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    edit(&mut v);
    let p = dir.join("edited.json");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    p
}

fn phase(problem: &Path, out: &Path) -> Command {
    let mut c = crossnorm();
    c.args([
        "phase-diagram",
        "--alpha=0:1:5",
        "--beta=0:1:4",
        "--iters",
        "500",
    ])
    .arg("--problem")
    .arg(problem)
    .arg("--out")
    .arg(out);
    c
}

// (1) A problem whose V̄(θ₀) overflows float64 hung in the plotter; it is refused at
// load, naming the field, and the largest accepted magnitude solves and draws.
#[test]
fn overflowing_theta0_or_feature_is_refused_not_hung() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let p = baird_with(dir.path(), |v| v["theta0"][0] = serde_json::json!(1e300));
    let line = fails_with_2(&mut phase(&p, &out));
    assert_eq!(
        line,
        format!(
            "error: {}: field \"theta0[0]\": value 1e300 is above the magnitude limit 1e50 \
             (products of such numbers overflow float64), expected |x| ≤ 1e50",
            p.display()
        )
    );
    assert!(!out.exists(), "nothing may be written");

    let p = baird_with(dir.path(), |v| {
        v["state_features"][2][7] = serde_json::json!(-1e200)
    });
    let line = fails_with_2(&mut phase(&p, &out));
    assert!(
        line.contains("field \"state_features[2][7]\": value -1e200 is above the magnitude limit"),
        "{line}"
    );
    assert!(!out.exists());

    // At the limit: solved, drawn, every map finite.
    let p = baird_with(dir.path(), |v| {
        v["theta0"][0] = serde_json::json!(1e50);
        v["state_features"][0][0] = serde_json::json!(1e50);
    });
    phase(&p, &out)
        .timeout(Duration::from_secs(60))
        .assert()
        .success();
    let grid: ndarray::Array2<f64> = ndarray_npy::read_npy(out.join("grid.npy")).unwrap();
    assert!(grid.iter().all(|v| v.is_finite()), "{grid:?}");
    assert!(out.join("heatmap.png").is_file());
}

// (12) A non-finite --vmax was written to summary.json as null.
#[test]
fn non_finite_vmax_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    for v in ["nan", "inf", "-inf"] {
        let line = fails_with_2(phase(Path::new("baird"), &out).arg(format!("--vmax={v}")));
        let shown = v.replace("nan", "NaN");
        assert_eq!(
            line,
            format!("error: --vmax: value {shown} is invalid, expected a finite top of the colour scale")
        );
        assert!(!out.exists());
    }
}

// (2) Huge grids and counts aborted the process in the allocator.
#[test]
fn huge_sizes_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let line = fails_with_2(
        crossnorm()
            .args([
                "phase-diagram",
                "--problem",
                "baird",
                "--alpha=0:1:100000000000",
            ])
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(
        line,
        "error: --alpha \"0:1:100000000000\": COUNT 100000000000 exceeds the limit of 100000 \
         points per axis (docs/cli.md, Limits)"
    );
    let line = fails_with_2(
        crossnorm()
            .args([
                "phase-diagram",
                "--problem",
                "baird",
                "--beta=0:1:18446744073709551615",
            ])
            .arg("--out")
            .arg(&out),
    );
    assert!(
        line.starts_with("error: --beta \"0:1:18446744073709551615\": COUNT"),
        "{line}"
    );
    let line = fails_with_2(
        crossnorm()
            .args([
                "phase-diagram",
                "--problem",
                "baird",
                "--alpha=0:1:100000",
                "--beta=0:1:100000",
            ])
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(
        line,
        "error: --alpha/--beta: the grid (α × β) has 10000000000 elements, above the limit \
         of 100000000 (docs/cli.md, Limits)"
    );
    let line = fails_with_2(
        crossnorm()
            .args([
                "phase-diagram",
                "--problem",
                "random-baird",
                "--features",
                "100000000000",
            ])
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(
        line,
        "error: --features: value 100000000000 exceeds the limit of 4096 features (docs/cli.md, Limits)"
    );
    let line = fails_with_2(
        crossnorm()
            .args(["--threads", "100000", "phase-diagram", "--problem", "baird"])
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(
        line,
        "error: --threads: value 100000 exceeds the limit of 1024 (docs/cli.md, Limits)"
    );
    assert!(!out.exists(), "nothing may be written");
}

// (14) An MDP file without `transitions` was read as a problem file, and the error
// named a field the file has ("unknown field `actions`").
#[test]
fn mdp_file_without_transitions_names_transitions() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let p = baird_with(dir.path(), |v| {
        v.as_object_mut().unwrap().remove("transitions");
    });
    let line = fails_with_2(&mut phase(&p, &out));
    assert_eq!(
        line,
        format!(
            "error: {}: field \"transitions\": is missing, expected P(s'|s, a) for every state \
             and action (an MDP file)",
            p.display()
        )
    );
    let p = dir.path().join("neither.json");
    std::fs::write(&p, r#"{"name": "x", "gamma": 0.9}"#).unwrap();
    let line = fails_with_2(&mut phase(&p, &out));
    assert!(
        line.contains("field \"transitions\": is missing, and so are `phi` and `moments`"),
        "{line}"
    );
    assert!(!out.exists());
}

/// The bytes of every file of a directory, by name.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    names(dir)
        .into_iter()
        .map(|n| {
            let b = std::fs::read(dir.join(&n)).unwrap();
            (n, b)
        })
        .collect()
}

// (6) A re-run that failed part-way (here: a file-size limit, as a full disk) left its
// new grid.npy beside the old summary.json; a new run left the old run's extras.
#[test]
fn a_run_appears_whole_and_replaces_the_old_one_whole() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let baird = Path::new("baird");
    phase(baird, &out).arg("--lambda-star").assert().success();
    let before = contents(&out);
    assert!(names(&out).contains(&"lambda_star.npy".to_string()));

    // A re-run with --iters 700 whose writes fail past 4 KiB (heatmap.png is larger).
    let mut cmd = std::process::Command::new(assert_cmd::cargo::cargo_bin("crossnorm"));
    cmd.args([
        "phase-diagram",
        "--problem",
        "baird",
        "--alpha=0:1:5",
        "--beta=0:1:4",
    ])
    .args(["--iters", "700", "--out"])
    .arg(&out);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // Ignored, SIGXFSZ turns a write past the limit into EFBIG, as ENOSPC would.
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: 4096,
                rlim_max: 4096,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let failed = cmd.output().unwrap();
    assert_eq!(failed.status.code(), Some(2), "{failed:?}");
    assert!(
        first_line(&failed).contains("cannot write"),
        "{}",
        first_line(&failed)
    );
    assert_eq!(
        contents(&out),
        before,
        "the failed run must leave the old result as it was"
    );

    // A new run without --lambda-star: none of the old run's files stay.
    phase(baird, &out).assert().success();
    assert_eq!(
        names(&out),
        [
            "grid.npy",
            "heatmap.png",
            "heatmap.svg",
            "problem.json",
            "rate.npy",
            "summary.json"
        ]
    );
    // A tile into the same directory replaces the run with the tile's set.
    phase(baird, &out)
        .args(["--tile", "0/2"])
        .assert()
        .success();
    assert_eq!(
        names(&out),
        [
            "grid.npy",
            "pixels.npy",
            "problem.json",
            "rate.npy",
            "summary.json"
        ]
    );
}

// (7) The temporaries of a writer killed mid-write stayed forever.
#[test]
fn temporaries_of_killed_writers_are_cleaned() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    // PID 4194305 is above Linux's largest pid_max (2^22): no process has it.
    std::fs::write(out.join(".heatmap.png.tmp-4194305"), b"partial").unwrap();
    std::fs::create_dir(out.join(".staged.tmp-4194305")).unwrap();
    std::fs::write(out.join(".staged.tmp-4194305/grid.npy"), b"partial").unwrap();
    std::fs::write(out.join("notes.txt"), b"the user's").unwrap();
    phase(Path::new("baird"), &out).assert().success();
    assert_eq!(
        names(&out),
        [
            "grid.npy",
            "heatmap.png",
            "heatmap.svg",
            "notes.txt",
            "problem.json",
            "rate.npy",
            "summary.json"
        ]
    );
}
