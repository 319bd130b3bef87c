//! `crossnorm presets` against Table 1 of the CrossNorm paper (appendix), one test per
//! preset: `presets NAME --json` must equal the row, written out here as the paper
//! prints it, plus the settings the paper's text fixes (CrossNorm momentum 1,
//! CrossRenorm α 0.99 renorm after 5000 updates) and the "remaining hyperparameters" of
//! Fujimoto et al. (2018) (400-300 networks, γ 0.99, TD3 noise and delay). Then the
//! per-env resolution: Humanoid's 5e-4 (appendix A.1) and HalfCheetah's 10 000 start
//! steps, in `presets --env` and in a run's config.json.
use assert_cmd::Command;
use serde_json::{json, Value};

fn crossnorm() -> Command {
    Command::cargo_bin("crossnorm").unwrap()
}

/// `crossnorm presets NAME --json [extra]`, the object of that preset.
fn preset_json(name: &str, extra: &[&str]) -> Value {
    let out = crossnorm()
        .args(["presets", name, "--json"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v.as_object().unwrap().len(),
        1,
        "one preset asked, one printed"
    );
    v[name].clone()
}

/// One row: Table 1's columns (LR, τ or "–", batch, optimizer, α) and what the row's
/// name says (algorithm, normalization).
struct Row {
    algo: &'static str,
    norm: &'static str,
    lr: f64,
    /// None: "–", no target networks.
    tau: Option<f64>,
    batch: u64,
    /// "256 (2048)": statistics from 2048.
    stats_batch: Option<u64>,
    optimizer: &'static str,
    /// None: "–" in the table.
    alpha: Option<f64>,
}

/// Checks `name` against `row` and the settings every row shares.
fn check(name: &str, row: Row) {
    let c = preset_json(name, &[]);
    assert_eq!(c["preset"], name);
    assert_eq!(c["algo"], row.algo, "{name}: algorithm");
    assert_eq!(c["critic_norm"], row.norm, "{name}: normalization");
    assert_eq!(c["actor_lr"], row.lr, "{name}: actor LR");
    assert_eq!(c["critic_lr"], row.lr, "{name}: critic LR");
    match row.tau {
        Some(tau) => {
            assert_eq!(c["target_networks"], true, "{name}: target networks");
            assert_eq!(c["tau"], tau, "{name}: τ");
        }
        None => assert_eq!(c["target_networks"], false, "{name}: no target networks"),
    }
    assert_eq!(c["batch_size"], row.batch, "{name}: batch");
    assert_eq!(
        c["stats_batch"],
        json!(row.stats_batch),
        "{name}: stats batch"
    );
    assert_eq!(c["optimizer"], row.optimizer, "{name}: optimizer");
    if let Some(alpha) = row.alpha {
        assert_eq!(c["cross_alpha"], alpha, "{name}: α");
    }
    // Shared by every row: Fujimoto et al. (2018) and the paper's text.
    assert_eq!(c["gamma"], 0.99, "{name}: γ");
    assert_eq!(c["start_steps"], Value::Null, "{name}: start steps by env");
    assert_eq!(c["eval_every"], 5000, "{name}");
    assert_eq!(c["eval_episodes"], 10, "{name}");
    // PyTorch's Adam, no actor normalization, CleanRL's SAC log-std bounds: what CrossQ
    // changes is not in the CrossNorm paper's rows.
    assert_eq!(
        (c["adam_beta1"].as_f64(), c["adam_beta2"].as_f64()),
        (Some(0.9), Some(0.999))
    );
    assert_eq!(c["actor_norm"], "none", "{name}");
    assert_eq!(c["sac_log_std"], "tanh", "{name}");
    let widths = if row.algo == "sac" {
        json!([256, 256])
    } else {
        json!([400, 300])
    };
    assert_eq!(c["actor_hidden"], widths, "{name}: actor widths");
    assert_eq!(c["critic_hidden"], widths, "{name}: critic widths");
    match row.algo {
        "td3" => {
            assert_eq!(c["policy_delay"], 2, "{name}");
            assert_eq!(c["policy_noise"], 0.2, "{name}");
            assert_eq!(c["noise_clip"], 0.5, "{name}");
        }
        _ => assert_eq!(c["policy_delay"], 1, "{name}"),
    }
    match row.norm {
        // α = ½ is PyTorch BatchNorm on the joint batch with momentum 1 (appendix).
        "crossnorm" => assert_eq!(c["norm_momentum"], 1.0, "{name}: momentum"),
        // Renormalization after 5000 optimization steps (appendix).
        "crossrenorm" | "batchrenorm" => assert_eq!(c["renorm_start"], 5000, "{name}"),
        _ => {}
    }
}

macro_rules! table1 {
    ($($test:ident: $name:literal => $row:expr;)*) => {$(
        #[test]
        fn $test() {
            check($name, $row);
        }
    )*};
}

const TN: Option<f64> = Some(5e-3);

table1! {
    // Fig. 1 (and Fig. 2 for plain DDPG).
    ddpg_is_its_table1_row: "ddpg" => Row { algo: "ddpg", norm: "none", lr: 1e-3, tau: TN,
        batch: 100, stats_batch: None, optimizer: "adam", alpha: None };
    ddpg_layernorm_is_its_table1_row: "ddpg-layernorm" => Row { algo: "ddpg", norm: "layernorm",
        lr: 1e-3, tau: TN, batch: 100, stats_batch: None, optimizer: "adam", alpha: None };
    ddpg_batchnorm_is_its_table1_row: "ddpg-batchnorm" => Row { algo: "ddpg", norm: "batchnorm",
        lr: 1e-4, tau: TN, batch: 100, stats_batch: None, optimizer: "rmsprop", alpha: None };
    // Fig. 2.
    ddpg_no_tn_is_its_table1_row: "ddpg-no-tn" => Row { algo: "ddpg", norm: "none", lr: 1e-3,
        tau: None, batch: 100, stats_batch: None, optimizer: "adam", alpha: None };
    ddpg_no_tn_layernorm_is_its_table1_row: "ddpg-no-tn-layernorm" => Row { algo: "ddpg",
        norm: "layernorm", lr: 1e-3, tau: None, batch: 100, stats_batch: None, optimizer: "adam",
        alpha: None };
    ddpg_crossnorm_is_its_table1_row: "ddpg-crossnorm" => Row { algo: "ddpg", norm: "crossnorm",
        lr: 1e-4, tau: None, batch: 100, stats_batch: None, optimizer: "rmsprop", alpha: Some(0.5) };
    // Fig. 3: batch 256 throughout.
    td3_is_its_fig3_table1_row: "td3" => Row { algo: "td3", norm: "none", lr: 1e-3, tau: TN,
        batch: 256, stats_batch: None, optimizer: "adam", alpha: None };
    td3_no_tn_layernorm_is_its_table1_row: "td3-no-tn-layernorm" => Row { algo: "td3",
        norm: "layernorm", lr: 1e-3, tau: None, batch: 256, stats_batch: None, optimizer: "adam",
        alpha: None };
    td3_crossnorm_is_its_table1_row: "td3-crossnorm" => Row { algo: "td3", norm: "crossnorm",
        lr: 1e-3, tau: None, batch: 256, stats_batch: None, optimizer: "rmsprop", alpha: Some(0.5) };
    td3_crossnorm_2048_is_its_table1_row: "td3-crossnorm-2048" => Row { algo: "td3",
        norm: "crossnorm", lr: 1e-3, tau: None, batch: 256, stats_batch: Some(2048),
        optimizer: "rmsprop", alpha: Some(0.5) };
    td3_crossrenorm_is_its_table1_rows: "td3-crossrenorm" => Row { algo: "td3",
        norm: "crossrenorm", lr: 1e-3, tau: None, batch: 256, stats_batch: None,
        optimizer: "rmsprop", alpha: Some(0.99) };
    // Fig. 4.
    td3_fig4_is_its_fig4_table1_row: "td3-fig4" => Row { algo: "td3", norm: "none", lr: 1e-3,
        tau: TN, batch: 100, stats_batch: None, optimizer: "adam", alpha: None };
    sac_is_its_table1_row: "sac" => Row { algo: "sac", norm: "none", lr: 1e-3, tau: TN,
        batch: 256, stats_batch: None, optimizer: "adam", alpha: None };
    // Figs. 7 and 8 (captions; not in Table 1): documented choices.
    td3_crossrenorm_alpha1_is_fig7s_alpha_1: "td3-crossrenorm-alpha1" => Row { algo: "td3",
        norm: "crossrenorm", lr: 1e-3, tau: None, batch: 256, stats_batch: None,
        optimizer: "rmsprop", alpha: Some(1.0) };
    td3_batchrenorm_no_tn_is_fig7s_batch_renormalization: "td3-batchrenorm-no-tn" => Row {
        algo: "td3", norm: "batchrenorm", lr: 1e-3, tau: None, batch: 256, stats_batch: None,
        optimizer: "rmsprop", alpha: None };
    ddpg_batchrenorm_no_tn_is_fig8s_batch_renormalization: "ddpg-batchrenorm-no-tn" => Row {
        algo: "ddpg", norm: "batchrenorm", lr: 1e-4, tau: None, batch: 100, stats_batch: None,
        optimizer: "rmsprop", alpha: None };
}

/// CrossQ (Bhatt et al., ICLR 2024) as its official code runs it (adityab/CrossQ
/// a318a26, `train.py -algo crossq`, sbx's SAC), at critic width `width`; not a row of
/// Table 1, so none of the rows' shared settings.
struct CrossQ {
    width: u64,
}

fn check_crossq(name: &str, q: CrossQ) {
    let c = preset_json(name, &[]);
    assert_eq!(c["preset"], name);
    let want = json!({
        "preset": name,
        "algo": "sac",
        "actor_hidden": [256, 256],
        "critic_hidden": [q.width, q.width],
        "actor_lr": 1e-3,
        "critic_lr": 1e-3,
        "optimizer": "adam",
        "adam_beta1": 0.5,
        "adam_beta2": 0.999,
        "batch_size": 256,
        "gamma": 0.99,
        "tau": 1.0,
        "target_networks": false,
        "critic_norm": "crossrenorm",
        "cross_alpha": 0.5,
        "stats_batch": null,
        "stats_grad": false,
        "norm_eps": 1e-3,
        "norm_momentum": 0.01,
        "renorm_start": 100000,
        "renorm_r_max": 3.0,
        "renorm_d_max": 5.0,
        "actor_norm": "batchrenorm",
        "sac_log_std": "clip",
        "exploration_noise": 0.0,
        "policy_noise": 0.0,
        "noise_clip": 0.0,
        "policy_delay": 3,
        "sac_init_alpha": 1.0,
        "sac_alpha_lr": 1e-3,
        "sac_autotune": true,
        "start_steps": 5000,
        "eval_every": 5000,
        "eval_episodes": 10,
        "buffer_capacity": 1000000,
    });
    assert_eq!(c, want, "{name}");
    // One learning rate and 5000 learning starts on every env, Humanoid included.
    for env in ["Humanoid-v5", "HalfCheetah-v5", "Hopper-v5"] {
        assert_eq!(preset_json(name, &["--env", env]), want, "{name} on {env}");
    }
}

macro_rules! crossq {
    ($($test:ident: $name:literal => $q:expr;)*) => {$(
        #[test]
        fn $test() {
            check_crossq($name, $q);
        }
    )*};
}

crossq! {
    crossq_is_the_official_code: "crossq" => CrossQ { width: 2048 };
    crossq_1024_is_sb3_contribs_default_width: "crossq-1024" => CrossQ { width: 1024 };
    crossq_256_is_the_comparison_width: "crossq-256" => CrossQ { width: 256 };
}

/// Every preset `crossnorm presets --json` lists has a test above (a new preset needs
/// its row here).
#[test]
fn every_listed_preset_is_checked_against_the_table() {
    let out = crossnorm().args(["presets", "--json"]).output().unwrap();
    assert!(out.status.success());
    let all: Value = serde_json::from_slice(&out.stdout).unwrap();
    let listed: Vec<&str> = all
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    let here = include_str!("presets_cli.rs");
    for name in &listed {
        assert!(
            here.contains(&format!("\"{name}\" => Row"))
                || here.contains(&format!("\"{name}\" => CrossQ")),
            "preset {name} has no Table 1 (or CrossQ) test in tests/presets_cli.rs"
        );
    }
    assert_eq!(listed.len(), 19, "{listed:?}");
}

/// The compact table: one line per preset with Table 1's columns.
#[test]
fn the_table_has_one_line_per_preset_with_table1_columns() {
    let out = crossnorm().arg("presets").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1 + 19, "{text}");
    for col in [
        "preset",
        "fig",
        "algo",
        "critic norm",
        "α",
        "lr a/c",
        "τ",
        "batch",
        "optim",
    ] {
        assert!(lines[0].contains(col), "header lacks {col}: {}", lines[0]);
    }
    let row = |name: &str| -> Vec<&str> {
        let l = lines
            .iter()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no line for {name}"));
        l.split_whitespace().collect()
    };
    assert_eq!(
        row("td3-crossnorm-2048"),
        [
            "td3-crossnorm-2048",
            "3",
            "td3",
            "crossnorm",
            "0.5",
            "1e-3/1e-3",
            "no",
            "TN",
            "256",
            "(2048)",
            "rmsprop",
            "400-300",
            "400-300"
        ]
    );
    assert_eq!(
        row("crossq-256"),
        [
            "crossq-256",
            "–",
            "sac",
            "crossrenorm",
            "0.5",
            "1e-3/1e-3",
            "no",
            "TN",
            "256",
            "adam",
            "256-256",
            "256-256"
        ]
    );
    assert_eq!(
        row("ddpg-batchnorm"),
        [
            "ddpg-batchnorm",
            "1",
            "ddpg",
            "batchnorm",
            "–",
            "1e-4/1e-4",
            "5e-3",
            "100",
            "rmsprop",
            "400-300",
            "400-300"
        ]
    );
}

