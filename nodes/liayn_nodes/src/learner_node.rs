//! The learner node: SAM's learners fed by remote rollout workers (policy nodes).
//!
//! | topic | type | QoS kind | |
//! |---|---|---|---|
//! | `/transitions` | `liayn_msgs/TransitionBatch` | Stream | in, from every policy node |
//! | `/weights/actor` | `liayn_msgs/Weights` | Latest | out, after every `weights.every` iterations ([`crate::explorer`]); in with `--remote-actor` |
//! | `/weights/critic` | `liayn_msgs/Weights` | Latest | out with `--remote-actor`, after every iteration |
//! | `/weights/actor_target` | `liayn_msgs/Weights` | Latest | in with `--remote-actor` ([`crate::policy_trainer_node`]) |
//! | `/weights/discriminator` | `liayn_msgs/Weights` | Latest | in with `--remote-discriminator` ([`crate::discriminator_node`]) |
//! | `demos.topic` | `liayn_msgs/EnvStep` | Stream | in with `demos.source: topic` (a bag player) |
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
//! worker must have sent once before the first; see [`crate::feed`]). Evaluation is the
//! trainer's own (the clean actor, 10 episodes, task reward, in this process).
//!
//! A batch from a rank outside `0..workers`, of the wrong dimensions, with non-finite
//! values, or out of sequence is refused with a logged error naming the worker and what is
//! wrong; the node goes on. The configuration is the trainer's (`liayn_train:` block of the
//! params file, e.g. `params/sam_wgangp_idp.yaml`), so one file describes an experiment
//! whether it runs in one process or as a graph.
//!
//! Weight staleness (how many learner iterations old the actor that produced a batch was;
//! batches carry their `actor_version`; with `--remote-actor`, versions behind the policy
//! trainer's newest) goes into the diagnostics as the largest since the previous
//! evaluation. It is the policy nodes' pacing lead (`max_lead_steps / rollout_len`
//! iterations at most) plus up to `weights.every` iterations between two actors sent.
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
//! By default the node holds all three learners. With `--remote-discriminator` D is trained
//! by the discriminator trainer node and loaded here; with `--remote-actor` the actor is
//! the policy trainer node's, and this node is the critic trainer (critic steps only). Each
//! iteration waits for the peers' weights of the matching iteration ([`crate::feed::RemoteSet`]).

use std::path::PathBuf;

use anyhow::Context;
use std::time::{Duration, Instant};

use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_ros::launch::NodeSetup;
use liayn_ros::shutdown::Shutdown;
use liayn_train::config::Mode;
use liayn_train::metrics::{CsvLog, Keep, EVAL_COLUMNS};
use liayn_train::{LiveSettings, TrainConfig, Trainer};
use liayn_transport::{Counters, QosKind, Transport, WeightsDecoder, WeightsEncoder, WeightsReceiver};

use crate::diagnostics::{DiagnosticsOut, DEFAULT_WARN_BELOW};
use crate::discriminator_node::{discriminator_layout, load_discriminator, DISCRIMINATOR_SET};
use crate::explorer::{actor_layout, actor_tensors, load_actor, ACTOR_SET};
use crate::feed::{NodeState, RemoteSet};
use crate::trainer_node::{NodeOptions, Role, TrainerNodeSummary, POLL};
use crate::policy_trainer_node::{ACTOR_TARGET_SET, CRITIC_SET};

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
    /// D is trained by a discriminator trainer node ([`crate::discriminator_node`]); this
    /// node loads its weights from `/weights/discriminator` and takes no D steps.
    pub remote_discriminator: bool,
    /// The actor is trained by a policy trainer node ([`crate::policy_trainer_node`]): this
    /// node takes critic steps only, publishes `/weights/critic` and loads the actor and
    /// its target.
    pub remote_actor: bool,
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LearnerSummary {
    pub iterations: u64,
    pub env_steps: u64,
    pub batches: u64,
    pub refused_batches: u64,
    /// Rows a human demonstrated (robot workers under teleoperation), added to D's.
    pub demonstration_rows: u64,
    /// The state-to-command latency of the transitions that carried one (a robot
    /// worker's), seconds; NaN when none did.
    pub latency_mean_s: f64,
    pub latency_max_s: f64,
    pub evaluations: u64,
    pub last_return: Option<f64>,
    pub actor_version: u64,
    /// The most actor versions a batch's acting actor was behind the newest.
    pub max_staleness: u32,
}

