//! One episode of each environment under uniform random actions: length, return, how it
//! ended, and where the reward came from.
//!
//! `cargo run --release -p liayn_env --example random_rollout [-- SEED]`
//!
//! A quick smoke test of a build, and a feel for the scale of each task's reward terms
//! (random play is the floor any learner must beat).

use liayn_env::{all_specs, Env, RewardTerms};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() -> anyhow::Result<()> {
    let seed: u64 = match std::env::args().nth(1) {
        Some(s) => s.parse()?,
        None => 0,
    };
    println!(
        "{:<24} {:>6} {:>10} {:>11}   {:>9} {:>9} {:>9} {:>9} {:>9}",
        "env", "steps", "return", "ended by", "forward", "healthy", "control", "contact", "balance"
    );
    for spec in all_specs() {
        let mut env = Env::new(spec.name, seed)?;
        // Actions get their own generator so the env's reset noise stays seed-determined.
        let mut actions = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1));
        env.reset();
        let (mut total, mut sums) = (0.0, RewardTerms::default());
        let ended_by = loop {
            let action: Vec<f64> = env
                .action_low()
                .iter()
                .zip(env.action_high())
                .map(|(&lo, &hi)| actions.random_range(lo..hi))
                .collect();
            let step = env.step(&action)?;
            total += step.reward;
            sums.forward += step.terms.forward;
            sums.healthy += step.terms.healthy;
            sums.control_cost += step.terms.control_cost;
            sums.contact_cost += step.terms.contact_cost;
            sums.balance_cost += step.terms.balance_cost;
            if step.terminated {
                break "failure";
            }
            if step.truncated {
                break "time limit";
            }
        };
        println!(
            "{:<24} {:>6} {:>10.2} {:>11}   {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            spec.name,
            env.elapsed_steps(),
            total,
            ended_by,
            sums.forward,
            sums.healthy,
            sums.control_cost,
            sums.contact_cost,
            sums.balance_cost
        );
    }
    Ok(())
}
