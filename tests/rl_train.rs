//! End-to-end tests of `crossnorm train` / `crossnorm presets` on the pure-Rust toy env
//! (no Python): determinism, resume = uninterrupted, learning, every preset, buffer
//! export, bad input. Networks are shrunk with overrides so that the suite stays fast;
//! the agents' code paths are the same at any width.
use std::path::Path;

mod common;
use common::{crossnorm, evaluations, read, Train};

/// A short PointMass run; `extra` adds or overrides flags.
fn train(out: &Path, preset: &str, steps: usize, extra: &[&str]) -> assert_cmd::assert::Assert {
    Train::new(preset, "PointMass-v0", steps, out)
        .hidden("32,32", "32,32")
        .schedule(200, 250, 2)
        .args(&["--log-every", "250"])
        .args(extra)
        .assert()
}

/// `crossnorm train --quiet --resume DIR` plus `extra` flags.
fn resume(dir: &Path, extra: &[&str]) -> assert_cmd::assert::Assert {
    crossnorm()
        .args(["train", "--quiet", "--resume", dir.to_str().unwrap()])
        .args(extra)
        .assert()
}

#[test]
fn same_seed_gives_the_same_evaluations_file() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    train(&a, "td3", 1000, &["--seed", "7"]).success();
    train(&b, "td3", 1000, &["--seed", "7"]).success();
    train(&c, "td3", 1000, &["--seed", "8"]).success();
    assert_eq!(
        read(&a.join("evaluations.csv")),
        read(&b.join("evaluations.csv"))
    );
    assert_eq!(read(&a.join("config.json")), read(&b.join("config.json")));
    assert_ne!(
        read(&a.join("evaluations.csv")),
        read(&c.join("evaluations.csv"))
    );
    // One evaluation at step 0 and one every 250 steps.
    let steps: Vec<usize> = evaluations(&a).iter().map(|e| e.0).collect();
    assert_eq!(steps, [0, 250, 500, 750, 1000]);
}

/// A run stopped early and resumed ends exactly where an uninterrupted run does, for a
/// preset with target networks (td3) and one whose normalizer state matters
/// (CrossRenorm, renorm switched on mid-run so the restored step counters count):
/// evaluations.csv and config.json byte for byte, log.csv apart from its timing column,
/// the row spanning the resume point included (the checkpoint keeps the log row's sums).
#[test]
fn resume_equals_uninterrupted() {
    for (preset, extra) in [
        ("td3", vec![]),
        ("td3-crossrenorm", vec!["--renorm-start", "300"]),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let (full, part) = (dir.path().join("full"), dir.path().join("part"));
        let mut flags = extra.clone();
        flags.extend(["--checkpoint-every", "100", "--seed", "3"]);
        train(&full, preset, 1500, &flags).success();
        train(&part, preset, 700, &flags).success();
        assert!(
            part.join("checkpoint.bin").is_file(),
            "{preset}: no checkpoint written"
        );
        resume(&part, &["--steps", "1500"]).success();
        assert_eq!(
            read(&full.join("evaluations.csv")),
            read(&part.join("evaluations.csv")),
            "{preset}: resumed run differs from the uninterrupted one"
        );
        assert_eq!(
            read(&full.join("config.json")),
            read(&part.join("config.json"))
        );
        let log = read(&part.join("log.csv"));
        let steps: Vec<&str> = log
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        assert_eq!(
            steps,
            ["250", "500", "750", "1000", "1250", "1500"],
            "{preset}: log rows after resume"
        );
        assert_eq!(
            log_without_timing(&full),
            log_without_timing(&part),
            "{preset}: log.csv of the resumed run differs from the uninterrupted one"
        );
    }
}

