//! Demonstrations from plain ROS 2 bags: `sensor_msgs/JointState` on one topic and the
//! commands a controller sent on another (`std_msgs/Float64MultiArray`, as ros2_control's
//! forward command controllers take, or `trajectory_msgs/JointTrajectory`), resampled at
//! the task's control period and split into episodes.
//!
//! This module reads and aligns; it knows nothing of MuJoCo. The caller turns each aligned
//! joint state into the task's observation (`liayn_env::Env::observe_joint_state`) and
//! writes the episodes with [`DemoBagWriter`](crate::DemoBagWriter) (`liayn bag convert`).
//!
//! # Alignment
//!
//! Ticks fall every `period` from the first moment both a joint state and a command have
//! been seen (per episode). At tick `t`:
//! - the state is the joint state nearest to `t` within half a period (so a stream at the
//!   control rate, jittered, is taken state by state), else the newest before `t` (held);
//! - the action is the newest command received up to `latency` after that state: a
//!   controller reads a state and answers it a little later, and with `latency` (default
//!   half a period) that answer is paired with the state it answered.
//!
//! No tick lies past the episode's last joint state.
//!
//! A state or command used at more than one tick (the topic is slower than the control
//! rate) is counted as *held*; messages never used (faster than the control rate) as
//! *skipped*. A tick whose state is older than `max_state_age` ends the episode there.
//!
//! Times are the bag's log times (receive times; `ros2 bag record --use-sim-time` makes
//! them simulated time), the one clock every message has.
//!
//! # A floating base
//!
//! A legged robot's base is not a joint: its pose and twist come from its state estimator
//! as `nav_msgs/Odometry`. With an odometry topic, each joint state takes the odometry
//! message nearest to it in log time, within half a control period; a joint state with
//! none that near is refused, with its time. The values stay in ROS's conventions
//! ([`BaseState`]); the caller puts them into the model.

use std::fmt;

use liayn_msgs::nav_msgs::Odometry;
use liayn_msgs::sensor_msgs::JointState;
use liayn_msgs::std_msgs::Float64MultiArray;
use liayn_msgs::trajectory_msgs::JointTrajectory;
use liayn_msgs::RosMessage;

use crate::demos::decode_cdr;
use crate::reader::BagReader;

/// How much later than a command its state may have been logged (commands alignment).
const ORDER_TOLERANCE_NS: u64 = 5_000_000;

/// What the command topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    Float64MultiArray,
    /// The first point's positions, velocities or efforts (by the task's command interface).
    JointTrajectory(TrajectoryField),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryField {
    Positions,
    Velocities,
    Effort,
}

/// Where an episode ends.
#[derive(Debug, Clone, PartialEq)]
pub enum Split {
    /// A message on this topic (any type) starts a new episode.
    ResetTopic(String),
    /// A gap of more than this many seconds between joint states starts a new episode.
    Gap(f64),
    /// Every this many ticks.
    Length(usize),
}

impl std::str::FromStr for Split {
    type Err = String;
    /// `reset:/topic`, `gap:SECONDS` or `length:TICKS`.
    fn from_str(text: &str) -> Result<Split, String> {
        let bad = || format!("{text:?}: give reset:/TOPIC, gap:SECONDS or length:TICKS");
        let (kind, value) = text.split_once(':').ok_or_else(bad)?;
        match kind {
            "reset" if value.starts_with('/') => Ok(Split::ResetTopic(value.to_string())),
            "gap" => match value.parse::<f64>() {
                Ok(g) if g > 0.0 && g.is_finite() => Ok(Split::Gap(g)),
                _ => Err(bad()),
            },
            "length" => match value.parse::<usize>() {
                Ok(n) if n > 0 => Ok(Split::Length(n)),
                _ => Err(bad()),
            },
            _ => Err(bad()),
        }
    }
}

/// What to read and how to align it.
#[derive(Debug, Clone)]
pub struct ConvertOptions {
    pub joint_states_topic: String,
    pub command_topic: String,
    /// For `Float64MultiArray`, the joints its entries command, in order (the controller's
    /// `joints` parameter). A `JointTrajectory` names them itself.
    pub command_joints: Vec<String>,
    pub trajectory_field: TrajectoryField,
    /// The task's control period, ns.
    pub period_ns: u64,
    /// How long after a tick a command still answers that tick's state, ns.
    pub latency_ns: u64,
    /// A tick whose newest joint state is older than this ends its episode, ns.
    pub max_state_age_ns: u64,
    pub split: Split,
    pub alignment: Alignment,
    /// A `nav_msgs/Odometry` topic of the floating base, if the robot has one.
    pub odometry_topic: Option<String>,
}

/// A floating base's state from `nav_msgs/Odometry`, in its conventions: the position and
/// the orientation (`x, y, z, w`) in the odometry frame, the linear and angular velocity in
/// the base's own frame (`child_frame_id`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseState {
    pub position: [f64; 3],
    pub orientation_xyzw: [f64; 4],
    pub linear_body: [f64; 3],
    pub angular_body: [f64; 3],
}

