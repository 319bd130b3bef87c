//! `crossnorm features`: streaming moments equal the full-matrix moments, the
//! evaluation sample is reproducible by seed, the problem file round-trips through
//! `phase-diagram`, and bad input fails with one line naming the file, exit 2, and no
//! output directory.
use std::path::Path;

mod common;
use common::{crossnorm, Train};

use crossnorm::linear::{Moments, Rows};
use crossnorm::nn::Mlp;
use crossnorm::rl::agent::{actor_config, critic_config};
use crossnorm::rl::buffer::ReplayBuffer;
use crossnorm::rl::features::{
    critic_problem, eval_indices, CriticFeatures, FeatureOptions, RewardMode,
};
use crossnorm::rl::presets;
use faer::{Mat, Par};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A buffer of `n` random transitions (obs 3, action 2), with some terminals.
fn random_buffer(n: usize, seed: u64) -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = ReplayBuffer::new(3, 2, n);
    for i in 0..n {
        let o: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
        let o2: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        b.push(&o, &a, rng.random_range(-1.0..1.0), &o2, i % 17 == 0);
    }
    b
}

fn nets(norm: &str) -> (Mlp<f32>, Mlp<f32>) {
    let mut config = presets::preset(norm).unwrap();
    config.critic_hidden = vec![16, 12];
    // Running statistics that mix the pass below with the initial ones (PyTorch's 0.1),
    // so the features stay O(1) as the tolerances below assume; the CrossNorm presets'
    // momentum 1 would take them from the 64-row pass alone, whose small variances
    // blow the buffer's features up.
    config.norm_momentum = 0.1;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let actor = Mlp::new(&actor_config(3, &[8], 2, true), &mut rng);
    let mut critic = Mlp::new(&critic_config(&config, 5), &mut rng);
    // Non-trivial running statistics for normalized critics: one train pass.
    let x = Mat::from_fn(64, 5, |i, j| ((i * 5 + j) as f32 * 0.37).sin());
    critic.forward_train(x.as_ref());
    (actor, critic)
}

/// Moments of the full n × k feature matrices, computed directly.
fn full_moments(buffer: &ReplayBuffer, f: &CriticFeatures<'_>, mode: RewardMode) -> Moments {
    let n = buffer.len();
    let (phi, mut next) = f.phi_pair(buffer, &(0..n).collect::<Vec<_>>());
    let reward = match mode {
        RewardMode::Zero => vec![0.0; n],
        RewardMode::Real => {
            for i in 0..n {
                for j in 0..next.ncols() {
                    next[(i, j)] *= buffer.not_done()[i] as f64;
                }
            }
            buffer.rewards().iter().map(|&r| r as f64).collect()
        }
    };
    Moments::from_rows(
        &Rows {
            weights: vec![1.0 / n as f64; n],
            phi,
            next_phi: next,
            reward,
        },
        Par::Seq,
    )
}

