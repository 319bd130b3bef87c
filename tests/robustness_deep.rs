//! Robustness of the deep-RL and report commands (issue 34): huge sizes are a one-line
//! error before anything is allocated, hidden-layer lists are checked alike everywhere,
//! corrupted checkpoints are refused, `train --resume` refuses settings it cannot
//! change, evaluations.csv is read by column name by one reader, and a directory that
//! holds a run is never overwritten. Every case runs the real binary in a fresh
//! temporary directory on input the test makes, and checks the exit code, the first
//! line of stderr and what the output directory holds afterwards.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod common;
use common::{crossnorm, read, Train};

/// Every file under `dir` (relative path → bytes); empty if `dir` does not exist.
fn contents(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// Runs `cmd`; asserts exit code 2 and a one-line stderr whose line is `first`
/// (with `first` ending in `…`: starts with the text before it). Returns the line.
fn refused(mut cmd: assert_cmd::Command, first: &str) -> String {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{cmd:?}: stderr {stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{cmd:?}: not one line: {stderr}");
    match first.strip_suffix('…') {
        Some(prefix) => assert!(
            lines[0].starts_with(prefix),
            "{cmd:?}:\n  got  {}\n  want {first}",
            lines[0]
        ),
        None => assert_eq!(lines[0], first, "{cmd:?}"),
    }
    lines[0].to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A short TD3 PointMass run with 16-16 networks and checkpoints every 100 steps.
fn short_run(out: &Path, steps: usize, extra: &[&str]) {
    Train::new("td3", "PointMass-v0", steps, out)
        .hidden("16,16", "16,16")
        .schedule(100, 200, 1)
        .args(&["--checkpoint-every", "100", "--log-every", "200"])
        .args(extra)
        .assert()
        .success();
}

/// Copies the files of run directory `src` into a new directory `dst`.
fn copy_run(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, dst.join(p.file_name().unwrap())).unwrap();
        }
    }
}

// ------------------------------------------------------------------ (2) huge sizes

#[test]
fn train_refuses_huge_sizes_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let train = |flags: &[&str]| {
        Train::new("td3", "PointMass-v0", 100, &out)
            .args(flags)
            .command()
    };
    let cases: [(&[&str], &str); 6] = [
        (
            &["--buffer-capacity", "100000000000000"],
            "error: --buffer-capacity: value 100000000000000 exceeds the limit of 100000000 (docs/cli.md, Limits)",
        ),
        (
            &["--critic-hidden", "100000000,100000000"],
            "error: --critic-hidden: value `100000000,100000000`: width 100000000 exceeds the limit of 65536 units per layer (docs/cli.md, Limits)",
        ),
        (
            &["--actor-hidden", "100000000,100000000"],
            "error: --actor-hidden: value `100000000,100000000`: width 100000000 exceeds the limit of 65536 units per layer (docs/cli.md, Limits)",
        ),
        (
            // Each width within the limit, the network not: 2 × 60000² weights.
            &["--critic-hidden", "60000,60000,60000"],
            "error: --critic-hidden: value `60000,60000,60000` makes a network of 28800720000 bytes, above the limit of 4294967296 bytes (docs/cli.md, Limits)",
        ),
        (
            &["--batch-size", "100000000000000"],
            "error: --batch-size: value 100000000000000 exceeds the limit of 1048576 (docs/cli.md, Limits)",
        ),
        (
            // Rows within the limit, their activations through a 65536-wide layer not.
            &["--batch-size", "1000000", "--critic-hidden", "65536"],
            "error: --batch-size: one layer's activations (2 × rows × widest hidden layer) has 131072000000 elements, above the limit of 1073741824 (docs/cli.md, Limits)",
        ),
    ];
    for (flags, first) in cases {
        refused(train(flags), first);
        assert!(!out.exists(), "{flags:?}: the run directory was created");
    }
    // `1e14` is not an integer: clap's own error (exit 2, flag and value on its first
    // line), nothing allocated either.
    let out_1e14 = train(&["--buffer-capacity", "1e14"]).output().unwrap();
    assert_eq!(out_1e14.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&out_1e14.stderr).lines().next(),
        Some("error: invalid value '1e14' for '--buffer-capacity <BUFFER_CAPACITY>': invalid digit found in string")
    );
    assert!(!out.exists());
    // The same flags within the limits train.
    Train::new("td3", "PointMass-v0", 150, &out)
        .hidden("16,16", "16,16")
        .schedule(100, 150, 1)
        .args(&["--buffer-capacity", "1000", "--batch-size", "32"])
        .assert()
        .success();
    let names: Vec<PathBuf> = contents(&out).into_keys().collect();
    assert_eq!(
        names,
        ["config.json", "evaluations.csv", "log.csv"].map(PathBuf::from),
        "a 150-step run writes no checkpoint"
    );
}

