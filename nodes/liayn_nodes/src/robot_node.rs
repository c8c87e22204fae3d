//! The robot worker: SAM's rollout worker on a robot, in real time (`liayn robot`).
//!
//! | topic / service | type | QoS kind | |
//! |---|---|---|---|
//! | `joint_states`, `commands`, `/diagnostics` | see [`crate::control_loop`] | | the robot's states in, commands out, at the control rate |
//! | `/transitions` | `liayn_msgs/TransitionBatch` | Stream | out, to the learner, as a policy node's, with each row's state-to-command latency |
//! | `/weights/actor` | `liayn_msgs/Weights` | Latest | in, the newest actor ([`crate::explorer`]) |
//! | `estop` | `std_msgs/Bool` | Events (volatile: any publisher matches) | in: `true` stops the policy's commands (the safe command holds), `false` releases |
//! | `reset_done` | `std_msgs/Bool` | Events | in, `reset: operator`: the operator says the robot is back at its start |
//! | `teleop` | `std_msgs/Float64MultiArray` | Events | in: a human's commands (a joystick node), in `command_joints` order; while fresh they override the policy |
//! | `/transitions/demonstrations` | `liayn_msgs/TransitionBatch` | Stream | out: the transitions a human's command acted at, for D's demonstrations |
//! | `reset_service` (a service client) | `std_srvs/srv/Trigger` | rmw's default | out, `reset: service`: the robot's reset (`liayn sim`'s `~/reset`) |
//!
//! It is the control loop of `liayn deploy` with a learning brain: at each tick the newest
//! joint state becomes the task's observation, the explorer acts on it (the newest actor
//! plus parameter and OU noise, each entry within `noise_bound` of the clean actor's), and
//! the safety layer bounds what goes out. The robot does not wait for anyone: states
//! stream at its rate, and a transition `(s, a, s')` is the observation of one tick, the
//! command *actually sent* at it, and the observation of the next. Every `rollout_len`
//! env steps and at each episode's end the transitions go to the learner as one batch,
//! exactly as a policy node's; the learner, its replays and D are unchanged. Unlike a
//! policy node it never waits for the learner (a robot cannot): if the learner falls
//! behind, it owes iterations and the actor it sends is older (see docs/robot_learning.md).
//!
//! **Episodes.** An episode ends when the task's termination rule holds at a state (a
//! fall: a terminal transition), at `max_episode_steps` (the task's horizon by default: a
//! truncation), or when the loop cannot go on with it (stale or bad states, the envelope,
//! an e-stop: a truncation at the last complete transition). Then the worker holds the
//! safe command and asks for a reset (`reset`):
//! - `service`: calls the `std_srvs/srv/Trigger` service `reset_service`, and begins the
//!   next episode at the first state its robot stamped after the call was answered;
//! - `operator`: says on `/diagnostics` and in the log that the robot needs a reset and
//!   waits for `true` on `reset_done` (`ros2 topic pub --once /reset_done std_msgs/msg/Bool
//!   "{data: true}"`);
//! - `routine`: moves the driven joints to `reset_home` (the task's start pose unless
//!   given) at `reset_speed`, through the safety layer, and begins the next episode once
//!   they are there and at rest ([`crate::reset_routine`]): an arm on a position or
//!   velocity controller. What the joints cannot reach (a target, an object) stays where
//!   it is;
//! - `none`: begins the next episode at once (a robot that resets itself).
//!
//! A call not answered within `reset_timeout` is made again; a routine not home within
//! its move's time plus `reset_timeout` begins again from where the joints are. A start state farther than
//! `start_tolerance` (in any observation entry) from the task's nominal start is logged and
//! counted: it is outside the reset distribution the task describes.
//!
//! **Human takeover.** While commands come on `teleop` (each one acts for `teleop_timeout`
//! after it arrived), they replace the explorer's action, through the same safety layer.
//! Their transitions go to the agent's replay as every other, and also, as HIL-SERL does,
//! to D's demonstrations (`/transitions/demonstrations`): the human's corrections become
//! expert data for the reward.
//!
//! **E-stop.** `estop` (a parameter, settable with `ros2 param set`, or `true` on the
//! topic) holds the safe command from the next tick on, ends the episode in progress and
//! keeps everything learnt; releasing it (both false) starts a new episode with a reset.

use std::time::{Duration, Instant};

use liayn_core::absorbing::{is_absorbing, wrap_transition, AbsorbingMode};
use liayn_core::replay::Transition;
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::diagnostic_msgs::KeyValue;
use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_msgs::std_msgs::{Bool, Float64MultiArray};
use liayn_ros::launch::NodeSetup;
use liayn_ros::node::LiveParams;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::service::TriggerClient;
use liayn_transport::{PublishError, Publisher, QosKind, Subscription, Transport, WeightsDecoder, WeightsReceiver};

use crate::batch::{batch_of, BatchOrigin};
use crate::control_loop::{self, wall_nanos, Brain, ControlConfig, ControlSummary, Held, Observed, Sent, Stat};
use crate::explorer::{Explorer, ACTOR_SET};
use crate::policy_node::PolicyConfig;
use crate::reset_routine::{ResetRoutine, RoutineStep};

pub const NODE_NAME: &str = "robot";

/// How many batches the worker keeps while the learner cannot take them (a learner that
/// stopped acknowledging); beyond that the oldest are dropped, counted and logged.
const OUTBOX_LIMIT: usize = 4096;