impl BaseState {
    /// The message's base, its orientation normalised; refused where a value is not finite
    /// or the orientation is not a unit quaternion, up to what a float32 estimator or an
    /// integrator leaves (0.05).
    pub fn from_odometry(o: &Odometry) -> Result<BaseState, String> {
        let (p, q, v, w) = (&o.pose.pose.position, &o.pose.pose.orientation, &o.twist.twist.linear, &o.twist.twist.angular);
        let mut base = BaseState {
            position: [p.x, p.y, p.z],
            orientation_xyzw: [q.x, q.y, q.z, q.w],
            linear_body: [v.x, v.y, v.z],
            angular_body: [w.x, w.y, w.z],
        };
        let finite = base.position.iter().chain(&base.orientation_xyzw).chain(&base.linear_body).chain(&base.angular_body).all(|v| v.is_finite());
        let norm = base.orientation_xyzw.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !finite || (norm - 1.0).abs() > 0.05 {
            return Err(format!("not a pose and twist (a value is not finite, or the orientation's norm is {norm:.4}, not 1)"));
        }
        base.orientation_xyzw = base.orientation_xyzw.map(|c| c / norm);
        Ok(base)
    }

    /// The orientation in MuJoCo's order, `w, x, y, z`.
    pub fn orientation_wxyz(&self) -> [f64; 4] {
        let [x, y, z, w] = self.orientation_xyzw;
        [w, x, y, z]
    }
}

/// What a step of the converted episodes is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// One step per command, with the newest joint state at its time (the state the
    /// controller answered; up to a quarter of a state interval, at most 5 ms, later, as two
    /// topics' receive times may come in either order). For a controller that runs at the task's control rate, as most
    /// do: exact whatever the jitter of the recorded times. Refused when the commands' mean
    /// interval is off the control period by more than a quarter.
    Commands,
    /// Ticks every control period, each with the state nearest to it and the command that
    /// answered that state (see the module docs): for commands at another rate.
    Grid,
}

impl std::str::FromStr for Alignment {
    type Err = String;
    fn from_str(text: &str) -> Result<Alignment, String> {
        match text {
            "commands" => Ok(Alignment::Commands),
            "grid" => Ok(Alignment::Grid),
            _ => Err(format!("{text:?}: give commands or grid")),
        }
    }
}

/// A joint state or a command, at its log time.
#[derive(Debug, Clone, PartialEq)]
struct Sample {
    time_ns: u64,
    values: Vec<f64>,
    velocities: Vec<f64>,
    /// A joint state's base, with an odometry topic.
    base: Option<BaseState>,
}

/// The plain bag's data, decoded, with joint states in the first message's name order.
#[derive(Debug, Clone)]
pub struct PlainStreams {
    /// The joint names of the joint-state topic, as its first message has them.
    pub joint_names: Vec<String>,
    /// Whether every joint state carries velocities.
    pub has_velocities: bool,
    /// The joints the commands' entries are for, in their order.
    pub command_joints: Vec<String>,
    pub command_kind: CommandKind,
    /// Whether every joint state has its base's odometry (an odometry topic was read).
    pub has_base: bool,
    joint_states: Vec<Sample>,
    commands: Vec<Sample>,
    resets: Vec<u64>,
}

/// One aligned step: the joint state (positions, velocities in `joint_names` order) and the
/// command (in `command_joints` order) of one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedStep {
    pub time_ns: u64,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub command: Vec<f64>,
    /// The floating base, with an odometry topic.
    pub base: Option<BaseState>,
}

/// What the conversion matched, held, skipped and dropped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    pub joint_state_messages: usize,
    pub command_messages: usize,
    pub episodes: usize,
    pub ticks: usize,
    /// Ticks that reused the state or the command of the tick before.
    pub held_states: usize,
    pub held_commands: usize,
    /// Messages no tick used.
    pub skipped_states: usize,
    pub skipped_commands: usize,
    /// Joint states before the first command of their episode (no action to pair them with).
    pub dropped_before_first_command: usize,
    /// Episodes cut short because the joint states stopped (older than `max_state_age`).
    pub stale_cuts: usize,
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} joint states and {} commands -> {} episodes, {} steps; held (reused at a later tick): {} states, \
             {} commands; skipped (between ticks): {} states, {} commands; dropped before the first command: {} \
             states; episodes cut at stale joint states: {}",
            self.joint_state_messages,
            self.command_messages,
            self.episodes,
            self.ticks,
            self.held_states,
            self.held_commands,
            self.skipped_states,
            self.skipped_commands,
            self.dropped_before_first_command,
            self.stale_cuts
        )
    }
}

/// A problem with a plain bag, said with the topic or message at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConvertError(pub String);

fn err<T>(text: impl Into<String>) -> Result<T, ConvertError> {
    Err(ConvertError(text.into()))
}

/// Reorders `values` (in `names` order) into `order`; `None` if a name of `order` is absent.
fn reorder(names: &[String], values: &[f64], order: &[String]) -> Option<Vec<f64>> {
    order
        .iter()
        .map(|n| names.iter().position(|m| m == n).and_then(|i| values.get(i).copied()))
        .collect()
}

