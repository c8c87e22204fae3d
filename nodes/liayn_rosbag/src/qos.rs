//! QoS between the bag and DDS: what a discovered publisher offers (recorded as rosbag2
//! does), what the recorder asks for, and what the player offers again.
//!
//! | | reliability | durability | history |
//! |---|---|---|---|
//! | recorded offer ([`offered_profile`]) | the writer's | the writer's | `unknown`, depth 0 (discovery does not carry it; rosbag2 writes the same) |
//! | recorder's subscription ([`recording_qos`]) | reliable if every offer is, else best effort | transient local if every offer is, else volatile | keep last [`RECORDING_DEPTH`] |
//! | player's publisher ([`playback_qos`]) | the offers' if they agree, else reliable | the offers' if they agree, else volatile | keep last / keep all as recorded; depth 10 where unknown |
//!
//! The recorder's rules make its subscription match every publisher it saw (a best-effort
//! reader matches a reliable writer; a volatile reader a transient-local one). The player's
//! rule for disagreeing offers is the offer that matches every reader (reliable) without
//! handing late joiners history that not every original publisher would have (volatile).
//! An empty offer list (a bag from a writer that records none) plays with rclcpp's
//! publisher default: reliable, volatile, keep last 10.

use std::time::Duration as StdDuration;

use std::collections::BTreeMap;

use liayn_ros::params::{ParamDecl, ParamError, ParamValue, Params};

use liayn_bag::qos::{
    Durability, History, Liveliness, QosOverride, QosProfile as BagQos, QosTime, Reliability,
};
use ros2_client::qos::{self as rq, WhenFull};
use ros2_client::QosProfile;
use rustdds::discovery::PublicationBuiltinTopicData;
use rustdds::policy;

/// The recorder's keep-last depth: room for a burst while the bag writer compresses a chunk.
pub const RECORDING_DEPTH: usize = 1000;

/// The depth the player uses where the bag does not say (rclcpp's default).
pub const DEFAULT_DEPTH: usize = 10;

/// How long a reliable write waits for room before the player tries again (and checks
/// whether it was asked to stop).
pub const RELIABLE_WAIT: StdDuration = StdDuration::from_millis(100);

fn qos_time(d: rustdds::Duration) -> QosTime {
    if d == rustdds::Duration::INFINITE {
        return QosTime::INFINITE;
    }
    let ns = d.to_nanoseconds().max(0) as u64;
    QosTime {
        sec: ns / 1_000_000_000,
        nsec: ns % 1_000_000_000,
    }
}

/// A finite, specified duration, or `None` for infinite / unspecified (ROS 2's default).
fn std_duration(t: QosTime) -> Option<StdDuration> {
    if t == QosTime::INFINITE || t == QosTime::UNSPECIFIED {
        return None;
    }
    Some(StdDuration::from_secs(t.sec) + StdDuration::from_nanos(t.nsec))
}

/// The profile a discovered writer offers, in rosbag2's terms. Missing policies have their
/// DDS defaults (reliable for a writer, volatile, automatic liveliness, no limits).
pub fn offered_profile(w: &PublicationBuiltinTopicData) -> BagQos {
    let reliability = match w.reliability {
        Some(policy::Reliability::BestEffort) => Reliability::BestEffort,
        _ => Reliability::Reliable,
    };
    let durability = match w.durability {
        None | Some(policy::Durability::Volatile) => Durability::Volatile,
        // Transient and persistent deliver at least what transient local does.
        Some(_) => Durability::TransientLocal,
    };
    let (liveliness, lease) = match w.liveliness {
        None => (Liveliness::Automatic, QosTime::INFINITE),
        Some(policy::Liveliness::Automatic { lease_duration }) => {
            (Liveliness::Automatic, qos_time(lease_duration))
        }
        Some(policy::Liveliness::ManualByParticipant { lease_duration }) => {
            (Liveliness::ManualByNode, qos_time(lease_duration))
        }
        Some(policy::Liveliness::ManualByTopic { lease_duration }) => {
            (Liveliness::ManualByTopic, qos_time(lease_duration))
        }
    };
    BagQos {
        history: History::Unknown,
        depth: 0,
        reliability,
        durability,
        deadline: w.deadline.map_or(QosTime::INFINITE, |d| qos_time(d.0)),
        lifespan: w
            .lifespan
            .map_or(QosTime::INFINITE, |l| qos_time(l.duration)),
        liveliness,
        liveliness_lease_duration: lease,
        avoid_ros_namespace_conventions: false,
    }
}

