//! A node that answers every `step` with a uniform random action on `action`: the
//! smallest agent for the simulator's lock-step mode ([`liayn_ros::agent`]), used by the tests
//! and the closed-loop benchmark.
//!
//! The action bounds come from the environment named by `env`, which must be the
//! simulator's.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use liayn_ros::agent::{serve, AgentSpec};
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};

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
    pub task: liayn_env::TaskHandle,
    pub seed: u64,
}

impl AgentConfig {
    pub fn from_params(p: &Params) -> std::result::Result<AgentConfig, ParamError> {
        let task = liayn_env::TaskHandle::open(p.get_str("env")).map_err(|e| p.invalid("env", e.to_string()))?;
        Ok(AgentConfig {
            task,
            seed: p.get_u64("seed")?,
        })
    }
}

/// Runs until a signal asks it to stop; returns the number of actions sent.
pub fn run(setup: NodeSetup) -> crate::sim_node::Result<u64> {
    let config = AgentConfig::from_params(&setup.params)?;
    let env = liayn_env::Env::with_task(&config.task, config.seed)?;
    let (low, high) = (env.action_low().to_vec(), env.action_high().to_vec());
    let obs_dim = env.spec().obs_dim;
    drop(env);
    let mut rng = StdRng::seed_from_u64(config.seed);
    let spec = AgentSpec {
        node_name: NODE_NAME,
        env: config.task.name(),
        obs_dim,
    };
    Ok(serve(setup, spec, |_| {
        Ok(low
            .iter()
            .zip(&high)
            .map(|(lo, hi)| rng.random_range(*lo..=*hi))
            .collect())
    })?)
}
