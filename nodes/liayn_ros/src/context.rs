//! The DDS participant every node of a process shares, on the domain of
//! `ROS_DOMAIN_ID`, on loopback only unless asked otherwise.
//!
//! | variable | effect |
//! |---|---|
//! | `ROS_DOMAIN_ID` | the DDS domain, 0 when unset; at most [`MAX_DOMAIN_ID`] |
//! | `ROS_AUTOMATIC_DISCOVERY_RANGE` | `LOCALHOST` (the default here) or `SUBNET` / `SYSTEM_DEFAULT` (every interface) |
//! | `ROS_LOCALHOST_ONLY` | `1` forces localhost, as in ROS 2 Humble |
//! | `LIAYN_UNRESPONSIVE_READER_TIMEOUT` | seconds a reliable reader may leave data unacknowledged before it stops holding back writers ([`UNRESPONSIVE_READER_TIMEOUT`] when unset; `0`: never, RustDDS's own behaviour) |
//!
//! On loopback the participant binds its sockets to 127.0.0.1 (datagrams from other hosts
//! are never received, whatever they carry), advertises only 127.0.0.1, joins and sends multicast on
//! no interface (Linux's `lo` has no multicast), and finds its peers by unicast SPDP to
//! the well-known ports of the first participants on 127.0.0.1 (rustdds' same-host
//! discovery). A peer (Cyclone DDS, Fast DDS) must be configured for loopback the same
//! way; see `tests/python/conftest.py` for Cyclone.

use std::net::{IpAddr, Ipv4Addr};

use ros2_client::Context;
use rustdds::DomainParticipantBuilder;

/// The largest domain id whose RTPS ports fit in 16 bits for the first participants
/// (7400 + 250 * 232 + 10 + 2 * 62 = 65534). rcl has the same limit.
pub const MAX_DOMAIN_ID: u16 = 232;

/// Above this, the ports of a domain reach Linux's ephemeral range (32768 and up), where
/// they can collide with ports the kernel hands out; ROS 2 advises 0..=101 on Linux.
pub const MAX_SAFE_DOMAIN_ID: u16 = 101;

/// How long a matched reliable reader may leave data unacknowledged before it stops holding
/// back this process's writers (a reader killed outright otherwise blocks them, once their
/// send window is full, for its participant's whole lease: 50 s for RustDDS). 1 s: far above
/// an acknowledgement's round trip on a loaded machine (milliseconds), far below the lease.
/// A reader so excluded still gets every sample and repair it asks for while the writer
/// holds it, and rejoins the window once it is less than half a window behind.
pub const UNRESPONSIVE_READER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(1);

/// Which interfaces DDS discovery and traffic use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// 127.0.0.1 only.
    Localhost,
    /// Every interface of the machine.
    Subnet,
}

/// How to create the participant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DdsConfig {
    pub domain_id: u16,
    pub range: DiscoveryRange,
    /// `None`: a dead reader holds writers back for its whole lease.
    pub unresponsive_reader_timeout: Option<std::time::Duration>,
}

/// A DDS setting from the environment that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DdsConfigError {
    #[error("ROS_DOMAIN_ID=`{value}`: must be an integer in 0..={MAX_DOMAIN_ID}")]
    DomainId { value: String },
    #[error(
        "ROS_AUTOMATIC_DISCOVERY_RANGE=`{value}`: liayn supports LOCALHOST, SUBNET and SYSTEM_DEFAULT"
    )]
    Range { value: String },
    #[error("LIAYN_UNRESPONSIVE_READER_TIMEOUT=`{value}`: must be a number of seconds >= 0")]
    ReaderTimeout { value: String },
}

impl DdsConfig {
    /// Loopback on domain `domain_id`.
    pub fn localhost(domain_id: u16) -> DdsConfig {
        DdsConfig {
            domain_id,
            range: DiscoveryRange::Localhost,
            unresponsive_reader_timeout: Some(UNRESPONSIVE_READER_TIMEOUT),
        }
    }

