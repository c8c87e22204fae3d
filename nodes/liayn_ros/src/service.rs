//! `std_srvs/srv/Trigger` servers: what a node offers to be called with no arguments (the
//! simulator's `~/reset`, as a robot offers one), answered with a success flag and a line.
//! `ros2 service call /sim/reset std_srvs/srv/Trigger` and rclpy's clients call them.

use ros2_client::qos::History;
use ros2_client::service::ServiceMapping;
use ros2_client::{QosProfile, RmwRequestId, ServiceTypeName};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::names::to_ros2_name;
use crate::node::RosNode;

/// `std_srvs/srv/Trigger` request: no fields (CDR carries the one placeholder byte that
/// rosidl gives an empty structure).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct TriggerRequest {
    structure_needs_at_least_one_member: u8,
}

/// `std_srvs/srv/Trigger` response.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}

impl ros2_client::Message for TriggerRequest {}
impl ros2_client::Message for TriggerResponse {}

/// A `std_srvs/srv/Trigger` server of a node, polled by the node's loop.
pub struct TriggerServer {
    server: ros2_client::service::Server<TriggerRequest, TriggerResponse>,
    name: String,
}

impl TriggerServer {
    /// The service's final name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Answers every call waiting with what `handle` returns (`(success, message)`);
    /// returns how many it answered. A call that cannot be read, or an answer that cannot
    /// be sent, is logged.
    pub fn answer_calls(&self, mut handle: impl FnMut() -> (bool, String)) -> usize {
        let mut answered = 0;
        loop {
            let id: RmwRequestId = match self.server.receive_request() {
                Ok(Some((id, _request))) => id,
                Ok(None) => return answered,
                Err(e) => {
                    tracing::error!("{}: unreadable call: {e}", self.name);
                    return answered;
                }
            };
            let (success, message) = handle();
            if let Err(e) = self.server.send_response(id, TriggerResponse { success, message }) {
                tracing::error!("{}: the answer could not be sent: {e}", self.name);
            }
            answered += 1;
        }
    }
}

impl RosNode {
    /// A `std_srvs/srv/Trigger` server at `name` (resolved and remapped like a topic:
    /// `~/reset` is `<namespace>/<node>/reset`), with rmw's default service QoS (reliable,
    /// volatile, keep last 10).
    pub fn trigger_server(&mut self, name: &str) -> Result<TriggerServer> {
        let fqn = self.resolve(name)?;
        let ros_name = to_ros2_name(&fqn)?;
        let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 10 });
        let server = self
            .inner_mut()
            .create_server(
                ServiceMapping::Enhanced,
                &ros_name,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                qos.clone(),
                qos,
            )
            .map_err(|source| Error::Create {
                what: format!("service {fqn}"),
                source,
            })?;
        Ok(TriggerServer { server, name: fqn })
    }
}