#[test]
fn report_refuses_huge_reps() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    short_run(&run, 400, &[]);
    let out = dir.path().join("report");
    let mut cmd = crossnorm();
    cmd.args([
        "report",
        s(&run),
        "--reps",
        "100000000000",
        "--out",
        s(&out),
    ]);
    refused(
        cmd,
        "error: --reps: value 100000000000 exceeds the limit of 10000000 (docs/cli.md, Limits)",
    );
    assert!(!out.exists());
}

/// A buffer directory of `n` random PointMass-like transitions (obs 3, action 2).
fn write_buffer(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir).unwrap();
    let arr = |w: usize, f: &dyn Fn(usize) -> f32| {
        ndarray::Array2::from_shape_fn((n, w), |(i, j)| f(i * w + j))
    };
    let wave = |k: usize| ((k as f32) * 0.37).sin();
    let write = |name: &str, a: ndarray::Array2<f32>| {
        ndarray_npy::write_npy(dir.join(format!("{name}.npy")), &a).unwrap()
    };
    write("obs", arr(3, &wave));
    write("action", arr(2, &|k| wave(k + 7).clamp(-1.0, 1.0)));
    write("reward", arr(1, &|k| wave(k + 3)));
    write("next_obs", arr(3, &|k| wave(k + 3)));
    write(
        "not_done",
        arr(1, &|k| if k % 50 == 49 { 0.0 } else { 1.0 }),
    );
}

#[test]
fn fixed_buffer_checks_hidden_widths_and_sizes_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let buffer = dir.path().join("buffer");
    write_buffer(&buffer, 200);
    let out = dir.path().join("out");
    let fixed = |flags: &[&str]| {
        let mut cmd = crossnorm();
        cmd.args(["fixed-buffer", "--buffer", s(&buffer), "--out", s(&out)])
            .args(flags);
        cmd
    };
    let cases: [(&[&str], &str); 6] = [
        (
            &["--critic-hidden", "0"],
            "error: --critic-hidden: value `0` is invalid, expected one or more positive widths, comma-separated (e.g. 400,300)",
        ),
        (
            &["--critic-hidden", "16,0"],
            "error: --critic-hidden: value `16,0` is invalid, expected one or more positive widths, comma-separated (e.g. 400,300)",
        ),
        (
            &["--critic-hidden", "100000000,100000000"],
            "error: --critic-hidden: value `100000000,100000000`: width 100000000 exceeds the limit of 65536 units per layer (docs/cli.md, Limits)",
        ),
        (
            &["--critic-hidden", "60000,60000"],
            "error: --critic-hidden: value `60000,60000` makes a network of 14400720004 bytes, above the limit of 4294967296 bytes (docs/cli.md, Limits)",
        ),
        (
            &["--seeds", "100000000000000"],
            "error: --seeds: value 100000000000000 makes 300000000000000 runs (3 variants × 100000000000000 seeds), above the limit of 100000 (docs/cli.md, Limits)",
        ),
        (
            &["--updates", "100000000000000", "--log-every", "1"],
            "error: --updates: value 100000000000000 with --log-every 1 logs 900000000000018 points over 9 runs, above the limit of 100000000 (docs/cli.md, Limits)",
        ),
    ];
    for (flags, first) in cases {
        refused(fixed(flags), first);
        assert!(!out.exists(), "{flags:?}: output written");
    }
    // Within the limits the same command runs.
    let mut ok = fixed(&[
        "--critic-hidden",
        "16,16",
        "--updates",
        "20",
        "--seeds",
        "1",
        "--log-every",
        "10",
        "--variants",
        "none",
    ]);
    ok.assert().success();
    let names: Vec<PathBuf> = contents(&out).into_keys().collect();
    for f in [
        "log.csv",
        "summary.json",
        "fixed-buffer.png",
        "fixed-buffer.svg",
    ] {
        assert!(names.contains(&PathBuf::from(f)), "{f} missing: {names:?}");
    }
}

