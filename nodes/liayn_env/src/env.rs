//! [`Env`]: one environment instance, its episode bookkeeping and its public accessors.

use std::borrow::Cow;

use mujoco_rs::prelude::{MjtJoint, MjtObjBase};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::dynamics::Dynamics;
use crate::error::{EnvError, Result};
use crate::sim::{EnvRng, ObservedState, Sim};
use crate::{EnvSpec, TaskHandle};

/// The parts of one step's reward. Costs are positive numbers that the reward subtracts.
///
/// For every env, `reward == forward + healthy - control_cost - contact_cost - balance_cost
/// - distance_cost`
/// up to rounding (the reward itself is summed in Gym's order).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// Forward progress: weight × (x after - x before) / dt, of the root (Hopper, Walker2d,
    /// HalfCheetah), the torso frame (Ant) or the centre of mass (Humanoid). 0 for the pendulum.
    pub forward: f64,
    /// Survival bonus, paid on every step (the failing one included, as in v3).
    pub healthy: f64,
    /// Quadratic action cost, weight × Σ a².
    pub control_cost: f64,
    /// Contact-force cost (Ant, Humanoid); 0 elsewhere.
    pub contact_cost: f64,
    /// InvertedDoublePendulum only: tip-position plus hinge-velocity penalty; 0 elsewhere.
    pub balance_cost: f64,
    /// Task files only (`reward.distance`): weight × the distance between two points.
    #[serde(default)]
    pub distance_cost: f64,
}

/// What [`Env::step`] returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Observation after the step.
    pub obs: Vec<f64>,
    pub reward: f64,
    /// The episode failed (unhealthy state, fallen pendulum). Bootstrapping should stop.
    pub terminated: bool,
    /// The episode reached its horizon (`elapsed_steps >= horizon`). Not a failure.
    pub truncated: bool,
    pub terms: RewardTerms,
}

/// State of a free (6-dof) root joint, as MuJoCo stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FreeJointState {
    /// The joint's name in the model (`"root"`).
    pub name: String,
    /// The body it moves (a URDF's root link: `nav_msgs/Odometry`'s `child_frame_id`).
    pub body: String,
    /// Position of the body frame in the world frame (m).
    pub position: [f64; 3],
    /// Orientation of the body frame in the world frame, quaternion `w, x, y, z` (as stored
    /// in `qpos`, not re-normalised).
    pub quaternion_wxyz: [f64; 4],
    /// Linear velocity in the world frame (m/s).
    pub linear_velocity: [f64; 3],
    /// Angular velocity in the body's local frame (rad/s), MuJoCo's convention.
    pub angular_velocity_local: [f64; 3],
}

impl FreeJointState {
    /// From a pose in the world and a twist in the body's own frame, as `nav_msgs/Odometry`
    /// gives them (ROS: the twist in `child_frame_id`): the linear velocity is turned into
    /// the world frame, MuJoCo's convention; the angular one is local in both.
    pub fn from_body_frame_twist(
        name: String,
        body: String,
        position: [f64; 3],
        quaternion_wxyz: [f64; 4],
        linear_body: [f64; 3],
        angular_body: [f64; 3],
    ) -> FreeJointState {
        FreeJointState {
            name,
            body,
            position,
            quaternion_wxyz,
            linear_velocity: rotate(quaternion_wxyz, linear_body),
            angular_velocity_local: angular_body,
        }
    }

    /// The linear velocity in the body's own frame (what `nav_msgs/Odometry` carries).
    pub fn linear_velocity_local(&self) -> [f64; 3] {
        let [w, x, y, z] = self.quaternion_wxyz;
        rotate([w, -x, -y, -z], self.linear_velocity)
    }
}

/// `v` rotated by the unit quaternion `q` (`w, x, y, z`; normalised here, as MuJoCo does in
/// use): `v + 2 w (u x v) + 2 u x (u x v)`.
pub(crate) fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    let [w, x, y, z] = if n > 0.0 { q.map(|c| c / n) } else { [1.0, 0.0, 0.0, 0.0] };
    let cross = |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let u = [x, y, z];
    let t = cross(u, v);
    let tt = cross(u, t);
    [0, 1, 2].map(|i| v[i] + 2.0 * w * t[i] + 2.0 * tt[i])
}