/// Batches sent again per tick to a learner that restarted: a burst its reader's history
/// (256 batches per worker) takes without overwriting any, well above the worker's own
/// rate (one batch every `rollout_len` ticks).
const RESEND_PER_TICK: usize = 16;

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend(control_loop::declarations());
    d.extend(crate::policy_node::worker_declarations());
    d.extend([
        ParamDecl::new(
            "reset",
            ParamValue::String("service".into()),
            "how an episode's reset happens: service (call reset_service), operator (wait for \
             true on reset_done), routine (move the driven joints to reset_home at reset_speed) \
             or none (the robot resets itself)",
        ),
        ParamDecl::new(
            "reset_home",
            ParamValue::DoubleArray(Vec::new()),
            "reset: routine: the home pose, one position per command joint (command_joints \
             order); empty: the task's start pose",
        ),
        ParamDecl::new(
            "reset_speed",
            ParamValue::Double(0.5),
            "reset: routine: the most any joint moves per second on its way home (rad/s or m/s)",
        ),
        ParamDecl::new(
            "reset_tolerance",
            ParamValue::Double(0.05),
            "reset: routine: home is within this of the home pose (rad or m) and slower than \
             this per second, in every driven joint",
        ),
        ParamDecl::new(
            "reset_service",
            ParamValue::String("/sim/reset".into()),
            "the robot's std_srvs/srv/Trigger reset service (reset: service)",
        ),
        ParamDecl::new(
            "reset_timeout",
            ParamValue::Double(5.0),
            "seconds before an unanswered reset call is made again",
        ),
        ParamDecl::new(
            "max_episode_steps",
            ParamValue::Integer(0),
            "env steps after which an episode is truncated (0: the task's horizon)",
        ),
        ParamDecl::new(
            "noise_bound",
            ParamValue::Double(0.0),
            "the most an exploratory action entry may differ from the clean actor's, in action \
             units (0: no bound beyond the action bounds)",
        ),
        ParamDecl::new(
            "start_tolerance",
            ParamValue::Double(0.2),
            "an episode's first observation farther than this (any entry) from the task's \
             nominal start is logged and counted as outside the reset distribution",
        ),
        ParamDecl::new(
            "timing_log",
            ParamValue::String(String::new()),
            "a CSV file that gets a row per episode: its end, env steps, the control period's \
             mean and jitter, the states' age when acted on, late ticks, human steps (appended \
             to when it exists; empty: none)",
        ),
        ParamDecl::new(
            "teleop_timeout",
            ParamValue::Double(0.2),
            "seconds a command on `teleop` overrides the policy (a human taking over, e.g. a \
             joystick node); its transitions also become demonstrations",
        ),
        ParamDecl::new(
            "resend_window",
            ParamValue::Integer(40000),
            "env steps of sent batches kept, and sent again to a learner that restarted (it \
             drops what its checkpoint holds): at least its checkpoint.every_env_steps, so that \
             a killed learner loses nothing",
        ),
        ParamDecl::new(
            "estop",
            ParamValue::Bool(false),
            "the e-stop (live): true holds the safe command and pauses learning on the robot",
        )
        .live(liayn_ros::params::live::any),
    ]);
    d
}

/// How resets happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetMode {
    Service,
    Operator,
    Routine,
    None,
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    pub control: ControlConfig,
    pub worker: PolicyConfig,
    pub reset: ResetMode,
    pub reset_service: String,
    pub reset_timeout: Duration,
    /// `reset: routine`: command order; empty: the task's start pose.
    pub reset_home: Vec<f64>,
    pub reset_speed: f64,
    pub reset_tolerance: f64,
    pub max_episode_steps: u64,
    pub noise_bound: Option<f64>,
    pub start_tolerance: f64,
    pub resend_window: u64,
    pub teleop_timeout: Duration,
    pub timing_log: Option<std::path::PathBuf>,
    pub estop: bool,
}

impl RobotConfig {
    pub fn from_params(p: &Params) -> Result<RobotConfig, ParamError> {
        let control = ControlConfig::from_params(p)?;
        let worker = PolicyConfig::from_params(p)?;
        let non_negative = |key: &str| p.get_non_negative(key);
        let horizon = control.task.spec().horizon as u64;
        Ok(RobotConfig {
            reset: match p.get_str("reset") {
                "service" => ResetMode::Service,
                "operator" => ResetMode::Operator,
                "routine" => ResetMode::Routine,
                "none" => ResetMode::None,
                _ => return Err(p.invalid("reset", "must be service, operator, routine or none")),
            },
            reset_home: p.get_doubles("reset_home").to_vec(),
            reset_speed: match non_negative("reset_speed")? {
                0.0 => return Err(p.invalid("reset_speed", "must be > 0")),
                v => match control.velocity_limit {
                    Some(limit) if v > limit => {
                        return Err(p.invalid(
                            "reset_speed",
                            format!("must not exceed velocity_limit ({limit}): the move home would trip the envelope"),
                        ))
                    }
                    _ => v,
                },
            },
            reset_tolerance: match non_negative("reset_tolerance")? {
                0.0 => return Err(p.invalid("reset_tolerance", "must be > 0")),
                t => t,
            },
            reset_service: p.get_str("reset_service").to_string(),
            reset_timeout: match non_negative("reset_timeout")? {
                0.0 => return Err(p.invalid("reset_timeout", "must be > 0")),
                s => Duration::from_secs_f64(s),
            },
            max_episode_steps: match p.get_u64("max_episode_steps")? {
                0 => horizon,
                n => n,
            },
            noise_bound: Some(non_negative("noise_bound")?).filter(|&b| b > 0.0),
            start_tolerance: non_negative("start_tolerance")?,
            resend_window: p.get_u64("resend_window")?,
            teleop_timeout: Duration::from_secs_f64(non_negative("teleop_timeout")?),
            timing_log: Some(p.get_str("timing_log")).filter(|s| !s.is_empty()).map(Into::into),
            estop: p.get_bool("estop"),
            control,
            worker,
        })
    }
}

/// Where the worker is in its episodes.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Nobody takes `/transitions` yet: what it would learn would be lost.
    WaitingForLearner,
    /// An episode ended (or never began): a reset is to be asked at the next good state.
    NeedsReset,
    /// A reset asked at `asked_ns` (wall clock); `answered`: the robot said it is done.
    Resetting { asked_ns: i64, since: Instant, answered: bool },
    /// An episode: its env steps so far, and the last tick's observation and what was sent
    /// at it.
    Running { steps: u64, last: Option<Acted> },
}

/// A tick's observation, the action sent at it, whether a human's, and the seconds from
/// the state's source timestamp to the action being handed to the command publisher.
#[derive(Debug, Clone, PartialEq)]
struct Acted {
    s: Vec<f64>,
    a: Vec<f64>,
    human: bool,
    latency: f32,
}

/// One transition as the worker sent it: `(s, a, s')`, whether a human acted, and its
/// state-to-command latency.
#[derive(Debug, Clone, PartialEq)]
struct Step {
    s: Vec<f64>,
    a: Vec<f64>,
    s2: Vec<f64>,
    human: bool,
    latency: f32,
}

/// One episode's timing, for the timing log.
#[derive(Debug, Clone, Default)]
struct EpisodeTiming {
    interval: Stat,
    deviation: Stat,
    age: Stat,
    late: u64,
    human: u64,
}

/// The timing log: a CSV row per episode.
struct TimingLog {
    file: std::io::BufWriter<std::fs::File>,
    path: std::path::PathBuf,
}

impl TimingLog {
    const HEADER: &'static str = "episode,end,env_steps,env_steps_total,seconds,unix_time_s,period_mean_ms,\
        jitter_std_ms,jitter_max_ms,state_age_mean_ms,state_age_max_ms,late_ticks,human_steps";

