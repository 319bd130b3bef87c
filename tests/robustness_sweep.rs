//! Robustness of `stress`, `sweep` and the merges (issue 34): huge sizes are refused
//! before anything is allocated, killed writers' leftovers are cleaned by the next run,
//! merges refuse corrupted inputs, no value can inject a line into the batch script,
//! and errors name the flag that was typed. Every test runs the real binary in a fresh
//! temporary directory, on input it makes itself, and checks the exit code, the first
//! line of stderr and what is left in the output directory.
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

mod common;
use common::crossnorm;

/// A PID above Linux's pid_max (2²²): no process has it, so its temporaries are stale.
const DEAD_PID: u32 = 4_194_305;

/// Run `crossnorm ARGS`; (exit code, first line of stderr).
fn run(args: &[&str]) -> (i32, String) {
    let out = crossnorm().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (
        out.status.code().expect("exited, not killed by a signal"),
        err.lines().next().unwrap_or("").to_string(),
    )
}

/// `crossnorm ARGS` must exit 2 with exactly `first` as the first line of stderr.
fn refused(args: &[&str], first: &str) {
    let (code, line) = run(args);
    assert_eq!(code, 2, "{args:?}: {line}");
    assert_eq!(line, first, "{args:?}");
}

/// `crossnorm ARGS` must succeed.
fn ok(args: &[&str]) {
    let out = crossnorm().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every path under `dir`, relative to it (directories too), sorted.
fn tree(dir: &Path) -> BTreeSet<String> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeSet<String>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            out.insert(p.strip_prefix(root).unwrap().to_string_lossy().into_owned());
            if p.is_dir() {
                walk(root, &p, out);
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(dir, dir, &mut out);
    out
}

/// Every file under `dir` with its bytes (to show a refused merge left inputs as they were).
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    tree(dir)
        .into_iter()
        .filter(|p| dir.join(p).is_file())
        .map(|p| {
            let b = std::fs::read(dir.join(&p)).unwrap();
            (p, b)
        })
        .collect()
}

// ---------------------------------------------------------------- (2) huge sizes

const SMALL: [&str; 9] = [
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

/// `stress` with SMALL's sizes, `name` set to `value`, into `out`.
fn stress_with(name: &str, value: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = SMALL.iter().map(|x| x.to_string()).collect();
    match a.iter().position(|x| x == name) {
        Some(i) => a[i + 1] = value.to_string(),
        None => a.extend([name.to_string(), value.to_string()]),
    }
    a.extend(extra.iter().map(|x| x.to_string()));
    a.extend(["--out".to_string(), s(out).to_string()]);
    a
}

#[test]
fn huge_stress_sizes_are_refused_before_anything_is_allocated() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cases: [(&str, &str, &[&str], &str); 9] = [
        (
            "--states",
            "100000000",
            &[],
            "error: --states: value 100000000 exceeds the limit of 10000 (docs/cli.md, Limits)",
        ),
        (
            "--features",
            "100000000",
            &[],
            "error: --features: value 100000000 exceeds the limit of 4096 (docs/cli.md, Limits)",
        ),
        (
            "--actions",
            "100000000",
            &[],
            "error: --actions: value 100000000 exceeds the limit of 10000 (docs/cli.md, Limits)",
        ),
        (
            "--count",
            "18446744073709551615",
            &[],
            "error: --count: value 18446744073709551615 exceeds the limit of 1000000000 (docs/cli.md, Limits)",
        ),
        (
            "--line",
            "100000000",
            &[],
            "error: --line: value 100000000 exceeds the limit of 1000000 (docs/cli.md, Limits)",
        ),
        // Each size within its limit, the MDP (n·A·n transitions) above its own.
        (
            "--states",
            "10000",
            &[],
            "error: --states 10000 --actions 2 --features 3: one MDP holds 200100003 numbers (n·A·n transitions and the features), above the limit of 100000000 (docs/cli.md, Limits)",
        ),
        // A count within the limit whose rates would not fit; a shard of it does.
        (
            "--count",
            "1000000000",
            &[],
            "error: --count 1000000000: 1000000000 MDPs × 5 points × 1 families are 5000000000 values, above the limit of 1073741824 (docs/cli.md, Limits); use --shard I/N",
        ),
        (
            "--count",
            "1000000000",
            &["--lambda-star", "--shard", "1/2"],
            "error: --count 1000000000 --shard 1/2: 500000000 MDPs × 5 points × 1 families × 2 (λ*) are 5000000000 values, above the limit of 1073741824 (docs/cli.md, Limits); use --shard I/N",
        ),
        // --search keeps every start's climbed MDP.
        (
            "--count",
            "100000000",
            &["--search"],
            "error: --count 100000000 (--search): 100000000 starts keep 11300000000 numbers (each its climbed MDP), above the limit of 1073741824 (docs/cli.md, Limits)",
        ),
    ];
    for (name, value, extra, first) in cases {
        let args = stress_with(name, value, &out, extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, first);
        assert!(!out.exists(), "{args:?} created {}", out.display());
    }
}