/// Where the entries of a joint-state message go in `(qpos, qvel)`: pairs of (index in the
/// message, index in the state). Made by [`Env::joint_state_map`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointStateMap {
    /// Where the floating base's 7 positions start, when its odometry comes with the states.
    base_qpos: Option<usize>,
    position: Vec<(usize, usize)>,
    velocity: Vec<(usize, usize)>,
}

impl JointStateMap {
    /// The message's entries whose positions the state takes (indices into `name` and
    /// `position`), for checking them before [`Env::observe_joint_state`].
    pub fn position_entries(&self) -> impl Iterator<Item = usize> + '_ {
        self.position.iter().map(|&(i, _)| i)
    }

    /// The message's entries whose velocities the state takes (indices into `velocity`).
    pub fn velocity_entries(&self) -> impl Iterator<Item = usize> + '_ {
        self.velocity.iter().map(|&(i, _)| i)
    }

    /// How many of the model's `nq` positions the message leaves at `qpos0` (a floating
    /// base's 7: its pose is not a joint state).
    pub fn positions_not_covered(&self, nq: usize) -> usize {
        let mut covered: std::collections::BTreeSet<usize> = self.position.iter().map(|&(_, q)| q).collect();
        if let Some(q0) = self.base_qpos {
            covered.extend(q0..q0 + 7);
        }
        nq - covered.len()
    }
}

/// Where a one-dof joint lives in `qpos` and `qvel`.
#[derive(Debug, Clone, Copy)]
struct JointSlot {
    qpos: usize,
    dof: usize,
}

/// One of the six environments: a MuJoCo simulation, its task, a seeded noise generator
/// and the step counter of the current episode.
///
/// `Env` is `Send` (it can move to a worker thread) but holds mutable simulation state,
/// so it is not shared between threads.
pub struct Env {
    spec: &'static EnvSpec,
    task: TaskHandle,
    pub(crate) sim: Sim,
    rng: EnvRng,
    elapsed_steps: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
    /// The driven actuators' `ctrlrange`: the commands' bounds (the action's too, unless
    /// the action is a delta).
    command_low: Vec<f64>,
    command_high: Vec<f64>,
    actuator_names: Vec<String>,
    /// The actuators (`ctrl` indices) the action's entries drive, in action order.
    actuator_ids: Vec<usize>,
    joint_names: Vec<String>,
    joint_slots: Vec<JointSlot>,
    /// The free root joint's name, its body's and its slot.
    free_joint: Option<(String, String, JointSlot)>,
    /// Domain randomisation and set perturbations (`dynamics.rs`).
    episode: EpisodeDynamics,
}

/// What the current episode's physics and sensing are, beside the nominal model.
struct EpisodeDynamics {
    /// The model as compiled, which every perturbation starts from.
    nominal: std::sync::Arc<mujoco_rs::prelude::MjModel>,
    /// Set by [`Env::fix_dynamics`]: used at every reset instead of a draw.
    fixed: Option<Dynamics>,
    /// This episode's, if it is not the nominal model.
    current: Option<Dynamics>,
    /// Whether the simulation runs a perturbed copy of the model.
    model_perturbed: bool,
    /// The actions of the last `latency_steps + 1` steps, oldest first.
    actions: std::collections::VecDeque<Vec<f64>>,
}

impl Env {
    /// Builds environment `name` (a built-in env's name or Gym id, or a task file's path:
    /// [`TaskHandle::open`]) with its noise generator seeded by `seed`.
    ///
    /// The simulation starts at the model's reference pose, without noise. Call
    /// [`reset`](Env::reset) to start an episode, as with Gym.
    pub fn new(name: &str, seed: u64) -> Result<Env> {
        Env::with_task(&TaskHandle::open(name)?, seed)
    }