    /// Appends to `path` (its header written when the file is new).
    fn open(path: &std::path::Path) -> anyhow::Result<TimingLog> {
        use std::io::Write;
        let new = !path.exists();
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| anyhow::anyhow!("timing_log {}: {e}", path.display()))?;
        let mut file = std::io::BufWriter::new(file);
        if new {
            writeln!(file, "{}", Self::HEADER)?;
        }
        Ok(TimingLog {
            file,
            path: path.to_owned(),
        })
    }

    fn row(&mut self, line: String) {
        use std::io::Write;
        if let Err(e) = writeln!(self.file, "{line}").and_then(|()| self.file.flush()) {
            tracing::error!("timing_log {}: {e}", self.path.display());
        }
    }
}

/// What the worker did, over the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RobotCounts {
    pub env_steps: u64,
    pub episodes: u64,
    pub terminations: u64,
    pub truncations: u64,
    /// Episodes cut short by the loop (stale or bad states, the envelope, an e-stop).
    pub interrupted: u64,
    pub resets: u64,
    pub reset_retries: u64,
    pub off_distribution_starts: u64,
    pub noise_bounded: u64,
    /// Env steps a human's teleoperation command acted at.
    pub human_steps: u64,
    pub teleop_refused: u64,
    pub batches: u64,
    pub batches_dropped: u64,
    /// Batches sent again to a learner that restarted.
    pub batches_resent: u64,
    pub refused_weights: u64,
    pub actor_version: u64,
}

/// `reset: routine`: the move home, the driven joints' places among the env's joints, and
/// how long the move in progress may take before it begins again.
struct HomeMove {
    routine: ResetRoutine,
    joints: Vec<usize>,
    patience: Option<Duration>,
}

/// Where a move home is at a tick.
enum Homing {
    Moving(Vec<f64>),
    Home,
    GaveUp,
}

/// The move home of `reset: routine`: to `reset_home`, or to the task's start pose
/// (`start_pose`, one position per env joint).
fn plan_home_move(env: &liayn_env::Env, layout: &liayn_env::CommandLayout, config: &RobotConfig, start_pose: &[f64]) -> anyhow::Result<HomeMove> {
    let names = env.joint_names();
    let joints = env
        .actuator_joint_names()
        .into_iter()
        .zip(env.actuator_names())
        .map(|(joint, actuator)| {
            joint.and_then(|j| names.iter().position(|n| *n == j)).ok_or_else(|| {
                anyhow::anyhow!("reset: routine: the actuator {actuator} drives no hinge or slide joint to move home")
            })
        })
        .collect::<anyhow::Result<Vec<usize>>>()?;
    let home: Vec<f64> = if config.reset_home.is_empty() {
        joints.iter().map(|&i| start_pose[i]).collect()
    } else {
        layout
            .action_of(&config.reset_home)
            .map_err(|problem| anyhow::anyhow!("parameter reset_home: {problem}"))?
    };
    let (low, high) = env.command_bounds();
    for (k, &h) in home.iter().enumerate() {
        if !(low[k]..=high[k]).contains(&h) {
            anyhow::bail!(
                "parameter reset_home: {} at {h} is outside its command range [{}, {}]",
                names[joints[k]],
                low[k],
                high[k]
            );
        }
    }
    let interface = config
        .control
        .task
        .task_file_info()
        .map_or(liayn_env::CommandInterface::Effort, |i| i.command_interface);
    let routine = ResetRoutine::new(home, config.reset_speed, config.reset_tolerance, config.control.period, interface)
        .map_err(anyhow::Error::msg)?;
    Ok(HomeMove { routine, joints, patience: None })
}

/// The learning brain of the loop.
struct RobotBrain<'c> {
    config: &'c RobotConfig,
    explorer: Explorer,
    weights: WeightsReceiver,
    transitions: Publisher<TransitionBatch>,
    estop_topic: Subscription<Bool>,
    reset_done: Subscription<Bool>,
    reset_client: Option<TriggerClient>,
    home_move: Option<HomeMove>,
    live: Option<LiveParams>,
    estop_param: bool,
    estop_topic_value: bool,
    reset_done_seen: bool,
    phase: Phase,
    /// The last complete transition, held back one step so that an episode that breaks
    /// can still mark it as the last (truncated).
    held_back: Option<Step>,
    /// The observation of this tick, until the action sent at it is known, and whether a
    /// human's command acts at it.
    current: Option<Vec<f64>>,
    current_human: bool,
    /// The source timestamp of this tick's state (ns).
    current_stamp_ns: i64,
    /// Teleoperation: the commands' layout, the newest command (as an action) and when it
    /// came.
    layout: liayn_env::CommandLayout,
    teleop: Subscription<Float64MultiArray>,
    human: Option<(Vec<f64>, Instant)>,
    human_active: bool,
    demonstrations: Publisher<TransitionBatch>,
    human_queue: Vec<Transition>,
    human_sequence: u64,
    queue: Vec<Transition>,
    /// One per row of `queue`.
    queue_latency: Vec<f32>,
    since_batch: u64,
    outbox: std::collections::VecDeque<TransitionBatch>,
    /// Sent batches, the last `resend_window` env steps of them.
    history: std::collections::VecDeque<TransitionBatch>,
    /// Batches to send again, oldest first, [`RESEND_PER_TICK`] at a tick.
    resend: std::collections::VecDeque<TransitionBatch>,
    history_steps: u64,
    /// The learner's incarnation, from its weights.
    learner: Option<u64>,
    incarnation: u64,
    sequence: u64,
    nominal_start: Vec<f64>,
    counts: RobotCounts,
    episode_started: Option<Instant>,
    timing: EpisodeTiming,
    timing_log: Option<TimingLog>,
}