/// (3) `train` takes the same hidden-layer lists as `fixed-buffer`, with the same check.
#[test]
fn train_refuses_zero_hidden_widths_like_fixed_buffer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    for (flag, value) in [
        ("--critic-hidden", "0"),
        ("--critic-hidden", "16,0"),
        ("--actor-hidden", "0,16"),
    ] {
        let cmd = Train::new("td3", "PointMass-v0", 100, &out)
            .args(&[flag, value])
            .command();
        refused(
            cmd,
            &format!(
                "error: {flag}: value `{value}` is invalid, expected one or more positive widths, comma-separated (e.g. 400,300)"
            ),
        );
        assert!(!out.exists());
    }
}

// ------------------------------------------------------------ (4) corrupt checkpoints

/// The corruptions of a checkpoint's bytes: (what, the bytes after it).
fn corruptions(good: &[u8]) -> Vec<(String, Vec<u8>)> {
    let header_len = u64::from_le_bytes(good[8..16].try_into().unwrap()) as usize;
    let binary = 16 + header_len;
    assert!(good.len() > binary + 64, "the checkpoint holds a buffer");
    let mut out = Vec::new();
    let flip = |at: usize, bit: u8| {
        let mut b = good.to_vec();
        b[at] ^= 1 << bit;
        b
    };
    for (at, bit) in [
        (binary, 0),
        (binary + 1, 7),
        (binary + (good.len() - binary) / 3, 3),
        (binary + (good.len() - binary) / 2, 5),
        (good.len() - 5, 1), // the last byte of the buffer data
        (good.len() - 1, 6), // the checksum itself
        (9, 2),              // the header length
    ] {
        out.push((format!("bit {bit} flipped at byte {at}"), flip(at, bit)));
    }
    // A digit of the JSON header changed (to another digit: still valid JSON).
    let json = &good[16..binary];
    let digits: Vec<usize> = (0..json.len())
        .filter(|&i| json[i].is_ascii_digit())
        .collect();
    for &i in [digits[0], digits[digits.len() / 2], *digits.last().unwrap()].iter() {
        let mut b = good.to_vec();
        b[16 + i] = if json[i] == b'9' { b'8' } else { json[i] + 1 };
        out.push((format!("header digit at byte {} edited", 16 + i), b));
    }
    let mut trailing = good.to_vec();
    trailing.push(0);
    out.push(("one trailing byte".into(), trailing));
    out.push(("last byte cut".into(), good[..good.len() - 1].to_vec()));
    out.push((
        "cut inside the buffer".into(),
        good[..binary + 100].to_vec(),
    ));
    out
}

