//! summary.json of a phase diagram through its type (`PhaseSummary`): a merge of tiles
//! writes the one run's files byte for byte (its summary too, apart from the timing and
//! the `tiles` count), a tile's summary reads back and writes the same bytes, and a tile
//! whose summary is of the wrong shape is refused naming the file, the field, the value.
use std::path::{Path, PathBuf};

use crossnorm::phase_diagram::PhaseSummary;
use serde_json::Value;

mod common;
use common::crossnorm;

fn run(args: &[&str], out: &Path) {
    crossnorm()
        .args(args)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

fn tiles(dir: &Path, base: &[&str], n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let d = dir.join(format!("tile{i}"));
            let t = format!("--tile={i}/{n}");
            let mut a = base.to_vec();
            a.push(&t);
            run(&a, &d);
            d
        })
        .collect()
}

fn merge(dirs: &[PathBuf], out: &Path) -> assert_cmd::assert::Assert {
    crossnorm()
        .args(["phase-diagram", "merge"])
        .args(dirs)
        .arg("--out")
        .arg(out)
        .assert()
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `one`'s summary.json with the merge's timing, pool size and tile count: the bytes the
/// merged summary.json must have.
fn expected_merged_summary(one: &Path, merged: &Path, tiles: usize) -> Vec<u8> {
    let mut want: Value = serde_json::from_slice(&read(&one.join("summary.json"))).unwrap();
    let got: Value = serde_json::from_slice(&read(&merged.join("summary.json"))).unwrap();
    want["solve_seconds"] = got["solve_seconds"].clone();
    want["threads"] = got["threads"].clone();
    want["tiles"] = tiles.into();
    let mut bytes = serde_json::to_vec_pretty(&want).unwrap();
    bytes.push(b'\n');
    bytes
}

#[test]
fn merged_tiles_write_the_one_runs_files_byte_for_byte() {
    let cases: [&[&str]; 6] = [
        &[
            "phase-diagram",
            "--alpha=-1:2:11",
            "--beta=-1:2:9",
            "--iters=2000",
        ],
        &[
            "phase-diagram",
            "--problem=random-baird",
            "--features=5",
            "--feature-dist=uniform",
            "--alpha=-1:2:11",
            "--beta=-1:2:9",
            "--iters=2000",
            "--scale=joint-std",
            "--l2=1e-3",
            "--lambda-star",
            "--contraction",
        ],
        &[
            "phase-diagram",
            "--alpha=-1:2:11",
            "--beta=-1:2:9",
            "--iters=2000",
            "--algorithm=td-lambda",
            "--trace-decay=0.5",
        ],
        // Grids over two other parameters: η (log) and γ, with TDC's default η_w = 10 η
        // fixed in the subtitle; ℓ2 and α; α and τ of a target network at a fixed β.
        &[
            "phase-diagram",
            "--algorithm=tdc",
            "--eta=log:1e-4:1e-2:6",
            "--gamma=0.8:0.99:5",
            "--iters=2000",
        ],
        &[
            "phase-diagram",
            "--l2=0:0.01:5",
            "--alpha=0:1:6",
            "--iters=2000",
        ],
        &[
            "phase-diagram",
            "--algorithm=target",
            "--alpha=0:1:6",
            "--tau=log:1e-3:0.1:7",
            "--beta=0.2",
            "--iters=2000",
        ],
    ];
    for (c, base) in cases.iter().enumerate() {
        let dir = tempfile::tempdir().unwrap();
        let one = dir.path().join("one");
        run(base, &one);
        let parts = tiles(dir.path(), base, 3);
        let merged = dir.path().join("merged");
        // Given in any order.
        merge(
            &[parts[2].clone(), parts[0].clone(), parts[1].clone()],
            &merged,
        )
        .success();
        let mut names: Vec<String> = std::fs::read_dir(&one)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        let mut merged_names: Vec<String> = std::fs::read_dir(&merged)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        merged_names.sort();
        assert_eq!(names, merged_names, "case {c}");
        for name in &names {
            let want = if name == "summary.json" {
                expected_merged_summary(&one, &merged, 3)
            } else {
                read(&one.join(name))
            };
            assert!(
                read(&merged.join(name)) == want,
                "case {c}: {name} differs from the one run's"
            );
        }
        // Every tile's summary reads into the type and writes back the same bytes.
        for t in &parts {
            let bytes = read(&t.join("summary.json"));
            let s: PhaseSummary = serde_json::from_slice(&bytes).unwrap();
            assert!(s.tile.is_some());
            let mut again = serde_json::to_vec_pretty(&s).unwrap();
            again.push(b'\n');
            assert!(again == bytes, "case {c}: {} changed", t.display());
        }
    }
}

/// `edit` applied to tile 1's summary.json must make the merge fail with exit 2 and one
/// line holding `pieces` in order (FILE: that summary.json, FILE0: tile 0's), and leave
/// no --out behind.
fn refused(edit: impl Fn(&mut Value), pieces: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let base = [
        "phase-diagram",
        "--alpha=-1:2:5",
        "--beta=-1:2:4",
        "--iters=1000",
        "--algorithm=tdc",
    ];
    let parts = tiles(dir.path(), &base, 2);
    let p = parts[1].join("summary.json");
    let mut v: Value = serde_json::from_slice(&read(&p)).unwrap();
    edit(&mut v);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let out = dir.path().join("merged");
    let a = merge(&parts, &out).code(2);
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let mut rest = err.trim();
    for piece in pieces {
        let piece = piece
            .replace(
                "FILE0",
                &parts[0].join("summary.json").display().to_string(),
            )
            .replace("FILE", &p.display().to_string());
        let at = rest
            .find(&piece)
            .unwrap_or_else(|| panic!("{piece:?} not in (the rest of) {err:?}"));
        rest = &rest[at + piece.len()..];
    }
    assert!(
        rest.is_empty(),
        "{err:?} goes on after the expected text: {rest:?}"
    );
    assert!(!out.exists());
}

#[test]
fn tiles_with_summaries_of_the_wrong_shape_are_refused() {
    refused(
        |v| v["points"][1]["verdict"] = "wobbles".into(),
        &[
            "error: FILE: field `points[1]` is {\"alpha\":0.5,\"beta\":0.5,",
            ", expected a solved point (unknown variant `wobbles`, expected one of `converges`, `diverges`, `marginal`)",
        ],
    );
    refused(
        |v| v["algorithm"]["name"] = "td7".into(),
        &["error: FILE: field `algorithm.name` is \"td7\", expected one of td0, td-lambda, etd, tdc, gtd2, target"],
    );
    refused(
        |v| v["algorithm"]["speed"] = 3.into(),
        &["error: FILE: field `algorithm` is {\"eta_w\":0.01,\"name\":\"tdc\",\"speed\":3}, expected an algorithm's record (unknown field `speed`, expected one of `eta_w`, `eta_w_per_eta`, `name`, `target_period`, `tau`, `trace_decay`)"],
    );
    refused(
        |v| v["lambda_star"] = serde_json::json!({"zero": -1}),
        &["error: FILE: field `lambda_star` is {\"zero\":-1}, expected the λ* counts (invalid value: integer `-1`, expected usize)"],
    );
    refused(
        |v| v["below_floor"] = "none".into(),
        &["error: FILE: field `below_floor` is \"none\", expected a non-negative integer"],
    );
    refused(
        |v| v["tile"]["count"] = 3.into(),
        &["error: FILE: field `tile.count` is 3 but 2 in FILE0; tiles of different diagrams cannot be merged"],
    );
    refused(
        |v| v["algorithm"]["eta_w"] = 0.02.into(),
        &["error: FILE: field `algorithm` is {\"eta_w\":0.02,\"name\":\"tdc\"} but {\"eta_w\":0.01,\"name\":\"tdc\"} in FILE0; tiles of different diagrams cannot be merged"],
    );
}