/// Reads the joint-state, command and reset topics of a bag.
pub fn read_plain(bag: &BagReader, options: &ConvertOptions) -> Result<PlainStreams, ConvertError> {
    let topic_type = |name: &str| -> Result<String, ConvertError> {
        bag.topic(name).map(|t| t.type_name.clone()).ok_or_else(|| {
            let known: Vec<String> = bag
                .topics()
                .iter()
                .map(|t| format!("{} ({})", t.name, t.type_name))
                .collect();
            ConvertError(format!("the bag has no topic {name}; its topics: {}", known.join(", ")))
        })
    };
    expect_type(&options.joint_states_topic, &topic_type(&options.joint_states_topic)?, JointState::TYPE_NAME)?;
    let cmd_type = topic_type(&options.command_topic)?;
    let command_kind = match cmd_type.as_str() {
        t if t == Float64MultiArray::TYPE_NAME => CommandKind::Float64MultiArray,
        t if t == JointTrajectory::TYPE_NAME => CommandKind::JointTrajectory(options.trajectory_field),
        other => {
            return err(format!(
                "{} is {other}; commands must be {} or {}",
                options.command_topic,
                Float64MultiArray::TYPE_NAME,
                JointTrajectory::TYPE_NAME
            ))
        }
    };
    if command_kind == CommandKind::Float64MultiArray && options.command_joints.is_empty() {
        return err(format!(
            "{} is {}, which names no joints: give the joints its entries command, in order (the \
             controller's `joints` parameter)",
            options.command_topic,
            Float64MultiArray::TYPE_NAME
        ));
    }
    let mut topics = vec![options.joint_states_topic.as_str(), options.command_topic.as_str()];
    if let Split::ResetTopic(t) = &options.split {
        topic_type(t)?;
        topics.push(t);
    }
    if let Some(t) = &options.odometry_topic {
        expect_type(t, &topic_type(t)?, Odometry::TYPE_NAME)?;
        topics.push(t);
    }
    // Log time, header stamp (ns; 0 where unstamped), base.
    let mut odometry: Vec<(u64, u64, BaseState)> = Vec::new();
    let mut joint_stamps: Vec<u64> = Vec::new();

    let mut joint_names: Option<Vec<String>> = None;
    let mut has_velocities = true;
    let mut command_joints = (command_kind == CommandKind::Float64MultiArray).then(|| options.command_joints.clone());
    let (mut joint_states, mut commands, mut resets) = (Vec::new(), Vec::new(), Vec::new());
    let messages = bag.messages_on(&topics).map_err(|e| ConvertError(e.to_string()))?;
    for message in messages {
        let m = message.map_err(|e| ConvertError(e.to_string()))?;
        let at = |what: &str| format!("{} message at log time {} ns: {what}", m.topic_name(), m.log_time);
        if m.topic_name() == options.joint_states_topic {
            let js: JointState = decode_cdr(&m.data).map_err(|e| ConvertError(at(&e.to_string())))?;
            if js.position.len() != js.name.len() {
                return err(at(&format!(
                    "{} names but {} positions",
                    js.name.len(),
                    js.position.len()
                )));
            }
            let order = joint_names.get_or_insert_with(|| js.name.clone());
            let position = reorder(&js.name, &js.position, order)
                .ok_or_else(|| ConvertError(at("its joints differ from the first joint state's")))?;
            let velocity = if js.velocity.len() == js.name.len() {
                reorder(&js.name, &js.velocity, order).unwrap_or_default()
            } else {
                has_velocities = false;
                Vec::new()
            };
            joint_stamps.push(u64::try_from(js.header.stamp.to_nanos()).unwrap_or(0));
            joint_states.push(Sample {
                time_ns: m.log_time,
                values: position,
                velocities: velocity,
                base: None,
            });
        } else if Some(m.topic_name()) == options.odometry_topic.as_deref() {
            let o: Odometry = decode_cdr(&m.data).map_err(|e| ConvertError(at(&e.to_string())))?;
            let base = BaseState::from_odometry(&o).map_err(|problem| ConvertError(at(&problem)))?;
            odometry.push((m.log_time, u64::try_from(o.header.stamp.to_nanos()).unwrap_or(0), base));
        } else if m.topic_name() == options.command_topic {
            let values = match command_kind {
                CommandKind::Float64MultiArray => {
                    let c: Float64MultiArray = decode_cdr(&m.data).map_err(|e| ConvertError(at(&e.to_string())))?;
                    if c.data.len() != options.command_joints.len() {
                        return err(at(&format!(
                            "{} entries, but {} command joints were given ({})",
                            c.data.len(),
                            options.command_joints.len(),
                            options.command_joints.join(", ")
                        )));
                    }
                    c.data
                }
                CommandKind::JointTrajectory(field) => {
                    let t: JointTrajectory = decode_cdr(&m.data).map_err(|e| ConvertError(at(&e.to_string())))?;
                    let names = command_joints.get_or_insert_with(|| t.joint_names.clone());
                    let Some(point) = t.points.first() else {
                        return err(at("a trajectory without points"));
                    };
                    let values = match field {
                        TrajectoryField::Positions => &point.positions,
                        TrajectoryField::Velocities => &point.velocities,
                        TrajectoryField::Effort => &point.effort,
                    };
                    reorder(&t.joint_names, values, names).ok_or_else(|| {
                        ConvertError(at(&format!(
                            "its first point's {field:?} do not cover the joints {}",
                            names.join(", ")
                        )))
                    })?
                }
            };
            commands.push(Sample {
                time_ns: m.log_time,
                values,
                velocities: Vec::new(),
                base: None,
            });
        } else {
            resets.push(m.log_time);
        }
    }
    let Some(joint_names) = joint_names else {
        return err(format!("{} has no messages", options.joint_states_topic));
    };
    if commands.is_empty() {
        return err(format!("{} has no messages", options.command_topic));
    }
    if let Some(topic) = &options.odometry_topic {
        attach_odometry(&mut joint_states, joint_stamps, &odometry, topic, options.period_ns / 2)?;
    }
    Ok(PlainStreams {
        joint_names,
        has_velocities: has_velocities && !joint_states.is_empty(),
        command_joints: command_joints.unwrap_or_default(),
        command_kind,
        has_base: options.odometry_topic.is_some(),
        joint_states,
        commands,
        resets,
    })
}