    /// [`Env::new`] for a task already opened: what a process that builds several envs of
    /// one task (workers, an evaluation env) does, reading a task file once.
    pub fn with_task(handle: &TaskHandle, seed: u64) -> Result<Env> {
        let model = handle.model()?;
        let task = handle.task();
        let spec = task.spec();
        let nominal = model.clone();
        let mut sim = Sim::load(model, task)?;
        sim.reset_data();
        sim.data.forward();

        let model = sim.model();
        let actuator_ids = task.actuator_ids(model.nu() as usize);
        let (command_low, command_high): (Vec<f64>, Vec<f64>) = actuator_ids
            .iter()
            .map(|&a| (model.actuator_ctrlrange()[a][0], model.actuator_ctrlrange()[a][1]))
            .unzip();
        // A delta action is the step in units of max_delta: its bounds are +-1 as the Gym
        // tasks' are, so D's unit Lipschitz bound and the noises mean what they mean there.
        let (action_low, action_high) = match task.delta_action() {
            Some(_) => (vec![-1.0; actuator_ids.len()], vec![1.0; actuator_ids.len()]),
            None => (command_low.clone(), command_high.clone()),
        };
        let actuator_names = actuator_ids
            .iter()
            .map(|&a| crate::sim::actuator_name(model, a))
            .collect();
        let mut joint_names = Vec::new();
        let mut joint_slots = Vec::new();
        let mut free_joint = None;
        for (j, kind) in model.jnt_type().iter().enumerate() {
            let slot = JointSlot {
                qpos: model.jnt_qposadr()[j] as usize,
                dof: model.jnt_dofadr()[j] as usize,
            };
            let joint_name = model.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or_default();
            match kind {
                MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE => {
                    joint_names.push(joint_name.to_string());
                    joint_slots.push(slot);
                }
                MjtJoint::mjJNT_FREE if free_joint.is_none() => {
                    let body = model.jnt_bodyid()[j] as usize;
                    let body_name = model.id_to_name(MjtObjBase::mjOBJ_BODY, body).unwrap_or_default();
                    free_joint = Some((joint_name.to_string(), body_name.to_string(), slot));
                }
                // None of the six models has a ball joint; a task file's model may. Its
                // orientation is not a `sensor_msgs/JointState` position.
                _ => {}
            }
        }

        let env = Env {
            spec,
            task: handle.clone(),
            sim,
            rng: EnvRng::seed_from_u64(seed),
            elapsed_steps: 0,
            action_low,
            action_high,
            command_low,
            command_high,
            actuator_names,
            actuator_ids,
            joint_names,
            joint_slots,
            free_joint,
            episode: EpisodeDynamics {
                nominal,
                fixed: None,
                current: None,
                model_perturbed: false,
                actions: Default::default(),
            },
        };
        // Compiled model and task must agree; a mismatch is a build defect, reported once here.
        let obs_len = env.observation().len();
        if obs_len != spec.obs_dim {
            return Err(EnvError::Model {
                env: spec.name,
                reason: format!("observation has {obs_len} entries, spec says {}", spec.obs_dim),
            });
        }
        Ok(env)
    }

