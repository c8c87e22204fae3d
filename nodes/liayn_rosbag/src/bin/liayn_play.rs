//! `liayn-play`: the player node on its own (also `liayn play`).

use std::process::ExitCode;

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "liayn-play",
    version,
    about = "Play a rosbag2 MCAP bag onto ROS 2 topics"
)]
struct Cli {
    #[command(flatten)]
    args: liayn_rosbag::play::Args,
}

liayn_ros::executable_allocator!();

fn main() -> ExitCode {
    liayn_ros::entry::main("liayn-play", |own, ros| {
        let cli = liayn_ros::entry::parse::<Cli>("liayn-play", own);
        print!("{}", liayn_rosbag::play::run(cli.args, ros)?.report());
        Ok::<(), liayn_rosbag::Error>(())
    })
}