fn max_diff(a: impl IntoIterator<Item = f64>, b: impl IntoIterator<Item = f64>) -> f64 {
    a.into_iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn flat(m: &Mat<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

#[test]
fn streaming_moments_equal_full_matrix_moments() {
    let buffer = random_buffer(1000, 1);
    for preset in ["ddpg-no-tn", "td3-crossnorm"] {
        let (actor, critic) = nets(preset);
        let f = CriticFeatures::new(&critic, &actor).unwrap();
        assert_eq!(f.k(), 13, "12 hidden features + the bias feature");
        for mode in [RewardMode::Zero, RewardMode::Real] {
            // A chunk size that does not divide n, so the last chunk is partial.
            let options = FeatureOptions {
                chunk: 77,
                eval_rows: 100,
                rewards: mode,
                ..FeatureOptions::default()
            };
            let (problem, stats) =
                critic_problem("t", &buffer, &f, &options, Path::new("mem")).unwrap();
            assert_eq!((stats.rows, stats.k, stats.eval_rows), (1000, 13, 100));
            let full = full_moments(&buffer, &f, mode);
            let m = &problem.moments;
            // Sums of 1000 products of O(1) values: a few ulps of the sum per entry.
            let tol = 1e3 * f64::EPSILON * 10.0;
            assert!(
                max_diff(m.mu.clone(), full.mu.clone()) < tol,
                "{preset} {mode:?} mu"
            );
            assert!(
                max_diff(m.mu_next.clone(), full.mu_next.clone()) < tol,
                "{preset} {mode:?} mu'"
            );
            assert!(
                max_diff(flat(&m.c), flat(&full.c)) < tol,
                "{preset} {mode:?} C"
            );
            assert!(
                max_diff(flat(&m.x), flat(&full.x)) < tol,
                "{preset} {mode:?} X"
            );
            assert!(
                max_diff(m.b.clone(), full.b.clone()) < tol,
                "{preset} {mode:?} b"
            );
            assert!((m.rbar - full.rbar).abs() < tol);
            // The bias feature: μ's last entry is exactly 1, and C's corner too.
            assert!((m.mu[12] - 1.0).abs() < tol && (m.c[(12, 12)] - 1.0).abs() < tol);
            if mode == RewardMode::Zero {
                assert_eq!((m.rbar, m.b.iter().all(|&v| v == 0.0)), (0.0, true));
            }
        }
    }
}

#[test]
fn theta0_makes_v_the_critics_q() {
    let buffer = random_buffer(50, 2);
    let (actor, critic) = nets("ddpg-no-tn");
    let f = CriticFeatures::new(&critic, &actor).unwrap();
    let (phi, _) = f.phi_pair(&buffer, &[0, 1, 2]);
    let theta = f.theta0();
    let sa = Mat::from_fn(3, 5, |i, j| {
        if j < 3 {
            buffer.obs()[i * 3 + j]
        } else {
            buffer.actions()[i * 2 + j - 3]
        }
    });
    let q = critic.forward_eval(sa.as_ref());
    for i in 0..3 {
        let v: f64 = (0..f.k()).map(|j| phi[(i, j)] * theta[j]).sum();
        assert!(
            (v - q[(i, 0)] as f64).abs() < 1e-5,
            "row {i}: θ₀ᵀφ = {v}, Q = {}",
            q[(i, 0)]
        );
    }
}

#[test]
fn evaluation_sample_is_reproducible_by_seed() {
    assert_eq!(eval_indices(10_000, 1024, 3), eval_indices(10_000, 1024, 3));
    assert_ne!(eval_indices(10_000, 1024, 3), eval_indices(10_000, 1024, 4));
    let idx = eval_indices(10_000, 1024, 3);
    assert!(
        idx.windows(2).all(|w| w[0] < w[1]) && idx.len() == 1024 && *idx.last().unwrap() < 10_000
    );
    assert_eq!(eval_indices(10, 1024, 3), (0..10).collect::<Vec<_>>());
    let buffer = random_buffer(3000, 3);
    let (actor, critic) = nets("ddpg-no-tn");
    let f = CriticFeatures::new(&critic, &actor).unwrap();
    let run = |seed| {
        let options = FeatureOptions {
            seed,
            ..FeatureOptions::default()
        };
        flat(
            &critic_problem("t", &buffer, &f, &options, Path::new("mem"))
                .unwrap()
                .0
                .eval_phi,
        )
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
fn non_finite_features_are_an_error_naming_the_source() {
    let buffer = random_buffer(100, 4);
    let (actor, mut critic) = nets("ddpg-no-tn");
    // The last hidden Linear's bias (the last 12 parameters of its tensor) to +∞: the
    // features become +∞ through ReLU.
    let params = critic.tensors_mut().nth(1).unwrap().0;
    let len = params.len();
    params[len - 12..].fill(f32::INFINITY);
    let f = CriticFeatures::new(&critic, &actor).unwrap();
    let err = critic_problem(
        "t",
        &buffer,
        &f,
        &FeatureOptions::default(),
        Path::new("run/checkpoint.bin"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("run/checkpoint.bin") && err.contains("inf"),
        "{err}"
    );
}

/// A short TD3 PointMass run with its buffer exported.
fn train_run(dir: &Path) {
    Train::new("td3", "PointMass-v0", 1500, dir)
        .hidden("16,16", "24,24")
        .schedule(200, 1500, 1)
        .args(&["--checkpoint-every", "500", "--save-buffer"])
        .assert()
        .success();
}

#[test]
fn problem_file_round_trips_through_phase_diagram() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train_run(&run);
    let out = tmp.path().join("feat");
    crossnorm()
        .args(["features", "--run"])
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let problem = crossnorm::linear::load::load_file(&out.join("problem.json")).unwrap();
    assert_eq!(problem.k(), 25);
    assert_eq!(problem.eval_phi.nrows(), 1024);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("features.json")).unwrap()).unwrap();
    assert_eq!(meta["rows"], 1500);
    // The written moments are the ones loaded back.
    let again = problem.to_json();
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("problem.json")).unwrap()).unwrap();
    assert_eq!(serde_json::to_value(&again).unwrap(), written);
    let pd = tmp.path().join("pd");
    crossnorm()
        .args(["phase-diagram", "--problem"])
        .arg(out.join("problem.json"))
        .args([
            "--alpha", "0:1:3", "--beta", "0:1:3", "--iters", "2000", "--out",
        ])
        .arg(&pd)
        .assert()
        .success();
    assert!(pd.join("grid.npy").is_file() && pd.join("summary.json").is_file());
    // q2, real rewards and an untrained critic also produce valid problems.
    let out2 = tmp.path().join("feat2");
    crossnorm()
        .args([
            "features",
            "--critic",
            "q2",
            "--rewards",
            "real",
            "--untrained",
            "--seed",
            "3",
            "--run",
        ])
        .arg(&run)
        .arg("--out")
        .arg(&out2)
        .assert()
        .success();
    let p2 = crossnorm::linear::load::load_file(&out2.join("problem.json")).unwrap();
    assert!(p2.moments.rbar != 0.0);
}

