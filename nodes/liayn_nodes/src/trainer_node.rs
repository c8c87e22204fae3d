//! The shape of every trainer node that holds replays (the learner, the discriminator
//! trainer, the policy trainer), written once: open or resume its trainer, take
//! `/transitions` into its replays on Algorithm 1's schedule ([`crate::feed`]), run an
//! iteration whenever one is due and the role is ready for it, send what the role sends,
//! checkpoint every `checkpoint.every_env_steps` and at the end, and wait for the last
//! weights to be acknowledged before leaving. A [`Role`] says only what differs: what else
//! it reads, what an iteration is (the learner's includes its evaluations), what goes out,
//! whether it is paused.

use std::time::{Duration, Instant};

use liayn_msgs::msg::TransitionBatch;
use liayn_ros::shutdown::Shutdown;
use liayn_train::{TrainConfig, Trainer};
use liayn_transport::Transport;

use crate::feed::{open_trainer, Budget, Feed, NodeCheckpoints, NodeState};

/// Where a trainer node writes, and whether it goes on from there.
pub trait NodeOptions {
    fn run_dir(&self) -> &std::path::Path;
    fn resume(&self) -> bool;
}

impl NodeOptions for crate::feed::TrainerNodeOptions {
    fn run_dir(&self) -> &std::path::Path {
        &self.run_dir
    }
    fn resume(&self) -> bool {
        self.resume
    }
}

/// How long one pass of the loop waits for a batch (or for the role's own input).
pub const POLL: Duration = Duration::from_millis(20);
/// How often the node logs where it stands.
const LOG_EVERY: Duration = Duration::from_secs(10);

/// What one kind of trainer node does besides the shared loop.
pub trait Role: Sized {
    /// The node's name before remapping (its log lines).
    const NAME: &'static str;
    /// What it is started with.
    type Options: NodeOptions;
    /// What its run reports (the default: a run asked to stop before it began).
    type Summary: Default;

    /// Refuses a configuration the role cannot run, saying why.
    fn check(cfg: &TrainConfig) -> anyhow::Result<()>;

    /// Opens the role's own topics once its trainer is open (taking from the trainer what a
    /// peer node trains instead), and sends its first weights.
    fn open<T: Transport>(
        t: &mut T,
        trainer: &mut Trainer,
        resumed: Option<NodeState>,
        opts: &Self::Options,
    ) -> anyhow::Result<Self>;

    /// At the top of each pass of the loop: progress, live parameters.
    fn before_pass(&mut self, _trainer: &Trainer) {}

    /// Whether training is held (a live `paused`): no iteration runs, batches still come.
    fn paused(&self) -> bool {
        false
    }

    /// A batch about to go into the replays (taken within the budget).
    fn on_batch(&mut self, _trainer: &Trainer, _batch: &TransitionBatch) {}

    /// What it reads and writes, for the start-up line after "taking /transitions from W
    /// workers".
    fn topics(&self) -> String;

    /// When the env steps of the next iteration are in hand (`owed`) and only the role's
    /// own input holds it up, waits up to [`POLL`] for that input instead of a batch and
    /// returns true. The default never waits.
    fn wait_for_input(&mut self, _trainer: &mut Trainer, _owed: bool) -> anyhow::Result<bool> {
        Ok(false)
    }

    /// Takes what has come of the role's own input, without waiting.
    fn take_input(&mut self, _trainer: &mut Trainer) -> anyhow::Result<()> {
        Ok(())
    }

    /// Whether the role holds what the next iteration needs besides the env steps.
    fn ready(&mut self, _trainer: &Trainer) -> bool {
        true
    }

    /// One iteration, and what goes out after it.
    fn iterate(&mut self, trainer: &mut Trainer) -> anyhow::Result<()>;

    /// The weights version a checkpoint keeps (a resumed node's encoders go on after it).
    fn saved_version(&self) -> u64;

    /// The version last sent, for the summary.
    fn version(&self) -> u64;

    /// The end of the periodic log line, after the iteration and the env steps; `None`: the
    /// role reports its progress itself.
    fn status(&self) -> Option<String>;

    /// The rows of its evaluations file that a checkpoint accounts for.
    fn csv_rows(&self) -> u64 {
        0
    }

