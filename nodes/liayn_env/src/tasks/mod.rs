//! The six tasks, one file each, in the paper's order, and the two paper-era variants.

mod ant;
mod half_cheetah;
mod hopper;
mod humanoid;
mod inverted_double_pendulum;
mod walker2d;

use crate::sim::{ContactForces, Task};
use crate::EnvSpec;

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
