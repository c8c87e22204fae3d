//! The paper's six MuJoCo environments, with Gym MuJoCo v3 semantics (InvertedDoublePendulum: v2).
//!
//! | name                     | obs | act | frame skip × timestep | reset noise (qpos / qvel)       |
//! |--------------------------|-----|-----|-----------------------|---------------------------------|
//! | `InvertedDoublePendulum` |  11 |   1 | 5 × 10 ms             | U(±0.1) / 0.1·N(0,1)            |
//! | `Hopper`                 |  11 |   3 | 4 × 2 ms              | U(±5e-3) / U(±5e-3)             |
//! | `Walker2d`               |  17 |   6 | 4 × 2 ms              | U(±5e-3) / U(±5e-3)             |
//! | `HalfCheetah`            |  17 |   6 | 5 × 10 ms             | U(±0.1) / 0.1·N(0,1)            |
//! | `Ant`                    | 111 |   8 | 5 × 10 ms             | U(±0.1) / 0.1·N(0,1)            |
//! | `Humanoid`               | 376 |  17 | 5 × 3 ms              | U(±0.01) / U(±0.01)             |
//!
//! Every episode lasts at most 1000 steps. Reaching that limit sets [`Step::truncated`];
//! a failure (an "unhealthy" state, or the pendulum tip dropping to 1 m) sets
//! [`Step::terminated`]. The two are independent, as in Gym: the 1000th step of an episode
//! that also fails on it reports both. Each task's file documents its observation, reward,
//! termination and noise.
//!
//! ```no_run
//! # fn main() -> Result<(), liayn_env::EnvError> {
//! let mut env = liayn_env::Env::new("Hopper", 0)?;
//! let mut obs = env.reset();
//! loop {
//!     let step = env.step(&vec![0.0; env.spec().act_dim])?;
//!     obs = step.obs;
//!     if step.terminated || step.truncated {
//!         break;
//!     }
//! }
//! # let _ = obs;
//! # Ok(())
//! # }
//! ```
//!
//! # Models
//!
//! The MJCF files in `assets/` are this project's, embedded with `include_str!`. Their
//! physical parameters (bodies, geoms, densities, joints, armature, damping, stiffness,
//! gears, control ranges, contact and solver settings, timesteps) are those of the Gym
//! models; the Python test suite compiles each next to Gymnasium's and compares the
//! compiled `mjModel` field by field. Two spellings differ without changing the physics
//! beyond rounding (1e-15): Hopper's and Walker2d's body-local coordinates are written
//! with their exact decimal values, and HalfCheetah's 14 kg total mass comes from a
//! uniform density instead of the deprecated `settotalmass`.
//!
//! # Stepping, as Gym does it
//!
//! `ctrl` is set to the action as given (MuJoCo clamps it to `ctrlrange` internally),
//! `mj_step` runs `frame_skip` times, then `mj_rnePostConstraint` fills `cfrc_ext`. The
//! control cost uses the unclamped action. Observations and rewards read MuJoCo's data
//! as it stands after that sequence, so quantities like `site_xpos` or `cinert` are those
//! MuJoCo computed inside the last `mj_step`, exactly as in Gym. Non-finite actions and
//! wrong lengths are refused with [`EnvError::BadAction`] before anything is touched.
//!
//! If the simulation itself blows up (a state with huge velocities, say), MuJoCo resets its
//! data to the reference pose and warns ("Nan, Inf or huge value in QACC ..."), as it does
//! under Gym. MuJoCo writes its warnings to stderr and to `MUJOCO_LOG.TXT` in the working
//! directory unless the program installs a handler (`mujoco_rs::logging`); this library
//! leaves that process-wide choice to the binary.
//!
//! # Where the Gym versions differ, and what we chose
//!
//! - **Hopper, Walker2d, HalfCheetah, InvertedDoublePendulum:** Gymnasium's v4 keeps the v3
//!   (v2 for the pendulum) task definitions; we match them. v5 changes things we do not
//!   take (e.g. Walker2d-v5 gives both feet friction 1.9; v5 pays the healthy reward only
//!   while healthy).
//! - **Ant:** v3's observation includes the clipped contact forces (`cfrc_ext`, 84 entries,
//!   111 in all) and its reward a contact cost. Gymnasium's Ant-v4 excludes both by default
//!   (`use_contact_forces=False`, 27 entries); with `use_contact_forces=True` it is v3. Ant-v5
//!   drops the world body's rows (105 entries). We follow v3.
//! - **Humanoid:** v3 has a contact cost `min(5e-7 Σ cfrc_ext², 10)`; Gymnasium's v4 removed
//!   it, v5 restored it but with a 348-entry observation. We follow v3 (376 entries, with the
//!   cost).
//! - **Contact forces are real.** Gym v3 ran on mujoco-py with MuJoCo 2.x, which no longer
//!   computed `cfrc_ext` inside `mj_step`, so v3's Ant and Humanoid saw zeros there (and a
//!   zero contact cost). Like Gymnasium, we call `mj_rnePostConstraint` after stepping, so
//!   the forces the v3 code meant to observe are present. The paper-era behaviour is there
//!   as two more environments, `AntZeroContacts` and `HumanoidZeroContacts`: the same
//!   observation size and dynamics, the contact-force entries and the contact cost zero.
//! - **MuJoCo version:** the physics is MuJoCo 3.17's, the same library Gymnasium runs on
//!   here. Gym v3 ran on MuJoCo 1.5/2.x, whose solver and collision code differ in detail,
//!   so numbers from that era are reproduced in distribution, not bit for bit.
//! - **Healthy reward on the failing step:** paid, as in v3 (`terminate_when_unhealthy`).
//! - **Reset noise** follows each env's v3 distribution and scale, drawn from the env's own
//!   ChaCha8 generator (not numpy's), so trajectories are reproducible per seed but are not
//!   the same draws as Gymnasium's for the same seed.
//! - **`set_state`** also runs `mj_rnePostConstraint` (Gym's runs only `mj_forward`), so the
//!   observation right after it reflects the contact forces of the state just set instead
//!   of those left from an earlier step. This does not change the dynamics.
//!
//! # Task files
//!
//! Any MJCF model becomes an environment through a YAML task file (observation terms by
//! joint, sensor and body name; driven actuators and their command interface; frame skip;
//! reset keyframe and noise; termination bounds; horizon; optional reward terms). Its path
//! works wherever a name does: `Env::new("robot/task.yaml", 0)`. It is read and checked
//! against its compiled model when it is opened ([`TaskHandle::open`]; a process opens it
//! once and passes the handle on), and every error names the key at fault
//! ([`EnvError::TaskFile`]). The format: `docs/task_files.md` in the repository.
//!
//! # Joints
//!
//! [`Env::joint_names`] lists the model's one-degree-of-freedom joints (hinges and slides,
//! the planar roots of Hopper, Walker2d and HalfCheetah included) in model order, for
//! `sensor_msgs/JointState`. The free root joint of Ant and Humanoid is not in that list;
//! read it with [`Env::free_joint`].

