//! Tasks from any MJCF model: a YAML task file next to the user's model says what to
//! observe, what to actuate, how often to act, how to reset, when an episode ends and,
//! optionally, how to score it. The format is documented in `docs/task_files.md`.
//!
//! A task file is read and checked against its compiled model when it is opened
//! ([`crate::TaskHandle::open`], [`load`]); its path works wherever a built-in env's name
//! does (`Env::new`, every node's `env` parameter). A process opens it once, at its edge,
//! and passes the handle down.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtBias, MjtJoint, MjtObjBase};
use serde::Deserialize;

use crate::error::{EnvError, Result};
use crate::sim::{standard_normal, DeltaAction, sum_of_squares, uniform, Data, EnvRng, ObservedState, Outcome, Task};
use crate::{EnvSpec, RewardTerms};

// ---------------------------------------------------------------------------------------
// The file, as written
// ---------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFileText {
    name: String,
    model: String,
    /// Only for a URDF model: how it becomes a MuJoCo model (`task_robot`).
    robot: Option<crate::task_robot::RobotText>,
    control: ControlText,
    observation: Vec<ObservationTerm>,
    #[serde(default)]
    reset: ResetText,
    #[serde(default = "default_horizon")]
    horizon: usize,
    #[serde(default)]
    terminate_when: Vec<Bound>,
    #[serde(default)]
    reward: RewardText,
    /// Domain randomisation per episode (`dynamics.rs`).
    randomize: Option<crate::dynamics::Randomization>,
}

fn default_horizon() -> usize {
    1000
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ControlText {
    /// Physics steps per env step; or `rate_hz`, the controller's update rate, from which
    /// it follows (`1 / (rate_hz × timestep)`, a whole number).
    frame_skip: Option<usize>,
    rate_hz: Option<f64>,
    /// `all` (model order) or a list of actuator names (the action's order).
    actuators: Option<Selection>,
    command_interface: CommandInterface,
    /// What the policy's action is: the command itself, or (position interfaces) the step
    /// from the measured position to the target.
    #[serde(default)]
    action: ActionMode,
    /// `action: delta`: the largest step per control step (rad, or m on a slide), which
    /// makes the action bounds `±max_delta`.
    max_delta: Option<f64>,
    /// What `liayn deploy` holds the actuators at when it cannot act (one value per action
    /// entry); default: zero effort or velocity, the last measured positions.
    safe_command: Option<Vec<f64>>,
    /// The robot's controller_manager parameters file (`controllers.yaml`, relative to the
    /// task file) and the controller in it that takes the commands: its `update_rate` is
    /// the control rate, its joints the actuators in order, its interface the command
    /// interface ([`crate::controller_manager`]).
    controllers: Option<String>,
    controller: Option<String>,
}

/// What the policy's action means on the actuators (`control.action`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// The action is the command: a target position, a target velocity or an effort.
    #[default]
    Absolute,
    /// Position interfaces only: the action is the step from each joint's measured
    /// position to its target, `target = measured + action`, within `±max_delta`. A
    /// policy then learns small steps near zero, where an absolute target would have to
    /// be right to a hundredth of a radian across a range of several.
    Delta,
}

/// What the action's entries command on the robot, as a ros2_control command interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandInterface {
    /// Target positions, for position servos (`<position>` actuators).
    Position,
    /// Target velocities, for velocity servos (`<velocity>` actuators).
    Velocity,
    /// Forces or torques, for motors (`<motor>` actuators).
    Effort,
}

impl CommandInterface {
    pub fn as_str(self) -> &'static str {
        match self {
            CommandInterface::Position => "position",
            CommandInterface::Velocity => "velocity",
            CommandInterface::Effort => "effort",
        }
    }
}

