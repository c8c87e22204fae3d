//! The one error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong while configuring, running or resuming a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A params file or `-p` value that cannot be used; the message names the key and the
    /// file (see [`liayn_ros::params::ParamError`]).
    // Boxed: ParamError is large and this enum travels through every `?`.
    #[error(transparent)]
    Params(#[from] Box<liayn_ros::params::ParamError>),
    /// A `--ros-args` block that cannot be understood.
    #[error(transparent)]
    RosArgs(#[from] liayn_ros::ros_args::RosArgsError),
    /// A configuration value out of its domain (set in code, not read from a file).
    #[error("invalid configuration `{key}`: {problem}")]
    Config { key: &'static str, problem: String },
    /// The learning core refused something.
    #[error(transparent)]
    Core(#[from] liayn_core::Error),
    /// A tensor operation failed.
    #[error("tensor operation: {0}")]
    Candle(#[from] candle_core::Error),
    /// The environment refused something.
    #[error(transparent)]
    Env(#[from] liayn_env::EnvError),
    /// A file could not be read or written.
    // Not a `source`: the message already ends with it, and an error chain would say it twice.
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A checkpoint that cannot be written or read back.
    #[error("checkpoint {}: {problem}", path.display())]
    Checkpoint { path: PathBuf, problem: String },
    /// Demonstrations that cannot be had.
    #[error("demonstrations: {0}")]
    Demos(String),
    /// The learning-curve plot failed.
    #[error("plot {}: {problem}", path.display())]
    Plot { path: PathBuf, problem: String },
}

impl From<liayn_ros::params::ParamError> for TrainError {
    fn from(e: liayn_ros::params::ParamError) -> Self {
        TrainError::Params(Box::new(e))
    }
}

/// `Result` with the crate's [`TrainError`].
pub type Result<T> = std::result::Result<T, TrainError>;

/// Shorthand for an I/O error on `path`.
pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> TrainError {
    let path = path.into();
    move |error| TrainError::Io { path, error }
}

/// Shorthand for a checkpoint error on `path`.
pub(crate) fn ckpt_err(path: impl Into<PathBuf>, problem: impl Into<String>) -> TrainError {
    TrainError::Checkpoint {
        path: path.into(),
        problem: problem.into(),
    }
}
