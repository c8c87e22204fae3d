//! Feeding a trainer from remote rollout workers: the batches on `/transitions` go into each
//! worker's replay (and the normaliser), and the schedule of Algorithm 1 decides when an
//! iteration is due. Shared by the nodes that hold replays (the learner, the discriminator
//! trainer), so that they count the same env steps the same way.
//!
//! Schedule (paced on the env-step counters the batches carry, not on time): one
//! iteration for every `rollout_len` new env steps of *each* worker taking part. A worker
//! with steps still to pay always takes part; one without that has been silent for 5 s is
//! left out until it sends again (a dead policy node does not stop training, while one
//! waiting for a newer actor always counts). A worker the learner has never heard (its
//! writer not discovered, or a node that never started) is waited for [`WORKER_TIMEOUT`]
//! after the first batch of any worker, then left out in the same way until it sends: a
//! graph of 16 workers does not hang on one of them. Its replay stays empty, and an
//! iteration samples only the replays that hold data. While no iteration is due, the
//! feed says every 10 s which workers it waits for, what it lacks from each, and for how long.

use std::time::{Duration, Instant};

use liayn_core::absorbing::is_absorbing;
use liayn_msgs::msg::{EnvStep, TransitionBatch};
use liayn_ros::shutdown::Shutdown;
use liayn_train::demos::{DemoTrajectory, EpisodeAssembler, InMemory};
use liayn_train::{TrainConfig, Trainer};
use crate::batch::rows_of;
use liayn_transport::Transport;

/// Per worker: what was received, and the env steps not yet paid for by an iteration.
#[derive(Clone, Default)]
pub(crate) struct WorkerLedger {
    /// The incarnation of the worker's batches so far; `None` before the first.
    incarnation: Option<u64>,
    next_sequence: Option<u64>,
    env_steps: u64,
    credit: u64,
    /// When its last batch came; `None` before the first.
    last_seen: Option<Instant>,
    /// What this learner's own checkpoint held of the worker (a resumed learner): batches
    /// of that incarnation up to its env steps are duplicates.
    floor: Option<Heard>,
    /// The worker's env steps before the first batch this learner heard of its incarnation:
    /// what it holds live is (heard_from, env_steps].
    heard_from: u64,
}

/// How far a learner has a worker's batches: its incarnation and env steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Heard {
    pub incarnation: u64,
    pub env_steps: u64,
}

/// A worker silent this long is left out of the schedule (until it sends again), so that
/// a policy node that died does not stop the training.
pub const WORKER_TIMEOUT: Duration = Duration::from_secs(5);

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
    /// A batch the learner already has (a robot worker re-sends what a learner that
    /// restarted may lack): its rows are dropped.
    duplicate: bool,
    /// A re-sent batch older than the newest, which the learner lacked: its rows are taken.
    late: bool,
}

impl WorkerLedger {
    /// Books one batch of the worker.
    /// `env_steps` is the worker's total so far, `batch_steps` how many of them the batch
    /// holds: the first batch of an incarnation is credited with its own steps only (a
    /// worker may have run long before this learner, e.g. a resumed one, heard it).
    fn receive(
        &mut self,
        incarnation: u64,
        sequence: u64,
        env_steps: u64,
        batch_steps: u64,
        now: Instant,
    ) -> Receipt {
        // A policy node started again under the same rank has a new incarnation and counts
        // from 0 again; its first batches may have been lost to discovery, so neither
        // sequence 0 nor fewer env steps is a reliable sign.
        let restarted = self.incarnation.is_some_and(|known| known != incarnation);
        if self.incarnation == Some(incarnation) && env_steps <= self.env_steps {
            // Re-sent, older than the newest: new only outside what this learner holds.
            let live = env_steps > self.heard_from;
            let checkpointed = self
                .floor
                .is_some_and(|f| f.incarnation == incarnation && env_steps <= f.env_steps);
            let duplicate = live || checkpointed;
            self.last_seen = Some(now);
            let new_env_steps = if duplicate { 0 } else { batch_steps };
            self.credit += new_env_steps;
            return Receipt {
                restarted: false,
                missing: 0,
                back: false,
                new_env_steps,
                duplicate,
                late: !duplicate,
            };
        }
        if restarted || self.incarnation.is_none() {
            self.next_sequence = None;
            self.env_steps = env_steps.saturating_sub(batch_steps);
            self.heard_from = self.env_steps;
            if let Some(f) = self.floor.filter(|f| f.incarnation == incarnation && env_steps <= f.env_steps) {
                // The first batch this learner hears is one its checkpoint holds.
                self.env_steps = f.env_steps;
                self.heard_from = f.env_steps;
                self.incarnation = Some(incarnation);
                self.last_seen = Some(now);
                return Receipt {
                    restarted,
                    missing: 0,
                    back: false,
                    new_env_steps: 0,
                    duplicate: true,
                    late: false,
                };
            }
        }
        self.incarnation = Some(incarnation);
        let missing = self
            .next_sequence
            .map_or(0, |want| sequence.saturating_sub(want));
        self.next_sequence = Some(sequence + 1);
        let back = self
            .last_seen
            .is_some_and(|t| now.duration_since(t) >= WORKER_TIMEOUT);
        self.last_seen = Some(now);
        let new_env_steps = env_steps.saturating_sub(self.env_steps);
        self.env_steps = self.env_steps.max(env_steps);
        self.credit += new_env_steps;
        Receipt {
            restarted,
            missing,
            back,
            new_env_steps,
            duplicate: false,
            late: false,
        }
    }

