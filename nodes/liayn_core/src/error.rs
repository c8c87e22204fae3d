//! The one error type of the crate.

/// Everything that can go wrong in the learning core.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A tensor operation failed (shape mismatch, device, dtype...).
    #[error("tensor operation: {0}")]
    Candle(#[from] candle_core::Error),
    /// A configuration value is out of its domain; `key` names the field.
    #[error("invalid configuration `{key}`: {reason}")]
    Config { key: &'static str, reason: String },
    /// Inputs of the wrong size reached a function.
    #[error("shape mismatch in {context}: expected {expected}, got {got}")]
    Shape {
        context: &'static str,
        expected: String,
        got: String,
    },
    /// The replay buffer (or another sampler) has too little to give.
    #[error("not enough data: {0}")]
    NotEnoughData(String),
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for a configuration error naming its key.
pub(crate) fn config_err(key: &'static str, reason: impl Into<String>) -> Error {
    Error::Config {
        key,
        reason: reason.into(),
    }
}
