//! `liayn learner`: SAM's learners as a node fed by policy nodes
//! ([`liayn_nodes::learner_node`]). The configuration is the trainer's params file.

use std::path::PathBuf;

use liayn_nodes::feed::TrainerNodeOptions;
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
    let (cfg, run_dir, setup) = node_of(learner_node::NODE_NAME, args.run_dir, args.resume, ros)?;
    let opts = LearnerOptions {
        run_dir,
        resume: args.resume,
        remote_discriminator: args.remote_discriminator,
        remote_actor: args.remote_actor,
    };
    println!("{}", learner_node::run(setup, cfg, &opts)?.line());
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

/// The configuration (the `liayn_train:` block of the params files), the run directory
/// (`--run-dir`, default `runs/<env>_<node>_seed<seed>`) and the node's setup (names,
/// remaps and logging from the ROS arguments) of a trainer-side node.
///
/// Resuming, the configuration is the one the run's latest checkpoint saved, so `--resume
/// --run-dir DIR` alone goes on; parameters given beside it must agree with it, but for a
/// new budget and the threads (the one resume rule, [`TrainConfig::resumed`]), so that a
/// launcher may pass the run's params file again.
fn node_of(
    node: &'static str,
    run_dir: Option<PathBuf>,
    resume: bool,
    ros: RosArgs,
) -> anyhow::Result<(TrainConfig, PathBuf, NodeSetup)> {
    let cfg = match (&run_dir, resume) {
        (Some(dir), true) => TrainConfig::resumed(crate::graph::saved_config(dir)?, &ros)?,
        (None, true) => anyhow::bail!("--resume goes on from a run: give its --run-dir"),
        (_, false) => TrainConfig::from_ros_args(&ros)?,
    };
    let run_dir = run_dir.unwrap_or_else(|| PathBuf::from("runs").join(format!("{}_{node}_seed{}", cfg.env, cfg.seed)));
    let node_ros = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros
    };
    // The node shows the run's configuration as its parameters; the learner's `eval.every`
    // and `paused` are live.
    let declarations = if node == learner_node::NODE_NAME {
        liayn_train::config::node_declarations(false)
    } else {
        liayn_train::config::shown_declarations()
    };
    let setup = NodeSetup::new(node, declarations, node_ros, &cfg.node_values())?;
    Ok((cfg, run_dir, setup))
}

pub fn run_discriminator(args: TrainerNodeArgs, ros: RosArgs) -> anyhow::Result<()> {
    use liayn_nodes::discriminator_node as d;
    let (cfg, run_dir, setup) = node_of(d::NODE_NAME, args.run_dir, args.resume, ros)?;
    let opts = TrainerNodeOptions { run_dir, resume: args.resume };
    println!("{}", liayn_nodes::trainer_node::run::<d::DiscriminatorRole>(setup, cfg, &opts)?.line());
    Ok(())
}

/// `liayn policy-trainer`: the policy trainer node ([`liayn_nodes::policy_trainer_node`]);
/// the learner is its critic trainer with `--remote-actor`. Same params file.
pub fn run_policy_trainer(args: TrainerNodeArgs, ros: RosArgs) -> anyhow::Result<()> {
    use liayn_nodes::policy_trainer_node as p;
    let (cfg, run_dir, setup) = node_of(p::NODE_NAME, args.run_dir, args.resume, ros)?;
    let opts = TrainerNodeOptions { run_dir, resume: args.resume };
    println!("{}", liayn_nodes::trainer_node::run::<p::PolicyTrainerRole>(setup, cfg, &opts)?.line());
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
    use liayn_nodes::evaluator_node as e;
    let (cfg, run_dir, setup) = node_of(e::NODE_NAME, args.run_dir, false, ros)?;
    println!("{}", e::run(setup, cfg, &run_dir)?.line());
    Ok(())
}
