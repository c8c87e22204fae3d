//! The shared core: model loading, the Gym stepping sequence, state writes and reset noise.
//!
//! Every environment is a [`Task`] (the task-specific parts: observation, reward,
//! termination, noise scales) on top of one [`Sim`] (the MuJoCo parts, identical for all).

use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase, MjtTrn};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::error::{EnvError, Result};
use crate::{EnvSpec, RewardTerms};

/// The simulation state type: one `mjData` over a shared, immutable `mjModel`.
pub(crate) type Data = MjData<Arc<MjModel>>;

/// The random number generator behind the reset noise (seeded by [`Env::new`](crate::Env::new)
/// and [`Env::reseed`](crate::Env::reseed)).
pub(crate) type EnvRng = ChaCha8Rng;

/// What Ant's and Humanoid's contact-force observation entries and contact cost read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ContactForces {
    /// `cfrc_ext` as `mj_rnePostConstraint` computes it after each step (Gymnasium; what the
    /// v3 code meant).
    Computed,
    /// Zero, as under mujoco-py with MuJoCo ≥ 2.0, where the paper's experts and runs were
    /// made (openai/gym#1541). Same dimensions; the dynamics do not change.
    Zero,
}

impl ContactForces {
    /// The contact-force observation entries: every body's `cfrc_ext` wrench, flattened,
    /// each entry clamped to `range` if given; all zero for [`ContactForces::Zero`].
    pub(crate) fn entries(self, data: &Data, range: Option<(f64, f64)>) -> Vec<f64> {
        let wrenches = data.cfrc_ext().as_flattened();
        match (self, range) {
            (ContactForces::Zero, _) => vec![0.0; wrenches.len()],
            (ContactForces::Computed, None) => wrenches.to_vec(),
            (ContactForces::Computed, Some((lo, hi))) => wrenches.iter().map(|v| v.clamp(lo, hi)).collect(),
        }
    }
}

/// What one env step produced, in the task's own terms.
pub(crate) struct Outcome {
    /// The reward, summed in the same order as Gym sums it.
    pub reward: f64,
    pub terms: RewardTerms,
    /// A failure ("unhealthy") end of the episode, as opposed to the time limit.
    pub terminated: bool,
}

/// Which parts of `(qpos, qvel)` an observation depends on.
pub(crate) enum ObservedState {
    /// All of it (the built-in tasks, and task files that observe bodies or sensors,
    /// which depend on the whole kinematic chain).
    All,
    /// These `qpos` and `qvel` indices only.
    Parts { qpos: Vec<usize>, qvel: Vec<usize> },
}

/// The task-specific half of an environment. One zero-sized implementor per environment file.
pub(crate) trait Task: Sync {
    fn spec(&self) -> &'static EnvSpec;

    /// The MJCF text, embedded at build time (a task file's: its model file as read).
    fn xml(&self) -> &str;

    /// The parts of the state the observation reads, for building it from joint states.
    fn observed_state(&self) -> ObservedState {
        ObservedState::All
    }

    /// The actuators (`ctrl` indices) the action's entries drive, in order. The six
    /// built-in tasks drive all `nu` in model order; a task file may choose.
    fn actuator_ids(&self, nu: usize) -> Vec<usize> {
        (0..nu).collect()
    }

    /// `control.action: delta` of a task file: the action is a step from the driven joints'
    /// measured positions. The built-in tasks command their actuators directly.
    fn delta_action(&self) -> Option<&DeltaAction> {
        None
    }

    /// Start state: the model's reference pose `qpos0` (and zero velocity) plus noise.
    fn initial_state(&self, qpos0: &[f64], nv: usize, rng: &mut EnvRng) -> (Vec<f64>, Vec<f64>);

    /// Appends the observation of the current `data` to `obs` (which arrives empty).
    fn observe(&self, data: &Data, obs: &mut Vec<f64>);

    /// Whatever the reward needs from the state before the step (a position, for the
    /// forward term). Read from `data` as it stands, like Gym does.
    fn before_step(&self, data: &Data) -> [f64; 2];

    /// Reward terms and termination after the step. `action` is the action as given,
    /// `dt` the env step length in seconds.
    fn outcome(&self, data: &Data, before: [f64; 2], action: &[f64], dt: f64) -> Outcome;

    /// Domain randomisation, drawn at every reset (a task file's `randomize:`), with its
    /// push resolved against the model. The built-in tasks have none.
    fn randomization(&self) -> Option<(&crate::dynamics::Randomization, Option<crate::dynamics::Push>)> {
        None
    }
}

/// A delta action (`control.action: delta`): `target = measured + max x action`, per
/// entry, the action in [-1, 1].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DeltaAction {
    /// The largest step, `max_delta` (rad, or m on a slide).
    pub max: f64,
    /// The `qpos` address of each action entry's joint.
    pub qpos: Vec<usize>,
}

/// mujoco-rs panics when the loaded `libmujoco` is not the version its bindings were made
/// for; checking first turns that into an error.
pub(crate) fn check_library_version() -> std::result::Result<(), String> {
    // SAFETY: `mj_version` only returns a constant of the loaded library.
    let linked = unsafe { mujoco_rs::mujoco_c::mj_version() };
    let expected = mujoco_rs::mujoco_c::mjVERSION_HEADER;
    if u32::try_from(linked) == Ok(expected) {
        Ok(())
    } else {
        Err(format!("libmujoco is version {linked}, the bindings expect {expected}"))
    }
}

/// The MuJoCo side of an environment.
pub(crate) struct Sim {
    pub data: Data,
    frame_skip: usize,
    /// `ctrl` index of each action entry.
    actuator_ids: Vec<usize>,
}

