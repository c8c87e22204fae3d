//! The simulator node: one [`liayn_env::Env`] on a transport, written once: on DDS it is
//! `liayn sim` ([`run`]), in the composed graph's in-process bus the same loop ([`serve`]).
//!
//! | topic (relative to the node's namespace) | type | QoS ([`QosKind`]) | |
//! |---|---|---|---|
//! | `joint_states` | `sensor_msgs/JointState` | `Monitor` (liayn_ros's `qos::state_stream`) | out, every step and reset |
//! | `odom` | `nav_msgs/Odometry` | `Monitor` | out, with each joint state, for a model with a floating base (a free root joint): its pose in `odom` and its twist in its own frame, as a state estimator publishes them |
//! | `/clock` | `rosgraph_msgs/Clock` | `Monitor` (`qos::clock`) | out, unless `publish_clock` is false |
//! | `step` | `liayn_msgs/EnvStep` | `Control` (`qos::control`) | out, every step and reset |
//! | `action` | `liayn_msgs/Action` | `Control` | in, lock-step mode |
//! | `reset` | `liayn_msgs/Reset` | `Control` | in |
//! | `commands` | `std_msgs/Float64MultiArray` | `Monitor` | in, `policy: commands` |
//! | `~/reset` (service) | `std_srvs/srv/Trigger` | rmw's service default | DDS: a reset, answered once the next episode has started |
//!
//! With `policy: none` the node runs in lock-step: it publishes a step and applies the
//! first action that answers it (same episode and step), then publishes the next step.
//! An action of the wrong length or with a non-finite value is logged (with the topic and
//! the problem) and dropped; the node keeps waiting. If no answer comes for
//! `resend_period` seconds the step (with its `joint_states` and `/clock`) is published
//! again, so an agent that joins late or restarts picks the loop up ([`log_resend`]: a
//! warning once a step has waited [`STALL_WARNING_S`] after earlier answers; shorter waits
//! are routine). With `policy: random` the node acts itself, uniformly
//! within the action bounds, and reads no `action` topic. With `policy: commands` it runs
//! free at `rate` (real time at 1, as a robot or mujoco_ros2_control would) and applies,
//! at each step, the newest command received on `commands`: a ros2_control forward
//! command controller's input, one value per joint of `command_joints` (its `joints`
//! parameter; empty: the task's actuators in order). Until the first command it applies
//! zeros; a command of the wrong length or with a non-finite value is refused and logged.
//!
//! An episode ends when the task terminates or reaches its horizon; that last step is
//! published with its flag, not answered, and the node resets at once (free-running with
//! `reset_on_end: false`, as a robot: the physics runs on, still flagged, until a reset
//! is asked on `reset` or `~/reset`). Simulated time
//! (`/clock` and every stamp) runs on across episodes: each episode starts one `dt` after
//! the previous one ended, so stamps strictly increase.

use std::time::{Duration, Instant};

use liayn_env::{Env, RewardTerms};
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::{Action, EnvStep, Reset};
use liayn_msgs::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3};
use liayn_msgs::nav_msgs::Odometry;
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_msgs::sensor_msgs::JointState;
use liayn_msgs::std_msgs::{Float64MultiArray, Header};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use liayn_ros::launch::NodeSetup;
use liayn_ros::node::LiveParams;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::shutdown::Shutdown;
use liayn_transport::{self as transport, PublishError, QosKind, Subscription, Transport};

/// What stops a simulator: its ROS side (DDS, parameters, signals) or its model.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Ros(#[from] liayn_ros::Error),
    #[error(transparent)]
    Env(#[from] liayn_env::EnvError),
}

impl From<ParamError> for SimError {
    fn from(e: ParamError) -> SimError {
        SimError::Ros(e.into())
    }
}

pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// The node's name before remapping.
pub const NODE_NAME: &str = "sim";
/// How long a simulator that reached its step or episode limit stays in the graph.
const FINAL_LINGER: Duration = Duration::from_secs(1);

/// How the node chooses actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// Lock-step: wait for an `Action` answering each step.
    None,
    /// Uniform random actions inside the node, no `action` topic.
    Random,
    /// Free-running at `rate`, applying the newest command of `commands`.
    Commands,
}

/// The node's parameters.
pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend([
        ParamDecl::new(
            "env",
            ParamValue::String("Hopper".into()),
            "environment (see `liayn envs`)",
        ),
        ParamDecl::new(
            "seed",
            ParamValue::Integer(0),
            "seed of the environment's reset noise and of policy random",
        ),
        ParamDecl::new(
            "policy",
            ParamValue::String("none".into()),
            "none: lock-step with an agent on `action`; random: uniform random actions; commands: \
             free-running at `rate`, applying the newest `commands` (std_msgs/Float64MultiArray)",
        ),
        ParamDecl::new(
            "episode_pause",
            ParamValue::Double(0.0),
            "policy random or commands: seconds between an episode's end and the next one's start \
             (wall clock; simulated time runs on as much, times `rate`), publishing nothing: a \
             robot being put back, and the gap that splits a recording into episodes",
        ),
        ParamDecl::new(
            "reset_on_end",
            ParamValue::Bool(true),
            "policy random or commands: start the next episode when one ends (false: the physics \
             runs on, as a fallen robot lies, until a reset is asked on `reset` or `~/reset`)",
        ),
        ParamDecl::new(
            "command_joints",
            ParamValue::StringArray(Vec::new()),
            "policy commands: the joints the entries of `commands` are for, in order (a forward \
             command controller's `joints`); empty: the task's actuators in order",
        ),
        ParamDecl::new(
            "max_steps",
            ParamValue::Integer(0),
            "stop after this many env steps (0: no limit)",
        ),
        ParamDecl::new(
            "max_episodes",
            ParamValue::Integer(0),
            "stop after this many finished episodes (0: no limit)",
        ),
        ParamDecl::new(
            "rate",
            ParamValue::Double(0.0),
            "real-time factor: 1.0 is real time, 0 as fast as possible (live: takes effect at \
             the next step)",
        )
        .live(liayn_ros::params::live::non_negative),
        ParamDecl::new(
            "resend_period",
            ParamValue::Double(1.0),
            "lock-step: seconds without an answer before the step is published again (0: never)",
        ),
        ParamDecl::new(
            "progress_period",
            ParamValue::Double(2.0),
            "seconds between progress lines (0: none)",
        ),
        ParamDecl::new(
            "wait_for_subscribers",
            ParamValue::Integer(1),
            "lock-step: publish the first step once `step` has this many subscribers (the agent, \
             a recorder, ...); above 1, half a second more for their side of discovery",
        ),
        ParamDecl::new(
            "publish_clock",
            ParamValue::Bool(true),
            "publish /clock (one simulator per graph should)",
        ),
    ]);
    d
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// The task, opened once (a task file read and checked) when the parameters were.
    pub task: liayn_env::TaskHandle,
    pub seed: u64,
    pub policy: Policy,
    /// `policy: commands`: the joints of the command entries (empty: the actuators in order).
    pub command_joints: Vec<String>,
    /// Free-running modes: wall-clock seconds of silence between episodes.
    pub episode_pause: f64,
    /// Free-running modes: false, an ended episode runs on until a reset is asked.
    pub reset_on_end: bool,
    pub max_steps: u64,
    pub max_episodes: u64,
    pub rate: f64,
    pub resend_period: f64,
    pub progress_period: f64,
    pub publish_clock: bool,
    pub wait_for_subscribers: usize,
}

