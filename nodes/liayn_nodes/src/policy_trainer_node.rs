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

use std::time::{Duration, Instant};

use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_ros::launch::NodeSetup;
use liayn_ros::shutdown::Shutdown;
use liayn_train::config::{DemoSourceKind, Mode};
use liayn_train::{TrainConfig, Trainer};
use liayn_transport::weights::tensors_of;
use liayn_transport::{Counters, QosKind, Transport, WeightsDecoder, WeightsEncoder, WeightsReceiver};

use crate::explorer::{actor_tensors, ACTOR_SET};
use crate::feed::{LAST_WEIGHTS_WAIT, open_trainer, Budget, Feed, NodeCheckpoints, RemoteSet, TrainerNodeOptions};

/// The node's name before remapping.
pub const NODE_NAME: &str = "policy_trainer";

/// The set names (`Weights.name`, and the topics `/weights/<name>`).
pub const CRITIC_SET: &str = "critic";
pub const ACTOR_TARGET_SET: &str = "actor_target";

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolicyTrainerSummary {
    pub iterations: u64,
    pub actor_steps: u64,
    pub env_steps: u64,
    pub batches: u64,
    pub refused_batches: u64,
    pub version: u64,
}

impl PolicyTrainerSummary {
    pub fn line(&self) -> String {
        format!(
            "summary: iterations={} actor_steps={} env_steps={} batches={} refused_batches={} version={}",
            self.iterations, self.actor_steps, self.env_steps, self.batches, self.refused_batches, self.version
        )
    }
}

/// Runs the node on DDS until a signal asks it to stop or `total_env_steps` is reached.
pub fn run(setup: NodeSetup, cfg: TrainConfig, opts: &TrainerNodeOptions) -> anyhow::Result<PolicyTrainerSummary> {
    let shutdown = setup.shutdown.clone();
    crate::feed::on_dds(&setup, NODE_NAME, &cfg.clone(), |t| serve(t, cfg, opts, &shutdown))
}