/// TD3 learns the toy task: a random policy scores ≈ 40 (the point drifts out of the
/// reward's reach), a policy that holds the point at the origin ≈ 190 of at most 200.
/// In this configuration seeds 0–3 score 177–196 at 3000 steps (untrained: 26–50); 150
/// leaves room.
#[test]
fn td3_learns_point_mass() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    train(
        &out,
        "td3",
        3000,
        &[
            "--actor-hidden",
            "64,64",
            "--critic-hidden",
            "64,64",
            "--eval-every",
            "1000",
            "--eval-episodes",
            "5",
        ],
    )
    .success();
    let evals = evaluations(&out);
    let (first, last) = (evals[0].1, evals.last().unwrap().1);
    assert!(first < 100.0, "untrained policy scores {first}");
    assert!(
        last > 150.0,
        "TD3 after 3000 steps scores {last}, expected > 150 (evaluations {evals:?})"
    );
}

/// Every preset trains a few hundred steps with finite evaluations and losses.
#[test]
fn every_preset_runs_with_finite_outputs() {
    let out = crossnorm().args(["presets", "--json"]).output().unwrap();
    assert!(out.status.success());
    let presets: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<String> = presets.as_object().unwrap().keys().cloned().collect();
    for want in [
        "ddpg",
        "ddpg-layernorm",
        "ddpg-batchnorm",
        "ddpg-no-tn",
        "ddpg-no-tn-layernorm",
        "ddpg-crossnorm",
        "td3",
        "td3-no-tn-layernorm",
        "td3-crossnorm",
        "td3-crossnorm-2048",
        "td3-crossrenorm",
        "sac",
        "td3-fig4",
        "ddpg-batchrenorm-no-tn",
        "td3-crossrenorm-alpha1",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "preset {want} missing from `crossnorm presets`"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    for name in &names {
        let out = dir.path().join(name);
        // Batch 64 so that the 2048 preset's statistics pass stays small here too.
        let stats = if name == "td3-crossnorm-2048" {
            vec!["--batch-size", "64", "--stats-batch", "256"]
        } else {
            vec![]
        };
        train(&out, name, 400, &stats).success();
        for (step, mean, std) in evaluations(&out) {
            assert!(
                mean.is_finite() && std.is_finite(),
                "{name}: evaluation at {step} not finite"
            );
        }
        let log = read(&out.join("log.csv"));
        let row = log
            .lines()
            .nth(1)
            .unwrap_or_else(|| panic!("{name}: empty log"));
        let fields: Vec<&str> = row.split(',').collect();
        for (i, field) in fields.iter().enumerate().take(5).skip(2) {
            let v: f64 = field
                .parse()
                .unwrap_or_else(|_| panic!("{name}: log column {i} = `{field}`"));
            assert!(v.is_finite(), "{name}: log column {i} not finite");
        }
        let config: serde_json::Value =
            serde_json::from_str(&read(&out.join("config.json"))).unwrap();
        assert_eq!(config["config"]["preset"], name.as_str());
    }
}

#[test]
fn save_buffer_writes_npy_arrays() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    train(&out, "td3", 300, &["--save-buffer"]).success();
    let load = |name: &str| -> ndarray::Array2<f32> {
        ndarray_npy::read_npy(out.join("buffer").join(format!("{name}.npy"))).unwrap()
    };
    assert_eq!(load("obs").dim(), (300, 4));
    assert_eq!(load("action").dim(), (300, 2));
    assert_eq!(load("reward").dim(), (300, 1));
    assert_eq!(load("next_obs").dim(), (300, 4));
    let not_done = load("not_done");
    assert!(not_done.iter().all(|&v| v == 0.0 || v == 1.0));
    // Stored actions are normalized to [−1, 1] per dimension.
    assert!(load("action").iter().all(|a| (-1.0..=1.0).contains(a)));
}

fn assert_exit_2(assert: assert_cmd::assert::Assert, needle: &str) {
    let out = assert.get_output().clone();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(
        stderr.contains(needle),
        "stderr `{stderr}` lacks `{needle}`"
    );
    assert_eq!(
        stderr.trim().lines().count(),
        1,
        "error must be one line: {stderr}"
    );
}