#[test]
fn huge_sweep_counts_are_refused_before_any_task_is_made() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    let d = s(&dir);
    let stress = [
        "sweep",
        "stress",
        "--family",
        "dense",
        "--states",
        "5",
        "--features",
        "3",
    ];
    let mut a = stress.to_vec();
    a.extend([
        "--count",
        "1000000000",
        "--shards",
        "1000000000000",
        "--out",
        d,
    ]);
    refused(
        &a,
        "error: --shards: value 1000000000000 exceeds the limit of 100000 (docs/cli.md, Limits)",
    );
    let mut a = stress.to_vec();
    a.extend(["--count", "1000000000", "--shards", "2", "--out", d]);
    refused(
        &a,
        "error: --count 1000000000 --shards 2: 500000000 MDPs × 5 points × 1 families are 2500000000 values, above the limit of 1073741824 (docs/cli.md, Limits); use --shard I/N",
    );
    let mut a = stress.to_vec();
    a.extend([
        "--count",
        "20",
        "--shards",
        "2",
        "--jobs",
        "1000000000",
        "--out",
        d,
    ]);
    refused(
        &a,
        "error: --jobs: value 1000000000 exceeds the limit of 100000 (docs/cli.md, Limits)",
    );
    let mut a = stress.to_vec();
    a.extend([
        "--count",
        "20",
        "--shards",
        "2",
        "--slurm-cpus",
        "99999",
        "--out",
        d,
    ]);
    refused(
        &a,
        "error: --slurm-cpus: value 99999 exceeds the limit of 1024 (docs/cli.md, Limits)",
    );
    refused(
        &[
            "sweep",
            "phase-diagram",
            "--beta=0:1:1000000000",
            "--tiles",
            "1000000000",
            "--out",
            d,
        ],
        "error: --tiles: value 1000000000 exceeds the limit of 100000 (docs/cli.md, Limits)",
    );
    refused(
        &[
            "sweep",
            "train",
            "--preset",
            "td3,sac",
            "--env",
            "PointMass-v0",
            "--seeds",
            "0-999999",
            "--steps",
            "100",
            "--out",
            d,
        ],
        "error: --preset, --env and --seeds: the sweep (presets × envs × seeds) has 2000000 elements, above the limit of 100000 (docs/cli.md, Limits)",
    );
    refused(
        &[
            "sweep",
            "train",
            "--preset",
            "td3",
            "--env",
            "PointMass-v0",
            "--seeds",
            "0-999999,1000000-1999999",
            "--steps",
            "100",
            "--out",
            d,
        ],
        "error: --seeds \"0-999999,1000000-1999999\": the list holds more than a million values, expected sbatch array syntax: 0-9 (inclusive), 0,3,5 or 3",
    );
    assert!(!dir.exists(), "a refused sweep created {}", dir.display());
    // `sweep wait --poll` (1e300 once panicked in Duration).
    ok(&[
        "sweep",
        "stress",
        "--family",
        "dense",
        "--states",
        "5",
        "--features",
        "3",
        "--count",
        "20",
        "--shards",
        "2",
        "--dry-run",
        "--out",
        d,
    ]);
    refused(
        &["sweep", "wait", d, "--poll", "100000"],
        "error: --poll 100000: expected a positive number of seconds, at most 86400 (docs/cli.md, Limits)",
    );
}

