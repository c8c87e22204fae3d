//! `liayn-policy`: the policy node as its own executable (for ROS 2 launch files).

use std::process::ExitCode;

use liayn_ros::launch::NodeSetup;
use liayn_ros::ros_args::split_ros_args;

fn main() -> ExitCode {
    liayn_train::cli::one_candle_thread();
    let (own, ros) = match split_ros_args(std::env::args().skip(1)) {
        Ok(split) => split,
        Err(e) => {
            eprintln!("liayn-policy: {e}");
            return ExitCode::from(2);
        }
    };
    if !own.is_empty() {
        eprintln!("liayn-policy: unexpected arguments {own:?}; parameters go after --ros-args (-p name:=value)");
        return ExitCode::from(2);
    }
    liayn_ros::logging::init(&ros);
    let run = || -> anyhow::Result<()> {
        let setup = NodeSetup::new(
            liayn_nodes::policy_node::NODE_NAME,
            liayn_nodes::policy_node::declarations(),
            ros,
            &[],
        )?;
        println!("{}", liayn_nodes::policy_node::run(setup)?.line());
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("liayn-policy: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
