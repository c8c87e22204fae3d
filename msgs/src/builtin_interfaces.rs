//! `builtin_interfaces`: time stamps and durations.

use crate::ros_message;

/// `builtin_interfaces/msg/Time`.
pub const TIME_MSG: &str = "\
# A point in time: seconds and nanoseconds since the epoch of the clock that made it
# (the Unix epoch for system time, the start of the simulation for simulated time).
int32 sec
uint32 nanosec    # in [0, 1e9)
";

/// `builtin_interfaces/msg/Duration`.
pub const DURATION_MSG: &str = "\
# A span of time: seconds plus a non-negative fraction in nanoseconds.
int32 sec
uint32 nanosec    # in [0, 1e9)
";

ros_message! {
    /// A time stamp: `sec` + `nanosec` / 1e9 seconds. Ordered by time (the fraction is
    /// always in [0, 1e9)).
    #[derive(Copy, Eq, Hash, PartialOrd, Ord)]
    pub struct Time("builtin_interfaces", "Time", TIME_MSG) {
        pub sec: i32,
        pub nanosec: u32,
    }
}

ros_message! {
    /// A duration: `sec` + `nanosec` / 1e9 seconds.
    #[derive(Copy, Eq, Hash, PartialOrd, Ord)]
    pub struct Duration("builtin_interfaces", "Duration", DURATION_MSG) {
        pub sec: i32,
        pub nanosec: u32,
    }
}

const NANOS_PER_SEC: i64 = 1_000_000_000;

fn split_nanos(nanos: i64) -> (i32, u32) {
    // The fraction is never negative: -1.5 s is sec = -2, nanosec = 5e8 (as rclcpp does).
    let sec = nanos.div_euclid(NANOS_PER_SEC);
    let nanosec = nanos.rem_euclid(NANOS_PER_SEC) as u32;
    (sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32, nanosec)
}

impl Time {
    /// From nanoseconds since the clock's epoch (saturating in 2038, like ROS 2).
    pub fn from_nanos(nanos: i64) -> Time {
        let (sec, nanosec) = split_nanos(nanos);
        Time { sec, nanosec }
    }

    /// From seconds, rounded to the nearest nanosecond.
    pub fn from_secs_f64(secs: f64) -> Time {
        Time::from_nanos((secs * 1e9).round() as i64)
    }

    pub fn to_nanos(&self) -> i64 {
        self.sec as i64 * NANOS_PER_SEC + self.nanosec as i64
    }

    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// The system clock now.
    pub fn now() -> Time {
        let since_epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Time::from_nanos(since_epoch.as_nanos().min(i64::MAX as u128) as i64)
    }
}

impl Duration {
    pub fn from_nanos(nanos: i64) -> Duration {
        let (sec, nanosec) = split_nanos(nanos);
        Duration { sec, nanosec }
    }

    pub fn to_nanos(&self) -> i64 {
        self.sec as i64 * NANOS_PER_SEC + self.nanosec as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanos_round_trip_with_a_non_negative_fraction() {
        for nanos in [
            0,
            1,
            999_999_999,
            1_000_000_000,
            1_500_000_000,
            -1,
            -1_500_000_000,
        ] {
            let t = Time::from_nanos(nanos);
            assert!(t.nanosec < 1_000_000_000);
            assert_eq!(t.to_nanos(), nanos);
        }
        assert_eq!(
            Time::from_nanos(-1_500_000_000),
            Time {
                sec: -2,
                nanosec: 500_000_000
            }
        );
        assert_eq!(
            Time::from_secs_f64(0.008),
            Time {
                sec: 0,
                nanosec: 8_000_000
            }
        );
        assert_eq!(Time::from_secs_f64(2.5).as_secs_f64(), 2.5);
    }
}