impl RobotBrain<'_> {
    fn estopped(&self) -> bool {
        self.estop_param || self.estop_topic_value
    }

    /// Queues `(s, a, s')` wrapped for absorbing states (a human's also as demonstrations).
    fn emit(&mut self, step: Step, terminated: bool, truncated: bool) {
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let rows = wrap_transition(
            &f(&step.s),
            &f(&step.a),
            &f(&step.s2),
            terminated,
            truncated,
            self.config.worker.absorbing,
        );
        if step.human {
            self.human_queue.extend(rows.iter().cloned());
        }
        self.queue_latency.extend(std::iter::repeat_n(step.latency, rows.len()));
        self.queue.extend(rows);
        self.counts.env_steps += 1;
        self.since_batch += 1;
        if self.since_batch >= self.config.worker.rollout_len || terminated || truncated {
            self.batch();
        }
    }

    /// The queued transitions as one batch, into the outbox; a human's, also on
    /// `/transitions/demonstrations`.
    fn batch(&mut self) {
        self.batch_demonstrations();
        if self.queue.is_empty() {
            return;
        }
        let w = &self.config.worker;
        let origin = BatchOrigin {
            worker: w.rank,
            incarnation: self.incarnation,
            sequence: self.sequence,
            env_steps: self.counts.env_steps,
            actor_version: self.explorer.version,
        };
        match batch_of(
            origin,
            w.absorbing.obs_dim(w.explorer.obs_dim),
            w.explorer.bounds.dim(),
            &self.queue,
            w.absorbing,
            Time::from_nanos(wall_nanos()),
        ) {
            Ok(mut b) => {
                b.latency = std::mem::take(&mut self.queue_latency);
                self.outbox.push_back(b);
                self.sequence += 1;
                if self.outbox.len() > OUTBOX_LIMIT {
                    self.outbox.pop_front();
                    self.counts.batches_dropped += 1;
                    tracing::error!(
                        "{}: the learner has taken nothing for {OUTBOX_LIMIT} batches; dropped the oldest",
                        self.transitions.topic()
                    );
                }
            }
            Err(e) => tracing::error!("{e}"),
        }
        self.queue.clear();
        self.queue_latency.clear();
        self.since_batch = 0;
        // Out at once (a failure is returned by the next tick's poll).
        let _ = self.send();
    }

    /// What a human did since the last batch, for D's demonstrations (sent once: a learner
    /// that restarts keeps those of its checkpoint only).
    fn batch_demonstrations(&mut self) {
        if self.human_queue.is_empty() {
            return;
        }
        let w = &self.config.worker;
        let origin = BatchOrigin {
            worker: w.rank,
            incarnation: self.incarnation,
            sequence: self.human_sequence,
            env_steps: self.counts.env_steps,
            actor_version: self.explorer.version,
        };
        let rows = std::mem::take(&mut self.human_queue);
        match batch_of(
            origin,
            w.absorbing.obs_dim(w.explorer.obs_dim),
            w.explorer.bounds.dim(),
            &rows,
            w.absorbing,
            Time::from_nanos(wall_nanos()),
        ) {
            Ok(b) => {
                self.human_sequence += 1;
                if let Err(e) = self.demonstrations.publish(b) {
                    tracing::error!("{}: {e}", self.demonstrations.topic());
                }
            }
            Err(e) => tracing::error!("{e}"),
        }
    }

    /// Publishes what the outbox holds, oldest first, until the learner has no room; and
    /// the next of the batches to send again.
    fn send(&mut self) -> anyhow::Result<()> {
        for _ in 0..RESEND_PER_TICK {
            let Some(b) = self.resend.pop_front() else { break };
            match self.transitions.publish(b.clone()) {
                Ok(()) => self.keep(b),
                Err(PublishError::Backpressure { message, .. }) => {
                    self.resend.push_front(message);
                    break;
                }
                Err(e) => anyhow::bail!("{}: {e}", self.transitions.topic()),
            }
        }
        while let Some(b) = self.outbox.pop_front() {
            let kept = (self.config.resend_window > 0).then(|| b.clone());
            match self.transitions.publish(b) {
                Ok(()) => {
                    self.counts.batches += 1;
                    if let Some(b) = kept {
                        self.keep(b);
                    }
                }
                Err(PublishError::Backpressure { message, .. }) => {
                    self.outbox.push_front(message);
                    return Ok(());
                }
                Err(e) => anyhow::bail!("{}: {e}", self.transitions.topic()),
            }
        }
        Ok(())
    }

    /// The human's command (per action entry) while their teleoperation commands are fresh
    /// (newer than `teleop_timeout`); the change of who acts is logged.
    fn human_action(&mut self) -> Option<Vec<f64>> {
        let fresh = self
            .human
            .as_ref()
            .filter(|(_, at)| at.elapsed() <= self.config.teleop_timeout)
            .map(|(a, _)| a.clone());
        if fresh.is_some() != self.human_active {
            self.human_active = fresh.is_some();
            if self.human_active {
                tracing::warn!("{}: a human has taken over", self.teleop.topic());
            } else {
                tracing::info!("{}: the human let go; the policy acts again", self.teleop.topic());
            }
        }
        fresh
    }

    /// Keeps a sent batch for a learner that may restart, within `resend_window`.
    fn keep(&mut self, b: TransitionBatch) {
        self.history_steps += steps_in(&b, self.config.worker.absorbing);
        self.history.push_back(b);
        while self.history_steps > self.config.resend_window {
            match self.history.pop_front() {
                Some(old) => self.history_steps -= steps_in(&old, self.config.worker.absorbing),
                None => break,
            }
        }
    }

    /// A learner that restarted (a new incarnation in its weights): everything kept goes
    /// out again, before what is waiting; the learner drops what its checkpoint holds.
    fn resend_to(&mut self, learner: u64) {
        let before = self.learner.replace(learner);
        if before.is_none_or(|b| b == learner) || self.history.is_empty() {
            return;
        }
        let n = self.history.len();
        tracing::info!(
            "a new learner: sending the last {n} batches ({} env steps) again, for what its checkpoint lacks",
            self.history_steps
        );
        self.counts.batches_resent += n as u64;
        self.resend.extend(self.history.drain(..));
        self.history_steps = 0;
    }

    /// Ends the episode in progress: the held-back transition goes out as its last
    /// (truncated), and a reset is due.
    fn interrupt(&mut self, why: &str) {
        if let Phase::Running { steps, .. } = self.phase {
            if let Some(t) = self.held_back.take() {
                self.emit(t, false, true);
            }
            self.counts.interrupted += 1;
            tracing::warn!("episode {} interrupted after {steps} env steps: {why}", self.counts.episodes);
            self.log_episode("interrupted", steps);
            self.phase = Phase::NeedsReset;
        }
    }

    /// The timing log's row of the episode that ended (`end`) after `steps` env steps.
    fn log_episode(&mut self, end: &str, steps: u64) {
        let Some(log) = &mut self.timing_log else { return };
        let t = &self.timing;
        let ms = |x: f64| format!("{:.3}", x * 1e3);
        let unix = wall_nanos() as f64 * 1e-9;
        log.row(format!(
            "{},{end},{steps},{},{:.3},{unix:.3},{},{},{},{},{},{},{}",
            self.counts.episodes,
            self.counts.env_steps,
            self.episode_started.map_or(0.0, |s| s.elapsed().as_secs_f64()),
            ms(t.interval.mean()),
            ms(t.interval.std()),
            ms(t.deviation.max()),
            ms(t.age.mean()),
            ms(t.age.max()),
            t.late,
            t.human
        ));
    }

    /// Asks the robot for a reset, as `reset` says.
    fn ask_reset(&mut self) {
        let asked_ns = wall_nanos();
        match self.config.reset {
            ResetMode::Service => {
                if let Some(c) = &mut self.reset_client {
                    // A call that cannot go out now is made again after reset_timeout.
                    if let Err(e) = c.call() {
                        tracing::error!("{e}; asking again in {:?}", self.config.reset_timeout);
                    }
                }
            }
            ResetMode::Operator => {
                self.reset_done_seen = false;
                tracing::warn!(
                    "episode {} over: put the robot back at its start, then publish true on {}",
                    self.counts.episodes,
                    self.reset_done.topic()
                );
            }
            ResetMode::Routine => {
                if let Some(m) = &mut self.home_move {
                    m.routine.start();
                    m.patience = None;
                }
            }
            ResetMode::None => {}
        }
        self.counts.resets += 1;
        self.phase = Phase::Resetting {
            asked_ns,
            since: Instant::now(),
            answered: self.config.reset == ResetMode::None,
        };
    }

    /// One tick of the move home at `state`; begun again when it takes longer than the
    /// move's time at `reset_speed` plus `reset_timeout`.
    fn move_home(&mut self, state: &Observed<'_>, since: Instant) -> Homing {
        let timeout = self.config.reset_timeout;
        let m = self.home_move.as_mut().expect("reset: routine has its move");
        let pick = |all: Vec<f64>| m.joints.iter().map(|&i| all[i]).collect::<Vec<f64>>();
        let (q, v) = (pick(state.env.joint_positions()), pick(state.env.joint_velocities()));
        let patience = *m.patience.get_or_insert_with(|| m.routine.duration_from(&q) + timeout);
        match m.routine.step(&q, &v) {
            RoutineStep::Home => {
                tracing::info!(
                    "home after {:.2} s (the move's time at reset_speed: {:.2} s)",
                    since.elapsed().as_secs_f64(),
                    (patience - timeout).as_secs_f64()
                );
                Homing::Home
            }
            RoutineStep::Move(_) if since.elapsed() > patience => {
                self.counts.reset_retries += 1;
                tracing::warn!("not home within {patience:?}; moving home again from where the joints are");
                self.ask_reset();
                Homing::GaveUp
            }
            RoutineStep::Move(command) => Homing::Moving(state.env.action_of_command(&command)),
        }
    }

    /// Begins an episode at `obs`.
    fn begin(&mut self, obs: &[f64]) {
        self.explorer.begin_episode();
        self.counts.episodes += 1;
        let off = obs
            .iter()
            .zip(&self.nominal_start)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if off > self.config.start_tolerance {
            self.counts.off_distribution_starts += 1;
            tracing::warn!(
                "episode {} starts {off:.3} from the task's nominal start (start_tolerance {}): \
                 outside the reset distribution",
                self.counts.episodes,
                self.config.start_tolerance
            );
        }
        self.episode_started = Some(Instant::now());
        self.timing = EpisodeTiming::default();
        self.phase = Phase::Running { steps: 0, last: None };
    }

    fn take_weights(&mut self) -> anyhow::Result<()> {
        if let Some(w) = self.weights.poll()? {
            self.resend_to(w.incarnation);
            let first = self.explorer.version == 0;
            match self.explorer.load(&w) {
                Ok(()) if first || w.version.is_multiple_of(100) => tracing::info!(
                    "loaded actor version {} (learner step {})",
                    w.version,
                    w.counters.learner_step
                ),
                Ok(()) => {}
                Err(e) => tracing::error!("{}: {e}", self.weights.subscription().topic()),
            }
        }
        Ok(())
    }
}

