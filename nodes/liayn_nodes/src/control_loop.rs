//! The real-time control loop under every node that drives a robot: `liayn deploy` (a
//! trained policy, [`crate::deploy_node`]) and `liayn robot` (a learning rollout worker,
//! [`crate::robot_node`]). What acts is a [`Brain`]; the loop around it is the same.
//!
//! | topic | type | |
//! |---|---|---|
//! | `joint_states` | `sensor_msgs/JointState` | in: the robot's (or `liayn sim`'s) joint states |
//! | `odom` | `nav_msgs/Odometry` | in, where the observation reads a floating base: its pose and twist (a state estimator's, or `liayn sim`'s) |
//! | `commands` | `std_msgs/Float64MultiArray` or `trajectory_msgs/JointTrajectory` | out, every tick |
//! | `/diagnostics` | `diagnostic_msgs/DiagnosticArray` | out: the loop's period, jitter, latency, watchdog, bad states, safety layer |
//!
//! On a wall-clock timer at the task's control period it takes the newest joint state,
//! computes the task's observation from it (joints matched by name,
//! [`liayn_env::Env::observe_robot_state`], with the newest odometry stamped within half a
//! period of it where the task observes a floating base), asks the brain for an action, passes it
//! through the **safety layer** ([`Safety`]: the action bounds, a rate limit, a velocity
//! envelope), and publishes it as the command of each actuator's joint, in `command_joints`
//! order: what a ros2_control forward command controller (`<controller>/commands`) or a
//! joint trajectory controller takes. Remap `commands` to the controller's topic.
//!
//! **It fails safe.** Whenever it cannot act on a good state, it publishes the **safe
//! command** ([`safe_command`]: the task file's `control.safe_command` if it has one, else
//! zeros for effort and velocity interfaces and the last measured positions for a position
//! interface, nothing before the first good state):
//!
//! - **watchdog:** no joint state newer than `state_timeout`: a WARN status on
//!   `/diagnostics` at once, an OK one when states come back;
//! - **bad states** ([`StateCheck`], [`StampCheck`]): a policy joint missing from the
//!   message (or names the task does not know instead), arrays that do not match the names,
//!   a NaN or infinite position or velocity, a state published more than `stamp_tolerance`
//!   ahead of this node's clock or behind it, a header stamp jumping that far from its
//!   stream's clock: an ERROR status naming the problem at once, a log line at most once a
//!   second (with the count), and the node goes on; it acts again on the next good state;
//! - **the envelope:** a command joint faster than `velocity_limit`: the safe command,
//!   counted, and the brain told (a learning worker ends its episode);
//! - **the brain holds** (an e-stop, a reset in progress): the safe command, with its reason;
//! - **every way out** (SIGINT, SIGTERM, `max_commands`, an error, a panic here or in
//!   another thread): the [`SafeExit`] guard publishes the safe command once more as the
//!   loop is left and waits (at most 0.5 s) for the command's readers to acknowledge it.
//!
//! **Diagnostics**, every `diagnostics_period` s and at each change of condition: the tick
//! period (mean), its jitter (standard deviation and worst deviation from the control
//! period), the state-to-command latency (from the joint state's source timestamp, stamped
//! by its publisher, to the command's publication: the wait for the tick plus the compute),
//! the counts of commands, held ticks, refused states and safety-layer interventions, the
//! problem of the last one, and what the brain adds.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use liayn_bag::convert::BaseState;
use liayn_env::{CommandInterface, CommandLayout, Env, FreeJointState, JointStateMap};
use liayn_msgs::builtin_interfaces::{Duration as RosDuration, Time};
use liayn_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use liayn_msgs::nav_msgs::Odometry;
use liayn_msgs::sensor_msgs::JointState;
use liayn_msgs::std_msgs::{Float64MultiArray, Header};
use liayn_msgs::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use liayn_ros::logging::RateLimit;
use liayn_ros::params::{ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::shutdown::Shutdown;
use liayn_transport::{Publisher, QosKind, Subscription, Transport};

/// `DiagnosticStatus` levels.
pub const OK: u8 = 0;
pub const WARN: u8 = 1;
pub const ERROR: u8 = 2;

/// How long the node waits, on its way out, for the readers of its commands to acknowledge
/// the safe command.
const SAFE_EXIT_FLUSH: Duration = Duration::from_millis(500);

/// The period of the bad-state log line (with the count since the last one).
const BAD_STATE_LOG_PERIOD: Duration = Duration::from_secs(1);

/// The parameters of the loop, shared by every node on it.
pub fn declarations() -> Vec<ParamDecl> {
    vec![
        ParamDecl::new(
            "env",
            ParamValue::String("Hopper".into()),
            "the task: a built-in env or a task file",
        ),
        ParamDecl::new(
            "command_type",
            ParamValue::String("float64_multi_array".into()),
            "float64_multi_array (forward command controllers) or joint_trajectory",
        ),
        ParamDecl::new(
            "command_joints",
            ParamValue::StringArray(Vec::new()),
            "the joints of the command's entries, in order (the controller's `joints`); empty: the \
             joints of the task's actuators, in action order",
        ),
        ParamDecl::new(
            "control_rate",
            ParamValue::Double(0.0),
            "ticks per second; 0: the task's control rate (1 / (frame_skip x timestep))",
        ),
        ParamDecl::new(
            "state_timeout",
            ParamValue::Double(0.1),
            "seconds without a newer joint state before the watchdog holds the safe command",
        ),
        ParamDecl::new(
            "stamp_tolerance",
            ParamValue::Double(1.0),
            "seconds: a joint state published this far ahead of or behind this node's clock (its \
             DDS source timestamp), or whose header stamp jumps this far from the clock of its \
             stream, is refused and the safe command held; 0: no stamp checks",
        ),
        ParamDecl::new(
            "diagnostics_period",
            ParamValue::Double(1.0),
            "seconds between /diagnostics statuses",
        ),
        ParamDecl::new(
            "max_commands",
            ParamValue::Integer(0),
            "stop after this many ticks (0: no limit)",
        ),
        ParamDecl::new(
            "max_action_rate",
            ParamValue::Double(0.0),
            "the safety layer's rate limit: the most an action entry may change per second, in \
             the task's action units (0: no limit); the action bounds always apply",
        ),
        ParamDecl::new(
            "velocity_limit",
            ParamValue::Double(0.0),
            "the safety layer's envelope: a command joint measured faster than this (rad/s or \
             m/s) holds the safe command (0: no envelope)",
        ),
    ]
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandType {
    Float64MultiArray,
    JointTrajectory,
}

/// The loop's parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    /// The task the `env` parameter names, opened once.
    pub task: liayn_env::TaskHandle,
    pub command_type: CommandType,
    pub command_joints: Vec<String>,
    pub period: Duration,
    pub state_timeout: Duration,
    /// `None`: `stamp_tolerance` 0, no stamp checks.
    pub stamp_tolerance: Option<Duration>,
    pub diagnostics_period: Duration,
    pub max_commands: u64,
    /// Per second, in action units; `None`: no rate limit.
    pub max_action_rate: Option<f64>,
    /// `None`: no envelope.
    pub velocity_limit: Option<f64>,
}

impl ControlConfig {
    pub fn from_params(p: &Params) -> Result<ControlConfig, ParamError> {
        let task = liayn_env::TaskHandle::open(p.get_str("env")).map_err(|e| p.invalid("env", e.to_string()))?;
        let spec = task.spec();
        let positive = |key: &str| {
            let x = p.get_f64(key);
            if x.is_finite() && x > 0.0 {
                Ok(Duration::from_secs_f64(x))
            } else {
                Err(p.invalid(key, "must be a number of seconds > 0"))
            }
        };
        let off_or_positive = |key: &str| match p.get_f64(key) {
            0.0 => Ok(None),
            x if x.is_finite() && x > 0.0 => Ok(Some(x)),
            _ => Err(p.invalid(key, "must be > 0, or 0 for none")),
        };
        let rate = p.get_f64("control_rate");
        let period = match rate {
            0.0 => Duration::from_secs_f64(spec.dt()),
            r if r.is_finite() && r > 0.0 => Duration::from_secs_f64(1.0 / r),
            _ => return Err(p.invalid("control_rate", "must be > 0, or 0 for the task's rate")),
        };
        Ok(ControlConfig {
            task,
            command_type: match p.get_str("command_type") {
                "float64_multi_array" => CommandType::Float64MultiArray,
                "joint_trajectory" => CommandType::JointTrajectory,
                _ => return Err(p.invalid("command_type", "must be float64_multi_array or joint_trajectory")),
            },
            command_joints: p.get_strings("command_joints").to_vec(),
            period,
            state_timeout: positive("state_timeout")?,
            stamp_tolerance: off_or_positive("stamp_tolerance")?.map(Duration::from_secs_f64),
            diagnostics_period: positive("diagnostics_period")?,
            max_commands: p.get_u64("max_commands")?,
            max_action_rate: off_or_positive("max_action_rate")?,
            velocity_limit: off_or_positive("velocity_limit")?,
        })
    }
}

/// Running statistics of one quantity, in seconds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stat {
    n: u64,
    sum: f64,
    sum_sq: f64,
    max: f64,
}