    /// Counts in the schedule: has sent, and not gone silent.
    fn active(&self, now: Instant) -> bool {
        self.last_seen
            .is_some_and(|t| now.duration_since(t) < WORKER_TIMEOUT)
    }
}

/// How often a feed that has no iteration due says what it waits for.
pub const WAIT_REPORT_EVERY: Duration = Duration::from_secs(10);

/// The ledgers of all workers and the schedule over them.
pub struct Feed {
    ledgers: Vec<WorkerLedger>,
    left_out: Vec<bool>,
    rollout: u64,
    /// When the first batch of any worker came (or the feed started, for a resumed one):
    /// the never-heard workers are waited for [`WORKER_TIMEOUT`] from then.
    first_heard: Option<Instant>,
    /// When the feed started, when the last iteration was taken (or the feed started), and
    /// when the feed last said what it waits for.
    started: Instant,
    last_iteration: Instant,
    last_wait_report: Option<Instant>,
    /// Batches received, and of them refused, and dropped as duplicates.
    pub batches: u64,
    pub refused: u64,
    pub duplicates: u64,
    /// Rows a human demonstrated (a robot worker under teleoperation), added to D's
    /// demonstrations.
    pub demonstration_rows: u64,
    /// The state-to-command latency of the transitions that carry one (a robot worker's).
    pub latency: crate::control_loop::Stat,
}

impl Feed {
    /// For `trainer`'s workers, `rollout` env steps per worker and iteration. A worker whose
    /// replay already holds data (a resumed trainer) need not send before the first
    /// iteration: it counts as heard now, and is left out if it stays silent.
    pub fn new(trainer: &Trainer, rollout: u64) -> Feed {
        let now = Instant::now();
        let mut ledgers = vec![WorkerLedger::default(); trainer.worker_count()];
        let mut resumed = false;
        for (rank, ledger) in ledgers.iter_mut().enumerate() {
            if trainer.worker_has_data(rank) {
                ledger.last_seen = Some(now);
                resumed = true;
            }
        }
        Feed::with_ledgers(ledgers, rollout, now, resumed)
    }

    fn with_ledgers(ledgers: Vec<WorkerLedger>, rollout: u64, now: Instant, resumed: bool) -> Feed {
        Feed {
            left_out: vec![false; ledgers.len()],
            ledgers,
            rollout,
            first_heard: resumed.then_some(now),
            started: now,
            last_iteration: now,
            last_wait_report: None,
            batches: 0,
            refused: 0,
            duplicates: 0,
            demonstration_rows: 0,
            latency: Default::default(),
        }
    }

    /// What a checkpoint keeps: how far the learner has each worker's batches.
    pub fn heard(&self) -> Vec<Option<Heard>> {
        self.ledgers
            .iter()
            .map(|l| {
                l.incarnation.map(|incarnation| Heard {
                    incarnation,
                    env_steps: l.env_steps,
                })
            })
            .collect()
    }

    /// A resumed learner: what its checkpoint held of each worker (`heard` of the feed
    /// that saved it), so that re-sent batches are not taken twice.
    pub fn remember(&mut self, heard: &[Option<Heard>]) {
        for (ledger, h) in self.ledgers.iter_mut().zip(heard) {
            ledger.floor = *h;
        }
    }

    /// Whether the workers never heard are still waited for before any iteration: until
    /// [`WORKER_TIMEOUT`] after the first batch of any worker.
    fn waiting_for_unheard(&self, now: Instant) -> bool {
        self.ledgers.iter().any(|l| l.last_seen.is_none())
            && self
                .first_heard
                .is_none_or(|t| now.duration_since(t) < WORKER_TIMEOUT)
    }

    /// The workers taking part now, and whether an iteration is due on them: every worker
    /// has been heard (or waited for long enough), and each taking part has its `rollout`
    /// env steps to pay.
    fn schedule(&self, now: Instant) -> (Vec<usize>, bool) {
        let (ledgers, rollout) = (&self.ledgers, self.rollout);
        let taking_part: Vec<usize> = (0..ledgers.len())
            .filter(|&r| ledgers[r].credit >= rollout || ledgers[r].active(now))
            .collect();
        let due = !self.waiting_for_unheard(now)
            && !taking_part.is_empty()
            && taking_part.iter().all(|&r| ledgers[r].credit >= rollout);
        (taking_part, due)
    }

