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
//! Checkpoints (`<run dir>/checkpoints/`, every `checkpoint.every_env_steps` and at the end,
//! Ctrl-C included) hold the trainer's whole state plus the last actor version; `--resume`
//! goes on from the latest. Policy nodes may keep running across a learner restart: the
//! resumed learner numbers its versions past any its predecessor can have published after
//! the checkpoint (they refuse a version not newer than one they hold), its weights carry a
//! new incarnation (so their pacing counts again from it), it credits a worker's first batch
//! with that batch's own env steps only, and a resumed worker that stays silent is left out
//! like a dead one.
//!
//! A policy node started again under its rank carries a new `incarnation` in its batches:
//! the learner begins that worker's counters again.
//!
//! This first cut keeps the critic, policy and discriminator learners in one node; the
//! split into three nodes exchanging critic and discriminator weights is the next step.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use liayn_core::absorbing::is_absorbing;
use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_ros::launch::NodeSetup;
use liayn_ros::shutdown::Shutdown;
use liayn_msgs::msg::EnvStep;
use liayn_train::config::{DemoSourceKind, Mode};
use liayn_train::demos::{DemoTrajectory, EpisodeAssembler, InMemory};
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
    /// `eval.csv`, `learning_curve.png`, `checkpoints/` and `diagnostics/` go here.
    pub run_dir: PathBuf,
    /// Go on from the run directory's latest checkpoint (its params, with the given
    /// `total_env_steps`) instead of starting afresh.
    pub resume: bool,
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

