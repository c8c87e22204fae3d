//! The policy trainer node: trains the actor against the newest critic and publishes the
//! actor (for the policy nodes) and the actor target (for the critic trainer's TD target).
//! The learner node is then the critic trainer (`liayn learner --remote-actor`): it trains
//! the twin critics on its replays with the rewards of D, publishes the critic, and
//! evaluates the actor it receives.
//!
//! | topic | type | QoS kind | |
//! |---|---|---|---|
//! | `/transitions` | `liayn_msgs/TransitionBatch` | Stream | in, from every policy node (its own copy of each replay) |
//! | `/weights/critic` | `liayn_msgs/Weights` | Latest | in, from the critic trainer after each of its iterations |
//! | `/weights/actor` | `liayn_msgs/Weights` | Latest | out: the actor and the observation normaliser |
//! | `/weights/actor_target` | `liayn_msgs/Weights` | Latest | out: the actor target |
//!
//! Order, as in one process: the critic trainer's iteration `k` takes its critic steps with
//! the actor target of this node's iteration `k - 1`; this node's iteration `k` takes the
//! actor step (every `update_delay`-th critic step) with the critic of the critic
//! trainer's iteration `k`, then the actor target's Polyak step. The actor's batch is drawn
//! from this node's own replays (the single process reuses the critic's batch), normalised
//! with this node's own running statistics of the same transitions.
//!
//! Policy nodes wait for every trainer on `/transitions` (`-p trainers:=2`, 3 with a
//! discriminator trainer). Checkpoints as the other trainer nodes.

use liayn_msgs::msg::Weights;
use liayn_train::config::{DemoSourceKind, Mode};
use liayn_train::{TrainConfig, Trainer};
use crate::network_weights::tensors_of;
use liayn_transport::{Counters, QosKind, Transport, WeightsEncoder, WeightsReceiver};

use crate::explorer::{actor_tensors, ACTOR_SET};
use crate::feed::{NodeState, RemoteSet, TrainerNodeOptions, LAST_WEIGHTS_WAIT};
use crate::trainer_node::{Role, TrainerNodeSummary, POLL};

/// The node's name before remapping.
pub const NODE_NAME: &str = "policy_trainer";

/// The set names (`Weights.name`, and the topics `/weights/<name>`).
pub const CRITIC_SET: &str = "critic";
pub const ACTOR_TARGET_SET: &str = "actor_target";

/// The policy trainer's part of the trainer-node loop ([`crate::trainer_node`]): the
/// critic trainer's critic in, an iteration is the actor steps, and the actor target goes
/// out after each (the critic trainer's next iteration waits for it), the actor for the
/// policy nodes every `weights.every` iterations, as the learner sends its own, and at the
/// start and the end.
pub struct PolicyTrainerRole {
    critic: RemoteSet,
    actor_out: liayn_transport::Publisher<Weights>,
    target_out: liayn_transport::Publisher<Weights>,
    actor_enc: WeightsEncoder,
    target_enc: WeightsEncoder,
    weights_every: u64,
    /// The critic trainer's iterations this node's run ahead by (`weights.lag`).
    lag: u64,
    actor_steps: u64,
}

impl PolicyTrainerRole {
    /// The critic iteration that our iteration `k + 1` needs (`weights.lag` late).
    fn critic_for_next(&self, k: u64) -> u64 {
        (k + 1).saturating_sub(self.lag)
    }

    /// The actor target, and the actor if `with_actor`.
    fn publish(&mut self, trainer: &Trainer, with_actor: bool) -> anyhow::Result<()> {
        let counters = Counters {
            learner_step: trainer.iterations(),
            env_steps: trainer.env_steps(),
        };
        let target = self.target_enc.encode(tensors_of(trainer.agent().actor_target.params(), ACTOR_TARGET_SET)?, counters, Default::default())?;
        if let Err(e) = self.target_out.publish(target) {
            tracing::debug!("{}: {e}", self.target_out.topic());
        }
        if with_actor {
            let rms = &trainer.norm().rms;
            let actor = self.actor_enc.encode(actor_tensors(&trainer.agent().actor, rms.mean(), &rms.var())?, counters, Default::default())?;
            if let Err(e) = self.actor_out.publish(actor) {
                tracing::debug!("{}: {e}", self.actor_out.topic());
            }
        }
        Ok(())
    }
}

impl Role for PolicyTrainerRole {
    const NAME: &'static str = NODE_NAME;
    type Options = TrainerNodeOptions;
    type Summary = TrainerNodeSummary;