/// `all`, or a list of names.
#[derive(Deserialize)]
#[serde(untagged)]
enum Selection {
    Keyword(String),
    Names(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
enum ObservationTerm {
    JointPositions(JointsTerm),
    JointVelocities(JointsTerm),
    Sensors(NamesTerm),
    BodyPositions(NamesTerm),
    BodyVelocities(NamesTerm),
    Offset(OffsetTerm),
    /// The floating base in its own frame, what a legged robot's IMU and state estimator
    /// give: gravity's direction (3, unit), the angular velocity (3, rad/s), the linear
    /// velocity (3, m/s; `nav_msgs/Odometry`'s twist, in `child_frame_id`).
    BaseGravity(BaseTerm),
    BaseAngularVelocity(BaseTerm),
    BaseLinearVelocity(BaseTerm),
}

/// A term of the floating base (the model's free joint): nothing to name.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BaseTerm {
    clip: Option<[f64; 2]>,
    scale: Option<f64>,
}

/// `offset: {from: {body|site}, to: {body|site}}`: the world-frame vector from one point to
/// the other (3 values), what a reaching policy needs to see of its target.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OffsetTerm {
    from: PointText,
    to: PointText,
    clip: Option<[f64; 2]>,
    scale: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointsTerm {
    joints: Option<Selection>,
    #[serde(default)]
    exclude: Vec<String>,
    clip: Option<[f64; 2]>,
    scale: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NamesTerm {
    names: Vec<String>,
    clip: Option<[f64; 2]>,
    scale: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ResetText {
    keyframe: Option<String>,
    /// Hinge and slide positions set over the keyframe (or `qpos0`): a URDF has no keyframes.
    #[serde(default)]
    joint_positions: std::collections::BTreeMap<String, f64>,
    /// Uniform half-widths of extra noise on single hinges and slides (a target's, say).
    #[serde(default)]
    joint_noise: std::collections::BTreeMap<String, f64>,
    #[serde(default)]
    qpos_noise: Noise,
    #[serde(default)]
    qvel_noise: Noise,
}

/// Reset noise: a number is a uniform half-width; `{normal: std}` is Gaussian.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq)]
#[serde(untagged)]
enum Noise {
    Uniform(f64),
    Tagged(TaggedNoise),
}

impl Default for Noise {
    fn default() -> Self {
        Noise::Uniform(0.0)
    }
}

#[derive(Deserialize, Debug, Clone, Copy, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
enum TaggedNoise {
    Uniform(f64),
    Normal(f64),
}

/// One bound of the healthy region: the episode terminates when the quantity leaves the
/// open interval `(min, max)`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Bound {
    joint: Option<String>,
    body_height: Option<String>,
    sensor: Option<String>,
    min: Option<f64>,
    max: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RewardText {
    forward: Option<ForwardText>,
    #[serde(default)]
    healthy: f64,
    #[serde(default)]
    control_cost: f64,
    distance: Option<DistanceText>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ForwardText {
    body: String,
    #[serde(default = "one")]
    weight: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DistanceText {
    from: PointText,
    to: PointText,
    #[serde(default = "one")]
    weight: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PointText {
    body: Option<String>,
    site: Option<String>,
}

// ---------------------------------------------------------------------------------------
// The task, resolved against its model
// ---------------------------------------------------------------------------------------

/// A slice of MuJoCo's data that one observation term reads.
#[derive(Debug, Clone)]
enum Source {
    Qpos(Vec<usize>),
    Qvel(Vec<usize>),
    Sensors(Vec<usize>),
    BodyPositions(Vec<usize>),
    /// `mj_objectVelocity` of each body in the world frame: angular (3) then linear (3).
    BodyVelocities(Vec<usize>),
    /// `to - from`, world frame.
    Offset(Point, Point),
    /// Of the free joint at these `qpos` and `qvel` addresses, in its body's frame.
    BaseGravity { qpos: usize },
    BaseAngularVelocity { dof: usize },
    BaseLinearVelocity { qpos: usize, dof: usize },
}

#[derive(Debug, Clone)]
struct Term {
    source: Source,
    /// In the term's own units (before `scale`).
    clip: Option<[f64; 2]>,
    /// The factor the values are observed at (`scale`, 1 by default): the discriminator's
    /// Lipschitz bound holds per unit of its raw input, so a term whose meaningful changes
    /// are small in its own units (a reach's last centimetres) is given units where they are
    /// not (docs/decisions/0016).
    scale: f64,
}

#[derive(Debug, Clone, Copy)]
enum Quantity {
    Qpos(usize),
    BodyHeight(usize),
    Sensor(usize),
}

#[derive(Debug, Clone, Copy)]
enum Point {
    Body(usize),
    Site(usize),
}

/// A task read from a task file, checked against its compiled model.
pub(crate) struct FileTask {
    spec: &'static EnvSpec,
    path: PathBuf,
    model_path: PathBuf,
    model_text: String,
    model: Arc<MjModel>,
    /// What compiling the model left out (a URDF's unreadable visual meshes, say).
    notes: Vec<String>,
    randomize: Option<(crate::dynamics::Randomization, Option<crate::dynamics::Push>)>,
    /// `ctrl` index of each action entry.
    actuators: Vec<usize>,
    actuator_names: Vec<String>,
    command_interface: CommandInterface,
    /// `action: delta`: the bound and each action entry's joint.
    delta: Option<DeltaAction>,
    safe_command: Option<Vec<f64>>,
    terms: Vec<Term>,
    reset_qpos: Vec<f64>,
    reset_qvel: Vec<f64>,
    qpos_noise: TaggedNoise,
    qvel_noise: TaggedNoise,
    /// `reset.joint_noise`: (qpos address, uniform half-width).
    joint_noise: Vec<(usize, f64)>,
    healthy_bounds: Vec<(Quantity, f64, f64)>,
    forward: Option<(usize, f64)>,
    healthy_reward: f64,
    control_cost_weight: f64,
    distance: Option<(Point, Point, f64)>,
}

/// What a loaded task file says beyond its [`EnvSpec`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TaskFileInfo {
    /// The task file, as an absolute path.
    pub path: PathBuf,
    /// The MJCF model it names, as an absolute path.
    pub model: PathBuf,
    /// The actuators the action's entries drive, in order.
    pub actuators: Vec<String>,
    pub command_interface: CommandInterface,
    /// `control.action`: the command itself, or the step towards it.
    pub action: ActionMode,
    /// `control.max_delta`, with `action: delta`.
    pub max_delta: Option<f64>,
    /// `control.safe_command`: what a controller holds the actuators at when it cannot act,
    /// one value per action entry (in action order), within each actuator's `ctrlrange`.
    pub safe_command: Option<Vec<f64>>,
    /// Whether the file defines a reward (for evaluation and experts).
    pub has_reward: bool,
    /// What compiling the model left out, e.g. a URDF's visual meshes MuJoCo cannot read.
    pub notes: Vec<String>,
}

impl FileTask {
    /// The task file, as an absolute path.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    pub(crate) fn model(&self) -> Arc<MjModel> {
        self.model.clone()
    }

    pub(crate) fn info(&self) -> TaskFileInfo {
        TaskFileInfo {
            path: self.path.clone(),
            model: self.model_path.clone(),
            actuators: self.actuator_names.clone(),
            command_interface: self.command_interface,
            action: if self.delta.is_some() { ActionMode::Delta } else { ActionMode::Absolute },
            max_delta: self.delta.as_ref().map(|d| d.max),
            safe_command: self.safe_command.clone(),
            has_reward: self.forward.is_some()
                || self.healthy_reward != 0.0
                || self.control_cost_weight != 0.0
                || self.distance.is_some(),
            notes: self.notes.clone(),
        }
    }

    fn quantity(&self, data: &Data, q: Quantity) -> f64 {
        match q {
            Quantity::Qpos(i) => data.qpos()[i],
            Quantity::BodyHeight(b) => data.xpos()[b][2],
            Quantity::Sensor(i) => data.sensordata()[i],
        }
    }

    fn point(&self, data: &Data, p: Point) -> [f64; 3] {
        point_of(data, p)
    }
}

/// A body's or a site's world position.
fn point_of(data: &Data, p: Point) -> [f64; 3] {
    match p {
        Point::Body(b) => data.xpos()[b],
        Point::Site(s) => data.site_xpos()[s],
    }
}

/// A world-frame vector in the frame of the body whose orientation is the quaternion `q`
/// (`w, x, y, z`, as MuJoCo's qpos holds it): rotated by its conjugate.
fn to_body_frame(q: &[f64], v: [f64; 3]) -> [f64; 3] {
    crate::env::rotate([q[0], -q[1], -q[2], -q[3]], v)
}

/// Appends the observation terms' values, in order, clipped where a term says so.
fn observe_terms(terms: &[Term], data: &Data, obs: &mut Vec<f64>) {
    for term in terms {
        let start = obs.len();
        match &term.source {
            Source::Qpos(idx) => obs.extend(idx.iter().map(|&i| data.qpos()[i])),
            Source::Qvel(idx) => obs.extend(idx.iter().map(|&i| data.qvel()[i])),
            Source::Sensors(idx) => obs.extend(idx.iter().map(|&i| data.sensordata()[i])),
            Source::BodyPositions(bodies) => {
                for &b in bodies {
                    obs.extend_from_slice(&data.xpos()[b]);
                }
            }
            Source::BodyVelocities(bodies) => {
                for &b in bodies {
                    obs.extend(data.object_velocity(MjtObjBase::mjOBJ_BODY, b, false));
                }
            }
            Source::Offset(from, to) => {
                let (f, t) = (point_of(data, *from), point_of(data, *to));
                obs.extend((0..3).map(|i| t[i] - f[i]));
            }
            Source::BaseGravity { qpos } => obs.extend(to_body_frame(&data.qpos()[qpos + 3..qpos + 7], [0.0, 0.0, -1.0])),
            // MuJoCo's free joint keeps the angular velocity in the body's frame already.
            Source::BaseAngularVelocity { dof } => obs.extend_from_slice(&data.qvel()[dof + 3..dof + 6]),
            Source::BaseLinearVelocity { qpos, dof } => {
                let v = &data.qvel()[*dof..dof + 3];
                obs.extend(to_body_frame(&data.qpos()[qpos + 3..qpos + 7], [v[0], v[1], v[2]]));
            }
        }
        if let Some([lo, hi]) = term.clip {
            for v in &mut obs[start..] {
                *v = v.clamp(lo, hi);
            }
        }
        if term.scale != 1.0 {
            for v in &mut obs[start..] {
                *v *= term.scale;
            }
        }
    }
}

fn draw(noise: TaggedNoise, rng: &mut EnvRng) -> f64 {
    match noise {
        TaggedNoise::Uniform(0.0) | TaggedNoise::Normal(0.0) => 0.0,
        TaggedNoise::Uniform(half_width) => uniform(rng, half_width),
        TaggedNoise::Normal(std) => std * standard_normal(rng),
    }
}

impl Task for FileTask {
    fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    fn observed_state(&self) -> ObservedState {
        let mut qpos = Vec::new();
        let mut qvel = Vec::new();
        for term in &self.terms {
            match &term.source {
                Source::Qpos(idx) => qpos.extend(idx),
                Source::Qvel(idx) => qvel.extend(idx),
                Source::BaseGravity { qpos: q } => qpos.extend(q + 3..q + 7),
                Source::BaseAngularVelocity { dof } => qvel.extend(dof + 3..dof + 6),
                Source::BaseLinearVelocity { qpos: q, dof } => {
                    qpos.extend(q + 3..q + 7);
                    qvel.extend(*dof..dof + 3);
                }
                _ => return ObservedState::All,
            }
        }
        ObservedState::Parts { qpos, qvel }
    }

    fn actuator_ids(&self, _nu: usize) -> Vec<usize> {
        self.actuators.clone()
    }

    fn delta_action(&self) -> Option<&DeltaAction> {
        self.delta.as_ref()
    }

    fn randomization(&self) -> Option<(&crate::dynamics::Randomization, Option<crate::dynamics::Push>)> {
        self.randomize.as_ref().map(|(r, push)| (r, *push))
    }

    fn xml(&self) -> &str {
        &self.model_text
    }

    fn initial_state(&self, _qpos0: &[f64], _nv: usize, rng: &mut EnvRng) -> (Vec<f64>, Vec<f64>) {
        let mut qpos: Vec<f64> = self
            .reset_qpos
            .iter()
            .map(|&q| q + draw(self.qpos_noise, rng))
            .collect();
        // After the model-wide noise, so a task without joint noise draws what it always did.
        for &(adr, half_width) in &self.joint_noise {
            qpos[adr] += draw(TaggedNoise::Uniform(half_width), rng);
        }
        let qvel = self
            .reset_qvel
            .iter()
            .map(|&v| v + draw(self.qvel_noise, rng))
            .collect();
        (qpos, qvel)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        observe_terms(&self.terms, data, obs)
    }

    fn before_step(&self, data: &Data) -> [f64; 2] {
        match self.forward {
            Some((body, _)) => [data.xpos()[body][0], 0.0],
            None => [0.0, 0.0],
        }
    }

    fn outcome(&self, data: &Data, before: [f64; 2], action: &[f64], dt: f64) -> Outcome {
        let forward = self
            .forward
            .map_or(0.0, |(body, w)| w * (data.xpos()[body][0] - before[0]) / dt);
        let control_cost = self.control_cost_weight * sum_of_squares(action);
        let distance_cost = self.distance.map_or(0.0, |(a, b, w)| {
            let (pa, pb) = (self.point(data, a), self.point(data, b));
            w * pa.iter().zip(pb).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
        });
        let terminated = self.healthy_bounds.iter().any(|&(q, lo, hi)| {
            let v = self.quantity(data, q);
            !(lo < v && v < hi)
        });
        Outcome {
            reward: forward + self.healthy_reward - control_cost - distance_cost,
            terms: RewardTerms {
                forward,
                healthy: self.healthy_reward,
                control_cost,
                distance_cost,
                ..RewardTerms::default()
            },
            terminated,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Reading and checking
// ---------------------------------------------------------------------------------------

/// A problem in a task file, said with the key it is at.
struct Problem(String);

fn problem<T>(text: impl Into<String>) -> std::result::Result<T, Problem> {
    Err(Problem(text.into()))
}

/// `$VAR` and `${VAR}` in the model path come from the environment.
fn expand_env_vars(text: &str) -> std::result::Result<String, Problem> {
    let mut out = String::new();
    let mut rest = text;
    while let Some(at) = rest.find('$') {
        out.push_str(&rest[..at]);
        let after = &rest[at + 1..];
        let (name, tail) = if let Some(inner) = after.strip_prefix('{') {
            let Some(end) = inner.find('}') else {
                return problem(format!("model: unclosed ${{ in {text:?}"));
            };
            (&inner[..end], &inner[end + 1..])
        } else {
            let end = after
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(after.len());
            (&after[..end], &after[end..])
        };
        if name.is_empty() {
            return problem(format!("model: a `$` without a variable name in {text:?}"));
        }
        match std::env::var(name) {
            Ok(value) => out.push_str(&value),
            Err(_) => return problem(format!("model: environment variable {name} (in {text:?}) is not set")),
        }
        rest = tail;
    }
    out.push_str(rest);
    Ok(out)
}

/// The names of the model's objects of one kind, in model order.
fn names_of(model: &MjModel, kind: MjtObjBase, count: usize) -> Vec<String> {
    (0..count)
        .map(|i| model.id_to_name(kind, i).unwrap_or_default().to_string())
        .collect()
}

fn find(
    model: &MjModel,
    kind: MjtObjBase,
    what: &str,
    name: &str,
    key: &str,
    all: &[String],
) -> std::result::Result<usize, Problem> {
    model.name_to_id(kind, name).ok_or_else(|| {
        let listed: Vec<&str> = all.iter().map(String::as_str).filter(|n| !n.is_empty()).collect();
        Problem(format!(
            "{key}: {what} {name:?} is not in the model; its {what}s: {}",
            if listed.is_empty() {
                "none".to_string()
            } else {
                listed.join(", ")
            }
        ))
    })
}

/// Width in `qpos` and `qvel` of a joint of each kind.
fn joint_widths(kind: MjtJoint) -> (usize, usize) {
    match kind {
        MjtJoint::mjJNT_FREE => (7, 6),
        MjtJoint::mjJNT_BALL => (4, 3),
        _ => (1, 1),
    }
}

fn resolve(text: TaskFileText, path: &Path) -> std::result::Result<FileTask, Problem> {
    check_name(&text.name)?;
    let expanded = expand_env_vars(&text.model)?;
    let model_path = path.parent().unwrap_or(Path::new(".")).join(expanded);
    let model_path = model_path
        .canonicalize()
        .map_err(|e| Problem(format!("model: {}: {e}", model_path.display())))?;
    crate::sim::check_library_version().map_err(Problem)?;
    let (model_text, model, notes) = compile_model(&text, &model_path, path)?;
    let model = Arc::new(model);
    let names = Lookup::of(&model);

    let controller = resolve_controllers(&text.control, path)?;
    let frame_skip = resolve_frame_skip(&text.control, model.opt().timestep, controller.as_ref())?;
    let (actuators, actuator_names) = resolve_control(&text.control, &names, controller.as_ref())?;
    let delta = resolve_delta(&text.control, &model, &actuators, &actuator_names)?;
    let terms = resolve_observation(&text.observation, &names)?;
    let reset = resolve_reset(&text.reset, &model, &names)?;
    if text.horizon == 0 {
        return problem("horizon: must be at least 1");
    }
    let healthy_bounds = resolve_termination(&text.terminate_when, &names)?;
    let (forward, distance) = resolve_reward(&text.reward, &names)?;
    let randomize = match &text.randomize {
        Some(r) => {
            let push = r.check(|b| model.name_to_id(MjtObjBase::mjOBJ_BODY, b)).map_err(Problem)?;
            Some((r.clone(), push))
        }
        None => None,
    };

    let mut data = reset.data;
    data.forward();
    let mut obs = Vec::new();
    observe_terms(&terms, &data, &mut obs);
    if obs.is_empty() {
        return problem("observation: the terms select nothing");
    }
    // Leaked, a few bytes per task file opened (at the edges of a process), so that its
    // spec is `'static` and `Copy` like a built-in env's.
    let spec: &'static EnvSpec = Box::leak(Box::new(EnvSpec {
        name: Box::leak(text.name.clone().into_boxed_str()),
        obs_dim: obs.len(),
        act_dim: actuators.len(),
        horizon: text.horizon,
        frame_skip,
        timestep: model.opt().timestep,
    }));
    Ok(FileTask {
        spec,
        path: path.to_path_buf(),
        model_path,
        model_text,
        model,
        notes,
        randomize,
        actuators,
        actuator_names,
        command_interface: text.control.command_interface,
        delta,
        safe_command: text.control.safe_command.clone(),
        terms,
        reset_qpos: reset.qpos,
        reset_qvel: reset.qvel,
        qpos_noise: reset.qpos_noise,
        joint_noise: reset.joint_noise,
        qvel_noise: reset.qvel_noise,
        healthy_bounds,
        forward,
        healthy_reward: text.reward.healthy,
        control_cost_weight: text.reward.control_cost,
        distance,
    })
}

/// The model's MJCF text and compiled model: the MJCF file as written, or the MJCF compiled
/// from a URDF (`task_robot`), with notes on what that left out.
fn compile_model(
    text: &TaskFileText,
    model_path: &Path,
    task_path: &Path,
) -> std::result::Result<(String, MjModel, Vec<String>), Problem> {
    let task_dir = task_path.parent().unwrap_or(Path::new("."));
    if crate::task_robot::is_urdf(model_path) {
        let expand = |t: &str| expand_env_vars(t).map_err(|Problem(p)| p);
        let (mjcf, notes) =
            crate::task_robot::compile(model_path, text.robot.as_ref(), task_dir, text.control.command_interface, expand)
                .map_err(Problem)?;
        let model = MjModel::from_xml_string(&mjcf).map_err(|e| {
            Problem(format!("model: MuJoCo cannot compile the robot of {}: {e}", model_path.display()))
        })?;
        return Ok((mjcf, model, notes));
    }
    if text.robot.is_some() {
        return problem("robot: only a URDF model (model: FILE.urdf) takes a robot: section");
    }
    let mjcf =
        std::fs::read_to_string(model_path).map_err(|e| Problem(format!("model: {}: {e}", model_path.display())))?;
    let model = MjModel::from_xml(model_path)
        .map_err(|e| Problem(format!("model: MuJoCo cannot load {}: {e}", model_path.display())))?;
    Ok((mjcf, model, Vec::new()))
}

/// `control.controllers` and `control.controller`, read, when the task names them.
fn resolve_controllers(
    control: &ControlText,
    task_path: &Path,
) -> std::result::Result<Option<crate::controller_manager::ControllerSpec>, Problem> {
    let (file, name) = match (&control.controllers, &control.controller) {
        (None, None) => return Ok(None),
        (Some(f), Some(n)) => (f, n),
        _ => return problem("control: controllers (the controller_manager file) and controller (its name) go together"),
    };
    let path = task_path.parent().unwrap_or(Path::new(".")).join(expand_env_vars(file)?);
    let text = std::fs::read_to_string(&path).map_err(|e| Problem(format!("control.controllers: {}: {e}", path.display())))?;
    let spec = crate::controller_manager::read(&text, &path.display().to_string(), name)
        .map_err(|e| Problem(format!("control.controllers: {e}")))?;
    if spec.interface != control.command_interface.as_str() {
        return problem(format!(
            "control.command_interface is {}, but controller {name:?} of {} commands {} ({})",
            control.command_interface.as_str(),
            path.display(),
            spec.interface,
            spec.kind
        ));
    }
    Ok(Some(spec))
}

/// `control.frame_skip`, or the one `control.rate_hz` (or the controller_manager's
/// `update_rate`) gives over the model's time step; both given must agree.
fn resolve_frame_skip(
    control: &ControlText,
    timestep: f64,
    controller: Option<&crate::controller_manager::ControllerSpec>,
) -> std::result::Result<usize, Problem> {
    let manager_rate = controller.and_then(|c| c.update_rate);
    if let (Some(given), Some(rate)) = (control.rate_hz, manager_rate) {
        if (given - rate).abs() > 1e-9 * rate {
            return problem(format!(
                "control.rate_hz is {given} Hz, but the controller_manager's update_rate is {rate} Hz"
            ));
        }
    }
    if let (Some(n), Some(rate)) = (control.frame_skip, manager_rate) {
        let implied = 1.0 / (rate * timestep);
        if (implied - n as f64).abs() > 1e-6 * implied {
            return problem(format!(
                "control.frame_skip {n} of {timestep} s is {} Hz, but the controller_manager's update_rate is {rate} Hz",
                1.0 / (n as f64 * timestep)
            ));
        }
    }
    let rate_hz = control.rate_hz.or(if control.frame_skip.is_none() { manager_rate } else { None });
    match (control.frame_skip, rate_hz) {
        (Some(0), None) => problem("control.frame_skip: must be at least 1"),
        (Some(n), None) => Ok(n),
        (None, Some(rate)) => {
            let steps = 1.0 / (rate * timestep);
            let whole = steps.round();
            if !(rate > 0.0) || !steps.is_finite() || whole < 1.0 || (steps - whole).abs() > 1e-6 * whole {
                return problem(format!(
                    "control.rate_hz: {rate} Hz is not a whole number of {timestep} s physics steps \
                     (1 / (rate x timestep) = {steps})"
                ));
            }
            Ok(whole as usize)
        }
        (Some(_), Some(_)) => problem("control: give frame_skip or rate_hz, not both"),
        (None, None) => problem("control: give frame_skip (physics steps per env step) or rate_hz"),
    }
}

/// A task's name: a file-system and ROS friendly word, not a built-in environment's.
fn check_name(name: &str) -> std::result::Result<(), Problem> {
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return problem(format!("name: {name:?} must be non-empty letters, digits, `_` or `-`"));
    }
    if crate::builtin_specs()
        .iter()
        .any(|s| s.name == name || s.gym_id() == name)
    {
        return problem(format!("name: {name:?} is a built-in environment's name; choose another"));
    }
    Ok(())
}

/// The model's named objects, looked up by name with errors that list what there is.
struct Lookup<'m> {
    model: &'m MjModel,
    joints: Vec<String>,
    /// By the names `Env::actuator_names` reports (an unnamed actuator by its joint).
    actuators: Vec<String>,
    bodies: Vec<String>,
    sensors: Vec<String>,
    sites: Vec<String>,
}

impl<'m> Lookup<'m> {
    fn of(model: &'m MjModel) -> Self {
        Lookup {
            model,
            joints: names_of(model, MjtObjBase::mjOBJ_JOINT, model.njnt() as usize),
            actuators: (0..model.nu() as usize)
                .map(|a| crate::sim::actuator_name(model, a))
                .collect(),
            bodies: names_of(model, MjtObjBase::mjOBJ_BODY, model.nbody() as usize),
            sensors: names_of(model, MjtObjBase::mjOBJ_SENSOR, model.nsensor() as usize),
            sites: names_of(model, MjtObjBase::mjOBJ_SITE, model.nsite() as usize),
        }
    }

    fn joint(&self, name: &str, key: &str) -> std::result::Result<usize, Problem> {
        find(self.model, MjtObjBase::mjOBJ_JOINT, "joint", name, key, &self.joints)
    }

    fn body(&self, name: &str, key: &str) -> std::result::Result<usize, Problem> {
        find(self.model, MjtObjBase::mjOBJ_BODY, "body", name, key, &self.bodies)
    }

    fn sensor(&self, name: &str, key: &str) -> std::result::Result<usize, Problem> {
        find(self.model, MjtObjBase::mjOBJ_SENSOR, "sensor", name, key, &self.sensors)
    }

    fn site(&self, name: &str, key: &str) -> std::result::Result<usize, Problem> {
        find(self.model, MjtObjBase::mjOBJ_SITE, "site", name, key, &self.sites)
    }
}

/// The actuators driving the controller's joints, in the controller's order.
fn actuators_of_controller(
    spec: &crate::controller_manager::ControllerSpec,
    names: &Lookup,
) -> std::result::Result<Vec<usize>, Problem> {
    let model = names.model;
    let joint_of = |a: usize| {
        (model.actuator_trntype()[a] == mujoco_rs::prelude::MjtTrn::mjTRN_JOINT)
            .then(|| names.joints.get(model.actuator_trnid()[a][0] as usize))
            .flatten()
    };
    spec.joints
        .iter()
        .enumerate()
        .map(|(k, j)| {
            (0..model.nu() as usize).find(|&a| joint_of(a).is_some_and(|n| n == j)).ok_or_else(|| {
                Problem(format!(
                    "control.controllers: the controller's joints[{k}] {j:?} has no actuator in the model; its actuators drive: {}",
                    (0..model.nu() as usize).filter_map(joint_of).cloned().collect::<Vec<_>>().join(", ")
                ))
            })
        })
        .collect()
}

/// `control`: the driven actuators (model indices, in the action's order) and their names.
fn resolve_control(
    control: &ControlText,
    names: &Lookup,
    controller: Option<&crate::controller_manager::ControllerSpec>,
) -> std::result::Result<(Vec<usize>, Vec<String>), Problem> {
    let model = names.model;
    let listed: Vec<usize> = match &control.actuators {
        None => (0..model.nu() as usize).collect(),
        Some(Selection::Keyword(k)) if k == "all" => (0..model.nu() as usize).collect(),
        Some(Selection::Keyword(k)) => {
            return problem(format!(
                "control.actuators: {k:?}: give `all` or a list of actuator names"
            ))
        }
        Some(Selection::Names(list)) => list
            .iter()
            .enumerate()
            .map(|(k, n)| {
                names.actuators.iter().position(|a| a == n).ok_or_else(|| {
                    Problem(format!(
                        "control.actuators[{k}]: actuator {n:?} is not in the model; its actuators: {}",
                        names.actuators.join(", ")
                    ))
                })
            })
            .collect::<std::result::Result<_, _>>()?,
    };
    // With a controller: its joints' actuators, in its order (`all`: all of them); a list
    // given as well must be the same.
    let actuators = match controller {
        None => listed,
        Some(spec) => {
            let of_controller = actuators_of_controller(spec, names)?;
            if matches!(control.actuators, Some(Selection::Names(_))) && listed != of_controller {
                let say = |v: &[usize]| v.iter().map(|&a| names.actuators[a].as_str()).collect::<Vec<_>>();
                return problem(format!(
                    "control.actuators {:?} differ from the actuators of the controller's joints, in its order: {:?}",
                    say(&listed),
                    say(&of_controller)
                ));
            }
            of_controller
        }
    };
    if actuators.is_empty() {
        return problem("control.actuators: the model has no actuators to drive");
    }
    for (k, &a) in actuators.iter().enumerate() {
        if actuators[..k].contains(&a) {
            return problem(format!(
                "control.actuators: {:?} is listed twice",
                names.actuators[a]
            ));
        }
        check_interface(model, a, &names.actuators[a], control.command_interface)?;
        let [lo, hi] = model.actuator_ctrlrange()[a];
        if !model.actuator_ctrllimited()[a] || !(lo < hi) {
            return problem(format!(
                "control.actuators: actuator {:?} has no control range (ctrlrange and \
                 ctrllimited in the MJCF); the policy's action bounds come from it",
                names.actuators[a]
            ));
        }
    }
    let actuator_names: Vec<String> = actuators.iter().map(|&a| names.actuators[a].clone()).collect();
    if let Some(safe) = &control.safe_command {
        if safe.len() != actuators.len() {
            return problem(format!(
                "control.safe_command: {} values, but the task drives {} actuators ({})",
                safe.len(),
                actuators.len(),
                actuator_names.join(", ")
            ));
        }
        for (k, (&v, &a)) in safe.iter().zip(&actuators).enumerate() {
            let [lo, hi] = model.actuator_ctrlrange()[a];
            if !(v.is_finite() && lo <= v && v <= hi) {
                return problem(format!(
                    "control.safe_command[{k}]: {v} for actuator {:?} is outside its ctrlrange [{lo}, {hi}]",
                    names.actuators[a]
                ));
            }
        }
    }
    Ok((actuators, actuator_names))
}

/// `control.action: delta`: checked against the interface and the actuators, each of
/// which must drive a hinge or a slide, whose measured position the step starts from.
fn resolve_delta(
    control: &ControlText,
    model: &MjModel,
    actuators: &[usize],
    actuator_names: &[String],
) -> std::result::Result<Option<DeltaAction>, Problem> {
    let max = match (control.action, control.max_delta) {
        (ActionMode::Absolute, None) => return Ok(None),
        (ActionMode::Absolute, Some(_)) => {
            return problem("control.max_delta: only with action: delta (the action is the command itself)")
        }
        (ActionMode::Delta, None) => {
            return problem(
                "control.action: delta needs control.max_delta, the largest step per control step \
                 (rad, or m on a slide), which bounds the action",
            )
        }
        (ActionMode::Delta, Some(max)) if !(max.is_finite() && max > 0.0) => {
            return problem(format!("control.max_delta: {max}; give a positive step"))
        }
        (ActionMode::Delta, Some(max)) => max,
    };
    if control.command_interface != CommandInterface::Position {
        return problem(format!(
            "control.action: delta is a step towards a target position, but command_interface is {}",
            control.command_interface.as_str()
        ));
    }
    let mut qpos = Vec::with_capacity(actuators.len());
    for (&a, name) in actuators.iter().zip(actuator_names) {
        let joint = (model.actuator_trntype()[a] == mujoco_rs::prelude::MjtTrn::mjTRN_JOINT)
            .then(|| model.actuator_trnid()[a][0] as usize)
            .filter(|&j| matches!(model.jnt_type()[j], MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE));
        match joint {
            Some(j) => qpos.push(model.jnt_qposadr()[j] as usize),
            None => {
                return problem(format!(
                    "control.action: delta: actuator {name:?} does not drive a hinge or a slide, \
                     so it has no measured position to step from"
                ))
            }
        }
    }
    Ok(Some(DeltaAction { max, qpos }))
}

/// `observation`: each term's slice of MuJoCo's data.
fn resolve_observation(terms: &[ObservationTerm], names: &Lookup) -> std::result::Result<Vec<Term>, Problem> {
    if terms.is_empty() {
        return problem("observation: give at least one term");
    }
    let model = names.model;
    let mut out = Vec::new();
    for (k, term) in terms.iter().enumerate() {
        let key = |inner: &str| format!("observation[{k}].{inner}");
        let term = match term {
            ObservationTerm::JointPositions(t) => joints_term(t, true, k, names)?,
            ObservationTerm::JointVelocities(t) => joints_term(t, false, k, names)?,
            ObservationTerm::Sensors(t) => {
                let mut idx = Vec::new();
                for (i, n) in t.names.iter().enumerate() {
                    let s = names.sensor(n, &key(&format!("sensors.names[{i}]")))?;
                    let (adr, dim) = (model.sensor_adr()[s] as usize, model.sensor_dim()[s] as usize);
                    idx.extend(adr..adr + dim);
                }
                Term {
                    source: Source::Sensors(idx),
                    clip: check_clip(t.clip, &key("sensors.clip"))?,
                    scale: check_scale(t.scale, &key("sensors.scale"))?,
                }
            }
            ObservationTerm::BodyPositions(t) | ObservationTerm::BodyVelocities(t) => {
                let positions = matches!(term, ObservationTerm::BodyPositions(_));
                let kind = if positions { "body_positions" } else { "body_velocities" };
                let bodies = t
                    .names
                    .iter()
                    .enumerate()
                    .map(|(i, n)| names.body(n, &key(&format!("{kind}.names[{i}]"))))
                    .collect::<std::result::Result<Vec<_>, _>>()?;
                let source = if positions {
                    Source::BodyPositions(bodies)
                } else {
                    Source::BodyVelocities(bodies)
                };
                Term {
                    source,
                    clip: check_clip(t.clip, &key(&format!("{kind}.clip")))?,
                    scale: check_scale(t.scale, &key(&format!("{kind}.scale")))?,
                }
            }
            ObservationTerm::Offset(t) => Term {
                source: Source::Offset(
                    resolve_point(&t.from, &key("offset.from"), names)?,
                    resolve_point(&t.to, &key("offset.to"), names)?,
                ),
                clip: check_clip(t.clip, &key("offset.clip"))?,
                scale: check_scale(t.scale, &key("offset.scale"))?,
            },
            ObservationTerm::BaseGravity(t) | ObservationTerm::BaseAngularVelocity(t) | ObservationTerm::BaseLinearVelocity(t) => {
                let kind = match term {
                    ObservationTerm::BaseGravity(_) => "base_gravity",
                    ObservationTerm::BaseAngularVelocity(_) => "base_angular_velocity",
                    _ => "base_linear_velocity",
                };
                let (qpos, dof) = free_joint_of(model, &key(kind))?;
                Term {
                    source: match term {
                        ObservationTerm::BaseGravity(_) => Source::BaseGravity { qpos },
                        ObservationTerm::BaseAngularVelocity(_) => Source::BaseAngularVelocity { dof },
                        _ => Source::BaseLinearVelocity { qpos, dof },
                    },
                    clip: check_clip(t.clip, &key(&format!("{kind}.clip")))?,
                    scale: check_scale(t.scale, &key(&format!("{kind}.scale")))?,
                }
            }
        };
        out.push(term);
    }
    Ok(out)
}

/// The `qpos` and `qvel` addresses of the model's one free joint (its floating base).
fn free_joint_of(model: &MjModel, key: &str) -> std::result::Result<(usize, usize), Problem> {
    let free: Vec<usize> = (0..model.njnt() as usize)
        .filter(|&j| model.jnt_type()[j] == MjtJoint::mjJNT_FREE)
        .collect();
    match free.as_slice() {
        [j] => Ok((model.jnt_qposadr()[*j] as usize, model.jnt_dofadr()[*j] as usize)),
        [] => problem(format!("{key}: the model has no floating base (a free joint; a URDF robot gets one with robot.base: floating)")),
        _ => problem(format!("{key}: the model has {} free joints; a base term needs one floating base", free.len())),
    }
}

/// A `joint_positions` (`positions`) or `joint_velocities` term, the `k`-th.
fn joints_term(t: &JointsTerm, positions: bool, k: usize, names: &Lookup) -> std::result::Result<Term, Problem> {
    let model = names.model;
    let kind = if positions { "joint_positions" } else { "joint_velocities" };
    let key = |inner: &str| format!("observation[{k}].{kind}.{inner}");
    let njnt = model.njnt() as usize;
    let chosen: Vec<usize> = match &t.joints {
        None => (0..njnt).collect(),
        Some(Selection::Keyword(w)) if w == "all" => (0..njnt).collect(),
        Some(Selection::Keyword(w)) => {
            return problem(format!("{}: {w:?}: give `all` or a list of joint names", key("joints")))
        }
        Some(Selection::Names(list)) => list
            .iter()
            .enumerate()
            .map(|(i, n)| names.joint(n, &key(&format!("joints[{i}]"))))
            .collect::<std::result::Result<_, _>>()?,
    };
    let mut excluded = Vec::new();
    for (i, n) in t.exclude.iter().enumerate() {
        let j = names.joint(n, &key(&format!("exclude[{i}]")))?;
        if !chosen.contains(&j) {
            return problem(format!(
                "{}: joint {n:?} is not among the chosen joints",
                key(&format!("exclude[{i}]"))
            ));
        }
        excluded.push(j);
    }
    let jnt_type = model.jnt_type();
    let mut idx = Vec::new();
    for j in chosen.into_iter().filter(|j| !excluded.contains(j)) {
        let (nq, nv) = joint_widths(jnt_type[j]);
        if positions {
            let a = model.jnt_qposadr()[j] as usize;
            idx.extend(a..a + nq);
        } else {
            let a = model.jnt_dofadr()[j] as usize;
            idx.extend(a..a + nv);
        }
    }
    let source = if positions {
        Source::Qpos(idx)
    } else {
        Source::Qvel(idx)
    };
    Ok(Term {
        source,
        clip: check_clip(t.clip, &key("clip"))?,
        scale: check_scale(t.scale, &key("scale"))?,
    })
}

/// `reset`, resolved: the data at the reset state, that state, and the noise around it.
struct Reset {
    data: Data,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    qpos_noise: TaggedNoise,
    qvel_noise: TaggedNoise,
    joint_noise: Vec<(usize, f64)>,
}

fn resolve_reset(reset: &ResetText, model: &Arc<MjModel>, names: &Lookup) -> std::result::Result<Reset, Problem> {
    let mut data =
        MjData::try_new(model.clone()).map_err(|e| Problem(format!("model: MuJoCo cannot make its data: {e}")))?;
    if let Some(name) = &reset.keyframe {
        let keys = names_of(model, MjtObjBase::mjOBJ_KEY, model.nkey() as usize);
        let k = find(names.model, MjtObjBase::mjOBJ_KEY, "keyframe", name, "reset.keyframe", &keys)?;
        data.reset_keyframe(k)
            .map_err(|e| Problem(format!("reset.keyframe: {e}")))?;
    } else {
        data.reset();
    }
    for (adr, value) in one_dof_joints(&reset.joint_positions, "reset.joint_positions", (model, names), f64::is_finite, "finite")? {
        data.qpos_mut()[adr] = value;
    }
    let tagged = |n: Noise, key: &str| {
        let t = match n {
            Noise::Uniform(w) | Noise::Tagged(TaggedNoise::Uniform(w)) => TaggedNoise::Uniform(w),
            Noise::Tagged(TaggedNoise::Normal(s)) => TaggedNoise::Normal(s),
        };
        match t {
            TaggedNoise::Uniform(w) | TaggedNoise::Normal(w) if !(w.is_finite() && w >= 0.0) => {
                problem(format!("{key}: {w} must be a finite number >= 0"))
            }
            _ => Ok(t),
        }
    };
    Ok(Reset {
        qpos: data.qpos().to_vec(),
        qvel: data.qvel().to_vec(),
        qpos_noise: tagged(reset.qpos_noise, "reset.qpos_noise")?,
        joint_noise: one_dof_joints(
            &reset.joint_noise,
            "reset.joint_noise",
            (model, names),
            |w| w.is_finite() && w >= 0.0,
            "a finite half-width >= 0",
        )?,
        qvel_noise: tagged(reset.qvel_noise, "reset.qvel_noise")?,
        data,
    })
}

/// A map of hinge or slide names to numbers, as (qpos address, number); each number must
/// pass `valid`, else the error says it is not `what`.
fn one_dof_joints(
    map: &std::collections::BTreeMap<String, f64>,
    key: &str,
    (model, names): (&MjModel, &Lookup),
    valid: fn(f64) -> bool,
    what: &str,
) -> std::result::Result<Vec<(usize, f64)>, Problem> {
    map.iter()
        .map(|(joint, &value)| {
            let key = format!("{key}.{joint}");
            let j = names.joint(joint, &key)?;
            if !matches!(model.jnt_type()[j], MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE) {
                return problem(format!("{key}: joint {joint:?} is not a hinge or slide"));
            }
            if !valid(value) {
                return problem(format!("{key}: {value} is not {what}"));
            }
            Ok((model.jnt_qposadr()[j] as usize, value))
        })
        .collect()
}

/// `terminate_when`: the healthy region, one `(quantity, min, max)` per bound.
fn resolve_termination(bounds: &[Bound], names: &Lookup) -> std::result::Result<Vec<(Quantity, f64, f64)>, Problem> {
    let model = names.model;
    let jnt_type = model.jnt_type();
    let mut healthy_bounds = Vec::new();
    for (k, b) in bounds.iter().enumerate() {
        let key = |inner: &str| format!("terminate_when[{k}].{inner}");
        let quantity = match (&b.joint, &b.body_height, &b.sensor) {
            (Some(j), None, None) => {
                let id = names.joint(j, &key("joint"))?;
                if joint_widths(jnt_type[id]) != (1, 1) {
                    return problem(format!("{}: joint {j:?} is not a hinge or slide", key("joint")));
                }
                Quantity::Qpos(model.jnt_qposadr()[id] as usize)
            }
            (None, Some(name), None) => Quantity::BodyHeight(names.body(name, &key("body_height"))?),
            (None, None, Some(name)) => {
                let s = names.sensor(name, &key("sensor"))?;
                if model.sensor_dim()[s] != 1 {
                    return problem(format!("{}: sensor {name:?} is not a scalar", key("sensor")));
                }
                Quantity::Sensor(model.sensor_adr()[s] as usize)
            }
            _ => {
                return problem(format!(
                    "terminate_when[{k}]: give exactly one of joint, body_height or sensor"
                ))
            }
        };
        let (lo, hi) = (b.min.unwrap_or(f64::NEG_INFINITY), b.max.unwrap_or(f64::INFINITY));
        if b.min.is_none() && b.max.is_none() || !(lo < hi) {
            return problem(format!("terminate_when[{k}]: give min, max or both, with min < max"));
        }
        healthy_bounds.push((quantity, lo, hi));
    }
    Ok(healthy_bounds)
}

/// The forward and distance terms of a resolved reward.
type ResolvedReward = (Option<(usize, f64)>, Option<(Point, Point, f64)>);

/// A `{body: NAME}` or `{site: NAME}` point of the model.
fn resolve_point(p: &PointText, key: &str, names: &Lookup) -> std::result::Result<Point, Problem> {
    match (&p.body, &p.site) {
        (Some(b), None) => Ok(Point::Body(names.body(b, &format!("{key}.body"))?)),
        (None, Some(s)) => Ok(Point::Site(names.site(s, &format!("{key}.site"))?)),
        _ => problem(format!("{key}: give exactly one of body or site")),
    }
}

/// `reward`: its forward and distance terms (the healthy and control-cost weights are
/// numbers, checked finite).
fn resolve_reward(reward: &RewardText, names: &Lookup) -> std::result::Result<ResolvedReward, Problem> {
    let forward = match &reward.forward {
        Some(f) => Some((names.body(&f.body, "reward.forward.body")?, f.weight)),
        None => None,
    };
    let point = |p: &PointText, key: &str| resolve_point(p, key, names);
    let distance = match &reward.distance {
        Some(d) => Some((
            point(&d.from, "reward.distance.from")?,
            point(&d.to, "reward.distance.to")?,
            d.weight,
        )),
        None => None,
    };
    for (key, v) in [
        ("reward.healthy", reward.healthy),
        ("reward.control_cost", reward.control_cost),
    ] {
        if !v.is_finite() {
            return problem(format!("{key}: {v} is not a finite number"));
        }
    }
    Ok((forward, distance))
}

fn check_clip(clip: Option<[f64; 2]>, key: &str) -> std::result::Result<Option<[f64; 2]>, Problem> {
    match clip {
        Some([lo, hi]) if !(lo < hi) => problem(format!("{key}: [{lo}, {hi}] needs lo < hi")),
        other => Ok(other),
    }
}

fn check_scale(scale: Option<f64>, key: &str) -> std::result::Result<f64, Problem> {
    match scale {
        None => Ok(1.0),
        Some(f) if f.is_finite() && f > 0.0 => Ok(f),
        Some(f) => problem(format!("{key}: {f} needs a finite factor > 0")),
    }
}

/// An actuator's MuJoCo kind must fit the command interface the task declares: a command
/// meant as a position sent to a motor is a torque of that many N·m.
fn check_interface(
    model: &MjModel,
    a: usize,
    name: &str,
    interface: CommandInterface,
) -> std::result::Result<(), Problem> {
    let bias = model.actuator_biastype()[a];
    let prm = model.actuator_biasprm()[a];
    let kind = match bias {
        MjtBias::mjBIAS_NONE => CommandInterface::Effort,
        MjtBias::mjBIAS_AFFINE if prm[1] < 0.0 => CommandInterface::Position,
        MjtBias::mjBIAS_AFFINE if prm[1] == 0.0 && prm[2] < 0.0 => CommandInterface::Velocity,
        _ => {
            return problem(format!(
                "control.command_interface: actuator {name:?} is neither a motor nor a \
                 position or velocity servo (bias type {bias:?}); liayn cannot say what its \
                 commands mean"
            ))
        }
    };
    if kind != interface {
        return problem(format!(
            "control.command_interface: is {}, but actuator {name:?} takes {} commands \
             (a {} actuator in the MJCF)",
            interface.as_str(),
            kind.as_str(),
            match kind {
                CommandInterface::Effort => "motor",
                CommandInterface::Position => "position",
                CommandInterface::Velocity => "velocity",
            }
        ));
    }
    Ok(())
}

/// Whether an env name is a task file's path rather than a name.
pub fn looks_like_task_file(name: &str) -> bool {
    name.ends_with(".yaml") || name.ends_with(".yml")
}

/// Reads and checks a task file against its compiled model.
pub(crate) fn load(path: &str) -> Result<FileTask> {
    let fail = |reason: String| EnvError::TaskFile {
        path: path.to_string(),
        reason,
    };
    let absolute = Path::new(path)
        .canonicalize()
        .map_err(|e| fail(format!("cannot read it: {e}")))?;
    let text = std::fs::read_to_string(&absolute).map_err(|e| fail(format!("cannot read it: {e}")))?;
    // Enums as one-key maps (`- joint_positions: {..}`), not YAML tags.
    let parsed: TaskFileText =
        serde_yaml_ng::with::singleton_map_recursive::deserialize(serde_yaml_ng::Deserializer::from_str(&text))
            .map_err(|e| fail(e.to_string()))?;
    resolve(parsed, &absolute).map_err(|Problem(p)| fail(p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Env;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A cart on a rail (slide `x`) carrying a pole (hinge `swing`); a motor on each, and
    /// a position servo on the pole; a keyframe, a sensor and a site.
    const MODEL: &str = r#"<mujoco model="cart">
  <option timestep="0.01"/>
  <worldbody>
    <body name="goal" pos="1 0 0"><geom type="sphere" size="0.05" contype="0" conaffinity="0"/></body>
    <body name="cart" pos="0 0 0.5">
      <joint name="x" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <body name="pole">
        <joint name="swing" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="1"/>
        <site name="tip" pos="0 0 0.5"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="x" ctrlrange="-2 2" ctrllimited="true"/>
    <motor name="twist" joint="swing" ctrlrange="-1 1" ctrllimited="true"/>
    <position name="hold" joint="swing" kp="5" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
  <sensor><jointpos name="swing_angle" joint="swing"/></sensor>
  <keyframe><key name="tilted" qpos="0.25 0.5"/></keyframe>
</mujoco>"#;

    const TASK: &str = r#"
name: NAME
model: cart.xml
control:
  frame_skip: 2
  actuators: [twist, push]
  command_interface: effort
observation:
  - joint_positions: {}
  - joint_velocities: {clip: [-1, 1]}
  - sensors: {names: [swing_angle]}
  - body_positions: {names: [pole]}
reset:
  keyframe: tilted
horizon: 7
terminate_when:
  - {joint: swing, min: -1.0, max: 1.0}
reward:
  forward: {body: cart, weight: 2.0}
  healthy: 0.5
  control_cost: 0.1
  distance: {from: {site: tip}, to: {body: goal}}
"#;

    /// A fresh directory holding the model and a task file (with a unique task name).
    fn write_task(task: &str) -> (PathBuf, String) {
        static COUNT: AtomicUsize = AtomicUsize::new(0);
        let n = COUNT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("liayn_task_file_{}_{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("cart.xml"), MODEL).unwrap();
        let name = format!("cart_{n}");
        let path = dir.join("task.yaml");
        std::fs::write(&path, task.replace("NAME", &name)).unwrap();
        (path, name)
    }

    #[test]
    fn a_task_is_opened_where_it_is_used_and_shared_from_there_with_no_registry() {
        // Two files whose tasks share a name: each handle is its own file's.
        let (a, _) = write_task(&TASK.replace("NAME", "twin"));
        let (b, _) = write_task(&TASK.replace("NAME", "twin").replace("horizon: 7", "horizon: 9"));
        let (ta, tb) = (
            crate::TaskHandle::open(a.to_str().unwrap()).unwrap(),
            crate::TaskHandle::open(b.to_str().unwrap()).unwrap(),
        );
        assert_eq!((ta.name(), tb.name()), ("twin", "twin"));
        assert_eq!((ta.spec().horizon, tb.spec().horizon), (7, 9));
        assert_ne!(ta, tb);
        assert_eq!(tb.path(), Some(b.canonicalize().unwrap().as_path()));
        // A task file's name is not an env name anywhere: only its path opens it.
        assert!(matches!(crate::TaskHandle::open("twin"), Err(EnvError::UnknownEnv { .. })));
        // Envs built from one handle share its compiled model and its file, read once.
        std::fs::remove_file(&a).unwrap();
        let (e1, e2) = (Env::with_task(&ta, 1).unwrap(), Env::with_task(&ta, 2).unwrap());
        assert_eq!(e1.task(), &ta);
        assert_eq!(e1.model_xml(), e2.model_xml());
        assert!(crate::TaskHandle::open(a.to_str().unwrap()).is_err(), "the file is gone; the handle still works");
    }

    fn load_error(task: &str) -> String {
        let (path, _) = write_task(task);
        match Env::new(path.to_str().unwrap(), 0) {
            Ok(_) => panic!("the task file was accepted:\n{task}"),
            Err(e) => {
                assert!(matches!(e, EnvError::TaskFile { .. }), "{e:?}");
                e.to_string()
            }
        }
    }

    /// The cart task, randomised as `randomize` says (its keyframe and no reset noise).
    fn randomized(randomize: &str) -> Env {
        let (path, _) = write_task(&format!("{TASK}randomize: {randomize}\n"));
        Env::new(path.to_str().unwrap(), 7).unwrap()
    }

    /// The task with `control.controllers` naming `controllers` (written beside it).
    fn with_controllers(control: &str, controllers: &str) -> std::result::Result<Env, String> {
        let task = TASK.replace("  frame_skip: 2\n  actuators: [twist, push]\n", control);
        let (path, _) = write_task(&task);
        std::fs::write(path.parent().unwrap().join("controllers.yaml"), controllers).unwrap();
        Env::new(path.to_str().unwrap(), 0).map_err(|e| e.to_string())
    }

    const CONTROLLERS: &str = "\
controller_manager:
  ros__parameters:
    update_rate: 50
    cart_controller:
      type: effort_controllers/JointGroupEffortController
cart_controller:
  ros__parameters:
    joints: [swing, x]
";

    #[test]
    fn a_controller_manager_file_gives_the_rate_the_actuators_and_their_order() {
        let named = "  controllers: controllers.yaml\n  controller: cart_controller\n";
        let env = with_controllers(named, CONTROLLERS).unwrap();
        // 50 Hz over the model's 10 ms: frame_skip 2; the controller's joints swing, x are
        // the actuators twist, push.
        assert_eq!(env.spec().frame_skip, 2);
        assert_eq!(env.actuator_names(), ["twist", "push"]);
        let only_x = CONTROLLERS.replace("[swing, x]", "[x]");
        assert_eq!(with_controllers(named, &only_x).unwrap().actuator_names(), ["push"]);
        // Given twice, they must agree.
        let e = with_controllers(&format!("  rate_hz: 25\n{named}"), CONTROLLERS).err().unwrap();
        assert!(e.contains("rate_hz is 25 Hz, but the controller_manager's update_rate is 50 Hz"), "{e}");
        let e = with_controllers(&format!("  actuators: [push, twist]\n{named}"), CONTROLLERS).err().unwrap();
        assert!(e.contains("differ from the actuators of the controller's joints"), "{e}");
        // A joint nothing drives, an interface the task does not command, a missing file.
        let e = with_controllers(named, &CONTROLLERS.replace("[swing, x]", "[swing, hinge9]")).err().unwrap();
        assert!(e.contains("joints[1] \"hinge9\" has no actuator"), "{e}");
        let e = with_controllers(named, &CONTROLLERS.replace("effort_controllers/JointGroupEffortController", "position_controllers/JointGroupPositionController")).err().unwrap();
        assert!(e.contains("command_interface is effort, but controller \"cart_controller\"") && e.contains("commands position"), "{e}");
        let e = with_controllers("  controllers: nowhere.yaml\n  controller: cart_controller\n", CONTROLLERS).err().unwrap();
        assert!(e.contains("control.controllers") && e.contains("nowhere.yaml"), "{e}");
        let e = with_controllers("  controllers: controllers.yaml\n", CONTROLLERS).err().unwrap();
        assert!(e.contains("go together"), "{e}");
    }

    fn rollout(env: &mut Env, actions: &[[f64; 2]]) -> Vec<Vec<f64>> {
        env.reset();
        actions.iter().map(|a| env.step(a).unwrap().obs).collect()
    }

    #[test]
    fn randomized_dynamics_are_drawn_per_episode_from_the_seed_within_their_ranges() {
        let text = "{mass: [0.5, 2.0], friction: [0.7, 1.3], actuator_gain: [0.9, 1.1], latency_steps: [0, 3]}";
        let mut env = randomized(text);
        let mut draws = Vec::new();
        for _ in 0..20 {
            env.reset();
            draws.push(env.dynamics().unwrap().clone());
        }
        for d in &draws {
            assert_eq!(d.mass[0], 1.0, "the world body keeps its mass");
            assert!(d.mass[1..].iter().all(|m| (0.5..=2.0).contains(m)), "{d:?}");
            assert!((0.7..=1.3).contains(&d.friction) && d.latency_steps <= 3);
            assert!(d.actuator_gain.iter().all(|g| (0.9..=1.1).contains(g)));
        }
        assert!(draws.windows(2).all(|w| w[0] != w[1]), "every episode draws anew");
        assert!((0..=3).all(|k| draws.iter().any(|d| d.latency_steps == k)), "every latency comes up");
        let mut again = randomized(text);
        for d in &draws {
            again.reset();
            assert_eq!(again.dynamics(), Some(d), "the same seed draws the same dynamics");
        }
        let mut plain = Env::new(write_task(TASK).0.to_str().unwrap(), 7).unwrap();
        plain.reset();
        assert_eq!(plain.dynamics(), None, "no randomize: section, the nominal model");
        let e = load_error(&format!("{TASK}randomize: {{mass: [1.2, 0.8]}}\n"));
        assert!(e.contains("randomize.mass: [1.2, 0.8] is not a range"), "{e}");
        let e = load_error(&format!("{TASK}randomize: {{push: {{body: wagon, every_steps: 5, force: 1}}}}\n"));
        assert!(e.contains("randomize.push.body: \"wagon\""), "{e}");
    }

    #[test]
    fn a_late_action_is_the_one_given_latency_steps_before() {
        let actions: Vec<[f64; 2]> = (0..8).map(|k| [0.3 * (k as f64).sin(), 1.0 - 0.25 * k as f64]).collect();
        let mut late = randomized("{latency_steps: [2, 2]}");
        let delayed: Vec<[f64; 2]> = (0..8).map(|k| actions[k.max(2) - 2]).collect();
        let mut on_time = Env::new(write_task(TASK).0.to_str().unwrap(), 7).unwrap();
        // No reset noise in the cart task: the same start, so the same states step by step.
        assert_eq!(rollout(&mut late, &actions), rollout(&mut on_time, &delayed));
    }

    #[test]
    fn set_dynamics_scale_the_model_and_the_nominal_ones_change_nothing() {
        let actions = [[0.5, 1.0]; 6];
        let mut env = randomized("{observation_noise: 0.0}");
        let nominal_run = {
            env.fix_dynamics(Some(env.nominal_dynamics())).unwrap();
            rollout(&mut env, &actions)
        };
        let mut plain = Env::new(write_task(TASK).0.to_str().unwrap(), 7).unwrap();
        assert_eq!(nominal_run, rollout(&mut plain, &actions), "scales of 1 leave the model as it is");
        let mut heavy = env.nominal_dynamics();
        heavy.mass.iter_mut().skip(1).for_each(|m| *m = 2.0);
        env.fix_dynamics(Some(heavy.clone())).unwrap();
        let heavy_run = rollout(&mut env, &actions);
        assert_eq!(env.dynamics(), Some(&heavy));
        // Gravity scales with the mass, the motors' forces do not: the pushed cart moves
        // less far (obs[0] is the cart's position).
        assert!(heavy_run[5][0].abs() < nominal_run[5][0].abs(), "{heavy_run:?} vs {nominal_run:?}");
        env.fix_dynamics(None).unwrap();
        assert_eq!(rollout(&mut env, &actions), nominal_run, "back to the task's own (here nominal) model");
        let mut wrong = env.nominal_dynamics();
        wrong.actuator_gain.push(1.0);
        assert!(env.fix_dynamics(Some(wrong)).is_err());
    }

    #[test]
    fn pushes_and_observation_noise_act_on_the_episode() {
        let actions = [[0.0, 0.0]; 12];
        let mut plain = Env::new(write_task(TASK).0.to_str().unwrap(), 7).unwrap();
        let still = rollout(&mut plain, &actions);
        let mut pushed = randomized("{push: {body: cart, every_steps: 3, force: 50}}");
        let moved = rollout(&mut pushed, &actions);
        assert_eq!(moved[..2], still[..2], "no push before step 3");
        assert_ne!(moved[4][0], still[4][0], "the cart is pushed along its rail");
        let mut noisy = randomized("{observation_noise: 0.01}");
        let seen = rollout(&mut noisy, &actions);
        let errors: Vec<f64> = seen.iter().zip(&still).flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| x - y)).collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((0.005..0.02).contains(&rms), "noise of std 0.01 on the observation, rms {rms}");
    }

    #[test]
    fn a_control_rate_gives_the_frame_skip_and_joint_positions_set_the_reset() {
        let task = TASK
            .replace("frame_skip: 2", "rate_hz: 50")
            .replace("keyframe: tilted", "keyframe: tilted\n  joint_positions: {swing: 0.3}");
        let (path, _) = write_task(&task);
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        assert_eq!(env.spec().frame_skip, 2, "50 Hz over 10 ms steps");
        env.reset();
        assert_eq!(env.qpos(), [0.25, 0.3], "the keyframe's cart, the given swing");
        let (path, _) = write_task(&task.replace("joint_positions: {swing: 0.3}", "joint_positions: {swing: 0.3}\n  joint_noise: {swing: 0.1}"));
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        let swings: Vec<f64> = (0..5).map(|_| { env.reset(); env.qpos()[1] }).collect();
        assert!(swings.iter().all(|s| (0.2..=0.4).contains(s)), "{swings:?}");
        assert!(swings.windows(2).all(|w| w[0] != w[1]), "drawn per reset: {swings:?}");
        assert_eq!(env.qpos()[0], 0.25, "the other joints keep their start");
    }

    #[test]
    fn a_task_file_maps_names_to_the_models_data() {
        let (path, name) = write_task(TASK);
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        let spec = *env.spec();
        assert_eq!(
            (spec.name, spec.obs_dim, spec.act_dim),
            (name.as_str(), 2 + 2 + 1 + 3, 2)
        );
        assert_eq!((spec.horizon, spec.frame_skip, spec.timestep), (7, 2, 0.01));
        assert_eq!(env.actuator_names(), ["twist", "push"]);
        assert_eq!(
            (env.action_low(), env.action_high()),
            (&[-1.0, -2.0][..], &[1.0, 2.0][..])
        );
        assert_eq!(env.joint_names(), ["x", "swing"]);
        let info = env.task().task_file_info().unwrap();
        assert_eq!(info.path, path.canonicalize().unwrap());
        assert_eq!(env.task().path(), Some(info.path.as_path()));
        assert_eq!(info.command_interface, CommandInterface::Effort);
        assert!(info.has_reward);
        assert_eq!(info.safe_command, None);

        // No noise: the reset is the keyframe.
        let obs = env.reset();
        assert_eq!(env.qpos(), [0.25, 0.5]);
        assert_eq!(&obs[..5], &[0.25, 0.5, 0.0, 0.0, 0.5]);

        // Action entry 0 drives `twist` (ctrl 1), entry 1 `push` (ctrl 0); `hold` stays at 0.
        let x0 = env.qpos()[0];
        let step = env.step(&[0.0, 2.0]).unwrap();
        assert!(env.qpos()[0] > x0, "the cart was pushed forward");
        // The body's frame as MuJoCo computed it inside the last physics step (as Gym's Ant
        // reads `xpos`): it lags the integrated `qpos` by a physics step, so from rest, under
        // a constant push, it has moved less.
        let from_qpos = 2.0 * (env.qpos()[0] - x0) / 0.02;
        assert!(step.terms.forward > 0.0 && step.terms.forward < from_qpos);
        assert_eq!(step.terms.healthy, 0.5);
        assert!((step.terms.control_cost - 0.1 * 4.0).abs() < 1e-12);
        assert!(step.terms.distance_cost > 0.0);
        let t = step.terms;
        assert!((step.reward - (t.forward + t.healthy - t.control_cost - t.distance_cost)).abs() < 1e-12);
        assert!(!step.terminated && !step.truncated);
        assert!(step.obs[2..4].iter().all(|v| v.abs() <= 1.0), "velocities are clipped");

        // Tilting the pole past 1 rad leaves the healthy region.
        env.set_state(&[0.0, 1.2], &[0.0, 0.0]).unwrap();
        let s = env.step(&[0.0, 0.0]).unwrap();
        assert!(s.terminated, "{:?} {:?}", env.qpos(), s);
        for _ in 0..5 {
            env.step(&[0.0, 0.0]).unwrap();
        }
        assert!(env.step(&[0.0, 0.0]).unwrap().truncated, "horizon 7");
    }

    #[test]
    fn a_safe_command_is_read_in_action_order() {
        let task = TASK.replace(
            "command_interface: effort",
            "command_interface: effort\n  safe_command: [0.5, -1.5]",
        );
        let (path, _) = write_task(&task);
        let info = crate::TaskHandle::open(path.to_str().unwrap()).unwrap().task_file_info().unwrap();
        assert_eq!(info.safe_command, Some(vec![0.5, -1.5]));
    }

    #[test]
    fn a_delta_action_steps_from_the_measured_position() {
        let delta = TASK
            .replace("actuators: [twist, push]", "actuators: [hold]")
            .replace("command_interface: effort", "command_interface: position\n  action: delta\n  max_delta: 0.1");
        let (path, _) = write_task(&delta);
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        assert_eq!((env.action_low(), env.action_high()), (&[-1.0][..], &[1.0][..]));
        assert_eq!(env.command_bounds(), (&[-1.0][..], &[1.0][..]));
        let info = env.task().task_file_info().unwrap();
        assert_eq!((info.action, info.max_delta), (ActionMode::Delta, Some(0.1)));
        env.reset();
        // The keyframe's swing is 0.5: an action of 0.5, a step of 0.05, targets 0.55, and
        // a command of 0.55 is that action; the target stays within the servo's range.
        assert!((env.command_of_action(&[0.5])[0] - 0.55).abs() < 1e-12);
        assert!((env.action_of_command(&[0.55])[0] - 0.5).abs() < 1e-12);
        env.set_state(&[0.0, 0.98], &[0.0, 0.0]).unwrap();
        assert_eq!(*env.command_of_action(&[1.0]), [1.0], "clamped to ctrlrange");
        // Stepping with the same command in either form moves the same.
        let absolute = delta.replace("\n  action: delta\n  max_delta: 0.1", "");
        let (absolute, _) = write_task(&absolute);
        let (mut a, mut b) = (Env::new(path.to_str().unwrap(), 0).unwrap(), Env::new(absolute.to_str().unwrap(), 0).unwrap());
        assert_eq!(b.task().task_file_info().unwrap().action, ActionMode::Absolute);
        a.reset();
        b.reset();
        for k in 0..20 {
            let target = 0.3 + 0.02 * k as f64;
            let step = a.action_of_command(&[target]);
            a.step(&step).unwrap();
            b.step(&[target]).unwrap();
        }
        assert!(a.qpos().iter().zip(b.qpos()).all(|(x, y)| (x - y).abs() < 1e-9), "{:?} {:?}", a.qpos(), b.qpos());
        // The joints a delta steps from are needed from a joint state, observed or not.
        let names: Vec<String> = vec!["x".into()];
        let err = env.joint_state_map(&names, true).unwrap_err().to_string();
        assert!(err.contains("swing"), "{err}");

        let cases: &[(&str, &str, &[&str])] = &[
            ("max_delta: 0.1", "max_delta: 0", &["control.max_delta: 0"]),
            ("\n  max_delta: 0.1", "", &["needs control.max_delta"]),
            ("action: delta\n  ", "", &["max_delta: only with action: delta"]),
        ];
        for (from, to, want) in cases {
            let (path, _) = write_task(&delta.replace(from, to));
            let err = crate::TaskHandle::open(path.to_str().unwrap()).unwrap_err().to_string();
            for w in *want {
                assert!(err.contains(w), "{from} -> {to}: {err}");
            }
        }
        let effort = TASK.replace("command_interface: effort", "command_interface: effort\n  action: delta\n  max_delta: 0.1");
        let (path, _) = write_task(&effort);
        let err = crate::TaskHandle::open(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("command_interface is effort"), "{err}");
    }

    #[test]
    fn an_offset_term_is_the_vector_from_one_point_to_the_other() {
        let task = TASK.replace(
            "  - body_positions: {names: [pole]}\n",
            "  - offset: {from: {site: tip}, to: {body: goal}, clip: [-10, 10]}\n",
        );
        let (path, _) = write_task(&task);
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        let obs = env.reset();
        // The keyframe: cart at x 0.25, pole tilted 0.5 rad about y, its tip 0.5 m up it;
        // the goal at (1, 0, 0).
        let tip = [0.25 + 0.5 * 0.5f64.sin(), 0.0, 0.5 + 0.5 * 0.5f64.cos()];
        let want = [1.0 - tip[0], -tip[1], -tip[2]];
        let got = &obs[obs.len() - 3..];
        assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-9), "{got:?} {want:?}");
        let (bad, _) = write_task(&task.replace("to: {body: goal}", "to: {body: nowhere}"));
        let err = crate::TaskHandle::open(bad.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("observation[3].offset.to.body") && err.contains("nowhere"), "{err}");
    }

    /// The base terms against MuJoCo's own rotation of the body (`xmat`, world from body):
    /// gravity's direction and the linear velocity in the body's frame are `xmat^T` times
    /// the world's; the angular velocity is the free joint's, local already.
    #[test]
    fn base_terms_are_the_floating_base_in_its_own_frame() {
        let dir = std::env::temp_dir().join(format!("liayn_task_file_base_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("box.xml"),
            r#"<mujoco><worldbody><body name="base" pos="0 0 1"><freejoint name="root"/>
               <geom type="box" size="0.2 0.1 0.05" mass="1"/></body>
               <body name="fixed"><joint name="hinge"/><geom size="0.1" mass="1"/></body></worldbody>
               <actuator><motor name="m" joint="hinge" ctrlrange="-1 1" ctrllimited="true"/></actuator></mujoco>"#,
        )
        .unwrap();
        let task = "name: base_terms\nmodel: box.xml\ncontrol: {frame_skip: 1, actuators: all, command_interface: effort}\n\
                    observation:\n  - base_gravity: {}\n  - base_angular_velocity: {}\n  - base_linear_velocity: {scale: 2}\n";
        std::fs::write(dir.join("base.yaml"), task).unwrap();
        let mut env = Env::new(dir.join("base.yaml").to_str().unwrap(), 0).unwrap();
        assert!(env.observes_base());
        // Tilted and turned: a quaternion of no special axis.
        let q: [f64; 4] = [0.8, 0.3, -0.4, 0.2];
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        let (v, w) = ([0.5, -1.0, 0.25], [0.1, 0.2, -0.3]);
        let mut qpos = vec![0.0, 0.0, 1.0, q[0], q[1], q[2], q[3], 0.0];
        qpos[3..7].iter_mut().for_each(|c| *c /= n);
        let qvel = [v[0], v[1], v[2], w[0], w[1], w[2], 0.0];
        env.set_state(&qpos, &qvel).unwrap();
        let obs = env.observation();
        let r = env.sim.data.xmat()[1];
        let body_of = |x: [f64; 3]| [0, 1, 2].map(|j| (0..3).map(|i| r[3 * i + j] * x[i]).sum::<f64>());
        let want: Vec<f64> = body_of([0.0, 0.0, -1.0])
            .into_iter()
            .chain(w)
            .chain(body_of(v).map(|x| 2.0 * x))
            .collect();
        assert_eq!(obs.len(), 9);
        assert!(obs.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-9), "{obs:?} {want:?}");
        // A model with no floating base is told so, by the term's key.
        let (path, _) = write_task(&TASK.replace("  - body_positions: {names: [pole]}\n", "  - base_gravity: {}\n"));
        let err = crate::TaskHandle::open(path.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("observation[3].base_gravity: the model has no floating base"), "{err}");
        let (path, _) = write_task(TASK);
        assert!(!Env::new(path.to_str().unwrap(), 0).unwrap().observes_base());
    }

    #[test]
    fn a_scaled_term_is_observed_at_its_factor_after_its_clip() {
        let term = |extra: &str| TASK.replace(
            "  - body_positions: {names: [pole]}\n",
            &format!("  - offset: {{from: {{site: tip}}, to: {{body: goal}}{extra}}}\n"),
        );
        let observe = |task: &str| {
            let (path, _) = write_task(task);
            let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
            let obs = env.reset();
            obs[obs.len() - 3..].to_vec()
        };
        let plain = observe(&term(""));
        let scaled = observe(&term(", scale: 10"));
        assert!(plain.iter().zip(&scaled).all(|(p, s)| (10.0 * p - s).abs() < 1e-9), "{plain:?} {scaled:?}");
        // The clip is in metres, the term's own units: the x offset (about 0.51) clipped at 0.1 is observed as 1.
        let clipped = observe(&term(", clip: [-0.1, 0.1], scale: 10"));
        assert!((clipped[0] - 1.0).abs() < 1e-12 && plain[0] > 0.1, "{clipped:?}");
        for bad in ["0", "-2", ".nan"] {
            let (path, _) = write_task(&term(&format!(", scale: {bad}")));
            let err = crate::TaskHandle::open(path.to_str().unwrap()).unwrap_err().to_string();
            assert!(err.contains("observation[3].offset.scale") && err.contains("finite factor > 0"), "{bad}: {err}");
        }
    }

    #[test]
    fn reset_noise_is_seeded() {
        let (path, _) = write_task(&TASK.replace("keyframe: tilted", "qpos_noise: 0.1\n  qvel_noise: {normal: 0.2}"));
        let path = path.to_str().unwrap();
        let (mut a, mut b) = (Env::new(path, 3).unwrap(), Env::new(path, 3).unwrap());
        assert_eq!(a.reset(), b.reset());
        assert!(a.qpos().iter().all(|q| q.abs() <= 0.1) && a.qpos() != [0.0, 0.0]);
        let mut c = Env::new(path, 4).unwrap();
        assert_ne!(a.reset(), c.reset());
    }

    #[test]
    fn bad_task_files_name_the_key_and_what_is_missing() {
        let cases: &[(&str, &str, &[&str])] = &[
            (
                "joints: [swing]",
                "joints: [swing, elbow]",
                &["observation[0].joint_positions.joints[1]", "\"elbow\"", "x, swing"],
            ),
            (
                "actuators: [twist, push]",
                "actuators: [twist, shove]",
                &["control.actuators[1]", "\"shove\"", "push, twist, hold"],
            ),
            (
                "command_interface: effort",
                "command_interface: position",
                &["command_interface", "\"twist\"", "effort"],
            ),
            (
                "actuators: [twist, push]",
                "actuators: [hold]",
                &["\"hold\"", "position"],
            ),
            (
                "keyframe: tilted",
                "keyframe: upright",
                &["reset.keyframe", "\"upright\"", "tilted"],
            ),
            ("horizon: 7", "horizon: 7\nhorizn: 8", &["horizn"]),
            (
                "names: [swing_angle]",
                "names: [angle]",
                &["observation[2].sensors.names[0]", "swing_angle"],
            ),
            (
                "{site: tip}",
                "{site: top}",
                &["reward.distance.from.site", "\"top\"", "tip"],
            ),
            (
                "{joint: swing, min: -1.0, max: 1.0}",
                "{joint: swing}",
                &["terminate_when[0]", "min, max"],
            ),
            ("model: cart.xml", "model: missing.xml", &["model:", "missing.xml"]),
            (
                "model: cart.xml",
                "model: ${LIAYN_TEST_UNSET_VARIABLE}/cart.xml",
                &["LIAYN_TEST_UNSET_VARIABLE", "not set"],
            ),
            ("name: NAME", "name: Hopper", &["name:", "built-in"]),
            ("frame_skip: 2", "frame_skip: 0", &["control.frame_skip"]),
            ("frame_skip: 2", "rate_hz: 33", &["control.rate_hz", "33 Hz is not a whole number of 0.01 s"]),
            ("frame_skip: 2", "frame_skip: 2\n  rate_hz: 50", &["frame_skip or rate_hz, not both"]),
            ("keyframe: tilted", "joint_positions: {swing: .nan}", &["reset.joint_positions.swing", "not finite"]),
            ("keyframe: tilted", "joint_positions: {swang: 0.1}", &["reset.joint_positions.swang", "swing"]),
            ("model: cart.xml", "model: cart.xml\nrobot: {base: fixed}", &["robot:", "only a URDF model"]),
            ("- joint_positions: {}", "- joint_angles: {}", &["joint_angles"]),
            (
                "command_interface: effort",
                "command_interface: effort\n  safe_command: [0.0]",
                &["control.safe_command", "1 values", "2 actuators", "twist, push"],
            ),
            (
                "command_interface: effort",
                "command_interface: effort\n  safe_command: [0.0, 5.0]",
                &["control.safe_command[1]", "\"push\"", "ctrlrange [-2, 2]"],
            ),
            (
                "command_interface: effort",
                "command_interface: effort\n  safe_command: [.nan, 0.0]",
                &["control.safe_command[0]", "NaN"],
            ),
        ];
        // Without the joints key the first case would have nothing to replace.
        let base = TASK.replace("- joint_positions: {}", "- joint_positions: {joints: [swing]}");
        for (from, to, wanted) in cases {
            let text = if base.contains(from) {
                base.replace(from, to)
            } else {
                TASK.replace(from, to)
            };
            assert_ne!(text, base, "case {from:?} replaced something");
            let message = load_error(&text);
            for w in *wanted {
                assert!(message.contains(w), "{message:?} should contain {w:?}");
            }
        }
    }

    #[test]
    fn a_position_servo_task_takes_position_commands() {
        let task = TASK
            .replace("actuators: [twist, push]", "actuators: [hold]")
            .replace("command_interface: effort", "command_interface: position");
        let (path, _) = write_task(&task);
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        env.reset();
        for _ in 0..5 {
            env.step(&[0.0]).unwrap();
        }
        let angle = env.qpos()[1];
        assert!(
            angle.abs() < 0.5,
            "the servo pulls the pole from 0.5 rad towards 0: {angle}"
        );
    }

    #[test]
    fn joint_states_give_the_observation_by_name() {
        let (path, _) = write_task(TASK);
        let mut env = Env::new(path.to_str().unwrap(), 0).unwrap();
        env.set_state(&[0.3, -0.4], &[0.5, 0.25]).unwrap();
        let expected = env.observation();
        // Any order, an extra joint ignored.
        let names: Vec<String> = ["elbow", "swing", "x"].map(String::from).to_vec();
        let map = env.joint_state_map(&names, true).unwrap();
        env.reset();
        let obs = env
            .observe_joint_state(&map, &[9.0, -0.4, 0.3], &[9.0, 0.25, 0.5])
            .unwrap();
        assert_eq!(obs, expected);
        assert!(
            env.observe_joint_state(&map, &[0.0, 0.0], &[]).is_err(),
            "arrays shorter than the names"
        );

        // The observation reads `x` and the velocities: both must be there.
        let err = env.joint_state_map(&["swing".to_string()], true).unwrap_err();
        assert!(
            matches!(&err, EnvError::MissingJoints { missing, .. } if missing == &["x"]),
            "{err}"
        );
        let err = env.joint_state_map(&names, false).unwrap_err().to_string();
        assert!(err.contains("x (velocity") && err.contains("swing (velocity"), "{err}");

        // A task that observes positions of `swing` only needs nothing else.
        let task = TASK
            .replace("- joint_positions: {}", "- joint_positions: {joints: [swing]}")
            .replace("  - joint_velocities: {clip: [-1, 1]}\n", "")
            .replace("  - sensors: {names: [swing_angle]}\n", "")
            .replace("  - body_positions: {names: [pole]}\n", "");
        let (path, _) = write_task(&task);
        let env = Env::new(path.to_str().unwrap(), 0).unwrap();
        assert_eq!(env.spec().obs_dim, 1);
        assert!(env.joint_state_map(&["swing".to_string()], false).is_ok());
    }

    #[test]
    fn env_variables_in_the_model_path_are_expanded() {
        assert_eq!(
            expand_env_vars("plain/path.xml").ok(),
            Some("plain/path.xml".to_string())
        );
        std::env::set_var("LIAYN_TEST_MODEL_DIR", "/models");
        assert_eq!(
            expand_env_vars("${LIAYN_TEST_MODEL_DIR}/a.xml").ok(),
            Some("/models/a.xml".into())
        );
        assert_eq!(
            expand_env_vars("$LIAYN_TEST_MODEL_DIR/a.xml").ok(),
            Some("/models/a.xml".into())
        );
        assert!(expand_env_vars("${LIAYN_TEST_MODEL_DIR/a.xml").is_err());
        assert!(expand_env_vars("$/a.xml").is_err());
    }
}