/// What the learner keeps in its checkpoints besides the trainer's state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
struct LearnerState {
    /// The last actor version published before the checkpoint.
    actor_version: u64,
    /// The most iterations (hence actor versions) that can follow a checkpoint before the
    /// next one: a resumed learner numbers its versions past them, since the policy nodes
    /// refuse any version not newer than one they already have.
    version_margin: u64,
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
    /// `env_steps` is the worker's total so far, `batch_steps` how many of them the batch
    /// holds: the first batch of an incarnation is credited with its own steps only (a
    /// worker may have run long before this learner, e.g. a resumed one, heard it).
    fn receive(&mut self, incarnation: u64, sequence: u64, env_steps: u64, batch_steps: u64, now: Instant) -> Receipt {
        // A policy node started again under the same rank has a new incarnation and counts
        // from 0 again; its first batches may have been lost to discovery, so neither
        // sequence 0 nor fewer env steps is a reliable sign.
        let restarted = self.incarnation.is_some_and(|known| known != incarnation);
        if restarted || self.incarnation.is_none() {
            self.next_sequence = None;
            self.env_steps = env_steps.saturating_sub(batch_steps);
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
    let (mut trainer, resumed) = if opts.resume {
        let ckpt = liayn_train::checkpoint::resolve(&opts.run_dir)?;
        let state: LearnerState = serde_json::from_value(liayn_train::checkpoint::node_state(&ckpt)?)
            .map_err(|e| anyhow::anyhow!("{}: not a learner node's checkpoint: {e}", ckpt.display()))?;
        let trainer = liayn_train::checkpoint::load(&ckpt, |c| c.total_env_steps = total)?;
        tracing::info!(
            "resuming from {} at iteration {}, {} env steps, actor version {}",
            ckpt.display(),
            trainer.iteration,
            trainer.env_steps,
            state.actor_version
        );
        (trainer, Some(state))
    } else if cfg.mode == Mode::Imitation && cfg.demo_source == DemoSourceKind::Topic {
        let Some(mut demos) = hear_demonstrations(t, &cfg, shutdown)? else {
            return Ok(LearnerSummary::default());
        };
        (Trainer::from_config_with(cfg, Some(&mut demos))?, None)
    } else {
        (Trainer::from_config(cfg)?, None)
    };
    // The rollouts are the policy nodes': the trainer's own workers only hold the replays,
    // and the parameter noise is adapted where the perturbed actors live.
    let (own_rollout_len, own_param_noise) = (trainer.cfg.rollout_len, trainer.cfg.param_noise);
    trainer.cfg.rollout_len = 0;
    trainer.cfg.param_noise = false;
    let workers = trainer.workers.len();
    let (obs_dim, act_dim) = (trainer.norm.width(), trainer.spec.act_dim);
    // Iterations between two checkpoints: each pays `rollout` env steps of at least one
    // worker, and a burst may pay what every worker had in credit.
    // Without periodic checkpoints a crash may follow any number of versions.
    let version_margin = match trainer.cfg.checkpoint_every {
        0 => u64::from(u32::MAX),
        every => every.div_ceil(rollout) + 2 * workers as u64 + 1,
    };
    let save = |trainer: &mut Trainer, actor_version: u64, elapsed_s: f64, csv_rows: u64| -> anyhow::Result<()> {
        // The params as the run's file gave them (the checkpoint must load as a trainer).
        trainer.cfg.rollout_len = own_rollout_len;
        trainer.cfg.param_noise = own_param_noise;
        let state = LearnerState { actor_version, version_margin };
        let saved = liayn_train::checkpoint::save_with(trainer, &opts.run_dir, elapsed_s, csv_rows, serde_json::to_value(state)?);
        trainer.cfg.rollout_len = 0;
        trainer.cfg.param_noise = false;
        let dir = saved?;
        tracing::info!("checkpoint {} (iteration {}, actor version {actor_version})", dir.display(), trainer.iteration);
        Ok(())
    };

    let mut batches = t.subscription::<TransitionBatch>("/transitions", QosKind::Stream)?;
    let actor_out = t.publisher::<Weights>("/weights/actor", QosKind::Latest)?;
    let mut diagnostics = DiagnosticsOut::new(t, NODE_NAME, DEFAULT_WARN_BELOW)?;
    let mut encoder = match resumed {
        Some(state) => WeightsEncoder::resuming(ACTOR_SET, state.actor_version + state.version_margin),
        None => WeightsEncoder::new(ACTOR_SET),
    };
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
    // The initial (or resumed) actor at once, so the workers act with mu_theta from the start.
    publish_actor(&trainer, &mut encoder, trainer.iteration)?;
    tracing::info!(
        "taking {} from {workers} workers, publishing {}, /eval and /diagnostics",
        batches.topic(),
        actor_out.topic(),
    );

    std::fs::create_dir_all(&opts.run_dir)?;
    diagnostics.record_to(&opts.run_dir.join("diagnostics"))?;
    let csv_path = opts.run_dir.join("eval.csv");
    let (mut csv, mut curve) = eval_rows(&csv_path, resumed.map(|_| trainer.iteration))?;
    let mut csv_rows = csv.lines().count().saturating_sub(1) as u64;
    let elapsed_before = trainer.elapsed_before_s;
    let start = Instant::now();
    let mut ledgers = vec![WorkerLedger::default(); workers];
    // A resumed worker's replay already holds data, so it need not send before the first
    // iteration: it counts as heard now, and is left out if it stays silent (it may be gone).
    for (ledger, w) in ledgers.iter_mut().zip(&trainer.workers) {
        if !w.replay.is_empty() {
            ledger.last_seen = Some(Instant::now());
        }
    }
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
            // Every worker must have started (each replay feeds every D and agent step);
            // a resumed one has, through its restored replay.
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
                let wall = elapsed_before + start.elapsed().as_secs_f64();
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
                csv_rows += 1;
                curve.push((trainer.env_steps as f64, e.return_mean, e.return_std));
                diagnostics.publish(&trainer, &e, summary.actor_version, staleness);
                summary.max_staleness = summary.max_staleness.max(staleness);
                staleness = 0;
            }
            let every = trainer.cfg.checkpoint_every;
            if every > 0 && trainer.env_steps >= trainer.next_checkpoint {
                trainer.next_checkpoint += every * ((trainer.env_steps - trainer.next_checkpoint) / every + 1);
                save(&mut trainer, encoder.last_version(), elapsed_before + start.elapsed().as_secs_f64(), csv_rows)?;
            }
        }
    }
    summary.env_steps = trainer.env_steps;
    // The last state, on Ctrl-C as at the end of the budget: `--resume` goes on from here.
    save(&mut trainer, encoder.last_version(), elapsed_before + start.elapsed().as_secs_f64(), csv_rows)?;
    diagnostics.finish();
    if !curve.is_empty() {
        let title = format!("{}: SAM over DDS, {workers} policy nodes, seed {}", trainer.cfg.env, trainer.cfg.seed);
        liayn_train::metrics::plot_curve(&opts.run_dir.join("learning_curve.png"), &title, &curve)?;
    }
    tracing::info!("{NODE_NAME}: {}", summary.line());
    Ok(summary)
}

