//! The closed-loop rate of the simulator node on Hopper, lock-step with the random agent
//! in another process over DDS (loopback), against the rate of the same env stepped
//! in-process, measured in the same run.
//!
//! ```text
//! cargo bench -p liayn --bench closed_loop            # 20000 closed-loop steps, 3 runs
//! cargo bench -p liayn --bench closed_loop -- 5000 1  # steps, runs
//! ```
//!
//! Each DDS figure is the simulator's own count (`summary: ... steps_per_s=`), timed from
//! its first published step, so discovery is not in it. Also shown: the simulator with
//! its in-node random policy (same publishing, no round trip).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use liayn_env::Env;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const ENV: &str = "Hopper";

/// Env steps per second of `Env::step` with uniform random actions and resets.
fn in_process(steps: u64) -> f64 {
    let mut env = Env::new(ENV, 0).expect("env");
    let mut rng = StdRng::seed_from_u64(0);
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let mut action = vec![0.0; low.len()];
    env.reset();
    let start = Instant::now();
    for _ in 0..steps {
        for (a, (lo, hi)) in action.iter_mut().zip(low.iter().zip(&high)) {
            *a = rng.random_range(*lo..=*hi);
        }
        let step = env.step(&action).expect("step");
        if step.terminated || step.truncated {
            env.reset();
        }
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn liayn(args: &[&str], domain: u16) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_liayn"));
    cmd.args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env_remove("RUST_LOG")
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .stdin(Stdio::null());
    cmd
}

/// Runs `liayn sim ARGS` (plus a random agent if `with_agent`) and returns the steps/s
/// the simulator reports.
fn sim_rate(steps: u64, with_agent: bool, run: u16) -> f64 {
    let domain = 1 + ((std::process::id() * 11 + run as u32) % 101) as u16;
    let ns = format!("__ns:=/bench{}_{run}", std::process::id());
    let steps_arg = steps.to_string();
    let mut sim_args = vec!["sim", "--env", ENV, "--steps", &steps_arg];
    if !with_agent {
        sim_args.extend(["--policy", "random"]);
    }
    sim_args.extend(["--ros-args", "-r", &ns, "-p", "progress_period:=0.0"]);
    let sim = liayn(&sim_args, domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start liayn sim");
    let _agent = with_agent.then(|| {
        Killed(
            liayn(
                &["random-agent", "--env", ENV, "--ros-args", "-r", &ns],
                domain,
            )
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start liayn random-agent"),
        )
    });
    let deadline = Instant::now() + Duration::from_secs(600);
    let mut sim = Killed(sim);
    loop {
        if sim.0.try_wait().expect("wait").is_some() {
            break;
        }
        assert!(Instant::now() < deadline, "the simulator did not finish");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut out = String::new();
    std::io::Read::read_to_string(sim.0.stdout.as_mut().expect("stdout"), &mut out).unwrap();
    let rate = out
        .split_whitespace()
        .find_map(|kv| kv.strip_prefix("steps_per_s="))
        .unwrap_or_else(|| panic!("no summary from liayn sim: {out}"));
    rate.parse().expect("steps_per_s")
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[xs.len() / 2]
}

fn main() {
    // cargo bench passes `--bench`; the rest are ours.
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let steps = args.first().copied().unwrap_or(20_000);
    let runs = args.get(1).copied().unwrap_or(3).max(1) as u16;

    let mut env_rates = Vec::new();
    let mut loop_rates = Vec::new();
    let mut free_rates = Vec::new();
    for run in 0..runs {
        env_rates.push(in_process(steps * 5));
        loop_rates.push(sim_rate(steps, true, 2 * run));
        free_rates.push(sim_rate(steps, false, 2 * run + 1));
        println!(
            "run {run}: in-process {:.0} steps/s, closed loop over DDS {:.0} steps/s, \
             sim with in-node random policy {:.0} steps/s",
            env_rates[run as usize], loop_rates[run as usize], free_rates[run as usize]
        );
    }
    let (env_rate, loop_rate, free_rate) =
        (median(env_rates), median(loop_rates), median(free_rates));
    println!("{ENV}, {steps} steps per DDS run, median of {runs}:");
    println!("  in-process Env::step        {env_rate:>9.0} steps/s");
    println!(
        "  closed loop (sim <-> agent) {loop_rate:>9.0} steps/s  ({:.1} us per step, {:.3} of in-process)",
        1e6 / loop_rate,
        loop_rate / env_rate
    );
    println!(
        "  sim, in-node random policy  {free_rate:>9.0} steps/s  ({:.3} of in-process)",
        free_rate / env_rate
    );
}
