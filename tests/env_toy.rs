//! The built-in `PointMass-v0` env through the public `make_env` entry point:
//! determinism by seed, per-dimension action bounds, termination vs truncation.

use crossnorm::env::{make_env, Env, EnvError};

const ID: &str = "PointMass-v0";

/// Roll out `steps` steps of a fixed open-loop action sequence, resetting on episode
/// end, and record everything observable.
fn rollout(env: &mut dyn Env, steps: usize) -> Vec<(Vec<f32>, f64, bool, bool)> {
    let mut out = vec![(env.reset(None).unwrap(), 0.0, false, false)];
    for t in 0..steps {
        let action = [((t as f32) * 0.37).sin(), 2.0 * ((t as f32) * 0.11).cos()];
        let step = env.step(&action).unwrap();
        let done = step.done();
        out.push((step.obs, step.reward, step.terminated, step.truncated));
        if done {
            out.push((env.reset(None).unwrap(), 0.0, false, false));
        }
    }
    out
}

#[test]
fn same_seed_same_episodes_other_seed_differs() {
    let a = rollout(make_env(ID, 3).unwrap().as_mut(), 1000);
    let b = rollout(make_env(ID, 3).unwrap().as_mut(), 1000);
    let c = rollout(make_env(ID, 4).unwrap().as_mut(), 1000);
    assert_eq!(a, b);
    assert_ne!(a[0].0, c[0].0);
}

#[test]
fn reset_with_seed_restarts_the_stream() {
    let mut env = make_env(ID, 0).unwrap();
    let first = env.reset(Some(11)).unwrap();
    let second = env.reset(None).unwrap();
    assert_ne!(first, second);
    assert_eq!(env.reset(Some(11)).unwrap(), first);
    assert_eq!(env.reset(None).unwrap(), second);
    // The constructor's seed is the first reset's seed.
    assert_eq!(make_env(ID, 11).unwrap().reset(None).unwrap(), first);
}

#[test]
fn dimensions_and_bounds_are_per_dimension() {
    let env = make_env(ID, 0).unwrap();
    assert_eq!(
        (env.obs_dim(), env.action_dim(), env.max_episode_steps()),
        (4, 2, 200)
    );
    assert_eq!(env.action_low(), &[-1.0, -2.0]);
    assert_eq!(env.action_high(), &[1.0, 2.0]);
}

/// The second dimension accepts twice the first's force: a clamp to the first
/// dimension's bound would make these two pushes equal.
#[test]
fn second_dimension_is_not_clamped_to_the_first_bound() {
    let dv = |action: [f32; 2]| {
        let mut env = make_env(ID, 5).unwrap();
        let obs = env.reset(None).unwrap();
        let next = env.step(&action).unwrap().obs;
        (next[2] - 0.95 * obs[2], next[3] - 0.95 * obs[3])
    };
    let (_, full) = dv([0.0, 2.0]);
    let (_, half) = dv([0.0, 1.0]);
    assert!(
        (full - 2.0 * half).abs() < 1e-6 && (full - 0.2).abs() < 1e-6,
        "{full} {half}"
    );
    // Beyond the bound the actuator saturates.
    let (over_x, over_y) = dv([5.0, 5.0]);
    assert!(
        (over_x - 0.1).abs() < 1e-6 && (over_y - 0.2).abs() < 1e-6,
        "{over_x} {over_y}"
    );
    // Observations are the state and finite.
    let mut env = make_env(ID, 5).unwrap();
    assert!(env.reset(None).unwrap().iter().all(|v| v.is_finite()));
}

#[test]
fn doing_nothing_is_truncated_at_the_time_limit() {
    let mut env = make_env(ID, 1).unwrap();
    env.reset(None).unwrap();
    for t in 1..=200 {
        let step = env.step(&[0.0, 0.0]).unwrap();
        assert!(
            !step.terminated,
            "damped drift from |p| ≤ 1 stays in the arena"
        );
        assert_eq!(step.truncated, t == 200, "step {t}");
        assert!(step.reward > 0.0 && step.reward <= 1.0);
    }
    assert!(matches!(
        env.step(&[0.0, 0.0]),
        Err(EnvError::StepAfterDone { .. })
    ));
}

#[test]
fn leaving_the_arena_terminates_before_the_limit() {
    let mut env = make_env(ID, 2).unwrap();
    env.reset(None).unwrap();
    let mut steps = 0;
    let last = loop {
        steps += 1;
        let step = env.step(&[1.0, 2.0]).unwrap();
        if step.done() {
            break step;
        }
    };
    assert!(last.terminated && !last.truncated);
    assert!(steps < 200, "{steps}");
    // The stored observation is the real final one, outside the arena.
    assert!(last.obs[0] > 2.0 || last.obs[1] > 2.0, "{:?}", last.obs);
}

#[test]
fn misuse_gives_errors() {
    let mut env = make_env(ID, 0).unwrap();
    assert!(matches!(
        env.step(&[0.0, 0.0]),
        Err(EnvError::StepBeforeReset { .. })
    ));
    env.reset(None).unwrap();
    let e = env.step(&[0.0, f32::NAN]).unwrap_err();
    assert!(
        e.to_string()
            .contains("non-finite action value NaN at index 1"),
        "{e}"
    );
}

#[cfg(not(feature = "python"))]
#[test]
fn gymnasium_ids_need_the_python_feature() {
    let e = make_env("Walker2d-v5", 0).err().unwrap().to_string();
    assert!(
        e.contains("Walker2d-v5") && e.contains("--features python") && !e.contains('\n'),
        "{e}"
    );
}
