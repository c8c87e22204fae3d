//! Env steps per second: liayn in-process against a plain Python MuJoCo loop.
//!
//! `cargo bench -p liayn_env [-- NAME ...]` measures, for each environment (or those named):
//!
//! 1. **`Env::step`, episodes**: the full task (observation, reward, termination) under
//!    uniform random actions, resetting whenever an episode ends, as training does;
//! 2. **`Env::step`, 1000**: the same, but resetting only every 1000 steps (stepping on
//!    through failures, which `Env` allows), so that it visits the same kind of states as
//!    the raw loops below; the difference to them is the env's own overhead;
//! 3. **raw Rust**: the bare loop `ctrl = a; mj_step × frame_skip` through mujoco-rs on the
//!    same compiled MJCF, reset every 1000 steps;
//! 4. **raw Python**: the same bare loop through the official `mujoco` bindings, by running
//!    `tests/python/bench_mujoco_python.py` (which gets the MJCF from `liayn-env-probe
//!    --dump-xml`, so it steps the very same model).
//!
//! and prints them with the like-for-like ratios `Env::step (1000) / Python` and
//! `raw Rust / Python`. Random policies fail within tens of steps in most tasks, and a
//! fallen robot in contact with the floor costs MuJoCo more (or, for the pendulum, a cart
//! against its rail), so figures 1 and 2 differ by the states visited, not by code.
//! Each figure is the best of [`ROUNDS`] timed rounds that together last
//! `LIAYN_BENCH_SECONDS` seconds (default 2), after a short warm-up: on a shared machine the
//! best round is the one least disturbed by other processes (as `timeit` takes the minimum).
//! The Python interpreter is `.venv/bin/python` of the workspace, or `LIAYN_PYTHON`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use liayn_env::{all_specs, Env, EnvSpec, TaskHandle};
use mujoco_rs::prelude::{MjData, MjModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Steps per timing chunk; the clock is read between chunks.
const CHUNK: usize = 256;
/// Length of the cycled table of random actions.
const ACTION_TABLE: usize = 4096;
/// Env steps between resets in the raw loops (the time limit).
const EPISODE: usize = 1000;
/// Timed rounds per figure; the figure is the best round's rate.
const ROUNDS: usize = 5;

fn action_table(low: &[f64], high: &[f64]) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    (0..ACTION_TABLE)
        .map(|_| {
            low.iter()
                .zip(high)
                .map(|(&l, &h)| l + (h - l) * rng.random::<f64>())
                .collect()
        })
        .collect()
}

/// Runs `step(k)` for k = 0, 1, ... in [`ROUNDS`] rounds sharing `budget`, reading the clock
/// between chunks; returns the best round's steps/s.
fn rate(budget: Duration, mut step: impl FnMut(usize)) -> f64 {
    for k in 0..200 {
        step(k); // warm-up
    }
    let round_budget = budget / ROUNDS as u32;
    let mut k = 200;
    let mut best: f64 = 0.0;
    for _ in 0..ROUNDS {
        let began = Instant::now();
        let mut steps = 0;
        loop {
            for _ in 0..CHUNK {
                step(k);
                k += 1;
            }
            steps += CHUNK;
            let elapsed = began.elapsed();
            if elapsed >= round_budget {
                best = best.max(steps as f64 / elapsed.as_secs_f64());
                break;
            }
        }
    }
    best
}

/// `Env::step` rate; resets when an episode ends (`by_episode`) or every [`EPISODE`] steps.
fn env_rate(spec: &EnvSpec, budget: Duration, by_episode: bool) -> anyhow::Result<f64> {
    let mut env = Env::new(spec.name, 0)?;
    let actions = action_table(env.action_low(), env.action_high());
    env.reset();
    let mut failure = None;
    let rate = rate(budget, |k| match env.step(&actions[k % ACTION_TABLE]) {
        Ok(step) => {
            let over = if by_episode {
                step.terminated || step.truncated
            } else {
                step.truncated
            };
            if over {
                std::hint::black_box(env.reset());
            }
            std::hint::black_box(step.obs);
        }
        Err(e) => failure = Some(e),
    });
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(rate),
    }
}

