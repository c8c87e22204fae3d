//! Log output: tracing to stderr, with the levels of `--log-level` and `RUST_LOG`.

use tracing_subscriber::layer::{Context, Layer, SubscriberExt};
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{fmt, EnvFilter};

use crate::ros_args::{LogLevel, RosArgs};

/// What is shown when neither `RUST_LOG` nor `--log-level` says otherwise: liayn at info,
/// the DDS stack only when something is wrong. These rustdds and ros2-client records are
/// expected on loopback and silenced: the writer's warning for our own participant's
/// readers (which loopback discovery never gives a locator), the listener's "no
/// multicast" warning and its error on leaving a group it never joined (`lo` has no
/// multicast), the warning that `ROS_DISTRO` is unset (no ROS install is needed), and
/// the sender's warning about discovery datagrams over 1500 bytes (loopback's MTU is 64
/// KiB), the discovery database's "inconsistent topic" error: it is the peer's type that
/// differs, reported at ERROR on every discovery round (the unpatched ros2-client read
/// `/clock` as `builtin_interfaces/Time` in every node; third_party/README.md), and a
/// service server's warning that a request carries no related sample identity: in the
/// Enhanced mapping ros2-client's own client never sends one (by design), and the server
/// then answers to the request's own identity, which is what that client waits for (a
/// robot worker's reset call to `liayn sim` printed it at every reset).
pub const DEFAULT_FILTER: &str = "info,rustdds=warn,rustdds::rtps::writer=error,\
    rustdds::network::udp_listener=off,rustdds::network::udp_sender=error,\
    rustdds::discovery::discovery_db=off,\
    ros2_client=warn,ros2_client::distributions=error,ros2_client::service::wrappers=error";

/// The filter for `ros`: `RUST_LOG` (or the default), then `--log-level LEVEL` for all
/// targets, then each `--log-level target:=LEVEL`.
pub fn filter(ros: &RosArgs) -> String {
    let mut directives = match ros.log_level {
        // The level for liayn; the DDS stack stays at warn or quieter, with its noise off.
        Some(level) => {
            let dds = if level >= LogLevel::Warn {
                level
            } else {
                LogLevel::Warn
            };
            DEFAULT_FILTER
                .replacen("info", level.as_tracing_filter(), 1)
                .replace("=warn", &format!("={}", dds.as_tracing_filter()))
        }
        None => std::env::var("RUST_LOG")
            .ok()
            .filter(|s| !s.trim().is_empty())
            .unwrap_or_else(|| DEFAULT_FILTER.to_owned()),
    };
    for (target, level) in &ros.logger_levels {
        directives.push_str(&format!(",{target}={}", level.as_tracing_filter()));
    }
    directives
}

/// Installs the subscriber for the process (once; later calls are no-ops). rustdds and
/// ros2-client log through the `log` crate, which tracing-subscriber also collects.
pub fn init(ros: &RosArgs) {
    let filter = EnvFilter::try_new(filter(ros)).unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(QuietZeroMatchCounts)
        .with(crate::rosout::RosoutLayer)
        .with(fmt::layer().with_writer(std::io::stderr).with_target(false))
        .try_init();
}

/// ros2-client logs an ERROR each time the match count of a publisher or a subscription is
/// asked before its first peer matched (`get_subscription_count: Publisher ... not known to
/// node.`): that is the ordinary count of 0 while discovery runs, and nodes that wait for
/// their peers ask many times a second. Those records are dropped; every other record of
/// ros2-client goes through the filter as before.
pub struct QuietZeroMatchCounts;

/// Whether a log message is ros2-client's report of a count of 0 before the first match.
pub fn is_zero_match_count_noise(message: &str) -> bool {
    (message.starts_with("get_subscription_count: Publisher") || message.starts_with("get_publisher_count: Subscriber"))
        && message.ends_with("not known to node.")
}