fn fails(args: &[&std::ffi::OsStr], out: &Path, needle: &str) {
    let a = crossnorm()
        .arg("features")
        .args(args)
        .arg("--out")
        .arg(out)
        .assert()
        .code(2);
    let err = String::from_utf8_lossy(&a.get_output().stderr).to_string();
    assert!(
        err.contains(needle),
        "stderr `{err}` does not name `{needle}`"
    );
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(!out.exists(), "nothing written on bad input");
}

#[test]
fn bad_input_names_the_file_exits_2_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train_run(&run);
    let out = tmp.path().join("out");
    let os = |p: &Path| p.as_os_str().to_owned();
    // Missing checkpoint.
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    fails(&["--run".as_ref(), &os(&empty)], &out, "checkpoint.bin");
    // Arrays that disagree in length.
    let short = tmp.path().join("short");
    std::fs::create_dir(&short).unwrap();
    for f in ["obs", "action", "reward", "next_obs", "not_done"] {
        std::fs::copy(
            run.join("buffer").join(format!("{f}.npy")),
            short.join(format!("{f}.npy")),
        )
        .unwrap();
    }
    let a: ndarray::Array2<f32> = ndarray_npy::read_npy(short.join("action.npy")).unwrap();
    ndarray_npy::write_npy(
        short.join("action.npy"),
        &a.slice(ndarray::s![..10, ..]).to_owned(),
    )
    .unwrap();
    fails(
        &[
            "--run".as_ref(),
            &os(&run),
            "--buffer".as_ref(),
            &os(&short),
        ],
        &out,
        "action.npy",
    );
    // A buffer of another env (wider observations) than the run's networks.
    let wide = tmp.path().join("wide");
    std::fs::create_dir(&wide).unwrap();
    for f in ["action", "reward", "not_done"] {
        std::fs::copy(
            run.join("buffer").join(format!("{f}.npy")),
            wide.join(format!("{f}.npy")),
        )
        .unwrap();
    }
    for f in ["obs", "next_obs"] {
        let o: ndarray::Array2<f32> =
            ndarray_npy::read_npy(run.join("buffer").join(format!("{f}.npy"))).unwrap();
        let w = ndarray::concatenate(ndarray::Axis(1), &[o.view(), o.view()]).unwrap();
        ndarray_npy::write_npy(wide.join(format!("{f}.npy")), &w).unwrap();
    }
    fails(
        &["--run".as_ref(), &os(&run), "--buffer".as_ref(), &os(&wide)],
        &out,
        "obs.npy",
    );
    // q2 of a one-critic run is impossible here (TD3 has two), so ask for a bad name.
    let a = crossnorm()
        .args(["features", "--critic", "q3", "--run"])
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(2);
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("q3"));
}

