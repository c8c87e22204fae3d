//! The start-up every node binary shares: name, parameters, DDS settings, signals.

use ros2_client::{Context, NodeName};

use crate::context::DdsConfig;
use crate::error::{Error, Result};
use crate::names::resolve_node_name;
use crate::node::RosNode;
use crate::params::{ParamDecl, ParamValue, Params};
use crate::ros_args::RosArgs;
use crate::shutdown::Shutdown;

/// Everything a node needs to know before it creates anything on DDS.
pub struct NodeSetup {
    /// The node's name after `__node:=` / `__ns:=`.
    pub name: NodeName,
    /// The name the node has in the code (what `node:` prefixes of rules refer to).
    pub original_name: &'static str,
    pub ros: RosArgs,
    pub params: Params,
    pub dds: DdsConfig,
    pub shutdown: Shutdown,
}

impl NodeSetup {
    /// Resolves the node's name and its parameters `decls` from `ros` and from the
    /// program's own `flags` (parameter, flag spelling, value), reads the DDS settings
    /// from the environment and installs the signal handlers.
    pub fn new(
        original_name: &'static str,
        decls: Vec<ParamDecl>,
        ros: RosArgs,
        flags: &[(&'static str, &str, ParamValue)],
    ) -> Result<NodeSetup> {
        let name = resolve_node_name(original_name, "/", &ros.remaps)?;
        let params = Params::resolve(
            &name.fully_qualified_name(),
            original_name,
            decls,
            &ros,
            flags,
        )?;
        let dds = DdsConfig::from_env()?;
        let shutdown = Shutdown::install().map_err(Error::Signals)?;
        Ok(NodeSetup {
            name,
            original_name,
            ros,
            params,
            dds,
            shutdown,
        })
    }

    /// Creates the DDS participant and the node on it.
    pub fn create_node(&self) -> Result<(Context, RosNode)> {
        let context = self.dds.create_context().map_err(|source| Error::Create {
            what: format!("the DDS participant on domain {}", self.dds.domain_id),
            source,
        })?;
        let node = RosNode::new(
            &context,
            self.name.clone(),
            self.original_name,
            &self.ros,
            &self.params,
        )?;
        Ok((context, node))
    }
}