impl LearnerSummary {
    pub fn line(&self) -> String {
        format!(
            "summary: iterations={} env_steps={} batches={} refused_batches={} demonstration_rows={} \
             transition_latency_mean_ms={:.3} transition_latency_max_ms={:.3} evaluations={} actor_version={} \
             max_staleness={} last_return={}",
            self.iterations,
            self.env_steps,
            self.batches,
            self.refused_batches,
            self.demonstration_rows,
            self.latency_mean_s * 1e3,
            self.latency_max_s * 1e3,
            self.evaluations,
            self.actor_version,
            self.max_staleness,
            self.last_return.map_or("nan".to_owned(), |r| format!("{r:.3}"))
        )
    }
}

impl NodeOptions for LearnerOptions {
    fn run_dir(&self) -> &std::path::Path {
        &self.run_dir
    }
    fn resume(&self) -> bool {
        self.resume
    }
}

/// Runs the node on DDS until a signal asks it to stop or `total_env_steps` is reached.
pub fn run(setup: NodeSetup, cfg: TrainConfig, opts: &LearnerOptions) -> anyhow::Result<LearnerSummary> {
    crate::trainer_node::run::<LearnerRole>(setup, cfg, opts)
}

/// The node's loop on any transport.
pub fn serve<T: Transport>(
    t: &mut T,
    cfg: TrainConfig,
    opts: &LearnerOptions,
    shutdown: &Shutdown,
) -> anyhow::Result<LearnerSummary> {
    crate::trainer_node::serve::<LearnerRole, T>(t, cfg, opts, shutdown)
}

/// The learner's part of the trainer-node loop ([`crate::trainer_node`]): an iteration is
/// Algorithm 1's (the D steps and agent steps its peers do not take), the actor (or, for a
/// policy trainer, the critic) goes out after it, and every `eval.every` iterations the
/// evaluation (`eval.csv`, `/eval`, `/diagnostics`). `eval.every` and `paused` are live.
pub struct LearnerRole {
    eval_every: u64,
    weights_every: u64,
    /// Split trainers: a peer's weights may come `weights.lag` iterations late.
    lag: u64,
    /// `ros2 param set` of `eval.every` and `paused` (DDS only), applied between iterations.
    live: Option<liayn_ros::node::LiveParams>,
    paused: bool,
    remote_d: Option<RemoteSet>,
    remote_actor: Option<(RemoteSet, RemoteSet)>,
    weights: WeightsOut,
    evaluations: Evaluations,
    summary: LearnerSummary,
    /// The largest weight staleness of the batches since the last evaluation.
    staleness: u32,
    progress: Progress,
    start: Instant,
    elapsed_before: f64,
}

impl Role for LearnerRole {
    const NAME: &'static str = NODE_NAME;
    type Options = LearnerOptions;
    type Summary = LearnerSummary;

    fn check(cfg: &TrainConfig) -> anyhow::Result<()> {
        anyhow::ensure!(
            cfg.mode == Mode::Imitation,
            "the learner node runs imitation (mode: imitation); task-reward runs need rewards in the transitions"
        );
        Ok(())
    }