mod commands;
pub mod controller_manager;
pub mod dynamics;
mod env;
mod error;
pub mod robot_mjcf;
pub mod ros2_control;
mod sim;
mod task_file;
mod task_robot;
mod tasks;
pub mod urdf;

pub use commands::CommandLayout;
pub use env::{Env, FreeJointState, JointStateMap, RewardTerms, Step};
pub use error::{EnvError, Result};
pub use task_file::{looks_like_task_file, ActionMode, CommandInterface, TaskFileInfo};

/// The fixed description of one environment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EnvSpec {
    /// Canonical name, e.g. `"Hopper"`.
    pub name: &'static str,
    /// Length of the observation vector.
    pub obs_dim: usize,
    /// Length of the action vector (the number of actuators).
    pub act_dim: usize,
    /// Steps per episode before it is truncated (1000 for all six).
    pub horizon: usize,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// Physics step length in seconds (the model's `opt.timestep`).
    pub timestep: f64,
}

impl EnvSpec {
    /// Simulated seconds per env step: `frame_skip × timestep` (Gym's `dt`).
    pub fn dt(&self) -> f64 {
        self.timestep * self.frame_skip as f64
    }

    /// The Gym id whose semantics this environment has, e.g. `"Hopper-v3"` (meaningful for
    /// the six built-in environments only).
    pub fn gym_id(&self) -> String {
        let version = if self.name == "InvertedDoublePendulum" { 2 } else { 3 };
        format!("{}-v{version}", self.name)
    }
}

/// The six environments, in the paper's order: InvertedDoublePendulum, Hopper, Walker2d,
/// HalfCheetah, Ant, Humanoid.
pub fn all_specs() -> &'static [EnvSpec] {
    &tasks::SPECS[..tasks::PAPER_ENVS]
}

/// The paper's six and the paper-era variants of Ant and Humanoid (`AntZeroContacts`,
/// `HumanoidZeroContacts`: contact forces and contact cost zero, as under mujoco-py with
/// MuJoCo 2.0): every environment built into this crate.
pub fn builtin_specs() -> &'static [EnvSpec] {
    &tasks::SPECS
}