impl SimConfig {
    pub fn from_params(p: &Params) -> Result<SimConfig, ParamError> {
        let task = liayn_env::TaskHandle::open(p.get_str("env")).map_err(|e| p.invalid("env", e.to_string()))?;
        let policy = match p.get_str("policy") {
            "none" => Policy::None,
            "random" => Policy::Random,
            "commands" => Policy::Commands,
            _ => return Err(p.invalid("policy", "must be `none`, `random` or `commands`")),
        };
        let non_negative = |key: &str| p.get_non_negative(key);
        if policy == Policy::Commands && p.get_f64("rate") <= 0.0 {
            return Err(p.invalid(
                "rate",
                "policy commands runs against the wall clock: give a real-time factor > 0 (1 is real time)",
            ));
        }
        Ok(SimConfig {
            task,
            seed: p.get_u64("seed")?,
            policy,
            command_joints: p.get_strings("command_joints").to_vec(),
            episode_pause: non_negative("episode_pause")?,
            reset_on_end: p.get_bool("reset_on_end"),
            max_steps: p.get_u64("max_steps")?,
            max_episodes: p.get_u64("max_episodes")?,
            rate: non_negative("rate")?,
            resend_period: non_negative("resend_period")?,
            progress_period: non_negative("progress_period")?,
            publish_clock: p.get_bool("publish_clock"),
            wait_for_subscribers: usize::try_from(p.get_u64("wait_for_subscribers")?)
                .map_err(|_| p.invalid("wait_for_subscribers", "too large"))?,
        })
    }
}

/// What a run did, for the final report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimSummary {
    /// Env steps taken.
    pub steps: u64,
    /// Episodes that ended by termination or truncation.
    pub episodes: u64,
    /// Episodes cut short by a `reset` request.
    pub resets: u64,
    /// Wall-clock seconds from the first published step to the end.
    pub seconds: f64,
    /// Task returns of the finished episodes, in order.
    pub returns: Vec<f64>,
    /// Actions refused (wrong length, non-finite) and stale answers dropped.
    pub rejected_actions: u64,
    pub stale_actions: u64,
    /// Actions refused because they answer a step this simulator has not published: another
    /// simulator publishes on the same step topic (two nodes of one name, say).
    pub foreign_actions: u64,
    /// Step messages published, re-sends of an unanswered step included (each with its
    /// `joint_states`): what a recorder of both topics should hold at the end.
    pub published: u64,
    /// `policy: commands`: commands received, refused (wrong length, non-finite), and steps
    /// taken with zeros before the first command.
    pub commands: u64,
    pub rejected_commands: u64,
    pub steps_before_first_command: u64,
}

impl SimSummary {
    pub fn steps_per_second(&self) -> f64 {
        if self.seconds > 0.0 {
            self.steps as f64 / self.seconds
        } else {
            0.0
        }
    }

    pub fn mean_return(&self, last: usize) -> Option<f64> {
        let tail = &self.returns[self.returns.len().saturating_sub(last)..];
        (!tail.is_empty()).then(|| tail.iter().sum::<f64>() / tail.len() as f64)
    }

    /// One line, `key=value` pairs, for people and for scripts (the benchmark reads it).
    pub fn line(&self) -> String {
        format!(
            "summary: steps={} episodes={} resets={} seconds={:.3} steps_per_s={:.1} \
             mean_return={} rejected_actions={} stale_actions={} foreign_actions={} commands={} \
             rejected_commands={} steps_before_first_command={} returns={}",
            self.steps,
            self.episodes,
            self.resets,
            self.seconds,
            self.steps_per_second(),
            self.mean_return(usize::MAX)
                .map_or("nan".to_owned(), |r| format!("{r:.3}")),
            self.rejected_actions,
            self.stale_actions,
            self.foreign_actions,
            self.commands,
            self.rejected_commands,
            self.steps_before_first_command,
            self.returns.iter().map(|r| format!("{r:.3}")).collect::<Vec<_>>().join(","),
        )
    }
}

/// The names of the reward terms in `EnvStep::reward_term_names`, in that order.
pub const REWARD_TERM_NAMES: [&str; 6] = [
    "forward",
    "healthy",
    "control_cost",
    "contact_cost",
    "balance_cost",
    "distance_cost",
];

fn reward_term_values(terms: &RewardTerms) -> Vec<f64> {
    // Destructured without `..`: a new term in liayn_env fails to compile here.
    let RewardTerms {
        forward,
        healthy,
        control_cost,
        contact_cost,
        balance_cost,
        distance_cost,
    } = *terms;
    vec![
        forward,
        healthy,
        control_cost,
        contact_cost,
        balance_cost,
        distance_cost,
    ]
}

/// Why an action cannot be applied.
fn action_problem(action: &[f64], act_dim: usize) -> Option<String> {
    if action.len() != act_dim {
        return Some(format!("expected {act_dim} values, got {}", action.len()));
    }
    action
        .iter()
        .position(|a| !a.is_finite())
        .map(|i| format!("data[{i}] is {}", action[i]))
}

/// A floating base's state as a state estimator publishes it: the pose of its body in
/// `odom` (the world), the twist in the body's own frame (ROS's convention for
/// `nav_msgs/Odometry`), no covariance (the simulator's state is exact). The orientation
/// is normalised: `qpos` may hold a reset's noisy quaternion, which MuJoCo normalises in use.
pub fn odometry_of(base: &liayn_env::FreeJointState, stamp: Time) -> Odometry {
    let norm = base.quaternion_wxyz.iter().map(|c| c * c).sum::<f64>().sqrt();
    let [w, x, y, z] = if norm > 0.0 { base.quaternion_wxyz.map(|c| c / norm) } else { [1.0, 0.0, 0.0, 0.0] };
    let [px, py, pz] = base.position;
    let [vx, vy, vz] = base.linear_velocity_local();
    let [ax, ay, az] = base.angular_velocity_local;
    Odometry {
        header: Header { stamp, frame_id: "odom".into() },
        child_frame_id: base.body.clone(),
        pose: PoseWithCovariance {
            pose: Pose { position: Point { x: px, y: py, z: pz }, orientation: Quaternion { x, y, z, w } },
            covariance: Default::default(),
        },
        twist: TwistWithCovariance {
            twist: Twist { linear: Vector3 { x: vx, y: vy, z: vz }, angular: Vector3 { x: ax, y: ay, z: az } },
            covariance: Default::default(),
        },
    }
}

/// Where a simulation's messages go: the node's publishers on its transport, or a test's
/// record of them.
pub trait SimOutputs {
    /// Monitoring (`/clock`): may be dropped for a slow reader.
    fn clock(&mut self, msg: Clock);
    /// Monitoring (`joint_states`): may be dropped for a slow reader.
    fn joint_state(&mut self, msg: JointState);
    /// Monitoring (`odom`, a floating base's): may be dropped for a slow reader.
    fn odometry(&mut self, msg: Odometry);
    /// Control (`step`): never dropped; an error ends the run.
    fn step(&mut self, msg: EnvStep) -> Result<()>;
}

/// The node's publishers on its transport.
struct Outputs {
    joint_states: transport::Publisher<JointState>,
    /// For a model with a floating base.
    odometry: Option<transport::Publisher<Odometry>>,
    clock: Option<transport::Publisher<Clock>>,
    step: transport::Publisher<EnvStep>,
    /// Monitoring samples dropped because a slow reader's window was full.
    dropped: u64,
    shutdown: Shutdown,
}

impl Outputs {
    fn open<T: Transport>(t: &mut T, publish_clock: bool, floating_base: bool, shutdown: &Shutdown) -> anyhow::Result<Outputs> {
        Ok(Outputs {
            joint_states: t.publisher::<JointState>("joint_states", QosKind::Monitor)?,
            odometry: if floating_base {
                Some(t.publisher::<Odometry>("odom", QosKind::Monitor)?)
            } else {
                None
            },
            clock: if publish_clock {
                Some(t.publisher::<Clock>("/clock", QosKind::Monitor)?)
            } else {
                None
            },
            step: t.publisher::<EnvStep>("step", QosKind::Control)?,
            dropped: 0,
            shutdown: shutdown.clone(),
        })
    }