// ---------------------------------------------------------------- (7) leftovers

/// A stress run into an --out that a killed run left behind: the empty rates-chunks/
/// and the dead writers' temporaries are gone, a live writer's temporary is kept, and
/// the results are those of a run into a fresh directory.
#[test]
fn the_next_stress_run_removes_a_killed_runs_leftovers() {
    let tmp = tempfile::tempdir().unwrap();
    let (out, fresh) = (tmp.path().join("out"), tmp.path().join("fresh"));
    std::fs::create_dir_all(out.join("rates-chunks")).unwrap();
    std::fs::create_dir_all(out.join("counterexamples")).unwrap();
    let live = format!(".notes.txt.tmp-{}", std::process::id());
    for p in [
        format!(".summary.json.tmp-{DEAD_PID}"),
        format!(".rates-dense.npy.tmp-{DEAD_PID}"),
        format!("counterexamples/.dense-i3.json.tmp-{DEAD_PID}"),
        live.clone(),
    ] {
        std::fs::write(out.join(p), b"half").unwrap();
    }
    for dir in [&out, &fresh] {
        let args = stress_with("--count", "40", dir, &["--concentration", "0.1"]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        ok(&args);
    }
    let mut want = tree(&fresh);
    want.insert(live.clone());
    assert_eq!(tree(&out), want);
    assert!(!out.join("rates-chunks").exists());
    assert_eq!(
        std::fs::read(out.join("rates-dense.npy")).unwrap(),
        std::fs::read(fresh.join("rates-dense.npy")).unwrap()
    );

    // A --search into it removes a (non-empty) leftover rates-chunks/ too.
    std::fs::create_dir_all(out.join("rates-chunks")).unwrap();
    std::fs::write(
        out.join("rates-chunks/dense-000000000000-000000000040.npy"),
        b"x",
    )
    .unwrap();
    std::fs::write(out.join(format!(".search.json.tmp-{DEAD_PID}")), b"x").unwrap();
    let args = stress_with("--count", "2", &out, &["--search", "--steps", "3"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&args);
    let after = tree(&out);
    assert!(!after.contains("rates-chunks"), "{after:?}");
    assert!(
        after.contains("search.json") && after.contains(&live),
        "{after:?}"
    );
    assert!(
        !after.iter().any(|p| p.contains(&format!("tmp-{DEAD_PID}"))),
        "{after:?}"
    );
}

/// Two shards of one sweep (with counterexamples) into `root/s0`, `root/s1`.
fn shards(root: &Path) -> [PathBuf; 2] {
    let dirs = [root.join("s0"), root.join("s1")];
    for (i, d) in dirs.iter().enumerate() {
        ok(&[
            "stress",
            "--family",
            "dense",
            "--states",
            "6",
            "--features",
            "6",
            "--count",
            "200",
            "--seed",
            "7",
            "--concentration",
            "0.1",
            "--shard",
            &format!("{i}/2"),
            "--out",
            s(d),
        ]);
    }
    assert!(
        dirs[0].join("counterexamples/index.json").is_file(),
        "the test needs a shard with counterexamples"
    );
    dirs
}

fn merge_args<'a>(dirs: &'a [PathBuf], out: &'a Path) -> Vec<&'a str> {
    let mut a = vec!["stress", "merge"];
    a.extend(dirs.iter().map(|d| s(d)));
    a.extend(["--out", s(out)]);
    a
}

#[test]
fn merges_and_sweeps_remove_dead_writers_temporaries() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = shards(tmp.path());
    let merged = tmp.path().join("merged");
    std::fs::create_dir_all(merged.join("counterexamples")).unwrap();
    std::fs::create_dir_all(merged.join("rates-chunks")).unwrap();
    std::fs::write(merged.join(format!(".summary.json.tmp-{DEAD_PID}")), b"x").unwrap();
    std::fs::write(
        merged.join(format!("counterexamples/.index.json.tmp-{DEAD_PID}")),
        b"x",
    )
    .unwrap();
    ok(&merge_args(&dirs, &merged));
    let after = tree(&merged);
    assert!(
        !after
            .iter()
            .any(|p| p.contains(".tmp-") || p == "rates-chunks"),
        "{after:?}"
    );
    assert!(after.contains("summary.json") && after.contains("counterexamples/index.json"));

    // A sweep directory: sweep.json's and a status marker's temporaries of a killed
    // `sweep` and task are removed when the sweep is run again.
    let dir = tmp.path().join("sweep");
    let sweep = [
        "sweep",
        "stress",
        "--family",
        "dense",
        "--states",
        "5",
        "--features",
        "3",
        "--count",
        "20",
        "--shards",
        "2",
        "--dry-run",
        "--out",
    ];
    let mut a = sweep.to_vec();
    a.push(s(&dir));
    ok(&a);
    let before = tree(&dir);
    std::fs::write(dir.join(format!(".sweep.json.tmp-{DEAD_PID}")), b"x").unwrap();
    std::fs::write(dir.join(format!("status/.0.running.tmp-{DEAD_PID}")), b"x").unwrap();
    ok(&a);
    assert_eq!(tree(&dir), before);
}

// ---------------------------------------------------------------- (10) corrupted merge inputs

fn read_npy(p: &Path) -> ndarray::Array2<f64> {
    ndarray_npy::read_npy(p).unwrap()
}

fn write_npy(p: &Path, a: &ndarray::Array2<f64>) {
    ndarray_npy::write_npy(p, a).unwrap();
}

/// A merge of `dirs` into a fresh `out` must exit 2 with `first`, create nothing, and
/// leave the inputs as they were.
fn merge_refused(args: &[&str], dirs: &[PathBuf], out: &Path, first: &str) {
    let before: Vec<_> = dirs.iter().map(|d| contents(d)).collect();
    refused(args, first);
    assert!(!out.exists(), "a refused merge created {}", out.display());
    let after: Vec<_> = dirs.iter().map(|d| contents(d)).collect();
    assert!(before == after, "a refused merge changed its inputs");
}

#[test]
fn stress_merge_refuses_corrupted_shards() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("merged");

    // NaN in a rates array.
    let dirs = shards(&tmp.path().join("nan"));
    let rates = dirs[1].join("rates-dense.npy");
    let mut a = read_npy(&rates);
    a[[3, 2]] = f64::NAN;
    write_npy(&rates, &a);
    merge_refused(
        &merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: value NaN at row 3 (MDP 103), column 2 (point crossrenorm), expected a finite growth rate",
            rates.display()
        ),
    );

    // A rates array cut short (a full disk, a partial copy).
    let dirs = shards(&tmp.path().join("short"));
    let rates = dirs[0].join("rates-dense.npy");
    let bytes = std::fs::read(&rates).unwrap();
    std::fs::write(&rates, &bytes[..bytes.len() / 2]).unwrap();
    merge_refused(
        &merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: {} bytes, expected a float64 [100, 5] array (4000 bytes of data and a header)",
            rates.display(),
            bytes.len() / 2
        ),
    );

    // A finite value changed: the statistics of the array no longer are summary.json's.
    let dirs = shards(&tmp.path().join("flip"));
    let rates = dirs[0].join("rates-dense.npy");
    let mut a = read_npy(&rates);
    // Row 0 diverges nowhere but (maybe) at (0, 0); make it diverge at crossnorm.
    assert!(
        (1..a.ncols()).all(|c| a[[0, c]] < 0.0),
        "row 0: {:?}",
        a.row(0)
    );
    a[[0, 1]] = 0.5;
    write_npy(&rates, &a);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dirs[0].join("summary.json")).unwrap()).unwrap();
    let n = summary["families"][0]["counterexamples"].as_u64().unwrap();
    merge_refused(
        &merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: field `families[0].counterexamples` is {n}, but the arrays (rates-dense.npy) give {}; the output is corrupted",
            dirs[0].join("summary.json").display(),
            n + 1
        ),
    );

    // A counterexample file truncated to `{`.
    let dirs = shards(&tmp.path().join("cx"));
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dirs[0].join("counterexamples/index.json")).unwrap())
            .unwrap();
    let file = dirs[0]
        .join("counterexamples")
        .join(index[0]["file"].as_str().unwrap());
    std::fs::write(&file, b"{").unwrap();
    merge_refused(
        &merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: malformed JSON: EOF while parsing an object at line 1 column 1",
            file.display()
        ),
    );

    // counterexamples/index.json and summary.json truncated to `{`.
    let dirs = shards(&tmp.path().join("index"));
    let index = dirs[1].join("counterexamples/index.json");
    if !index.exists() {
        // Shard 1 may have none: then shard 0's.
        std::fs::write(dirs[0].join("counterexamples/index.json"), b"{").unwrap();
        merge_refused(
            &merge_args(&dirs, &out),
            &dirs,
            &out,
            &format!(
                "error: {}: not a list of counterexamples (malformed or truncated): invalid type: map, expected a sequence at line 1 column 1",
                dirs[0].join("counterexamples/index.json").display()
            ),
        );
    } else {
        std::fs::write(&index, b"[").unwrap();
        merge_refused(
            &merge_args(&dirs, &out),
            &dirs,
            &out,
            &format!(
                "error: {}: not a list of counterexamples (malformed or truncated): EOF while parsing a list at line 1 column 1",
                index.display()
            ),
        );
    }
    let dirs = shards(&tmp.path().join("summary"));
    std::fs::write(dirs[1].join("summary.json"), b"{").unwrap();
    merge_refused(
        &merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: not a crossnorm stress summary: EOF while parsing an object at line 1 column 1",
            dirs[1].join("summary.json").display()
        ),
    );

    // A summary whose bookkeeping is wrong (valid JSON, right schema).
    let dirs = shards(&tmp.path().join("range"));
    let p = dirs[1].join("summary.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    v["index_range"] = serde_json::json!([100, 150]);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    merge_refused(
        &merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: field `index_range` is [100, 150], but shard 1/2 of 200 MDPs is [100, 200]",
            p.display()
        ),
    );
}