/// Humanoid: learning rate 5e-4 for actor and critic in every configuration (appendix
/// A.1); other envs keep the table's value. HalfCheetah (and Ant) start after 10 000
/// random steps, Hopper (and Walker) after 1000.
#[test]
fn per_env_resolution_humanoid_lr_and_halfcheetah_start_steps() {
    for name in ["ddpg-crossnorm", "td3", "sac", "td3-crossrenorm"] {
        let h = preset_json(name, &["--env", "Humanoid-v5"]);
        assert_eq!(
            (h["actor_lr"].as_f64(), h["critic_lr"].as_f64()),
            (Some(5e-4), Some(5e-4)),
            "{name}"
        );
        assert_eq!(h["start_steps"], 1000, "{name} on Humanoid");
        let c = preset_json(name, &["--env", "HalfCheetah-v5"]);
        let plain = preset_json(name, &[]);
        assert_eq!(c["actor_lr"], plain["actor_lr"], "{name} on HalfCheetah");
        assert_eq!(c["start_steps"], 10000, "{name} on HalfCheetah");
        assert_eq!(
            preset_json(name, &["--env", "Ant-v5"])["start_steps"],
            10000
        );
        assert_eq!(
            preset_json(name, &["--env", "Hopper-v5"])["start_steps"],
            1000
        );
    }
}