/// Refuses a topic of another type than the one it must carry.
fn expect_type(topic: &str, got: &str, want: &str) -> Result<(), ConvertError> {
    if got == want {
        Ok(())
    } else {
        err(format!("{topic} is {got}, not {want}"))
    }
}

/// Gives each joint state the odometry message nearest to it in log time (`odometry` in
/// log order), within `window`; refused, naming the first and counting them all, where a
/// joint state has none that near.
/// Gives each joint state (header stamps `joint_stamps`) its base from `odometry` (log
/// time, header stamp, base), by header stamp where both streams are stamped: the time of
/// the state each describes, which a recorder's receive times only approach (a busy
/// machine delays one topic's message past the other's by more than the window).
fn attach_odometry(
    joint_states: &mut [Sample],
    joint_stamps: Vec<u64>,
    odometry: &[(u64, u64, BaseState)],
    topic: &str,
    window: u64,
) -> Result<(), ConvertError> {
    let stamped = joint_stamps.iter().chain(odometry.iter().map(|o| &o.1)).all(|&t| t > 0);
    let (keys, clock, mut bases): (Vec<u64>, &str, Vec<(u64, BaseState)>) = if stamped {
        (joint_stamps, "header stamp", odometry.iter().map(|o| (o.1, o.2)).collect())
    } else {
        (joint_states.iter().map(|s| s.time_ns).collect(), "log time", odometry.iter().map(|o| (o.0, o.2)).collect())
    };
    bases.sort_by_key(|b| b.0);
    attach_bases(joint_states, &keys, &bases, topic, window, clock)
}

/// Gives each joint state (at `keys[i]` on `clock`) the odometry message nearest it on the
/// same clock (`odometry` sorted by it), within `window`.
fn attach_bases(
    states: &mut [Sample],
    keys: &[u64],
    odometry: &[(u64, BaseState)],
    topic: &str,
    window: u64,
    clock: &str,
) -> Result<(), ConvertError> {
    if odometry.is_empty() {
        return err(format!("{topic} has no messages"));
    }
    let mut lacking = Vec::new();
    for (s, &t) in states.iter_mut().zip(keys) {
        let after = odometry.partition_point(|(o, _)| *o < t);
        let nearest = [after.checked_sub(1), (after < odometry.len()).then_some(after)]
            .into_iter()
            .flatten()
            .min_by_key(|&i| odometry[i].0.abs_diff(t))
            .expect("odometry is not empty");
        if odometry[nearest].0.abs_diff(t) <= window {
            s.base = Some(odometry[nearest].1);
        } else {
            lacking.push(t);
        }
    }
    match lacking.first() {
        None => Ok(()),
        Some(first) => err(format!(
            "{} of {} joint states have no message on {topic} within {:.1} ms (half a control period) by {clock}, the first at {clock} {first} ns",
            lacking.len(),
            states.len(),
            window as f64 / 1e6
        )),
    }
}

/// The index of the newest sample at or before `t` (samples sorted by time), if any.
fn newest_at(samples: &[Sample], t: u64) -> Option<usize> {
    samples.partition_point(|s| s.time_ns <= t).checked_sub(1)
}

/// The state of the tick at `t`: the state nearest to `t` within `half_window` (a stream at
/// the control rate, jittered, is taken state by state), else the newest before `t` (held).
fn state_for_tick(states: &[Sample], t: u64, half_window: u64) -> Option<usize> {
    let after = states.partition_point(|s| s.time_ns < t);
    let before = after.checked_sub(1);
    let distance = |i: usize| states[i].time_ns.abs_diff(t);
    let nearest = match (before, states.get(after).map(|_| after)) {
        (Some(b), Some(a)) => Some(if distance(a) < distance(b) { a } else { b }),
        (b, a) => b.or(a),
    }?;
    if distance(nearest) <= half_window {
        Some(nearest)
    } else {
        before
    }
}

/// Splits the streams into episodes of aligned steps, at the control period.
pub fn align(
    streams: &PlainStreams,
    options: &ConvertOptions,
) -> Result<(Vec<Vec<AlignedStep>>, Report), ConvertError> {
    if options.period_ns == 0 {
        return err("the control period must be positive");
    }
    let (states, commands) = (&streams.joint_states, &streams.commands);
    let mut tally = Tally {
        report: Report {
            joint_state_messages: states.len(),
            command_messages: commands.len(),
            ..Report::default()
        },
        used_states: vec![false; states.len()],
        used_commands: vec![false; commands.len()],
        episodes: Vec::new(),
    };
    let bounds = episode_bounds(streams, &options.split);
    match options.alignment {
        Alignment::Commands => align_on_commands(streams, &bounds, options, &mut tally)?,
        Alignment::Grid => align_on_grid(streams, &bounds, options, &mut tally),
    }
    let Tally {
        mut report,
        used_states,
        used_commands,
        mut episodes,
    } = tally;
    // An episode needs a state after its last action: at least two ticks.
    episodes.retain(|e| e.len() >= 2);
    report.episodes = episodes.len();
    report.ticks = episodes.iter().map(Vec::len).sum();
    report.skipped_states = used_states.iter().filter(|u| !**u).count();
    report.skipped_commands = used_commands.iter().filter(|u| !**u).count();
    Ok((episodes, report))
}