    /// What the schedule waits for now, worker by worker (`None` when an iteration is due):
    /// the workers never heard, and those taking part that have not sent their next
    /// `rollout` env steps, each with how long.
    pub fn waiting_for(&self, now: Instant) -> Option<String> {
        let (taking_part, due) = self.schedule(now);
        if due {
            return None;
        }
        let since = |t: Instant| format!("{:.0} s", now.duration_since(t).as_secs_f64());
        let mut parts = Vec::new();
        let unheard: Vec<String> = (0..self.ledgers.len())
            .filter(|&r| self.ledgers[r].last_seen.is_none())
            .map(|r| r.to_string())
            .collect();
        if !unheard.is_empty() {
            let bound = match self.first_heard {
                Some(t) if self.waiting_for_unheard(now) => format!(
                    "; waited for {} after the first worker's, left out after {:.0} s",
                    since(t),
                    WORKER_TIMEOUT.as_secs_f64()
                ),
                Some(_) => "; left out until they send".to_owned(),
                None => " (no worker heard yet)".to_owned(),
            };
            parts.push(format!(
                "worker(s) {}: no batch yet, {} since this node started{bound}",
                unheard.join(", "),
                since(self.started)
            ));
        }
        for &r in &taking_part {
            let l = &self.ledgers[r];
            if l.credit < self.rollout {
                parts.push(format!(
                    "worker {r}: {} of its {} env steps for the next iteration, its last batch {} ago",
                    l.credit,
                    self.rollout,
                    l.last_seen.map_or_else(|| "never".to_owned(), since)
                ));
            }
        }
        if parts.is_empty() {
            parts.push("no worker has sent for the last 5 s".to_owned());
        }
        Some(parts.join("; "))
    }

    /// Says (at WARN, every [`WAIT_REPORT_EVERY`]) what the schedule waits for once no
    /// iteration has been due for that long; `matched` adds how many publishers of the
    /// topic discovery has matched (DDS), against the workers expected.
    pub fn report_wait(&mut self, now: Instant, topic: &str, matched: Option<usize>) {
        if now.duration_since(self.last_iteration) < WAIT_REPORT_EVERY
            || self
                .last_wait_report
                .is_some_and(|t| now.duration_since(t) < WAIT_REPORT_EVERY)
        {
            return;
        }
        let Some(what) = self.waiting_for(now) else {
            return;
        };
        self.last_wait_report = Some(now);
        let matched = matched.map_or(String::new(), |m| {
            format!(" ({m} publisher(s) of {topic} matched, {} workers expected)", self.ledgers.len())
        });
        tracing::warn!(
            "no iteration for {:.0} s: waiting for {what}{matched}",
            now.duration_since(self.last_iteration).as_secs_f64()
        );
    }

    /// Whether an iteration could run on what was received (without debiting it): at the
    /// end of the budget a node pays what it owes before it stops.
    pub fn owes(&self, now: Instant) -> bool {
        self.schedule(now).1
    }

    /// Whether an iteration is due now; if so, its env steps are debited.
    pub fn take_iteration(&mut self, now: Instant) -> bool {
        let (taking_part, due) = self.schedule(now);
        for (r, left_out) in self.left_out.iter_mut().enumerate() {
            let out = !taking_part.contains(&r);
            let heard = self.ledgers[r].last_seen.is_some();
            // A worker never heard is left out (and said so) only once the schedule stops
            // waiting for it, at the first iteration without it.
            if out && !*left_out && (heard || due) {
                if heard {
                    tracing::warn!("worker {r}: nothing for {WORKER_TIMEOUT:?}; training goes on without it");
                } else {
                    tracing::warn!(
                        "worker {r}: no batch yet, {WORKER_TIMEOUT:?} after the first worker's; training goes on \
                         without it until it sends"
                    );
                }
                *left_out = true;
            } else if !out {
                *left_out = false;
            }
        }
        if !due {
            return false;
        }
        for &r in &taking_part {
            self.ledgers[r].credit -= self.rollout;
        }
        self.last_iteration = now;
        self.last_wait_report = None;
        true
    }

