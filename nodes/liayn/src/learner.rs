//! `liayn learner`: SAM's learners as a node fed by policy nodes
//! ([`liayn_nodes::learner_node`]). The configuration is the trainer's params file.

use std::path::PathBuf;

use liayn_nodes::learner_node::{self, LearnerOptions};
use liayn_ros::launch::NodeSetup;
use liayn_ros::ros_args::RosArgs;
use liayn_train::TrainConfig;

#[derive(clap::Args)]
pub struct Args {
    /// Where eval.csv, learning_curve.png and checkpoints/ go (default
    /// runs/<env>_learner_seed<seed>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Go on from the run directory's latest checkpoint: weights, optimisers, replays,
    /// normaliser, RNG and the actor's version numbers (policy nodes may keep running).
    #[arg(long)]
    resume: bool,
    /// Take D from a discriminator trainer node (`liayn discriminator`, same params file)
    /// instead of training it here.
    #[arg(long)]
    remote_discriminator: bool,
    /// Be the critic trainer: take the actor and its target from a policy trainer node
    /// (`liayn policy-trainer`, same params file) and publish the critic.
    #[arg(long)]
    remote_actor: bool,
}

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    // The `liayn_train:` block of the params files (and -p) configure the learning; the
    // node itself takes only names, remaps and logging from the ROS arguments.
    let cfg = TrainConfig::from_ros_args(&ros)?;
    let node_ros = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros
    };
    let run_dir = args
        .run_dir
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}_learner_seed{}", cfg.env, cfg.seed)));
    let setup = NodeSetup::new(
        learner_node::NODE_NAME,
        liayn_ros::params::common_decls(),
        node_ros,
        &[],
    )?;
    let summary = learner_node::run(
        setup,
        cfg, &LearnerOptions {
            run_dir,
            resume: args.resume,
            remote_discriminator: args.remote_discriminator,
            remote_actor: args.remote_actor,
        },
    )?;
    println!("{}", summary.line());
    Ok(())
}

/// `liayn discriminator`: the discriminator trainer node ([`liayn_nodes::discriminator_node`]);
/// the learner takes its weights with `--remote-discriminator`. Same params file.
#[derive(clap::Args)]
pub struct TrainerNodeArgs {
    /// Where checkpoints/ go (default runs/<env>_<node>_seed<seed>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Go on from the run directory's latest checkpoint.
    #[arg(long)]
    resume: bool,
}

pub fn run_discriminator(args: TrainerNodeArgs, ros: RosArgs) -> anyhow::Result<()> {
    let cfg = TrainConfig::from_ros_args(&ros)?;
    let run_dir = args
        .run_dir
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}_discriminator_seed{}", cfg.env, cfg.seed)));
    let node_ros = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros
    };
    let setup = NodeSetup::new(
        liayn_nodes::discriminator_node::NODE_NAME,
        liayn_ros::params::common_decls(),
        node_ros,
        &[],
    )?;
    let opts = liayn_nodes::discriminator_node::DiscriminatorOptions {
        run_dir,
        resume: args.resume,
    };
    let summary = liayn_nodes::discriminator_node::run(setup, cfg, &opts)?;
    println!("{}", summary.line());
    Ok(())
}

/// `liayn policy-trainer`: the policy trainer node ([`liayn_nodes::policy_trainer_node`]);
/// the learner is its critic trainer with `--remote-actor`. Same params file.
pub fn run_policy_trainer(args: TrainerNodeArgs, ros: RosArgs) -> anyhow::Result<()> {
    let cfg = TrainConfig::from_ros_args(&ros)?;
    let run_dir = args
        .run_dir
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}_policy_trainer_seed{}", cfg.env, cfg.seed)));
    let node_ros = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros
    };
    let setup = NodeSetup::new(
        liayn_nodes::policy_trainer_node::NODE_NAME,
        liayn_ros::params::common_decls(),
        node_ros,
        &[],
    )?;
    let opts = liayn_nodes::policy_trainer_node::PolicyTrainerOptions {
        run_dir,
        resume: args.resume,
    };
    let summary = liayn_nodes::policy_trainer_node::run(setup, cfg, &opts)?;
    println!("{}", summary.line());
    Ok(())
}

#[derive(clap::Args)]
pub struct EvaluatorArgs {
    /// Where eval.csv and learning_curve.png go (default runs/<env>_evaluator_seed<seed>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
}

/// `liayn evaluator`: the evaluator node ([`liayn_nodes::evaluator_node`]). Same params file.
pub fn run_evaluator(args: EvaluatorArgs, ros: RosArgs) -> anyhow::Result<()> {
    let cfg = TrainConfig::from_ros_args(&ros)?;
    let run_dir = args
        .run_dir
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}_evaluator_seed{}", cfg.env, cfg.seed)));
    let node_ros = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros
    };
    let setup = NodeSetup::new(liayn_nodes::evaluator_node::NODE_NAME, liayn_ros::params::common_decls(), node_ros, &[])?;
    let summary = liayn_nodes::evaluator_node::run(setup, cfg, &run_dir)?;
    println!("{}", summary.line());
    Ok(())
}