impl<'c> RobotBrain<'c> {
    /// The brain's endpoints on `t`, and its state before the first tick.
    fn open<T: Transport>(t: &mut T, config: &'c RobotConfig) -> anyhow::Result<RobotBrain<'c>> {
        let explorer = Explorer::new(config.worker.explorer.clone());
        let weights = WeightsReceiver::new(
            t.subscription::<Weights>("/weights/actor", QosKind::Latest)?,
            WeightsDecoder::new(ACTOR_SET, explorer.layout()),
        );
        let reset_client = match config.reset {
            ResetMode::Service => match t.trigger_client(&config.reset_service)? {
                Some(c) => Some(c),
                None => anyhow::bail!("reset: service needs a transport with services (DDS)"),
            },
            _ => None,
        };
        // The centre of the task's reset distribution: the mean of 32 start observations
        // (and of the joints' positions, the routine's home).
        let mut env = liayn_env::Env::with_task(&config.control.task, 0)?;
        let mut nominal_start = vec![0.0; config.worker.explorer.obs_dim];
        let mut start_pose = vec![0.0; env.joint_names().len()];
        const STARTS: usize = 32;
        for _ in 0..STARTS {
            for (m, o) in nominal_start.iter_mut().zip(env.reset()) {
                *m += o / STARTS as f64;
            }
            for (m, q) in start_pose.iter_mut().zip(env.joint_positions()) {
                *m += q / STARTS as f64;
            }
        }
        let layout = liayn_env::CommandLayout::new(&env, &config.control.command_joints)
            .map_err(|problem| anyhow::anyhow!("parameter command_joints: {problem}"))?;
        let home_move = match config.reset {
            ResetMode::Routine => Some(plan_home_move(&env, &layout, config, &start_pose)?),
            _ => None,
        };
        Ok(RobotBrain {
            config,
            explorer,
            weights,
            transitions: t.publisher::<TransitionBatch>("/transitions", QosKind::Stream)?,
            // Volatile, so that it matches every publisher (`ros2 topic pub`'s default and a
            // latched one alike).
            estop_topic: t.subscription::<Bool>("estop", QosKind::Events)?,
            reset_done: t.subscription::<Bool>("reset_done", QosKind::Events)?,
            reset_client,
            home_move,
            live: t.live_parameters(),
            estop_param: config.estop,
            estop_topic_value: false,
            reset_done_seen: false,
            phase: Phase::WaitingForLearner,
            held_back: None,
            current: None,
            current_human: false,
            current_stamp_ns: 0,
            layout,
            teleop: t.subscription::<Float64MultiArray>("teleop", QosKind::Events)?,
            human: None,
            human_active: false,
            demonstrations: t.publisher::<TransitionBatch>(crate::trainer_node::HUMAN_DEMONSTRATIONS, QosKind::Stream)?,
            human_queue: Vec::new(),
            human_sequence: 0,
            queue: Vec::new(),
            queue_latency: Vec::new(),
            since_batch: 0,
            outbox: Default::default(),
            history: Default::default(),
            resend: Default::default(),
            history_steps: 0,
            learner: None,
            incarnation: liayn_transport::weights::incarnation(),
            sequence: 0,
            nominal_start,
            counts: RobotCounts::default(),
            episode_started: None,
            timing: EpisodeTiming::default(),
            timing_log: config.timing_log.as_deref().map(TimingLog::open).transpose()?,
        })
    }
}

impl Brain for RobotBrain<'_> {
    fn describe(&self) -> String {
        format!(
            "learning worker {} (reset: {:?}, episodes of at most {} env steps)",
            self.config.worker.rank, self.config.reset, self.config.max_episode_steps
        )
    }

