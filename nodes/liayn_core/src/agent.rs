//! The TD3 learner state and its update step (Algorithm 1's "agent step"):
//!
//! ```text
//! critic step                       (every call)
//! actor step, then Polyak targets   (every `update_delay`-th call)
//!   theta' <- (1 - tau) theta' + tau theta,   omega' <- (1 - tau) omega' + tau omega
//! ```
//!
//! As in TD3, the targets move with the delayed actor step.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::actor::{actor_update, ActorConfig, ActorMetrics, RewardOfActions};
use crate::critic::{critic_loss, td_target, CriticConfig, CriticMetrics, NStepBatch};
use crate::error::config_err;
use crate::nets::{Actor, TwinCritic};
use crate::optim::{clip_scale, global_norm, polyak_update, Adam, AdamConfig};
use crate::Result;

/// The agent's options; `Default` is the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    pub actor: ActorConfig,
    pub critic: CriticConfig,
    /// Polyak scale `tau` of both targets, 0.005.
    pub tau: f64,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            actor: ActorConfig::default(),
            critic: CriticConfig::default(),
            tau: 0.005,
        }
    }
}

impl AgentConfig {
    pub fn validate(&self) -> Result<()> {
        self.actor.validate()?;
        self.critic.validate()?;
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return Err(config_err("agent.tau", "in (0, 1]"));
        }
        Ok(())
    }
}

/// What one update reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AgentMetrics {
    pub critic: CriticMetrics,
    /// Present on the calls that took an actor step.
    pub actor: Option<ActorMetrics>,
}

/// Actor, twin critics, their targets and optimisers.
pub struct Td3Agent {
    pub cfg: AgentConfig,
    pub actor: Actor,
    pub actor_target: Actor,
    pub critic: TwinCritic,
    pub critic_target: TwinCritic,
    actor_opt: Adam,
    critic_opt: Adam,
    critic_steps: u64,
}

impl Td3Agent {
    /// Targets start as copies of the online networks.
    pub fn new(actor: Actor, critic: TwinCritic, cfg: AgentConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Td3Agent {
            actor_target: actor.deep_copy()?,
            critic_target: critic.deep_copy()?,
            actor_opt: Adam::new(actor.params(), AdamConfig::with_lr(cfg.actor.lr))?,
            critic_opt: Adam::new(critic.params(), AdamConfig::with_lr(cfg.critic.lr))?,
            actor,
            critic,
            cfg,
            critic_steps: 0,
        })
    }

    /// Critic steps taken so far.
    pub fn critic_steps(&self) -> u64 {
        self.critic_steps
    }

    /// One agent step on `batch`. `reward` is used by the composite actor gradient only.
    pub fn update<R: Rng + ?Sized>(
        &mut self,
        batch: &NStepBatch,
        reward: Option<RewardOfActions<'_>>,
        rng: &mut R,
    ) -> Result<AgentMetrics> {
        let y = td_target(
            batch,
            &self.actor_target,
            &self.critic_target,
            &self.cfg.critic,
            rng,
        )?;
        let (loss, mut critic) = critic_loss(&self.critic, batch, &y, &self.cfg.critic)?;
        let grads = loss.backward()?;
        let g = self.critic_opt.gradients(&grads);
        critic.grad_norm = global_norm(&g)?;
        let scale = self
            .cfg
            .critic
            .clip_norm
            .map_or(1.0, |c| clip_scale(critic.grad_norm, c));
        self.critic_opt.step_with(&g, scale)?;
        drop((grads, g, loss));
        self.critic_steps += 1;
        let actor = if self
            .critic_steps
            .is_multiple_of(self.cfg.actor.update_delay)
        {
            let m = actor_update(
                &self.actor,
                &self.critic,
                &mut self.actor_opt,
                &batch.obs,
                reward,
                &self.cfg.actor,
            )?;
            polyak_update(
                self.actor_target.params(),
                self.actor.params(),
                self.cfg.tau,
            )?;
            polyak_update(
                self.critic_target.params(),
                self.critic.params(),
                self.cfg.tau,
            )?;
            Some(m)
        } else {
            None
        };
        Ok(AgentMetrics { critic, actor })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::ActionBounds;
    use crate::testutil::*;
    use candle_core::{DType, Device, Tensor};

    #[test]
    fn actor_and_targets_move_every_second_step_and_critic_fits_a_constant_return() {
        let mut r = rng(1);
        let actor = Actor::new(
            3,
            ActionBounds::symmetric(1, 1.0),
            vec![8],
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let critic = TwinCritic::new(3, 1, vec![16, 16], DType::F64, &Device::Cpu, &mut r).unwrap();
        let cfg = AgentConfig {
            critic: CriticConfig {
                lr: 3e-3,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut agent = Td3Agent::new(actor, critic, cfg).unwrap();
        let b = 32;
        // Terminal transitions with return 1: Q must go to 1 whatever the targets do.
        let batch = NStepBatch {
            obs: randn(&[b, 3], 1.0, &mut r),
            action: randn(&[b, 1], 0.5, &mut r).clamp(-1.0, 1.0).unwrap(),
            returns: Tensor::ones(b, DType::F64, &Device::Cpu).unwrap(),
            bootstrap_obs: randn(&[b, 3], 1.0, &mut r),
            discount: Tensor::zeros(b, DType::F64, &Device::Cpu).unwrap(),
        };
        let at0 = agent.actor_target.params().to_flat().unwrap();
        let m1 = agent.update(&batch, None, &mut r).unwrap();
        assert!(m1.actor.is_none());
        assert_eq!(agent.actor_target.params().to_flat().unwrap(), at0);
        let m2 = agent.update(&batch, None, &mut r).unwrap();
        assert!(m2.actor.is_some());
        assert_ne!(agent.actor_target.params().to_flat().unwrap(), at0);
        for _ in 0..300 {
            agent.update(&batch, None, &mut r).unwrap();
        }
        let q = to_vec(&agent.critic.forward(&batch.obs, &batch.action).unwrap());
        assert!(q.iter().all(|v| (v - 1.0).abs() < 0.1), "{:?}", &q[..4]);
        assert!(m1.critic.loss > 0.0 && m1.critic.grad_norm > 0.0);
    }
}
