//! The six tasks, one file each, in the paper's order, and the two paper-era variants.

mod ant;
mod half_cheetah;
mod hopper;
mod humanoid;
mod inverted_double_pendulum;
mod walker2d;

use std::sync::{Arc, OnceLock};

use mujoco_rs::prelude::MjModel;

use crate::sim::{ContactForces, Task};
use crate::{EnvError, EnvSpec, Result};

/// The six environments and the two variants.
pub(crate) const BUILTIN: usize = 8;

/// The tasks: the paper's six in its order, then the variants; an env's index here is its
/// model-cache slot.
pub(crate) static TASKS: [&dyn Task; BUILTIN] = [
    &inverted_double_pendulum::InvertedDoublePendulum,
    &hopper::Hopper,
    &walker2d::Walker2d,
    &half_cheetah::HalfCheetah,
    &ant::Ant {
        contact_forces: ContactForces::Computed,
    },
    &humanoid::Humanoid {
        contact_forces: ContactForces::Computed,
    },
    &ant::Ant {
        contact_forces: ContactForces::Zero,
    },
    &humanoid::Humanoid {
        contact_forces: ContactForces::Zero,
    },
];

/// The specs, in the same order as [`TASKS`].
pub(crate) static SPECS: [EnvSpec; BUILTIN] = [
    inverted_double_pendulum::SPEC,
    hopper::SPEC,
    walker2d::SPEC,
    half_cheetah::SPEC,
    ant::SPEC,
    humanoid::SPEC,
    ant::ZERO_CONTACTS_SPEC,
    humanoid::ZERO_CONTACTS_SPEC,
];

/// How many of [`SPECS`] are the paper's six.
pub(crate) const PAPER_ENVS: usize = 6;

/// One compiled model per task, shared by every `Env` of that task (`mjModel` is read-only
/// during simulation). Compilation errors are kept so every later `Env::new` reports them too.
pub(crate) fn cached_model(slot: usize, task: &dyn Task) -> Result<Arc<MjModel>> {
    static MODELS: [OnceLock<std::result::Result<Arc<MjModel>, String>>; BUILTIN] =
        [const { OnceLock::new() }; BUILTIN];
    let env = task.spec().name;
    let cell = MODELS.get(slot).ok_or_else(|| EnvError::Model {
        env,
        reason: format!("no model slot {slot}"),
    })?;
    cell.get_or_init(|| {
        crate::sim::check_library_version()?;
        MjModel::from_xml_string(task.xml())
            .map(Arc::new)
            .map_err(|e| e.to_string())
    })
    .clone()
    .map_err(|reason| EnvError::Model { env, reason })
}
