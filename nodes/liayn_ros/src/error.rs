//! The one error type of liayn_ros.

use crate::context::DdsConfigError;
use crate::names::NameError;
use crate::params::ParamError;
use crate::ros_args::RosArgsError;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    RosArgs(#[from] RosArgsError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Name(#[from] NameError),
    #[error(transparent)]
    DdsConfig(#[from] DdsConfigError),
    #[error("DDS: cannot create {what}: {source}")]
    Create {
        what: String,
        #[source]
        source: ros2_client::CreateError,
    },
    #[error("DDS: cannot create node {node}: {reason}")]
    Node { node: String, reason: String },
    #[error("DDS: publishing on {topic} failed: {reason}")]
    Publish { topic: String, reason: String },
    #[error("cannot install the signal handlers: {0}")]
    Signals(#[source] std::io::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
