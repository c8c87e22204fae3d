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

/// A `std_srvs/srv/Trigger` client (a worker asking its robot for a reset), polled: a call
/// goes out at once and its answer is taken when it has come.
pub struct TriggerClient {
    client: ros2_client::service::Client<TriggerRequest, TriggerResponse>,
    name: String,
    pending: Option<RmwRequestId>,
}

impl TriggerClient {
    /// The service's final name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Sends a call (forgetting the answer of any earlier one still due).
    pub fn call(&mut self) -> Result<()> {
        let id = self
            .client
            .send_request(TriggerRequest::default())
            .map_err(|e| Error::Publish {
                topic: self.name.clone(),
                reason: format!("the call could not be sent: {e:?}"),
            })?;
        self.pending = Some(id);
        Ok(())
    }

    /// The answer to the last call, once it has come.
    pub fn answer(&mut self) -> Option<TriggerResponse> {
        let pending = self.pending?;
        loop {
            match self.client.receive_response() {
                Ok(Some((id, response))) if id == pending => {
                    self.pending = None;
                    return Some(response);
                }
                // An answer to an earlier call, given up on.
                Ok(Some(_)) => {}
                Ok(None) => return None,
                Err(e) => {
                    tracing::error!("{}: unreadable answer: {e}", self.name);
                    return None;
                }
            }
        }
    }
}

/// A service's final name, its ROS 2 name, and rmw's default service QoS (reliable,
/// volatile, keep last 10), for a server or a client of it.
struct ServiceEnds {
    fqn: String,
    ros_name: ros2_client::Name,
    qos: QosProfile,
}

impl ServiceEnds {
    fn of(node: &RosNode, name: &str) -> Result<ServiceEnds> {
        let fqn = node.resolve(name)?;
        let ros_name = to_ros2_name(&fqn)?;
        let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 10 });
        Ok(ServiceEnds { fqn, ros_name, qos })
    }
}

fn trigger_type() -> ServiceTypeName {
    ServiceTypeName::new("std_srvs", "Trigger")
}

impl RosNode {
    /// A `std_srvs/srv/Trigger` client of the service `name` (resolved and remapped like
    /// a topic), with rmw's default service QoS.
    pub fn trigger_client(&mut self, name: &str) -> Result<TriggerClient> {
        let ends = ServiceEnds::of(self, name)?;
        let client = self
            .inner_mut()
            .create_client(ServiceMapping::Enhanced, &ends.ros_name, &trigger_type(), ends.qos.clone(), ends.qos)
            .map_err(|source| Error::Create {
                what: format!("service client {}", ends.fqn),
                source,
            })?;
        Ok(TriggerClient {
            client,
            name: ends.fqn,
            pending: None,
        })
    }

    /// A `std_srvs/srv/Trigger` server at `name` (resolved and remapped like a topic:
    /// `~/reset` is `<namespace>/<node>/reset`), with rmw's default service QoS (reliable,
    /// volatile, keep last 10).
    pub fn trigger_server(&mut self, name: &str) -> Result<TriggerServer> {
        let ends = ServiceEnds::of(self, name)?;
        let server = self
            .inner_mut()
            .create_server(ServiceMapping::Enhanced, &ends.ros_name, &trigger_type(), ends.qos.clone(), ends.qos)
            .map_err(|source| Error::Create {
                what: format!("service {}", ends.fqn),
                source,
            })?;
        Ok(TriggerServer { server, name: ends.fqn })
    }
}