impl Stat {
    pub fn add(&mut self, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_sq += x * x;
        self.max = self.max.max(x);
    }
    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n as f64
        }
    }
    pub fn std(&self) -> f64 {
        if self.n < 2 {
            return f64::NAN;
        }
        let m = self.mean();
        (self.sum_sq / self.n as f64 - m * m).max(0.0).sqrt()
    }
    pub fn max(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.max
        }
    }
    pub fn count(&self) -> u64 {
        self.n
    }
}

/// The loop's timing, over the whole run and over the current diagnostics window.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    pub interval: Stat,
    /// |interval - period|.
    pub deviation: Stat,
    pub latency: Stat,
    pub compute: Stat,
    /// Ticks that held the safe command for want of a fresh state (or before the first).
    pub stale_ticks: u64,
    /// Ticks that held the safe command because the newest state was refused.
    pub bad_ticks: u64,
    /// Joint states refused ([`BadState`]).
    pub bad_states: u64,
    /// Ticks the brain held the safe command (an e-stop, a reset).
    pub held_ticks: u64,
    /// Safety layer: actions bounded, rate-limited; ticks held outside the envelope.
    pub clipped: u64,
    pub rate_limited: u64,
    pub envelope_stops: u64,
    /// Ticks that came a whole period or more late (the ticks in between were skipped).
    pub late_ticks: u64,
    pub commands: u64,
}

/// Why the node acts or holds the safe command at a tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Condition {
    /// No joint state yet.
    Waiting,
    /// The newest state is this many seconds old (more than `state_timeout`).
    Stale(f64),
    /// The newest state was refused.
    Bad(BadState),
    /// A good state outside the safety layer's envelope.
    Envelope(String),
    /// The brain holds the safe command.
    Held(Held),
    /// Acting on a fresh, good state.
    Good,
}

impl Condition {
    /// Whether two conditions are the same case (for reporting changes): the same variant,
    /// and for a bad state the same kind of problem.
    fn same_case(&self, other: &Condition) -> bool {
        match (self, other) {
            (Condition::Bad(a), Condition::Bad(b)) => a.kind == b.kind,
            (a, b) => std::mem::discriminant(a) == std::mem::discriminant(b),
        }
    }
}

impl LoopStats {
    fn ms(x: f64) -> String {
        format!("{:.3}", x * 1e3)
    }

    /// The status line of `/diagnostics`.
    pub fn status(&self, name: &str, period: Duration, condition: &Condition) -> DiagnosticStatus {
        let (level, message) = match condition {
            Condition::Waiting => (WARN, "no joint state yet: holding the safe command".to_string()),
            Condition::Stale(age) => (
                WARN,
                format!("joint states stale ({:.0} ms old): holding the safe command", age * 1e3),
            ),
            Condition::Bad(bad) => (ERROR, format!("bad joint state ({bad}): holding the safe command")),
            Condition::Envelope(why) => (WARN, format!("{why}: holding the safe command")),
            Condition::Held(held) => (held.level, format!("holding the safe command: {}", held.reason)),
            Condition::Good => (OK, format!("controlling at {:.1} Hz", 1.0 / period.as_secs_f64())),
        };
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        let mut values = vec![
            kv("period_target_ms", Self::ms(period.as_secs_f64())),
            kv("period_mean_ms", Self::ms(self.interval.mean())),
            kv("jitter_std_ms", Self::ms(self.interval.std())),
            kv("jitter_max_ms", Self::ms(self.deviation.max())),
            kv("latency_mean_ms", Self::ms(self.latency.mean())),
            kv("latency_max_ms", Self::ms(self.latency.max())),
            kv("compute_mean_ms", Self::ms(self.compute.mean())),
            kv("commands", self.commands.to_string()),
            kv("stale_ticks", self.stale_ticks.to_string()),
            kv("bad_ticks", self.bad_ticks.to_string()),
            kv("bad_states", self.bad_states.to_string()),
            kv("held_ticks", self.held_ticks.to_string()),
            kv("clipped", self.clipped.to_string()),
            kv("rate_limited", self.rate_limited.to_string()),
            kv("envelope_stops", self.envelope_stops.to_string()),
            kv("late_ticks", self.late_ticks.to_string()),
        ];
        if let Condition::Bad(bad) = condition {
            values.push(kv("problem", bad.kind.as_str().to_string()));
            values.push(kv("detail", bad.detail.clone()));
        }
        DiagnosticStatus {
            level,
            name: name.to_string(),
            message,
            hardware_id: String::new(),
            values,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Bad states
// ---------------------------------------------------------------------------------------

/// What is wrong with a refused joint state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadKind {
    /// Its arrays do not match its names, or a name is repeated, or it does not decode.
    Malformed,
    /// A joint the policy needs is absent (the message may name joints the task lacks).
    MissingJoints,
    /// A NaN or infinite position or velocity, or a policy output that is not finite.
    NonFinite,
    /// Published ahead of this node's clock, or its header stamp jumped ahead.
    FromTheFuture,
    /// Published long before it arrived, or its header stamp jumped back.
    FromThePast,
    /// The observation reads the floating base, and no good odometry is near the state.
    NoBase,
}

impl BadKind {
    pub fn as_str(self) -> &'static str {
        match self {
            BadKind::Malformed => "malformed",
            BadKind::MissingJoints => "missing joints",
            BadKind::NonFinite => "not finite",
            BadKind::FromTheFuture => "from the future",
            BadKind::FromThePast => "from the past",
            BadKind::NoBase => "no base odometry",
        }
    }
}

/// A refused joint state: the kind of problem and what exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct BadState {
    pub kind: BadKind,
    pub detail: String,
}

impl BadState {
    pub(crate) fn new(kind: BadKind, detail: impl Into<String>) -> BadState {
        BadState {
            kind,
            detail: detail.into(),
        }
    }
}

impl std::fmt::Display for BadState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.kind.as_str(), self.detail)
    }
}

/// Checks the content of joint states against the task: names, array lengths, the joints
/// the observation needs (and, for a position interface, the command joints, whose
/// positions the safe command holds), finite values. Keeps the joint map of the last
/// names seen.
pub struct StateCheck {
    /// The task's hinge and slide joints (what a JointState can carry).
    task_joints: Vec<String>,
    /// Joints whose positions the message must carry besides the observation's.
    held_joints: Vec<String>,
    /// The observation reads the floating base, whose pose comes with its odometry.
    with_base: bool,
    map: Option<(Vec<String>, bool, Result<JointStateMap, BadState>)>,
}

impl StateCheck {
    /// `held_joints`: the command joints for a position interface (their measured
    /// positions are the safe command), else empty.
    pub fn new(env: &Env, held_joints: Vec<String>) -> StateCheck {
        StateCheck {
            task_joints: env.joint_names().to_vec(),
            held_joints,
            with_base: env.observes_base(),
            map: None,
        }
    }

    /// The joint map of a good state's names, or why the state is refused.
    pub fn check(&mut self, env: &Env, msg: &JointState) -> Result<&JointStateMap, BadState> {
        let n = msg.name.len();
        if msg.position.len() != n {
            return Err(BadState::new(
                BadKind::Malformed,
                format!("{n} names but {} positions", msg.position.len()),
            ));
        }
        if !(msg.velocity.is_empty() || msg.velocity.len() == n) {
            return Err(BadState::new(
                BadKind::Malformed,
                format!("{n} names but {} velocities", msg.velocity.len()),
            ));
        }
        if let Some(k) = (1..n).find(|&k| msg.name[..k].contains(&msg.name[k])) {
            return Err(BadState::new(
                BadKind::Malformed,
                format!("joint {:?} is named twice", msg.name[k]),
            ));
        }
        let has_velocities = n > 0 && msg.velocity.len() == n;
        let cached = self
            .map
            .as_ref()
            .is_some_and(|(names, v, _)| *names == msg.name && *v == has_velocities);
        if !cached {
            let mapped = env
                .robot_state_map(&msg.name, has_velocities, self.with_base)
                .map_err(|e| self.missing(e.to_string(), &msg.name))
                .and_then(|m| match self.held_joints.iter().find(|j| !msg.name.contains(j)) {
                    Some(j) => Err(self.missing(
                        format!("no position of command joint {j}, which the safe command holds"),
                        &msg.name,
                    )),
                    None => Ok(m),
                });
            self.map = Some((msg.name.clone(), has_velocities, mapped));
        }
        let (_, _, mapped) = self.map.as_ref().expect("set above");
        let map = mapped.as_ref().map_err(Clone::clone)?;
        for i in map.position_entries() {
            if !msg.position[i].is_finite() {
                return Err(BadState::new(
                    BadKind::NonFinite,
                    format!("joint {}: position is {}", msg.name[i], msg.position[i]),
                ));
            }
        }
        for i in map.velocity_entries() {
            if !msg.velocity[i].is_finite() {
                return Err(BadState::new(
                    BadKind::NonFinite,
                    format!("joint {}: velocity is {}", msg.name[i], msg.velocity[i]),
                ));
            }
        }
        Ok(map)
    }