#[test]
fn corrupted_checkpoints_are_refused_by_resume_and_features() {
    let dir = tempfile::tempdir().unwrap();
    let pristine = dir.path().join("pristine");
    short_run(&pristine, 600, &[]);
    let good = std::fs::read(pristine.join("checkpoint.bin")).unwrap();
    assert_eq!(&good[..8], b"CNCKPT02");
    let cases = corruptions(&good);
    assert!(cases.len() >= 12);
    for (i, (what, bytes)) in cases.iter().enumerate() {
        let run = dir.path().join(format!("c{i}"));
        copy_run(&pristine, &run);
        let ckpt = run.join("checkpoint.bin");
        std::fs::write(&ckpt, bytes).unwrap();
        let before = contents(&run);
        let mut resume = crossnorm();
        resume.args(["train", "--quiet", "--resume", s(&run)]);
        let line = refused(resume, &format!("error: {}: …", ckpt.display()));
        assert!(
            line.contains("checksum mismatch") || line.contains("truncated"),
            "{what}: {line}"
        );
        assert_eq!(contents(&run), before, "{what}: the run directory changed");
        let feat = dir.path().join(format!("f{i}"));
        let mut features = crossnorm();
        features.args(["features", "--run", s(&run), "--out", s(&feat)]);
        let line2 = refused(features, &format!("error: {}: …", ckpt.display()));
        assert_eq!(line, line2, "{what}: train and features differ");
        assert!(!feat.exists(), "{what}: features wrote output");
    }
    // The pristine checkpoint is accepted by both (so the refusals above are the
    // corruptions' doing).
    let feat = dir.path().join("features");
    crossnorm()
        .args(["features", "--run", s(&pristine), "--out", s(&feat)])
        .assert()
        .success();
    assert!(feat.join("problem.json").is_file());
    // Its huge sizes are the buffer's: --eval-rows and --chunk beyond the buffer's rows
    // take all rows (documented), never an allocation of the value given.
    let huge = dir.path().join("features-huge");
    crossnorm()
        .args(["features", "--run", s(&pristine), "--out", s(&huge)])
        .args(["--eval-rows", "18446744073709551615"])
        .args(["--chunk", "18446744073709551615"])
        .assert()
        .success();
    let meta: serde_json::Value = serde_json::from_str(&read(&huge.join("features.json"))).unwrap();
    assert_eq!(meta["eval_rows"], meta["rows"], "{meta}");
    // A writer killed mid-checkpoint left its temporary file: a resume removes it.
    let stale = pristine.join(".checkpoint.bin.tmp-4194305");
    std::fs::write(&stale, &good[..100]).unwrap();
    crossnorm()
        .args([
            "train",
            "--quiet",
            "--resume",
            s(&pristine),
            "--steps",
            "700",
        ])
        .assert()
        .success();
    assert!(!stale.exists(), "the stale temporary file was kept");
}

#[test]
fn checkpoints_without_a_checksum_are_refused_as_an_older_build() {
    let dir = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/checkpoints/td3");
    let run = dir.path().join("old");
    copy_run(&src, &run);
    assert_eq!(&read_bytes(&run.join("checkpoint.bin"))[..8], b"CNCKPT01");
    let before = contents(&run);
    let first = format!(
        "error: {}: written by an older build of crossnorm and has no checksum, so it cannot be checked; start the run again (a new --out) with this build",
        run.join("checkpoint.bin").display()
    );
    let mut resume = crossnorm();
    resume.args(["train", "--quiet", "--resume", s(&run), "--steps", "450"]);
    refused(resume, &first);
    let feat = dir.path().join("feat");
    let mut features = crossnorm();
    features.args(["features", "--run", s(&run), "--out", s(&feat)]);
    refused(features, &first);
    assert_eq!(contents(&run), before);
    assert!(!feat.exists());
}

fn read_bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

// ------------------------------------------------- (5) resume refuses other settings