fn raw_rust_rate(spec: &EnvSpec, budget: Duration) -> anyhow::Result<f64> {
    let model = MjModel::from_xml_string(TaskHandle::open(spec.name)?.model_xml())?;
    let (low, high): (Vec<f64>, Vec<f64>) = model
        .actuator_ctrlrange()
        .iter()
        .map(|[l, h]| (*l, *h))
        .unzip();
    let actions = action_table(&low, &high);
    let mut data = MjData::new(&model);
    Ok(rate(budget, |k| {
        data.ctrl_mut().copy_from_slice(&actions[k % ACTION_TABLE]);
        for _ in 0..spec.frame_skip {
            data.step();
        }
        if (k + 1) % EPISODE == 0 {
            data.reset();
        }
    }))
}

fn python_rate(
    python: &Path,
    script: &Path,
    spec: &EnvSpec,
    budget: Duration,
) -> anyhow::Result<f64> {
    let output = Command::new(python)
        .arg(script)
        .args([
            "--probe",
            env!("CARGO_BIN_EXE_liayn-env-probe"),
            "--env",
            spec.name,
        ])
        .args(["--frame-skip", &spec.frame_skip.to_string()])
        .args(["--seconds", &budget.as_secs_f64().to_string()])
        .args(["--rounds", &ROUNDS.to_string()])
        .args(["--episode", &EPISODE.to_string()])
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run {}: {e}", python.display()))?;
    if !output.status.success() {
        anyhow::bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let reply: serde_json::Value = serde_json::from_slice(&output.stdout)?;
    reply["steps_per_s"]
        .as_f64()
        .ok_or_else(|| anyhow::anyhow!("no steps_per_s in {reply}"))
}

fn main() -> anyhow::Result<()> {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = std::env::var_os("LIAYN_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace.join(".venv/bin/python"));
    let script = workspace.join("tests/python/bench_mujoco_python.py");
    let seconds: f64 = match std::env::var("LIAYN_BENCH_SECONDS") {
        Ok(s) => s
            .parse()
            .map_err(|e| anyhow::anyhow!("LIAYN_BENCH_SECONDS={s:?}: {e}"))?,
        Err(_) => 2.0,
    };
    let budget = Duration::from_secs_f64(seconds);
    // `cargo bench` passes `--bench`; any other argument selects environments by name.
    let wanted: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();

    println!(
        "env steps per second (1 env step = frame_skip mj_steps), best of {ROUNDS} rounds in {seconds} s"
    );
    println!(
        "{:<24} {:>5} {:>12} {:>12} {:>12} {:>12} {:>9} {:>9}",
        "", "", "Env::step", "Env::step", "raw", "raw", "Env", "raw Rust"
    );
    println!(
        "{:<24} {:>5} {:>12} {:>12} {:>12} {:>12} {:>9} {:>9}",
        "env", "skip", "(episodes)", "(1000)", "Rust", "Python", "/ Python", "/ Python"
    );
    for spec in all_specs() {
        if !wanted.is_empty() && !wanted.iter().any(|w| w == spec.name) {
            continue;
        }
        let episodes = env_rate(spec, budget, true)?;
        let ours = env_rate(spec, budget, false)?;
        let raw = raw_rust_rate(spec, budget)?;
        let py = python_rate(&python, &script, spec, budget)?;
        println!(
            "{:<24} {:>5} {:>12.0} {:>12.0} {:>12.0} {:>12.0} {:>8.2}x {:>8.2}x",
            spec.name,
            spec.frame_skip,
            episodes,
            ours,
            raw,
            py,
            ours / py,
            raw / py
        );
    }
    Ok(())
}