/// What an alignment has made and used so far.
struct Tally {
    report: Report,
    used_states: Vec<bool>,
    used_commands: Vec<bool>,
    episodes: Vec<Vec<AlignedStep>>,
}

impl Tally {
    /// A step of state `si` and the values of `command`, both marked used.
    fn step(&mut self, states: &[Sample], si: usize, time_ns: u64, command: (Option<usize>, &[f64])) -> AlignedStep {
        self.used_states[si] = true;
        if let Some(ci) = command.0 {
            self.used_commands[ci] = true;
        }
        AlignedStep {
            time_ns,
            position: states[si].values.clone(),
            velocity: states[si].velocities.clone(),
            command: command.1.to_vec(),
            base: states[si].base,
        }
    }

    /// An episode's steps, cut to the split's length where it has one.
    fn close(&mut self, steps: Vec<AlignedStep>, split: &Split) {
        match split {
            Split::Length(n) => self.episodes.extend(steps.chunks(*n).map(<[AlignedStep]>::to_vec)),
            _ => self.episodes.push(steps),
        }
    }
}

/// The episodes' time ranges `[start, end)`: at each reset, at each pause in the joint
/// states longer than the gap, or the whole recording (cut to length later).
fn episode_bounds(streams: &PlainStreams, split: &Split) -> Vec<(u64, u64)> {
    let (states, commands) = (&streams.joint_states, &streams.commands);
    let end_of_time = states
        .last()
        .map_or(0, |s| s.time_ns)
        .max(commands.last().map_or(0, |c| c.time_ns))
        + 1;
    let first = states.first().map_or(0, |s| s.time_ns);
    let mut bounds: Vec<(u64, u64)> = match split {
        Split::ResetTopic(_) => {
            let mut cuts: Vec<u64> = streams.resets.iter().copied().filter(|&t| t > first).collect();
            cuts.dedup();
            let mut starts = vec![first];
            starts.extend(&cuts);
            starts
                .iter()
                .zip(cuts.iter().chain([&end_of_time]))
                .map(|(&a, &b)| (a, b))
                .collect()
        }
        Split::Gap(seconds) => {
            let gap = (seconds * 1e9) as u64;
            let mut out = Vec::new();
            let mut start = first;
            for w in states.windows(2) {
                if w[1].time_ns - w[0].time_ns > gap {
                    out.push((start, w[1].time_ns));
                    start = w[1].time_ns;
                }
            }
            out.push((start, end_of_time));
            out
        }
        Split::Length(_) => vec![(first, end_of_time)],
    };
    bounds.retain(|(a, b)| a < b);
    bounds
}

/// Mean interval of `times` within the episodes (pauses between them left out): robust to
/// the jitter and bursts of recorded receive times.
fn mean_interval(times: impl Iterator<Item = u64>, bounds: &[(u64, u64)]) -> Option<u64> {
    let times: Vec<u64> = times.collect();
    let (mut span, mut gaps) = (0u64, 0u64);
    for &(start, end) in bounds {
        let inside: Vec<u64> = times.iter().copied().filter(|t| start <= *t && *t < end).collect();
        if let (Some(first), Some(last)) = (inside.first(), inside.last()) {
            span += last - first;
            gaps += inside.len() as u64 - 1;
        }
    }
    (gaps > 0).then(|| span / gaps)
}

/// `--align commands`: one step per recorded command, with the newest state it answered.
fn align_on_commands(
    streams: &PlainStreams,
    bounds: &[(u64, u64)],
    options: &ConvertOptions,
    tally: &mut Tally,
) -> Result<(), ConvertError> {
    let (states, commands) = (&streams.joint_states, &streams.commands);
    // Two topics' receive times may come in either order: a command may be logged just
    // before the state it answers. Up to a quarter of a state interval (and at most 5 ms)
    // after the command, a state still counts as the one it answered.
    let state_interval = mean_interval(states.iter().map(|s| s.time_ns), bounds).unwrap_or(options.period_ns);
    let tolerance = (state_interval / 4).min(ORDER_TOLERANCE_NS);
    // The commands' episodes start that much earlier: the first may come just before its
    // state, and must not stretch the episode before over the pause.
    let command_bounds: Vec<(u64, u64)> = bounds
        .iter()
        .map(|&(a, b)| (a.saturating_sub(tolerance), b.saturating_sub(tolerance)))
        .collect();
    let mean = mean_interval(commands.iter().map(|c| c.time_ns), &command_bounds).unwrap_or(options.period_ns);
    let off = mean.abs_diff(options.period_ns) as f64 / options.period_ns as f64;
    if off > 0.25 {
        return err(format!(
            "the commands come every {:.4} s (mean), the task's control period is {:.4} s: align on a \
             grid of the control period instead (--align grid)",
            mean as f64 * 1e-9,
            options.period_ns as f64 * 1e-9
        ));
    }
    for &(start, end) in bounds {
        let mut steps: Vec<AlignedStep> = Vec::new();
        let mut last_s = None;
        let first_state = states.partition_point(|s| s.time_ns < start);
        let past_last_state = states.partition_point(|s| s.time_ns < end);
        // A command belongs to the episode of the state it answered: the first command of
        // an episode may be logged just before that episode's first state (the order
        // tolerance), and must not end the episode before with a step across the reset.
        for (ci, c) in commands
            .iter()
            .enumerate()
            .filter(|(_, c)| start <= c.time_ns + tolerance && c.time_ns < end)
        {
            let si = match newest_at(states, c.time_ns + tolerance) {
                Some(si) if si >= first_state && si < past_last_state => si,
                _ => continue,
            };
            if c.time_ns.saturating_sub(states[si].time_ns) > options.max_state_age_ns {
                tally.report.stale_cuts += 1;
                tally.episodes.push(std::mem::take(&mut steps));
                last_s = None;
                continue;
            }
            if last_s == Some(si) {
                tally.report.held_states += 1;
            }
            last_s = Some(si);
            steps.push(tally.step(states, si, c.time_ns, (Some(ci), &c.values)));
        }
        // The state after the last command's, a control period on, closes the episode
        // (a controller need not answer the final state).
        if let (Some(last), Some(ls)) = (steps.last().cloned(), last_s) {
            let next = state_for_tick(states, states[ls].time_ns + options.period_ns, options.period_ns / 2)
                .filter(|&i| i > ls && states[i].time_ns < end);
            if let Some(i) = next {
                steps.push(tally.step(states, i, states[i].time_ns, (None, &last.command)));
            }
        }
        tally.close(steps, &options.split);
    }
    Ok(())
}

