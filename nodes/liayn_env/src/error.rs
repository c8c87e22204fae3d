//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong when building or driving an [`Env`](crate::Env).
///
/// Every fallible call returns this; nothing in the crate panics on bad input.
#[derive(Error, Debug, Clone, PartialEq)]
pub enum EnvError {
    /// `name` is none of the six environments; `known` lists the valid names.
    #[error(
        "unknown environment {name:?}; known environments: {} (or a task file, a path ending in .yaml)",
        known.join(", ")
    )]
    UnknownEnv { name: String, known: Vec<String> },

    /// The action has the wrong length or a non-finite entry. The simulation was not touched.
    #[error("bad action for {env}: {reason}")]
    BadAction { env: &'static str, reason: String },

    /// A state given to `set_state` has the wrong length or a non-finite entry.
    /// The simulation was not touched.
    #[error("bad state for {env}: {reason}")]
    BadState { env: &'static str, reason: String },

    /// Joint states lack joints (or velocities) the observation needs; `missing` says which.
    #[error("joint states cannot give {env}'s observation: missing {}", missing.join(", "))]
    MissingJoints { env: &'static str, missing: Vec<String> },

    /// A task file cannot be read, does not parse, or names what its model lacks. `reason`
    /// names the key (and the joint, actuator, body, sensor or site) at fault.
    #[error("task file {path}: {reason}")]
    TaskFile { path: String, reason: String },

    /// MuJoCo rejected the embedded model (would mean a broken build or a library mismatch).
    #[error("MuJoCo model for {env} failed: {reason}")]
    Model { env: &'static str, reason: String },
}

/// Shorthand used throughout the crate.
pub type Result<T, E = EnvError> = std::result::Result<T, E>;