    fn poll(&mut self) -> anyhow::Result<()> {
        if let Some(live) = &self.live {
            let (mut estop, mut noise) = (None, None);
            live.apply(|name, value| match (name, value) {
                ("estop", &ParamValue::Bool(b)) => {
                    estop = Some(b);
                    true
                }
                ("action_noise_std", &ParamValue::Double(std)) => {
                    noise = Some(std);
                    true
                }
                _ => false,
            });
            if let Some(b) = estop {
                tracing::warn!("parameter estop set to {b}");
                self.estop_param = b;
            }
            if let Some(std) = noise {
                self.explorer.set_action_noise_std(std);
            }
        }
        while let Some(m) = self.estop_topic.try_recv()? {
            if m.data != self.estop_topic_value {
                tracing::warn!("{}: e-stop {}", self.estop_topic.topic(), if m.data { "on" } else { "released" });
            }
            self.estop_topic_value = m.data;
        }
        while let Some(m) = self.teleop.try_recv()? {
            match self.layout.action_of(&m.data) {
                Ok(action) => self.human = Some((action, Instant::now())),
                Err(problem) => {
                    self.counts.teleop_refused += 1;
                    if self.counts.teleop_refused.is_power_of_two() {
                        tracing::error!(
                            "refused a command on {}: {problem} ({} refused so far)",
                            self.teleop.topic(),
                            self.counts.teleop_refused
                        );
                    }
                }
            }
        }
        while let Some(m) = self.reset_done.try_recv()? {
            self.reset_done_seen |= m.data;
        }
        if let (Phase::Resetting { answered, .. }, Some(c)) = (&mut self.phase, &mut self.reset_client) {
            if let Some(response) = c.answer() {
                if response.success {
                    *answered = true;
                } else {
                    tracing::warn!("{}: the reset failed ({}); asking again", c.name(), response.message);
                    self.phase = Phase::NeedsReset;
                    self.counts.reset_retries += 1;
                }
            }
        }
        if let Phase::Resetting { answered, .. } = &mut self.phase {
            if self.config.reset == ResetMode::Operator && self.reset_done_seen {
                *answered = true;
            }
        }
        self.take_weights()?;
        if self.estopped() {
            self.interrupt("e-stop");
        }
        self.send()
    }

    fn act(&mut self, state: &Observed<'_>) -> anyhow::Result<Result<Vec<f64>, Held>> {
        self.current = None;
        if self.estopped() {
            return Ok(Err(Held::warn("e-stop (estop parameter or topic): learning paused")));
        }
        if self.phase == Phase::WaitingForLearner {
            if self.transitions.subscription_count() < self.config.worker.trainers {
                return Ok(Err(Held::ok(format!("waiting for a learner on {}", self.transitions.topic()))));
            }
            self.phase = Phase::NeedsReset;
        }
        if self.phase == Phase::NeedsReset {
            self.ask_reset();
        }
        if let Phase::Resetting { asked_ns, since, mut answered } = self.phase.clone() {
            if self.config.reset == ResetMode::Routine && !answered {
                match self.move_home(state, since) {
                    Homing::Moving(action) => return Ok(Ok(action)),
                    Homing::GaveUp => return Ok(Err(Held::warn("the move home took too long: beginning it again"))),
                    Homing::Home => answered = true,
                }
            }
            // After a reset by the robot, the first state it stamped after the call; a robot
            // that resets itself goes on at once.
            let fresh = self.config.reset == ResetMode::None || state.stamped_ns > asked_ns;
            if !(answered && fresh) {
                if since.elapsed() > self.config.reset_timeout {
                    self.counts.reset_retries += 1;
                    tracing::warn!("no reset within {:?}; asking again", self.config.reset_timeout);
                    self.ask_reset();
                }
                return Ok(Err(Held::ok(match self.config.reset {
                    ResetMode::Operator => format!("waiting for the operator's reset ({})", self.reset_done.topic()),
                    ResetMode::Routine => "moving home".to_string(),
                    _ => "resetting".to_string(),
                })));
            }
            self.begin(state.obs);
        }
        let period = self.config.control.period.as_secs_f64();
        if let (Some(dt), Phase::Running { steps: 1.., .. }) = (state.interval_s, &self.phase) {
            self.timing.interval.add(dt);
            self.timing.deviation.add((dt - period).abs());
            self.timing.late += u64::from(dt >= 2.0 * period);
        }
        self.timing.age.add(state.age_s.max(0.0));
        let Phase::Running { steps, last } = &mut self.phase else {
            unreachable!("every phase but running returned above");
        };
        if let Some(Acted { s, a, human, latency }) = last.take() {
            *steps += 1;
            let steps = *steps;
            let t = Step { s, a, s2: state.obs.to_vec(), human, latency };
            let end = if state.terminated {
                Some((true, false))
            } else if steps >= self.config.max_episode_steps {
                Some((false, true))
            } else {
                None
            };
            if let Some(prev) = self.held_back.take() {
                self.emit(prev, false, false);
            }
            match end {
                None => self.held_back = Some(t),
                Some((terminated, truncated)) => {
                    self.emit(t, terminated, truncated);
                    if terminated {
                        self.counts.terminations += 1;
                    } else {
                        self.counts.truncations += 1;
                    }
                    self.log_episode(if terminated { "terminated" } else { "truncated" }, steps);
                    tracing::info!(
                        "episode {} {} after {steps} env steps ({:.1} s); {} env steps in all",
                        self.counts.episodes,
                        if terminated { "terminated" } else { "truncated" },
                        self.episode_started.map_or(0.0, |t| t.elapsed().as_secs_f64()),
                        self.counts.env_steps
                    );
                    self.ask_reset();
                    return Ok(Err(Held::ok("episode over: resetting")));
                }
            }
        }
        self.current = Some(state.obs.to_vec());
        self.current_stamp_ns = state.stamped_ns;
        if let Some(action) = self.human_action() {
            // A human has taken over: their command, no noise (the safety layer still
            // applies).
            self.counts.human_steps += 1;
            self.timing.human += 1;
            self.current_human = true;
            return Ok(Ok(state.env.action_of_command(&action)));
        }
        self.current_human = false;
        let (action, cut) = self.explorer.act_within(state.obs, self.config.noise_bound)?;
        self.counts.noise_bounded += u64::from(cut);
        Ok(Ok(action))
    }

