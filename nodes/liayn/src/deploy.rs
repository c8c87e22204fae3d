//! `liayn deploy`: a policy as a controller node at the task's control rate
//! ([`liayn_nodes::deploy_node`]).

use liayn_nodes::deploy_node;
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::RosArgs;

#[derive(clap::Args)]
pub struct Args {
    /// The task (parameter `env`): a built-in env or a task file.
    #[arg(long)]
    env: Option<String>,
    /// The policy (parameter `policy`): an exported policy or a checkpoint.
    #[arg(long)]
    policy: Option<String>,
    /// Stop after this many ticks, 0 for no limit (parameter `max_commands`).
    #[arg(long)]
    commands: Option<u64>,
    /// Run a policy trained on another task of the same sizes, with a warning (parameter
    /// `force`).
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let mut flags = Vec::new();
    if let Some(env) = args.env {
        flags.push(("env", "--env", ParamValue::String(env)));
    }
    if let Some(policy) = args.policy {
        flags.push(("policy", "--policy", ParamValue::String(policy)));
    }
    if let Some(n) = args.commands {
        let n = i64::try_from(n).map_err(|_| anyhow::anyhow!("--commands {n} is too large"))?;
        flags.push(("max_commands", "--commands", ParamValue::Integer(n)));
    }
    if args.force {
        flags.push(("force", "--force", ParamValue::Bool(true)));
    }
    let setup = NodeSetup::new(deploy_node::NODE_NAME, deploy_node::declarations(), ros, &flags)?;
    let summary = deploy_node::run(setup)?;
    println!("{}", summary.line());
    Ok(())
}
