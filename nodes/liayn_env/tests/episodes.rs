//! Episodes: determinism, reset noise, termination versus truncation, reward bookkeeping.

use liayn_env::{all_specs, Env, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Uniform random actions over the control range, from their own seeded generator.
fn random_action(env: &Env, rng: &mut ChaCha8Rng) -> Vec<f64> {
    env.action_low()
        .iter()
        .zip(env.action_high())
        .map(|(&lo, &hi)| lo + (hi - lo) * rng.random::<f64>())
        .collect()
}

/// Everything an episode produced, bit for bit: observations, rewards and flags,
/// resetting whenever an episode ends.
fn rollout(name: &str, seed: u64, steps: usize) -> Vec<(Vec<f64>, f64, bool, bool)> {
    let mut env = Env::new(name, seed).unwrap();
    let mut actions = ChaCha8Rng::seed_from_u64(1234);
    let mut out = vec![(env.reset(), 0.0, false, false)];
    for _ in 0..steps {
        let a = random_action(&env, &mut actions);
        let Step {
            obs,
            reward,
            terminated,
            truncated,
            ..
        } = env.step(&a).unwrap();
        out.push((obs, reward, terminated, truncated));
        if terminated || truncated {
            out.push((env.reset(), 0.0, false, false));
        }
    }
    out
}

fn same_bits(a: &[(Vec<f64>, f64, bool, bool)], b: &[(Vec<f64>, f64, bool, bool)]) -> bool {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            bits(&x.0) == bits(&y.0) && x.1.to_bits() == y.1.to_bits() && x.2 == y.2 && x.3 == y.3
        })
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    for s in all_specs() {
        let first = rollout(s.name, 42, 200);
        let second = rollout(s.name, 42, 200);
        assert!(
            same_bits(&first, &second),
            "{} is not deterministic",
            s.name
        );
        let other = rollout(s.name, 43, 200);
        assert!(
            !same_bits(&first, &other),
            "{}: seeds 42 and 43 gave the same run",
            s.name
        );
    }
}

#[test]
fn two_envs_step_independently_and_reseed_replays_the_noise() {
    // Interleaving two envs of the same task must not couple them (they share the model).
    let mut a = Env::new("Ant", 5).unwrap();
    let mut b = Env::new("Ant", 6).unwrap();
    let (oa, ob) = (a.reset(), b.reset());
    assert_ne!(oa, ob);
    let zero = [0.0; 8];
    for _ in 0..20 {
        a.step(&zero).unwrap();
        b.step(&zero).unwrap();
    }
    let mut alone = Env::new("Ant", 5).unwrap();
    alone.reset();
    for _ in 0..20 {
        alone.step(&zero).unwrap();
    }
    assert_eq!(a.observation(), alone.observation());

    // reseed(s) then reset() gives the start that a fresh env with seed s gets.
    a.reseed(6);
    assert_eq!(a.reset(), Env::new("Ant", 6).unwrap().reset());
}

/// Documented reset noise: (qpos half-width, qvel kind and scale).
enum Vel {
    Uniform(f64),
    Normal(f64),
}