/// The recorder's subscription for a topic with these offers (see the module table).
pub fn recording_qos(offers: &[BagQos]) -> QosProfile {
    let all = |f: &dyn Fn(&BagQos) -> bool| !offers.is_empty() && offers.iter().all(f);
    let reliable = all(&|o| o.reliability == Reliability::Reliable);
    let latched = all(&|o| o.durability == Durability::TransientLocal);
    let base = QosProfile::subscription_default().history(rq::History::KeepLast {
        depth: RECORDING_DEPTH,
    });
    let base = if reliable {
        base.reliability_reliable(WhenFull::DEFAULT)
    } else {
        base.reliability_best_effort()
    };
    base.durability(if latched {
        rq::Durability::TransientLocal
    } else {
        rq::Durability::Volatile
    })
}

/// What the player offers for a topic recorded with `offers`, and what it had to decide
/// because the offers disagree (for a warning).
pub fn playback_qos(offers: &[BagQos]) -> (QosProfile, Vec<String>) {
    let mut notes = Vec::new();
    let Some(first) = offers.first() else {
        return (
            QosProfile::publisher_default()
                .reliability_reliable(WhenFull::Wait(RELIABLE_WAIT))
                .durability(rq::Durability::Volatile)
                .history(rq::History::KeepLast {
                    depth: DEFAULT_DEPTH,
                }),
            notes,
        );
    };
    let agree = |f: &dyn Fn(&BagQos) -> bool| offers.iter().all(|o| f(o) == f(first));

    let reliable = if agree(&|o| o.reliability == Reliability::BestEffort) {
        first.reliability != Reliability::BestEffort
    } else {
        notes.push("publishers offered both reliable and best effort: playing reliable".into());
        true
    };
    let latched = if agree(&|o| o.durability == Durability::TransientLocal) {
        first.durability == Durability::TransientLocal
    } else {
        notes.push("publishers offered both transient local and volatile: playing volatile".into());
        false
    };
    let depth = offers
        .iter()
        .filter(|o| o.history == History::KeepLast)
        .map(|o| o.depth as usize)
        .max()
        .filter(|d| *d > 0);
    let history = if offers.iter().all(|o| o.history == History::KeepAll) {
        rq::History::KeepAll
    } else {
        rq::History::KeepLast {
            depth: depth.unwrap_or(DEFAULT_DEPTH),
        }
    };
    // Deadlines, lifespans and leases only where every publisher had the same.
    let same = |f: &dyn Fn(&BagQos) -> QosTime| {
        if offers.iter().all(|o| f(o) == f(first)) {
            std_duration(f(first))
        } else {
            None
        }
    };
    let profile = QosProfile::publisher_default()
        .reliability(if reliable {
            rq::Reliability::Reliable {
                when_full: WhenFull::Wait(RELIABLE_WAIT),
            }
        } else {
            rq::Reliability::BestEffort
        })
        .durability(if latched {
            rq::Durability::TransientLocal
        } else {
            rq::Durability::Volatile
        })
        .history(history)
        .deadline(same(&|o| o.deadline))
        .lifespan(same(&|o| o.lifespan))
        // The player asserts nothing by hand, so it offers automatic liveliness.
        .liveliness(rq::Liveliness::Automatic)
        .liveliness_lease(same(&|o| o.liveliness_lease_duration));
    (profile, notes)
}

