//! QoS profiles, chosen for what each topic carries.
//!
//! Every publisher is reliable: a reliable writer matches both reliable and best-effort
//! readers, so `ros2 topic echo` and `ros2 bag record` (which adapt to the publisher, or
//! ask for reliable by default) and a sensor-data subscriber all receive. Durability is
//! volatile everywhere here: a late joiner gets the next message, not an old one.
//!
//! rustdds applies back-pressure to a reliable writer whose window (its history depth)
//! is full of unacknowledged samples. That is right for the lock-step control topics
//! (`step`, `action`, `reset`: a transition must not be lost) and wrong for monitoring
//! streams (`joint_states`, `/clock`), where a slow `ros2 topic echo` must not slow the
//! simulator: those fail at once when the window is full ([`WhenFull::Fail`]), and the
//! node drops that sample, as keep-last does in other DDS implementations.

use std::time::Duration;

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// Monitoring streams published every step (`joint_states`): reliable, volatile,
/// keep-last 10 (the ROS 2 default depth), never blocking the publisher.
pub fn state_stream() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// `/clock`: the same as [`state_stream`]. rclcpp's clock subscription asks for best
/// effort, depth 1, which this matches; a reliable reader gets every tick it can keep up
/// with (a depth of 1 here would drop every tick sent before the previous one's ack).
pub fn clock() -> QosProfile {
    state_stream()
}

/// Lock-step control topics (`step`, `action`, `reset`): reliable, volatile, keep-last
/// 64, waiting up to 100 ms for room before the write reports it would block.
pub fn control() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 64 })
}