#[test]
fn an_unknown_preset_is_a_one_line_error() {
    let out = crossnorm().args(["presets", "td4"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("unknown preset `td4`") && err.contains("td3-crossrenorm"),
        "{err}"
    );
}

/// The resolved learning rate reaches config.json of a real Humanoid run, and an
/// explicit `--actor-lr` still wins over it.
#[cfg(feature = "python")]
#[test]
fn a_humanoid_run_records_5e_4_in_config_json() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &std::path::Path, extra: &[&str]| -> Value {
        crossnorm()
            .args([
                "train",
                "--quiet",
                "--preset",
                "td3-crossnorm",
                "--env",
                "Humanoid-v5",
            ])
            .args(["--steps", "20", "--start-steps", "10", "--eval-every", "20"])
            .args([
                "--eval-episodes",
                "1",
                "--actor-hidden",
                "8",
                "--critic-hidden",
                "8",
            ])
            .args(["--batch-size", "4", "--out", out.to_str().unwrap()])
            .args(extra)
            .assert()
            .success();
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap()
    };
    let c = run(&dir.path().join("a"), &[]);
    assert_eq!(c["env"], "Humanoid-v5");
    assert_eq!(c["config"]["actor_lr"], 5e-4);
    assert_eq!(c["config"]["critic_lr"], 5e-4);
    let c = run(&dir.path().join("b"), &["--actor-lr", "1e-3"]);
    assert_eq!(c["config"]["actor_lr"], 1e-3);
    assert_eq!(c["config"]["critic_lr"], 5e-4);
}