/// The first `demos.num` complete episodes heard on `demos.topic` (a bag player replaying
/// demonstrations), checked against the environment's sizes; `None` if asked to stop first.
/// An episode of the wrong sizes or with a lost message is dropped with a logged reason.
fn hear_demonstrations<T: Transport>(t: &mut T, cfg: &TrainConfig, shutdown: &Shutdown) -> anyhow::Result<Option<InMemory>> {
    let spec = liayn_env::spec(&cfg.env)?;
    let mut steps = t.subscription::<EnvStep>(&cfg.demo_topic, QosKind::Stream)?;
    let want = cfg.demo_count;
    tracing::info!("waiting for {want} demonstration episodes on {} (e.g. liayn play BAG --wait-for-subscribers)", steps.topic());
    let mut asm = EpisodeAssembler::default();
    let mut episodes: Vec<DemoTrajectory> = Vec::new();
    let (mut reported_drops, mut last_report) = (0usize, Instant::now());
    while episodes.len() < want {
        if shutdown.requested() {
            return Ok(None);
        }
        let msg = match steps.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(m)) => m,
            Ok(None) => continue,
            Err(e) => {
                tracing::warn!("{}: {e}", steps.topic());
                continue;
            }
        };
        if let Some(ep) = asm.push(&msg) {
            let sizes_ok = ep.obs.iter().all(|o| o.len() == spec.obs_dim) && ep.actions.iter().all(|a| a.len() == spec.act_dim);
            if sizes_ok {
                episodes.push(ep);
            } else {
                tracing::error!(
                    "{}: episode {} has observations of {} and actions of {} values; {} has {} and {}; dropped",
                    steps.topic(),
                    msg.episode,
                    ep.obs.first().map_or(0, Vec::len),
                    ep.actions.first().map_or(0, Vec::len),
                    cfg.env,
                    spec.obs_dim,
                    spec.act_dim
                );
            }
        }
        for why in &asm.dropped()[reported_drops..] {
            tracing::warn!("{}: {why}; dropped", steps.topic());
        }
        reported_drops = asm.dropped().len();
        if last_report.elapsed() >= Duration::from_secs(5) {
            tracing::info!("{} of {want} demonstration episodes so far", episodes.len());
            last_report = Instant::now();
        }
    }
    let returns: Vec<f64> = episodes.iter().map(|e| e.expert_return).collect();
    tracing::info!(
        "heard {want} demonstration episodes on {} (returns {:.1} .. {:.1})",
        steps.topic(),
        returns.iter().copied().fold(f64::INFINITY, f64::min),
        returns.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    );
    Ok(Some(InMemory(episodes)))
}

/// (env steps, return mean, return std) per evaluation.
type Curve = Vec<(f64, f64, f64)>;

/// The evaluation CSV to go on with and its learning curve: a fresh header, or (resuming
/// at `iteration`) the rows of `path` up to that iteration, since later ones belong to a
/// run that was lost after the checkpoint.
fn eval_rows(path: &std::path::Path, resume_at: Option<u64>) -> anyhow::Result<(String, Curve)> {
    const HEADER: &str =
        "iteration,env_steps,wall_clock_s,eval_return_mean,eval_return_std,eval_length_mean,c_validity,actor_version\n";
    let mut csv = String::from(HEADER);
    let mut curve = Vec::new();
    let Some(iteration) = resume_at else {
        return Ok((csv, curve));
    };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((csv, curve)),
        Err(e) => anyhow::bail!("{}: {e}", path.display()),
    };
    for (n, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> anyhow::Result<f64> {
            f.get(i)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| anyhow::anyhow!("{} line {}: column {i} is not a number: {line:?}", path.display(), n + 1))
        };
        if num(0)? as u64 > iteration {
            break;
        }
        curve.push((num(1)?, num(3)?, num(4)?));
        csv.push_str(line);
        csv.push('\n');
    }
    Ok((csv, curve))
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
    // The env steps in this batch: one row each, but for the absorbing self-loops.
    let batch_steps = rows.iter().filter(|r| !is_absorbing(&r.obs)).count() as u64;
    let receipt = ledgers[rank].receive(batch.incarnation, batch.sequence, batch.env_steps, batch_steps, Instant::now());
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
        let r = l.receive(7, 0, 40, 40, t0);
        assert_eq!(r, Receipt { restarted: false, missing: 0, back: false, new_env_steps: 40 });
        // Batch 1 lost: a gap of one, credit for both batches' steps.
        let r = l.receive(7, 2, 120, 40, t0);
        assert_eq!((r.missing, r.new_env_steps), (1, 80));
        assert_eq!(l.credit, 120);
        // Silent past the timeout, then back.
        let later = t0 + WORKER_TIMEOUT + Duration::from_millis(1);
        assert!(!l.active(later));
        assert!(l.receive(7, 3, 160, 40, later).back);
        // A restart whose first batches were lost: sequence 4 and more env steps than the
        // old incarnation had, which only the incarnation tells from a late batch.
        // It is credited with the steps its batch holds, not the ones lost.
        let r = l.receive(8, 4, 200, 40, later);
        assert_eq!(r, Receipt { restarted: true, missing: 0, back: false, new_env_steps: 40 });
        assert_eq!(l.credit, 160 + 40);
        // The same incarnation again is no restart.
        assert!(!l.receive(8, 5, 240, 40, later).restarted);
        assert_eq!(l.credit, 160 + 80);
    }

    #[test]
    fn a_learner_heard_late_credits_only_what_it_receives() {
        // A worker 10 000 steps in when a (resumed) learner first hears it.
        let mut l = WorkerLedger::default();
        let r = l.receive(3, 250, 10_000, 40, Instant::now());
        assert_eq!((r.restarted, r.missing, r.new_env_steps), (false, 0, 40));
        assert_eq!(l.receive(3, 251, 10_040, 40, Instant::now()).new_env_steps, 40);
    }
}