#[test]
fn merges_refuse_an_out_that_is_in_or_around_an_input() {
    let tmp = tempfile::tempdir().unwrap();
    let dirs = shards(tmp.path());
    let inside = dirs[0].join("merged");
    let cases = [
        (dirs[1].clone(), "is the input directory", &dirs[1]),
        (inside.clone(), "lies inside the input directory", &dirs[0]),
        (
            tmp.path().to_path_buf(),
            "contains the input directory",
            &dirs[0],
        ),
        // Another spelling of the same directory.
        (
            dirs[1].join("..").join("s1"),
            "is the input directory",
            &dirs[1],
        ),
    ];
    for (out, how, input) in &cases {
        let before: Vec<_> = dirs.iter().map(|d| contents(d)).collect();
        refused(
            &merge_args(&dirs, out),
            &format!(
                "error: --out {}: {how} {}, expected a directory apart from every input",
                out.display(),
                input.display()
            ),
        );
        let after: Vec<_> = dirs.iter().map(|d| contents(d)).collect();
        assert!(
            before == after,
            "--out {}: the inputs changed",
            out.display()
        );
        assert!(!inside.exists());
    }
}

/// Two tiles of one phase diagram into `root/t0`, `root/t1`.
fn tiles(root: &Path, extra: &[&str]) -> [PathBuf; 2] {
    let dirs = [root.join("t0"), root.join("t1")];
    for (i, d) in dirs.iter().enumerate() {
        let mut a = vec![
            "phase-diagram",
            "--alpha=-1:2:5",
            "--beta=-1:2:4",
            "--iters",
            "1000",
            "--tile",
        ];
        let t = format!("{i}/2");
        a.push(&t);
        a.extend(extra);
        a.extend(["--out", s(d)]);
        ok(&a);
    }
    dirs
}

