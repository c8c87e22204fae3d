//! The learner node: SAM's learners fed by remote rollout workers (policy nodes).
//!
//! | topic | type | QoS kind | |
//! |---|---|---|---|
//! | `/transitions` | `liayn_msgs/TransitionBatch` | Stream | in, from every policy node |
//! | `/weights/actor` | `liayn_msgs/Weights` | Latest | out, after every iteration ([`crate::explorer`]) |
//! | `/eval`, `/diagnostics`, `/diagnostics/lipschitz` | see [`crate::diagnostics`] | Events | out, every `eval.every` iterations (also into `<run dir>/diagnostics/`) |
//!
//! It holds the same learning state as the single-process trainer ([`liayn_train::Trainer`]:
//! per-worker replays, normaliser, discriminator, TD3 agent, demonstrations from the
//! configured source) and runs the same learning steps; only the rollouts happen elsewhere.
//! Schedule (Algorithm 1's ratio, paced on the env-step counters the batches carry, not on
//! time): one iteration (`train_steps` x (`d_steps` D steps + `agent_steps` agent steps))
//! for every `rollout_len` new env steps of *each* of the `workers` workers (a worker with
//! no steps to pay that has been silent for 5 s is left out until it sends again, so one
//! dead policy node does not stop training, while one waiting for us always counts; every
//! worker must have sent once before the first). Evaluation is
//! the trainer's own (the clean actor, 10 episodes, task reward, in this process).
//!
//! A batch from a rank outside `0..workers`, of the wrong dimensions, with non-finite
//! values, or out of sequence is refused with a logged error naming the worker and what is
//! wrong; the node goes on. The configuration is the trainer's (`liayn_train:` block of the
//! params file, e.g. `params/sam_wgangp_idp.yaml`), so one file describes an experiment
//! whether it runs in one process or as a graph.
//!
//! Weight staleness (how many actor versions behind the newest the actor that produced a
//! batch was; batches carry their `actor_version`) goes into the diagnostics as the largest
//! since the previous evaluation.
//!
//! This first cut keeps the critic, policy and discriminator learners in one node; the
//! split into three nodes exchanging critic and discriminator weights is the next step.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use liayn_core::absorbing::is_absorbing;
use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_ros::launch::NodeSetup;
use liayn_ros::shutdown::Shutdown;
use liayn_train::config::Mode;
use liayn_train::{TrainConfig, Trainer};
use liayn_transport::batch::rows_of;
use liayn_transport::{Counters, Dds, QosKind, Transport, WeightsEncoder};

use crate::diagnostics::{DiagnosticsOut, DEFAULT_WARN_BELOW};
use crate::explorer::{actor_tensors, ACTOR_SET};

/// The node's name before remapping.
pub const NODE_NAME: &str = "learner";

/// Where the learner writes.
#[derive(Clone, Debug)]
pub struct LearnerOptions {
    /// `eval.csv` and `learning_curve.png` go here.
    pub run_dir: PathBuf,
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnerSummary {
    pub iterations: u64,
    pub env_steps: u64,
    pub batches: u64,
    pub refused_batches: u64,
    pub evaluations: u64,
    pub last_return: Option<f64>,
    pub actor_version: u64,
    /// The most actor versions a batch's acting actor was behind the newest.
    pub max_staleness: u32,
}

impl LearnerSummary {
    pub fn line(&self) -> String {
        format!(
            "summary: iterations={} env_steps={} batches={} refused_batches={} evaluations={} actor_version={} max_staleness={} last_return={}",
            self.iterations,
            self.env_steps,
            self.batches,
            self.refused_batches,
            self.evaluations,
            self.actor_version,
            self.max_staleness,
            self.last_return.map_or("nan".to_owned(), |r| format!("{r:.3}"))
        )
    }
}

/// Runs the node on DDS until a signal asks it to stop or `total_env_steps` is reached.
pub fn run(setup: NodeSetup, cfg: TrainConfig, opts: &LearnerOptions) -> anyhow::Result<LearnerSummary> {
    let (context, node) = setup.create_node()?;
    let mut transport = Dds::new(node)?;
    tracing::info!(
        "{NODE_NAME} on {} (domain {}): {} workers on {}",
        transport.fully_qualified_name(),
        context.domain_id(),
        cfg.workers,
        cfg.env
    );
    let summary = serve(&mut transport, cfg, opts, &setup.shutdown);
    transport.finish();
    drop(context);
    summary
}

/// Per worker: what was received, and the env steps not yet paid for by an iteration.
#[derive(Clone, Default)]
struct WorkerLedger {
    /// The incarnation of the worker's batches so far; `None` before the first.
    incarnation: Option<u64>,
    next_sequence: Option<u64>,
    env_steps: u64,
    credit: u64,
    /// When its last batch came; `None` before the first.
    last_seen: Option<Instant>,
}

/// A worker silent this long is left out of the schedule (until it sends again), so that
/// a policy node that died does not stop the training.
const WORKER_TIMEOUT: Duration = Duration::from_secs(5);

/// What one batch told a worker's ledger.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Receipt {
    /// The worker started again (a new incarnation): its counters began again.
    restarted: bool,
    /// Batches skipped in its sequence just before this one.
    missing: u64,
    /// It had been silent past the timeout.
    back: bool,
    /// Env steps the batch adds (credit for the schedule).
    new_env_steps: u64,
}