/// `--align grid`: one step per control period, the state nearest the tick and the
/// command answering it within the latency.
fn align_on_grid(streams: &PlainStreams, bounds: &[(u64, u64)], options: &ConvertOptions, tally: &mut Tally) {
    for &(start, end) in bounds {
        // Stretches of fresh joint states within the episode's range; a stale stretch (the
        // states stopped) ends one, and the next starts at the next joint state.
        let mut stretch_start = start;
        while stretch_start < end {
            match grid_stretch(streams, (start, end), stretch_start, options, tally) {
                Some(t) => stretch_start = t,
                None => break,
            }
        }
    }
}

/// One stretch of the grid from `stretch_start`, closed into the tally; the time it went
/// stale at, where the next stretch starts, if it did.
fn grid_stretch(
    streams: &PlainStreams,
    (start, end): (u64, u64),
    stretch_start: u64,
    options: &ConvertOptions,
    tally: &mut Tally,
) -> Option<u64> {
    let (states, commands) = (&streams.joint_states, &streams.commands);
    let first_state = states.partition_point(|s| s.time_ns < stretch_start);
    let first_command = commands.partition_point(|c| c.time_ns < start);
    let (s0, c0) = (states.get(first_state)?, commands.get(first_command)?);
    if s0.time_ns >= end || c0.time_ns >= end {
        return None;
    }
    // The first tick: a state and a command answering it both exist.
    let t0 = s0.time_ns.max(c0.time_ns.saturating_sub(options.latency_ns));
    tally.report.dropped_before_first_command += states[first_state..]
        .iter()
        .take_while(|s| s.time_ns <= t0)
        .count()
        .saturating_sub(1);
    let (mut last_s, mut last_c) = (None, None);
    let mut t = t0;
    let mut stale_at = None;
    let mut steps = Vec::new();
    // No ticks past the episode's last joint state: nothing to observe there.
    let last_state = states[states.partition_point(|s| s.time_ns < end) - 1].time_ns;
    while t < end && t <= last_state {
        let Some(si) = state_for_tick(states, t, options.period_ns / 2) else {
            break;
        };
        // The command answering that state: the newest up to `latency` after it.
        let Some(ci) = newest_at(commands, states[si].time_ns.max(t) + options.latency_ns) else {
            break;
        };
        if commands[ci].time_ns >= end {
            break;
        }
        if t.saturating_sub(states[si].time_ns) > options.max_state_age_ns {
            tally.report.stale_cuts += 1;
            stale_at = Some(t);
            break;
        }
        if last_s == Some(si) {
            tally.report.held_states += 1;
        }
        if last_c == Some(ci) {
            tally.report.held_commands += 1;
        }
        (last_s, last_c) = (Some(si), Some(ci));
        steps.push(tally.step(states, si, t, (Some(ci), &commands[ci].values)));
        t += options.period_ns;
    }
    tally.close(steps, &options.split);
    stale_at
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_ms: u64, v: f64) -> Sample {
        Sample {
            time_ns: t_ms * 1_000_000,
            values: vec![v],
            velocities: vec![-v],
            base: None,
        }
    }

    fn streams(states: Vec<Sample>, commands: Vec<Sample>, resets: Vec<u64>) -> PlainStreams {
        PlainStreams {
            joint_names: vec!["j".into()],
            has_velocities: true,
            command_joints: vec!["j".into()],
            command_kind: CommandKind::Float64MultiArray,
            has_base: false,
            joint_states: states,
            commands,
            resets,
        }
    }

    fn options(period_ms: u64, split: Split) -> ConvertOptions {
        ConvertOptions {
            joint_states_topic: "/joint_states".into(),
            command_topic: "/c/commands".into(),
            command_joints: vec!["j".into()],
            trajectory_field: TrajectoryField::Positions,
            period_ns: period_ms * 1_000_000,
            latency_ns: period_ms * 500_000,
            max_state_age_ns: 2 * period_ms * 1_000_000,
            split,
            alignment: Alignment::Grid,
            odometry_topic: None,
        }
    }

    /// Each joint state takes the nearest odometry within the window; one with none that
    /// near is refused with its time, and the count.
    #[test]
    fn joint_states_take_the_nearest_odometry_or_are_refused() {
        let base = |x: f64| BaseState { position: [x, 0.0, 0.3], orientation_xyzw: [0.0, 0.0, 0.0, 1.0], linear_body: [x; 3], angular_body: [0.0; 3] };
        let odometry: Vec<(u64, BaseState)> = [1u64, 9, 11, 29].iter().map(|&ms| (ms * 1_000_000, base(ms as f64))).collect();
        let mut states: Vec<Sample> = (0..2).map(|k| sample(10 * k, 0.0)).collect();
        let keys = |states: &[Sample]| states.iter().map(|s| s.time_ns).collect::<Vec<_>>();
        let state_keys = keys(&states);
        attach_bases(&mut states, &state_keys, &odometry, "/odom", 5_000_000, "log time").unwrap();
        // 0 ms: 1 ms; 10 ms: 9 and 11 are as near, the earlier wins.
        assert_eq!(states.iter().map(|s| s.base.unwrap().position[0]).collect::<Vec<_>>(), [1.0, 9.0]);
        let mut late: Vec<Sample> = (0..3).map(|k| sample(10 * k, 0.0)).collect();
        let late_keys = keys(&late);
        let e = attach_bases(&mut late, &late_keys, &odometry, "/odom", 5_000_000, "log time").unwrap_err().to_string();
        assert!(e.contains("1 of 3 joint states") && e.contains("/odom") && e.contains("log time 20000000 ns"), "{e}");
        // Another clock (the header stamps) puts the 20 ms state within 1 ms of 21 ms.
        let stamps = [0, 10_000_000, 28_500_000];
        attach_bases(&mut late, &stamps, &odometry, "/odom", 5_000_000, "header stamp").unwrap();
        assert_eq!(late[2].base.unwrap().position[0], 29.0);
        let e = attach_bases(&mut late, &late_keys, &[], "/odom", 5_000_000, "log time").unwrap_err().to_string();
        assert!(e.contains("/odom has no messages"), "{e}");
    }

    #[test]
    fn a_controller_at_the_control_rate_is_paired_state_by_state() {
        // States every 10 ms; each answered 2 ms later by a command equal to the state.
        let states: Vec<Sample> = (0..10).map(|k| sample(10 * k, k as f64)).collect();
        let commands: Vec<Sample> = (0..10).map(|k| sample(10 * k + 2, k as f64)).collect();
        let (episodes, report) = align(&streams(states, commands, vec![]), &options(10, Split::Gap(1.0))).unwrap();
        assert_eq!(episodes.len(), 1);
        let e = &episodes[0];
        assert_eq!(e.len(), 10);
        for (k, step) in e.iter().enumerate() {
            assert_eq!(
                (step.position[0], step.command[0], step.velocity[0]),
                (k as f64, k as f64, -(k as f64))
            );
        }
        assert_eq!(
            (
                report.held_states,
                report.held_commands,
                report.skipped_states,
                report.skipped_commands
            ),
            (0, 0, 0, 0)
        );
    }

    /// The command answering an episode's first state, logged 1 ms before it (a busy
    /// recorder), is that episode's first step, not a last step of the one before that
    /// crosses the reset.
    #[test]
    fn a_command_logged_just_before_its_episodes_first_state_stays_in_that_episode() {
        let mut options = options(10, Split::Gap(0.25));
        options.alignment = Alignment::Commands;
        // Two episodes of 50 states 10 ms apart, 0.5 s between them; each answered 2 ms
        // later, but the one answering the second episode's first state 1 ms before it
        // (which, counted in the first episode, also stretched its commands' mean interval
        // over the pause: 19.7 ms, refused as off the control period).
        let states: Vec<Sample> = (0..50)
            .map(|k| sample(10 * k, k as f64))
            .chain((0..50).map(|k| sample(990 + 10 * k, 1000.0 + k as f64)))
            .collect();
        let mut commands: Vec<Sample> = states.iter().map(|s| sample(s.time_ns / 1_000_000 + 2, s.values[0])).collect();
        commands[50].time_ns = states[50].time_ns - 1_000_000;
        let (episodes, report) = align(&streams(states, commands, vec![]), &options).unwrap();
        let positions: Vec<Vec<f64>> = episodes.iter().map(|e| e.iter().map(|s| s.position[0]).collect()).collect();
        let want: Vec<Vec<f64>> = vec![(0..50).map(f64::from).collect(), (1000..1050).map(f64::from).collect()];
        assert_eq!(positions, want, "{report}");
        assert_eq!(episodes[1][0].command[0], 1000.0);
    }

    #[test]
    fn faster_states_are_skipped_and_slower_commands_held() {
        // States at 1 kHz, commands at 50 Hz, control period 10 ms.
        let states: Vec<Sample> = (0..100).map(|k| sample(k, k as f64)).collect();
        let commands: Vec<Sample> = (0..5).map(|k| sample(20 * k, 100.0 + k as f64)).collect();
        let (episodes, report) = align(&streams(states, commands, vec![]), &options(10, Split::Gap(1.0))).unwrap();
        let e = &episodes[0];
        assert_eq!(
            e.iter().map(|s| s.position[0]).collect::<Vec<_>>(),
            (0..10).map(|k| 10.0 * k as f64).collect::<Vec<_>>()
        );
        assert_eq!(
            e[1].command[0], 100.0,
            "the 20 ms command answers the state at 20 ms, not 10 ms"
        );
        assert_eq!(e[2].command[0], 101.0);
        assert!(report.held_commands >= 4 && report.skipped_states >= 90, "{report}");
    }

    #[test]
    fn episodes_split_by_gap_reset_topic_and_length() {
        let mut states: Vec<Sample> = (0..10).map(|k| sample(10 * k, 0.0)).collect();
        states.extend((0..10).map(|k| sample(1000 + 10 * k, 1.0)));
        let commands: Vec<Sample> = states
            .iter()
            .map(|s| Sample {
                time_ns: s.time_ns + 1_000_000,
                ..s.clone()
            })
            .collect();
        let by_gap = align(
            &streams(states.clone(), commands.clone(), vec![]),
            &options(10, Split::Gap(0.5)),
        )
        .unwrap();
        assert_eq!(by_gap.0.iter().map(Vec::len).collect::<Vec<_>>(), [10, 10]);
        assert!(by_gap.0[1].iter().all(|s| s.position[0] == 1.0));

        let reset = streams(states.clone(), commands.clone(), vec![45_000_000]);
        let by_reset = align(&reset, &options(10, Split::ResetTopic("/reset".into()))).unwrap();
        assert_eq!(by_reset.0[0].len(), 5, "ticks 0..40 ms, then the reset at 45 ms");
        assert_eq!(by_reset.0[1][0].time_ns, 50_000_000);

        // Without a split at the gap, ticks go on two periods past the last state (held),
        // stop where the states are older than 20 ms, and start again at the next state.
        let by_length = align(&streams(states, commands, vec![]), &options(10, Split::Length(4))).unwrap();
        assert_eq!(
            by_length.0.iter().map(Vec::len).collect::<Vec<_>>(),
            [4, 4, 4, 4, 4, 2],
            "{}",
            by_length.1
        );
        assert_eq!((by_length.1.stale_cuts, by_length.1.held_states), (1, 2));
    }

    #[test]
    fn a_jittered_stream_at_the_control_rate_is_taken_state_by_state() {
        // States every 20 ms +- 3 ms (log times of a real-time simulator), answered 1 ms later.
        let jitter = [0i64, 3, -3, 2, -2, 3, 0, -3, 1, 2];
        let states: Vec<Sample> = (0..10)
            .map(|k| Sample {
                time_ns: ((20 * k + 100) as i64 + jitter[k as usize]) as u64 * 1_000_000,
                values: vec![k as f64],
                velocities: vec![0.0],
                base: None,
            })
            .collect();
        let commands: Vec<Sample> = states
            .iter()
            .map(|s| Sample {
                time_ns: s.time_ns + 1_000_000,
                ..s.clone()
            })
            .collect();
        let (episodes, report) = align(&streams(states, commands, vec![]), &options(20, Split::Gap(1.0))).unwrap();
        let e = &episodes[0];
        assert_eq!(
            e.iter().map(|s| s.position[0]).collect::<Vec<_>>(),
            (0..10).map(f64::from).collect::<Vec<_>>()
        );
        assert!(
            e.iter().all(|s| s.command == s.position),
            "each state with its own answer"
        );
        assert_eq!((report.held_states, report.skipped_states), (0, 0), "{report}");
    }

    #[test]
    fn aligned_on_commands_each_command_takes_the_state_it_answered() {
        // A loaded recorder: states every 20 ms, received up to 9 ms late, in bursts; each
        // answered 1 ms after it was received.
        let late = [0u64, 9, 0, 8, 1, 9, 0, 7, 2, 9];
        // Command 3 is logged 2 ms before the state it answers.
        let states: Vec<Sample> = (0..10).map(|k| sample(20 * k + late[k as usize], k as f64)).collect();
        let mut commands: Vec<Sample> = states
            .iter()
            .map(|s| Sample {
                time_ns: s.time_ns + 1_000_000,
                ..s.clone()
            })
            .collect();
        commands[3].time_ns -= 3_000_000;
        let aligned = ConvertOptions {
            alignment: Alignment::Commands,
            ..options(20, Split::Gap(1.0))
        };
        let (episodes, report) = align(&streams(states.clone(), commands.clone(), vec![]), &aligned).unwrap();
        assert_eq!(
            episodes[0].iter().map(|s| s.position[0]).collect::<Vec<_>>(),
            (0..10).map(f64::from).collect::<Vec<_>>()
        );
        assert!(episodes[0].iter().all(|s| s.command == s.position));
        assert_eq!(
            (report.held_states, report.skipped_states, report.skipped_commands),
            (0, 0, 0),
            "{report}"
        );
        // Commands at twice the control period are refused, with the way out.
        let slow = ConvertOptions {
            alignment: Alignment::Commands,
            ..options(10, Split::Gap(1.0))
        };
        assert!(align(&streams(states, commands, vec![]), &slow)
            .unwrap_err()
            .0
            .contains("--align grid"));
    }

    #[test]
    fn split_specs_parse_or_say_what_is_allowed() {
        assert_eq!("gap:0.5".parse::<Split>(), Ok(Split::Gap(0.5)));
        assert_eq!("length:1000".parse::<Split>(), Ok(Split::Length(1000)));
        assert_eq!("reset:/reset".parse::<Split>(), Ok(Split::ResetTopic("/reset".into())));
        for bad in ["gap:-1", "length:0", "reset:x", "time:3", "gap"] {
            assert!(bad.parse::<Split>().unwrap_err().contains("reset:/TOPIC"), "{bad}");
        }
    }
}