fn tile_merge_args<'a>(dirs: &'a [PathBuf], out: &'a Path) -> Vec<&'a str> {
    let mut a = vec!["phase-diagram", "merge"];
    a.extend(dirs.iter().map(|d| s(d)));
    a.extend(["--out", s(out)]);
    a
}

#[test]
fn phase_diagram_merge_refuses_corrupted_tiles() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("merged");

    for (name, at, first) in [
        (
            "rate.npy",
            [1, 3],
            "value NaN at row 1, column 3, expected a finite growth rate",
        ),
        (
            "grid.npy",
            [0, 4],
            "value NaN at row 0, column 4, expected a finite ln V̄ (method power)",
        ),
    ] {
        let dirs = tiles(&tmp.path().join(name), &[]);
        let p = dirs[1].join(name);
        let mut a = read_npy(&p);
        a[at] = f64::NAN;
        write_npy(&p, &a);
        merge_refused(
            &tile_merge_args(&dirs, &out),
            &dirs,
            &out,
            &format!("error: {}: {first}", p.display()),
        );
    }

    // A finite rate changed so that its verdict no longer is pixels.npy's.
    let dirs = tiles(&tmp.path().join("verdict"), &[]);
    let p = dirs[0].join("rate.npy");
    let mut a = read_npy(&p);
    let px = read_npy(&dirs[0].join("pixels.npy"));
    let j = (0..px.nrows())
        .find(|&j| px[[j, 2]] == 0.0)
        .expect("a converging pixel");
    a[[j / 5, j % 5]] = 1.0;
    write_npy(&p, &a);
    merge_refused(
        &tile_merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: value 0 at row {j}, column 2 (the verdict code), but rate.npy's 1 at row {}, column {} gives 1",
            dirs[0].join("pixels.npy").display(),
            j / 5,
            j % 5
        ),
    );

    // summary.json and problem.json truncated to `{`; a field of the wrong type.
    let dirs = tiles(&tmp.path().join("json"), &[]);
    std::fs::write(dirs[1].join("summary.json"), b"{").unwrap();
    merge_refused(
        &tile_merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: not valid JSON (truncated?): EOF while parsing an object at line 1 column 1",
            dirs[1].join("summary.json").display()
        ),
    );
    let dirs = tiles(&tmp.path().join("problem"), &[]);
    std::fs::write(dirs[0].join("problem.json"), b"{").unwrap();
    merge_refused(
        &tile_merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: malformed JSON: EOF while parsing an object at line 1 column 1",
            dirs[0].join("problem.json").display()
        ),
    );
    let dirs = tiles(&tmp.path().join("eta"), &[]);
    let p = dirs[1].join("summary.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    v["eta"] = serde_json::json!("fast");
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    merge_refused(
        &tile_merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: field `eta` is \"fast\", expected a finite step size > 0",
            p.display()
        ),
    );

    // λ* below 0, and an --out inside a tile.
    let dirs = tiles(&tmp.path().join("lambda"), &["--lambda-star"]);
    let p = dirs[1].join("lambda_star.npy");
    let mut a = read_npy(&p);
    a[[0, 0]] = -1.0;
    write_npy(&p, &a);
    merge_refused(
        &tile_merge_args(&dirs, &out),
        &dirs,
        &out,
        &format!(
            "error: {}: value -1 at row 0, column 0, expected λ* ≥ 0, inf or NaN",
            p.display()
        ),
    );
    let dirs = tiles(&tmp.path().join("inside"), &[]);
    let inside = dirs[1].join("m");
    merge_refused(
        &tile_merge_args(&dirs, &inside),
        &dirs,
        &inside,
        &format!(
            "error: --out {}: lies inside the input directory {}, expected a directory apart from every input",
            inside.display(),
            dirs[1].display()
        ),
    );
    // The sound tiles still merge, and a dead writer's temporary in --out is removed.
    let good = tiles(&tmp.path().join("good"), &[]);
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join(format!(".grid.npy.tmp-{DEAD_PID}")), b"x").unwrap();
    ok(&tile_merge_args(&good, &out));
    assert!(!tree(&out).iter().any(|p| p.contains(".tmp-")));
    assert_eq!(read_npy(&out.join("grid.npy")).shape(), &[4, 5]);
}