    fn sent(&mut self, sent: Sent<'_>) {
        match sent {
            Sent::Action(a) => {
                if let (Some(s), Phase::Running { last, .. }) = (self.current.take(), &mut self.phase) {
                    let latency = ((wall_nanos() - self.current_stamp_ns) as f64 * 1e-9).max(0.0) as f32;
                    *last = Some(Acted { s, a: a.to_vec(), human: self.current_human, latency });
                }
            }
            Sent::SafeForState => {
                if matches!(self.phase, Phase::Resetting { .. }) {
                    // The robot went silent while resetting (it may have restarted, and
                    // its answer may never come): ask again once its states are back.
                    self.phase = Phase::NeedsReset;
                }
                self.interrupt("no good joint state");
            }
            Sent::SafeForEnvelope => self.interrupt("outside the velocity envelope"),
            Sent::SafeForBrain => {}
        }
    }

    fn finished(&self) -> bool {
        let max = self.config.worker.max_steps;
        max > 0 && self.counts.env_steps >= max
    }

    fn status_values(&self) -> Vec<KeyValue> {
        let c = &self.counts;
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        vec![
            kv("phase", match &self.phase {
                Phase::WaitingForLearner => "waiting for a learner".into(),
                Phase::Resetting { answered: false, .. } if self.config.reset == ResetMode::Routine => "moving home".into(),
                Phase::NeedsReset | Phase::Resetting { .. } => "resetting".into(),
                Phase::Running { steps, .. } => format!("episode {} step {steps}", c.episodes),
            }),
            kv("estop", self.estopped().to_string()),
            kv("env_steps", c.env_steps.to_string()),
            kv("episodes", c.episodes.to_string()),
            kv("interrupted", c.interrupted.to_string()),
            kv("off_distribution_starts", c.off_distribution_starts.to_string()),
            kv("noise_bounded", c.noise_bounded.to_string()),
            kv("teleop", self.human_active.to_string()),
            kv("human_steps", c.human_steps.to_string()),
            kv("actor_version", self.explorer.version.to_string()),
            kv("batches_waiting", self.outbox.len().to_string()),
        ]
    }
}

/// The env steps a batch holds: its rows but the absorbing self-loops (whose state is
/// the absorbing state; only with absorbing-state wrapping on, whose flag ends a row).
fn steps_in(b: &TransitionBatch, mode: AbsorbingMode) -> u64 {
    let w = b.obs_dim as usize;
    let rows = b.terminated.len();
    match mode {
        AbsorbingMode::Off => rows as u64,
        AbsorbingMode::On => (0..rows)
            .filter(|&i| !b.obs.get(i * w..(i + 1) * w).is_some_and(is_absorbing))
            .count() as u64,
    }
}

/// What a run did: the loop's timing and the worker's counts.
#[derive(Debug, Clone, Default)]
pub struct RobotSummary {
    pub control: ControlSummary,
    pub counts: RobotCounts,
}

impl RobotSummary {
    pub fn line(&self) -> String {
        let c = &self.counts;
        format!(
            "{} env_steps={} episodes={} terminations={} truncations={} interrupted={} resets={} \
             reset_retries={} off_distribution_starts={} noise_bounded={} human_steps={} teleop_refused={} batches={} batches_dropped={} \
             batches_resent={} actor_version={} refused_weights={}",
            self.control.line(),
            c.env_steps,
            c.episodes,
            c.terminations,
            c.truncations,
            c.interrupted,
            c.resets,
            c.reset_retries,
            c.off_distribution_starts,
            c.noise_bounded,
            c.human_steps,
            c.teleop_refused,
            c.batches,
            c.batches_dropped,
            c.batches_resent,
            c.actor_version,
            c.refused_weights
        )
    }
}

pub fn run(setup: NodeSetup) -> anyhow::Result<RobotSummary> {
    let config = RobotConfig::from_params(&setup.params)?;
    let what = format!(
        "worker {} of {}, seed {}",
        config.worker.rank,
        config.control.task.name(),
        config.worker.explorer.seed
    );
    crate::on_dds(&setup, NODE_NAME, &what, |t| serve(t, &config, &setup.shutdown))
}

