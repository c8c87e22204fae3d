//! `liayn bag convert`: a plain ROS 2 bag of joint states and controller commands (and, for
//! a floating base, its odometry) as a demonstration bag of `liayn_msgs/EnvStep` for a task
//! ([`liayn_bag::convert`] aligns, [`liayn_env::Env::observe_robot_state`] makes the task's
//! observations).

use std::path::PathBuf;

use anyhow::{bail, Context};
use liayn_bag::convert::{align, read_plain, Alignment, ConvertOptions, Split, TrajectoryField};
use liayn_bag::{BagReader, DemoBagWriter, DemoWriterOptions, EpisodeEnd, EpisodeRecord, ReadMode};
use liayn_env::{CommandInterface, CommandLayout, Env};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The plain bag: a folder, its metadata.yaml, or an .mcap file.
    pub bag: PathBuf,
    /// The task the demonstrations are for: a task file (docs/task_files.md) or a built-in env.
    #[arg(long)]
    pub task: String,
    /// The demonstration bag to write (a new folder).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The `sensor_msgs/JointState` topic.
    #[arg(long, default_value = "/joint_states")]
    pub joint_states: String,
    /// The command topic: `std_msgs/Float64MultiArray` (a forward command controller's
    /// `<controller>/commands`) or `trajectory_msgs/JointTrajectory`.
    #[arg(long)]
    pub commands: String,
    /// The joints a Float64MultiArray's entries command, in order (the controller's `joints`
    /// parameter), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub command_joints: Vec<String>,
    /// Where episodes end: `gap:SECONDS` (joint states pause longer), `reset:/TOPIC` (a
    /// message on it), or `length:STEPS`.
    #[arg(long, default_value = "gap:0.5")]
    pub split: Split,
    /// A step per command with the state it answered (`commands`: for a controller at the
    /// task's control rate), or ticks on a grid of the control period (`grid`).
    #[arg(long, default_value = "commands")]
    pub align: Alignment,
    /// Grid alignment: how long after a state a command still answers it, in seconds
    /// (default: half the control period).
    #[arg(long)]
    pub latency: Option<f64>,
    /// A tick whose newest joint state is older than this ends its stretch, in seconds
    /// (default: three control periods, at least 0.1 s).
    #[arg(long)]
    pub max_state_age: Option<f64>,
    /// The floating base's `nav_msgs/Odometry` topic (a legged robot's state estimator, or
    /// `liayn sim`'s `odom`): its pose and twist join each joint state, so a task may observe
    /// the base and its reward is scored from the recording. Without it the base sits at the
    /// model's reference pose, at rest.
    #[arg(long)]
    pub odometry: Option<String>,
    /// The EnvStep topic to write (the trainers' `demos.topic`).
    #[arg(long, default_value = liayn_bag::demos::DEFAULT_TOPIC)]
    pub topic: String,
    /// Read a truncated bag's complete chunks (a killed recording) instead of refusing it.
    #[arg(long)]
    pub recover: bool,
}

fn ns(seconds: f64, what: &str) -> anyhow::Result<u64> {
    if !(seconds.is_finite() && seconds >= 0.0) {
        bail!("{what} must be a number of seconds >= 0, got {seconds}");
    }
    Ok((seconds * 1e9).round() as u64)
}

/// Converts, and returns the report to print. The bag is written into a scratch folder
/// beside `--output` (`.NAME.partial`) and moved into place only when whole: a conversion
/// that fails half-way leaves nothing that looks like a bag.
pub fn run(args: Args) -> anyhow::Result<String> {
    let out = &args.output;
    if out.exists() {
        bail!("{}: exists; give a new --output folder (nothing was written)", out.display());
    }
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .filter(|n| !n.is_empty() && *n != "..")
        .ok_or_else(|| anyhow::anyhow!("{}: not a folder name for the bag", out.display()))?
        .to_owned();
    let scratch = out.with_file_name(format!(".{name}.partial"));
    if scratch.exists() {
        // Left by a conversion that was killed: never a bag, safe to replace.
        std::fs::remove_dir_all(&scratch)
            .with_context(|| format!("{}: cannot remove the scratch folder of an earlier conversion", scratch.display()))?;
    }
    match convert_into(&args, &scratch, &format!("{name}_0.mcap")) {
        Ok(report) => {
            std::fs::rename(&scratch, out).with_context(|| {
                format!("{}: cannot move the converted bag into place from {}", out.display(), scratch.display())
            })?;
            Ok(report)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&scratch);
            Err(e.context(format!("{}: not written", out.display())))
        }
    }
}

