//! `liayn robot`: SAM's rollout worker on a robot's own topics, in real time
//! ([`liayn_nodes::robot_node`]); the learner is `liayn learner`.

use liayn_nodes::robot_node;
use liayn_ros::launch::NodeSetup;
use liayn_ros::ros_args::RosArgs;

use crate::policy::WorkerFlags;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    worker: WorkerFlags,
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let flags = args.worker.into_flags()?;
    let setup = NodeSetup::new(robot_node::NODE_NAME, robot_node::declarations(), ros, &flags)?;
    println!("{}", robot_node::run(setup)?.line());
    Ok(())
}