    /// Done by its own limits: the last steps may still be on their way (a reliable writer
    /// resends until acknowledged, which needs the participant alive). Waits, up to
    /// [`FINAL_LINGER`] in all, until the readers have acknowledged the last step and joint
    /// state, so that a recorder gets the final episode whole.
    fn flush(&self) {
        let deadline = Instant::now() + FINAL_LINGER;
        self.step.flush(FINAL_LINGER);
        self.joint_states.flush(deadline.saturating_duration_since(Instant::now()));
        if let Some(odometry) = &self.odometry {
            odometry.flush(deadline.saturating_duration_since(Instant::now()));
        }
    }
}

/// Publishing a monitoring sample: dropping it is fine when a slow reader is behind.
fn monitor<M>(result: std::result::Result<(), PublishError<M>>, dropped: &mut u64) {
    match result {
        Ok(()) => {}
        Err(PublishError::Backpressure { .. }) => {
            *dropped += 1;
            if dropped.is_power_of_two() {
                tracing::debug!("{dropped} monitoring samples dropped for a slow reader");
            }
        }
        Err(e) => tracing::warn!("publishing a monitoring sample failed: {e}"),
    }
}

impl SimOutputs for Outputs {
    fn clock(&mut self, msg: Clock) {
        if let Some(clock) = &self.clock {
            monitor(clock.publish(msg), &mut self.dropped);
        }
    }

    fn joint_state(&mut self, msg: JointState) {
        monitor(self.joint_states.publish(msg), &mut self.dropped);
    }

    fn odometry(&mut self, msg: Odometry) {
        if let Some(odometry) = &self.odometry {
            monitor(odometry.publish(msg), &mut self.dropped);
        }
    }

    /// A control message is retried while a reader is behind, never dropped, and given
    /// up when the node is asked to stop.
    fn step(&mut self, msg: EnvStep) -> Result<()> {
        let mut msg = msg;
        let started = Instant::now();
        let mut warned = false;
        loop {
            match self.step.publish(msg) {
                Ok(()) => return Ok(()),
                Err(PublishError::Backpressure { .. }) if self.shutdown.requested() => return Ok(()),
                Err(PublishError::Backpressure { message, .. }) => {
                    if !warned && started.elapsed() >= Duration::from_secs(1) {
                        warned = true;
                        tracing::warn!("{}: a reliable reader has not acknowledged for 1 s", self.step.topic());
                    }
                    msg = message;
                }
                Err(e) => {
                    return Err(liayn_ros::Error::Publish {
                        topic: self.step.topic().to_owned(),
                        reason: e.to_string(),
                    }
                    .into())
                }
            }
        }
    }
}

/// Why [`Simulation::answer`] refused an action.
#[derive(Clone, Debug, PartialEq)]
pub enum Rejection {
    /// It answers a step already answered (a late or duplicated answer): dropped.
    Stale { got: (u32, u32), pending: (u32, u32) },
    /// It answers a step this simulator has not published yet: it was sent to another
    /// simulator on the same topic. Refused, worth a warning.
    Foreign { got: (u32, u32), pending: (u32, u32) },
    /// It answers the pending step but cannot be applied: an error.
    Invalid { pending: (u32, u32), problem: String },
}

/// How long a step may go unanswered, once the agent has answered before, until the
/// re-send is worth a warning. Shorter waits are routine in a training graph: a learner
/// that paces its workers holds the policy nodes while it evaluates (10 Hopper episodes
/// take about a second here).
pub const STALL_WARNING_S: f64 = 5.0;

/// How often a simulator waiting for its first agent says so.
const AGENT_WAIT_REPORT_EVERY: Duration = Duration::from_secs(10);

/// What a re-send of an unanswered step tells the user.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResendReport {
    /// No answer yet in this run: the agent is still starting (it waits for its first
    /// weights, say). One info line.
    Starting,
    /// A short wait after earlier answers (a pacing learner, a lost message): debug only.
    Routine,
    /// No answer for [`STALL_WARNING_S`] or more after earlier answers: the agent is
    /// stuck or gone. One warning per step.
    Stalled,
}

impl ResendReport {
    /// The report for a re-send `waited` seconds after the step was first published.
    pub fn of(answered_before: bool, waited: f64) -> Self {
        if !answered_before {
            ResendReport::Starting
        } else if waited >= STALL_WARNING_S {
            ResendReport::Stalled
        } else {
            ResendReport::Routine
        }
    }
}

/// Logs a re-send of the step `(episode, step)`, `waited` seconds after it was first
/// published, re-sent every `period` s. `reported` is the step's own flag: a step gets one
/// info or warning line at most (the routine lines before it are debug).
pub fn log_resend(
    answered_before: bool,
    topic: &str,
    period: f64,
    waited: f64,
    (episode, step): (u32, u32),
    reported: &mut bool,
) {
    if *reported {
        return;
    }
    match ResendReport::of(answered_before, waited) {
        ResendReport::Starting => {
            tracing::info!("waiting for an agent on {topic}; publishing episode {episode} step {step} again every {period:.1} s");
            *reported = true;
        }
        ResendReport::Routine => {
            tracing::debug!("no answer on {topic} for {waited:.1} s; publishing episode {episode} step {step} again");
        }
        ResendReport::Stalled => {
            tracing::warn!("no answer on {topic} for {waited:.1} s; publishing episode {episode} step {step} again every {period:.1} s");
            *reported = true;
        }
    }
}

impl Rejection {
    /// Whether this is an answer to a step already answered: after a re-send, every copy
    /// of the step is answered, and the later answers arrive once the step has moved on.
    /// Expected, counted, and logged at debug level only; an answer to a step not yet
    /// published, or to another episode's future, is a real problem (another agent, say).
    pub fn is_late_duplicate(&self) -> bool {
        matches!(self, Rejection::Stale { .. })
    }

    /// Logs a rejected action received on `topic` at the level it deserves.
    pub fn log(&self, topic: &str) {
        match self {
            r if r.is_late_duplicate() => tracing::debug!("{}", r.describe(topic)),
            r @ Rejection::Foreign { .. } => tracing::warn!("{}", r.describe(topic)),
            r => tracing::error!("{}", r.describe(topic)),
        }
    }

    /// The log line for an action received on `topic`.
    pub fn describe(&self, topic: &str) -> String {
        match self {
            Rejection::Stale { got, pending } => format!(
                "{topic}: dropped an action for episode {} step {}; waiting for episode {} step {}",
                got.0, got.1, pending.0, pending.1
            ),
            Rejection::Foreign { got, pending } => format!(
                "{topic}: refused an action for episode {} step {}, a step this simulator has not \
                 published (it waits for episode {} step {}): another simulator publishes on the \
                 same step topic; give each its own name or namespace",
                got.0, got.1, pending.0, pending.1
            ),
            Rejection::Invalid { pending, problem } => format!(
                "rejected action on {topic} (episode {}, step {}): {problem}; still waiting",
                pending.0, pending.1
            ),
        }
    }
}