#[test]
fn reset_noise_stays_within_the_documented_bounds() {
    let table = [
        ("InvertedDoublePendulum", 0.1, Vel::Normal(0.1)),
        ("Hopper", 5e-3, Vel::Uniform(5e-3)),
        ("Walker2d", 5e-3, Vel::Uniform(5e-3)),
        ("HalfCheetah", 0.1, Vel::Normal(0.1)),
        ("Ant", 0.1, Vel::Normal(0.1)),
        ("Humanoid", 1e-2, Vel::Uniform(1e-2)),
    ];
    for (name, half_width, vel) in table {
        let mut env = Env::new(name, 11).unwrap();
        // A new env sits at the reference pose, at rest.
        let qpos0 = env.qpos();
        assert!(env.qvel().iter().all(|&v| v == 0.0));
        let (mut dq, mut dv) = (Vec::new(), Vec::new());
        for _ in 0..200 {
            env.reset();
            assert_eq!(env.elapsed_steps(), 0);
            assert_eq!(env.sim_time(), 0.0);
            dq.extend(env.qpos().iter().zip(&qpos0).map(|(q, q0)| q - q0));
            dv.extend(env.qvel());
        }
        assert!(
            dq.iter().all(|d| d.abs() <= half_width),
            "{name}: qpos noise out of bounds"
        );
        let std = |x: &[f64]| {
            let mean = x.iter().sum::<f64>() / x.len() as f64;
            (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
        };
        // U(-w, w) has standard deviation w / sqrt(3).
        let uniform_std = |w: f64| w / 3f64.sqrt();
        assert!(
            (std(&dq) / uniform_std(half_width) - 1.0).abs() < 0.1,
            "{name}: qpos spread"
        );
        match vel {
            Vel::Uniform(w) => {
                assert!(
                    dv.iter().all(|d| d.abs() <= w),
                    "{name}: qvel noise out of bounds"
                );
                assert!(
                    (std(&dv) / uniform_std(w) - 1.0).abs() < 0.1,
                    "{name}: qvel spread"
                );
            }
            Vel::Normal(scale) => {
                assert!((std(&dv) / scale - 1.0).abs() < 0.1, "{name}: qvel spread");
                // A normal, unlike a uniform of the same scale, goes past 2 sigma now and then.
                assert!(
                    dv.iter().any(|d| d.abs() > 2.0 * scale),
                    "{name}: qvel tails"
                );
            }
        }
    }
}

#[test]
fn half_cheetah_never_fails_and_is_truncated_at_exactly_1000_steps() {
    let mut env = Env::new("HalfCheetah", 0).unwrap();
    let mut actions = ChaCha8Rng::seed_from_u64(7);
    env.reset();
    for k in 1..=1000 {
        let step = env.step(&random_action(&env, &mut actions)).unwrap();
        assert!(!step.terminated, "HalfCheetah terminated at step {k}");
        assert_eq!(step.truncated, k == 1000, "truncated flag at step {k}");
        assert_eq!(env.elapsed_steps(), k);
    }
    // Simulated time is 1000 env steps of 5 x 10 ms.
    assert!(
        (env.sim_time() - 50.0).abs() < 1e-9,
        "sim time {}",
        env.sim_time()
    );
    // A reset starts the count again.
    env.reset();
    assert_eq!(env.elapsed_steps(), 0);
    assert!(!env.step(&[0.0; 6]).unwrap().truncated);
}

#[test]
fn a_falling_pendulum_terminates_and_is_not_truncated() {
    let mut env = Env::new("InvertedDoublePendulum", 0).unwrap();
    env.reset();
    // Both poles tilted 0.3 rad, no control: the tip drops below 1 m within a few seconds.
    env.set_state(&[0.0, 0.3, 0.0], &[0.0, 0.0, 0.0]).unwrap();
    let mut ended = None;
    for k in 1..=1000 {
        let step = env.step(&[0.0]).unwrap();
        if step.terminated {
            ended = Some((k, step));
            break;
        }
    }
    let (k, step) = ended.expect("the pendulum should fall");
    assert!(k < 200, "fell only after {k} steps");
    assert!(!step.truncated);
    assert_eq!(step.terms.healthy, 10.0);
}

#[test]
fn unhealthy_locomotion_states_terminate() {
    // (env, qpos index, value): a torso too low or pitched too far fails on the next step.
    let cases = [
        ("Hopper", 1, 0.6),   // height must stay above 0.7 m
        ("Hopper", 2, 0.5),   // pitch must stay inside (-0.2, 0.2)
        ("Walker2d", 1, 2.5), // height must stay inside (0.8, 2.0)
        ("Walker2d", 2, -1.5),
        ("Ant", 2, 1.5),      // height must stay inside [0.2, 1.0]
        ("Humanoid", 2, 0.7), // height must stay inside (1.0, 2.0)
    ];
    for (name, index, value) in cases {
        let mut env = Env::new(name, 0).unwrap();
        env.reset();
        let mut qpos = env.qpos();
        qpos[index] = value;
        env.set_state(&qpos, &env.qvel()).unwrap();
        let step = env.step(&vec![0.0; env.spec().act_dim]).unwrap();
        assert!(
            step.terminated,
            "{name} with qpos[{index}] = {value} should fail"
        );
        assert!(!step.truncated);
        // v3 still pays the healthy reward on the failing step.
        assert!(step.terms.healthy > 0.0);
    }
    // And a freshly reset robot is healthy.
    for s in all_specs() {
        let mut env = Env::new(s.name, 0).unwrap();
        env.reset();
        let step = env.step(&vec![0.0; s.act_dim]).unwrap();
        assert!(!step.terminated, "{} failed on its first step", s.name);
    }
}

#[test]
fn reward_is_the_sum_of_its_terms() {
    for s in all_specs() {
        let mut env = Env::new(s.name, 2).unwrap();
        let mut actions = ChaCha8Rng::seed_from_u64(3);
        env.reset();
        let mut contact_seen = false;
        for _ in 0..100 {
            let step = env.step(&random_action(&env, &mut actions)).unwrap();
            let t = step.terms;
            let sum = t.forward + t.healthy - t.control_cost - t.contact_cost - t.balance_cost - t.distance_cost;
            assert!(
                (step.reward - sum).abs() <= 1e-12 * (1.0 + step.reward.abs()),
                "{}",
                s.name
            );
            assert!(t.control_cost >= 0.0 && t.contact_cost >= 0.0 && t.balance_cost >= 0.0);
            contact_seen |= t.contact_cost > 0.0;
            if step.terminated {
                env.reset();
            }
        }
        // Only Ant and Humanoid charge contacts, and both touch the floor within 100 steps.
        assert_eq!(
            contact_seen,
            matches!(s.name, "Ant" | "Humanoid"),
            "{}",
            s.name
        );
    }
}

#[test]
fn control_cost_charges_the_action_as_given_but_physics_clamps_it() {
    let mut env = Env::new("Hopper", 0).unwrap();
    env.reset();
    let (qpos, qvel) = (env.qpos(), env.qvel());
    let wild = env.step(&[3.0, -2.0, 1.0]).unwrap();
    let after_wild = (env.qpos(), env.qvel());
    env.set_state(&qpos, &qvel).unwrap();
    let tame = env.step(&[1.0, -1.0, 1.0]).unwrap();
    // Hopper's control cost is 1e-3 * sum(a^2) of the unclamped action ...
    assert!((wild.terms.control_cost - 1e-3 * 14.0).abs() < 1e-15);
    assert!((tame.terms.control_cost - 1e-3 * 3.0).abs() < 1e-15);
    // ... while MuJoCo applies the clamped control, so the motion is the same.
    assert_eq!(after_wild, (env.qpos(), env.qvel()));
}

#[test]
fn forward_reward_is_the_root_displacement_over_dt() {
    let mut env = Env::new("HalfCheetah", 4).unwrap();
    env.reset();
    let x_before = env.qpos()[0];
    let step = env.step(&[0.5, -0.5, 0.2, 0.1, 0.0, -0.3]).unwrap();
    let x_after = env.qpos()[0];
    assert_eq!(step.terms.forward, (x_after - x_before) / env.dt());
    assert_eq!(
        step.terms.control_cost,
        0.1 * (0.25 + 0.25 + 0.04 + 0.01 + 0.0 + 0.09)
    );
    assert_eq!(step.terms.healthy, 0.0);
}