impl Sim {
    /// Compiles (or reuses) the task's model and checks it against the task's spec, so a
    /// model edit that changes a dimension fails loudly here rather than in an observation.
    pub fn load(model: Arc<MjModel>, task: &dyn Task) -> Result<Sim> {
        let spec = task.spec();
        let model_error = |reason: String| EnvError::Model { env: spec.name, reason };
        let actuator_ids = task.actuator_ids(model.nu() as usize);
        if actuator_ids.len() != spec.act_dim {
            return Err(model_error(format!(
                "the task drives {} actuators, spec says {}",
                actuator_ids.len(),
                spec.act_dim
            )));
        }
        if model.opt().timestep != spec.timestep {
            return Err(model_error(format!(
                "model timestep {} s, spec says {} s",
                model.opt().timestep,
                spec.timestep
            )));
        }
        let data = MjData::try_new(model).map_err(|e| model_error(e.to_string()))?;
        Ok(Sim {
            data,
            frame_skip: spec.frame_skip,
            actuator_ids,
        })
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    pub fn nq(&self) -> usize {
        self.model().nq() as usize
    }

    pub fn nv(&self) -> usize {
        self.model().nv() as usize
    }

    /// Env step length: `frame_skip` physics steps (Gym's `dt`, computed the same way).
    pub fn dt(&self) -> f64 {
        self.model().opt().timestep * self.frame_skip as f64
    }

    /// `mj_resetData`: time 0, zero velocities, controls, warm start and derived quantities,
    /// `qpos = qpos0`.
    pub fn reset_data(&mut self) {
        self.data.reset();
    }

    /// Writes a state whose lengths the caller has checked, then recomputes everything
    /// derived from it.
    ///
    /// Gym's `set_state` runs `mj_forward` only, which leaves `cfrc_ext` (contact forces,
    /// in the Ant and Humanoid observations) as the previous step computed them. We also run
    /// `mj_rnePostConstraint`, so the observation right after a state write describes that
    /// state. Neither function feeds the next `mj_step`, so the dynamics are unchanged.
    pub fn write_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.data.rne_post_constraint();
    }

    /// Gym's `do_simulation`: `ctrl = action` (MuJoCo clamps it to `ctrlrange` inside the
    /// actuation stage, leaving `ctrl` itself as given), `frame_skip` calls of `mj_step`,
    /// then `mj_rnePostConstraint` for the contact forces.
    ///
    /// As in Gym, the derived quantities (`xpos`, `site_xpos`, `cinert`, `cvel`,
    /// `qfrc_actuator`, `qfrc_constraint`, ...) are those of MuJoCo's last evaluation
    /// inside the final `mj_step`, not of the integrated `qpos`/`qvel`. The observations
    /// and rewards read them as they are, which is what makes them match Gym's.
    ///
    /// A task that drives only some actuators leaves the others' `ctrl` at 0.
    pub fn advance(&mut self, action: &[f64]) {
        let ctrl = self.data.ctrl_mut();
        for (&a, &i) in action.iter().zip(&self.actuator_ids) {
            ctrl[i] = a;
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }
}

/// An actuator's name; an unnamed one (Gymnasium's reacher has two) is called by the
/// joint it drives, else `actuator<i>`.
pub(crate) fn actuator_name(model: &MjModel, a: usize) -> String {
    match model.id_to_name(MjtObjBase::mjOBJ_ACTUATOR, a) {
        Some(name) if !name.is_empty() => name.to_string(),
        _ => {
            let joint = (model.actuator_trntype()[a] == MjtTrn::mjTRN_JOINT)
                .then(|| model.id_to_name(MjtObjBase::mjOBJ_JOINT, model.actuator_trnid()[a][0] as usize))
                .flatten()
                .filter(|n| !n.is_empty());
            joint.map_or_else(|| format!("actuator{a}"), str::to_string)
        }
    }
}

/// Uniform noise on `[-half_width, half_width)`, as numpy's `uniform(-s, s)` draws it.
pub(crate) fn uniform(rng: &mut EnvRng, half_width: f64) -> f64 {
    let u: f64 = rng.random();
    -half_width + (2.0 * half_width) * u
}

/// Standard normal noise.
pub(crate) fn standard_normal(rng: &mut EnvRng) -> f64 {
    rng.sample(StandardNormal)
}

/// `qpos0 + U(-s, s)` for every coordinate, quaternion entries included (Gym adds the
/// noise to the raw coordinates and leaves normalisation to MuJoCo).
pub(crate) fn uniform_around(base: &[f64], half_width: f64, rng: &mut EnvRng) -> Vec<f64> {
    base.iter().map(|&b| b + uniform(rng, half_width)).collect()
}

/// `0 + s * N(0, 1)` for `n` velocities.
pub(crate) fn scaled_normal(n: usize, scale: f64, rng: &mut EnvRng) -> Vec<f64> {
    (0..n).map(|_| scale * standard_normal(rng)).collect()
}

/// `0 + U(-s, s)` for `n` velocities.
pub(crate) fn uniform_zero_mean(n: usize, half_width: f64, rng: &mut EnvRng) -> Vec<f64> {
    (0..n).map(|_| uniform(rng, half_width)).collect()
}

/// `sum(a_i^2)`, the quadratic control cost before its weight.
pub(crate) fn sum_of_squares(values: &[f64]) -> f64 {
    values.iter().map(|v| v * v).sum()
}

/// Pushes `values` clipped to `[lo, hi]` (numpy's `clip`).
pub(crate) fn extend_clipped(obs: &mut Vec<f64>, values: &[f64], lo: f64, hi: f64) {
    obs.extend(values.iter().map(|v| v.clamp(lo, hi)));
}