    fn open<T: Transport>(
        t: &mut T,
        trainer: &mut Trainer,
        resumed: Option<NodeState>,
        opts: &LearnerOptions,
    ) -> anyhow::Result<Self> {
        let diagnostics = DiagnosticsOut::new(t, NODE_NAME, DEFAULT_WARN_BELOW)?;
        let (remote_d, remote_actor) = open_remote_sets(t, trainer, opts)?;
        let out_set = if opts.remote_actor { CRITIC_SET } else { ACTOR_SET };
        let mut weights = WeightsOut {
            publisher: t.publisher::<Weights>(&format!("/weights/{out_set}"), QosKind::Latest)?,
            encoder: match resumed {
                Some(ref state) => WeightsEncoder::resuming(out_set, state.next_version_after()),
                None => WeightsEncoder::new(out_set),
            },
            critic: opts.remote_actor,
            published: Published::default(),
        };
        // The initial (or resumed) weights at once, so the workers act with mu_theta from the start.
        weights.publish(trainer)?;
        if let Some(limit) = trainer.cfg().unlimited_budget_note(false) {
            tracing::info!("{limit}");
        }
        let resumed_at = resumed.map(|_| trainer.iterations());
        Ok(LearnerRole {
            eval_every: trainer.cfg().eval_every,
            weights_every: trainer.cfg().weights_every.max(1),
            lag: trainer.cfg().weights_lag,
            live: t.live_parameters(),
            paused: false,
            remote_d,
            remote_actor,
            weights,
            evaluations: Evaluations::open(&opts.run_dir, resumed_at, diagnostics)?,
            summary: LearnerSummary::default(),
            staleness: 0,
            progress: Progress::new(trainer.cfg().total_env_steps, trainer.env_steps(), trainer.iterations()),
            start: Instant::now(),
            elapsed_before: trainer.elapsed_before_s(),
        })
    }

    fn topics(&self) -> String {
        format!(", publishing {}, /eval and /diagnostics", self.weights.publisher.topic())
    }

    fn before_pass(&mut self, trainer: &Trainer) {
        self.progress.report(trainer.env_steps(), trainer.iterations(), self.summary.last_return, trainer.expert_return());
        if let Some(live) = &self.live {
            apply_live(live, trainer, &mut self.eval_every, &mut self.paused);
        }
    }

    fn paused(&self) -> bool {
        self.paused
    }

    fn on_batch(&mut self, trainer: &Trainer, batch: &TransitionBatch) {
        let actor = self.remote_actor.as_ref().map(|(a, _)| a.version);
        self.staleness = self.staleness.max(self.weights.staleness(batch.actor_version, actor, trainer.iterations()));
    }

    fn wait_for_input(&mut self, trainer: &mut Trainer, owed: bool) -> anyhow::Result<bool> {
        // With the env steps of the next iteration in hand, only a peer trainer's weights
        // can hold it up: wait on that peer's topic, so that their arrival starts the
        // iteration (a wait on the transitions would sleep through it).
        if !owed {
            return Ok(false);
        }
        let Some((peer, load)) = blocking_peer(trainer.iterations(), self.lag, &mut self.remote_d, &mut self.remote_actor)
        else {
            return Ok(false);
        };
        peer.wait(trainer, POLL, load)?;
        take_peer_weights(trainer, &mut self.remote_d, &mut self.remote_actor)?;
        Ok(true)
    }

    fn take_input(&mut self, trainer: &mut Trainer) -> anyhow::Result<()> {
        take_peer_weights(trainer, &mut self.remote_d, &mut self.remote_actor)
    }

    fn ready(&mut self, trainer: &Trainer) -> bool {
        blocking_peer(trainer.iterations(), self.lag, &mut self.remote_d, &mut self.remote_actor).is_none()
    }

    fn iterate(&mut self, trainer: &mut Trainer) -> anyhow::Result<()> {
        trainer.run_iteration()?;
        // The critic for a policy trainer goes out every iteration (its iteration k waits
        // for our k); the actor for the policy nodes every `weights.every`.
        if self.weights.critic || trainer.iterations().is_multiple_of(self.weights_every) {
            self.weights.publish(trainer)?;
        }
        self.summary.actor_version =
            self.remote_actor.as_ref().map_or(self.weights.encoder.last_version(), |(a, _)| a.version);
        if trainer.iterations().is_multiple_of(self.eval_every) {
            let wall = self.elapsed_before + self.start.elapsed().as_secs_f64();
            self.evaluations.record(trainer, wall, &mut self.summary, self.staleness)?;
            self.staleness = 0;
        }
        Ok(())
    }

    fn saved_version(&self) -> u64 {
        self.weights.encoder.last_version()
    }

    fn version(&self) -> u64 {
        self.summary.actor_version
    }

    fn status(&self) -> Option<String> {
        None // the progress line says it (before_pass)
    }

    fn csv_rows(&self) -> u64 {
        self.evaluations.csv.rows
    }