    /// Stores one batch in its worker's replay (and the normaliser), or refuses it with a
    /// logged error.
    pub fn ingest(
        &mut self,
        trainer: &mut Trainer,
        batch: &TransitionBatch,
        topic: &str,
    ) -> anyhow::Result<()> {
        self.batches += 1;
        let rank = batch.worker as usize;
        let workers = self.ledgers.len();
        let (obs_dim, act_dim) = (trainer.norm().width(), trainer.spec().act_dim);
        let refuse = |why: String, refused: &mut u64| {
            *refused += 1;
            tracing::error!(
                "{topic}: batch {} of worker {}: {why}; refused",
                batch.sequence,
                batch.worker
            );
        };
        if rank >= workers {
            refuse(
                format!("this run has workers 0..{workers}"),
                &mut self.refused,
            );
            return Ok(());
        }
        let rows = match rows_of(batch, obs_dim, act_dim) {
            Ok(rows) => rows,
            Err(e) => {
                refuse(e.to_string(), &mut self.refused);
                return Ok(());
            }
        };
        // The env steps in this batch: one row each, but for the absorbing self-loops.
        let batch_steps = rows.iter().filter(|r| !is_absorbing(&r.obs)).count() as u64;
        self.first_heard.get_or_insert_with(Instant::now);
        let receipt = self.ledgers[rank].receive(
            batch.incarnation,
            batch.sequence,
            batch.env_steps,
            batch_steps,
            Instant::now(),
        );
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
        if receipt.duplicate {
            self.duplicates += 1;
            tracing::debug!("{topic}: batch {} of worker {rank} is held already; dropped", batch.sequence);
            return Ok(());
        }
        if receipt.late {
            tracing::debug!("{topic}: batch {} of worker {rank}, re-sent, taken", batch.sequence);
        }
        for &l in &batch.latency {
            self.latency.add(f64::from(l));
        }
        trainer.receive_rows(rank, &rows, receipt.new_env_steps)?;
        Ok(())
    }
}

impl Feed {
    /// A batch of `/transitions/demonstrations` (what a human did while taking over a
    /// robot worker) into D's demonstrations; refused with a logged error when malformed.
    pub fn ingest_demonstrations(&mut self, trainer: &mut Trainer, batch: &TransitionBatch, topic: &str) -> anyhow::Result<()> {
        let (obs_dim, act_dim) = (trainer.norm().width(), trainer.spec().act_dim);
        match rows_of(batch, obs_dim, act_dim) {
            Ok(rows) => match trainer.add_demonstrations(&rows) {
                Ok(n) => self.demonstration_rows += n as u64,
                Err(e) => tracing::error!("{topic}: batch {} of worker {}: {e}; refused", batch.sequence, batch.worker),
            },
            Err(e) => tracing::error!("{topic}: batch {} of worker {}: {e}; refused", batch.sequence, batch.worker),
        }
        Ok(())
    }
}

/// [`liayn_transport::qos::STREAM_DEPTH`]s of demonstration steps a learner's reader holds
/// before it takes them.
const DEMO_READER_SLOTS: usize = 16;

/// The first `demos.num` complete episodes heard on `demos.topic` (a bag player replaying
/// demonstrations), checked against the environment's sizes; `None` if asked to stop first.
/// An episode of the wrong sizes or with a lost message is dropped with a logged reason.
pub fn hear_demonstrations<T: Transport>(
    t: &mut T,
    cfg: &TrainConfig,
    shutdown: &Shutdown,
) -> anyhow::Result<Option<InMemory>> {
    let spec = liayn_env::spec(&cfg.env)?;
    // Room for a few seconds of the player (1500 messages/s from `liayn graph` and
    // graph.sh) while this node is starved at start-up: with 256, a 16-worker graph of
    // separate processes lost a demonstration step (1 run of 1).
    let mut steps = t.stream_subscription::<EnvStep>(&cfg.demo_topic, DEMO_READER_SLOTS)?;
    let want = cfg.demo_count;
    tracing::info!("waiting for {want} demonstration episodes on {} (e.g. liayn play BAG --wait-for-subscribers)", steps.topic());
    let mut asm = EpisodeAssembler::default();
    let mut episodes: Vec<DemoTrajectory> = Vec::new();
    let (mut reported_drops, mut last_report) = (0usize, Instant::now());
    // Bounded: before the first message, demos.timeout_s; after it, a silence of 10 s (a
    // player that played its whole bag, or died) ends the wait with what was heard.
    let first_wait = Duration::from_secs_f64(cfg.demo_timeout_s);
    let silence = first_wait.min(Duration::from_secs(10));
    let (mut last_heard, mut heard_any) = (Instant::now(), false);
    // Messages that do not decode as EnvStep: a player on a topic of another type. Logged
    // once a second with a count; 10 s of them and nothing readable ends the wait.
    let (mut unreadable, mut unreadable_logged, mut first_unreadable) = (0u64, 0u64, None::<Instant>);
    let mut last_unreadable_log = Instant::now() - Duration::from_secs(1);
    while episodes.len() < want {
        if shutdown.requested() {
            return Ok(None);
        }
        let waited = last_heard.elapsed();
        if waited >= if heard_any { silence } else { first_wait } {
            anyhow::bail!(
                "{}: heard {} of the {want} demonstration episodes needed (demos.num){}, then nothing for {:.0} s: \
                 is a bag player running (liayn play BAG --wait-for-subscribers), and does its bag hold {want} complete episodes of {}?",
                steps.topic(),
                episodes.len(),
                if asm.dropped().is_empty() { String::new() } else { format!(" ({} dropped)", asm.dropped().len()) },
                waited.as_secs_f64(),
                cfg.env
            );
        }
        let msg = match steps.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(m)) => {
                (last_heard, heard_any) = (Instant::now(), true);
                m
            }
            Ok(None) => continue,
            Err(e @ liayn_transport::RecvError::Read { .. }) => {
                unreadable += 1;
                let first = *first_unreadable.get_or_insert_with(Instant::now);
                if !heard_any && first.elapsed() >= Duration::from_secs(10) {
                    anyhow::bail!(
                        "{}: {unreadable} message(s) in {:.0} s, none of them a {} ({e}): the publisher plays \
                         a topic of another type (for a bag, `liayn bag info BAG` lists each topic's type)",
                        steps.topic(),
                        first.elapsed().as_secs_f64(),
                        <EnvStep as liayn_msgs::RosMessage>::TYPE_NAME
                    );
                }
                if last_unreadable_log.elapsed() >= Duration::from_secs(1) {
                    tracing::warn!(
                        "{e} ({} such message(s) since the last report; expected {})",
                        unreadable - unreadable_logged,
                        <EnvStep as liayn_msgs::RosMessage>::TYPE_NAME
                    );
                    (unreadable_logged, last_unreadable_log) = (unreadable, Instant::now());
                }
                continue;
            }
            Err(e) => {
                tracing::warn!("{}: {e}", steps.topic());
                continue;
            }
        };
        if let Some(ep) = asm.push(&msg) {
            let sizes_ok = ep.obs.iter().all(|o| o.len() == spec.obs_dim)
                && ep.actions.iter().all(|a| a.len() == spec.act_dim);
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

/// Where a trainer node (discriminator, policy trainer) keeps its checkpoints, and whether
/// it goes on from them.
#[derive(Clone, Debug)]
pub struct TrainerNodeOptions {
    /// `checkpoints/` goes here (every `checkpoint.every_env_steps` and at the end).
    pub run_dir: std::path::PathBuf,
    /// Go on from the run directory's latest checkpoint.
    pub resume: bool,
}

/// What a trainer node keeps in its checkpoints besides the trainer's state.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NodeState {
    /// How far the node had each worker's batches (absent in checkpoints of before it).
    #[serde(default)]
    pub heard: Vec<Option<Heard>>,
    /// The last weights version the node published before the checkpoint.
    pub weights_version: u64,
    /// The most iterations (hence versions) that can follow a checkpoint before the next
    /// one: a resumed node numbers its versions past them, since receivers refuse any
    /// version not newer than one they already have.
    pub version_margin: u64,
}

