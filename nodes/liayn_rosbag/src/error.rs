//! The one error type of liayn_rosbag.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Start-up: `--ros-args`, parameters, names, the DDS participant, the node.
    #[error(transparent)]
    Ros(#[from] liayn_ros::Error),
    /// Reading or writing the bag.
    #[error(transparent)]
    Bag(#[from] liayn_bag::Error),
    #[error("DDS: cannot create {what}: {source}")]
    Create {
        what: String,
        #[source]
        source: ros2_client::CreateError,
    },
    /// The Foxglove bridge's WebSocket server or one of its channels.
    #[error("Foxglove: cannot create {what}: {reason}")]
    Foxglove { what: String, reason: String },
    #[error("DDS: publishing on {topic} failed: {reason}")]
    Publish { topic: String, reason: String },
    /// A topic of the bag that cannot be played.
    #[error("{bag}: cannot play topic {topic}: {reason}")]
    Unplayable {
        bag: PathBuf,
        topic: String,
        reason: String,
    },
    /// A message of the bag that is not CDR the player can send.
    #[error("{bag}: message {index} (topic {topic}, log time {log_time}): {reason}")]
    BadMessage {
        bag: PathBuf,
        topic: String,
        index: u64,
        log_time: u64,
        reason: String,
    },
}

impl From<liayn_ros::params::ParamError> for Error {
    fn from(e: liayn_ros::params::ParamError) -> Self {
        Error::Ros(e.into())
    }
}

impl From<liayn_ros::names::NameError> for Error {
    fn from(e: liayn_ros::names::NameError) -> Self {
        Error::Ros(e.into())
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
