//! `liayn policy`: the policy node of one rollout worker ([`liayn_nodes::policy_node`]).

use liayn_nodes::policy_node;
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::RosArgs;

#[derive(clap::Args)]
pub struct Args {
    /// The simulator's environment (parameter `env`).
    #[arg(long)]
    env: Option<String>,
    /// This worker's rank (parameter `rank`).
    #[arg(long)]
    rank: Option<u32>,
    /// The run's base seed (parameter `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many env steps (parameter `max_steps`).
    #[arg(long)]
    max_steps: Option<u64>,
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let int = |v: u64, flag: &str| -> anyhow::Result<ParamValue> {
        Ok(ParamValue::Integer(
            i64::try_from(v).map_err(|_| anyhow::anyhow!("{flag} {v} is too large"))?,
        ))
    };
    let mut flags = Vec::new();
    if let Some(env) = args.env {
        flags.push(("env", "--env", ParamValue::String(env)));
    }
    if let Some(rank) = args.rank {
        flags.push(("rank", "--rank", int(rank.into(), "--rank")?));
    }
    if let Some(seed) = args.seed {
        flags.push(("seed", "--seed", int(seed, "--seed")?));
    }
    if let Some(steps) = args.max_steps {
        flags.push(("max_steps", "--max-steps", int(steps, "--max-steps")?));
    }
    let setup = NodeSetup::new(policy_node::NODE_NAME, policy_node::declarations(), ros, &flags)?;
    println!("{}", policy_node::run(setup)?.line());
    Ok(())
}