// ---------------------------------------------------------------- (11) the batch script

const SWEEP: [&str; 12] = [
    "sweep",
    "stress",
    "--family",
    "dense",
    "--states",
    "5",
    "--features",
    "3",
    "--count",
    "20",
    "--shards",
    "2",
];

/// What a control character looks like in a Rust debug string.
fn escaped(c: char) -> String {
    format!("{c:?}").trim_matches('\'').to_string()
}

#[test]
fn control_characters_are_refused_in_every_sweep_value() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sweep");
    // NUL cannot be passed in argv at all; the library refuses it (src/sweep/slurm.rs).
    for c in ['\n', '\r', '\t', '\u{1b}', '\u{7f}'] {
        let e = escaped(c);
        let bad = format!("--foo{c}rm -rf {}", tmp.path().display());
        let shown = format!("--foo{e}rm -rf {}", tmp.path().display());
        let part = format!("short{c}x");
        let family = format!("dense{c}");
        let cases: Vec<(Vec<&str>, String)> = vec![
            (
                vec!["--slurm-arg", &bad],
                format!("error: --slurm-arg \"{shown}\": holds the control character '{e}', expected printable text"),
            ),
            (
                vec!["--slurm-partition", &part],
                format!("error: --slurm-partition \"short{e}x\": holds the control character '{e}', expected printable text"),
            ),
            (
                vec!["--family", &family],
                format!("error: --family \"dense{e}\": holds the control character '{e}', expected printable text"),
            ),
        ];
        for (extra, first) in cases {
            let mut a = SWEEP.to_vec();
            a.extend(["--executor", "slurm", "--dry-run", "--out", s(&dir)]);
            a.extend(extra);
            refused(&a, &first);
            assert!(!dir.exists(), "a refused sweep wrote {}", dir.display());
        }
        // The sweep directory's own path.
        let odd = tmp.path().join(format!("sw{c}eep"));
        let mut a = SWEEP.to_vec();
        a.extend(["--executor", "slurm", "--dry-run", "--out", s(&odd)]);
        refused(
            &a,
            &format!(
                "error: --out \"{}\": holds the control character '{e}', expected printable text",
                format!("{}", tmp.path().join(format!("sw{e}eep")).display())
            ),
        );
        assert!(!odd.exists());
    }
}

