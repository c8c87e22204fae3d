//! `liayn expert --env ENV`: trains an expert with the task reward (TD3 on the learning
//! core) from the environment's params file, `params/td3_expert_<env>.yaml`; and
//! `liayn export-policy`: a checkpoint's clean actor as a policy file ([`liayn_train::policy`]).
//!
//! The run keeps its best evaluated policy in `<run dir>/best_policy/`; copy or export it
//! to `experts/<Env>/` to ship it.

use std::path::{Path, PathBuf};

use anyhow::Context;
use liayn_ros::ros_args::RosArgs;
use liayn_train::cli::TrainArgs;
use liayn_train::policy::Policy;

#[derive(clap::Args)]
pub struct Args {
    /// Environment (see `liayn envs`).
    #[arg(long)]
    env: String,
    /// Folder of the params files.
    #[arg(long, default_value = "params")]
    params_dir: PathBuf,
    /// The run directory (default runs/td3_expert_<env>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Go on with the run in the run directory (from its latest checkpoint).
    #[arg(long)]
    resume: bool,
    /// With --resume: train on to this many env steps.
    #[arg(long, requires = "resume")]
    total_env_steps: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
}

/// The short name of an environment in file names: `idp`, `hopper`, `walker2d`, ...
pub fn short_name(env: &str) -> String {
    match env {
        "InvertedDoublePendulum" => "idp".to_owned(),
        other => other.to_lowercase(),
    }
}

pub fn run(args: Args, mut ros: RosArgs) -> anyhow::Result<()> {
    let env = liayn_env::spec(&args.env)?.name;
    let short = short_name(env);
    let run_dir = args
        .run_dir
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("td3_expert_{short}")));
    let train = if args.resume {
        TrainArgs {
            run_dir: None,
            resume: Some(run_dir),
            total_env_steps: args.total_env_steps,
            no_progress: args.no_progress,
            print_params: false,
        }
    } else {
        let params = args.params_dir.join(format!("td3_expert_{short}.yaml"));
        anyhow::ensure!(
            params.is_file(),
            "no expert params file for {env}: {} does not exist (run from the repository's \
             root, or give --params-dir)",
            params.display()
        );
        // The file first, so that the command line's own --params-file and -p win.
        ros.params_files.insert(0, params);
        TrainArgs {
            run_dir: Some(run_dir),
            resume: None,
            total_env_steps: None,
            no_progress: args.no_progress,
            print_params: false,
        }
    };
    // The trainer as a node (as `liayn train`): /eval and the diagnostics on the graph, and
    // Ctrl-C stops it with a checkpoint.
    crate::train::run(train, ros)
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// A checkpoint, a run directory (its latest checkpoint) or a policy file / folder.
    source: PathBuf,
    /// The folder to write policy.safetensors (or policy.onnx) into.
    #[arg(short, long)]
    output: PathBuf,
    /// `safetensors` (liayn's policy file) or `onnx` (the forward pass as an ONNX model:
    /// observation in, action out; docs/deploy.md).
    #[arg(long, default_value = "safetensors", value_parser = ["safetensors", "onnx"])]
    format: String,
    /// The ONNX model's element type: float64 (exact) or float32.
    #[arg(long, default_value = "float64")]
    onnx_dtype: liayn_train::onnx::OnnxDtype,
}

pub fn export(args: ExportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        !args.output.exists() || args.output.is_dir(),
        "{}: exists and is not a folder; -o names the folder that policy.{} goes into",
        args.output.display(),
        if args.format == "onnx" { "onnx" } else { "safetensors" }
    );
    let policy = load_policy(&args.source)?;
    let file = match args.format.as_str() {
        "onnx" => policy.export_onnx(&args.output, args.onnx_dtype)?,
        _ => policy.export(&args.output)?,
    };
    println!(
        "exported the {} policy of {} ({} env steps{}) to {}",
        policy.env,
        args.source.display(),
        policy.provenance.env_steps,
        match policy.provenance.eval_return {
            Some((m, s)) => format!(", eval return {m:.2} +- {s:.2}"),
            None => String::new(),
        },
        file.display()
    );
    Ok(())
}

/// [`Policy::load`] with the path in the error.
pub fn load_policy(path: &Path) -> anyhow::Result<Policy> {
    Policy::load(path).with_context(|| format!("cannot load a policy from {}", path.display()))
}