impl NodeState {
    /// The last version a resumed node counts as used: nothing its predecessor can have
    /// sent after the checkpoint is newer.
    pub fn next_version_after(&self) -> u64 {
        self.weights_version + self.version_margin
    }
}

/// The trainer a node holds: from the run directory's latest checkpoint (`resume`), from
/// demonstrations heard on `demos.topic` (`demos.source: topic`), or from the params.
/// `None`: asked to stop while waiting for demonstrations. Hold it with
/// [`NodeCheckpoints::hold`].
pub fn open_trainer<T: Transport>(
    t: &mut T,
    cfg: TrainConfig,
    run_dir: &std::path::Path,
    resume: bool,
    shutdown: &Shutdown,
) -> anyhow::Result<Option<(Trainer, Option<NodeState>)>> {
    let (trainer, resumed) = if resume {
        // What a resume may change (TrainConfig::resumed): the budget and the threads.
        let adjust = |c: &mut TrainConfig| {
            c.total_env_steps = cfg.total_env_steps;
            c.wall_clock_hours = cfg.wall_clock_hours;
            c.threads = cfg.threads;
        };
        let (trainer, ckpt) = liayn_train::checkpoint::load_newest_intact(run_dir, adjust)?;
        liayn_train::checkpoint::check_room_for_a_checkpoint(run_dir, &ckpt)?;
        let node = liayn_train::checkpoint::node_state(&ckpt)?;
        anyhow::ensure!(
            !node.is_null(),
            "{}: a checkpoint of a single-process run (`liayn train`), not of a trainer node; resume it with \
             `liayn train --resume {}`",
            ckpt.display(),
            run_dir.display()
        );
        let state: NodeState = serde_json::from_value(node)
            .map_err(|e| anyhow::anyhow!("{}: not a trainer node's checkpoint: {e}", ckpt.display()))?;
        tracing::info!(
            "resuming from {} at iteration {}, {} env steps, weights version {}",
            ckpt.display(),
            trainer.iterations(),
            trainer.env_steps(),
            state.weights_version
        );
        (trainer, Some(state))
    } else if cfg.mode == liayn_train::config::Mode::Imitation
        && cfg.demo_source == liayn_train::config::DemoSourceKind::Topic
    {
        let Some(mut demos) = hear_demonstrations(t, &cfg, shutdown)? else {
            return Ok(None);
        };
        (Trainer::from_config_with(cfg, Some(&mut demos))?, None)
    } else {
        (Trainer::from_config(cfg)?, None)
    };
    Ok(Some((trainer, resumed)))
}

