//! `liayn-train`: one training run (see [`liayn_train::cli`]).

use std::process::ExitCode;

use clap::Parser;

liayn_ros::executable_allocator!();

#[derive(Parser)]
#[command(
    name = "liayn-train",
    version,
    about = "Train SAM (imitation) or TD3 (task reward) on one of the six MuJoCo tasks",
    after_help = "Parameters: --ros-args --params-file FILE (node liayn_train) and -p key:=value."
)]
struct Cli {
    #[command(flatten)]
    args: liayn_train::cli::TrainArgs,
}

fn main() -> ExitCode {
    liayn_train::cli::one_candle_thread();
    liayn_ros::entry::main("liayn-train", |own, ros| {
        liayn_train::cli::run(liayn_ros::entry::parse::<Cli>("liayn-train", own).args, &ros)
    })
}