/// The node's loop on any transport.
pub fn serve<T: Transport>(
    t: &mut T,
    cfg: TrainConfig,
    opts: &TrainerNodeOptions,
    shutdown: &Shutdown,
) -> anyhow::Result<PolicyTrainerSummary> {
    anyhow::ensure!(cfg.mode == Mode::Imitation, "the policy trainer runs imitation (mode: imitation)");
    anyhow::ensure!(
        !cfg.composite_gradient,
        "actor.composite_gradient needs D in the policy trainer, which it does not hold yet"
    );
    anyhow::ensure!(
        cfg.demo_source != DemoSourceKind::Topic,
        "the policy trainer builds its trainer from a demonstration file (demos.source: bag or expert), not a topic"
    );
    let total = cfg.total_env_steps;
    let Some((mut trainer, resumed)) = open_trainer(t, cfg, &opts.run_dir, opts.resume, shutdown)? else {
        return Ok(PolicyTrainerSummary::default());
    };
    // The run's own settings (a resumed run keeps its checkpoint's; only the budget is
    // this launch's), read before the checkpoints take rollout_len over.
    let rollout = trainer.cfg().rollout_len as u64;
    let checkpoints = NodeCheckpoints::hold(&mut trainer, opts.run_dir.clone());
    let (start, elapsed_before) = (Instant::now(), trainer.elapsed_before_s());
    let mut batches = t.stream_subscription::<TransitionBatch>("/transitions", trainer.worker_count())?;
    let mut critic = RemoteSet::new(WeightsReceiver::new(
        t.subscription::<Weights>("/weights/critic", QosKind::Latest)?,
        WeightsDecoder::for_params(CRITIC_SET, trainer.agent().critic.params()),
    ));
    let actor_out = t.publisher::<Weights>("/weights/actor", QosKind::Latest)?;
    let target_out = t.publisher::<Weights>("/weights/actor_target", QosKind::Latest)?;
    let first = resumed.map_or(0, |s| s.next_version_after());
    let (mut actor_enc, mut target_enc) = (
        WeightsEncoder::resuming(ACTOR_SET, first),
        WeightsEncoder::resuming(ACTOR_TARGET_SET, first),
    );
    // The actor target after every iteration (the critic trainer's next one waits for it);
    // the actor for the policy nodes every `weights.every` iterations, as the learner sends
    // its own, and at the start and the end.
    let weights_every = trainer.cfg().weights_every.max(1);
    // Returns the versions of the actor and of the target: the target's, one per iteration,
    // is the one checkpoints keep (both encoders resume after it, so neither goes back).
    let mut publish = |trainer: &Trainer, with_actor: bool| -> anyhow::Result<(u64, u64)> {
        let counters = Counters {
            learner_step: trainer.iterations(),
            env_steps: trainer.env_steps(),
        };
        let target = target_enc.encode(tensors_of(trainer.agent().actor_target.params(), ACTOR_TARGET_SET)?, counters, Default::default())?;
        if let Err(e) = target_out.publish(target) {
            tracing::debug!("{}: {e}", target_out.topic());
        }
        if with_actor {
            let rms = &trainer.norm().rms;
            let actor = actor_enc.encode(actor_tensors(&trainer.agent().actor, rms.mean(), &rms.var())?, counters, Default::default())?;
            if let Err(e) = actor_out.publish(actor) {
                tracing::debug!("{}: {e}", actor_out.topic());
            }
        }
        Ok((actor_enc.last_version(), target_enc.last_version()))
    };
    let mut summary = PolicyTrainerSummary::default();
    let mut saved_version;
    (summary.version, saved_version) = publish(&trainer, true)?;
    tracing::info!(
        "taking {} from {} workers and {}, publishing {} and {}",
        batches.topic(),
        trainer.worker_count(),
        critic.weights.subscription().topic(),
        actor_out.topic(),
        target_out.topic()
    );
    let mut feed = Feed::new(&trainer, rollout);
    // The critic iteration that our iteration k + 1 needs (`weights.lag` late).
    let lag = trainer.cfg().weights_lag;
    let critic_for_next = move |k: u64| (k + 1).saturating_sub(lag);
    let mut last_log = Instant::now();
    let mut budget = Budget::new(total);
    while budget.go_on(&trainer, &feed, shutdown) {
        // With the env steps of the next iteration in hand, only the critic can hold it
        // up: wait on its topic, so that its arrival starts the iteration.
        if feed.owes(Instant::now()) && !critic.ready_for(critic_for_next(trainer.iterations())) {
            critic.wait(&mut trainer, Duration::from_millis(20), |t, w| w.load_into(t.agent().critic.params()))?;
        } else {
            match batches.recv_timeout(Duration::from_millis(20)) {
                Ok(Some(batch)) if budget.taking(&trainer) => feed.ingest(&mut trainer, &batch, batches.topic())?,
                Ok(Some(_)) => {}
                Ok(None) => {}
                Err(e) => tracing::error!("{}: {e}", batches.topic()),
            }
            feed.report_wait(Instant::now(), batches.topic(), Some(batches.publisher_count()));
            critic.take(&mut trainer, |t, w| w.load_into(t.agent().critic.params()))?;
        }
        // Iteration k takes the critic of the critic trainer's iteration k.
        while !shutdown.requested() && critic.ready_for(critic_for_next(trainer.iterations())) && feed.take_iteration(Instant::now()) {
            summary.actor_steps += trainer.actor_iteration()? as u64;
            (summary.version, saved_version) = publish(&trainer, trainer.iterations().is_multiple_of(weights_every))?;
            if checkpoints.due(&mut trainer) {
                checkpoints.save(&mut trainer, saved_version, elapsed_before + start.elapsed().as_secs_f64(), 0)?;
            }
        }
        if last_log.elapsed() >= Duration::from_secs(10) {
            tracing::info!(
                "it {:>7} | env steps {:>8} | actor steps {} | actor v{}",
                trainer.iterations(),
                trainer.env_steps(),
                summary.actor_steps,
                summary.version
            );
            last_log = Instant::now();
        }
    }
    if !trainer.iterations().is_multiple_of(weights_every) {
        (summary.version, saved_version) = publish(&trainer, true)?;
    }
    checkpoints.save(&mut trainer, saved_version, elapsed_before + start.elapsed().as_secs_f64(), 0)?;
    // The critic trainer's last iteration waits for our last actor target.
    target_out.flush(LAST_WEIGHTS_WAIT);
    actor_out.flush(LAST_WEIGHTS_WAIT);
    summary.iterations = trainer.iterations();
    summary.env_steps = trainer.env_steps();
    (summary.batches, summary.refused_batches) = (feed.batches, feed.refused);
    tracing::info!("{NODE_NAME}: {}", summary.line());
    Ok(summary)
}
