//! `liayn random-agent`: answers each simulator step with a uniform random action
//! ([`liayn_nodes::random_agent`]).

use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_nodes::random_agent;
use liayn_ros::ros_args::RosArgs;

#[derive(clap::Args)]
pub struct Args {
    /// The simulator's environment, for the action bounds (parameter `env`).
    #[arg(long)]
    env: Option<String>,
    /// Seed of the action generator (parameter `seed`).
    #[arg(long)]
    seed: Option<u64>,
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let mut flags = Vec::new();
    if let Some(env) = args.env {
        flags.push(("env", "--env", ParamValue::String(env)));
    }
    if let Some(seed) = args.seed {
        let seed =
            i64::try_from(seed).map_err(|_| anyhow::anyhow!("--seed {seed} is too large"))?;
        flags.push(("seed", "--seed", ParamValue::Integer(seed)));
    }
    let setup = NodeSetup::new(
        random_agent::NODE_NAME,
        random_agent::declarations(),
        ros,
        &flags,
    )?;
    let sent = random_agent::run(setup)?;
    println!("summary: actions={sent}");
    Ok(())
}