/// The simulation state between steps: one env, its episodes, simulated time and the
/// summary, whatever carries the messages.
pub struct Simulation {
    env: Env,
    config: SimConfig,
    act_dim: usize,
    dt: f64,
    joint_names: Vec<String>,
    episode: u32,
    step: u32,
    episode_return: f64,
    /// Simulated seconds before the current episode.
    time_offset: f64,
    /// The last published step (re-sent in lock-step when unanswered).
    pending: EnvStep,
    summary: SimSummary,
    started: Option<Instant>,
    /// Where real-time pacing counts from: the start, or the last change of `rate`
    /// (wall clock, steps then).
    paced_from: Option<(Instant, u64)>,
    last_progress: (Instant, u64),
    /// Values of the live parameters (`rate`) set while running.
    live: LiveParams,
    /// An episode ended and the next starts after `episode_pause`.
    start_pending: bool,
    /// `reset_on_end` false: the episode ended and runs on until a reset.
    ended: bool,
    /// Refused actions are logged once a second with a count: a namesake simulator's
    /// agent sends one per step (22887 lines in 20 s, once).
    rejections_logged: liayn_ros::logging::RateLimit,
}

impl Simulation {
    pub fn new(config: SimConfig) -> Result<Simulation> {
        let env = Env::with_task(&config.task, config.seed)?;
        let spec = env.spec();
        let joint_names = env.joint_names().to_vec();
        let (n, p, v, e) = (
            joint_names.len(),
            env.joint_positions().len(),
            env.joint_velocities().len(),
            env.joint_efforts().len(),
        );
        if p != n || v != n || e != n {
            return Err(SimError::Env(liayn_env::EnvError::Model {
                env: spec.name,
                reason: format!("{n} joint names but {p} positions, {v} velocities, {e} efforts"),
            }));
        }
        Ok(Simulation {
            act_dim: spec.act_dim,
            dt: env.dt(),
            env,
            config,
            joint_names,
            episode: 0,
            step: 0,
            episode_return: 0.0,
            time_offset: 0.0,
            pending: EnvStep::default(),
            summary: SimSummary::default(),
            started: None,
            paced_from: None,
            last_progress: (Instant::now(), 0),
            live: LiveParams::default(),
            start_pending: false,
            ended: false,
            rejections_logged: liayn_ros::logging::RateLimit::new(Duration::from_secs(1)),
        })
    }

    /// Logs a refused action received on `topic` (see [`Rejection::log`]); a namesake's
    /// actions (one per step of the other simulator) at most once a second, with how many
    /// were held back. Invalid actions are each logged: each is its agent's bug.
    pub fn log_rejection(&mut self, rejection: &Rejection, topic: &str) {
        if !matches!(rejection, Rejection::Foreign { .. }) {
            return rejection.log(topic);
        }
        if let Some(held_back) = self.rejections_logged.allow(Instant::now()) {
            let more = if held_back > 0 {
                format!(" ({held_back} more refused since the last report)")
            } else {
                String::new()
            };
            tracing::warn!("{}{more}", rejection.describe(topic));
        }
    }

    /// Applies the live parameters set since the last step (`rate`: pacing goes on from
    /// this step at the new factor).
    pub fn apply_live_parameters(&mut self) {
        let live = self.live.clone();
        live.apply(|name, value| match (name, value) {
            ("rate", &ParamValue::Double(rate)) => {
                tracing::info!(
                    "parameter rate set: {} -> {rate} (from step {})",
                    self.config.rate,
                    self.summary.steps
                );
                self.config.rate = rate;
                self.pace_from_now();
                true
            }
            _ => false,
        });
    }