/// The worker on any transport (resets by service need DDS).
pub fn serve<T: Transport>(
    t: &mut T,
    config: &RobotConfig,
    shutdown: &liayn_ros::shutdown::Shutdown,
) -> anyhow::Result<RobotSummary> {
    let mut brain = RobotBrain::open(t, config)?;
    let control = control_loop::serve(t, &config.control, &mut brain, shutdown)?;
    // What the learner has not taken yet: one more try, briefly.
    brain.batch();
    let _ = brain.send();
    brain.transitions.flush(Duration::from_secs(1));
    let mut counts = brain.counts.clone();
    counts.actor_version = brain.explorer.version;
    counts.refused_weights = brain.weights.refused();
    let summary = RobotSummary { control, counts };
    tracing::info!("{NODE_NAME}: {}", summary.line());
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_transport::{Bus, InProcess};

    fn params(extra: &[&str]) -> Params {
        let mut args = vec!["--ros-args".to_string()];
        for e in extra {
            args.push("-p".into());
            args.push((*e).into());
        }
        let ros = liayn_ros::ros_args::split_ros_args(args).unwrap().1;
        Params::resolve("/robot", "robot", declarations(), &ros, &[]).unwrap()
    }

    fn node(bus: &Bus, name: &str) -> InProcess {
        InProcess::new(bus.clone(), ros2_client::NodeName::new("/", name).unwrap(), name, vec![])
    }

    #[test]
    fn the_declarations_resolve_to_a_config() {
        let c = RobotConfig::from_params(&params(&[])).unwrap();
        assert_eq!(c.reset, ResetMode::Service);
        assert_eq!(c.max_episode_steps, 1000);
        assert_eq!(c.worker.max_lead_steps, 0, "a robot worker never waits for the learner");
        assert_eq!(c.noise_bound, None);
        let e = RobotConfig::from_params(&params(&["reset:=magic"])).unwrap_err();
        assert!(e.to_string().contains("service, operator, routine or none"), "{e}");
        let e = RobotConfig::from_params(&params(&["reset:=routine", "velocity_limit:=1.0", "reset_speed:=2.0"])).unwrap_err();
        assert!(e.to_string().contains("velocity_limit"), "{e}");
        // A routine cannot move a motor-driven robot home: refused when the worker opens.
        let config = RobotConfig::from_params(&params(&["reset:=routine"])).unwrap();
        let mut t = node(&Bus::new(), "robot");
        let e = RobotBrain::open(&mut t, &config).err().expect("refused").to_string();
        assert!(e.contains("take effort"), "{e}");
    }

    /// A standing hopper's observation (healthy), and one that fell (its torso low).
    fn hopper_obs(z: f64) -> Vec<f64> {
        let mut o = vec![0.0; 11];
        o[0] = z;
        o
    }

    fn observed<'a>(obs: &'a [f64], terminated: bool, env: &'a liayn_env::Env) -> Observed<'a> {
        Observed { obs, terminated, stamped_ns: wall_nanos(), age_s: 0.0, interval_s: Some(0.008), env }
    }

    thread_local! {
        // The env an observation refers to, built once per test (each test has its thread).
        static HOPPER: liayn_env::Env = liayn_env::Env::new("Hopper", 0).unwrap();
    }

    /// One tick of the loop as it calls the brain: act, then what was sent.
    fn tick(brain: &mut RobotBrain<'_>, obs: &[f64], terminated: bool) -> Option<Vec<f64>> {
        brain.poll().unwrap();
        let acted = HOPPER.with(|env| brain.act(&observed(obs, terminated, env)).unwrap());
        match acted {
            Ok(a) => {
                brain.sent(Sent::Action(&a));
                Some(a)
            }
            Err(_) => {
                brain.sent(Sent::SafeForBrain);
                None
            }
        }
    }

    #[test]
    fn transitions_pair_each_state_with_the_command_sent_and_the_next_state() {
        let dir = std::env::temp_dir().join(format!("liayn_robot_timing_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("timing.csv");
        let _ = std::fs::remove_file(&log);
        let timing = format!("timing_log:={}", log.display());
        let config =
            RobotConfig::from_params(&params(&["reset:=none", "rollout_len:=2", "max_episode_steps:=5", &timing])).unwrap();
        let bus = Bus::new();
        let mut learner = node(&bus, "learner");
        let mut taken = learner.subscription::<TransitionBatch>("/transitions", QosKind::Stream).unwrap();
        let mut t = node(&bus, "robot");
        let mut brain = RobotBrain::open(&mut t, &config).unwrap();
        // The first tick waits for a learner (there is one) and resets (at once: none).
        let mut sent = Vec::new();
        let states: Vec<Vec<f64>> = (0..9).map(|i| hopper_obs(1.25 + 0.01 * i as f64)).collect();
        for s in &states[..6] {
            sent.push(tick(&mut brain, s, false));
        }
        // Five env steps: the horizon; the sixth state ended the episode (truncated), and
        // the brain held for the reset.
        assert!(sent[..5].iter().all(Option::is_some) && sent[5].is_none(), "{sent:?}");
        let mut rows = Vec::new();
        while let Some(b) = taken.try_recv().unwrap() {
            rows.push(b);
        }
        assert_eq!(rows.iter().map(|b| b.terminated.len()).sum::<usize>(), 5, "{rows:?}");
        assert_eq!(rows.last().unwrap().env_steps, 5);
        // Each row carries the seconds from its state's stamp to its command (here the
        // brain's own compute).
        for b in &rows {
            assert_eq!(b.latency.len(), b.terminated.len(), "{b:?}");
            assert!(b.latency.iter().all(|&l| (0.0..1.0).contains(&l)), "{:?}", b.latency);
        }
        let all_obs: Vec<f32> = rows.iter().flat_map(|b| b.obs.clone()).collect();
        let all_next: Vec<f32> = rows.iter().flat_map(|b| b.next_obs.clone()).collect();
        let all_actions: Vec<f32> = rows.iter().flat_map(|b| b.action.clone()).collect();
        let truncated: Vec<bool> = rows.iter().flat_map(|b| b.truncated.clone()).collect();
        let w = 12; // 11 + the absorbing flag
        for k in 0..5 {
            // s_k, the action sent at tick k, s_{k+1}.
            assert!((all_obs[k * w] as f64 - states[k][0]).abs() < 1e-6);
            assert!((all_next[k * w] as f64 - states[k + 1][0]).abs() < 1e-6);
            let a = sent[k].as_ref().unwrap();
            for j in 0..3 {
                assert!((all_actions[k * 3 + j] as f64 - a[j]).abs() < 1e-6);
            }
        }
        assert_eq!(truncated, [false, false, false, false, true]);
        assert_eq!(brain.counts.truncations, 1);

        // The next episode begins at the next state; a fall ends it with a terminal row.
        assert!(tick(&mut brain, &states[6], false).is_some());
        assert!(tick(&mut brain, &hopper_obs(0.5), true).is_none());
        let b = taken.try_recv().unwrap().unwrap();
        // (s, a, s_abs) and the absorbing self-loop, which ends the episode.
        assert_eq!(b.terminated.len(), 2);
        assert!(b.absorbing[0] && b.absorbing[1] && b.truncated[1], "{b:?}");
        assert_eq!(brain.counts.terminations, 1);
        assert_eq!(brain.counts.episodes, 2);
        // A timing row per episode: its end and env steps.
        let text = std::fs::read_to_string(&log).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(rows[0], TimingLog::HEADER);
        assert!(rows[1].starts_with("1,truncated,5,5,") && rows[2].starts_with("2,terminated,1,6,"), "{rows:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_interrupted_episode_ends_at_its_last_complete_transition() {
        let config = RobotConfig::from_params(&params(&["reset:=none", "rollout_len:=100"])).unwrap();
        let bus = Bus::new();
        let mut learner = node(&bus, "learner");
        let mut taken = learner.subscription::<TransitionBatch>("/transitions", QosKind::Stream).unwrap();
        let mut t = node(&bus, "robot");
        let mut brain = RobotBrain::open(&mut t, &config).unwrap();
        for i in 0..4 {
            assert!(tick(&mut brain, &hopper_obs(1.25 + 0.01 * f64::from(i)), false).is_some());
        }
        // The states go stale: the loop sends the safe command and tells the brain.
        brain.sent(Sent::SafeForState);
        let b = taken.try_recv().unwrap().unwrap();
        // Three complete transitions; the action of the fourth tick had no next state.
        assert_eq!(b.truncated, [false, false, true]);
        assert_eq!(brain.counts.interrupted, 1);
        assert_eq!(brain.phase, Phase::NeedsReset);
        // The e-stop holds and keeps holding; released, a new episode begins.
        brain.estop_param = true;
        assert!(tick(&mut brain, &hopper_obs(1.25), false).is_none());
        brain.estop_param = false;
        assert!(tick(&mut brain, &hopper_obs(1.25), false).is_some());
        assert_eq!(brain.counts.episodes, 2);
    }
}
