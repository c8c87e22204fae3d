//! `liayn-record`: the recorder node on its own (also `liayn record`).

use std::process::ExitCode;

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "liayn-record",
    version,
    about = "Record ROS 2 topics into a rosbag2 MCAP bag"
)]
struct Cli {
    #[command(flatten)]
    args: liayn_rosbag::record::Args,
}

liayn_ros::executable_allocator!();

fn main() -> ExitCode {
    liayn_ros::entry::main("liayn-record", |own, ros| {
        let cli = liayn_ros::entry::parse::<Cli>("liayn-record", own);
        print!("{}", liayn_rosbag::record::run(cli.args, ros)?.report());
        Ok::<(), liayn_rosbag::Error>(())
    })
}