    fn now(&self) -> Time {
        Time::from_secs_f64(self.time_offset + self.env.sim_time())
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn summary(&self) -> &SimSummary {
        &self.summary
    }

    /// The last published step: the one an action must answer.
    pub fn pending(&self) -> &EnvStep {
        &self.pending
    }

    /// Whether the step or episode budget is spent.
    pub fn done(&self) -> bool {
        let c = &self.config;
        (c.max_steps > 0 && self.summary.steps >= c.max_steps)
            || (c.max_episodes > 0 && self.summary.episodes >= c.max_episodes)
    }

    /// Resets the env and publishes step 0 of the current episode index.
    pub fn start_episode(&mut self, out: &mut impl SimOutputs) -> Result<()> {
        let observation = self.env.reset();
        if let Some(dynamics) = self.env.dynamics() {
            // Domain randomisation: each episode's draw goes into the log beside it.
            tracing::info!("episode {} dynamics: {}", self.episode, dynamics.summary());
        }
        self.step = 0;
        self.episode_return = 0.0;
        let msg = EnvStep {
            header: Header::stamped(self.now()),
            episode: self.episode,
            step: 0,
            observation,
            action: Vec::new(),
            reward: 0.0,
            episode_return: 0.0,
            terminated: false,
            truncated: false,
            reward_term_names: REWARD_TERM_NAMES.iter().map(|s| (*s).to_owned()).collect(),
            reward_terms: vec![0.0; REWARD_TERM_NAMES.len()],
        };
        self.publish(out, msg)
    }

    /// Applies `action` (already checked), publishes the step, and on the episode's
    /// end starts the next one (unless the run is done).
    pub fn apply(&mut self, out: &mut impl SimOutputs, action: Vec<f64>) -> Result<()> {
        let step = self.env.step(&action)?;
        self.step += 1;
        self.episode_return += step.reward;
        self.summary.steps += 1;
        let msg = EnvStep {
            header: Header::stamped(self.now()),
            episode: self.episode,
            step: self.step,
            observation: step.obs,
            action,
            reward: step.reward,
            episode_return: self.episode_return,
            terminated: step.terminated,
            truncated: step.truncated,
            reward_term_names: REWARD_TERM_NAMES.iter().map(|s| (*s).to_owned()).collect(),
            reward_terms: reward_term_values(&step.terms),
        };
        let last = msg.is_last();
        self.publish(out, msg)?;
        if last && !self.config.reset_on_end && self.config.policy != Policy::None {
            // A robot's episode: it ended, the physics runs on until a reset is asked.
            if !std::mem::replace(&mut self.ended, true) {
                self.summary.episodes += 1;
                self.summary.returns.push(self.episode_return);
                tracing::info!("episode {} ended at step {}: running on until a reset", self.episode, self.step);
            }
        } else if last {
            self.summary.episodes += 1;
            self.summary.returns.push(self.episode_return);
            self.next_episode();
            if !self.done() {
                if self.config.episode_pause > 0.0 && self.config.policy != Policy::None {
                    self.start_pending = true;
                } else {
                    self.start_episode(out)?;
                }
            }
        }
        self.report_progress(false);
        Ok(())
    }

    /// Free-running modes with `episode_pause`: waits it out (simulated time runs on as
    /// much, times the real-time factor), then starts the next episode, paced from now.
    fn pause_then_start<T: Transport>(&mut self, t: &T, out: &mut impl SimOutputs) -> Result<()> {
        if !std::mem::take(&mut self.start_pending) {
            return Ok(());
        }
        let pause = self.config.episode_pause;
        t.idle(Duration::from_secs_f64(pause));
        self.time_offset += pause * if self.config.rate > 0.0 { self.config.rate } else { 1.0 };
        self.pace_from_now();
        self.start_episode(out)
    }

    fn next_episode(&mut self) {
        self.time_offset += self.env.sim_time() + self.dt;
        self.episode += 1;
    }

    /// Drops the episode in progress and starts the next (a `reset` request).
    pub fn reset(&mut self, out: &mut impl SimOutputs, request: &Reset) -> Result<()> {
        if request.reseed {
            self.env.reseed(request.seed);
        }
        self.summary.resets += 1;
        tracing::info!(
            "reset requested at episode {} step {}{}",
            self.episode,
            self.step,
            if request.reseed {
                format!(", reseeded with {}", request.seed)
            } else {
                String::new()
            }
        );
        // An episode that ended and ran on was counted when it ended.
        self.ended = false;
        self.next_episode();
        // The reset state, too, has a whole control period before the first step.
        self.pace_from_now();
        self.start_episode(out)
    }

    /// Publishes the pending step again (with its joint state and time): an agent that
    /// joined late or lost the first gets it.
    pub fn resend(&mut self, out: &mut impl SimOutputs) -> Result<()> {
        let msg = self.pending.clone();
        self.publish(out, msg)
    }

    fn publish(&mut self, out: &mut impl SimOutputs, msg: EnvStep) -> Result<()> {
        let stamp = msg.header.stamp;
        if self.config.publish_clock {
            out.clock(Clock { clock: stamp });
        }
        let joints = JointState {
            header: Header::stamped(stamp),
            name: self.joint_names.clone(),
            position: self.env.joint_positions(),
            velocity: self.env.joint_velocities(),
            effort: self.env.joint_efforts(),
        };
        out.joint_state(joints);
        if let Some(base) = self.env.free_joint() {
            out.odometry(odometry_of(&base, stamp));
        }
        self.summary.published += 1;
        self.pending = msg.clone();
        out.step(msg)?;
        if self.started.is_none() {
            let now = Instant::now();
            self.started = Some(now);
            self.last_progress = (now, self.summary.steps);
        }
        Ok(())
    }

    /// A progress line every `progress_period` seconds (now, if `force`).
    pub fn report_progress(&mut self, force: bool) {
        let period = self.config.progress_period;
        if period <= 0.0 && !force {
            return;
        }
        let (since, steps_then) = self.last_progress;
        let elapsed = since.elapsed().as_secs_f64();
        if !force && elapsed < period {
            return;
        }
        let s = &self.summary;
        let rate = (s.steps - steps_then) as f64 / elapsed.max(1e-9);
        let returns = match (s.returns.last(), s.mean_return(10)) {
            (Some(last), Some(mean)) => {
                format!(", last return {last:.1}, mean of the last 10 {mean:.1}")
            }
            _ => String::new(),
        };
        tracing::info!(
            "{}: {} steps ({rate:.0} steps/s), {} episodes{returns}",
            self.config.task.name(),
            s.steps,
            s.episodes
        );
        self.last_progress = (Instant::now(), s.steps);
    }

    /// When the next step is due if `rate` asks for real time: the wall clock caught up
    /// with the simulated time after that step (divided by the real-time factor). None: at
    /// once. Each published state so has one control period before the step that answers
    /// it, the first of an episode included: a controller's command for the reset state
    /// drives the first step, not the command it held at the end of the last episode.
    pub fn due(&self) -> Option<Instant> {
        let (Some(started), rate) = (self.started, self.config.rate) else {
            return None;
        };
        if rate <= 0.0 {
            return None;
        }
        let (from, steps_then) = self.paced_from.unwrap_or((started, 0));
        let sim_elapsed = (self.summary.steps.saturating_sub(steps_then) + 1) as f64 * self.dt;
        Some(from + Duration::from_secs_f64(sim_elapsed / rate)).filter(|due| *due > Instant::now())
    }

    /// Real-time pacing counts from now (an episode starts, after its pause or a reset;
    /// `rate` changed).
    fn pace_from_now(&mut self) {
        self.paced_from = Some((Instant::now(), self.summary.steps));
    }

    /// Applies the live parameters, then waits until the next step is due ([`Self::due`]).
    fn throttle<T: Transport>(&mut self, t: &T) {
        self.apply_live_parameters();
        if let Some(due) = self.due() {
            t.idle(due.saturating_duration_since(Instant::now()));
        }
    }

    /// Whether `action` answers the pending step and can be applied: it names the pending
    /// `(episode, step)` and has the right length and finite values. A refusal is counted
    /// (stale or rejected) and says why; the step stays pending.
    pub fn answer(&mut self, action: &Action) -> std::result::Result<(), Rejection> {
        let (episode, step) = (self.pending.episode, self.pending.step);
        let got = (action.episode, action.step);
        if got > (episode, step) {
            self.summary.foreign_actions += 1;
            return Err(Rejection::Foreign {
                got,
                pending: (episode, step),
            });
        }
        if got < (episode, step) {
            self.summary.stale_actions += 1;
            return Err(Rejection::Stale {
                got,
                pending: (episode, step),
            });
        }
        match action_problem(&action.data, self.act_dim) {
            None => Ok(()),
            Some(problem) => {
                self.summary.rejected_actions += 1;
                Err(Rejection::Invalid {
                    pending: (episode, step),
                    problem,
                })
            }
        }
    }

    pub fn finish(mut self) -> SimSummary {
        if let Some(started) = self.started {
            self.summary.seconds = started.elapsed().as_secs_f64();
        }
        self.summary
    }
}

/// How often lock-step looks at `reset` and the shutdown flag while it waits for an action.
const POLL: Duration = Duration::from_millis(50);

/// Runs the simulator node on DDS until its step or episode budget is spent or a signal
/// asks it to stop.
pub fn run(setup: NodeSetup) -> anyhow::Result<SimSummary> {
    let config = SimConfig::from_params(&setup.params)?;
    let what = format!("env {}, seed {}, policy {:?}", config.task.name(), config.seed, config.policy);
    crate::on_dds(&setup, NODE_NAME, &what, |t| serve(t, config, &setup.shutdown))
}

/// The simulator's loop on any transport (DDS, or the composed graph's in-process bus):
/// lock-step with an agent (`policy: none`), or free-running (`random`, `commands`), until
/// its step or episode budget is spent or `shutdown` is requested.
pub fn serve<T: Transport>(t: &mut T, config: SimConfig, shutdown: &Shutdown) -> anyhow::Result<SimSummary> {
    let mut sim = Simulation::new(config)?;
    sim.live = t.live_parameters().unwrap_or_default();
    let floating_base = sim.env.free_joint().is_some();
    let mut out = Outputs::open(t, sim.config.publish_clock, floating_base, shutdown)?;
    let mut resets = ResetInputs::open(t)?;
    match &out.odometry {
        Some(odometry) => tracing::info!(
            "{NODE_NAME}: publishing {}, {} and {} (the floating base)",
            out.step.topic(),
            out.joint_states.topic(),
            odometry.topic()
        ),
        None => tracing::info!("{NODE_NAME}: publishing {} and {}", out.step.topic(), out.joint_states.topic()),
    }
    let finished = match sim.config.policy {
        Policy::None => {
            let mut actions = t.subscription::<Action>("action", QosKind::Control)?;
            lock_step(t, &mut sim, &mut out, &mut actions, &mut resets, shutdown)
        }
        Policy::Random => free_run(t, &mut sim, &mut out, &mut resets, None, shutdown),
        Policy::Commands => {
            let layout = liayn_env::CommandLayout::new(&sim.env, &sim.config.command_joints).map_err(|problem| {
                anyhow::anyhow!("parameter `command_joints` ({:?}): {problem}", sim.config.command_joints)
            })?;
            let mut commands = t.subscription::<Float64MultiArray>("commands", QosKind::Monitor)?;
            tracing::info!(
                "free-running at rate {}, applying the newest command of {}",
                sim.config.rate,
                commands.topic()
            );
            free_run(t, &mut sim, &mut out, &mut resets, Some((&mut commands, &layout)), shutdown)
        }
    };
    if finished.is_ok() && !shutdown.requested() {
        out.flush();
    }
    if out.dropped > 0 {
        tracing::info!("{} monitoring samples dropped for slow readers", out.dropped);
    }
    sim.report_progress(true);
    finished.map(|()| sim.finish())
}

/// Where resets come from: the `reset` topic, and the `~/reset` service (DDS).
struct ResetInputs {
    topic: Subscription<Reset>,
    service: Option<liayn_ros::service::TriggerServer>,
}

impl ResetInputs {
    fn open<T: Transport>(t: &mut T) -> anyhow::Result<ResetInputs> {
        Ok(ResetInputs {
            topic: t.subscription::<Reset>("reset", QosKind::Control)?,
            service: t.trigger_service("~/reset")?,
        })
    }
}

/// Takes every reset waiting, the service's calls first (each answered once its episode
/// has started, with the episode's index); true if any restarted the episode.
fn take_resets(sim: &mut Simulation, out: &mut Outputs, resets: &mut ResetInputs) -> anyhow::Result<bool> {
    let mut any = false;
    if let Some(service) = &resets.service {
        let mut failed = None;
        any |= service.answer_calls(|| match sim.reset(out, &Reset::default()) {
            Ok(()) => (true, format!("episode {} started", sim.pending().episode)),
            Err(e) => {
                let line = e.to_string();
                failed = Some(e);
                (false, line)
            }
        }) > 0;
        if let Some(e) = failed {
            return Err(e.into());
        }
    }
    let resets = &mut resets.topic;
    loop {
        match resets.try_recv() {
            Ok(Some(request)) => {
                sim.reset(out, &request)?;
                any = true;
            }
            Ok(None) => return Ok(any),
            Err(e) => {
                tracing::error!("{}: {e}", resets.topic());
                return Ok(any);
            }
        }
    }
}

/// Waits until `wanted` readers (at least one: the agent) are matched on `step`, saying
/// every [`AGENT_WAIT_REPORT_EVERY`] what it waits for: a simulator waits for its agent as
/// long as it takes, as a robot does for its controller. False if asked to stop first.
fn wait_for_agent<T: Transport>(t: &T, out: &Outputs, wanted: usize, action_topic: &str, shutdown: &Shutdown) -> bool {
    let since = Instant::now();
    let mut report = since + AGENT_WAIT_REPORT_EVERY;
    while out.step.subscription_count() < wanted.max(1) {
        if shutdown.requested() {
            return false;
        }
        if Instant::now() >= report {
            report += AGENT_WAIT_REPORT_EVERY;
            let readers = match wanted {
                0 | 1 => "a subscriber".to_owned(),
                n => format!("{n} subscribers"),
            };
            tracing::info!(
                "lock-step: still no agent after {:.0} s: waiting for {readers} of {} (and a publisher on {action_topic})",
                since.elapsed().as_secs_f64(),
                out.step.topic(),
            );
        }
        t.idle(Duration::from_millis(20));
    }
    if wanted > 1 {
        // Everyone who must see the first step (a recorder besides the agent): the re-send
        // would reach them later, but a recording should start at step 0. Matching is
        // one-sided: our writer has seen their readers, they may not yet have seen our
        // writer and would drop what comes first.
        t.idle(Duration::from_millis(500));
    }
    !shutdown.requested()
}

/// Lock-step: publish a step, apply the first action that answers it, publish the next.
/// A stale answer or a bad action is logged and dropped; an unanswered step is published
/// again (with its joint state and time) after `resend_period` seconds, so an agent that
/// joins late or restarts picks the loop up.
fn lock_step<T: Transport>(
    t: &T,
    sim: &mut Simulation,
    out: &mut Outputs,
    actions: &mut Subscription<Action>,
    resets: &mut ResetInputs,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let action_topic = actions.topic().to_owned();
    tracing::info!("lock-step: waiting for an agent on {action_topic}");
    if !wait_for_agent(t, out, sim.config.wait_for_subscribers, &action_topic, shutdown) {
        return Ok(());
    }
    let resend_period = Duration::from_secs_f64(sim.config.resend_period);
    sim.start_episode(out)?;
    let mut answered = false;
    'run: while !sim.done() {
        let mut since = Instant::now();
        let mut published = since;
        let mut reported = false;
        let action = loop {
            if shutdown.requested() {
                break 'run;
            }
            if take_resets(sim, out, resets)? {
                since = Instant::now();
                (published, reported) = (since, false);
            }
            let msg = match actions.recv_timeout(POLL) {
                Ok(Some(msg)) => msg,
                Ok(None) => {
                    if !resend_period.is_zero() && since.elapsed() >= resend_period {
                        let p = sim.pending();
                        log_resend(answered, &action_topic, resend_period.as_secs_f64(),
                            published.elapsed().as_secs_f64(), (p.episode, p.step), &mut reported);
                        sim.resend(out)?;
                        since = Instant::now();
                    }
                    continue;
                }
                Err(e) => {
                    tracing::error!("{action_topic}: {e}");
                    continue;
                }
            };
            match sim.answer(&msg) {
                Ok(()) => {
                    answered = true;
                    break msg.data;
                }
                Err(r) => sim.log_rejection(&r, &action_topic),
            }
        };
        sim.throttle(t);
        sim.apply(out, action)?;
    }
    Ok(())
}

