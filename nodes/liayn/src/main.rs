//! `liayn`: the command line of liayn, like `ros2`: `liayn <node|tool> [args]
//! [--ros-args ...]`.
//!
//! Each node or tool is a module with its clap `Args` and a `run`; the ROS part of the
//! command line (`--ros-args ... [--]`, as rcl reads it) is split off before clap sees
//! the rest, so every node takes remaps, `-p` and `--params-file` the same way.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use liayn_ros::ros_args::RosArgs;

mod bag_convert;
mod card;
mod demos;
mod deploy;
mod envs;
mod evaluate;
mod expert;
mod graph;
mod interface;
mod learner;
mod plot;
mod policy;
mod random_agent;
mod robot;
mod sim;
mod train;

#[derive(Parser)]
#[command(
    name = "liayn",
    version,
    about = "Off-policy adversarial imitation learning as ROS 2 nodes",
    after_help = "Nodes also take ROS arguments after --ros-args, as ROS 2 nodes do:\n  \
        -r from:=to (also __node:=name, __ns:=/ns), -p name:=value, --params-file FILE,\n  \
        --log-level LEVEL. DDS runs on ROS_DOMAIN_ID, on loopback unless\n  \
        ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the environments (name, observation and action sizes, horizon).
    Envs(envs::Args),
    /// Run the MuJoCo simulator node.
    Sim(sim::Args),
    /// Run a node answering each simulator step with a uniform random action.
    RandomAgent(random_agent::Args),
    /// Train in one process: SAM imitation (Algorithm 1) or TD3 on the task reward
    /// (parameters: node liayn_train; see params/*.yaml); publishes its diagnostics.
    Train(liayn_train::cli::TrainArgs),
    /// Run the policy node of a rollout worker: acts in its simulator node with the newest
    /// actor and exploration, publishes transitions (node policy).
    Policy(policy::Args),
    /// Run the whole node suite composed in this process: the learner and W workers
    /// (sim + policy), over loopback DDS (params: the trainer's file).
    Graph(graph::Args),
    /// Run SAM's learners as a node fed by policy nodes (params: the trainer's file).
    Learner(learner::Args),
    /// Run the discriminator trainer node: D steps on its replays and the demonstrations,
    /// D weights out for `liayn learner --remote-discriminator` (params: the trainer's file).
    Discriminator(learner::TrainerNodeArgs),
    /// Run the policy trainer node: actor steps against the critic of `liayn learner
    /// --remote-actor`, actor and actor target out (params: the trainer's file).
    PolicyTrainer(learner::TrainerNodeArgs),
    /// Run the evaluator node: the clean actor of /weights/actor every eval.every learner
    /// iterations, the trainer's evaluation protocol, /eval/evaluator out (params: the
    /// trainer's file).
    Evaluator(learner::EvaluatorArgs),
    /// Run a policy as a controller: joint states in, commands out at the task's control
    /// rate, a watchdog and the loop's timing on /diagnostics.
    Deploy(deploy::Args),
    /// Run SAM's rollout worker on a robot, in real time: joint states in, exploratory
    /// commands out at the control rate, transitions to `liayn learner`, resets through the
    /// robot's service, an e-stop, the safety layer and the loop's timing on /diagnostics.
    Robot(robot::Args),
    /// Train an expert with the task reward (TD3) from params/td3_expert_<env>.yaml.
    Expert(expert::Args),
    /// Write the clean actor of a checkpoint (or a policy) as a policy file for other tools.
    ExportPolicy(expert::ExportArgs),
    /// Roll out an expert through the simulator node and record the episodes into a bag.
    Demos(demos::Args),
    /// A policy's return under model error: the evaluation protocol on the nominal model,
    /// then with one quantity perturbed at a time (mass, friction, latency, ...); a table, a
    /// CSV and a plot per quantity.
    Evaluate(evaluate::Args),
    /// Plot runs side by side (return, indicator, G, ... against env steps) into one PNG,
    /// with a markdown table of their last and best values.
    Plot(plot::Args),
    /// Record topics into a rosbag2 MCAP bag, like `ros2 bag record` (node recorder).
    Record(liayn_rosbag::record::Args),
    /// Play a rosbag2 MCAP bag onto its topics, like `ros2 bag play` (node player).
    Play(liayn_rosbag::play::Args),
    /// Serve the graph's topics to Foxglove over its WebSocket protocol, on loopback unless
    /// asked (node foxglove_bridge; no ROS install needed).
    Foxglove(liayn_rosbag::foxglove::Args),
    /// The benchmark card: `liayn card import RUN --env ENV --seed K`, `liayn card build`.
    Card {
        #[command(subcommand)]
        command: card::Command,
    },
    /// The message types liayn speaks: `liayn interface list [--hashes]`, `liayn interface
    /// show TYPE` (as `ros2 interface`).
    Interface {
        #[command(subcommand)]
        command: interface::Command,
    },
    /// Tools on bags: `liayn bag info BAG`, `liayn bag convert BAG --task FILE -o OUT ...`.
    Bag {
        #[command(subcommand)]
        command: BagCommand,
    },
}