/// Writes a trainer node's checkpoints into `<run dir>/checkpoints/`.
pub struct NodeCheckpoints {
    run_dir: std::path::PathBuf,
    version_margin: u64,
}

impl NodeCheckpoints {
    /// Takes `trainer` (as [`open_trainer`] gave it) into a node: its rollouts are the
    /// policy nodes' ([`Trainer::take_rollouts_from_nodes`]).
    pub fn hold(trainer: &mut Trainer, run_dir: std::path::PathBuf) -> NodeCheckpoints {
        let (rollout, workers) = (trainer.cfg().rollout_len as u64, trainer.worker_count() as u64);
        // Iterations between two checkpoints: each pays `rollout` env steps of at least one
        // worker, and a burst may pay what every worker had in credit. Without periodic
        // checkpoints a crash may follow any number of versions.
        let version_margin = match trainer.cfg().checkpoint_every {
            0 => u64::from(u32::MAX),
            every => every.div_ceil(rollout.max(1)) + 2 * workers + 1,
        };
        trainer.take_rollouts_from_nodes();
        NodeCheckpoints {
            run_dir,
            version_margin,
        }
    }

    /// A checkpoint of `trainer` and the node's `weights_version`.
    pub fn save(&self, trainer: &mut Trainer, feed: &Feed, weights_version: u64, elapsed_s: f64, csv_rows: u64) -> anyhow::Result<()> {
        let state = NodeState {
            heard: feed.heard(),
            weights_version,
            version_margin: self.version_margin,
        };
        let dir = liayn_train::checkpoint::save_with(trainer, &self.run_dir, elapsed_s, csv_rows, serde_json::to_value(state)?)?;
        tracing::info!("checkpoint {} (iteration {}, weights version {weights_version})", dir.display(), trainer.iterations());
        Ok(())
    }
}

/// How long a trainer node waits, before it leaves, for its peers to acknowledge its last
/// weights (they may wait on them to end their own last iteration).
pub const LAST_WEIGHTS_WAIT: Duration = Duration::from_secs(2);

/// A parameter set another trainer node trains (D, the critic, the actor), as this node
/// holds it: the newest weights loaded, and the other node's iteration they come from.
/// Iterations are counted from when this node first heard that node's incarnation, so a
/// peer restarted without a checkpoint does not stall it; a peer first heard ahead of this
/// node is counted in step with it.
pub struct RemoteSet {
    pub weights: liayn_transport::WeightsReceiver,
    /// (peer incarnation, this node's iteration, the peer's iteration) when first heard.
    base: Option<(u64, u64, u64)>,
    /// The peer's iteration and version of the weights loaded.
    pub held: u64,
    pub version: u64,
    waiting_since: Option<Instant>,
}

impl RemoteSet {
    pub fn new(weights: liayn_transport::WeightsReceiver) -> RemoteSet {
        RemoteSet {
            weights,
            base: None,
            held: 0,
            version: 0,
            waiting_since: None,
        }
    }

    /// Loads the newest weights waiting, if any, with `load`; `iteration` is this node's.
    pub fn take(
        &mut self,
        trainer: &mut Trainer,
        load: impl FnOnce(&mut Trainer, &liayn_transport::ReceivedWeights) -> Result<(), liayn_transport::weights::WeightsError>,
    ) -> anyhow::Result<()> {
        match self.weights.poll()? {
            Some(w) => self.load(trainer, w, load),
            None => Ok(()),
        }
    }

    /// Waits up to `timeout` for the next weights and loads them as [`RemoteSet::take`]
    /// does. A node that holds the env steps of its next iteration but not this peer's
    /// weights waits here rather than on its transitions, so that it wakes when they
    /// arrive instead of at the end of a transition wait.
    pub fn wait(
        &mut self,
        trainer: &mut Trainer,
        timeout: Duration,
        load: impl FnOnce(&mut Trainer, &liayn_transport::ReceivedWeights) -> Result<(), liayn_transport::weights::WeightsError>,
    ) -> anyhow::Result<()> {
        match self.weights.recv_timeout(timeout)? {
            Some(w) => self.load(trainer, w, load),
            None => Ok(()),
        }
    }

