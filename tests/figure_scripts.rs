//! The figure scripts (experiments/fig*.sh) end to end on the pure-Rust toy env with a
//! few hundred steps: every (env, preset, seed) trained in parallel into
//! RESULTS/FIGURE/ENV/PRESET/sK/, the curves and the report drawn; a second call skips
//! every finished run; with TRAIN=0 nothing is trained and the figure is drawn from the
//! finished runs alone; a run interrupted after its last checkpoint is resumed and ends
//! where the uninterrupted run did.
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `experiments/NAME` with the toy-env knobs and `steps`.
fn figure(name: &str, root: &Path, steps: &str) -> Output {
    figure_with(name, root, steps, "1", "1")
}

/// [`figure`] with the TRAIN and THREADS knobs.
fn figure_with(name: &str, root: &Path, steps: &str, train: &str, threads: &str) -> Output {
    toy_script(
        name,
        &[
            ("STEPS", steps.as_ref()),
            ("TRAIN", train.as_ref()),
            ("THREADS", threads.as_ref()),
            ("REPS", "2000".as_ref()),
            ("RESULTS", root.join("results").as_os_str()),
            ("FIG_OUT", root.join("figures").as_os_str()),
        ],
    )
}

/// Runs `experiments/NAME` on the toy env (2 seeds of PointMass-v0, 2 jobs, tiny
/// networks and schedules) with the knobs `vars`, and checks that it succeeds.
fn toy_script(name: &str, vars: &[(&str, &OsStr)]) -> Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments")
        .join(name);
    let out = Command::new("bash")
        .arg(&script)
        .env("CROSSNORM", env!("CARGO_BIN_EXE_crossnorm"))
        .env("SEEDS", "2")
        .env("ENVS", "PointMass-v0")
        .env("JOBS", "2")
        .env(
            "TRAIN_ARGS",
            "--actor-hidden 16,16 --critic-hidden 16,16 --batch-size 32 --start-steps 100 \
             --eval-every 200 --eval-episodes 1 --log-every 200 --checkpoint-every 200",
        )
        .envs(vars.iter().copied())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{name}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn fig1_script_trains_resumes_skips_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let first = String::from_utf8(figure("fig1.sh", root, "600").stdout).unwrap();
    let presets = ["ddpg", "ddpg-layernorm", "ddpg-batchnorm"];
    let run_dir =
        |p: &str, s: u32| -> PathBuf { root.join(format!("results/fig1/PointMass-v0/{p}/s{s}")) };
    for p in presets {
        for s in 0..2 {
            let d = run_dir(p, s);
            assert!(
                first.contains(&format!("start   {}", d.display())),
                "{first}"
            );
            let config: serde_json::Value =
                serde_json::from_str(&read(&d.join("config.json"))).unwrap();
            assert_eq!(config["config"]["preset"], p);
            assert_eq!(config["seed"], s);
            let evals = read(&d.join("evaluations.csv"));
            assert_eq!(evals.lines().last().unwrap().split(',').next(), Some("600"));
            assert_eq!(read(&d.join("finished")).trim(), "600");
        }
    }
    let figs = root.join("figures");
    for f in [
        "curves-PointMass-v0.png",
        "curves-PointMass-v0.svg",
        "report.csv",
        "report.md",
        "intervals.png",
        "intervals.svg",
    ] {
        assert!(figs.join(f).is_file(), "{f} missing");
    }
    let csv = read(&figs.join("report.csv"));
    // 3 presets × 1 env × 2 metrics.
    assert_eq!(csv.lines().count(), 1 + 6, "{csv}");
    assert!(
        csv.contains("ddpg-batchnorm,PointMass-v0,final,2,"),
        "{csv}"
    );
    assert!(read(&figs.join("report.md")).contains("| ddpg-layernorm | ddpg | final |"));

    // Second call: nothing retrained.
    let logs: Vec<String> = presets
        .iter()
        .map(|p| read(&run_dir(p, 0).join("log.csv")))
        .collect();
    let second = String::from_utf8(figure("fig1.sh", root, "600").stdout).unwrap();
    assert_eq!(second.matches("skip    ").count(), 6, "{second}");
    assert!(
        !second.contains("start   ") && !second.contains("resume  "),
        "{second}"
    );
    for (p, log) in presets.iter().zip(&logs) {
        assert_eq!(&read(&run_dir(p, 0).join("log.csv")), log, "{p} retrained");
    }

    // A run interrupted after its last checkpoint (no `finished` marker) is resumed from
    // it and ends with the evaluations of the uninterrupted run.
    let d = run_dir("ddpg-layernorm", 1);
    let before = read(&d.join("evaluations.csv"));
    std::fs::remove_file(d.join("finished")).unwrap();

    // TRAIN=0 draws from the five finished runs, lists the unfinished one as missing and
    // trains nothing.
    let figs_csv = figs.join("report.csv");
    std::fs::remove_file(&figs_csv).unwrap();
    let drawn = String::from_utf8(figure_with("fig1.sh", root, "600", "0", "1").stdout).unwrap();
    assert!(
        drawn.contains(&format!("missing {}", d.display())),
        "{drawn}"
    );
    assert!(drawn.contains("drawing 5 of 6 runs"), "{drawn}");
    assert!(
        !drawn.contains("start   ") && !drawn.contains("resume  ") && !drawn.contains("skip    "),
        "{drawn}"
    );
    assert!(
        !d.join("finished").exists(),
        "TRAIN=0 trained {}",
        d.display()
    );
    let csv = read(&figs_csv);
    assert!(
        csv.contains("ddpg-layernorm,PointMass-v0,final,1,"),
        "{csv}"
    );
    assert!(
        csv.contains("ddpg-batchnorm,PointMass-v0,final,2,"),
        "{csv}"
    );
    // With THREADS=2 (passed on as `train --threads 2`; tests/rl_train.rs checks that the
    // thread count does not change a run).
    let third = String::from_utf8(figure_with("fig1.sh", root, "600", "1", "2").stdout).unwrap();
    assert!(
        third.contains(&format!("resume   {}", d.display())),
        "{third}"
    );
    assert_eq!(third.matches("skip    ").count(), 5, "{third}");
    assert_eq!(read(&d.join("evaluations.csv")), before);
}