/// Free-running: at `rate` (real time at 1; as fast as it goes at 0), a uniform random
/// action (`policy: random`) or the newest command received, held (`policy: commands`;
/// zeros until the first).
fn free_run<T: Transport>(
    t: &T,
    sim: &mut Simulation,
    out: &mut Outputs,
    resets: &mut ResetInputs,
    mut commands: Option<(&mut Subscription<Float64MultiArray>, &liayn_env::CommandLayout)>,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let mut rng = StdRng::seed_from_u64(sim.config.seed);
    let (low, high) = (sim.env.action_low().to_vec(), sim.env.action_high().to_vec());
    let mut held: Option<Vec<f64>> = None;
    let mut commanders = 0;
    sim.start_episode(out)?;
    while !sim.done() && !shutdown.requested() {
        take_resets(sim, out, resets)?;
        sim.throttle(t);
        if let Some((sub, _)) = &commands {
            // Discovery changes slowly: a look every 50 steps.
            if sim.summary.steps % 50 == 0 {
                let now = sub.publisher_count();
                if let Some(warning) = commanders_changed(commanders, now, sub.topic()) {
                    tracing::warn!("{warning}");
                }
                commanders = now;
            }
        }
        let action = match &mut commands {
            None => low
                .iter()
                .zip(&high)
                .map(|(lo, hi)| rng.random_range(*lo..=*hi))
                .collect(),
            Some((sub, layout)) => {
                take_commands(sim, sub, layout, &mut held);
                match &held {
                    // The held target, as the step towards it from here (a delta action).
                    Some(command) => sim.env.action_of_command(command),
                    // The zero action: zero commands, or for a delta action holding still.
                    None => {
                        sim.summary.steps_before_first_command += 1;
                        vec![0.0; low.len()]
                    }
                }
            }
        };
        sim.apply(out, action)?;
        sim.pause_then_start(t, out)?;
    }
    Ok(())
}

/// A warning when the publishers on the command topic become more than one: each step
/// applies the newest command of any of them, so two controllers (or two deploy nodes on
/// one ROS domain and namespace) fight over the robot.
fn commanders_changed(before: usize, now: usize, topic: &str) -> Option<String> {
    (now > 1 && now != before).then(|| {
        format!(
            "{now} publishers on {topic}: each step applies the newest command of any of them \
             (a second controller, or another one's on this ROS domain and namespace?)"
        )
    })
}