    fn missing(&self, what: String, names: &[String]) -> BadState {
        let unknown: Vec<&str> = names
            .iter()
            .filter(|n| !self.task_joints.contains(n))
            .map(String::as_str)
            .collect();
        let detail = if unknown.is_empty() {
            what
        } else {
            format!("{what}; joints unknown to the task: {}", unknown.join(", "))
        };
        BadState::new(BadKind::MissingJoints, detail)
    }
}

/// Checks the times of joint states: the DDS source timestamp (the publisher's wall clock
/// at the write) against this node's wall clock, and the header stamp against the clock of
/// its own stream. The header stamp is compared with the stamp of the last accepted state
/// advanced by the source time elapsed since, so that a simulator's stamps (simulated time
/// from 0) are taken as well as a robot's (its wall clock). A stream whose stamps jumped
/// is taken again once they have run on steadily from their new origin for the tolerance
/// (a restarted clock), or after the watchdog ([`StampCheck::forget`]). A header stamp of
/// zero (unstamped) is not checked.
#[derive(Debug, Clone)]
pub struct StampCheck {
    tolerance_ns: i64,
    /// (header, source) of the last accepted stamped state.
    anchor: Option<(i64, i64)>,
    /// A stream that jumped: (header, source) of its newest state, and the source time of
    /// the first state after the jump.
    candidate: Option<(i64, i64, i64)>,
}

impl StampCheck {
    pub fn new(tolerance: Duration) -> StampCheck {
        StampCheck {
            tolerance_ns: tolerance.as_nanos().min(i64::MAX as u128) as i64,
            anchor: None,
            candidate: None,
        }
    }

    /// The state's stamps (ns since the epoch) at `now_ns` on this node's wall clock.
    pub fn check(&mut self, header_ns: i64, source_ns: i64, now_ns: i64) -> Result<(), BadState> {
        let tol = self.tolerance_ns;
        let secs = |ns: i64| ns as f64 * 1e-9;
        if source_ns - now_ns > tol {
            return Err(BadState::new(
                BadKind::FromTheFuture,
                format!(
                    "published {:.3} s ahead of this node's clock (stamp_tolerance {:.3} s): the two clocks disagree",
                    secs(source_ns - now_ns),
                    secs(tol)
                ),
            ));
        }
        if now_ns - source_ns > tol {
            return Err(BadState::new(
                BadKind::FromThePast,
                format!(
                    "published {:.3} s before it arrived (stamp_tolerance {:.3} s)",
                    secs(now_ns - source_ns),
                    secs(tol)
                ),
            ));
        }
        if header_ns == 0 {
            return Ok(());
        }
        let Some((h0, s0)) = self.anchor else {
            self.anchor = Some((header_ns, source_ns));
            return Ok(());
        };
        let jump = (header_ns - h0) - (source_ns - s0);
        if jump.abs() <= tol {
            self.anchor = Some((header_ns, source_ns));
            self.candidate = None;
            return Ok(());
        }
        // A jump: refused, unless the stamps have run on steadily from the jump for `tol`.
        let since = match self.candidate {
            Some((hc, sc, since)) if ((header_ns - hc) - (source_ns - sc)).abs() <= tol => since,
            _ => source_ns,
        };
        if source_ns - since >= tol {
            self.anchor = Some((header_ns, source_ns));
            self.candidate = None;
            return Ok(());
        }
        self.candidate = Some((header_ns, source_ns, since));
        let (kind, way) = if jump > 0 {
            (BadKind::FromTheFuture, "ahead of")
        } else {
            (BadKind::FromThePast, "behind")
        };
        Err(BadState::new(
            kind,
            format!(
                "header stamp {:.3} s {way} the stream's clock (stamp_tolerance {:.3} s)",
                secs(jump.abs()),
                secs(tol)
            ),
        ))
    }

    /// Forgets the stream's clock (after a silence: the next stream may have another).
    pub fn forget(&mut self) {
        self.anchor = None;
        self.candidate = None;
    }
}

/// The safe command, in command order: `configured` (the task file's
/// `control.safe_command`, through the command layout) if given; otherwise zeros for an
/// effort or velocity interface, and for a position interface the last measured positions
/// of the command joints (`None` before the first good state: nothing is published).
pub fn safe_command(
    interface: CommandInterface,
    configured: Option<&[f64]>,
    last_positions: Option<&[f64]>,
    joints: usize,
) -> Option<Vec<f64>> {
    if let Some(c) = configured {
        return Some(c.to_vec());
    }
    match interface {
        CommandInterface::Position => last_positions.map(<[f64]>::to_vec),
        CommandInterface::Effort | CommandInterface::Velocity => Some(vec![0.0; joints]),
    }
}

// ---------------------------------------------------------------------------------------
// The brain and the safety layer
// ---------------------------------------------------------------------------------------

/// Why a brain holds the safe command at a good state (an e-stop, a reset in progress, an
/// episode's end), at the level it is reported.
#[derive(Debug, Clone, PartialEq)]
pub struct Held {
    pub level: u8,
    pub reason: String,
}

impl Held {
    pub fn ok(reason: impl Into<String>) -> Held {
        Held {
            level: OK,
            reason: reason.into(),
        }
    }
    pub fn warn(reason: impl Into<String>) -> Held {
        Held {
            level: WARN,
            reason: reason.into(),
        }
    }
}

/// A good state, as the brain sees it.
#[derive(Debug)]
pub struct Observed<'a> {
    /// The task's observation of it.
    pub obs: &'a [f64],
    /// Whether the task terminates at it (its termination rule on this state).
    pub terminated: bool,
    /// When its publisher stamped it (wall clock, ns since the epoch).
    pub stamped_ns: i64,
    /// How long it waited for this tick, seconds.
    pub age_s: f64,
    /// Seconds since the previous tick (`None` at the first).
    pub interval_s: Option<f64>,
    /// The task's env, at this state: what turns a command into the action it stands for
    /// here ([`Env::action_of_command`], a step for a delta action).
    pub env: &'a Env,
}

/// What went out at a tick, as the brain is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sent<'a> {
    /// The brain's action, as the safety layer passed it (bounded, rate-limited).
    Action(&'a [f64]),
    /// The safe command: the state was missing, stale or bad.
    SafeForState,
    /// The safe command: the envelope was left.
    SafeForEnvelope,
    /// The safe command: the brain held.
    SafeForBrain,
}

/// What acts in the loop: a deployed policy ([`crate::deploy_node`]) or a learning worker
/// ([`crate::robot_node`]).
pub trait Brain {
    /// What it is, for the start-up line.
    fn describe(&self) -> String;
    /// Once per tick, before the state is read: the brain's own topics and services.
    fn poll(&mut self) -> anyhow::Result<()> {
        Ok(())
    }
    /// The action (the task's action space, before the safety layer) at a good state, or
    /// why to hold the safe command. An `Err` of the outer result stops the loop.
    fn act(&mut self, state: &Observed<'_>) -> anyhow::Result<Result<Vec<f64>, Held>>;
    /// What was published at this tick.
    fn sent(&mut self, _sent: Sent<'_>) {}
    /// Key-values it adds to the loop's status on `/diagnostics`.
    fn status_values(&self) -> Vec<KeyValue> {
        Vec::new()
    }
    /// Whether it is done (the loop then leaves, through the safe command).
    fn finished(&self) -> bool {
        false
    }
}

/// The safety layer between the brain and the command: the action bounds (always), a rate
/// limit and a velocity envelope (when configured). Each intervention is counted.
#[derive(Debug, Clone)]
pub struct Safety {
    low: Vec<f64>,
    high: Vec<f64>,
    /// The most an entry may move per tick.
    max_step: Option<f64>,
    velocity_limit: Option<f64>,
    /// The last action sent (`None` after a hold: the next action starts afresh).
    last: Option<Vec<f64>>,
}

/// What the safety layer did to an action.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Interventions {
    pub clipped: bool,
    pub rate_limited: bool,
}

impl Safety {
    pub fn new(low: &[f64], high: &[f64], period: Duration, max_action_rate: Option<f64>, velocity_limit: Option<f64>) -> Safety {
        Safety {
            low: low.to_vec(),
            high: high.to_vec(),
            max_step: max_action_rate.map(|r| r * period.as_secs_f64()),
            velocity_limit,
            last: None,
        }
    }