/// The other reading of the 2048 preset (the gradient through the statistics batch)
/// runs end to end, is recorded in config.json, and trains differently from the
/// preset's held statistics on the same seed.
#[test]
fn stats_grad_reading_runs_and_differs_from_held_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let small = ["--batch-size", "64", "--stats-batch", "256"];
    let (held, through) = (dir.path().join("held"), dir.path().join("through"));
    train(&held, "td3-crossnorm-2048", 500, &small).success();
    let grad = [&small[..], &["--stats-grad", "true"]].concat();
    train(&through, "td3-crossnorm-2048", 500, &grad).success();
    let config = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&read(&d.join("config.json"))).unwrap()
    };
    assert_eq!(config(&held)["config"]["stats_grad"], false);
    assert_eq!(config(&through)["config"]["stats_grad"], true);
    let (e_held, e_through) = (evaluations(&held), evaluations(&through));
    assert!(e_through.iter().all(|e| e.1.is_finite() && e.2.is_finite()));
    let last = |e: &[(usize, f64, f64)]| e.last().unwrap().1;
    assert_ne!(
        last(&e_held),
        last(&e_through),
        "the two readings gave the same run"
    );
}

/// DIR/log.csv without its wall-clock column (`updates_per_s`), the only column that
/// may differ between two runs of the same seed.
fn log_without_timing(dir: &Path) -> String {
    let text = read(&dir.join("log.csv"));
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "updates_per_s")
        .expect("log.csv has an updates_per_s column");
    text.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(col);
            f.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Same seed, same run at one and two threads: the twin critics (and the 2048 preset's
/// statistics pass) run on two threads when there are two, and each critic's arithmetic
/// is its own, so the files are the same bit for bit. The reduced reproduction relies
/// on it when it resumes a run with `--threads 2` on a core left free.
#[test]
fn thread_count_does_not_change_a_run() {
    let cases: [(&str, &[&str]); 4] = [
        ("td3", &[]),
        (
            "td3-crossnorm-2048",
            &["--batch-size", "64", "--stats-batch", "256"],
        ),
        ("td3-crossrenorm", &["--renorm-start", "300"]),
        ("sac", &[]),
    ];
    for (preset, extra) in cases {
        let dir = tempfile::tempdir().unwrap();
        let (one, two) = (dir.path().join("one"), dir.path().join("two"));
        let flags = |t: &'static str| [extra, &["--seed", "5", "--threads", t]].concat();
        train(&one, preset, 700, &flags("1")).success();
        train(&two, preset, 700, &flags("2")).success();
        assert_eq!(
            read(&one.join("evaluations.csv")),
            read(&two.join("evaluations.csv")),
            "{preset}: evaluations differ between 1 and 2 threads"
        );
        assert_eq!(
            log_without_timing(&one),
            log_without_timing(&two),
            "{preset}: log.csv differs between 1 and 2 threads"
        );
    }
}

#[test]
fn bad_input_is_a_one_line_error_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    assert_exit_2(
        train(&out, "td4", 100, &[]),
        "unknown preset `td4`; known presets: ddpg",
    );
    assert_exit_2(
        crossnorm().args(["presets", "nope"]).assert(),
        "unknown preset `nope`",
    );
    assert_exit_2(
        Train::new("td3", "NoSuchEnv-v0", 10, &out).assert(),
        "NoSuchEnv-v0",
    );
    assert!(
        !out.exists(),
        "a rejected run must not create its directory"
    );
    assert_exit_2(train(&out, "td3", 100, &["--tau", "0"]), "`tau` = 0");
    assert_exit_2(
        train(&out, "td3-crossnorm", 100, &["--stats-grad", "true"]),
        "`stats_grad` = true",
    );
    // The CrossQ settings: an actor normalization only for SAC and an even batch,
    // Adam's betas in [0, 1), renorm bounds that are numbers.
    assert_exit_2(
        train(&out, "crossq-256", 100, &["--algo", "td3"]),
        "`actor_norm` = batchrenorm",
    );
    assert_exit_2(
        train(&out, "crossq-256", 100, &["--batch-size", "255"]),
        "`batch_size` = 255",
    );
    assert_exit_2(
        train(&out, "crossq-256", 100, &["--adam-beta1", "1"]),
        "`adam_beta1` = 1",
    );
    assert_exit_2(
        train(&out, "crossq-256", 100, &["--renorm-r-max", "NaN"]),
        "`renorm_r_max/renorm_d_max` = NaN/5",
    );
    assert_exit_2(
        train(&out, "td3-crossrenorm", 100, &["--renorm-d-max", "NaN"]),
        "`renorm_r_max/renorm_d_max` = 3/NaN",
    );

    // A checkpoint from another preset is refused and left intact.
    train(&out, "td3", 600, &["--checkpoint-every", "100"]).success();
    let ckpt = out.join("checkpoint.bin");
    let before = std::fs::read(&ckpt).unwrap();
    assert_exit_2(
        resume(&out, &["--preset", "ddpg"]),
        "checkpoint is from preset `td3`",
    );
    assert_eq!(std::fs::read(&ckpt).unwrap(), before);
    // Starting a new run over an existing one is refused too.
    assert_exit_2(train(&out, "td3", 600, &[]), "already holds a run");
    // A corrupt checkpoint is a clear error.
    std::fs::write(&ckpt, b"garbage").unwrap();
    assert_exit_2(resume(&out, &[]), "checkpoint");
}

