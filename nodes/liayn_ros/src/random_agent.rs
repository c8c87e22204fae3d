//! A node that answers every `step` with a uniform random action on `action`: the
//! smallest agent for the simulator's lock-step mode, used by the tests and the
//! closed-loop benchmark.
//!
//! | topic | type | QoS | |
//! |---|---|---|---|
//! | `step` | `liayn_msgs/EnvStep` | [`qos::control`] | in |
//! | `action` | `liayn_msgs/Action` | [`qos::control`] | out, one per step that does not end its episode |
//!
//! The action bounds come from the environment named by `env`, which must be the
//! simulator's; an observation of another length is reported once per episode.

use futures::{FutureExt, StreamExt};
use liayn_msgs::msg::{Action, EnvStep};
use liayn_msgs::std_msgs::Header;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use ros2_client::log::LogLevel;
use ros2_client::WriteError;

use crate::error::{Error, Result};
use crate::launch::NodeSetup;
use crate::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use crate::qos;

/// The node's name before remapping.
pub const NODE_NAME: &str = "random_agent";

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend([
        ParamDecl::new(
            "env",
            ParamValue::String("Hopper".into()),
            "the simulator's environment, for the action bounds",
        ),
        ParamDecl::new(
            "seed",
            ParamValue::Integer(0),
            "seed of the action generator",
        ),
    ]);
    d
}

#[derive(Debug, Clone, PartialEq)]
pub struct AgentConfig {
    pub env: String,
    pub seed: u64,
}

impl AgentConfig {
    pub fn from_params(p: &Params) -> Result<AgentConfig, ParamError> {
        let env = liayn_env::spec(p.get_str("env"))
            .map_err(|e| p.invalid("env", e.to_string()))?
            .name
            .to_owned();
        Ok(AgentConfig {
            env,
            seed: p.get_u64("seed")?,
        })
    }
}

/// Runs until a signal asks it to stop; returns the number of actions sent.
pub fn run(setup: NodeSetup) -> Result<u64> {
    let config = AgentConfig::from_params(&setup.params)?;
    let env = liayn_env::Env::new(&config.env, config.seed)?;
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let obs_dim = env.spec().obs_dim;
    drop(env);
    let mut rng = StdRng::seed_from_u64(config.seed);

    let (context, mut node) = setup.create_node()?;
    let (steps, step_topic) = node.subscription::<EnvStep>("step", qos::control())?;
    let (actions, action_topic) = node.publisher::<Action>("action", qos::control())?;
    tracing::info!(
        "{NODE_NAME} on {}: answering {step_topic} on {action_topic} for {}",
        node.fully_qualified_name(),
        config.env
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
            if msg.observation.len() != obs_dim && warned_episode != Some(msg.episode) {
                warned_episode = Some(msg.episode);
                node.log(
                    LogLevel::Warn,
                    &format!(
                        "{step_topic}: observation of {} values, {} has {obs_dim}: is the simulator on another env?",
                        msg.observation.len(),
                        config.env
                    ),
                );
            }
            if msg.is_last() {
                continue;
            }
            let data = low
                .iter()
                .zip(&high)
                .map(|(lo, hi)| rng.random_range(*lo..=*hi))
                .collect();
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
    tracing::info!("{NODE_NAME}: {sent} actions sent");
    drop((steps, actions));
    spinning.finish(node);
    drop(context);
    result.map(|()| sent)
}
