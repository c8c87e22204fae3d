//! `liayn policy`: the policy node of one rollout worker ([`liayn_nodes::policy_node`]).

use liayn_nodes::policy_node;
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::RosArgs;

/// The flags every rollout worker takes (`liayn policy`, `liayn robot`).
#[derive(clap::Args)]
pub struct WorkerFlags {
    /// The task (parameter `env`): a built-in env or a task file.
    #[arg(long)]
    env: Option<String>,
    /// The run's base seed (parameter `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many env steps, 0 for no limit (parameter `max_steps`).
    #[arg(long)]
    max_steps: Option<u64>,
}

/// A flag's integer as a parameter value, refused with the flag's name when too large.
pub fn integer(v: u64, flag: &str) -> anyhow::Result<ParamValue> {
    Ok(ParamValue::Integer(
        i64::try_from(v).map_err(|_| anyhow::anyhow!("{flag} {v} is too large"))?,
    ))
}

impl WorkerFlags {
    /// The parameters the flags set, as `NodeSetup::new` takes them.
    pub fn into_flags(self) -> anyhow::Result<Vec<(&'static str, &'static str, ParamValue)>> {
        let mut flags = Vec::new();
        if let Some(env) = self.env {
            flags.push(("env", "--env", ParamValue::String(env)));
        }
        if let Some(seed) = self.seed {
            flags.push(("seed", "--seed", integer(seed, "--seed")?));
        }
        if let Some(steps) = self.max_steps {
            flags.push(("max_steps", "--max-steps", integer(steps, "--max-steps")?));
        }
        Ok(flags)
    }
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    worker: WorkerFlags,
    /// This worker's rank (parameter `rank`).
    #[arg(long)]
    rank: Option<u32>,
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let mut flags = args.worker.into_flags()?;
    if let Some(rank) = args.rank {
        flags.push(("rank", "--rank", integer(rank.into(), "--rank")?));
    }
    let setup = NodeSetup::new(policy_node::NODE_NAME, policy_node::declarations(), ros, &flags)?;
    println!("{}", policy_node::run(setup)?.line());
    Ok(())
}
