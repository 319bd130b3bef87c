//! gymnasium through pyo3. Needs the venv:
//! `python3 -m venv .venv && .venv/bin/pip install -r requirements.txt`, then
//! `cargo test --features python --test env_gym`.
#![cfg(feature = "python")]

use crossnorm::env::{make_env, EnvError};

#[test]
fn hopper_steps_with_finite_outputs_and_time_limit() {
    let mut env = make_env("Hopper-v5", 0).unwrap();
    assert_eq!(
        (env.obs_dim(), env.action_dim(), env.max_episode_steps()),
        (11, 3, 1000)
    );
    assert_eq!(env.action_low(), &[-1.0; 3]);
    assert_eq!(env.action_high(), &[1.0; 3]);
    let first = env.reset(None).unwrap();
    assert_eq!(first.len(), 11);
    let (mut episodes, mut t) = (0, 0);
    for i in 0..400 {
        let action = [(i as f32 * 0.1).sin(), (i as f32 * 0.2).cos(), -0.5];
        let step = env.step(&action).unwrap();
        t += 1;
        assert_eq!(step.obs.len(), 11);
        assert!(step.obs.iter().all(|v| v.is_finite()) && step.reward.is_finite());
        assert!(!step.truncated || t == 1000);
        if step.done() {
            episodes += 1;
            t = 0;
            env.reset(None).unwrap();
        }
    }
    assert!(
        episodes >= 1,
        "an open-loop Hopper falls (terminates) within 400 steps"
    );
    // Seeded resets reproduce the same start.
    assert_eq!(
        make_env("Hopper-v5", 0).unwrap().reset(None).unwrap(),
        first
    );
}

#[test]
fn pendulum_reset_step_and_truncation() {
    let mut env = make_env("Pendulum-v1", 1).unwrap();
    assert_eq!(
        (env.obs_dim(), env.action_dim(), env.max_episode_steps()),
        (3, 1, 200)
    );
    assert_eq!(
        (env.action_low(), env.action_high()),
        (&[-2.0f32][..], &[2.0f32][..])
    );
    let obs = env.reset(Some(5)).unwrap();
    assert_eq!(obs, env.reset(Some(5)).unwrap());
    for t in 1..=200 {
        let step = env.step(&[1.5]).unwrap();
        assert!(step.obs.iter().all(|v| v.is_finite()) && step.reward <= 0.0);
        assert!(!step.terminated);
        assert_eq!(step.truncated, t == 200);
    }
    assert!(matches!(
        env.step(&[0.0]),
        Err(EnvError::StepAfterDone { .. })
    ));
}

#[test]
fn discrete_action_space_is_refused_clearly() {
    let e = make_env("CartPole-v1", 0).err().unwrap();
    assert_eq!(e.to_string(), "env CartPole-v1 has a Discrete action space; crossnorm needs a continuous Box action space");
}

#[test]
fn unknown_id_is_one_line_naming_the_id() {
    for id in ["NoSuchEnv-v0", "Hopper-v99", "not an id"] {
        let e = make_env(id, 0).err().unwrap();
        let message = e.to_string();
        assert!(matches!(e, EnvError::UnknownId { .. }), "{id}: {message}");
        assert!(
            message.contains(id) && !message.contains('\n') && !message.contains("Traceback"),
            "{message}"
        );
    }
}

#[test]
fn the_mujoco_set_builds() {
    for (id, obs_dim, action_dim) in [
        ("Walker2d-v5", 17, 6),
        ("HalfCheetah-v5", 17, 6),
        ("Ant-v5", 105, 8),
        ("Humanoid-v5", 348, 17),
    ] {
        let mut env = make_env(id, 0).unwrap();
        assert_eq!(
            (env.obs_dim(), env.action_dim()),
            (obs_dim, action_dim),
            "{id}"
        );
        env.reset(None).unwrap();
        let step = env.step(&vec![0.0; action_dim]).unwrap();
        assert!(step.obs.iter().all(|v| v.is_finite()), "{id}");
    }
}