    /// The first velocity over the envelope, as a line naming the joint.
    pub fn envelope(&self, joints: &[String], msg: &JointState) -> Option<String> {
        let limit = self.velocity_limit?;
        joints.iter().find_map(|j| {
            let i = msg.name.iter().position(|n| n == j)?;
            let v = *msg.velocity.get(i)?;
            (v.abs() > limit).then(|| format!("joint {j} at {v:.3}/s, over the velocity limit {limit}"))
        })
    }

    /// `action` bounded and rate-limited.
    pub fn filter(&mut self, mut action: Vec<f64>) -> (Vec<f64>, Interventions) {
        let mut did = Interventions::default();
        for (i, a) in action.iter_mut().enumerate() {
            let c = a.clamp(self.low[i], self.high[i]);
            did.clipped |= c != *a;
            *a = c;
        }
        if let (Some(step), Some(last)) = (self.max_step, &self.last) {
            for (a, &l) in action.iter_mut().zip(last) {
                let c = a.clamp(l - step, l + step);
                did.rate_limited |= c != *a;
                *a = c;
            }
        }
        self.last = Some(action.clone());
        (action, did)
    }

    /// The safe command went out: the next action is not rate-limited against an old one.
    pub fn held(&mut self) {
        self.last = None;
    }
}

// ---------------------------------------------------------------------------------------
// The loop
// ---------------------------------------------------------------------------------------

pub(crate) fn wall_nanos() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// The command publisher, of either type.
struct CommandOut {
    f64_out: Option<Publisher<Float64MultiArray>>,
    traj_out: Option<Publisher<JointTrajectory>>,
    joints: Vec<String>,
    interface: CommandInterface,
    period: Duration,
}

/// Where commands go: the command topic, or a test's record.
trait CommandSink {
    /// Publishes one command; whether the write succeeded.
    fn publish(&self, values: Vec<f64>) -> bool;
    /// Waits up to `max_wait` for every matched reader to acknowledge what was published.
    fn flush(&self, max_wait: Duration) -> bool;
}

impl CommandSink for CommandOut {
    fn publish(&self, values: Vec<f64>) -> bool {
        if let Some(p) = &self.f64_out {
            p.publish(Float64MultiArray {
                data: values,
                ..Default::default()
            })
            .is_ok()
        } else if let Some(p) = &self.traj_out {
            let point = JointTrajectoryPoint {
                time_from_start: RosDuration::from_nanos(self.period.as_nanos() as i64),
                ..point_of(self.interface, values)
            };
            p.publish(JointTrajectory {
                header: Header::stamped(Time::from_nanos(wall_nanos())),
                joint_names: self.joints.clone(),
                points: vec![point],
            })
            .is_ok()
        } else {
            false
        }
    }