    fn finish(&mut self, trainer: &Trainer) -> anyhow::Result<()> {
        if !self.weights.critic && !trainer.iterations().is_multiple_of(self.weights_every) {
            self.weights.publish(trainer)?;
            self.summary.actor_version = self.weights.encoder.last_version();
        }
        Ok(())
    }

    fn close(self, trainer: &Trainer, run_dir: &std::path::Path, shared: TrainerNodeSummary) -> anyhow::Result<LearnerSummary> {
        // A policy trainer's last iteration waits for our last critic.
        self.weights.publisher.flush(crate::feed::LAST_WEIGHTS_WAIT);
        self.evaluations.finish(trainer, run_dir)?;
        Ok(LearnerSummary {
            iterations: shared.iterations,
            env_steps: shared.env_steps,
            batches: shared.batches,
            refused_batches: shared.refused_batches,
            demonstration_rows: shared.demonstration_rows,
            latency_mean_s: shared.latency.mean(),
            latency_max_s: shared.latency.max(),
            ..self.summary
        })
    }

    fn summary_line(summary: &LearnerSummary) -> String {
        summary.line()
    }
}

/// The D of a discriminator trainer node (`--remote-discriminator`) and the actor and actor
/// target of a policy trainer node (`--remote-actor`: this node is then the critic trainer,
/// publishing the critic and holding the actor, for evaluation and the diagnostics, and the
/// actor target, for the TD target), as the trainer takes them from those nodes.
#[allow(clippy::type_complexity)]
fn open_remote_sets<T: Transport>(
    t: &mut T,
    trainer: &mut Trainer,
    opts: &LearnerOptions,
) -> anyhow::Result<(Option<RemoteSet>, Option<(RemoteSet, RemoteSet)>)> {
    let remote_d = if opts.remote_discriminator {
        let disc = trainer
            .discriminator()
            .ok_or_else(|| anyhow::anyhow!("--remote-discriminator: this run has no discriminator"))?;
        let layout = discriminator_layout(disc);
        trainer.take_discriminator_from_node();
        Some(RemoteSet::new(WeightsReceiver::new(
            t.subscription::<Weights>("/weights/discriminator", QosKind::Latest)?,
            WeightsDecoder::new(DISCRIMINATOR_SET, layout),
        )))
    } else {
        None
    };
    let remote_actor = if opts.remote_actor {
        anyhow::ensure!(
            !trainer.cfg().composite_gradient,
            "--remote-actor: actor.composite_gradient needs D in the policy trainer, which it does not hold yet"
        );
        trainer.take_actor_from_node();
        let stats = trainer.norm().rms.mean().len();
        Some((
            RemoteSet::new(WeightsReceiver::new(
                t.subscription::<Weights>("/weights/actor", QosKind::Latest)?,
                WeightsDecoder::new(ACTOR_SET, actor_layout(&trainer.agent().actor, stats)),
            )),
            RemoteSet::new(WeightsReceiver::new(
                t.subscription::<Weights>("/weights/actor_target", QosKind::Latest)?,
                crate::network_weights::decoder_for(ACTOR_TARGET_SET, trainer.agent().actor_target.params()),
            )),
        ))
    } else {
        None
    };
    Ok((remote_d, remote_actor))
}

/// Loads what the peer trainers sent since the last look: D, and the actor and its target.
fn take_peer_weights(
    trainer: &mut Trainer,
    remote_d: &mut Option<RemoteSet>,
    remote_actor: &mut Option<(RemoteSet, RemoteSet)>,
) -> anyhow::Result<()> {
    if let Some(r) = remote_d.as_mut() {
        r.take(trainer, load_remote_discriminator)?;
    }
    if let Some((actor, target)) = remote_actor.as_mut() {
        actor.take(trainer, |t, w| load_actor(&t.agent().actor, w))?;
        target.take(trainer, load_remote_actor_target)?;
    }
    Ok(())
}

