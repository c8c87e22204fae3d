//! The TD3 learner state and its update step (Algorithm 1's "agent step"):
//!
//! ```text
//! critic step                       (every call)
//! actor step, then Polyak targets   (every `update_delay`-th call)
//!   theta' <- (1 - tau) theta' + tau theta,   omega' <- (1 - tau) omega' + tau omega
//! ```
//!
//! As in TD3, the targets move with the delayed actor step.

use candle_core::Tensor;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::actor::{actor_update, ActorConfig, ActorMetrics, DemoPairs, RewardOfActions};
use crate::critic::{critic_gradients, critic_loss, td_target, CriticConfig, CriticMetrics, NStepBatch};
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
    /// Both targets take their Polyak step after every critic step (Algorithm 1), not only
    /// with each delayed actor step (TD3's code, the default).
    pub targets_every_step: bool,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            actor: ActorConfig::default(),
            critic: CriticConfig::default(),
            tau: 0.005,
            targets_every_step: false,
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
///
/// The optimisers and the step counter are reachable ([`Td3Agent::actor_opt`],
/// [`Td3Agent::set_critic_steps`], ...) so that a checkpoint restores them and a resumed
/// run goes on bit for bit. The halves of [`Td3Agent::update`] are public too: in the node
/// suite the critic trainer takes the critic steps and the policy trainer the actor steps.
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
        let critic_opt = AdamConfig {
            weight_decay: cfg.critic.weight_decay,
            ..AdamConfig::with_lr(cfg.critic.lr)
        };
        Ok(Td3Agent {
            actor_target: actor.deep_copy()?,
            critic_target: critic.deep_copy()?,
            actor_opt: Adam::new(actor.params(), AdamConfig::with_lr(cfg.actor.lr))?,
            critic_opt: Adam::new(critic.params(), critic_opt)?,
            actor,
            critic,
            cfg,
            critic_steps: 0,
        })
    }

    /// Critic steps taken (or counted) so far; the actor steps on every `update_delay`-th.
    pub fn critic_steps(&self) -> u64 {
        self.critic_steps
    }

    /// Restores the counter (a checkpoint's).
    pub fn set_critic_steps(&mut self, steps: u64) {
        self.critic_steps = steps;
    }

    /// Counts a critic step taken elsewhere: a policy trainer holds a copy of the critic
    /// and follows the critic trainer's schedule to know when its actor is due.
    pub fn count_remote_critic_step(&mut self) {
        self.critic_steps += 1;
    }

    pub fn actor_opt(&self) -> &Adam {
        &self.actor_opt
    }
    pub fn actor_opt_mut(&mut self) -> &mut Adam {
        &mut self.actor_opt
    }
    pub fn critic_opt(&self) -> &Adam {
        &self.critic_opt
    }
    pub fn critic_opt_mut(&mut self) -> &mut Adam {
        &mut self.critic_opt
    }

    /// One agent step on `batch`: the critic step, then on every `update_delay`-th the
    /// actor step (on [`NStepBatch::actor_obs`]) and both Polyak updates. `reward` is used by the composite actor
    /// gradient only, `demos` by the behaviour-cloning term only.
    pub fn update<R: Rng + ?Sized>(
        &mut self,
        batch: &NStepBatch,
        reward: Option<RewardOfActions<'_>>,
        demos: Option<&DemoPairs>,
        rng: &mut R,
    ) -> Result<AgentMetrics> {
        let critic = self.critic_update(batch, rng)?;
        let actor = if self.actor_due() {
            // The actor loss leaves the absorbing rows out; with none left it takes no step
            // (DAC), the targets still move.
            match batch.actor_obs()? {
                Some(obs) => Some(self.actor_update(&obs, reward, demos)?),
                None => None,
            }
        } else {
            None
        };
        if self.targets_due() {
            self.polyak_actor_target()?;
            self.polyak_critic_target()?;
        }
        Ok(AgentMetrics { critic, actor })
    }

    /// The critic's half of an agent step: the TD3 target from the target networks, one
    /// Adam step on the twin critics (clipped by global norm if configured).
    pub fn critic_update<R: Rng + ?Sized>(
        &mut self,
        batch: &NStepBatch,
        rng: &mut R,
    ) -> Result<CriticMetrics> {
        let y = td_target(
            batch,
            &self.actor_target,
            &self.critic_target,
            &self.cfg.critic,
            rng,
        )?;
        let (g, mut critic) = match critic_gradients(&self.critic, batch, &y, &self.cfg.critic)? {
            Some(tape_free) => tape_free,
            None => {
                let (loss, metrics) = critic_loss(&self.critic, batch, &y, &self.cfg.critic)?;
                (self.critic_opt.gradients(&loss.backward()?), metrics)
            }
        };
        critic.grad_norm = global_norm(&g)?;
        let scale = self
            .cfg
            .critic
            .clip_norm
            .map_or(1.0, |c| clip_scale(critic.grad_norm, c));
        self.critic_opt.step_with(&g, scale)?;
        self.critic_steps += 1;
        Ok(critic)
    }

    /// Whether the critic step just taken is one the actor follows.
    pub fn actor_due(&self) -> bool {
        self.critic_steps
            .is_multiple_of(self.cfg.actor.update_delay)
    }

    /// Whether the next critic step will be one the actor follows (what [`Td3Agent::update`]
    /// asks of [`actor_due`](Td3Agent::actor_due) after it): inputs of the actor step alone
    /// can then be made before the call.
    pub fn actor_due_after_next_critic_step(&self) -> bool {
        (self.critic_steps + 1).is_multiple_of(self.cfg.actor.update_delay)
    }

    /// Whether the targets take their Polyak step after the critic step just counted: on
    /// the actor's schedule, or after every one with [`AgentConfig::targets_every_step`].
    pub fn targets_due(&self) -> bool {
        self.cfg.targets_every_step || self.actor_due()
    }

    /// The actor's half: one Adam step on `-Q_1(s, mu(s))` over the (normalised) states `obs`
    /// (and the behaviour-cloning term on `demos` when `actor.bc_weight` > 0).
    pub fn actor_update(
        &mut self,
        obs: &Tensor,
        reward: Option<RewardOfActions<'_>>,
        demos: Option<&DemoPairs>,
    ) -> Result<ActorMetrics> {
        actor_update(
            &self.actor,
            &self.critic,
            &mut self.actor_opt,
            obs,
            reward,
            demos,
            &self.cfg.actor,
        )
    }

    /// `theta' <- (1 - tau) theta' + tau theta` (after an actor step).
    pub fn polyak_actor_target(&mut self) -> Result<()> {
        polyak_update(
            self.actor_target.params(),
            self.actor.params(),
            self.cfg.tau,
        )
    }

    /// `omega' <- (1 - tau) omega' + tau omega` (after an actor step).
    pub fn polyak_critic_target(&mut self) -> Result<()> {
        polyak_update(
            self.critic_target.params(),
            self.critic.params(),
            self.cfg.tau,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::ActionBounds;
    use crate::testutil::*;
    use candle_core::{DType, Device, Tensor};

    /// `b` terminal transitions (3-d states, 1-d actions) of return 1.
    fn terminal_batch(b: usize, r: &mut rand_chacha::ChaCha8Rng) -> NStepBatch {
        NStepBatch {
            obs: randn(&[b, 3], 1.0, r),
            action: randn(&[b, 1], 0.5, r).clamp(-1.0, 1.0).unwrap(),
            returns: Tensor::ones(b, DType::F64, &Device::Cpu).unwrap(),
            bootstrap_obs: randn(&[b, 3], 1.0, r),
            discount: Tensor::zeros(b, DType::F64, &Device::Cpu).unwrap(),
            bootstrap_absorbing: None,
            actor_rows: None,
        }
    }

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
        // Terminal transitions with return 1: Q must go to 1 whatever the targets do.
        let batch = terminal_batch(32, &mut r);
        let at0 = agent.actor_target.params().to_flat().unwrap();
        let m1 = agent.update(&batch, None, None, &mut r).unwrap();
        assert!(m1.actor.is_none());
        assert_eq!(agent.actor_target.params().to_flat().unwrap(), at0);
        let m2 = agent.update(&batch, None, None, &mut r).unwrap();
        assert!(m2.actor.is_some());
        assert_ne!(agent.actor_target.params().to_flat().unwrap(), at0);
        for _ in 0..300 {
            agent.update(&batch, None, None, &mut r).unwrap();
        }
        let q = to_vec(&agent.critic.forward(&batch.obs, &batch.action).unwrap());
        assert!(q.iter().all(|v| (v - 1.0).abs() < 0.1), "{:?}", &q[..4]);
        assert!(m1.critic.loss > 0.0 && m1.critic.grad_norm > 0.0);
    }

    /// With `targets_every_step` (Algorithm 1) both targets move after the first critic
    /// step, before any actor step; by default (TD3) they wait for the delayed actor step.
    #[test]
    fn targets_move_on_the_chosen_schedule() {
        for every_step in [false, true] {
            let mut r = rng(3);
            let actor = Actor::new(3, ActionBounds::symmetric(1, 1.0), vec![8], DType::F64, &Device::Cpu, &mut r)
                .unwrap();
            let critic = TwinCritic::new(3, 1, vec![8], DType::F64, &Device::Cpu, &mut r).unwrap();
            let cfg = AgentConfig {
                targets_every_step: every_step,
                ..Default::default()
            };
            let mut agent = Td3Agent::new(actor, critic, cfg).unwrap();
            let batch = terminal_batch(8, &mut r);
            let (at0, ct0) = (
                agent.actor_target.params().to_flat().unwrap(),
                agent.critic_target.params().to_flat().unwrap(),
            );
            let m = agent.update(&batch, None, None, &mut r).unwrap();
            assert!(m.actor.is_none(), "the first critic step has no actor step");
            // The online actor has not changed yet, so only the critic target shows the step.
            let moved_critic = agent.critic_target.params().to_flat().unwrap() != ct0;
            assert_eq!(moved_critic, every_step, "every_step {every_step}");
            if !every_step {
                assert_eq!(agent.actor_target.params().to_flat().unwrap(), at0);
            }
        }
    }

    /// The paper's agent at Hopper's sizes and batch 256 (every kernel split taken) trains
    /// to the same bits at 1 and 2 kernel threads: the thread count is a speed setting only.
    #[test]
    fn one_and_two_kernel_threads_train_the_same_bits() {
        let run = |threads: usize| {
            crate::ops::with_num_threads(threads, || {
                let mut r = rng(8);
                let actor = Actor::new(
                    11,
                    ActionBounds::symmetric(3, 1.0),
                    vec![300, 200],
                    DType::F32,
                    &Device::Cpu,
                    &mut r,
                )
                .unwrap();
                let critic =
                    TwinCritic::new(11, 3, vec![400, 300], DType::F32, &Device::Cpu, &mut r)
                        .unwrap();
                let mut agent = Td3Agent::new(actor, critic, AgentConfig::default()).unwrap();
                let f = |t: Tensor| t.to_dtype(DType::F32).unwrap();
                let mut metrics = Vec::new();
                for _ in 0..4 {
                    let batch = NStepBatch {
                        obs: f(randn(&[256, 11], 1.0, &mut r)),
                        action: f(randn(&[256, 3], 0.5, &mut r).clamp(-1.0, 1.0).unwrap()),
                        returns: f(randn(&[256], 1.0, &mut r)),
                        bootstrap_obs: f(randn(&[256, 11], 1.0, &mut r)),
                        discount: Tensor::full(0.9f32, 256, &Device::Cpu).unwrap(),
                        bootstrap_absorbing: None,
                        actor_rows: None,
                    };
                    metrics.push(agent.update(&batch, None, None, &mut r).unwrap());
                }
                let flat = |p: &crate::nets::ParamSet| -> Vec<u64> {
                    p.to_flat().unwrap().iter().map(|v| v.to_bits()).collect()
                };
                (
                    metrics,
                    flat(agent.actor.params()),
                    flat(agent.critic.params()),
                    flat(agent.critic_target.params()),
                )
            })
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one.0, two.0, "metrics");
        assert!(one.1 == two.1, "actor weights differ");
        assert!(one.2 == two.2, "critic weights differ");
        assert!(one.3 == two.3, "target critic weights differ");
    }

    fn small_agent(seed: u64, cfg: AgentConfig) -> Td3Agent {
        let mut r = rng(seed);
        let actor = Actor::new(
            3,
            ActionBounds::symmetric(1, 1.0),
            vec![8],
            DType::F32,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let critic = TwinCritic::new(3, 1, vec![16, 16], DType::F32, &Device::Cpu, &mut r).unwrap();
        Td3Agent::new(actor, critic, cfg).unwrap()
    }

    fn f32_batch(seed: u64) -> NStepBatch {
        let mut r = rng(seed);
        let f = |t: Tensor| t.to_dtype(DType::F32).unwrap();
        let b = 16;
        NStepBatch {
            obs: f(randn(&[b, 3], 1.0, &mut r)),
            action: f(randn(&[b, 1], 0.5, &mut r).clamp(-1.0, 1.0).unwrap()),
            returns: f(randn(&[b], 1.0, &mut r)),
            bootstrap_obs: f(randn(&[b, 3], 1.0, &mut r)),
            discount: Tensor::full(0.9f32, b, &Device::Cpu).unwrap(),
            bootstrap_absorbing: None,
            actor_rows: None,
        }
    }

    /// What a checkpoint does: the weights, both optimisers and the counter copied into a
    /// fresh agent, which then takes the same steps as the original, bit for bit (with the
    /// critic's weight decay and the delayed actor in play).
    #[test]
    fn an_agent_restored_from_its_state_goes_on_bit_for_bit() {
        let mut cfg = AgentConfig::default();
        cfg.critic.weight_decay = 1e-2;
        let mut a = small_agent(2, cfg.clone());
        let mut r = rng(3);
        for i in 0..3 {
            a.update(&f32_batch(10 + i), None, None, &mut r).unwrap();
        }
        let mut b = small_agent(4, cfg);
        for (to, from) in [
            (b.actor.params(), a.actor.params()),
            (b.actor_target.params(), a.actor_target.params()),
            (b.critic.params(), a.critic.params()),
            (b.critic_target.params(), a.critic_target.params()),
        ] {
            to.copy_from(from).unwrap();
        }
        b.actor_opt_mut()
            .set_state(a.actor_opt().state().unwrap())
            .unwrap();
        b.critic_opt_mut()
            .set_state(a.critic_opt().state().unwrap())
            .unwrap();
        b.set_critic_steps(a.critic_steps());
        let mut r2 = r.clone();
        for i in 0..3 {
            let batch = f32_batch(20 + i);
            let (ma, mb) = (
                a.update(&batch, None, None, &mut r).unwrap(),
                b.update(&batch, None, None, &mut r2).unwrap(),
            );
            assert_eq!(ma, mb, "metrics at step {i}");
            assert_eq!(
                ma.actor.is_some(),
                i % 2 == 0,
                "the actor steps on every second"
            );
        }
        for (x, y) in [
            (a.actor.params(), b.actor.params()),
            (a.critic.params(), b.critic.params()),
            (a.critic_target.params(), b.critic_target.params()),
        ] {
            assert_eq!(x.to_flat().unwrap(), y.to_flat().unwrap());
        }
        assert_eq!((b.critic_steps(), b.actor_opt().steps()), (6, 3));
        assert_eq!(b.critic_opt().config().weight_decay, 1e-2);
    }
}