    /// Sends what must go out last, before the final checkpoint.
    fn finish(&mut self, _trainer: &Trainer) -> anyhow::Result<()> {
        Ok(())
    }

    /// After the last checkpoint: waits (bounded) for the last weights to be acknowledged
    /// (a peer's last iteration waits for them), and closes its files.
    fn close(self, trainer: &Trainer, run_dir: &std::path::Path, shared: TrainerNodeSummary) -> anyhow::Result<Self::Summary>;

    /// The run's report from the shared counts and its own.
    fn summary_line(summary: &Self::Summary) -> String;
}

/// What a trainer node's run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainerNodeSummary {
    pub iterations: u64,
    pub env_steps: u64,
    pub batches: u64,
    pub refused_batches: u64,
    /// Rows a human demonstrated, added to D's demonstrations.
    pub demonstration_rows: u64,
    /// The state-to-command latency the transitions carried (robot workers').
    pub latency: crate::control_loop::Stat,
    /// The last weights version sent.
    pub version: u64,
    /// The role's own counters (the policy trainer's `actor_steps`).
    pub counters: Vec<(&'static str, u64)>,
}

impl TrainerNodeSummary {
    /// `summary: iterations=.. env_steps=.. batches=.. refused_batches=.. version=..` and the
    /// role's counters, as the tests and launchers read it.
    pub fn line(&self) -> String {
        let mut line = format!(
            "summary: iterations={} env_steps={} batches={} refused_batches={} version={}",
            self.iterations, self.env_steps, self.batches, self.refused_batches, self.version
        );
        for (name, value) in &self.counters {
            line.push_str(&format!(" {name}={value}"));
        }
        line
    }