/// The live parameters of the learner: `eval.every` and `paused` (a node's checkpoints
/// keep their period), applied between iterations.
fn apply_live(live: &liayn_ros::node::LiveParams, trainer: &Trainer, eval_every: &mut u64, paused: &mut bool) {
    live.apply(|name, value| {
        let mut settings = LiveSettings {
            eval_every: *eval_every,
            checkpoint_every: trainer.cfg().checkpoint_every,
            paused: *paused,
        };
        if !liayn_train::config::apply_live_parameter(&mut settings, name, value)
            || settings.checkpoint_every != trainer.cfg().checkpoint_every
        {
            return false;
        }
        tracing::info!("parameter {name} set to {value} (from iteration {})", trainer.iterations());
        (*eval_every, *paused) = (settings.eval_every, settings.paused);
        true
    });
}

/// The learner's weights out: the actor (and its normaliser) for the policy nodes, or the
/// critic for a policy trainer (`critic`), and when each actor version went out.
struct WeightsOut {
    publisher: liayn_transport::Publisher<Weights>,
    encoder: WeightsEncoder,
    critic: bool,
    published: Published,
}

impl WeightsOut {
    /// How far behind the learner the actor that acted for a batch (`actor_version`) was:
    /// in iterations for our own actor, in versions for a policy trainer's (at `remote`).
    fn staleness(&self, actor_version: u64, remote: Option<u64>, iteration: u64) -> u32 {
        if actor_version == 0 {
            return 0;
        }
        let behind = match remote {
            Some(v) => v.saturating_sub(actor_version),
            None => self.published.iterations_behind(actor_version, iteration),
        };
        u32::try_from(behind).unwrap_or(u32::MAX)
    }

    fn publish(&mut self, trainer: &Trainer) -> anyhow::Result<()> {
        let tensors = if self.critic {
            crate::network_weights::tensors_of(trainer.agent().critic.params(), CRITIC_SET)?
        } else {
            let rms = &trainer.norm().rms;
            actor_tensors(&trainer.agent().actor, rms.mean(), &rms.var())?
        };
        let counters = Counters {
            learner_step: trainer.iterations(),
            env_steps: trainer.env_steps(),
        };
        let msg = self.encoder.encode(tensors, counters, Default::default())?;
        if let Err(e) = self.publisher.publish(msg) {
            // Latest value: the next version goes out after the next iteration anyway.
            tracing::debug!("{}: {e}", self.publisher.topic());
        }
        self.published.record(self.encoder.last_version(), trainer.iterations());
        Ok(())
    }
}

/// Where the learner's evaluations go: `eval.csv`, the learning curve, `/eval` and
/// `/diagnostics` (and their bag).
struct Evaluations {
    csv: CsvLog,
    curve: Vec<(f64, f64, f64)>,
    diagnostics: DiagnosticsOut,
}

impl Evaluations {
    /// The diagnostics' bag closed, the learning curve drawn.
    fn finish(self, trainer: &Trainer, run_dir: &std::path::Path) -> anyhow::Result<()> {
        let Evaluations { curve, mut diagnostics, .. } = self;
        diagnostics.finish();
        if !curve.is_empty() {
            let title = format!(
                "{}: SAM over DDS, {} policy nodes, seed {}",
                trainer.cfg().env,
                trainer.worker_count(),
                trainer.cfg().seed
            );
            liayn_train::metrics::plot_curve(&run_dir.join("learning_curve.png"), &title, &curve)?;
        }
        Ok(())
    }

    /// Into `run_dir`: `eval.csv` afresh, or (a run resumed at iteration `resumed_at`) with
    /// its rows up to there; the diagnostics' bag in `diagnostics/`.
    fn open(run_dir: &std::path::Path, resumed_at: Option<u64>, mut diagnostics: DiagnosticsOut) -> anyhow::Result<Self> {
        std::fs::create_dir_all(run_dir)
            .with_context(|| format!("{}: cannot create the run directory", run_dir.display()))?;
        diagnostics.record_to(&run_dir.join("diagnostics"))?;
        let start = resumed_at.map_or("fresh".to_owned(), |k| format!("resumed at iteration {k}"));
        liayn_train::provenance::record_start(run_dir, &format!("{NODE_NAME} node, {start}"))?;
        let csv_path = run_dir.join("eval.csv");
        let keep = resumed_at.map_or(Keep::Nothing, Keep::UpToIteration);
        Ok(Evaluations {
            csv: CsvLog::open_with(&csv_path, EVAL_COLUMNS, EVAL_COLUMNS.len(), keep)?,
            curve: liayn_train::metrics::read_curve(&csv_path)?,
            diagnostics,
        })
    }

