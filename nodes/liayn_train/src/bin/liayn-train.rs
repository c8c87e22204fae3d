//! `liayn-train`: one training run (see [`liayn_train::cli`]).

use std::process::ExitCode;

use clap::Parser;
use liayn_ros::ros_args::split_ros_args;

// Measured ~25% faster training steps with candle than the system allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let (own, ros) = match split_ros_args(argv) {
        Ok(split) => split,
        Err(e) => {
            eprintln!("liayn-train: {e}");
            return ExitCode::from(2);
        }
    };
    let cli = Cli::parse_from(std::iter::once("liayn-train".to_owned()).chain(own));
    match liayn_train::cli::run(cli.args, &ros) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("liayn-train: error: {e}");
            ExitCode::FAILURE
        }
    }
}