    /// The shared counts of a run so far.
    pub fn of(trainer: &Trainer, feed: &Feed, version: u64, counters: Vec<(&'static str, u64)>) -> TrainerNodeSummary {
        TrainerNodeSummary {
            iterations: trainer.iterations(),
            env_steps: trainer.env_steps(),
            batches: feed.batches,
            refused_batches: feed.refused,
            demonstration_rows: feed.demonstration_rows,
            latency: feed.latency.clone(),
            version,
            counters,
        }
    }
}

/// Runs role `R` on `t` until a signal asks it to stop or `total_env_steps` is reached.
pub fn serve<R: Role, T: Transport>(
    t: &mut T,
    cfg: TrainConfig,
    opts: &R::Options,
    shutdown: &Shutdown,
) -> anyhow::Result<R::Summary> {
    R::check(&cfg)?;
    let total = cfg.total_env_steps;
    let run_dir = opts.run_dir().to_owned();
    let Some((mut trainer, resumed)) = open_trainer(t, cfg, &run_dir, opts.resume(), shutdown)? else {
        return Ok(R::Summary::default());
    };
    // The run's own settings (a resumed run keeps its checkpoint's; only the budget is
    // this launch's), read before the checkpoints take rollout_len over.
    let rollout = trainer.cfg().rollout_len as u64;
    let checkpoints = NodeCheckpoints::hold(&mut trainer, run_dir.clone());
    let (start, elapsed_before) = (Instant::now(), trainer.elapsed_before_s());
    let elapsed = || elapsed_before + start.elapsed().as_secs_f64();
    let mut batches = t.stream_subscription::<TransitionBatch>("/transitions", trainer.worker_count())?;
    // What a human did while taking over a robot worker: into D's demonstrations too.
    let mut demonstrated = t.stream_subscription::<TransitionBatch>(HUMAN_DEMONSTRATIONS, trainer.worker_count())?;
    let mut feed = Feed::new(&trainer, rollout);
    if let Some(state) = &resumed {
        feed.remember(&state.heard);
    }
    let mut role = R::open(t, &mut trainer, resumed, opts)?;
    tracing::info!("taking {} from {} workers{}", batches.topic(), trainer.worker_count(), role.topics());
    let mut last_log = Instant::now();
    let mut budget = Budget::new(total);
    while budget.go_on(&trainer, &feed, shutdown) {
        role.before_pass(&trainer);
        let owed = !role.paused() && feed.owes(Instant::now());
        if !role.wait_for_input(&mut trainer, owed)? {
            match batches.recv_timeout(POLL) {
                Ok(Some(batch)) if budget.taking(&trainer) => {
                    role.on_batch(&trainer, &batch);
                    feed.ingest(&mut trainer, &batch, batches.topic())?;
                }
                Ok(_) => {}
                Err(e) => tracing::error!("{}: {e}", batches.topic()),
            }
            take_waiting(&mut batches, &mut role, &mut feed, &mut trainer, &budget)?;
            take_demonstrations(&mut demonstrated, &mut feed, &mut trainer)?;
            if !role.paused() {
                feed.report_wait(Instant::now(), batches.topic(), Some(batches.publisher_count()));
            }
            role.take_input(&mut trainer)?;
        }
        while !role.paused() && !shutdown.requested() && role.ready(&trainer) && feed.take_iteration(Instant::now()) {
            role.iterate(&mut trainer)?;
            if trainer.checkpoint_due() {
                checkpoints.save(&mut trainer, &feed, role.saved_version(), elapsed(), role.csv_rows())?;
            }
            // What came meanwhile: a worker that does not wait for the learner (a robot)
            // must not overrun the reader's history while iterations are owed.
            take_waiting(&mut batches, &mut role, &mut feed, &mut trainer, &budget)?;
        }
        if last_log.elapsed() >= LOG_EVERY {
            if let Some(status) = role.status() {
                tracing::info!("it {:>7} | env steps {:>8} | {status}", trainer.iterations(), trainer.env_steps());
            }
            last_log = Instant::now();
        }
    }
    // What the workers sent before the end, into the replays the last checkpoint keeps.
    take_waiting(&mut batches, &mut role, &mut feed, &mut trainer, &budget)?;
    take_demonstrations(&mut demonstrated, &mut feed, &mut trainer)?;
    role.finish(&trainer)?;
    // The last state, on Ctrl-C as at the end of the budget: `--resume` goes on from here.
    checkpoints.save(&mut trainer, &feed, role.saved_version(), elapsed(), role.csv_rows())?;
    let shared = TrainerNodeSummary::of(&trainer, &feed, role.version(), Vec::new());
    let summary = role.close(&trainer, &run_dir, shared)?;
    tracing::info!("{}: {}", R::NAME, R::summary_line(&summary));
    Ok(summary)
}

/// Takes every batch waiting, without waiting for more (within the budget).
fn take_waiting<R: Role>(
    batches: &mut liayn_transport::Subscription<TransitionBatch>,
    role: &mut R,
    feed: &mut Feed,
    trainer: &mut Trainer,
    budget: &Budget,
) -> anyhow::Result<()> {
    loop {
        match batches.try_recv() {
            Ok(Some(batch)) if budget.taking(trainer) => {
                role.on_batch(trainer, &batch);
                feed.ingest(trainer, &batch, batches.topic())?;
            }
            Ok(Some(_)) => {}
            Ok(None) => return Ok(()),
            Err(e) => tracing::error!("{}: {e}", batches.topic()),
        }
    }
}

/// The topic of the transitions a human demonstrated (a robot worker under teleoperation).
pub const HUMAN_DEMONSTRATIONS: &str = "/transitions/demonstrations";

/// Takes every batch of human demonstrations waiting into D's demonstrations.
fn take_demonstrations(
    batches: &mut liayn_transport::Subscription<TransitionBatch>,
    feed: &mut Feed,
    trainer: &mut Trainer,
) -> anyhow::Result<()> {
    loop {
        match batches.try_recv() {
            Ok(Some(batch)) => feed.ingest_demonstrations(trainer, &batch, batches.topic())?,
            Ok(None) => return Ok(()),
            Err(e) => tracing::error!("{}: {e}", batches.topic()),
        }
    }
}

/// [`serve`] on DDS, as a node of its own.
pub fn run<R: Role>(
    setup: liayn_ros::launch::NodeSetup,
    cfg: TrainConfig,
    opts: &R::Options,
) -> anyhow::Result<R::Summary> {
    let shutdown = setup.shutdown.clone();
    crate::feed::on_dds(&setup, R::NAME, &cfg.clone(), |t| serve::<R, _>(t, cfg, opts, &shutdown))
}
