//! `liayn sim`: the simulator node ([`liayn_nodes::sim_node`]).
//!
//! The flags are shorthands for the node's parameters; giving one and also `-p` for the
//! same parameter is an error.

use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::RosArgs;
use liayn_nodes::sim_node;

#[derive(clap::Args)]
pub struct Args {
    /// Environment (parameter `env`; see `liayn envs`): a built-in env's name or a task file.
    #[arg(long, conflicts_with = "task")]
    env: Option<String>,
    /// A task file (docs/task_files.md): the same as `--env FILE`.
    #[arg(long)]
    task: Option<String>,
    /// `none`: lock-step with an agent on `action`; `random`: uniform random actions
    /// (parameter `policy`).
    #[arg(long)]
    policy: Option<String>,
    /// Stop after this many env steps, 0 for no limit (parameter `max_steps`).
    #[arg(long, allow_negative_numbers = true, value_parser = count)]
    steps: Option<u64>,
    /// Stop after this many finished episodes, 0 for no limit (parameter `max_episodes`).
    #[arg(long, allow_negative_numbers = true, value_parser = count)]
    episodes: Option<u64>,
    /// Seed of the reset noise and of the random policy (parameter `seed`).
    #[arg(long, allow_negative_numbers = true, value_parser = count)]
    seed: Option<u64>,
    /// Real-time factor, 0 for as fast as possible (parameter `rate`).
    // A negative value reaches the parameter check, which says what is allowed.
    #[arg(long, allow_negative_numbers = true)]
    rate: Option<f64>,
}

/// A count flag's value: a whole number >= 0. A negative one is named as such (clap alone
/// took `-5` for an unknown flag: `unexpected argument '-5'`).
fn count(value: &str) -> Result<u64, String> {
    match value.parse::<i128>() {
        Ok(v) if v < 0 => Err(format!("{value} is negative; give a whole number >= 0 (0: no limit)")),
        Ok(v) => u64::try_from(v).map_err(|_| format!("{value} is too large")),
        Err(_) => Err(format!("{value} is not a whole number")),
    }
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let mut flags = Vec::new();
    if let Some(env) = args.env {
        flags.push(("env", "--env", ParamValue::String(env)));
    }
    if let Some(task) = args.task {
        flags.push(("env", "--task", ParamValue::String(task)));
    }
    if let Some(policy) = args.policy {
        flags.push(("policy", "--policy", ParamValue::String(policy)));
    }
    if let Some(steps) = args.steps {
        flags.push((
            "max_steps",
            "--steps",
            ParamValue::Integer(as_i64(steps, "--steps")?),
        ));
    }
    if let Some(episodes) = args.episodes {
        flags.push((
            "max_episodes",
            "--episodes",
            ParamValue::Integer(as_i64(episodes, "--episodes")?),
        ));
    }
    if let Some(seed) = args.seed {
        flags.push((
            "seed",
            "--seed",
            ParamValue::Integer(as_i64(seed, "--seed")?),
        ));
    }
    if let Some(rate) = args.rate {
        flags.push(("rate", "--rate", ParamValue::Double(rate)));
    }
    let setup = NodeSetup::new(sim_node::NODE_NAME, sim_node::declarations(), ros, &flags)?;
    let summary = sim_node::run(setup)?;
    println!("{}", summary.line());
    Ok(())
}

fn as_i64(v: u64, flag: &str) -> anyhow::Result<i64> {
    i64::try_from(v).map_err(|_| anyhow::anyhow!("{flag} {v} is too large"))
}