/// Takes the commands received since the last step; the newest valid one is held (one
/// value per action entry, as the actuators take it).
fn take_commands(
    sim: &mut Simulation,
    sub: &mut Subscription<Float64MultiArray>,
    layout: &liayn_env::CommandLayout,
    held: &mut Option<Vec<f64>>,
) {
    loop {
        let command = match sub.try_recv() {
            Ok(Some(command)) => command,
            Ok(None) => return,
            Err(e) => {
                tracing::error!("{}: {e}", sub.topic());
                return;
            }
        };
        sim.summary.commands += 1;
        match layout.action_of(&command.data) {
            Ok(command) => *held = Some(command),
            Err(problem) => {
                sim.summary.rejected_commands += 1;
                if sim.summary.rejected_commands.is_power_of_two() {
                    tracing::error!(
                        "refused a command on {}: {problem} ({} refused so far)",
                        sub.topic(),
                        sim.summary.rejected_commands
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_ros::ros_args::split_ros_args;

    #[test]
    fn a_resend_warns_only_once_the_agent_has_answered_and_then_stalled() {
        assert_eq!(ResendReport::of(false, 30.0), ResendReport::Starting);
        // A pacing learner's evaluation: a second or two, debug only.
        assert_eq!(ResendReport::of(true, 1.0), ResendReport::Routine);
        assert_eq!(ResendReport::of(true, STALL_WARNING_S - 0.1), ResendReport::Routine);
        assert_eq!(ResendReport::of(true, STALL_WARNING_S), ResendReport::Stalled);
    }

    #[test]
    fn more_than_one_commander_is_warned_of_at_each_change() {
        assert_eq!(commanders_changed(0, 1, "/go2/commands"), None);
        let two = commanders_changed(1, 2, "/go2/commands").unwrap();
        assert!(two.starts_with("2 publishers on /go2/commands"), "{two}");
        assert_eq!(commanders_changed(2, 2, "/go2/commands"), None, "once per change");
        assert!(commanders_changed(2, 3, "/go2/commands").is_some());
        assert_eq!(commanders_changed(3, 1, "/go2/commands"), None);
    }

    #[test]
    fn a_stalled_step_is_reported_once() {
        let mut reported = false;
        log_resend(true, "/w0/action", 1.0, 1.0, (3, 7), &mut reported);
        assert!(!reported, "a routine re-send is not the step's report");
        log_resend(true, "/w0/action", 1.0, 6.0, (3, 7), &mut reported);
        assert!(reported);
    }

    fn config(extra: &str) -> Result<SimConfig, ParamError> {
        let (_, ros) = split_ros_args(format!("--ros-args {extra}").split_whitespace()).unwrap();
        let p = Params::resolve("/sim", "sim", declarations(), &ros, &[])?;
        SimConfig::from_params(&p)
    }

    #[test]
    fn parameters_are_checked_with_the_key_named() {
        let c = config("").unwrap();
        assert_eq!(c.task.name(), "Hopper");
        assert_eq!(c.policy, Policy::None);
        let c = config("-p env:=Walker2d-v3 -p policy:=random -p rate:=1").unwrap();
        assert_eq!(c.task.name(), "Walker2d");
        assert_eq!(c.policy, Policy::Random);
        assert_eq!(c.rate, 1.0);
        for (args, key) in [
            ("-p env:=Hopperr", "`env`"),
            ("-p policy:=greedy", "`policy`"),
            ("-p rate:=-1.0", "`rate`"),
            ("-p seed:=-3", "`seed`"),
            ("-p max_steps:=-1", "`max_steps`"),
        ] {
            let err = config(args).unwrap_err().to_string();
            assert!(
                err.contains(key) && err.contains("command line"),
                "{args}: {err}"
            );
        }
    }

    #[test]
    fn action_problems_are_named() {
        assert_eq!(action_problem(&[0.0, 0.1, 0.2], 3), None);
        assert_eq!(
            action_problem(&[0.0, 0.1], 3).as_deref(),
            Some("expected 3 values, got 2")
        );
        assert_eq!(
            action_problem(&[0.0, f64::NAN, 0.2], 3).as_deref(),
            Some("data[1] is NaN")
        );
        assert_eq!(
            action_problem(&[f64::INFINITY, 0.0, 0.2], 3).as_deref(),
            Some("data[0] is inf")
        );
    }

    #[test]
    fn episodes_advance_time_and_carry_transitions() {
        // The simulation bookkeeping without DDS: drive it through an episode end.
        let mut sim = Simulation::new(config("-p env:=Hopper").unwrap()).unwrap();
        let t0 = sim.now();
        sim.env.reset();
        let step = sim.env.step(&[0.0; 3]).unwrap();
        assert!(sim.now() > t0);
        assert_eq!(
            reward_term_values(&step.terms).len(),
            REWARD_TERM_NAMES.len()
        );
        let before = sim.now().as_secs_f64();
        sim.next_episode();
        sim.env.reset();
        let after = sim.now().as_secs_f64();
        assert!(
            (after - before - sim.dt).abs() < 1e-9,
            "{before} -> {after}"
        );
        assert_eq!(sim.episode, 1);
    }

    /// The step that answers a state is due one control period after it (divided by the
    /// real-time factor), at the start of the run and of an episode after its pause: else
    /// the first step of each episode took the command held from the last.
    #[test]
    fn each_state_has_one_control_period_before_the_step_that_answers_it() {
        let mut sim = Simulation::new(config("-p env:=Hopper -p rate:=0.01").unwrap()).unwrap();
        let period = Duration::from_secs_f64(sim.dt / 0.01);
        let mut out = Recorded::default();
        sim.start_episode(&mut out).unwrap();
        let published = Instant::now();
        let due = sim.due().expect("the first step waits for its command");
        assert!(due + Duration::from_millis(50) > published + period, "{:?} early", published + period - due);
        assert!(due <= published + period);
        sim.apply(&mut out, vec![0.0; 3]).unwrap();
        let next = sim.due().unwrap();
        assert!((next - due).abs_diff(period) < Duration::from_micros(10), "{:?} between steps", next - due);
        // An episode starting after its pause (`pause_then_start`) is paced from then.
        sim.pace_from_now();
        sim.start_episode(&mut out).unwrap();
        let published = Instant::now();
        let due = sim.due().expect("the reset state waits for its command");
        assert!(due + Duration::from_millis(50) > published + period && due <= published + period);
        // And one asked for mid-episode (`reset`, `~/reset`: `liayn robot`'s resets).
        sim.apply(&mut out, vec![0.0; 3]).unwrap();
        sim.reset(&mut out, &Reset::default()).unwrap();
        let published = Instant::now();
        let due = sim.due().expect("the reset state waits for its command");
        assert!(due + Duration::from_millis(50) > published + period && due <= published + period);
    }

    /// What a simulation published, in order.
    #[derive(Default)]
    struct Recorded {
        clocks: Vec<Clock>,
        joint_states: Vec<JointState>,
        odometry: Vec<Odometry>,
        steps: Vec<EnvStep>,
    }

    impl SimOutputs for Recorded {
        fn clock(&mut self, msg: Clock) {
            self.clocks.push(msg);
        }
        fn joint_state(&mut self, msg: JointState) {
            self.joint_states.push(msg);
        }
        fn odometry(&mut self, msg: Odometry) {
            self.odometry.push(msg);
        }
        fn step(&mut self, msg: EnvStep) -> Result<()> {
            self.steps.push(msg);
            Ok(())
        }
    }

    #[test]
    fn a_simulation_publishes_every_step_with_its_joints_and_clock_and_starts_the_next_episode() {
        let mut sim = Simulation::new(config("-p env:=InvertedDoublePendulum -p max_episodes:=2").unwrap()).unwrap();
        let mut out = Recorded::default();
        sim.start_episode(&mut out).unwrap();
        // A large push tips the pendulum over within a few steps.
        while !sim.done() {
            let (episode, step) = (sim.pending().episode, sim.pending().step);
            assert_eq!((episode, step), (out.steps.last().unwrap().episode, out.steps.last().unwrap().step));
            let action = |episode, step, data: f64| Action { episode, step, data: vec![data], ..Default::default() };
            assert_eq!(
                sim.answer(&action(episode, step, f64::NAN)),
                Err(Rejection::Invalid { pending: (episode, step), problem: "data[0] is NaN".to_owned() })
            );
            assert_eq!(
                sim.answer(&action(episode, step + 1, 1.0)),
                Err(Rejection::Foreign { got: (episode, step + 1), pending: (episode, step) })
            );
            if step > 0 {
                assert_eq!(
                    sim.answer(&action(episode, step - 1, 1.0)),
                    Err(Rejection::Stale { got: (episode, step - 1), pending: (episode, step) })
                );
            }
            sim.answer(&action(episode, step, 1.0)).unwrap();
            sim.apply(&mut out, vec![1.0]).unwrap();
        }
        let summary = sim.finish();
        assert_eq!(summary.episodes, 2);
        assert_eq!((summary.rejected_actions, summary.foreign_actions), (summary.steps, summary.steps));
        assert_eq!(summary.stale_actions, summary.steps - 2);
        // An answer to a step already answered (after a re-send) is expected; one ahead of
        // the pending step is not.
        assert!(Rejection::Stale { got: (0, 2), pending: (0, 3) }.is_late_duplicate());
        assert!(Rejection::Stale { got: (0, 9), pending: (1, 0) }.is_late_duplicate());
        assert!(!Rejection::Foreign { got: (0, 4), pending: (0, 3) }.is_late_duplicate());
        assert_eq!(
            Rejection::Invalid { pending: (0, 3), problem: "data[0] is NaN".into() }.describe("/action"),
            "rejected action on /action (episode 0, step 3): data[0] is NaN; still waiting"
        );
        // Every step message has its joint state and clock at the same stamp, and stamps
        // strictly increase across the episodes.
        assert_eq!(out.steps.len() as u64, summary.published);
        assert_eq!(out.joint_states.len(), out.steps.len());
        assert_eq!(out.clocks.len(), out.steps.len());
        for (i, step) in out.steps.iter().enumerate() {
            assert_eq!(out.joint_states[i].header.stamp, step.header.stamp);
            assert_eq!(out.clocks[i].clock, step.header.stamp);
            if i > 0 {
                assert!(step.header.stamp.as_secs_f64() > out.steps[i - 1].header.stamp.as_secs_f64());
            }
        }
        let last_of_first = out.steps.iter().position(|s| s.is_last()).unwrap();
        assert_eq!((out.steps[last_of_first + 1].episode, out.steps[last_of_first + 1].step), (1, 0));
        assert!(out.steps.last().unwrap().is_last());
        assert_eq!(summary.returns.len(), 2);
        assert_eq!(summary.returns[0], out.steps[last_of_first].episode_return);
        assert!(out.odometry.is_empty(), "the pendulum has no floating base");
    }

    /// A floating base (Ant's free root) goes out on `odom` with each joint state, at its
    /// stamp: its pose in the world, its twist in its own frame.
    #[test]
    fn a_floating_base_is_published_as_odometry_with_each_joint_state() {
        let mut sim = Simulation::new(config("-p env:=AntZeroContacts -p max_episodes:=1").unwrap()).unwrap();
        let mut out = Recorded::default();
        sim.start_episode(&mut out).unwrap();
        for k in 0..10 {
            let (episode, step) = (sim.pending().episode, sim.pending().step);
            let a: Vec<f64> = (0..8).map(|j| ((k * 8 + j) as f64).sin()).collect();
            sim.answer(&Action { episode, step, data: a.clone(), ..Default::default() }).unwrap();
            sim.apply(&mut out, a).unwrap();
        }
        assert_eq!(out.odometry.len(), out.joint_states.len());
        for (o, j) in out.odometry.iter().zip(&out.joint_states) {
            assert_eq!(o.header.stamp, j.header.stamp);
            assert_eq!((o.header.frame_id.as_str(), o.child_frame_id.as_str()), ("odom", "torso"));
        }
        let base = sim.env.free_joint().unwrap();
        let last = out.odometry.last().unwrap();
        let p = &last.pose.pose;
        assert_eq!([p.position.x, p.position.y, p.position.z], base.position);
        let n = base.quaternion_wxyz.iter().map(|c| c * c).sum::<f64>().sqrt();
        for (got, want) in [p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z].iter().zip(base.quaternion_wxyz) {
            assert!((got - want / n).abs() < 1e-15);
        }
        let t = &last.twist.twist;
        assert_eq!([t.linear.x, t.linear.y, t.linear.z], base.linear_velocity_local());
        assert_eq!([t.angular.x, t.angular.y, t.angular.z], base.angular_velocity_local);
    }

    // The loop on the composed graph's in-process bus.
    use liayn_ros::launch::NodeSetup;
    use liayn_ros::params::ParamValue;
    use liayn_ros::ros_args::RosArgs;
    use liayn_transport::{Bus, InProcess};

    fn sim_config(extra: &[(&'static str, ParamValue)]) -> (NodeSetup, SimConfig) {
        let mut flags = vec![("env", "test", ParamValue::String("InvertedDoublePendulum".into()))];
        flags.extend(extra.iter().map(|(k, v)| (*k, "test", v.clone())));
        let setup = NodeSetup::new(
            NODE_NAME,
            declarations(),
            RosArgs::default(),
            &flags,
        )
        .unwrap();
        let config = SimConfig::from_params(&setup.params).unwrap();
        (setup, config)
    }

    #[test]
    fn lock_step_on_the_bus_answers_each_step_drops_stale_and_bad_actions_and_resends() {
        let bus = Bus::new();
        let (setup, config) = sim_config(&[
            ("max_episodes", ParamValue::Integer(1)),
            ("resend_period", ParamValue::Double(0.2)),
        ]);
        let mut t = InProcess::for_setup(bus.clone(), &setup);
        let shutdown = setup.shutdown.clone();
        let sim = std::thread::spawn(move || serve(&mut t, config, &shutdown));

        let (agent_setup, _) = sim_config(&[]);
        let mut agent = InProcess::for_setup(bus, &agent_setup);
        let mut steps = agent.subscription::<EnvStep>("step", QosKind::Control).unwrap();
        let actions = agent.publisher::<Action>("action", QosKind::Control).unwrap();
        let next = |steps: &mut liayn_transport::Subscription<EnvStep>| loop {
            if let Some(s) = steps.recv_timeout(Duration::from_secs(5)).unwrap() {
                break s;
            }
            panic!("no step within 5 s");
        };
        let first = next(&mut steps);
        assert_eq!((first.episode, first.step), (0, 0));
        // Unanswered: the same step comes again.
        let again = next(&mut steps);
        assert_eq!(again, first);
        let answer = |step: &EnvStep, data: Vec<f64>| Action {
            episode: step.episode,
            step: step.step,
            data,
            ..Action::default()
        };
        actions.publish(answer(&EnvStep { step: 7, ..first.clone() }, vec![0.0])).unwrap();
        actions.publish(answer(&first, vec![f64::NAN])).unwrap();
        actions.publish(answer(&first, vec![0.0, 0.0])).unwrap();
        let mut step = first;
        let mut seen = 1;
        loop {
            actions.publish(answer(&step, vec![1.0])).unwrap();
            // Re-sends of the step just answered are skipped, not answered twice.
            let next_step = loop {
                let s = next(&mut steps);
                if s != step {
                    break s;
                }
            };
            assert_eq!(next_step.step, step.step + 1);
            step = next_step;
            seen += 1;
            if step.is_last() {
                break;
            }
        }
        let summary = sim.join().unwrap().unwrap();
        assert_eq!(summary.episodes, 1);
        assert_eq!(summary.steps + 1, seen);
        assert_eq!((summary.foreign_actions, summary.stale_actions), (1, 0));
        assert_eq!(summary.rejected_actions, 2);
        assert!(summary.published >= seen + 1, "{summary:?}");
    }
}