impl WorkerLedger {
    /// Books one batch of the worker.
    fn receive(&mut self, incarnation: u64, sequence: u64, env_steps: u64, now: Instant) -> Receipt {
        // A policy node started again under the same rank has a new incarnation and counts
        // from 0 again; its first batches may have been lost to discovery, so neither
        // sequence 0 nor fewer env steps is a reliable sign.
        let restarted = self.incarnation.is_some_and(|known| known != incarnation);
        if restarted {
            self.next_sequence = None;
            self.env_steps = 0;
        }
        self.incarnation = Some(incarnation);
        let missing = self.next_sequence.map_or(0, |want| sequence.saturating_sub(want));
        self.next_sequence = Some(sequence + 1);
        let back = self.last_seen.is_some_and(|t| now.duration_since(t) >= WORKER_TIMEOUT);
        self.last_seen = Some(now);
        let new_env_steps = env_steps.saturating_sub(self.env_steps);
        self.env_steps = self.env_steps.max(env_steps);
        self.credit += new_env_steps;
        Receipt { restarted, missing, back, new_env_steps }
    }

    /// Counts in the schedule: has sent, and not gone silent.
    fn active(&self, now: Instant) -> bool {
        self.last_seen.is_some_and(|t| now.duration_since(t) < WORKER_TIMEOUT)
    }
}