    fn flush(&self, max_wait: Duration) -> bool {
        match (&self.f64_out, &self.traj_out) {
            (Some(p), _) => p.flush(max_wait),
            (_, Some(p)) => p.flush(max_wait),
            _ => true,
        }
    }
}

/// The one place the node leaves through: dropped on every way out of the control loop (its
/// end, an error, a signal, a panic unwinding), it publishes the safe command of the moment
/// and waits briefly for its acknowledgement, before the node and its participant go.
struct SafeExit<S: CommandSink> {
    out: S,
    /// The safe command as of the last tick (`None`: nothing to hold yet).
    safe: Option<Vec<f64>>,
}

impl<S: CommandSink> Drop for SafeExit<S> {
    fn drop(&mut self) {
        let why = if std::thread::panicking() {
            "on a panic"
        } else {
            "on the way out"
        };
        match self.safe.take() {
            Some(values) => {
                let sent = self.out.publish(values.clone());
                let acked = sent && self.out.flush(SAFE_EXIT_FLUSH);
                let values: Vec<String> = values.iter().map(|v| format!("{v}")).collect();
                if acked {
                    tracing::info!("published the safe command [{}] {why}", values.join(", "));
                } else {
                    tracing::warn!(
                        "published the safe command [{}] {why}; {} within {:?}",
                        values.join(", "),
                        if sent {
                            "not every reader acknowledged it"
                        } else {
                            "the write failed"
                        },
                        SAFE_EXIT_FLUSH
                    );
                }
            }
            None => tracing::info!("no safe command to publish {why} (no joint state measured yet)"),
        }
    }
}

/// A floating base's odometry (`odom`, `nav_msgs/Odometry`), for a task that observes the
/// base: no `JointState` carries its pose and twist.
struct Odometer {
    sub: Subscription<Odometry>,
    /// The newest message: its header stamp (ns) and its base, or why it was refused.
    newest: Option<(i64, Result<BaseState, String>)>,
    /// The model's free root joint (its name and body).
    root: FreeJointState,
}

/// The longest a tick waits for the odometry of its joint state, at most a tenth of the
/// control period: a simulator publishes both at once, and a tick can fall between their
/// arrivals (a robot's estimator, at its own rate, is seldom behind by less).
const BASE_WAIT: Duration = Duration::from_millis(2);

impl Odometer {
    /// Waits (at most `max_wait`) while the newest odometry is older than the joint state
    /// stamped `joint_stamp_ns` by more than `window_ns`: its own may be on its way.
    fn wait_for(&mut self, joint_stamp_ns: i64, window_ns: i64, max_wait: Duration) {
        let deadline = Instant::now() + max_wait;
        loop {
            self.take();
            let behind = match &self.newest {
                None => true,
                Some((stamp, _)) => joint_stamp_ns - stamp > window_ns,
            };
            if !behind || Instant::now() >= deadline {
                return;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Takes every message that arrived; keeps the newest, checked.
    fn take(&mut self) {
        loop {
            match self.sub.try_recv() {
                Ok(Some(o)) => self.newest = Some((o.header.stamp.to_nanos(), BaseState::from_odometry(&o))),
                Ok(None) => return,
                Err(e) => {
                    self.newest = Some((0, Err(format!("cannot decode it: {e}"))));
                    return;
                }
            }
        }
    }
}

/// The floating base at a joint state stamped `joint_stamp_ns` (header stamps, ns): the
/// newest odometry, if it is good and stamped within `window_ns` of the joint state (a
/// simulator stamps both alike; a state estimator at its own rate is within its period).
fn base_at(
    newest: Option<&(i64, Result<BaseState, String>)>,
    topic: &str,
    root: &FreeJointState,
    joint_stamp_ns: i64,
    window_ns: i64,
) -> Result<FreeJointState, BadState> {
    let bad = |detail: String| BadState::new(BadKind::NoBase, detail);
    let Some((stamp, base)) = newest else {
        return Err(bad(format!("no odometry on {topic} yet; the observation reads the floating base")));
    };
    let base = base.as_ref().map_err(|problem| bad(format!("odometry on {topic}: {problem}")))?;
    if (stamp - joint_stamp_ns).abs() > window_ns {
        return Err(bad(format!(
            "the newest odometry on {topic} is stamped {:+.1} ms from the joint state, more than {:.1} ms",
            (stamp - joint_stamp_ns) as f64 * 1e-6,
            window_ns as f64 * 1e-6
        )));
    }
    Ok(base_in_model(root, base))
}

/// An odometry message's base as the model's free root joint `root` holds it (its name and
/// body; the linear velocity turned into the world frame, MuJoCo's convention).
pub fn base_in_model(root: &FreeJointState, base: &BaseState) -> FreeJointState {
    FreeJointState::from_body_frame_twist(
        root.name.clone(),
        root.body.clone(),
        base.position,
        base.orientation_wxyz(),
        base.linear_body,
        base.angular_body,
    )
}

/// The newest joint state, when its publisher stamped it (wall-clock ns), when it was taken,
/// and the verdict of the checks.
struct Latest {
    msg: JointState,
    stamped_ns: i64,
    arrived: Instant,
    verdict: Result<(), BadState>,
}

/// Makes a panic anywhere in the process (another thread's included) ask the loop to stop,
/// so that it leaves through [`SafeExit`] at its next tick; the previous hook still runs.
fn stop_on_panic(shutdown: Shutdown) {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        shutdown.request();
        previous(info);
    }));
}

/// What a run of the loop did.
#[derive(Debug, Clone, Default)]
pub struct ControlSummary {
    pub stats: LoopStats,
    pub seconds: f64,
}

impl ControlSummary {
    pub fn line(&self) -> String {
        let s = &self.stats;
        format!(
            "summary: commands={} stale_ticks={} bad_ticks={} bad_states={} held_ticks={} clipped={} \
             rate_limited={} envelope_stops={} seconds={:.3} period_mean_ms={:.3} jitter_std_ms={:.3} \
             jitter_max_ms={:.3} latency_mean_ms={:.3} latency_max_ms={:.3} compute_mean_ms={:.3} late_ticks={}",
            s.commands,
            s.stale_ticks,
            s.bad_ticks,
            s.bad_states,
            s.held_ticks,
            s.clipped,
            s.rate_limited,
            s.envelope_stops,
            self.seconds,
            s.interval.mean() * 1e3,
            s.interval.std() * 1e3,
            s.deviation.max() * 1e3,
            s.latency.mean() * 1e3,
            s.latency.max() * 1e3,
            s.compute.mean() * 1e3,
            s.late_ticks
        )
    }
}

/// Runs the loop on `t` with `brain` until `max_commands`, a signal, or an error; the safe
/// command goes out on every way out.
pub fn serve<T: Transport, B: Brain>(
    t: &mut T,
    config: &ControlConfig,
    brain: &mut B,
    shutdown: &Shutdown,
) -> anyhow::Result<ControlSummary> {
    let env = Env::with_task(&config.task, 0)?;
    let layout = CommandLayout::new(&env, &config.command_joints)
        .and_then(|l| match l.undriven().as_slice() {
            [] => Ok(l),
            undriven => Err(format!("no actuator of the task drives {}", undriven.join(", "))),
        })
        .map_err(|problem| anyhow::anyhow!("parameter command_joints: {problem}"))?;
    let info = config.task.task_file_info();
    let interface = info.as_ref().map_or(CommandInterface::Effort, |i| i.command_interface);
    let configured_safe: Option<Vec<f64>> = info
        .as_ref()
        .and_then(|i| i.safe_command.as_deref())
        .map(|action| layout.command_of(action));
    let check = StateCheck::new(
        &env,
        match interface {
            CommandInterface::Position if configured_safe.is_none() => layout.joints.clone(),
            _ => Vec::new(),
        },
    );
    let states = t.subscription::<JointState>("joint_states", QosKind::Monitor)?;
    let odometry = match env.free_joint() {
        Some(root) if env.observes_base() => {
            let sub = t.subscription::<Odometry>("odom", QosKind::Monitor)?;
            tracing::info!("the observation reads the floating base (body {}): its odometry from {}", root.body, sub.topic());
            Some(Odometer { sub, newest: None, root })
        }
        _ => None,
    };
    let (f64_out, traj_out) = match config.command_type {
        CommandType::Float64MultiArray => (Some(t.publisher::<Float64MultiArray>("commands", QosKind::Monitor)?), None),
        CommandType::JointTrajectory => (None, Some(t.publisher::<JointTrajectory>("commands", QosKind::Monitor)?)),
    };
    let commands_topic = f64_out
        .as_ref()
        .map(|p| p.topic().to_string())
        .or_else(|| traj_out.as_ref().map(|p| p.topic().to_string()))
        .unwrap_or_default();
    let diagnostics = t.publisher::<DiagnosticArray>("/diagnostics", QosKind::Events)?;
    let safe_text = match (&configured_safe, interface) {
        (Some(c), _) => format!("the task's safe_command {c:?}"),
        (None, CommandInterface::Position) => "the last measured positions".to_string(),
        (None, _) => "zeros".to_string(),
    };
    tracing::info!(
        "{} {} at {:.1} Hz, {} -> {} ({}, {}: {}); safe command: {}",
        env.spec().name,
        brain.describe(),
        1.0 / config.period.as_secs_f64(),
        states.topic(),
        commands_topic,
        match config.command_type {
            CommandType::Float64MultiArray => "std_msgs/Float64MultiArray",
            CommandType::JointTrajectory => "trajectory_msgs/JointTrajectory",
        },
        interface.as_str(),
        layout.joints.join(", "),
        safe_text
    );
    let status_name = format!("{}: control loop", t.node_name());
    stop_on_panic(shutdown.clone());
    let started = Instant::now();
    // Dropped before the transport, on every way out (a panic unwinding included).
    let mut exit = SafeExit {
        out: CommandOut {
            f64_out,
            traj_out,
            joints: layout.joints.clone(),
            interface,
            period: config.period,
        },
        safe: safe_command(interface, configured_safe.as_deref(), None, layout.joints.len()),
    };
    let mut control = Controller {
        stamps: config.stamp_tolerance.map(StampCheck::new),
        safety: Safety::new(
            env.action_low(),
            env.action_high(),
            config.period,
            config.max_action_rate,
            config.velocity_limit,
        ),
        config,
        env,
        brain,
        check,
        layout,
        interface,
        configured_safe,
        states,
        odometry,
        status_name,
        stats: LoopStats::default(),
        window: LoopStats::default(),
        latest: None,
        last_tick: None,
        tick_interval: None,
        last_positions: None,
        previous: None,
        last_diagnostics: Instant::now(),
        bad_log: RateLimit::new(BAD_STATE_LOG_PERIOD),
    };
    let mut result: anyhow::Result<()> = Ok(());
    let mut next = Instant::now();
    while config.max_commands == 0 || control.stats.commands < config.max_commands {
        if shutdown.requested() || control.brain.finished() {
            break;
        }
        let now = Instant::now();
        if next > now {
            t.idle(next - now);
        }
        // A signal (or a panic elsewhere) during the wait: leave at this tick, through
        // `exit`, which publishes the safe command.
        if shutdown.requested() {
            break;
        }
        if let Err(e) = control.tick(&mut exit, &diagnostics) {
            result = Err(e);
            break;
        }
        next += config.period;
        let now = Instant::now();
        if next + config.period <= now {
            // A whole period missed: skip the ticks that are past, as a robot's loop does.
            control.stats.late_ticks += 1;
            control.window.late_ticks += 1;
            next = now;
        }
    }
    if shutdown.requested() {
        tracing::info!("stopping: holding the safe command");
    }
    drop(exit);
    let summary = ControlSummary {
        stats: control.stats,
        seconds: started.elapsed().as_secs_f64(),
    };
    result.map(|()| summary)
}

/// The control loop's state between ticks, and what it acts with.
struct Controller<'c, B: Brain> {
    config: &'c ControlConfig,
    env: Env,
    brain: &'c mut B,
    safety: Safety,
    check: StateCheck,
    stamps: Option<StampCheck>,
    layout: CommandLayout,
    interface: CommandInterface,
    /// The task file's `control.safe_command`, in command order.
    configured_safe: Option<Vec<f64>>,
    states: Subscription<JointState>,
    /// The floating base's odometry, where the observation reads the base.
    odometry: Option<Odometer>,
    status_name: String,
    /// Since the start, and since the last diagnostics.
    stats: LoopStats,
    window: LoopStats,
    latest: Option<Latest>,
    last_tick: Option<Instant>,
    /// Seconds between the last two ticks.
    tick_interval: Option<f64>,
    last_positions: Option<Vec<f64>>,
    previous: Option<Condition>,
    last_diagnostics: Instant,
    bad_log: RateLimit,
}