#[derive(clap::Subcommand)]
enum BagCommand {
    #[command(flatten)]
    Tools(liayn_rosbag::bag::Command),
    /// Make a demonstration bag (liayn_msgs/EnvStep) for a task from a plain bag of
    /// sensor_msgs/JointState and controller commands (std_msgs/Float64MultiArray or
    /// trajectory_msgs/JointTrajectory): joints matched by name, resampled at the task's
    /// control period, split into episodes; prints what it matched, held, skipped and dropped.
    Convert(bag_convert::Args),
}

liayn_ros::executable_allocator!();

fn main() -> ExitCode {
    liayn_train::cli::one_candle_thread();
    // `{:#}`: the error with its causes.
    liayn_ros::entry::main("liayn", |own, ros| {
        run(liayn_ros::entry::parse::<Cli>("liayn", own).command, ros).map_err(|e| format!("{e:#}"))
    })
}

fn run(command: Command, ros: RosArgs) -> anyhow::Result<()> {
    match command {
        Command::Envs(args) => envs::run(args),
        Command::Sim(args) => sim::run(args, ros),
        Command::RandomAgent(args) => random_agent::run(args, ros),
        Command::Train(args) => train::run(args, ros),
        Command::Policy(args) => policy::run(args, ros),
        Command::Plot(args) => plot::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Card { command } => card::run(command),
        Command::Graph(args) => graph::run(args, ros),
        Command::Learner(args) => learner::run(args, ros),
        Command::Discriminator(args) => learner::run_discriminator(args, ros),
        Command::PolicyTrainer(args) => learner::run_policy_trainer(args, ros),
        Command::Evaluator(args) => learner::run_evaluator(args, ros),
        Command::Expert(args) => expert::run(args, ros),
        Command::Deploy(args) => deploy::run(args, ros),
        Command::Robot(args) => robot::run(args, ros),
        Command::ExportPolicy(args) => expert::export(args),
        Command::Demos(args) => demos::run(args, ros),
        Command::Record(args) => {
            print!("{}", liayn_rosbag::record::run(args, ros)?.report());
            Ok(())
        }
        Command::Play(args) => {
            print!("{}", liayn_rosbag::play::run(args, ros)?.report());
            Ok(())
        }
        Command::Foxglove(args) => {
            print!("{}", liayn_rosbag::foxglove::run(args, ros)?.report());
            Ok(())
        }
        Command::Interface { command } => {
            print!("{}", interface::run(command)?);
            Ok(())
        }
        Command::Bag { command: BagCommand::Tools(command) } => {
            print!("{}", liayn_rosbag::bag::run(command)?);
            Ok(())
        }
        Command::Bag { command: BagCommand::Convert(args) } => {
            print!("{}", bag_convert::run(args)?);
            Ok(())
        }
    }
}