    /// Evaluates the clean actor (the trainer's protocol) at `wall` seconds of the run, and
    /// writes, logs and publishes the result with the largest `staleness` since the last.
    fn record(&mut self, trainer: &mut Trainer, wall: f64, summary: &mut LearnerSummary, staleness: u32) -> anyhow::Result<()> {
        let e = trainer.evaluate()?;
        summary.evaluations += 1;
        summary.last_return = Some(e.return_mean);
        tracing::info!(
            "it {:>7} | env steps {:>8} | eval return {:>9.2} +- {:>7.2} (len {:>6.1}) | C {:.3} | actor v{} | {:.0} s",
            trainer.iterations(),
            trainer.env_steps(),
            e.return_mean,
            e.return_std,
            e.length_mean,
            e.c_validity,
            summary.actor_version,
            wall
        );
        self.csv.write(&[
            trainer.iterations() as f64,
            trainer.env_steps() as f64,
            wall,
            e.return_mean,
            e.return_std,
            e.length_mean,
            e.c_validity,
            summary.actor_version as f64,
        ])?;
        self.curve.push((trainer.env_steps() as f64, e.return_mean, e.return_std));
        self.diagnostics.publish(trainer, &e, summary.actor_version, staleness);
        summary.max_staleness = summary.max_staleness.max(staleness);
        Ok(())
    }
}

/// The learner iteration at which each recent actor version went out, so that a batch's
/// staleness counts iterations whatever `weights.every` is.
#[derive(Default)]
struct Published {
    /// (version, iteration), oldest first; versions increase.
    recent: std::collections::VecDeque<(u64, u64)>,
}

impl Published {
    const KEEP: usize = 4096;

    fn record(&mut self, version: u64, iteration: u64) {
        if self.recent.len() == Self::KEEP {
            self.recent.pop_front();
        }
        self.recent.push_back((version, iteration));
    }

    /// Iterations since `version` went out; a version older than any kept counts from the
    /// oldest kept (a lower bound), one not published here (another incarnation's) as 0.
    fn iterations_behind(&self, version: u64, now: u64) -> u64 {
        let at = match self.recent.binary_search_by_key(&version, |&(v, _)| v) {
            Ok(i) => self.recent[i].1,
            Err(0) => self.recent.front().map_or(now, |&(_, it)| it),
            Err(i) if i == self.recent.len() => now,
            Err(i) => self.recent[i - 1].1,
        };
        now.saturating_sub(at)
    }
}

/// A progress line every [`Progress::PERIOD`] (a node's log is a file as often as a
/// terminal, so a line, not a bar): env steps of the budget, rates, time left, last return.
struct Progress {
    total: u64,
    start: Instant,
    last: Instant,
    from: (u64, u64),
}

impl Progress {
    const PERIOD: Duration = Duration::from_secs(10);

    fn new(total: u64, env_steps: u64, iteration: u64) -> Progress {
        let now = Instant::now();
        Progress {
            total,
            start: now,
            last: now,
            from: (env_steps, iteration),
        }
    }

    fn report(&mut self, env_steps: u64, iteration: u64, last_return: Option<f64>, expert_return: Option<f64>) {
        if self.last.elapsed() < Self::PERIOD {
            return;
        }
        self.last = Instant::now();
        let dt = self.start.elapsed().as_secs_f64().max(1e-9);
        let steps_per_s = env_steps.saturating_sub(self.from.0) as f64 / dt;
        let its_per_s = iteration.saturating_sub(self.from.1) as f64 / dt;
        let budget = if self.total > 0 {
            // No env step since the start (workers not there yet): no rate to extrapolate.
            let left = if steps_per_s > 0.0 {
                format!(
                    "~{} left",
                    clock(self.total.saturating_sub(env_steps) as f64 / steps_per_s)
                )
            } else {
                "time left unknown until env steps arrive".to_owned()
            };
            format!(
                "{env_steps}/{} env steps ({:.1}%), {left}",
                self.total,
                100.0 * env_steps as f64 / self.total as f64,
            )
        } else {
            format!("{env_steps} env steps")
        };
        let last = match (last_return, expert_return) {
            (None, _) => "no evaluation yet".to_owned(),
            // Side by side with the demonstrations' return: how far imitation has come. A
            // share only of a positive return (a reach's is minus a distance; a converted
            // recording's rewards may be all 0).
            (Some(r), Some(e)) if e > 0.0 => format!("last eval return {r:.1} | expert {e:.1} ({:.0}%)", 100.0 * r / e),
            (Some(r), Some(e)) if e < 0.0 => format!("last eval return {r:.1} | expert {e:.1}"),
            (Some(r), _) => format!("last eval return {r:.1}"),
        };
        tracing::info!("progress: {budget} | {steps_per_s:.0} env steps/s, {its_per_s:.1} it/s | {last}");
    }
}