/// The words of an `#SBATCH` line as sbatch reads them (its `_get_argument`: double
/// quotes group, a backslash escapes, an unescaped `#` ends the line).
fn sbatch_words(line: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut chars = line.chars().peekable();
    loop {
        while chars.peek().is_some_and(|c| c.is_whitespace()) {
            chars.next();
        }
        let (mut word, mut quoted, mut escape, mut any) = (String::new(), false, false, false);
        while let Some(&c) = chars.peek() {
            if !quoted && c.is_whitespace() {
                break;
            }
            chars.next();
            if escape {
                escape = false;
                word.push(c);
                any = true;
            } else if c == '\\' {
                escape = true;
            } else if c == '"' {
                quoted = !quoted;
            } else if c == '#' {
                return words;
            } else {
                word.push(c);
                any = true;
            }
        }
        if !any {
            return words;
        }
        words.push(word);
    }
}

/// The script of a sweep in a directory whose path needs quoting (a space, `'`, `#`):
/// every #SBATCH word reads back as written, bash parses the script, and running it as
/// array element 0 runs task 0 of the sweep.
#[test]
fn the_batch_script_quotes_every_word_and_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("my sweep's #1");
    let mut a = SWEEP.to_vec();
    a.extend([
        "--out",
        s(&dir),
        "--executor",
        "slurm",
        "--dry-run",
        "--slurm-partition",
        "short queue",
        "--slurm-time",
        "01:00:00",
        "--slurm-arg",
        "--qos=low",
        "--slurm-arg",
        "--comment=a\"b#c --gres gpu:1",
    ]);
    ok(&a);
    let script = std::fs::read_to_string(dir.join("sweep.sbatch")).unwrap();
    let sbatch: Vec<Vec<String>> = script
        .lines()
        .filter_map(|l| l.strip_prefix("#SBATCH"))
        .map(sbatch_words)
        .collect();
    let dir_abs = std::path::absolute(&dir).unwrap();
    let log = format!("--output={}/logs/%a.log", dir_abs.display());
    for want in [
        vec![log.as_str()],
        vec!["--partition=short queue"],
        vec!["--time=01:00:00"],
        vec!["--qos=low"],
        vec!["--comment=a\"b#c", "--gres", "gpu:1"],
        vec!["--array=0-1"],
    ] {
        assert!(
            sbatch.iter().any(|w| w == &want),
            "{want:?} is not a line of\n{script}"
        );
    }
    let syntax = std::process::Command::new("bash")
        .arg("-n")
        .arg(dir.join("sweep.sbatch"))
        .status()
        .unwrap();
    assert!(syntax.success(), "bash -n refuses\n{script}");
    let element = std::process::Command::new("bash")
        .arg(dir.join("sweep.sbatch"))
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("SLURM_ARRAY_JOB_ID", "1")
        .env("SLURM_JOB_ID", "1")
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert!(
        element.status.success(),
        "element 0 failed: {}{}",
        String::from_utf8_lossy(&element.stdout),
        String::from_utf8_lossy(&element.stderr)
    );
    assert!(dir.join("status/0.done").is_file());
    assert!(dir.join("shards/shard-000/summary.json").is_file());
    assert!(!dir.join("status/1.done").exists());
}

// ---------------------------------------------------------------- (14) the flag typed

#[test]
fn errors_name_the_flag_that_was_typed() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    refused(
        &["phase-diagram", "--beta=0:1:4", "--tile", "0/100", "--out", s(&out)],
        "error: --tile \"0/100\": N = 100 is more tiles than the 4 β rows of --beta, expected I/N with 0 ≤ I < N",
    );
    let args = stress_with("--search-point", "x", &out, &["--search"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused(
        &args,
        "error: --search-point \"x\": item \"x\" is not of the form a:b, expected a:b,a:b,... with finite numbers",
    );
    let args = stress_with("--search-point", "0.5:0.5,1:0", &out, &["--search"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused(
        &args,
        "error: --search-point \"0.5:0.5,1:0\": a list, expected one point a:b with finite numbers",
    );
    // `sweep train` once named both of two flags for either.
    refused(
        &[
            "sweep",
            "train",
            "--preset",
            "td3",
            "--env",
            "PointMass-v0",
            "--seeds",
            "0",
            "--steps",
            "100",
            "--log-every",
            "0",
            "--out",
            s(&out),
        ],
        "error: --log-every: value 0 is invalid, expected a positive number of steps",
    );
    assert!(!out.exists());
}
