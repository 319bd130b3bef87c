//! Fig. 5 at test size: DDPG without target networks trained only on a fixed Walker2d-v5
//! buffer (2 000 transitions, rewards zero, so every true Q is 0). The figure's ordering
//! must hold: the unnormalized critic's ln mean |Q| grows far from 0, CrossNorm's and
//! mean-only CrossNorm's stay bounded. The committed figure (figures/fig5-…) is the same
//! command at the paper's 1M-transition buffer (experiments/fig5.sh).
#![cfg(feature = "python")]

mod common;
use common::{crossnorm, Train};

#[test]
fn fixed_buffer_plain_ddpg_grows_crossnorm_and_mean_only_stay_bounded() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    Train::new("ddpg", "Walker2d-v5", 2000, &run)
        .hidden("32,32", "32,32")
        .schedule(1000, 2000, 1)
        .args(&["--save-buffer"])
        .assert()
        .success();
    let out = tmp.path().join("fig5");
    crossnorm()
        .args([
            "fixed-buffer",
            "--updates",
            "1000",
            "--seeds",
            "2",
            "--log-every",
            "250",
        ])
        .args(["--critic-hidden", "64,64", "--buffer"])
        .arg(run.join("buffer"))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let finals = |name: &str| -> Vec<f64> {
        let v = summary["variants"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["variant"] == name)
            .unwrap_or_else(|| panic!("no variant {name} in {summary}"));
        v["final_ln_mean_abs_q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (plain, cross, mean_only) = (
        finals("none"),
        finals("crossnorm"),
        finals("crossnorm-mean-only"),
    );
    assert_eq!((plain.len(), cross.len(), mean_only.len()), (2, 2, 2));
    // At the start ln mean |Q| ≈ −1.8 for all three (the same initial critic). Measured
    // at this size: plain ≈ 12.5 (|Q| ≈ 3·10⁵), CrossNorm ≈ 3.8, mean-only ≈ 1.8.
    for s in 0..2 {
        assert!(
            plain[s] > 9.0,
            "seed {s}: plain DDPG should grow: {plain:?}"
        );
        for (name, v) in [("crossnorm", &cross), ("crossnorm-mean-only", &mean_only)] {
            assert!(v[s] < 6.0, "seed {s}: {name} should stay bounded: {v:?}");
            assert!(
                plain[s] > v[s] + 5.0,
                "seed {s}: plain {plain:?} should end far above {name} {v:?}"
            );
        }
    }
}