    /// From `ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE` and `ROS_LOCALHOST_ONLY`.
    pub fn from_env() -> Result<DdsConfig, DdsConfigError> {
        let get = |k: &str| std::env::var(k).ok().map(|v| v.trim().to_owned());
        let mut config = DdsConfig::from_vars(
            get("ROS_DOMAIN_ID").as_deref(),
            get("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref(),
            get("ROS_LOCALHOST_ONLY").as_deref(),
        )?;
        if let Some(v) = get("LIAYN_UNRESPONSIVE_READER_TIMEOUT").filter(|v| !v.is_empty()) {
            config.unresponsive_reader_timeout = reader_timeout(&v)?;
        }
        Ok(config)
    }

    fn from_vars(
        domain: Option<&str>,
        range: Option<&str>,
        localhost_only: Option<&str>,
    ) -> Result<DdsConfig, DdsConfigError> {
        let domain_id = match domain {
            None | Some("") => 0,
            Some(v) => v
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= MAX_DOMAIN_ID)
                .ok_or_else(|| DdsConfigError::DomainId {
                    value: v.to_owned(),
                })?,
        };
        let range = match range.map(str::to_ascii_uppercase).as_deref() {
            None | Some("") | Some("LOCALHOST") => DiscoveryRange::Localhost,
            Some("SUBNET") | Some("SYSTEM_DEFAULT") => DiscoveryRange::Subnet,
            Some(_) => {
                return Err(DdsConfigError::Range {
                    value: range.unwrap_or_default().to_owned(),
                })
            }
        };
        let range = if localhost_only == Some("1") {
            DiscoveryRange::Localhost
        } else {
            range
        };
        Ok(DdsConfig {
            range,
            ..DdsConfig::localhost(domain_id)
        })
    }

    /// Creates the participant and the ros2-client context around it.
    pub fn create_context(&self) -> Result<Context, ros2_client::CreateError> {
        if self.domain_id > MAX_SAFE_DOMAIN_ID {
            tracing::warn!(
                "ROS_DOMAIN_ID {} is above {MAX_SAFE_DOMAIN_ID}: its ports may collide with \
                 ephemeral ports on Linux",
                self.domain_id
            );
        }
        let mut builder = DomainParticipantBuilder::new(self.domain_id).same_host_loopback(true);
        if let Some(timeout) = self.unresponsive_reader_timeout {
            builder = builder.unresponsive_reader_timeout(timeout);
        }
        match self.range {
            DiscoveryRange::Localhost => {
                let loopback = IpAddr::V4(Ipv4Addr::LOCALHOST);
                builder = builder.with_only_networks([loopback]).bind_address(loopback);
            }
            DiscoveryRange::Subnet => tracing::info!(
                "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: DDS listens on every interface; any host \
                 that reaches this one can send to this node's RTPS ports (domain {})",
                self.domain_id
            ),
        }
        let participant = builder.build()?;
        // Before the context creates the graph's endpoints: every endpoint announces its
        // type hash, as ROS 2 does.
        crate::type_hashes::register(&participant);
        Context::from_domain_participant(participant)
    }
}

fn reader_timeout(value: &str) -> Result<Option<std::time::Duration>, DdsConfigError> {
    let seconds: f64 = value
        .parse()
        .ok()
        .filter(|s: &f64| s.is_finite() && *s >= 0.0)
        .ok_or_else(|| DdsConfigError::ReaderTimeout {
            value: value.to_owned(),
        })?;
    Ok((seconds > 0.0).then(|| std::time::Duration::from_secs_f64(seconds)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn environment_is_read_like_ros2() {
        let c = DdsConfig::from_vars(None, None, None).unwrap();
        assert_eq!(c, DdsConfig::localhost(0));
        let c = DdsConfig::from_vars(Some("42"), Some("localhost"), None).unwrap();
        assert_eq!(c, DdsConfig::localhost(42));
        let c = DdsConfig::from_vars(Some("232"), Some("SUBNET"), None).unwrap();
        assert_eq!(c.range, DiscoveryRange::Subnet);
        let c = DdsConfig::from_vars(Some("1"), Some("SUBNET"), Some("1")).unwrap();
        assert_eq!(c.range, DiscoveryRange::Localhost);
        for bad in ["233", "-1", "x", "1.5"] {
            let err = DdsConfig::from_vars(Some(bad), None, None).unwrap_err();
            assert!(err.to_string().contains(bad), "{err}");
        }
        assert!(DdsConfig::from_vars(None, Some("OFF"), None).is_err());
        assert_eq!(reader_timeout("0").unwrap(), None);
        assert_eq!(reader_timeout("2.5").unwrap(), Some(std::time::Duration::from_millis(2500)));
        for bad in ["-1", "x", "inf"] {
            assert!(reader_timeout(bad).unwrap_err().to_string().contains(bad));
        }
    }
}