/// `features --samples N`: N distinct buffer rows (all of them when N ≥ n) in .npy
/// files beside problem.json; with every row their moments are the problem's; the same
/// seed gives the same rows; `sampled` draws its minibatches from them; a damaged or
/// missing sample file is exit 2 naming the field and the file.
#[test]
fn sampled_rows_of_the_buffer_feed_sampled_td() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train_run(&run);
    let features = |out: &Path, extra: &[&str]| {
        crossnorm()
            .args(["features", "--rewards", "real", "--run"])
            .arg(&run)
            .args(extra)
            .arg("--out")
            .arg(out)
            .assert()
            .success();
    };
    let all = tmp.path().join("all");
    features(&all, &["--samples", "1000000"]);
    let p = crossnorm::linear::load::load_file(&all.join("problem.json")).unwrap();
    let rows = p.samples.as_ref().expect("sampled rows");
    assert_eq!(rows.phi.nrows(), 1500);
    assert!(p.rows.is_none());
    // Every row: the rows' own moments are the streamed ones.
    let m = Moments::from_rows(rows, Par::Seq);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-10 * (1.0 + b.abs());
    for i in 0..p.k() {
        assert!(close(m.mu[i], p.moments.mu[i]) && close(m.mu_next[i], p.moments.mu_next[i]));
        assert!(close(m.b[i], p.moments.b[i]));
        for j in 0..p.k() {
            assert!(close(m.c[(i, j)], p.moments.c[(i, j)]));
            assert!(close(m.x[(i, j)], p.moments.x[(i, j)]), "X[{i},{j}]");
        }
    }
    assert!(close(m.rbar, p.moments.rbar) && m.rbar != 0.0);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(all.join("features.json")).unwrap()).unwrap();
    assert_eq!(meta["samples"], 1500);

    // 200 rows: distinct, the same for the same seed, other rows for another.
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    features(&a, &["--samples", "200", "--seed", "3"]);
    features(&b, &["--samples", "200", "--seed", "3"]);
    features(&c, &["--samples", "200", "--seed", "4"]);
    let bytes = |d: &Path| std::fs::read(d.join("samples_phi.npy")).unwrap();
    assert_eq!(bytes(&a), bytes(&b));
    assert_ne!(bytes(&a), bytes(&c));
    let pa = crossnorm::linear::load::load_file(&a.join("problem.json")).unwrap();
    let ra = pa.samples.as_ref().unwrap();
    assert_eq!(ra.phi.nrows(), 200);
    let idx = crossnorm::rl::features::sample_indices(1500, 200, 3);
    assert!(idx.windows(2).all(|w| w[0] < w[1]));
    for (r, &i) in idx.iter().enumerate().step_by(37) {
        for j in 0..pa.k() {
            assert!(
                (ra.phi[(r, j)] - rows.phi[(i, j)]).abs() <= 1e-6 * (1.0 + rows.phi[(i, j)].abs())
            );
            let nx = rows.next_phi[(i, j)];
            assert!((ra.next_phi[(r, j)] - nx).abs() <= 1e-6 * (1.0 + nx.abs()));
        }
    }

    // Sampled TD on them; the expected update is the full buffer's.
    let s = tmp.path().join("s");
    crossnorm()
        .args(["sampled", "--problem"])
        .arg(a.join("problem.json"))
        .args([
            "--alpha", "0:1:2", "--beta", "0:1:2", "--iters", "300", "--seeds", "2",
        ])
        .args([
            "--batch",
            "64",
            "--recenter",
            "batch",
            "--scale",
            "joint-std",
            "--out",
        ])
        .arg(&s)
        .assert()
        .success();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["rows"], 200);
    assert_eq!(summary["features"], 25);

    // Without --samples: no rows to draw; a damaged file names the field and the file.
    let plain = tmp.path().join("plain");
    features(&plain, &[]);
    let sampled_fails = |problem: &Path, needle: &str| {
        let out = tmp.path().join("fail");
        let o = crossnorm()
            .args(["sampled", "--problem"])
            .arg(problem)
            .args(["--iters", "10", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(err.lines().count() == 1 && err.contains(needle), "{err}");
        assert!(!out.exists());
    };
    sampled_fails(&plain.join("problem.json"), "features --samples N");
    std::fs::write(a.join("samples_weights.npy"), b"not an npy file").unwrap();
    sampled_fails(&a.join("problem.json"), "samples.weights");
    std::fs::remove_file(b.join("samples_next_phi.npy")).unwrap();
    sampled_fails(&b.join("problem.json"), "samples_next_phi.npy");
}
