//! The agent side of the simulator's lock-step mode, for any policy: subscribe to `step`,
//! answer each step that does not end its episode with `act(step)` on `action`.
//!
//! | topic | type | QoS | |
//! |---|---|---|---|
//! | `step` | `liayn_msgs/EnvStep` | [`qos::control`] | in |
//! | `action` | `liayn_msgs/Action` | [`qos::control`] | out, one per step that does not end its episode |
//!
//! An observation of the wrong length is reported once per episode and not answered (the
//! simulator keeps waiting, and says so); a policy that fails on a step is reported and
//! that step is not answered either. Neither stops the node.

use futures::{FutureExt, StreamExt};
use liayn_msgs::msg::{Action, EnvStep};
use liayn_msgs::std_msgs::Header;
use ros2_client::log::LogLevel;
use ros2_client::WriteError;

use crate::error::{Error, Result};
use crate::launch::NodeSetup;
use crate::qos;

/// What an agent node is told about the simulator it serves.
pub struct AgentSpec<'a> {
    /// The node's name before remapping, for the log.
    pub node_name: &'a str,
    /// The environment the policy was made for (for messages).
    pub env: &'a str,
    /// The observation length the policy takes.
    pub obs_dim: usize,
}

/// Runs until a signal (or [`crate::shutdown::Shutdown::request`]) asks it to stop;
/// returns the number of actions sent.
pub fn serve<F>(setup: NodeSetup, spec: AgentSpec<'_>, mut act: F) -> Result<u64>
where
    F: FnMut(&EnvStep) -> std::result::Result<Vec<f64>, String>,
{
    let AgentSpec {
        node_name,
        env,
        obs_dim,
    } = spec;
    let (context, mut node) = setup.create_node()?;
    let (steps, step_topic) = node.subscription::<EnvStep>("step", qos::control())?;
    let (actions, action_topic) = node.publisher::<Action>("action", qos::control())?;
    tracing::info!(
        "{node_name} on {}: answering {step_topic} on {action_topic} for {env}",
        node.fully_qualified_name(),
    );
    let spinning = node.start_spinner()?;
    let shutdown = setup.shutdown.clone();
    let mut sent = 0u64;
    let mut warned_episode = None;
    let result: Result<()> = spinning.run(async {
        let stream = steps.async_stream();
        let stop = shutdown.wait().fuse();
        futures::pin_mut!(stream, stop);
        loop {
            let received = futures::select! {
                r = stream.select_next_some() => r,
                () = stop => return Ok(()),
            };
            let msg = match received {
                Ok((msg, _)) => msg,
                Err(e) => {
                    node.log(LogLevel::Error, &format!("unreadable message on {step_topic}: {e}"));
                    continue;
                }
            };
            if msg.is_last() {
                continue;
            }
            if msg.observation.len() != obs_dim {
                if warned_episode != Some(msg.episode) {
                    warned_episode = Some(msg.episode);
                    node.log(
                        LogLevel::Error,
                        &format!(
                            "{step_topic}: observation of {} values, {env} has {obs_dim}: \
                             is the simulator on another env? Not answering episode {}",
                            msg.observation.len(),
                            msg.episode
                        ),
                    );
                }
                continue;
            }
            let data = match act(&msg) {
                Ok(data) => data,
                Err(e) => {
                    node.log(
                        LogLevel::Error,
                        &format!(
                            "{node_name}: no action for episode {} step {}: {e}",
                            msg.episode, msg.step
                        ),
                    );
                    continue;
                }
            };
            let action = Action {
                header: Header::stamped(msg.header.stamp),
                episode: msg.episode,
                step: msg.step,
                data,
            };
            match actions.async_publish(action).await {
                Ok(()) => sent += 1,
                // The simulator re-sends a step it got no answer to: dropping is safe.
                Err(WriteError::WouldBlock { .. }) => tracing::warn!(
                    "{action_topic}: the simulator has not acknowledged earlier actions; \
                     dropped the answer to episode {} step {}",
                    msg.episode,
                    msg.step
                ),
                Err(e) => {
                    return Err(Error::Publish {
                        topic: action_topic.clone(),
                        reason: e.to_string(),
                    })
                }
            }
        }
    });
    tracing::info!("{node_name}: {sent} actions sent");
    drop((steps, actions));
    spinning.finish(node);
    drop(context);
    result.map(|()| sent)
}