/// `base` with the policies an overrides file sets for the topic (`ros2 bag record|play
/// --qos-profile-overrides-path`). `system_default` and `unknown` leave a policy as it was;
/// a depth alone changes a keep-last history's depth.
pub fn with_override(base: QosProfile, o: &QosOverride) -> QosProfile {
    let mut p = base;
    let depth = |p: &QosProfile| match p.history {
        rq::History::KeepLast { depth } => depth,
        rq::History::KeepAll => DEFAULT_DEPTH,
    };
    match o.history {
        Some(History::KeepLast) => {
            p.history = rq::History::KeepLast {
                depth: o.depth.map_or(depth(&p), |d| d as usize),
            }
        }
        Some(History::KeepAll) => p.history = rq::History::KeepAll,
        _ => {
            if let (Some(d), rq::History::KeepLast { .. }) = (o.depth, p.history) {
                p.history = rq::History::KeepLast { depth: d as usize };
            }
        }
    }
    match o.reliability {
        Some(Reliability::Reliable) if matches!(p.reliability, rq::Reliability::BestEffort) => {
            p.reliability = rq::Reliability::Reliable {
                when_full: WhenFull::Wait(RELIABLE_WAIT),
            }
        }
        Some(Reliability::BestEffort) => p.reliability = rq::Reliability::BestEffort,
        _ => {}
    }
    match o.durability {
        Some(Durability::Volatile) => p.durability = rq::Durability::Volatile,
        Some(Durability::TransientLocal) => p.durability = rq::Durability::TransientLocal,
        _ => {}
    }
    match o.liveliness {
        Some(Liveliness::Automatic) => p.liveliness = rq::Liveliness::Automatic,
        Some(Liveliness::ManualByTopic) => p.liveliness = rq::Liveliness::ManualByTopic,
        _ => {}
    }
    if let Some(t) = o.deadline {
        p.deadline = std_duration(t);
    }
    if let Some(t) = o.lifespan {
        p.lifespan = std_duration(t);
    }
    if let Some(t) = o.liveliness_lease_duration {
        p.liveliness_lease = std_duration(t);
    }
    p
}

/// The parameter naming an overrides file, as the recorder and the player declare it.
pub const OVERRIDES_KEY: &str = "qos_profile_overrides_path";

pub fn overrides_declaration() -> ParamDecl {
    ParamDecl::new(
        OVERRIDES_KEY,
        ParamValue::String(String::new()),
        "a YAML file of per-topic QoS policies to use instead of the chosen ones \
         (ros2 bag --qos-profile-overrides-path; empty: none)",
    )
}

/// The overrides file the parameter names, read and checked (none: no overrides).
pub fn overrides_from_params(p: &Params) -> Result<BTreeMap<String, QosOverride>, ParamError> {
    let path = p.get_str(OVERRIDES_KEY);
    if path.is_empty() {
        return Ok(BTreeMap::new());
    }
    let text = std::fs::read_to_string(path).map_err(|e| p.invalid(OVERRIDES_KEY, format!("{path}: {e}")))?;
    liayn_bag::qos::parse_qos_overrides(&text).map_err(|e| p.invalid(OVERRIDES_KEY, format!("{path}: {e}")))
}

