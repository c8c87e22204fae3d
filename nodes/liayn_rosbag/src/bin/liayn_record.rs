//! `liayn-record`: the recorder node on its own (also `liayn record`).

use std::process::ExitCode;

use clap::Parser;
use liayn_ros::ros_args::split_ros_args;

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

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (own, ros) = match split_ros_args(argv) {
        Ok(split) => split,
        Err(e) => {
            eprintln!("liayn-record: {e}");
            return ExitCode::from(2);
        }
    };
    let cli = Cli::parse_from(std::iter::once("liayn-record".to_owned()).chain(own));
    liayn_ros::logging::init(&ros);
    match liayn_rosbag::record::run(cli.args, ros) {
        Ok(summary) => {
            print!("{}", summary.report());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("liayn-record: error: {e}");
            ExitCode::FAILURE
        }
    }
}
