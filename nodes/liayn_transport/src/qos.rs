//! The five kinds of topic the nodes use, and what each means on either transport.
//!
//! | kind | carries | DDS profile | in-process | publisher when a reader is behind |
//! |---|---|---|---|---|
//! | [`QosKind::Latest`] | weights | reliable, transient local, keep last 1 | one slot per subscriber, replaced; a new subscriber gets the current value at once | never waits in-process; DDS waits up to [`LATEST_WAIT`] for the previous version's ack, then [`PublishError::Backpressure`] |
//! | [`QosKind::Stream`] | transitions | reliable, volatile, keep last [`STREAM_DEPTH`] | a bounded queue of [`STREAM_DEPTH`] per subscriber | waits up to [`STREAM_WAIT`] for room, then [`PublishError::Backpressure`] with the message given back |
//! | [`QosKind::Events`] | evaluations, diagnostics | reliable, volatile, keep last [`EVENTS_DEPTH`] | a queue of [`EVENTS_DEPTH`] per subscriber, oldest overwritten | never waits (DDS: up to [`EVENTS_WAIT`]) |
//! | [`QosKind::Control`] | lock-step `step`, `action`, `reset` | [`liayn_ros::qos::control`]: reliable, volatile, keep last [`CONTROL_DEPTH`] | a queue of [`CONTROL_DEPTH`] per subscriber, oldest overwritten (lock-step has one step in flight) | DDS: waits up to [`CONTROL_WAIT`], then [`PublishError::Backpressure`], and the simulator tries again |
//! | [`QosKind::Monitor`] | `joint_states`, `/clock`, `commands` | [`liayn_ros::qos::state_stream`]: reliable, volatile, keep last [`MONITOR_DEPTH`], failing at once when full | a queue of [`MONITOR_DEPTH`] per subscriber, oldest overwritten | never waits: DDS reports back-pressure at once and the sample is dropped, as keep-last does in other DDS implementations |
//!
//! `Control` and `Monitor` are the profiles that ROS 2 tools match for the simulator's
//! topics (`ros2 topic echo`, `ros2 bag record`, rclpy and Cyclone peers in the tests).
//!
//! A stream never loses a message silently: in-process the publisher gets the
//! back-pressure error; over DDS a reader's history can still overwrite samples its
//! application has not taken yet (rustdds acknowledges what reached the reader's cache),
//! so the subscription checks the writer's sequence numbers and reports a gap as
//! [`RecvError::Lost`].
//!
//! [`PublishError::Backpressure`]: crate::PublishError::Backpressure
//! [`RecvError::Lost`]: crate::RecvError::Lost

use std::time::Duration;

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// What a topic carries, which decides its QoS on either transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum QosKind {
    /// The latest value (weights): a late joiner gets it at once.
    Latest,
    /// A reliable stream (transitions) with back-pressure.
    Stream,
    /// Occasional events (evaluations, diagnostics).
    Events,
    /// Lock-step control between a simulator (or robot) and its agent.
    Control,
    /// Monitoring streams published every step, which must never slow the publisher.
    Monitor,
}

/// Queue depth of a stream, per subscriber (and the DDS history depth).
pub const STREAM_DEPTH: usize = 256;
/// How long a stream publisher waits for room before it reports back-pressure.
pub const STREAM_WAIT: Duration = Duration::from_millis(500);
/// Depth of an events topic.
pub const EVENTS_DEPTH: usize = 10;
/// DDS only: how long a latest-value writer waits for the previous value's ack. Short: a
/// reader that died keeps its match until its lease runs out, and every publish would wait
/// this long for it; a newer value follows soon anyway (the caller counts what did not go).
pub const LATEST_WAIT: Duration = Duration::from_millis(20);
/// DDS only: how long an events writer waits for room.
pub const EVENTS_WAIT: Duration = Duration::from_millis(100);
/// Depth of a lock-step control topic (liayn_ros's `qos::control`).
pub const CONTROL_DEPTH: usize = 64;
/// DDS only: how long a control writer waits for room before it reports back-pressure.
pub const CONTROL_WAIT: Duration = Duration::from_millis(100);
/// Depth of a monitoring stream (liayn_ros's `qos::state_stream`, the ROS 2 default).
pub const MONITOR_DEPTH: usize = 10;

impl QosKind {
    /// The queue depth per subscriber.
    pub fn depth(self) -> usize {
        match self {
            QosKind::Latest => 1,
            QosKind::Stream => STREAM_DEPTH,
            QosKind::Events => EVENTS_DEPTH,
            QosKind::Control => CONTROL_DEPTH,
            QosKind::Monitor => MONITOR_DEPTH,
        }
    }

    /// DDS only: how long a publisher of this kind waits for room before it reports
    /// back-pressure (zero: at once).
    pub fn wait(self) -> Duration {
        match self {
            QosKind::Latest => LATEST_WAIT,
            QosKind::Stream => STREAM_WAIT,
            QosKind::Events => EVENTS_WAIT,
            QosKind::Control => CONTROL_WAIT,
            QosKind::Monitor => Duration::ZERO,
        }
    }

    /// The DDS profile of this kind, for writers and readers alike.
    pub fn profile(self) -> QosProfile {
        let durability = match self {
            QosKind::Latest => Durability::TransientLocal,
            QosKind::Stream | QosKind::Events => Durability::Volatile,
            QosKind::Control => return liayn_ros::qos::control(),
            QosKind::Monitor => return liayn_ros::qos::state_stream(),
        };
        let wait = self.wait();
        QosProfile::publisher_default()
            .reliability_reliable(WhenFull::Wait(wait))
            .durability(durability)
            .history(History::KeepLast {
                depth: self.depth(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::qos::Reliability;

    #[test]
    fn profiles_are_what_the_table_says() {
        let latest = QosKind::Latest.profile();
        assert_eq!(latest.durability, Durability::TransientLocal);
        assert_eq!(latest.history, History::KeepLast { depth: 1 });
        let stream = QosKind::Stream.profile();
        assert_eq!(stream.durability, Durability::Volatile);
        assert_eq!(
            stream.history,
            History::KeepLast {
                depth: STREAM_DEPTH
            }
        );
        assert_eq!(
            stream.reliability,
            Reliability::Reliable {
                when_full: WhenFull::Wait(STREAM_WAIT)
            }
        );
        assert_eq!(
            QosKind::Events.profile().history,
            History::KeepLast { depth: 10 }
        );
    }

    #[test]
    fn the_simulators_kinds_are_the_profiles_ros_tools_match() {
        let control = QosKind::Control.profile();
        assert_eq!(control.history, History::KeepLast { depth: CONTROL_DEPTH });
        assert_eq!(
            control.reliability,
            Reliability::Reliable {
                when_full: WhenFull::Wait(CONTROL_WAIT)
            }
        );
        let monitor = QosKind::Monitor.profile();
        assert_eq!(monitor.history, History::KeepLast { depth: MONITOR_DEPTH });
        assert_eq!(
            monitor.reliability,
            Reliability::Reliable {
                when_full: WhenFull::Fail
            }
        );
        assert_eq!(monitor.durability, Durability::Volatile);
    }
}