/// Every figure script names presets that exist, and the figure column of
/// `crossnorm presets` agrees with the scripts.
#[test]
fn every_figure_script_lists_the_presets_of_its_figure() {
    let out = Command::new(env!("CARGO_BIN_EXE_crossnorm"))
        .arg("presets")
        .output()
        .unwrap();
    let table = String::from_utf8(out.stdout).unwrap();
    for fig in ["1", "2", "3", "4", "7", "8"] {
        let script =
            read(&Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("experiments/fig{fig}.sh")));
        let line = script
            .lines()
            .find(|l| l.starts_with("presets=("))
            .unwrap_or_else(|| panic!("fig{fig}.sh: no presets=( line"));
        let mut listed: Vec<&str> = line
            .trim_start_matches("presets=(")
            .trim_end_matches(')')
            .split_whitespace()
            .collect();
        listed.sort_unstable();
        let mut want: Vec<&str> = table
            .lines()
            .skip(1)
            .filter(|l| {
                l.split_whitespace()
                    .nth(1)
                    .is_some_and(|f| f.split(',').any(|x| x == fig))
            })
            .map(|l| l.split_whitespace().next().unwrap())
            .collect();
        want.sort_unstable();
        assert_eq!(listed, want, "fig{fig}.sh");
    }
}

/// A bad knob is one line naming it and its value, exit code 2, before anything runs.
#[test]
fn a_bad_train_knob_is_refused() {
    for (knob, value, want) in [
        ("TRAIN", "yes", "fig2: TRAIN=yes: expected 0 or 1"),
        (
            "THREADS",
            "0",
            "fig2: THREADS=0: expected a positive integer",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/fig2.sh");
        let out = Command::new("bash")
            .arg(&script)
            .env("CROSSNORM", env!("CARGO_BIN_EXE_crossnorm"))
            .env(knob, value)
            .env("RESULTS", dir.path().join("results"))
            .env("FIG_OUT", dir.path().join("figures"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{knob}={value}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim(), want, "{err}");
        assert!(!dir.path().join("results").exists());
    }
}

/// experiments/fig3-2048-readings.sh with `results` and the table under `root`, and
/// the Fig. 3 runs in `fig3`.
fn readings(root: &Path, fig3: &Path) -> String {
    let out = toy_script(
        "fig3-2048-readings.sh",
        &[
            ("STEPS", "600".as_ref()),
            ("RESULTS", root.join("results").as_os_str()),
            ("FIG3", fig3.as_os_str()),
            ("OUT", root.join("readings.md").as_os_str()),
        ],
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The four readings of the 2048 statistics batch: each trained with its own flags,
/// skipped on a second call, one table row per run; a Fig. 3 run that has finished the
/// steps is used instead of training its variant again.
#[test]
fn readings_script_trains_each_variant_with_its_flags_and_reuses_fig3_runs() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("a");
    let none = dir.path().join("no-fig3");
    let first = readings(&root, &none);
    let run =
        |v: &str, s: u32| root.join(format!("results/fig3-2048-readings/PointMass-v0/{v}/s{s}"));
    let config = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&read(&d.join("config.json"))).unwrap()
    };
    for (v, preset, stats_batch, stats_grad) in [
        ("grad-256", "td3-crossnorm", serde_json::Value::Null, false),
        ("held-256", "td3-crossnorm-2048", 256.into(), false),
        ("held-2048", "td3-crossnorm-2048", 2048.into(), false),
        ("grad-2048", "td3-crossnorm-2048", 2048.into(), true),
    ] {
        for s in 0..2 {
            let d = run(v, s);
            assert!(
                first.contains(&format!("start   {}", d.display())),
                "{first}"
            );
            let c = config(&d);
            assert_eq!(c["config"]["preset"], preset, "{v}");
            assert_eq!(c["config"]["stats_batch"], stats_batch, "{v}");
            assert_eq!(c["config"]["stats_grad"], stats_grad, "{v}");
            assert!(
                first.contains(&format!("| PointMass-v0 | {v} | {s} | ")),
                "{first}"
            );
        }
    }
    let table = read(&root.join("readings.md"));
    assert_eq!(table.lines().count(), 2 + 8, "{table}");
    let second = readings(&root, &none);
    assert_eq!(second.matches("skip    ").count(), 8, "{second}");
    assert!(!second.contains("start   "), "{second}");

    // A Fig. 3 directory with grad-256's seed-0 run (as td3-crossnorm) and, for
    // held-2048's seed 0 (as td3-crossnorm-2048), a run that has not finished the steps.
    let fig3 = dir.path().join("fig3");
    let copy = |from: &Path, to: &Path| {
        std::fs::create_dir_all(to).unwrap();
        for f in ["config.json", "evaluations.csv", "log.csv", "finished"] {
            std::fs::copy(from.join(f), to.join(f)).unwrap();
        }
    };
    copy(
        &run("grad-256", 0),
        &fig3.join("PointMass-v0/td3-crossnorm/s0"),
    );
    let short = fig3.join("PointMass-v0/td3-crossnorm-2048/s0");
    copy(&run("held-2048", 0), &short);
    std::fs::write(short.join("finished"), "400\n").unwrap();
    let other = dir.path().join("b");
    let third = readings(&other, &fig3);
    assert_eq!(third.matches("start   ").count(), 7, "{third}");
    assert!(
        third.contains(&format!(
            "| PointMass-v0 | grad-256 | 0 | {}",
            table
                .lines()
                .find(|l| l.starts_with("| PointMass-v0 | grad-256 | 0 | "))
                .unwrap()
                .trim_start_matches("| PointMass-v0 | grad-256 | 0 | ")
                .rsplit_once(" | `")
                .unwrap()
                .0
        )),
        "the reused run's row differs from the run it copies:\n{third}"
    );
    assert!(third.contains(&format!(
        "`{}`",
        fig3.join("PointMass-v0/td3-crossnorm/s0").display()
    )));
    assert!(
        !third.contains(&format!("`{}`", short.display())),
        "{third}"
    );
}