    fn load(
        &mut self,
        trainer: &mut Trainer,
        w: liayn_transport::ReceivedWeights,
        load: impl FnOnce(&mut Trainer, &liayn_transport::ReceivedWeights) -> Result<(), liayn_transport::weights::WeightsError>,
    ) -> anyhow::Result<()> {
        let topic = self.weights.subscription().topic().to_owned();
        if let Err(e) = load(trainer, &w) {
            tracing::error!("{topic}: {e}");
            return Ok(());
        }
        if self.base.is_none_or(|(known, _, _)| known != w.incarnation) {
            if self.base.is_some() {
                tracing::warn!("{topic}: a new producer (at its iteration {}): counting its iterations from here", w.counters.learner_step);
            }
            // A producer first heard ahead of this node (it published before this node's
            // reader matched, as a faster peer of a fresh start does) is counted in step with
            // this node: its iteration p is this node's p. Counting from its first message
            // instead would make this node wait, at the budget, for an iteration the producer
            // never trains.
            let peer = w.counters.learner_step.min(trainer.iterations());
            self.base = Some((w.incarnation, trainer.iterations(), peer));
        }
        let first = self.version == 0;
        self.held = w.counters.learner_step;
        self.version = w.version;
        if first || w.version == 1 || w.version.is_multiple_of(1000) {
            tracing::info!("{topic}: loaded version {} (its iteration {})", w.version, w.counters.learner_step);
        }
        Ok(())
    }

    /// Whether the weights held come from the peer's iteration `k` (counted as this node's
    /// iterations are) or later; a long wait is logged.
    pub fn ready_for(&mut self, k: u64) -> bool {
        let ready = self.base.is_some_and(|(_, k0, p0)| self.held.saturating_sub(p0) >= k.saturating_sub(k0));
        if ready {
            self.waiting_since = None;
        } else {
            let since = *self.waiting_since.get_or_insert_with(Instant::now);
            if since.elapsed() >= Duration::from_secs(5) {
                tracing::info!(
                    "waiting for {} of iteration {k} (the producer is at {})",
                    self.weights.subscription().topic(),
                    self.held
                );
                self.waiting_since = Some(Instant::now());
            }
        }
        ready
    }
}

/// When a trainer node's loop ends: on a stop request, or once `total` env steps came in
/// and the iterations they pay for are done. Those last iterations may wait for a peer
/// trainer; one that does not answer for [`Budget::DRAIN_WAIT`] ends the run anyway.
pub struct Budget {
    total: u64,
    /// (iteration, when it last moved) once the budget was reached.
    draining: Option<(u64, Instant)>,
}

impl Budget {
    pub const DRAIN_WAIT: Duration = Duration::from_secs(20);

    pub fn new(total: u64) -> Budget {
        Budget { total, draining: None }
    }

    /// Whether batches are still taken (the budget not reached): what comes after it
    /// would only make more iterations due.
    pub fn taking(&self, trainer: &Trainer) -> bool {
        self.total == 0 || trainer.env_steps() < self.total
    }

    /// Whether the loop goes on.
    pub fn go_on(&mut self, trainer: &Trainer, feed: &Feed, shutdown: &Shutdown) -> bool {
        if shutdown.requested() {
            return false;
        }
        if self.total == 0 || trainer.env_steps() < self.total {
            return true;
        }
        if !feed.owes(Instant::now()) {
            return false;
        }
        match self.draining {
            Some((it, since)) if it == trainer.iterations() => {
                if since.elapsed() < Self::DRAIN_WAIT {
                    return true;
                }
                tracing::warn!("budget reached; iteration {} waited {:?} for a peer trainer: stopping", trainer.iterations() + 1, Self::DRAIN_WAIT);
                false
            }
            _ => {
                self.draining = Some((trainer.iterations(), Instant::now()));
                true
            }
        }
    }
}