impl<S: tracing::Subscriber> Layer<S> for QuietZeroMatchCounts {
    fn event_enabled(&self, event: &tracing::Event<'_>, _: Context<'_, S>) -> bool {
        struct Message(bool);
        impl tracing::field::Visit for Message {
            fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
                if field.name() == "message" {
                    self.0 |= is_zero_match_count_noise(value);
                }
            }
            fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
                if field.name() == "message" {
                    self.0 |= is_zero_match_count_noise(&format!("{value:?}"));
                }
            }
        }
        if *event.metadata().level() > tracing::Level::ERROR {
            return true;
        }
        let mut m = Message(false);
        event.record(&mut m);
        !m.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros_args::split_ros_args;

    fn filter_for(args: &str) -> String {
        filter(&split_ros_args(args.split_whitespace()).unwrap().1)
    }

    #[test]
    fn only_the_zero_match_count_reports_are_dropped() {
        assert!(is_zero_match_count_noise(
            "get_subscription_count: Publisher GUID {01.0f.aa.bb} not known to node."
        ));
        assert!(is_zero_match_count_noise("get_publisher_count: Subscriber GUID {x} not known to node."));
        assert!(!is_zero_match_count_noise("get_subscription_count: something else failed"));
        assert!(!is_zero_match_count_noise("wait_for_reader requires a running Spinner"));
    }

    #[test]
    fn log_levels_become_filter_directives() {
        let f = filter_for("--ros-args --log-level debug --log-level rustdds:=debug");
        assert!(f.starts_with("debug,rustdds=warn,"), "{f}");
        assert!(f.ends_with(",rustdds=debug"), "{f}");
        assert!(f.contains("rustdds::network::udp_listener=off"), "{f}");
        let f = filter_for("--ros-args --log-level error");
        assert!(f.starts_with("error,rustdds=error,"), "{f}");
        EnvFilter::try_new(f).unwrap();
    }
}


/// Lets a repeated log line through at most once per `period`, and counts the ones held
/// back in between (a flood of the same WARN, e.g. one per refused action, becomes one line
/// a second with a count).
#[derive(Debug, Clone)]
pub struct RateLimit {
    period: std::time::Duration,
    last: Option<std::time::Instant>,
    held_back: u64,
}

impl RateLimit {
    pub fn new(period: std::time::Duration) -> RateLimit {
        RateLimit { period, last: None, held_back: 0 }
    }

    /// `Some(n)` when a line may be logged now, `n` being how many were held back since the
    /// last one; `None` (counted) otherwise.
    pub fn allow(&mut self, now: std::time::Instant) -> Option<u64> {
        match self.last {
            Some(t) if now.duration_since(t) < self.period => {
                self.held_back += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.held_back))
            }
        }
    }

    /// Counts an event at `now`; `Some(n)` when a line is due, `n` the events since the last
    /// line, this one included.
    pub fn hit(&mut self, now: std::time::Instant) -> Option<u64> {
        self.allow(now).map(|held_back| held_back + 1)
    }

    /// The events held back since the last line, and a fresh start: the next one is logged.
    pub fn reset(&mut self) -> u64 {
        self.last = None;
        std::mem::take(&mut self.held_back)
    }
}

#[cfg(test)]
mod rate_limit_tests {
    use super::RateLimit;
    use std::time::{Duration, Instant};

    #[test]
    fn a_flood_becomes_one_line_a_period_with_a_count() {
        let mut r = RateLimit::new(Duration::from_secs(1));
        let t0 = Instant::now();
        assert_eq!(r.allow(t0), Some(0));
        for k in 1..=100 {
            assert_eq!(r.allow(t0 + Duration::from_millis(k * 9)), None);
        }
        assert_eq!(r.allow(t0 + Duration::from_secs(1)), Some(100));
        assert_eq!(r.allow(t0 + Duration::from_millis(1500)), None);
    }

    #[test]
    fn hits_count_themselves_and_a_reset_starts_afresh() {
        let mut limit = RateLimit::new(Duration::from_secs(1));
        let t0 = Instant::now();
        assert_eq!(limit.hit(t0), Some(1));
        let mut lines = Vec::new();
        for k in 1..=250u64 {
            // 100 events a second for 2.5 s
            if let Some(n) = limit.hit(t0 + Duration::from_millis(10 * k)) {
                lines.push(n);
            }
        }
        assert_eq!(lines, [100, 100]);
        assert_eq!(limit.reset(), 50);
        assert_eq!(limit.hit(t0 + Duration::from_secs(3)), Some(1));
    }
}
