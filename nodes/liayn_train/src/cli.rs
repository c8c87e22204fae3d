//! The command line of a training run, shared by the `liayn-train` binary and the `liayn
//! train` subcommand:
//!
//! ```text
//! liayn-train --run-dir runs/td3_idp --ros-args --params-file params/td3_expert_idp.yaml [-p seed:=1]
//! liayn-train --resume runs/td3_idp [--total-env-steps 2000000]
//! liayn-train --print-params            # the paper's defaults as a params file
//! ```

use std::path::PathBuf;

use liayn_ros::ros_args::RosArgs;

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::run::RunOptions;

#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// The run directory (params.yaml, metrics.csv, learning_curve.png, checkpoints/).
    /// Default: runs/<env>_<mode>_seed<seed>.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Resume the run of this directory (its latest checkpoint) or of this checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with = "run_dir")]
    pub resume: Option<PathBuf>,
    /// With --resume: train on to this many env steps instead of the saved total.
    #[arg(long, requires = "resume")]
    pub total_env_steps: Option<u64>,
    /// No progress bar (it is only drawn on a terminal anyway).
    #[arg(long)]
    pub no_progress: bool,
    /// Print the configuration as a params file (the paper's defaults, or the
    /// --ros-args files and -p values applied) and exit.
    #[arg(long)]
    pub print_params: bool,
}

/// Puts candle's own rayon pool (the discriminator's matmuls) on one thread, unless
/// `RAYON_NUM_THREADS` says otherwise: the cores stay for the kernel threads, the envs and
/// the other nodes. Unset, candle also reads /proc/cpuinfo on every parallel op
/// (candle-core 0.11 `get_num_threads`): measured at ~4% of the learner node's time. Call
/// it first thing in `main`, before any thread starts.
pub fn one_candle_thread() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
}

/// Runs what `args` and the `--ros-args` block `ros` ask for.
pub fn run(args: TrainArgs, ros: &RosArgs) -> Result<()> {
    run_observed(args, ros, &mut crate::NoObserver)
}

/// [`run`], telling `observer` about each evaluation.
pub fn run_observed(
    args: TrainArgs,
    ros: &RosArgs,
    observer: &mut dyn crate::Observer,
) -> Result<()> {
    if let Some(dir) = &args.resume {
        // The one resume rule (TrainConfig::resumed): parameters given must agree with the
        // saved configuration, but for a new budget and the threads; --total-env-steps last.
        let (saved, _) = crate::checkpoint::saved_config(dir)?;
        let cfg = TrainConfig::resumed(saved, ros)?;
        let total = args.total_env_steps.unwrap_or(cfg.total_env_steps);
        let adjust = move |c: &mut TrainConfig| {
            c.total_env_steps = total;
            c.wall_clock_hours = cfg.wall_clock_hours;
            c.threads = cfg.threads;
        };
        crate::resume_with(dir, adjust, !args.no_progress, true, observer)?;
        return Ok(());
    }
    if args.print_params {
        print!("{}", TrainConfig::from_ros_args_unchecked(ros)?.to_yaml());
        return Ok(());
    }
    let cfg = TrainConfig::from_ros_args(ros)?;
    let run_dir = args.run_dir.unwrap_or_else(|| {
        let mode = match cfg.mode {
            crate::config::Mode::Imitation => "sam",
            crate::config::Mode::TaskReward => "td3",
            crate::config::Mode::BehaviourCloning => "bc",
            crate::config::Mode::Gail => "gail",
        };
        PathBuf::from("runs").join(format!("{}_{mode}_seed{}", cfg.env, cfg.seed))
    });
    if cfg.mode == crate::config::Mode::BehaviourCloning {
        // Its lines are a validation each (a few dozen): printed with or without --no-progress.
        crate::bc::run(&cfg, &run_dir, true)?;
        return Ok(());
    }
    if cfg.mode == crate::config::Mode::Gail {
        crate::gail::run(&cfg, &run_dir, true)?;
        return Ok(());
    }
    if run_dir.join("checkpoints").join("latest").exists() {
        return Err(TrainError::Config {
            key: "--run-dir",
            problem: format!(
                "{} already holds a run; use --resume {0} to go on, or another --run-dir",
                run_dir.display()
            ),
        });
    }
    crate::Trainer::from_config(cfg)?.run_observed(
        &RunOptions {
            run_dir,
            progress: !args.no_progress,
            log: true,
        },
        observer,
    )?;
    Ok(())
}