impl<B: Brain> Controller<'_, B> {
    fn count(&mut self, f: impl Fn(&mut LoopStats)) {
        f(&mut self.stats);
        f(&mut self.window);
    }

    /// One tick: the newest state taken and checked, a command from the brain (through the
    /// safety layer) or the safe command published, and the change of condition reported.
    fn tick(&mut self, exit: &mut SafeExit<CommandOut>, diagnostics: &Publisher<DiagnosticArray>) -> anyhow::Result<()> {
        let tick = Instant::now();
        self.tick_interval = self.last_tick.map(|prev| tick.duration_since(prev).as_secs_f64());
        if let Some(prev) = self.last_tick {
            let dt = tick.duration_since(prev).as_secs_f64();
            let period = self.config.period.as_secs_f64();
            self.count(|s| {
                s.interval.add(dt);
                s.deviation.add((dt - period).abs());
            });
        }
        self.last_tick = Some(tick);
        self.brain.poll()?;
        let now_ns = self.take_newest(tick);
        let mut condition = self.condition(tick, now_ns);
        let mut command = None;
        if condition == Condition::Good {
            match self.act()? {
                Ok(values) => command = Some(values),
                Err(why) => condition = why,
            }
        }
        if matches!(condition, Condition::Waiting | Condition::Stale(_)) {
            if let Some(st) = &mut self.stamps {
                st.forget();
            }
        }
        exit.safe = safe_command(
            self.interface,
            self.configured_safe.as_deref(),
            self.last_positions.as_deref(),
            self.layout.joints.len(),
        );
        let acting = command.is_some();
        if !acting {
            self.safety.held();
            let sent = match &condition {
                Condition::Bad(_) => {
                    self.count(|s| s.bad_ticks += 1);
                    Sent::SafeForState
                }
                Condition::Envelope(_) => {
                    self.count(|s| s.envelope_stops += 1);
                    Sent::SafeForEnvelope
                }
                Condition::Held(_) => {
                    self.count(|s| s.held_ticks += 1);
                    Sent::SafeForBrain
                }
                _ => {
                    self.count(|s| s.stale_ticks += 1);
                    Sent::SafeForState
                }
            };
            self.brain.sent(sent);
            command = exit.safe.clone();
        }
        if let Some(values) = command {
            exit.out.publish(values);
            let compute = tick.elapsed().as_secs_f64();
            let latency = match (acting, &self.latest) {
                (true, Some(l)) => Some((wall_nanos() - l.stamped_ns) as f64 * 1e-9),
                _ => None,
            };
            self.count(|s| {
                s.commands += 1;
                s.compute.add(compute);
                if let Some(l) = latency {
                    s.latency.add(l);
                }
            });
        }
        self.report(condition, diagnostics);
        Ok(())
    }

    /// Takes every joint state that arrived since the last tick and keeps the newest,
    /// checked; a refused one is counted and logged (rate-limited). The wall clock (ns)
    /// the states were checked against.
    fn take_newest(&mut self, tick: Instant) -> i64 {
        let mut taken: Option<(JointState, i64)> = None;
        let mut undecodable: Option<String> = None;
        loop {
            match self.states.try_recv_stamped() {
                Ok(Some((msg, stamp))) => {
                    taken = Some((msg, stamp.unwrap_or_else(wall_nanos)));
                    undecodable = None;
                }
                Ok(None) => break,
                Err(e) => {
                    undecodable = Some(e.to_string());
                    break;
                }
            }
        }
        let now_ns = wall_nanos();
        if let Some(problem) = undecodable {
            self.latest = Some(Latest {
                msg: JointState::default(),
                stamped_ns: now_ns,
                arrived: tick,
                verdict: Err(BadState::new(BadKind::Malformed, format!("cannot decode it: {problem}"))),
            });
        } else if let Some((msg, stamped_ns)) = taken {
            let verdict = self.check.check(&self.env, &msg).map(|_| ()).and_then(|()| match &mut self.stamps {
                Some(st) => st.check(msg.header.stamp.to_nanos(), stamped_ns, now_ns),
                None => Ok(()),
            });
            self.latest = Some(Latest {
                msg,
                stamped_ns,
                arrived: tick,
                verdict,
            });
        }
        if let Some(l) = self.latest.as_ref().filter(|l| l.arrived == tick && l.verdict.is_err()) {
            self.stats.bad_states += 1;
            self.window.bad_states += 1;
            if let (Err(bad), Some(n)) = (&l.verdict, self.bad_log.hit(tick)) {
                tracing::warn!(
                    "bad joint state on {} ({bad}): holding the safe command \
                     ({n} bad state{} since the last report)",
                    self.states.topic(),
                    if n == 1 { "" } else { "s" }
                );
            }
        }
        now_ns
    }

    /// What to do at this tick, from the newest state.
    fn condition(&self, tick: Instant, now_ns: i64) -> Condition {
        let timeout = self.config.state_timeout;
        match &self.latest {
            None => Condition::Waiting,
            Some(l) => match &l.verdict {
                Err(bad) if tick.duration_since(l.arrived) <= timeout => Condition::Bad(bad.clone()),
                Err(_) => Condition::Stale(tick.duration_since(l.arrived).as_secs_f64()),
                Ok(()) => {
                    let age = (now_ns - l.stamped_ns) as f64 * 1e-9;
                    if age > timeout.as_secs_f64() {
                        Condition::Stale(age)
                    } else {
                        Condition::Good
                    }
                }
            },
        }
    }

    /// The command for the newest (good) state: the brain's action through the safety
    /// layer. A state it cannot act on is refused from then on; a state outside the
    /// envelope, or a brain that holds, holds the safe command. The condition then.
    fn act(&mut self) -> anyhow::Result<Result<Vec<f64>, Condition>> {
        let Some(l) = self.latest.as_mut() else {
            return Ok(Err(Condition::Waiting));
        };
        let env = &mut self.env;
        let window_ns = self.config.period.as_nanos() as i64 / 2;
        let stamp_ns = l.msg.header.stamp.to_nanos();
        // The odometry is taken here only, where the base is read (`wait_for` takes first).
        let base = match &mut self.odometry {
            None => Ok(None),
            Some(o) => {
                o.wait_for(stamp_ns, window_ns, BASE_WAIT.min(self.config.period / 10));
                base_at(o.newest.as_ref(), o.sub.topic(), &o.root, stamp_ns, window_ns).map(Some)
            }
        };
        let observed = self.check.check(env, &l.msg).map(Clone::clone).and_then(|map| {
            let base = base?;
            env.observe_robot_state(&map, &l.msg.position, &l.msg.velocity, base.as_ref())
                .map_err(|e| BadState::new(BadKind::NonFinite, e.to_string()))
        });
        let obs = match observed {
            Ok(obs) => obs,
            Err(bad) => return Ok(Err(self.refuse(bad))),
        };
        if matches!(self.interface, CommandInterface::Position) {
            let positions: Option<Vec<f64>> = self
                .layout
                .joints
                .iter()
                .map(|j| l.msg.name.iter().position(|n| n == j).map(|i| l.msg.position[i]))
                .collect();
            if positions.is_some() {
                self.last_positions = positions;
            }
        }
        if let Some(why) = self.safety.envelope(&self.layout.joints, &l.msg) {
            return Ok(Err(Condition::Envelope(why)));
        }
        let state = Observed {
            obs: &obs,
            terminated: env.terminated(),
            stamped_ns: l.stamped_ns,
            age_s: (wall_nanos() - l.stamped_ns) as f64 * 1e-9,
            interval_s: self.tick_interval,
            env: &*env,
        };
        let action = match self.brain.act(&state)? {
            Ok(action) => action,
            Err(held) => return Ok(Err(Condition::Held(held))),
        };
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            let bad = BadState::new(BadKind::NonFinite, format!("the action[{i}] is {}", action[i]));
            return Ok(Err(self.refuse(bad)));
        }
        let (action, did) = self.safety.filter(action);
        self.count(|s| {
            s.clipped += u64::from(did.clipped);
            s.rate_limited += u64::from(did.rate_limited);
        });
        self.brain.sent(Sent::Action(&action));
        // A delta action steps from the positions just observed.
        Ok(Ok(self.layout.command_of(&self.env.command_of_action(&action))))
    }

    /// Refuses the newest state from now on, with a WARN.
    fn refuse(&mut self, bad: BadState) -> Condition {
        tracing::warn!(
            "cannot act on the joint state on {} ({bad}): holding the safe command",
            self.states.topic()
        );
        if let Some(l) = self.latest.as_mut() {
            l.verdict = Err(bad.clone());
        }
        Condition::Bad(bad)
    }

    /// A log line at each change of condition; the diagnostics at each change and every
    /// `diagnostics_period`.
    fn report(&mut self, condition: Condition, diagnostics: &Publisher<DiagnosticArray>) {
        let topic = self.states.topic().to_string();
        let changed = self.previous.as_ref().is_none_or(|p| !p.same_case(&condition));
        if changed {
            let was_bad = matches!(self.previous, Some(Condition::Bad(_)));
            match &condition {
                Condition::Stale(a) => tracing::warn!(
                    "no joint state on {topic} for {:.0} ms: holding the safe command",
                    a * 1e3
                ),
                Condition::Waiting => tracing::info!("waiting for joint states on {topic}"),
                Condition::Good if was_bad => {
                    let n = self.bad_log.reset();
                    tracing::info!(
                        "good joint states on {topic} again: controlling{}",
                        if n > 0 {
                            format!(" ({n} more bad state{} before)", if n == 1 { "" } else { "s" })
                        } else {
                            String::new()
                        }
                    )
                }
                Condition::Good => tracing::info!("joint states on {topic}: controlling"),
                Condition::Envelope(why) => tracing::warn!("{why}: holding the safe command"),
                Condition::Held(held) => tracing::info!("holding the safe command: {}", held.reason),
                // Logged as it arrived (rate-limited).
                Condition::Bad(_) => {}
            }
        }
        if changed || self.last_diagnostics.elapsed() >= self.config.diagnostics_period {
            let mut status = self.window.status(&self.status_name, self.config.period, &condition);
            status.values.extend(self.brain.status_values());
            let _ = diagnostics.publish(DiagnosticArray {
                header: Header::stamped(Time::from_nanos(wall_nanos())),
                status: vec![status],
            });
            self.window = LoopStats::default();
            self.last_diagnostics = Instant::now();
        }
        self.previous = Some(condition);
    }
}