#[test]
fn plot_curves_writes_png_and_svg_per_env() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("s0"), dir.path().join("s1"));
    train(&a, "td3", 500, &["--seed", "0"]).success();
    train(&b, "td3", 500, &["--seed", "1"]).success();
    let figs = dir.path().join("figs");
    crossnorm()
        .args([
            "plot",
            "curves",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--out",
            figs.to_str().unwrap(),
        ])
        .assert()
        .success();
    let png = std::fs::read(figs.join("curves-PointMass-v0.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
    assert!(read(&figs.join("curves-PointMass-v0.svg")).contains("td3 (2 seeds)"));
    assert_exit_2(
        crossnorm()
            .args(["plot", "curves", dir.path().to_str().unwrap()])
            .assert(),
        "config.json",
    );
}

/// A checkpoint write that fails part-way, as on a full disk: writes beyond a size
/// limit fail with EFBIG (RLIMIT_FSIZE via util-linux `prlimit`, SIGXFSZ ignored), the
/// same error path as ENOSPC, without needing a full disk. The limit sits just above
/// the first run's checkpoint, so the resumed run's next (larger) one cannot be written:
/// exit 2, the last checkpoint intact, no temporary file left, and the run resumes.
#[test]
fn a_failed_checkpoint_write_is_an_error_and_keeps_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    train(&out, "td3", 600, &["--checkpoint-every", "100"]).success();
    let ckpt = out.join("checkpoint.bin");
    let before = std::fs::read(&ckpt).unwrap();
    let limit = before.len() + 512;
    assert_exit_2(
        assert_cmd::Command::new("sh")
            .arg("-c")
            .arg(r#"trap "" XFSZ; exec prlimit --fsize="$LIMIT" "$0" "$@""#)
            .arg(assert_cmd::cargo::cargo_bin("crossnorm"))
            .args([
                "train",
                "--quiet",
                "--resume",
                out.to_str().unwrap(),
                "--steps",
                "3000",
            ])
            .env("LIMIT", limit.to_string())
            .assert(),
        "cannot write checkpoint",
    );
    assert_eq!(
        std::fs::read(&ckpt).unwrap(),
        before,
        "last checkpoint intact"
    );
    let tmp: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(tmp.is_empty(), "temporary files left: {tmp:?}");
    resume(&out, &["--steps", "700"]).success();
}
