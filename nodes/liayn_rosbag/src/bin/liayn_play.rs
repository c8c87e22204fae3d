//! `liayn-play`: the player node on its own (also `liayn play`).

use std::process::ExitCode;

use clap::Parser;
use liayn_ros::ros_args::split_ros_args;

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

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (own, ros) = match split_ros_args(argv) {
        Ok(split) => split,
        Err(e) => {
            eprintln!("liayn-play: {e}");
            return ExitCode::from(2);
        }
    };
    let cli = Cli::parse_from(std::iter::once("liayn-play".to_owned()).chain(own));
    liayn_ros::logging::init(&ros);
    match liayn_rosbag::play::run(cli.args, ros) {
        Ok(summary) => {
            print!("{}", summary.report());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("liayn-play: error: {e}");
            ExitCode::FAILURE
        }
    }
}