    pub fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    /// Replaces the noise generator with a fresh one seeded by `seed`. The current state and
    /// step count are left alone; the next [`reset`](Env::reset) draws from the new stream.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = EnvRng::seed_from_u64(seed);
    }

    /// Starts an episode: `mj_resetData`, then the reference pose plus the env's reset noise
    /// (drawn from the env's own generator), then `mj_forward`. Returns the first observation.
    pub fn reset(&mut self) -> Vec<f64> {
        self.start_episode_dynamics();
        self.sim.reset_data();
        let (nq, nv) = (self.sim.nq(), self.sim.nv());
        let qpos0 = self.sim.model().qpos0()[..nq].to_vec();
        let (qpos, qvel) = self.task.task().initial_state(&qpos0, nv, &mut self.rng);
        self.sim.write_state(&qpos, &qvel);
        self.elapsed_steps = 0;
        let mut obs = self.observation();
        self.add_observation_noise(&mut obs);
        obs
    }

    /// This episode's dynamics: the fixed ones, a draw of the task's `randomize:`, or the
    /// nominal model; the simulation's model swapped to match.
    fn start_episode_dynamics(&mut self) {
        let episode = &mut self.episode;
        episode.actions.clear();
        let nbody = episode.nominal.nbody() as usize;
        episode.current = match (&episode.fixed, self.task.task().randomization()) {
            (Some(fixed), _) => Some(fixed.clone()),
            (None, Some((randomization, push))) => {
                Some(randomization.draw(push, nbody, self.spec.act_dim, &mut self.rng))
            }
            (None, None) => None,
        };
        let changes_model = episode.current.as_ref().is_some_and(Dynamics::changes_model);
        if changes_model {
            let dynamics = episode.current.as_ref().expect("checked");
            let model = crate::dynamics::perturbed_model(&episode.nominal, dynamics, &self.actuator_ids);
            self.sim.data.swap_model(std::sync::Arc::new(model));
        } else if episode.model_perturbed {
            self.sim.data.swap_model(episode.nominal.clone());
        }
        episode.model_perturbed = changes_model;
    }

    fn add_observation_noise(&mut self, obs: &mut [f64]) {
        let std = self.episode.current.as_ref().map_or(0.0, |d| d.observation_noise);
        if std > 0.0 {
            for x in obs.iter_mut() {
                *x += std * crate::sim::standard_normal(&mut self.rng);
            }
        }
    }

    /// Evaluates under set dynamics: every later [`reset`](Env::reset) uses `dynamics`
    /// instead of the task's randomisation (`None`: back to the task's own). Scales apply to
    /// the nominal model, whose body count and action size `dynamics` must have.
    pub fn fix_dynamics(&mut self, dynamics: Option<Dynamics>) -> Result<()> {
        if let Some(d) = &dynamics {
            let nbody = self.episode.nominal.nbody() as usize;
            if d.mass.len() != nbody || d.actuator_gain.len() != self.spec.act_dim {
                return Err(EnvError::BadState {
                    env: self.spec.name,
                    reason: format!(
                        "dynamics for {} bodies and {} actuators, the model has {nbody} and {}",
                        d.mass.len(),
                        d.actuator_gain.len(),
                        self.spec.act_dim
                    ),
                });
            }
        }
        self.episode.fixed = dynamics;
        Ok(())
    }

    /// The current episode's dynamics; `None` for the nominal model.
    pub fn dynamics(&self) -> Option<&Dynamics> {
        self.episode.current.as_ref()
    }

    /// The nominal model's dynamics, to start a perturbation from.
    pub fn nominal_dynamics(&self) -> Dynamics {
        Dynamics::nominal(self.episode.nominal.nbody() as usize, self.spec.act_dim)
    }

    /// The action to apply now: the one given `latency_steps` steps ago (the episode's
    /// first until there is one that old), and the push due at this step.
    fn delayed_action<'a>(&mut self, action: &'a [f64]) -> Cow<'a, [f64]> {
        let Some(dynamics) = &self.episode.current else {
            return Cow::Borrowed(action);
        };
        let queue = &mut self.episode.actions;
        queue.push_back(action.to_vec());
        while queue.len() > dynamics.latency_steps + 1 {
            queue.pop_front();
        }
        Cow::Owned(queue.front().expect("just pushed").clone())
    }

    /// Sets the push of this step on its body (a horizontal force in a drawn direction), or
    /// clears the last one.
    fn apply_push(&mut self) {
        let Some(push) = self.episode.current.as_ref().and_then(|d| d.push) else {
            return;
        };
        let due = self.elapsed_steps > 0 && self.elapsed_steps % push.every_steps == 0;
        let force = if due {
            let angle = std::f64::consts::TAU * rand::Rng::random::<f64>(&mut self.rng);
            [push.force * angle.cos(), push.force * angle.sin()]
        } else {
            [0.0, 0.0]
        };
        let wrench = &mut self.sim.data.xfrc_applied_mut()[push.body];
        wrench[0] = force[0];
        wrench[1] = force[1];
    }

    /// Applies `action` for one env step (`frame_skip` physics steps).
    ///
    /// `action` must have `act_dim` finite entries; values outside `[action_low,
    /// action_high]` are allowed, MuJoCo clamps them and the control cost charges them as
    /// given (Gym's behaviour). Stepping on after `terminated` or `truncated` continues the
    /// simulation (and `truncated` stays true); call [`reset`](Env::reset) to start anew.
    pub fn step(&mut self, action: &[f64]) -> Result<Step> {
        self.check_action(action)?;
        let before = self.task.task().before_step(&self.sim.data);
        let command = self.command_of_action(action);
        let applied = self.delayed_action(&command);
        self.apply_push();
        self.sim.advance(&applied);
        self.elapsed_steps += 1;
        // The control cost charges the action as commanded, whenever it lands.
        let outcome = self.task.task().outcome(&self.sim.data, before, action, self.sim.dt());
        let mut obs = self.observation();
        self.add_observation_noise(&mut obs);
        Ok(Step {
            obs,
            reward: outcome.reward,
            terminated: outcome.terminated,
            truncated: self.elapsed_steps >= self.spec.horizon,
            terms: outcome.terms,
        })
    }

    fn check_action(&self, action: &[f64]) -> Result<()> {
        let bad = |reason: String| EnvError::BadAction {
            env: self.spec.name,
            reason,
        };
        if action.len() != self.spec.act_dim {
            return Err(bad(format!(
                "expected {} entries, got {}",
                self.spec.act_dim,
                action.len()
            )));
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(bad(format!("entry {i} is {}", action[i])));
        }
        Ok(())
    }

    /// Sets `qpos` (length `nq`) and `qvel` (length `nv`), then runs `mj_forward` and
    /// `mj_rnePostConstraint` (see the crate docs for why the second). Simulated time, the
    /// step count and MuJoCo's solver warm start are left as they are, as in Gym.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        let bad = |reason: String| EnvError::BadState {
            env: self.spec.name,
            reason,
        };
        let (nq, nv) = (self.sim.nq(), self.sim.nv());
        if qpos.len() != nq || qvel.len() != nv {
            return Err(bad(format!(
                "expected qpos of {nq} and qvel of {nv} entries, got {} and {}",
                qpos.len(),
                qvel.len()
            )));
        }
        if let Some(i) = qpos.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("qpos[{i}] is {}", qpos[i])));
        }
        if let Some(i) = qvel.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("qvel[{i}] is {}", qvel[i])));
        }
        self.sim.write_state(qpos, qvel);
        Ok(())
    }

    /// How the entries of `sensor_msgs/JointState` messages with these `names` (any order,
    /// extra joints ignored) fill the state, for [`observe_joint_state`](Env::observe_joint_state).
    /// Refused, with every missing name, when the observation needs a joint the messages do
    /// not carry, a velocity they lack (`has_velocities` false), or a free or ball joint
    /// (whose pose a JointState does not hold).
    pub fn joint_state_map(&self, names: &[String], has_velocities: bool) -> Result<JointStateMap> {
        self.robot_state_map(names, has_velocities, false)
    }

    /// Whether the observation reads the floating base (its pose or twist), which no
    /// `JointState` carries: a robot's odometry must then come with its joint states.
    pub fn observes_base(&self) -> bool {
        let Some((_, _, slot)) = &self.free_joint else {
            return false;
        };
        match self.task.task().observed_state() {
            ObservedState::All => true,
            ObservedState::Parts { qpos, qvel } => {
                qpos.iter().any(|q| (slot.qpos..slot.qpos + 7).contains(q))
                    || qvel.iter().any(|d| (slot.dof..slot.dof + 6).contains(d))
            }
        }
    }

    /// [`joint_state_map`](Env::joint_state_map) for messages that come with the floating
    /// base's odometry (`with_base`, for [`observe_robot_state`](Env::observe_robot_state)):
    /// the free root joint is then not missing.
    pub fn robot_state_map(&self, names: &[String], has_velocities: bool, with_base: bool) -> Result<JointStateMap> {
        let model = self.sim.model();
        let base_slot = self.free_joint.as_ref().map(|(_, _, slot)| slot.qpos);
        let njnt = model.njnt() as usize;
        let kinds = model.jnt_type();
        let (qpos_adr, dof_adr) = (model.jnt_qposadr(), model.jnt_dofadr());
        let joint_name = |j: usize| {
            model
                .id_to_name(MjtObjBase::mjOBJ_JOINT, j)
                .unwrap_or_default()
                .to_string()
        };
        let (nq, nv) = (self.sim.nq(), self.sim.nv());
        let (mut need_qpos, need_qvel): (Vec<usize>, Vec<usize>) = match self.task.task().observed_state() {
            ObservedState::All => ((0..nq).collect(), (0..nv).collect()),
            ObservedState::Parts { qpos, qvel } => (qpos, qvel),
        };
        // A delta action steps from the driven joints' positions, observed or not.
        if let Some(delta) = self.task.task().delta_action() {
            need_qpos.extend(delta.qpos.iter().filter(|q| !need_qpos.contains(q)).collect::<Vec<_>>());
        }
        let mut map = JointStateMap::default();
        let mut missing = Vec::new();
        for j in 0..njnt {
            let one_dof = matches!(kinds[j], MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE);
            let (q0, d0) = (qpos_adr[j] as usize, dof_adr[j] as usize);
            let (wq, wv) = match kinds[j] {
                MjtJoint::mjJNT_FREE => (7, 6),
                MjtJoint::mjJNT_BALL => (4, 3),
                _ => (1, 1),
            };
            let wants_q = need_qpos.iter().any(|i| (q0..q0 + wq).contains(i));
            let wants_v = need_qvel.iter().any(|i| (d0..d0 + wv).contains(i));
            let name = joint_name(j);
            let found = names.iter().position(|n| *n == name);
            match (one_dof, found) {
                (true, Some(i)) => {
                    map.position.push((i, q0));
                    if has_velocities {
                        map.velocity.push((i, d0));
                    } else if wants_v {
                        missing.push(format!("{name} (velocity: the joint states have none)"));
                    }
                }
                (true, None) if wants_q || wants_v => missing.push(name),
                // The base's pose and twist come from its odometry.
                (false, _) if with_base && base_slot == Some(q0) => map.base_qpos = Some(q0),
                (false, _) if wants_q || wants_v => {
                    missing.push(format!("{name} (a free or ball joint: not in a JointState; a floating base's pose comes with its odometry)"))
                }
                _ => {}
            }
        }
        if missing.is_empty() {
            Ok(map)
        } else {
            Err(EnvError::MissingJoints {
                env: self.spec.name,
                missing,
            })
        }
    }

    /// The observation at the state a joint-state message describes: the model's reference
    /// pose and zero velocity, overwritten by the message's joints as `map` places them,
    /// then `mj_forward` (and the contact forces). Lengths are checked; the episode's step
    /// count is left alone.
    pub fn observe_joint_state(&mut self, map: &JointStateMap, position: &[f64], velocity: &[f64]) -> Result<Vec<f64>> {
        self.observe_robot_state(map, position, velocity, None)
    }

    /// [`observe_joint_state`](Env::observe_joint_state) with the floating base's pose and
    /// twist too (a robot's odometry), where the model has a free root joint: without it the
    /// base stays at the reference pose, at rest. A base for a model without a free joint is
    /// refused.
    pub fn observe_robot_state(
        &mut self,
        map: &JointStateMap,
        position: &[f64],
        velocity: &[f64],
        base: Option<&FreeJointState>,
    ) -> Result<Vec<f64>> {
        let short = map.position.iter().any(|&(i, _)| i >= position.len())
            || map.velocity.iter().any(|&(i, _)| i >= velocity.len());
        if short {
            return Err(EnvError::BadState {
                env: self.spec.name,
                reason: format!(
                    "joint state has {} positions and {} velocities, fewer than its names",
                    position.len(),
                    velocity.len()
                ),
            });
        }
        let mut qpos = self.sim.model().qpos0()[..self.sim.nq()].to_vec();
        let mut qvel = vec![0.0; self.sim.nv()];
        for &(i, q) in &map.position {
            qpos[q] = position[i];
        }
        for &(i, d) in &map.velocity {
            qvel[d] = velocity[i];
        }
        if let Some(b) = base {
            let Some((_, _, slot)) = &self.free_joint else {
                return Err(EnvError::BadState {
                    env: self.spec.name,
                    reason: "a base pose and twist were given, but the model has no free root joint".into(),
                });
            };
            qpos[slot.qpos..slot.qpos + 3].copy_from_slice(&b.position);
            qpos[slot.qpos + 3..slot.qpos + 7].copy_from_slice(&b.quaternion_wxyz);
            qvel[slot.dof..slot.dof + 3].copy_from_slice(&b.linear_velocity);
            qvel[slot.dof + 3..slot.dof + 6].copy_from_slice(&b.angular_velocity_local);
        }
        self.set_state(&qpos, &qvel)?;
        Ok(self.observation())
    }

    /// What the task's reward of a step starting at the current state starts from (the
    /// bodies' positions a forward reward measures from), for [`reward_since`](Env::reward_since).
    pub fn step_start(&self) -> [f64; 2] {
        self.task.task().before_step(&self.sim.data)
    }

    /// The task reward of a step that began at `start` ([`step_start`](Env::step_start))
    /// with `action` and ended at the current state: a recorded step (states set by
    /// [`observe_joint_state`](Env::observe_joint_state)) scored as [`step`](Env::step)
    /// scores its own.
    pub fn reward_since(&self, start: [f64; 2], action: &[f64]) -> f64 {
        self.task.task().outcome(&self.sim.data, start, action, self.sim.dt()).reward
    }

    /// Whether the task's termination rule holds at the current state (a fall, for the
    /// locomotion tasks): what a worker that only sees states (a robot's) ends its
    /// episodes on.
    pub fn terminated(&self) -> bool {
        let task = self.task.task();
        let before = task.before_step(&self.sim.data);
        let idle = vec![0.0; self.spec.act_dim];
        task.outcome(&self.sim.data, before, &idle, self.sim.dt()).terminated
    }

    /// The observation of the current simulation data (`obs_dim` entries).
    pub fn observation(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(self.spec.obs_dim);
        self.task.task().observe(&self.sim.data, &mut obs);
        obs
    }

    pub fn qpos(&self) -> Vec<f64> {
        self.sim.data.qpos().to_vec()
    }

    pub fn qvel(&self) -> Vec<f64> {
        self.sim.data.qvel().to_vec()
    }

    /// Lower action bounds: the actuators' `ctrlrange` minima, or -1 for a delta action.
    pub fn action_low(&self) -> &[f64] {
        &self.action_low
    }

    /// Upper action bounds: the actuators' `ctrlrange` maxima, or 1 for a delta action.
    pub fn action_high(&self) -> &[f64] {
        &self.action_high
    }

    /// The command (one value per action entry, what the actuators take) that `action`
    /// asks for at the current state: the action itself, or for a delta action the driven
    /// joints' positions plus `action x max_delta`, kept within the actuators' ranges. A controller
    /// that has just observed a joint state ([`observe_joint_state`](Env::observe_joint_state))
    /// gets the command to send for it. Borrows `action` where it is the command (no
    /// allocation on the step path).
    pub fn command_of_action<'a>(&self, action: &'a [f64]) -> Cow<'a, [f64]> {
        let Some(delta) = self.task.task().delta_action() else {
            return Cow::Borrowed(action);
        };
        let qpos = self.sim.data.qpos();
        delta
            .qpos
            .iter()
            .zip(action)
            .enumerate()
            .map(|(k, (&q, &a))| (qpos[q] + a * delta.max).clamp(self.command_low[k], self.command_high[k]))
            .collect::<Vec<_>>()
            .into()
    }

    /// The action a command (one value per action entry) stands for at the current state:
    /// the inverse of [`command_of_action`](Env::command_of_action), without its clamp
    /// (`(command - measured) / max_delta` for a delta action).
    /// What turns a recorded or a human's command into the transition's action.
    pub fn action_of_command(&self, command: &[f64]) -> Vec<f64> {
        let Some(delta) = self.task.task().delta_action() else {
            return command.to_vec();
        };
        let qpos = self.sim.data.qpos();
        delta.qpos.iter().zip(command).map(|(&q, &c)| (c - qpos[q]) / delta.max).collect()
    }

    /// The commands' bounds, the driven actuators' `ctrlrange`, in action order.
    pub fn command_bounds(&self) -> (&[f64], &[f64]) {
        (&self.command_low, &self.command_high)
    }

    /// Names of the actuators the action's entries drive, in action order.
    pub fn actuator_names(&self) -> &[String] {
        &self.actuator_names
    }

    /// The joint each action entry's actuator drives (its transmission), in action order;
    /// `None` for an actuator on a tendon or a site. A controller's command for that joint
    /// is the entry's value.
    pub fn actuator_joint_names(&self) -> Vec<Option<String>> {
        let model = self.sim.model();
        self.actuator_ids
            .iter()
            .map(|&a| {
                (model.actuator_trntype()[a] == mujoco_rs::prelude::MjtTrn::mjTRN_JOINT)
                    .then(|| model.id_to_name(MjtObjBase::mjOBJ_JOINT, model.actuator_trnid()[a][0] as usize))
                    .flatten()
                    .map(str::to_string)
            })
            .collect()
    }

    /// Names of the model's hinge and slide joints, in model order (planar root joints
    /// included; the free root joint of Ant and Humanoid is reported by
    /// [`free_joint`](Env::free_joint) instead).
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Positions of the [`joint_names`](Env::joint_names) joints (rad or m), from `qpos`.
    /// A slide with a reference (Hopper's and Walker2d's `rootz`) reports the absolute
    /// coordinate, as `qpos` holds it.
    pub fn joint_positions(&self) -> Vec<f64> {
        let qpos = self.sim.data.qpos();
        self.joint_slots.iter().map(|s| qpos[s.qpos]).collect()
    }

    /// Velocities of the [`joint_names`](Env::joint_names) joints (rad/s or m/s).
    pub fn joint_velocities(&self) -> Vec<f64> {
        let qvel = self.sim.data.qvel();
        self.joint_slots.iter().map(|s| qvel[s.dof]).collect()
    }

    /// Actuator effort on each [`joint_names`](Env::joint_names) joint (N·m or N): MuJoCo's
    /// `qfrc_actuator` from its last dynamics evaluation (0 for unactuated joints). After a
    /// step this is the force applied during the final physics sub-step.
    pub fn joint_efforts(&self) -> Vec<f64> {
        let force = self.sim.data.qfrc_actuator();
        self.joint_slots.iter().map(|s| force[s.dof]).collect()
    }

    /// The free root joint's pose and velocity (Ant, Humanoid); `None` for the planar envs.
    pub fn free_joint(&self) -> Option<FreeJointState> {
        let (name, body, slot) = self.free_joint.as_ref()?;
        let (q, v) = (&self.sim.data.qpos()[slot.qpos..], &self.sim.data.qvel()[slot.dof..]);
        Some(FreeJointState {
            name: name.clone(),
            body: body.clone(),
            position: [q[0], q[1], q[2]],
            quaternion_wxyz: [q[3], q[4], q[5], q[6]],
            linear_velocity: [v[0], v[1], v[2]],
            angular_velocity_local: [v[3], v[4], v[5]],
        })
    }

    /// Simulated time in seconds (MuJoCo's `data.time`; 0 after [`reset`](Env::reset)).
    pub fn sim_time(&self) -> f64 {
        self.sim.data.time()
    }

    /// Steps taken since the last [`reset`](Env::reset) (or since construction).
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed_steps
    }

    /// Simulated seconds per env step (`frame_skip × timestep`).
    pub fn dt(&self) -> f64 {
        self.sim.dt()
    }

    /// The MJCF text this env was compiled from.
    pub fn model_xml(&self) -> &str {
        self.task.model_xml()
    }

    /// The task this env was built from.
    pub fn task(&self) -> &TaskHandle {
        &self.task
    }
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("name", &self.spec.name)
            .field("elapsed_steps", &self.elapsed_steps)
            .field("sim_time", &self.sim_time())
            .finish_non_exhaustive()
    }
}