/// The node's loop on any transport.
pub fn serve<T: Transport>(
    t: &mut T,
    cfg: TrainConfig,
    opts: &LearnerOptions,
    shutdown: &Shutdown,
) -> anyhow::Result<LearnerSummary> {
    anyhow::ensure!(
        cfg.mode == Mode::Imitation,
        "the learner node runs imitation (mode: imitation); task-reward runs need rewards in the transitions"
    );
    let rollout = cfg.rollout_len as u64;
    let total = cfg.total_env_steps;
    let eval_every = cfg.eval_every;
    let mut trainer = Trainer::from_config(cfg)?;
    // The rollouts are the policy nodes': the trainer's own workers only hold the replays,
    // and the parameter noise is adapted where the perturbed actors live.
    trainer.cfg.rollout_len = 0;
    trainer.cfg.param_noise = false;
    let workers = trainer.workers.len();
    let (obs_dim, act_dim) = (trainer.norm.width(), trainer.spec.act_dim);

    let mut batches = t.subscription::<TransitionBatch>("/transitions", QosKind::Stream)?;
    let actor_out = t.publisher::<Weights>("/weights/actor", QosKind::Latest)?;
    let mut diagnostics = DiagnosticsOut::new(t, NODE_NAME, DEFAULT_WARN_BELOW)?;
    let mut encoder = WeightsEncoder::new(ACTOR_SET);
    let publish_actor = |trainer: &Trainer, encoder: &mut WeightsEncoder, iteration: u64| -> anyhow::Result<u64> {
        let rms = &trainer.norm.rms;
        let tensors = actor_tensors(&trainer.agent.actor, rms.mean(), &rms.var())?;
        let counters = Counters {
            learner_step: iteration,
            env_steps: trainer.env_steps,
        };
        let msg = encoder.encode(tensors, counters, Default::default())?;
        if let Err(e) = actor_out.publish(msg) {
            // Latest value: the next version goes out after the next iteration anyway.
            tracing::debug!("{}: {e}", actor_out.topic());
        }
        Ok(encoder.last_version())
    };
    // The initial actor at once, so the workers act with mu_theta from the start.
    publish_actor(&trainer, &mut encoder, 0)?;
    tracing::info!(
        "taking {} from {workers} workers, publishing {}, /eval and /diagnostics",
        batches.topic(),
        actor_out.topic(),
    );

    std::fs::create_dir_all(&opts.run_dir)?;
    diagnostics.record_to(&opts.run_dir.join("diagnostics"))?;
    let csv_path = opts.run_dir.join("eval.csv");
    let mut csv = String::from(
        "iteration,env_steps,wall_clock_s,eval_return_mean,eval_return_std,eval_length_mean,c_validity,actor_version\n",
    );
    let mut curve = Vec::new();
    let start = Instant::now();
    let mut ledgers = vec![WorkerLedger::default(); workers];
    let mut left_out = vec![false; workers];
    let mut summary = LearnerSummary::default();
    // The largest weight staleness of the batches since the last evaluation.
    let mut staleness = 0u32;
    while !shutdown.requested() && (total == 0 || trainer.env_steps < total) {
        let received = batches.recv_timeout(Duration::from_millis(20)).unwrap_or_else(|e| {
            tracing::error!("{}: {e}", batches.topic());
            None
        });
        if let Some(batch) = received {
            // How many actor versions behind the newest the acting actor was.
            if batch.actor_version > 0 {
                let behind = encoder.last_version().saturating_sub(batch.actor_version);
                staleness = staleness.max(u32::try_from(behind).unwrap_or(u32::MAX));
            }
            ingest(&mut trainer, &mut ledgers, &mut summary, &batch, batches.topic(), (obs_dim, act_dim))?;
        }
        // Algorithm 1: an iteration per `rollout_len` env steps of every worker taking part.
        // A worker with steps to pay always takes part; one without takes part unless it
        // has been silent for WORKER_TIMEOUT (dead: training goes on without it). A worker
        // paced by us (waiting for a newer actor) is silent but has steps to pay.
        loop {
            let now = Instant::now();
            let taking_part: Vec<usize> = (0..workers)
                .filter(|&r| ledgers[r].credit >= rollout || ledgers[r].active(now))
                .collect();
            for r in 0..workers {
                let out = !taking_part.contains(&r);
                if out && !left_out[r] && ledgers[r].last_seen.is_some() {
                    tracing::warn!("worker {r}: nothing for {WORKER_TIMEOUT:?}; training goes on without it");
                }
                left_out[r] = out;
            }
            // Every worker must have started (each replay feeds every D and agent step).
            if ledgers.iter().any(|l| l.last_seen.is_none())
                || taking_part.is_empty()
                || taking_part.iter().any(|&r| ledgers[r].credit < rollout)
            {
                break;
            }
            if shutdown.requested() {
                break;
            }
            for &r in &taking_part {
                ledgers[r].credit -= rollout;
            }
            trainer.iteration()?;
            summary.iterations = trainer.iteration;
            summary.actor_version = publish_actor(&trainer, &mut encoder, trainer.iteration)?;
            if trainer.iteration.is_multiple_of(eval_every) {
                let e = trainer.evaluate()?;
                let wall = start.elapsed().as_secs_f64();
                summary.evaluations += 1;
                summary.last_return = Some(e.return_mean);
                tracing::info!(
                    "it {:>7} | env steps {:>8} | eval return {:>9.2} +- {:>7.2} (len {:>6.1}) | C {:.3} | actor v{} | {:.0} s",
                    trainer.iteration,
                    trainer.env_steps,
                    e.return_mean,
                    e.return_std,
                    e.length_mean,
                    e.c_validity,
                    summary.actor_version,
                    wall
                );
                csv += &format!(
                    "{},{},{wall:.3},{},{},{},{},{}\n",
                    trainer.iteration,
                    trainer.env_steps,
                    e.return_mean,
                    e.return_std,
                    e.length_mean,
                    e.c_validity,
                    summary.actor_version
                );
                std::fs::write(&csv_path, &csv)?;
                curve.push((trainer.env_steps as f64, e.return_mean, e.return_std));
                diagnostics.publish(&trainer, &e, summary.actor_version, staleness);
                summary.max_staleness = summary.max_staleness.max(staleness);
                staleness = 0;
            }
        }
    }
    summary.env_steps = trainer.env_steps;
    diagnostics.finish();
    if !curve.is_empty() {
        let title = format!("{}: SAM over DDS, {workers} policy nodes, seed {}", trainer.cfg.env, trainer.cfg.seed);
        liayn_train::metrics::plot_curve(&opts.run_dir.join("learning_curve.png"), &title, &curve)?;
    }
    tracing::info!("{NODE_NAME}: {}", summary.line());
    Ok(summary)
}

