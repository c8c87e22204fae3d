//! `liayn robot`: SAM's rollout worker on a robot's own topics, in real time
//! ([`liayn_nodes::robot_node`]); the learner is `liayn learner`.

use liayn_nodes::robot_node;
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::RosArgs;

#[derive(clap::Args)]
pub struct Args {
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
    if let Some(seed) = args.seed {
        flags.push(("seed", "--seed", int(seed, "--seed")?));
    }
    if let Some(steps) = args.max_steps {
        flags.push(("max_steps", "--max-steps", int(steps, "--max-steps")?));
    }
    let setup = NodeSetup::new(robot_node::NODE_NAME, robot_node::declarations(), ros, &flags)?;
    println!("{}", robot_node::run(setup)?.line());
    Ok(())
}