fn convert_into(args: &Args, dir: &std::path::Path, file_name: &str) -> anyhow::Result<String> {
    let mut env = Env::new(&args.task, 0)?;
    let spec = *env.spec();
    let interface = env.task().task_file_info().map_or(CommandInterface::Effort, |i| i.command_interface);
    let period_ns = ns(spec.dt(), "the control period")?;
    let options = ConvertOptions {
        joint_states_topic: args.joint_states.clone(),
        command_topic: args.commands.clone(),
        command_joints: args.command_joints.clone(),
        trajectory_field: match interface {
            CommandInterface::Position => TrajectoryField::Positions,
            CommandInterface::Velocity => TrajectoryField::Velocities,
            CommandInterface::Effort => TrajectoryField::Effort,
        },
        period_ns,
        latency_ns: match args.latency {
            Some(s) => ns(s, "--latency")?,
            None => period_ns / 2,
        },
        max_state_age_ns: match args.max_state_age {
            Some(s) => ns(s, "--max-state-age")?,
            None => (3 * period_ns).max(100_000_000),
        },
        split: args.split.clone(),
        alignment: args.align,
        odometry_topic: args.odometry.clone(),
    };
    if args.odometry.is_some() && env.free_joint().is_none() {
        bail!("--odometry: {} has no floating base (a free root joint) for it", args.task);
    }
    let mode = if args.recover {
        ReadMode::Lenient
    } else {
        ReadMode::Strict
    };
    let bag = BagReader::open(&args.bag, mode)?;
    let streams = read_plain(&bag, &options).with_context(|| format!("{}", args.bag.display()))?;

    // Joint states to observations: refused, with the missing names, if they fall short.
    let map = env
        .robot_state_map(&streams.joint_names, streams.has_velocities, streams.has_base)
        .with_context(|| format!("{} on {}", args.bag.display(), args.joint_states))?;
    let model_joints = env.joint_names().to_vec();
    let ignored: Vec<&String> = streams
        .joint_names
        .iter()
        .filter(|n| !model_joints.contains(n))
        .collect();

    // Commands to actions: each driven actuator's entry is the command of its joint.
    let layout = CommandLayout::new(&env, &streams.command_joints)
        .map_err(|problem| anyhow::anyhow!("the commands on {}: {problem}", args.commands))?;

    let (episodes, report) = align(&streams, &options)?;
    if episodes.is_empty() {
        bail!(
            "{}: no episode of at least two control steps ({report})",
            args.bag.display()
        );
    }
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let mut outside_bounds = 0usize;
    let mut largest_step = vec![0.0f64; low.len()];
    let mut writer = DemoBagWriter::create_named(
        dir,
        file_name,
        DemoWriterOptions {
            topic: args.topic.clone(),
            env_name: Some(spec.name.to_string()),
            step_period_ns: period_ns.max(1),
            ..DemoWriterOptions::default()
        },
    )?;
    let mut lengths = Vec::new();
    // The task's reward between recorded states, as the simulator scores its steps, where
    // the joint states are the whole state: a floating base's pose is not one of them.
    let uncovered = map.positions_not_covered(env.qpos().len());
    let scored = uncovered == 0 && env.task().task_file_info().is_none_or(|i| i.has_reward);
    let mut returns = Vec::new();
    for steps in &episodes {
        let (observations, actions, rewards) = episode_of(&mut env, &map, &layout, steps, scored, &args.commands)?;
        for a in &actions {
            for (m, v) in largest_step.iter_mut().zip(a) {
                *m = m.max(v.abs());
            }
        }
        outside_bounds += actions
            .iter()
            .filter(|a| {
                a.iter()
                    .zip(low.iter().zip(&high))
                    .any(|(v, (lo, hi))| v < lo || v > hi)
            })
            .count();
        lengths.push(actions.len());
        returns.push(rewards.iter().sum::<f64>());
        writer.write_episode(&EpisodeRecord {
            observations,
            actions,
            rewards,
            end: EpisodeEnd::Truncated,
        })?;
    }
    let meta = writer.finish()?;
    let mut out = String::new();
    out.push_str(&format!(
        "{} -> {} ({}, {} messages on {})\n",
        args.bag.display(),
        args.output.display(),
        spec.name,
        meta.message_count,
        args.topic
    ));
    out.push_str(&format!(
        "joints matched by name: {} of the bag's {}; ignored (not in the model): {}\n",
        streams.joint_names.len() - ignored.len(),
        streams.joint_names.len(),
        if ignored.is_empty() {
            "none".to_string()
        } else {
            ignored.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
        }
    ));
    out.push_str(&format!(
        "actions from {} ({}): {}\n",
        args.commands,
        interface.as_str(),
        env.actuator_names()
            .iter()
            .zip(layout.command_joints_of_actions())
            .map(|(a, j)| format!("{a} <- {j}"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    out.push_str(&format!("resampled at {:.4} s: {report}\n", spec.dt()));
    out.push_str(&if scored {
        let mean = returns.iter().sum::<f64>() / returns.len() as f64;
        format!("rewards: the task's, scored between the recorded states; mean episode return {mean:.2}\n")
    } else if uncovered > 0 {
        format!("rewards: 0 (the joint states leave {uncovered} of the model's positions unknown, a floating base's pose: the task's reward cannot be scored from them; give its --odometry)\n")
    } else {
        "rewards: 0 (the task file has no reward)\n".to_string()
    });
    out.push_str(&lengths_line(&env, &lengths, outside_bounds, &largest_step));
    Ok(out)
}

/// One aligned episode as the task sees it: the observations of its joint states, the
/// actions of its commands (a delta action: the step from the state each was sent at), and
/// the task's reward of each step where `scored` (else 0). `Err`: a joint state or a
/// command (on the topic `commands`) that does not fit.
#[allow(clippy::type_complexity)]
fn episode_of(
    env: &mut Env,
    map: &liayn_env::JointStateMap,
    layout: &CommandLayout,
    steps: &[liayn_bag::convert::AlignedStep],
    scored: bool,
    commands: &str,
) -> anyhow::Result<(Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<f64>)> {
    let mut observations = Vec::with_capacity(steps.len());
    let mut actions: Vec<Vec<f64>> = Vec::with_capacity(steps.len() - 1);
    let mut rewards = Vec::with_capacity(steps.len() - 1);
    let mut start = [0.0; 2];
    // The free root's names, for a base from odometry.
    let root = env.free_joint();
    for (k, s) in steps.iter().enumerate() {
        let base = match (s.base, &root) {
            (Some(b), Some(root)) => Some(liayn_nodes::control_loop::base_in_model(root, &b)),
            _ => None,
        };
        observations.push(env.observe_robot_state(map, &s.position, &s.velocity, base.as_ref())?);
        if k > 0 {
            rewards.push(if scored { env.reward_since(start, &actions[k - 1]) } else { 0.0 });
        }
        start = env.step_start();
        if k + 1 < steps.len() {
            let command = layout.action_of(&s.command).map_err(|p| anyhow::anyhow!("a command on {commands}: {p}"))?;
            actions.push(env.action_of_command(&command));
        }
    }
    Ok((observations, actions, rewards))
}

/// The report's last line: the episodes' lengths, and the actions the policy could not take
/// (outside the actuators' ranges, or steps beyond `control.max_delta`).
fn lengths_line(env: &liayn_env::Env, lengths: &[usize], outside_bounds: usize, largest_step: &[f64]) -> String {
    let lengths = lengths.iter().map(usize::to_string).collect::<Vec<_>>().join(", ");
    match env.task().task_file_info().and_then(|i| i.max_delta) {
        Some(max_delta) => format!(
            "episode lengths (transitions): {lengths}; steps beyond control.max_delta ({max_delta}): {outside_bounds} \
             (kept as recorded, where the policy cannot reach); the largest step per entry (in max_delta): {}\n",
            largest_step.iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(", ")
        ),
        None => format!(
            "episode lengths (transitions): {lengths}; actions outside the actuators' ranges: {outside_bounds} \
             (kept as recorded; MuJoCo clamps them)\n"
        ),
    }
}