fn point_of(interface: CommandInterface, values: Vec<f64>) -> JointTrajectoryPoint {
    match interface {
        CommandInterface::Position => JointTrajectoryPoint {
            positions: values,
            ..Default::default()
        },
        CommandInterface::Velocity => JointTrajectoryPoint {
            velocities: values,
            ..Default::default()
        },
        CommandInterface::Effort => JointTrajectoryPoint {
            effort: values,
            ..Default::default()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SEC: i64 = 1_000_000_000;

    #[test]
    fn loop_statistics_and_the_status_of_each_condition() {
        let mut s = LoopStats::default();
        for dt in [0.010, 0.012, 0.008] {
            s.interval.add(dt);
            s.deviation.add((dt - 0.010f64).abs());
        }
        assert!((s.interval.mean() - 0.010).abs() < 1e-12);
        assert!((s.deviation.max() - 0.002).abs() < 1e-12);
        assert!((s.interval.std() - (8e-6f64 / 3.0).sqrt()).abs() < 1e-9);
        let period = Duration::from_millis(10);
        let ok = s.status("loop", period, &Condition::Good);
        assert_eq!(ok.level, OK);
        assert!(ok.message.contains("100.0 Hz"));
        let warn = s.status("loop", period, &Condition::Stale(0.25));
        assert_eq!(warn.level, WARN);
        assert!(warn.message.contains("250 ms"), "{}", warn.message);
        assert!(warn
            .values
            .iter()
            .any(|kv| kv.key == "jitter_max_ms" && kv.value == "2.000"));
        assert_eq!(s.status("loop", period, &Condition::Waiting).level, WARN);
        let bad = BadState::new(BadKind::NonFinite, "joint thigh_joint: position is NaN");
        let error = s.status("loop", period, &Condition::Bad(bad));
        assert_eq!(error.level, ERROR);
        assert!(error.message.contains("not finite: joint thigh_joint: position is NaN"), "{}", error.message);
        assert!(error.message.contains("holding the safe command"));
        let value = |key: &str| error.values.iter().find(|kv| kv.key == key).map(|kv| kv.value.clone());
        assert_eq!(value("problem").as_deref(), Some("not finite"));
        assert!(value("detail").unwrap().contains("thigh_joint"));
        assert!(value("bad_states").is_some() && value("bad_ticks").is_some());
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    const HOPPER: [&str; 6] = ["rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint"];

    fn hopper_state() -> JointState {
        JointState {
            name: names(&HOPPER),
            position: vec![0.0, 1.25, 0.0, 0.0, 0.0, 0.0],
            velocity: vec![0.0; 6],
            effort: vec![0.0; 6],
            ..Default::default()
        }
    }

    fn kind_of(check: &mut StateCheck, env: &Env, msg: &JointState) -> Result<(), (BadKind, String)> {
        check
            .check(env, msg)
            .map(|_| ())
            .map_err(|b| (b.kind, b.detail))
    }

    #[test]
    fn the_state_check_refuses_what_the_policy_cannot_act_on() {
        let env = Env::new("Hopper", 0).unwrap();
        let mut check = StateCheck::new(&env, Vec::new());
        let good = hopper_state();
        assert_eq!(kind_of(&mut check, &env, &good), Ok(()));
        // Any order, and extra joints the task does not know, are fine.
        let mut shuffled = good.clone();
        shuffled.name.reverse();
        shuffled.position.reverse();
        shuffled.name.push("gripper".into());
        shuffled.position.push(0.3);
        shuffled.velocity.push(f64::NAN); // not a joint of the task: not looked at
        shuffled.velocity.truncate(7);
        assert_eq!(kind_of(&mut check, &env, &shuffled), Ok(()));

        // NaN and Inf, position or velocity, named by joint.
        let mut nan = good.clone();
        nan.position[3] = f64::NAN;
        let (kind, detail) = kind_of(&mut check, &env, &nan).unwrap_err();
        assert_eq!(kind, BadKind::NonFinite);
        assert!(detail.contains("thigh_joint") && detail.contains("position is NaN"), "{detail}");
        let mut inf = good.clone();
        inf.velocity[5] = f64::INFINITY;
        let (kind, detail) = kind_of(&mut check, &env, &inf).unwrap_err();
        assert_eq!(kind, BadKind::NonFinite);
        assert!(detail.contains("foot_joint") && detail.contains("velocity is inf"), "{detail}");
        // The same names after a bad state: good again.
        assert_eq!(kind_of(&mut check, &env, &good), Ok(()));

        // Names the task does not know: the missing joints, and the unknown names.
        let mut unknown = good.clone();
        unknown.name = names(&["a", "b", "c", "d", "e", "f"]);
        let (kind, detail) = kind_of(&mut check, &env, &unknown).unwrap_err();
        assert_eq!(kind, BadKind::MissingJoints);
        assert!(detail.contains("thigh_joint") && detail.contains("unknown to the task: a, b, c, d, e, f"), "{detail}");
        // One joint of the policy absent.
        let mut missing = good.clone();
        missing.name.remove(4);
        missing.position.remove(4);
        missing.velocity.remove(4);
        let (kind, detail) = kind_of(&mut check, &env, &missing).unwrap_err();
        assert_eq!(kind, BadKind::MissingJoints);
        assert!(detail.contains("leg_joint") && !detail.contains("unknown"), "{detail}");
        // No velocities, which Hopper's observation needs.
        let mut no_velocities = good.clone();
        no_velocities.velocity.clear();
        assert_eq!(kind_of(&mut check, &env, &no_velocities).unwrap_err().0, BadKind::MissingJoints);

        // Arrays that do not match the names, a name given twice.
        let mut short = good.clone();
        short.position.pop();
        let (kind, detail) = kind_of(&mut check, &env, &short).unwrap_err();
        assert_eq!((kind, detail.as_str()), (BadKind::Malformed, "6 names but 5 positions"));
        let mut short_v = good.clone();
        short_v.velocity.truncate(3);
        assert_eq!(kind_of(&mut check, &env, &short_v).unwrap_err().0, BadKind::Malformed);
        let mut twice = good.clone();
        twice.name[5] = "thigh_joint".into();
        let (kind, detail) = kind_of(&mut check, &env, &twice).unwrap_err();
        assert_eq!(kind, BadKind::Malformed);
        assert!(detail.contains("\"thigh_joint\" is named twice"), "{detail}");
        assert_eq!(kind_of(&mut check, &env, &good), Ok(()));
    }

    #[test]
    fn a_position_interface_needs_the_command_joints_positions() {
        let env = Env::new("Hopper", 0).unwrap();
        let held = names(&["thigh_joint", "leg_joint", "foot_joint"]);
        let mut check = StateCheck::new(&env, held);
        assert_eq!(kind_of(&mut check, &env, &hopper_state()), Ok(()));
        // A command joint the message does not carry: no position to hold.
        let mut check = StateCheck::new(&env, names(&["thigh_joint", "knee"]));
        let (kind, detail) = kind_of(&mut check, &env, &hopper_state()).unwrap_err();
        assert_eq!(kind, BadKind::MissingJoints);
        assert!(detail.contains("command joint knee"), "{detail}");
    }

    #[test]
    fn stamps_from_the_future_or_the_past_are_refused() {
        let tol = Duration::from_secs(1);
        let now = 1_700_000_000 * SEC;
        // The source timestamp against this node's clock.
        let mut st = StampCheck::new(tol);
        let e = st.check(0, now + 2 * SEC, now).unwrap_err();
        assert_eq!(e.kind, BadKind::FromTheFuture);
        assert!(e.detail.contains("2.000 s ahead"), "{}", e.detail);
        let e = st.check(0, now - 5 * SEC, now).unwrap_err();
        assert_eq!(e.kind, BadKind::FromThePast);
        assert!(e.detail.contains("5.000 s before it arrived"), "{}", e.detail);
        assert!(st.check(0, now + SEC / 2, now).is_ok(), "within the tolerance");
        assert!(st.check(0, now, now).is_ok(), "unstamped: no header check");

        // The header stamp against its stream's clock: simulated time from 0, in step with
        // the source timestamps.
        let mut st = StampCheck::new(tol);
        let tick = SEC / 100;
        for k in 0..10 {
            assert!(st.check(5 * SEC + k * tick, now + k * tick, now + k * tick).is_ok());
        }
        // One stamp an hour ahead, then one 10 s back: refused; the stream then goes on.
        let t = now + 10 * tick;
        let e = st.check(3605 * SEC, t, t).unwrap_err();
        assert_eq!(e.kind, BadKind::FromTheFuture);
        assert!(e.detail.contains("header stamp 3599.900 s") && e.detail.contains("ahead of"), "{}", e.detail);
        let t = now + 11 * tick;
        let e = st.check(5 * SEC + 11 * tick - 10 * SEC, t, t).unwrap_err();
        assert_eq!(e.kind, BadKind::FromThePast);
        assert!(e.detail.contains("behind"), "{}", e.detail);
        let t = now + 12 * tick;
        assert!(st.check(5 * SEC + 12 * tick, t, t).is_ok());

        // A clock restarted at 0 mid-stream: refused until it has run on steadily for the
        // tolerance, then taken.
        let restart = now + 13 * tick;
        let mut refused = 0;
        for k in 0..150 {
            let t = restart + k * tick;
            if st.check(k * tick + 1, t, t).is_err() {
                refused += 1;
            }
        }
        assert_eq!(refused, 100, "refused for 1 s of steady stamps, then taken");
        // After a silence the next stream's clock is taken at once.
        st.forget();
        let t = restart + 200 * tick;
        assert!(st.check(99_999 * SEC, t, t).is_ok());
    }

    /// The base comes from the newest odometry stamped near the joint state; none yet, a bad
    /// one, or one too far off holds the safe command with the topic named.
    #[test]
    fn the_floating_base_comes_from_odometry_near_the_joint_state() {
        let root = FreeJointState {
            name: "floating_base".into(),
            body: "base".into(),
            position: [0.0; 3],
            quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
            linear_velocity: [0.0; 3],
            angular_velocity_local: [0.0; 3],
        };
        // Turned a quarter about z, moving forward in its own frame at 0.5 m/s.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let base = BaseState {
            position: [1.0, 2.0, 0.3],
            orientation_xyzw: [0.0, 0.0, h, h],
            linear_body: [0.5, 0.0, 0.0],
            angular_body: [0.0, 0.0, 0.1],
        };
        let (ms, window) = (1_000_000i64, 10_000_000i64);
        let odom = (100 * ms, Ok(base));
        let got = base_at(Some(&odom), "/go2/odom", &root, 104 * ms, window).unwrap();
        assert_eq!((got.name.as_str(), got.body.as_str()), ("floating_base", "base"));
        assert_eq!(got.quaternion_wxyz, [h, 0.0, 0.0, h]);
        // MuJoCo's free joint: the linear velocity in the world (+y after the quarter turn).
        assert!((got.linear_velocity[0]).abs() < 1e-12 && (got.linear_velocity[1] - 0.5).abs() < 1e-12);
        assert_eq!(got.angular_velocity_local, [0.0, 0.0, 0.1]);
        let err = |newest: Option<&(i64, Result<BaseState, String>)>, at: i64| {
            let bad = base_at(newest, "/go2/odom", &root, at, window).unwrap_err();
            assert_eq!(bad.kind, BadKind::NoBase);
            bad.detail
        };
        assert!(err(None, 0).contains("no odometry on /go2/odom yet"));
        assert!(err(Some(&odom), 125 * ms).contains("stamped -25.0 ms from the joint state"));
        let refused = (100 * ms, Err("the orientation's norm is 2".to_string()));
        assert!(err(Some(&refused), 100 * ms).contains("odometry on /go2/odom: the orientation's norm is 2"));
    }

    #[test]
    fn the_safe_command_of_each_interface() {
        // Effort and velocity: zeros, from the start.
        assert_eq!(safe_command(CommandInterface::Effort, None, None, 3), Some(vec![0.0; 3]));
        assert_eq!(
            safe_command(CommandInterface::Velocity, None, Some(&[0.5, 0.2]), 2),
            Some(vec![0.0; 2])
        );
        // Position: the last measured positions; nothing before the first.
        assert_eq!(safe_command(CommandInterface::Position, None, None, 2), None);
        assert_eq!(
            safe_command(CommandInterface::Position, None, Some(&[0.5, -0.2]), 2),
            Some(vec![0.5, -0.2])
        );
        // The task file's safe_command, whatever the interface.
        for interface in [CommandInterface::Effort, CommandInterface::Velocity, CommandInterface::Position] {
            assert_eq!(
                safe_command(interface, Some(&[0.1, 0.2]), Some(&[0.5, -0.2]), 2),
                Some(vec![0.1, 0.2])
            );
        }
    }

    /// Commands as a test sees them.
    #[derive(Clone, Default)]
    struct Record(std::sync::Arc<std::sync::Mutex<Vec<Vec<f64>>>>);

    impl CommandSink for Record {
        fn publish(&self, values: Vec<f64>) -> bool {
            self.0.lock().unwrap().push(values);
            true
        }
        fn flush(&self, _: Duration) -> bool {
            true
        }
    }

    #[test]
    fn every_way_out_publishes_the_safe_command_once() {
        // The end of the loop (a signal, max_commands, an error returned).
        let record = Record::default();
        {
            let mut exit = SafeExit {
                out: record.clone(),
                safe: None,
            };
            exit.out.publish(vec![0.3, -1.0, 1.0]);
            exit.safe = Some(vec![0.0; 3]);
        }
        assert_eq!(*record.0.lock().unwrap(), [vec![0.3, -1.0, 1.0], vec![0.0; 3]]);

        // A panic in the loop: the guard publishes while the stack unwinds.
        let record = Record::default();
        let inner = record.clone();
        let result = std::panic::catch_unwind(move || {
            let mut exit = SafeExit { out: inner, safe: None };
            exit.out.publish(vec![0.3, -1.0, 1.0]);
            exit.safe = Some(vec![0.25, 0.5]);
            panic!("a bug in the loop");
        });
        assert!(result.is_err());
        assert_eq!(*record.0.lock().unwrap(), [vec![0.3, -1.0, 1.0], vec![0.25, 0.5]]);

        // Nothing to hold yet (a position interface before the first state): nothing sent.
        let record = Record::default();
        drop(SafeExit {
            out: record.clone(),
            safe: None,
        });
        assert!(record.0.lock().unwrap().is_empty());
    }

    #[test]
    fn the_safety_layer_bounds_rate_limits_and_keeps_an_envelope() {
        let period = Duration::from_millis(10);
        // A rate of 10 per second: 0.1 per tick of 10 ms.
        let mut s = Safety::new(&[-1.0, -1.0], &[1.0, 1.0], period, Some(10.0), Some(5.0));
        let (a, did) = s.filter(vec![2.0, -0.5]);
        assert_eq!(a, [1.0, -0.5]);
        assert_eq!(did, Interventions { clipped: true, rate_limited: false });
        let (a, did) = s.filter(vec![0.0, -0.45]);
        assert!((a[0] - 0.9).abs() < 1e-12 && (a[1] + 0.45).abs() < 1e-12, "{a:?}");
        assert_eq!(did, Interventions { clipped: false, rate_limited: true });
        // After a hold the next action starts afresh.
        s.held();
        assert_eq!(s.filter(vec![-1.0, 1.0]).0, [-1.0, 1.0]);
        // The envelope: the command joints' measured velocities.
        let joints = names(&["thigh_joint", "leg_joint"]);
        let mut msg = hopper_state();
        assert_eq!(s.envelope(&joints, &msg), None);
        msg.velocity[4] = -6.0;
        let why = s.envelope(&joints, &msg).unwrap();
        assert!(why.contains("leg_joint") && why.contains("velocity limit 5"), "{why}");
        // No limits configured: bounds only.
        let mut s = Safety::new(&[-1.0], &[1.0], period, None, None);
        assert_eq!(s.filter(vec![0.9]).0, [0.9]);
        assert_eq!(s.filter(vec![-0.9]).0, [-0.9]);
        assert_eq!(s.envelope(&joints, &msg), None);
    }

    #[test]
    fn conditions_change_by_case() {
        let nan = Condition::Bad(BadState::new(BadKind::NonFinite, "a"));
        let nan2 = Condition::Bad(BadState::new(BadKind::NonFinite, "b"));
        let missing = Condition::Bad(BadState::new(BadKind::MissingJoints, "a"));
        assert!(nan.same_case(&nan2));
        assert!(!nan.same_case(&missing));
        assert!(Condition::Stale(0.2).same_case(&Condition::Stale(0.3)));
        assert!(!Condition::Good.same_case(&nan));
    }
}
