//! `liayn-policy`: the policy node as its own executable (for ROS 2 launch files).

use std::process::ExitCode;

use liayn_ros::launch::NodeSetup;

liayn_ros::executable_allocator!();

fn main() -> ExitCode {
    liayn_train::cli::one_candle_thread();
    liayn_ros::entry::main("liayn-policy", |own, ros| {
        if !own.is_empty() {
            return Err(format!(
                "unexpected arguments {own:?}; parameters go after --ros-args (-p name:=value)"
            ));
        }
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
        run().map_err(|e| format!("{e:#}"))
    })
}