/// Runs a trainer node's loop `serve` on a DDS participant of `setup` ([`crate::on_dds`]).
pub fn on_dds<R>(
    setup: &liayn_ros::launch::NodeSetup,
    node: &str,
    cfg: &TrainConfig,
    serve: impl FnOnce(&mut liayn_transport::Dds) -> anyhow::Result<R>,
) -> anyhow::Result<R> {
    crate::on_dds(setup, node, &format!("{} workers on {}", cfg.workers, cfg.env), serve)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_waits_for_every_worker_and_leaves_out_a_silent_one() {
        let t0 = Instant::now();
        let mut f = Feed::with_ledgers(vec![WorkerLedger::default(); 2], 2, t0, false);
        f.ledgers[0].receive(1, 0, 4, 4, t0);
        f.first_heard = Some(t0);
        assert!(!f.owes(t0) && !f.take_iteration(t0), "worker 1 has never sent");
        f.ledgers[1].receive(2, 0, 2, 2, t0);
        assert!(f.take_iteration(t0), "both have 2 env steps to pay");
        assert!(!f.take_iteration(t0), "worker 1 has none left and is alive: wait for it");
        // Worker 1 silent past the timeout: left out; worker 0 still has 2 steps to pay.
        let later = t0 + WORKER_TIMEOUT + Duration::from_millis(1);
        assert!(f.owes(later) && f.take_iteration(later));
        assert!(f.left_out[1] && !f.left_out[0]);
        assert!(!f.take_iteration(later), "nobody has steps to pay");
    }

    #[test]
    fn a_worker_never_heard_is_waited_for_then_left_out_until_it_sends() {
        let t0 = Instant::now();
        let mut f = Feed::with_ledgers(vec![WorkerLedger::default(); 3], 2, t0, false);
        assert!(f.waiting_for(t0).unwrap().contains("no worker heard yet"));
        let t1 = t0 + Duration::from_secs(3);
        f.first_heard = Some(t1);
        f.ledgers[0].receive(1, 0, 2, 2, t1);
        f.ledgers[1].receive(2, 0, 2, 2, t1);
        assert!(!f.take_iteration(t1), "worker 2 is still waited for");
        assert!(!f.left_out[2], "not left out (nor said to be) while it is waited for");
        let what = f.waiting_for(t1).unwrap();
        assert!(what.contains("worker(s) 2: no batch yet, 3 s since this node started"), "{what}");
        // The bound of a dead worker after the first batch: worker 2 is left out.
        let t2 = t1 + WORKER_TIMEOUT;
        f.ledgers[0].receive(1, 1, 4, 2, t2);
        f.ledgers[1].receive(2, 1, 4, 2, t2);
        assert!(f.take_iteration(t2), "workers 0 and 1 pay, worker 2 is left out");
        assert!(f.left_out[2] && !f.left_out[0] && !f.left_out[1]);
        assert!(f.take_iteration(t2) && !f.take_iteration(t2), "their second batches' steps");
        // Worker 2 sends: it takes part again, and the schedule waits for its steps.
        f.ledgers[2].receive(3, 0, 2, 2, t2);
        f.ledgers[0].receive(1, 2, 6, 2, t2);
        f.ledgers[1].receive(2, 2, 6, 2, t2);
        assert!(f.take_iteration(t2) && !f.left_out[2]);
        f.ledgers[0].receive(1, 3, 8, 2, t2);
        f.ledgers[1].receive(2, 3, 8, 2, t2);
        assert!(!f.take_iteration(t2), "worker 2 is alive and owes its next steps");
        let what = f.waiting_for(t2).unwrap();
        assert!(what.contains("worker 2: 0 of its 2 env steps"), "{what}");
    }

    #[test]
    fn a_ledger_counts_steps_gaps_and_restarts() {
        let t0 = Instant::now();
        let mut l = WorkerLedger::default();
        let r = l.receive(7, 0, 40, 40, t0);
        assert_eq!(
            r,
            Receipt {
                restarted: false,
                missing: 0,
                back: false,
                new_env_steps: 40,
                duplicate: false,
                late: false,
            }
        );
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
        assert_eq!(
            r,
            Receipt {
                restarted: true,
                missing: 0,
                back: false,
                new_env_steps: 40,
                duplicate: false,
                late: false,
            }
        );
        assert_eq!(l.credit, 160 + 40);
        // The same incarnation again is no restart.
        assert!(!l.receive(8, 5, 240, 40, later).restarted);
        assert_eq!(l.credit, 160 + 80);
    }

    #[test]
    fn a_resumed_learner_takes_what_a_robot_worker_sends_again_only_once() {
        let t0 = Instant::now();
        // Its checkpoint held the worker (incarnation 7) up to env step 100; the worker went
        // on to 140 while the learner was down, and its next live batch is 140..142.
        let mut l = WorkerLedger {
            floor: Some(Heard { incarnation: 7, env_steps: 100 }),
            ..Default::default()
        };
        let r = l.receive(7, 71, 142, 2, t0);
        assert!(!r.duplicate && !r.late && r.new_env_steps == 2, "{r:?}");
        // The worker hears the new learner and sends its last batches again, 90..142: what
        // the checkpoint holds is dropped, the gap 100..140 taken and credited, the live
        // batch dropped.
        let mut taken = 0;
        let mut credited = 0;
        for (seq, env) in (45..=70).zip((92..=142).step_by(2)) {
            let r = l.receive(7, seq, env, 2, t0);
            assert_eq!(r.duplicate, env <= 100 || env > 140, "{env}: {r:?}");
            taken += u64::from(r.late);
            credited += r.new_env_steps;
        }
        assert_eq!((taken, credited), (20, 40));
        // Live batches go on as before, in sequence.
        let r = l.receive(7, 72, 144, 2, t0);
        assert!(!r.duplicate && r.missing == 0 && r.new_env_steps == 2, "{r:?}");
        // A fresh learner (no floor) given old batches first takes them all.
        let mut fresh = WorkerLedger::default();
        assert_eq!(fresh.receive(7, 10, 22, 2, t0).new_env_steps, 2);
        assert_eq!(fresh.receive(7, 11, 24, 2, t0).new_env_steps, 2);
    }

    #[test]
    fn a_learner_heard_late_credits_only_what_it_receives() {
        // A worker 10 000 steps in when a (resumed) learner first hears it.
        let mut l = WorkerLedger::default();
        let r = l.receive(3, 250, 10_000, 40, Instant::now());
        assert_eq!((r.restarted, r.missing, r.new_env_steps), (false, 0, 40));
        assert_eq!(
            l.receive(3, 251, 10_040, 40, Instant::now()).new_env_steps,
            40
        );
    }
}