/// Stores one batch in its worker's replay (and the normaliser), or refuses it with a
/// logged error.
fn ingest(
    trainer: &mut Trainer,
    ledgers: &mut [WorkerLedger],
    summary: &mut LearnerSummary,
    batch: &TransitionBatch,
    topic: &str,
    (obs_dim, act_dim): (usize, usize),
) -> anyhow::Result<()> {
    summary.batches += 1;
    let rank = batch.worker as usize;
    let workers = ledgers.len();
    let refuse = |why: String, summary: &mut LearnerSummary| {
        summary.refused_batches += 1;
        tracing::error!(
            "{topic}: batch {} of worker {}: {why}; refused",
            batch.sequence,
            batch.worker
        );
    };
    if rank >= workers {
        refuse(format!("this run has workers 0..{workers}"), summary);
        return Ok(());
    }
    let rows = match rows_of(batch, obs_dim, act_dim) {
        Ok(rows) => rows,
        Err(e) => {
            refuse(e.to_string(), summary);
            return Ok(());
        }
    };
    let receipt = ledgers[rank].receive(batch.incarnation, batch.sequence, batch.env_steps, Instant::now());
    if receipt.restarted {
        tracing::info!("worker {rank} restarted: its counters begin again");
    }
    if receipt.missing > 0 {
        tracing::warn!(
            "{topic}: worker {rank} sent batch {} after {}: {} batch(es) missing",
            batch.sequence,
            batch.sequence - receipt.missing - 1,
            receipt.missing
        );
    }
    if receipt.back {
        tracing::info!("worker {rank} is back");
    }
    let steps = receipt.new_env_steps;
    let env_obs_dim = trainer.spec.obs_dim;
    let w = &mut trainer.workers[rank];
    let mut seen = Vec::new();
    for row in &rows {
        w.push(row, 0.0)?;
        if !is_absorbing(&row.obs) {
            seen.extend_from_slice(&row.obs[..env_obs_dim]);
        }
    }
    w.env_steps += steps;
    trainer.env_steps += steps;
    trainer.norm.update(&seen)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ledger_counts_steps_gaps_and_restarts() {
        let t0 = Instant::now();
        let mut l = WorkerLedger::default();
        let r = l.receive(7, 0, 40, t0);
        assert_eq!(r, Receipt { restarted: false, missing: 0, back: false, new_env_steps: 40 });
        // Batch 1 lost: a gap of one, credit for both batches' steps.
        let r = l.receive(7, 2, 120, t0);
        assert_eq!((r.missing, r.new_env_steps), (1, 80));
        assert_eq!(l.credit, 120);
        // Silent past the timeout, then back.
        let later = t0 + WORKER_TIMEOUT + Duration::from_millis(1);
        assert!(!l.active(later));
        assert!(l.receive(7, 3, 160, later).back);
        // A restart whose first batches were lost: sequence 4 and more env steps than the
        // old incarnation had, which only the incarnation tells from a late batch.
        let r = l.receive(8, 4, 200, later);
        assert_eq!(r, Receipt { restarted: true, missing: 0, back: false, new_env_steps: 200 });
        assert_eq!(l.credit, 160 + 200);
        // The same incarnation again is no restart.
        assert!(!l.receive(8, 5, 240, later).restarted);
    }
}