/// An environment resolved once, at the edge of a process (a command's `--env`, a node's
/// `env` parameter, a run's configuration), and passed down: a built-in env, or a task
/// file read, compiled and checked. Clones share it; there is no process-wide registry,
/// so two task files may give their tasks one name, and a file is read again only by
/// whoever opens it again.
#[derive(Clone)]
pub struct TaskHandle {
    source: Source,
}

#[derive(Clone)]
enum Source {
    /// One of the built-in eight, by its index in [`builtin_specs`].
    Builtin(usize),
    File(std::sync::Arc<task_file::FileTask>),
}

impl TaskHandle {
    /// Resolves `name`: a built-in env's canonical name (`"Hopper"`) or Gym id
    /// (`"Hopper-v3"`, `"InvertedDoublePendulum-v2"`), or a task file's path
    /// (`robot/task.yaml`, read and checked now). Case-sensitive.
    pub fn open(name: &str) -> Result<TaskHandle> {
        let source = match slot_of(name) {
            Ok(slot) => Source::Builtin(slot),
            Err(_) if task_file::looks_like_task_file(name) => Source::File(std::sync::Arc::new(task_file::load(name)?)),
            Err(unknown) => return Err(unknown),
        };
        Ok(TaskHandle { source })
    }

    pub fn spec(&self) -> &'static EnvSpec {
        sim::Task::spec(self.task())
    }

    /// The task's name (a built-in env's canonical name, or a task file's `name:`).
    pub fn name(&self) -> &'static str {
        self.spec().name
    }

    /// The task file it was read from, as an absolute path (`None` for a built-in env).
    pub fn path(&self) -> Option<&std::path::Path> {
        match &self.source {
            Source::Builtin(_) => None,
            Source::File(task) => Some(task.path()),
        }
    }

    /// The MJCF text of its model: embedded in the crate, or the task file's model file as
    /// read (without the files it includes).
    pub fn model_xml(&self) -> &str {
        sim::Task::xml(self.task())
    }

    /// What a task file says beyond its spec (its paths, actuators and command interface);
    /// `None` for a built-in env.
    pub fn task_file_info(&self) -> Option<TaskFileInfo> {
        match &self.source {
            Source::Builtin(_) => None,
            Source::File(task) => Some(task.info()),
        }
    }

    pub(crate) fn task(&self) -> &dyn sim::Task {
        match &self.source {
            Source::Builtin(slot) => tasks::TASKS[*slot],
            Source::File(task) => task.as_ref(),
        }
    }

    /// The compiled model (a built-in env's from the model cache).
    pub(crate) fn model(&self) -> Result<std::sync::Arc<mujoco_rs::prelude::MjModel>> {
        match &self.source {
            Source::Builtin(slot) => tasks::cached_model(*slot, tasks::TASKS[*slot]),
            Source::File(task) => Ok(task.model()),
        }
    }
}

impl std::fmt::Debug for TaskHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.path() {
            None => write!(f, "TaskHandle({})", self.name()),
            Some(path) => write!(f, "TaskHandle({} from {})", self.name(), path.display()),
        }
    }
}

/// The same built-in env, or the same task file.
impl PartialEq for TaskHandle {
    fn eq(&self, other: &TaskHandle) -> bool {
        match (&self.source, &other.source) {
            (Source::Builtin(a), Source::Builtin(b)) => a == b,
            (Source::File(a), Source::File(b)) => a.path() == b.path(),
            _ => false,
        }
    }
}

/// The spec of environment `name` ([`TaskHandle::open`]: a task file's path is read and
/// checked at each call; hold a [`TaskHandle`] where the task is used more than once).
pub fn spec(name: &str) -> Result<&'static EnvSpec> {
    TaskHandle::open(name).map(|t| t.spec())
}

/// Index of a built-in env's `name` in the paper's order (also the model-cache slot).
fn slot_of(name: &str) -> Result<usize> {
    builtin_specs()
        .iter()
        .position(|s| s.name == name || s.gym_id() == name)
        .ok_or_else(|| EnvError::UnknownEnv {
            name: name.to_string(),
            known: builtin_specs().iter().map(|s| s.name.to_string()).collect(),
        })
}

/// The version of the loaded `libmujoco` (3017000 for 3.17.0), for a run's provenance.
pub fn mujoco_library_version() -> i32 {
    // SAFETY: `mj_version` only returns a constant of the loaded library.
    unsafe { mujoco_rs::mujoco_c::mj_version() }
}