/// One line for a log: `reliable transient_local keep_last 10`.
pub fn describe(p: &QosProfile) -> String {
    let reliability = match p.reliability {
        rq::Reliability::BestEffort => "best_effort",
        rq::Reliability::Reliable { .. } => "reliable",
    };
    let durability = match p.durability {
        rq::Durability::Volatile => "volatile",
        rq::Durability::TransientLocal => "transient_local",
    };
    let history = match p.history {
        rq::History::KeepLast { depth } => format!("keep_last {depth}"),
        rq::History::KeepAll => "keep_all".to_owned(),
    };
    format!("{reliability} {durability} {history}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(reliability: Reliability, durability: Durability) -> BagQos {
        BagQos {
            reliability,
            durability,
            ..BagQos::default()
        }
    }

    #[test]
    fn discovered_writers_are_recorded_like_rosbag2() {
        let guid = rustdds::GUID::GUID_UNKNOWN;
        let mut w = PublicationBuiltinTopicData::new(guid, None, "rt/x".into(), "T".into(), None);
        let p = offered_profile(&w);
        assert_eq!((p.history, p.depth), (History::Unknown, 0));
        assert_eq!(p.reliability, Reliability::Reliable);
        assert_eq!(p.durability, Durability::Volatile);
        assert_eq!(p.deadline, QosTime::INFINITE);
        w.reliability = Some(policy::Reliability::BestEffort);
        w.durability = Some(policy::Durability::TransientLocal);
        w.deadline = Some(policy::Deadline(rustdds::Duration::from_millis(1500)));
        w.liveliness = Some(policy::Liveliness::Automatic {
            lease_duration: rustdds::Duration::INFINITE,
        });
        let p = offered_profile(&w);
        assert_eq!(p.reliability, Reliability::BestEffort);
        assert_eq!(p.durability, Durability::TransientLocal);
        assert_eq!(
            p.deadline,
            QosTime {
                sec: 1,
                nsec: 500_000_000
            }
        );
        assert_eq!(p.liveliness_lease_duration, QosTime::INFINITE);
    }

    #[test]
    fn the_recorder_matches_every_offer() {
        let rel = offer(Reliability::Reliable, Durability::Volatile);
        let be = offer(Reliability::BestEffort, Durability::Volatile);
        let latched = offer(Reliability::Reliable, Durability::TransientLocal);
        let q = recording_qos(std::slice::from_ref(&rel));
        assert!(matches!(q.reliability, rq::Reliability::Reliable { .. }));
        assert_eq!(
            q.history,
            rq::History::KeepLast {
                depth: RECORDING_DEPTH
            }
        );
        let q = recording_qos(&[rel.clone(), be]);
        assert_eq!(q.reliability, rq::Reliability::BestEffort);
        assert_eq!(
            recording_qos(std::slice::from_ref(&latched)).durability,
            rq::Durability::TransientLocal
        );
        assert_eq!(
            recording_qos(&[latched, rel]).durability,
            rq::Durability::Volatile
        );
        assert_eq!(recording_qos(&[]).reliability, rq::Reliability::BestEffort);
    }

    #[test]
    fn the_player_offers_what_was_recorded() {
        let (q, notes) = playback_qos(&[]);
        assert_eq!(describe(&q), "reliable volatile keep_last 10");
        assert!(notes.is_empty());

        let be = BagQos::sensor_data();
        let (q, notes) = playback_qos(std::slice::from_ref(&be));
        assert_eq!(describe(&q), "best_effort volatile keep_last 5");
        assert!(notes.is_empty());

        let latched = BagQos::latched();
        let (q, _) = playback_qos(std::slice::from_ref(&latched));
        assert_eq!(describe(&q), "reliable transient_local keep_last 1");

        // As our recorder writes them: history unknown, depth 0.
        let recorded = BagQos {
            history: History::Unknown,
            depth: 0,
            ..BagQos::default()
        };
        assert_eq!(
            describe(&playback_qos(&[recorded]).0),
            "reliable volatile keep_last 10"
        );
        let all = BagQos {
            history: History::KeepAll,
            ..BagQos::default()
        };
        assert_eq!(
            describe(&playback_qos(&[all]).0),
            "reliable volatile keep_all"
        );

        let (q, notes) = playback_qos(&[be, latched]);
        assert_eq!(describe(&q), "reliable volatile keep_last 5");
        assert_eq!(notes.len(), 2, "{notes:?}");

        let timed = BagQos {
            deadline: QosTime { sec: 2, nsec: 0 },
            lifespan: QosTime::UNSPECIFIED,
            ..BagQos::default()
        };
        let (q, _) = playback_qos(&[timed]);
        assert_eq!(q.deadline, Some(StdDuration::from_secs(2)));
        assert_eq!(q.lifespan, None);
    }
}