/// How a peer trainer's weights go into this trainer.
type LoadWeights = fn(&mut Trainer, &liayn_transport::ReceivedWeights) -> Result<(), liayn_transport::weights::WeightsError>;

fn load_remote_discriminator(t: &mut Trainer, w: &liayn_transport::ReceivedWeights) -> Result<(), liayn_transport::weights::WeightsError> {
    load_discriminator(t.discriminator_mut().expect("a remote D is only opened for a trainer with D"), w)
}

fn load_remote_actor_target(t: &mut Trainer, w: &liayn_transport::ReceivedWeights) -> Result<(), liayn_transport::weights::WeightsError> {
    crate::network_weights::load_into(w, t.agent().actor_target.params())
}

/// The peer trainer whose weights iteration `k + 1` still lacks, if any (the D first), and
/// how they load. With a remote D it needs the D of D's iteration `k + 1`; with a remote
/// actor, the actor target of the policy trainer's iteration `k` (the one that followed our
/// critic `k`); `lag` iterations earlier ones do.
fn blocking_peer<'a>(
    k: u64,
    lag: u64,
    remote_d: &'a mut Option<RemoteSet>,
    remote_actor: &'a mut Option<(RemoteSet, RemoteSet)>,
) -> Option<(&'a mut RemoteSet, LoadWeights)> {
    if let Some(d) = remote_d.as_mut() {
        if !d.ready_for((k + 1).saturating_sub(lag)) {
            return Some((d, load_remote_discriminator));
        }
    }
    let (_, target) = remote_actor.as_mut()?;
    (!target.ready_for(k.saturating_sub(lag))).then_some((target, load_remote_actor_target as LoadWeights))
}

/// `seconds` as `1h02m`, `3m05s` or `42s`.
fn clock(seconds: f64) -> String {
    if !seconds.is_finite() {
        return "?".into();
    }
    if seconds > 999.0 * 3600.0 {
        return "more than 999h".into();
    }
    let s = seconds.round() as u64;
    match (s / 3600, (s / 60) % 60, s % 60) {
        (0, 0, sec) => format!("{sec}s"),
        (0, m, sec) => format!("{m}m{sec:02}s"),
        (h, m, _) => format!("{h}h{m:02}m"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_left_reads_as_a_clock() {
        assert_eq!(clock(42.4), "42s");
        assert_eq!(clock(185.0), "3m05s");
        assert_eq!(clock(3720.0), "1h02m");
        assert_eq!(clock(f64::INFINITY), "?");
        assert_eq!(clock(2.0e12), "more than 999h");
    }
}

#[cfg(test)]
mod staleness_tests {
    use super::Published;

    #[test]
    fn staleness_counts_iterations_since_the_version_went_out() {
        let mut p = Published::default();
        for (version, iteration) in [(5, 0), (6, 10), (7, 20)] {
            p.record(version, iteration);
        }
        assert_eq!(p.iterations_behind(7, 23), 3);
        assert_eq!(p.iterations_behind(6, 23), 13);
        // Older than any kept: at least as old as the oldest kept.
        assert_eq!(p.iterations_behind(2, 23), 23);
        // Not one of ours (a predecessor's newer numbering): no claim.
        assert_eq!(p.iterations_behind(9, 23), 0);
        for k in 0..(Published::KEEP as u64 + 10) {
            p.record(100 + k, 100 + k);
        }
        assert_eq!(p.recent.len(), Published::KEEP);
    }
}
