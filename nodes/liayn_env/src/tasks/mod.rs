//! The six tasks, one file each, in the paper's order.

mod ant;
mod half_cheetah;
mod hopper;
mod humanoid;
mod inverted_double_pendulum;
mod walker2d;

use crate::sim::Task;
use crate::EnvSpec;

/// The tasks, in the paper's order; an env's index here is its model-cache slot.
pub(crate) static TASKS: [&dyn Task; 6] = [
    &inverted_double_pendulum::InvertedDoublePendulum,
    &hopper::Hopper,
    &walker2d::Walker2d,
    &half_cheetah::HalfCheetah,
    &ant::Ant,
    &humanoid::Humanoid,
];

/// The specs, in the same order as [`TASKS`].
pub(crate) static SPECS: [EnvSpec; 6] = [
    inverted_double_pendulum::SPEC,
    hopper::SPEC,
    walker2d::SPEC,
    half_cheetah::SPEC,
    ant::SPEC,
    humanoid::SPEC,
];