    fn check(cfg: &TrainConfig) -> anyhow::Result<()> {
        anyhow::ensure!(cfg.mode == Mode::Imitation, "the policy trainer runs imitation (mode: imitation)");
        anyhow::ensure!(
            !cfg.composite_gradient,
            "actor.composite_gradient needs D in the policy trainer, which it does not hold yet"
        );
        anyhow::ensure!(
            cfg.demo_source != DemoSourceKind::Topic,
            "the policy trainer builds its trainer from a demonstration file (demos.source: bag or expert), not a topic"
        );
        Ok(())
    }

    fn open<T: Transport>(
        t: &mut T,
        trainer: &mut Trainer,
        resumed: Option<NodeState>,
        _opts: &TrainerNodeOptions,
    ) -> anyhow::Result<Self> {
        let critic = RemoteSet::new(WeightsReceiver::new(
            t.subscription::<Weights>("/weights/critic", QosKind::Latest)?,
            crate::network_weights::decoder_for(CRITIC_SET, trainer.agent().critic.params()),
        ));
        let actor_out = t.publisher::<Weights>("/weights/actor", QosKind::Latest)?;
        let target_out = t.publisher::<Weights>("/weights/actor_target", QosKind::Latest)?;
        // Both encoders resume after the target's version, the one checkpoints keep (one per
        // iteration), so neither goes back.
        let first = resumed.map_or(0, |s| s.next_version_after());
        let mut role = PolicyTrainerRole {
            critic,
            actor_out,
            target_out,
            actor_enc: WeightsEncoder::resuming(ACTOR_SET, first),
            target_enc: WeightsEncoder::resuming(ACTOR_TARGET_SET, first),
            weights_every: trainer.cfg().weights_every.max(1),
            lag: trainer.cfg().weights_lag,
            actor_steps: 0,
        };
        role.publish(trainer, true)?;
        Ok(role)
    }

    fn topics(&self) -> String {
        format!(
            " and {}, publishing {} and {}",
            self.critic.weights.subscription().topic(),
            self.actor_out.topic(),
            self.target_out.topic()
        )
    }

    fn wait_for_input(&mut self, trainer: &mut Trainer, owed: bool) -> anyhow::Result<bool> {
        // With the env steps of the next iteration in hand, only the critic can hold it
        // up: wait on its topic, so that its arrival starts the iteration.
        let next = self.critic_for_next(trainer.iterations());
        if !owed || self.critic.ready_for(next) {
            return Ok(false);
        }
        self.critic.wait(trainer, POLL, |t, w| crate::network_weights::load_into(w, t.agent().critic.params()))?;
        Ok(true)
    }

    fn take_input(&mut self, trainer: &mut Trainer) -> anyhow::Result<()> {
        self.critic.take(trainer, |t, w| crate::network_weights::load_into(w, t.agent().critic.params()))
    }

    fn ready(&mut self, trainer: &Trainer) -> bool {
        // Iteration k takes the critic of the critic trainer's iteration k.
        let next = self.critic_for_next(trainer.iterations());
        self.critic.ready_for(next)
    }

    fn iterate(&mut self, trainer: &mut Trainer) -> anyhow::Result<()> {
        self.actor_steps += trainer.actor_iteration()? as u64;
        self.publish(trainer, trainer.iterations().is_multiple_of(self.weights_every))
    }

    fn saved_version(&self) -> u64 {
        self.target_enc.last_version()
    }

    fn version(&self) -> u64 {
        self.actor_enc.last_version()
    }

    fn status(&self) -> Option<String> {
        Some(format!("actor steps {} | actor v{}", self.actor_steps, self.actor_enc.last_version()))
    }

    fn finish(&mut self, trainer: &Trainer) -> anyhow::Result<()> {
        if !trainer.iterations().is_multiple_of(self.weights_every) {
            self.publish(trainer, true)?;
        }
        Ok(())
    }

    fn close(self, _trainer: &Trainer, _run_dir: &std::path::Path, shared: TrainerNodeSummary) -> anyhow::Result<TrainerNodeSummary> {
        // The critic trainer's last iteration waits for our last actor target.
        self.target_out.flush(LAST_WEIGHTS_WAIT);
        self.actor_out.flush(LAST_WEIGHTS_WAIT);
        Ok(TrainerNodeSummary {
            counters: vec![("actor_steps", self.actor_steps)],
            ..shared
        })
    }

    fn summary_line(summary: &TrainerNodeSummary) -> String {
        summary.line()
    }
}