#[test]
fn resume_refuses_settings_that_differ_from_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    short_run(&run, 600, &["--seed", "4"]);
    let before = contents(&run);
    let d = s(&run);
    let cases: [(&[&str], &str, &str, &str); 12] = [
        (
            &["--env", "Hopper-v5"],
            "--env",
            "Hopper-v5",
            "PointMass-v0",
        ),
        (&["--seed", "5"], "--seed", "5", "4"),
        (&["--critic-lr", "0.0003"], "--critic-lr", "0.0003", "0.001"),
        (&["--actor-lr", "0.01"], "--actor-lr", "0.01", "0.001"),
        (&["--batch-size", "64"], "--batch-size", "64", "256"),
        (
            &["--critic-hidden", "16,32"],
            "--critic-hidden",
            "16,32",
            "16,16",
        ),
        (&["--gamma", "0.9"], "--gamma", "0.9", "0.99"),
        (
            &["--critic-norm", "cross-norm"],
            "--critic-norm",
            "crossnorm",
            "none",
        ),
        (&["--log-every", "100"], "--log-every", "100", "200"),
        (
            &["--checkpoint-every", "50"],
            "--checkpoint-every",
            "50",
            "100",
        ),
        (&["--start-steps", "50"], "--start-steps", "50", "100"),
        (&["--save-buffer"], "--save-buffer", "true", "false"),
    ];
    for (flags, flag, given, saved) in cases {
        let mut cmd = crossnorm();
        cmd.args(["train", "--quiet", "--resume", d, "--steps", "800"])
            .args(flags);
        refused(
            cmd,
            &format!(
                "error: --resume {d}: {flag} {given} differs from the checkpoint's {saved}; a resumed run keeps its settings (omit {flag}, or start a new run with another --out)"
            ),
        );
        assert_eq!(contents(&run), before, "{flags:?}: the run changed");
    }
    let mut cmd = crossnorm();
    cmd.args(["train", "--quiet", "--resume", d, "--preset", "ddpg"]);
    refused(
        cmd,
        &format!(
            "error: --resume {d}: the checkpoint is from preset `td3`, not `ddpg`; resume without --preset or use another --out"
        ),
    );
    assert_eq!(contents(&run), before);
    // Equal values are fine, and so are --steps (extending), --quiet and --threads.
    crossnorm()
        .args(["--threads", "2", "train", "--quiet", "--resume", d])
        .args(["--steps", "800", "--preset", "td3", "--env", "PointMass-v0"])
        .args(["--seed", "4", "--critic-lr", "0.001", "--batch-size", "256"])
        .args([
            "--critic-hidden",
            "16,16",
            "--log-every",
            "200",
            "--start-steps",
            "100",
        ])
        .assert()
        .success();
    let evals = read(&run.join("evaluations.csv"));
    assert!(evals.lines().last().unwrap().starts_with("800,"), "{evals}");
}

// -------------------------------------------- (8, 9) evaluations.csv, one reader

/// A run directory with config.json and the given evaluations.csv text.
fn fake_run(dir: &Path, seed: u64, evaluations: &str) {
    std::fs::create_dir_all(dir).unwrap();
    let config = serde_json::json!({
        "env": "PointMass-v0",
        "seed": seed,
        "config": { "preset": "td3" },
    });
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    std::fs::write(dir.join("evaluations.csv"), evaluations).unwrap();
}

#[test]
fn report_and_plot_read_evaluations_by_column_name_and_refuse_the_same_files() {
    let dir = tempfile::tempdir().unwrap();
    let good = "step,mean_return,std_return\n0,1.5,0.5\n100,4,1\n200,9.25,2\n";
    let cases = [
        (
            "step,std_return\n0,0.5\n100,1\n",
            "no column `mean_return` in the header `step,std_return` (expected step,mean_return,std_return)",
        ),
        (
            "mean_return,std_return\n1,0.5\n",
            "no column `step` in the header `mean_return,std_return` (expected step,mean_return,std_return)",
        ),
        (
            "step,mean_return,std_return\n0,1,0\n100,NaN,0\n",
            "line 3: mean_return at step 100 is NaN; expected a finite number",
        ),
        (
            "step,mean_return,std_return\n0,1,0\n100,inf,0\n",
            "line 3: mean_return at step 100 is inf; expected a finite number",
        ),
        (
            "step,mean_return,std_return\n0,1,0\n200,2,0\n100,3,0\n",
            "line 4: step 100 follows step 200; expected increasing steps",
        ),
        (
            "step,mean_return,std_return\n0,1,0\n100,2,0\n100,3,0\n",
            "line 4: step 100 follows step 100; expected increasing steps",
        ),
        (
            "step,mean_return,std_return\n0,1,0\n100,2\n",
            "line 3: 2 fields, but the header has 3",
        ),
    ];
    for (i, (text, why)) in cases.iter().enumerate() {
        let run = dir.path().join(format!("bad{i}"));
        fake_run(&run, 0, text);
        let first = format!("error: {}: {why}", run.join("evaluations.csv").display());
        let out = dir.path().join(format!("out{i}"));
        let mut report = crossnorm();
        report.args(["report", s(&run), "--reps", "2000", "--out", s(&out)]);
        refused(report, &first);
        let mut plot = crossnorm();
        plot.args(["plot", "curves", s(&run), "--out", s(&out)]);
        refused(plot, &first);
        assert!(!out.exists(), "case {i}: output written");
    }
    // Columns in another order (and one more) read the same as train's own layout.
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    fake_run(&a, 0, good);
    fake_run(
        &b,
        0,
        "std_return,extra,mean_return,step\n0.5,x,1.5,0\n1,y,4,100\n2,z,9.25,200\n",
    );
    let report = |run: &Path, out: &Path| {
        crossnorm()
            .args(["report", s(run), "--reps", "2000", "--out", s(out)])
            .assert()
            .success();
        read(&out.join("report.csv"))
    };
    let (ra, rb) = (
        report(&a, &dir.path().join("ra")),
        report(&b, &dir.path().join("rb")),
    );
    assert_eq!(ra, rb);
    // final = the mean of the last 10 % of the steps (step 200: 9.25); auc = the
    // trapezoids' area (275 + 662.5) over 200 steps.
    assert!(
        ra.contains("td3,PointMass-v0,final,1,9.25,9.25,9.25,9.25"),
        "{ra}"
    );
    assert!(ra.contains("td3,PointMass-v0,auc,1,4.6875,"), "{ra}");
    let figs = dir.path().join("figs");
    crossnorm()
        .args(["plot", "curves", s(&b), "--out", s(&figs)])
        .assert()
        .success();
    assert!(figs.join("curves-PointMass-v0.svg").is_file());
}

// ------------------------------------------------ (15) a run is never overwritten

#[test]
fn train_refuses_a_directory_that_holds_a_run() {
    let dir = tempfile::tempdir().unwrap();
    // A finished run without a checkpoint (it ended before the first one).
    let run = dir.path().join("run");
    Train::new("td3", "PointMass-v0", 300, &run)
        .hidden("16,16", "16,16")
        .schedule(100, 150, 1)
        .args(&["--checkpoint-every", "100000"])
        .assert()
        .success();
    assert!(!run.join("checkpoint.bin").exists());
    let before = contents(&run);
    let again = |out: &Path| {
        Train::new("td3", "PointMass-v0", 300, out)
            .hidden("16,16", "16,16")
            .command()
    };
    let refusal = |out: &Path, found: &str| {
        format!(
            "error: --out {}: already holds a run ({found}); use --resume {} if it has a checkpoint, or another --out",
            out.display(),
            out.display()
        )
    };
    refused(again(&run), &refusal(&run, "config.json"));
    assert_eq!(contents(&run), before, "the finished run was changed");
    // Any one of the run's files, or the experiment scripts' `finished` marker, is enough.
    for name in ["evaluations.csv", "log.csv", "finished", "config.json"] {
        let d = dir.path().join(format!("only-{name}"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(name), b"x").unwrap();
        refused(again(&d), &refusal(&d, name));
        assert_eq!(contents(&d).len(), 1, "{name}: files written");
    }
    // An empty existing directory (or one with unrelated files) is fine.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("train.out"), b"").unwrap();
    again(&empty).args(["--steps", "150"]).assert().success();
    assert!(empty.join("config.json").is_file());
}
