//! The policy node: one rollout worker's acting half, in lock-step with its simulator node.
//!
//! | topic | type | QoS kind | |
//! |---|---|---|---|
//! | `step` | `liayn_msgs/EnvStep` | Events | in, from the simulator (relative: the worker's namespace) |
//! | `action` | `liayn_msgs/Action` | Events | out, one per step that does not end its episode |
//! | `/transitions` | `liayn_msgs/TransitionBatch` | Stream | out, reward-less, absorbing-wrapped |
//! | `/weights/actor` | `liayn_msgs/Weights` | Latest | in, the newest actor ([`crate::explorer`]) |
//!
//! The node acts only once `/transitions` has a subscriber (a learner). Each step message is paired with the one before it into a transition `(s, a, s')`,
//! wrapped for absorbing states and queued; every `rollout_len` env steps (and at the end
//! of an episode) the queue goes out as one batch, numbered per worker, with the worker's
//! env-step counter, the counters the learners pace on. Pacing the other way: the learner
//! runs one iteration per `rollout_len` steps of every worker and stamps its actor weights
//! with the iteration (`learner_step`); a worker more than `max_lead_steps` env steps ahead
//! of `learner_step * rollout_len` waits before it acts, so the workers cannot run away
//! from the learner (the ratio of Algorithm 1 holds within that slack). A batch the stream cannot take
//! (back-pressure: the learners are behind) is retried, the simulator waiting meanwhile:
//! transitions are never dropped. A re-sent step (the simulator got no answer in time) is
//! answered again with the same action and adds no transition. Weight messages are checked
//! ([`liayn_transport::WeightsReceiver`]): a NaN, a wrong shape or a stale version is
//! refused with a logged error and acting goes on with the weights it had.

use std::time::Duration;

use liayn_core::absorbing::{wrap_transition, AbsorbingMode};
use liayn_core::nets::ActionBounds;
use liayn_core::replay::Transition;
use liayn_msgs::msg::{Action, EnvStep, TransitionBatch, Weights};
use liayn_msgs::std_msgs::Header;
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::shutdown::Shutdown;
use crate::batch::{batch_of, BatchOrigin};
use liayn_transport::{
    PublishError, Publisher, QosKind, ReceivedWeights, Transport, WeightsDecoder, WeightsReceiver,
};

use crate::explorer::{ActionNoise, Explorer, ExplorerConfig, ACTOR_SET};

/// The node's name before remapping.
pub const NODE_NAME: &str = "policy";

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.push(ParamDecl::new("env", ParamValue::String("Hopper".into()), "the simulator's environment"));
    d.extend(worker_declarations());
    d.push(ParamDecl::new("max_lead_steps", ParamValue::Integer(100), "wait before acting while this worker is more env steps ahead of what the learner consumed (0: never wait)"));
    d
}

/// What every rollout worker declares (this node, and the robot worker of
/// [`crate::robot_node`]): its rank and seed, its explorer, its batches.
pub fn worker_declarations() -> Vec<ParamDecl> {
    vec![
        ParamDecl::new("seed", ParamValue::Integer(0), "the base seed of the run"),
        ParamDecl::new("rank", ParamValue::Integer(0), "this worker's rank; its seed is seed + 1e6 (rank + 1), as the reference's"),
        ParamDecl::new("absorbing", ParamValue::Bool(true), "wrap failure terminations with absorbing states"),
        ParamDecl::new("actor_hidden", ParamValue::IntegerArray(vec![300, 200]), "the actor's hidden sizes"),
        ParamDecl::new("action_noise", ParamValue::String("ou".into()), "ou, gaussian or none"),
        ParamDecl::new("action_noise_std", ParamValue::Double(0.2), "sigma of the action noise (live: from the next step)")
            .live(liayn_ros::params::live::non_negative),
        ParamDecl::new("param_noise", ParamValue::Bool(true), "adaptive parameter-space noise"),
        ParamDecl::new(
            "relative_noise",
            ParamValue::Bool(false),
            "the noises in units of each action entry's half-range (the trainer's noise.relative)",
        ),
        ParamDecl::new("adapt_every", ParamValue::Integer(100), "env steps between parameter-noise adaptations (50 iterations of 2 steps)"),
        ParamDecl::new("rollout_len", ParamValue::Integer(2), "env steps per transition batch: the learner's rollout_len (Algorithm 1 collects 2 per iteration)"),
        ParamDecl::new("max_steps", ParamValue::Integer(0), "stop after this many env steps (0: no limit)"),
        ParamDecl::new("trainers", ParamValue::Integer(1), "act once this many nodes take /transitions (2: a learner and a discriminator trainer), so none misses the first batches"),
    ]
}

/// The parameters, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyConfig {
    pub env: String,
    pub rank: u32,
    pub absorbing: AbsorbingMode,
    pub explorer: ExplorerConfig,
    pub rollout_len: u64,
    pub max_lead_steps: u64,
    pub max_steps: u64,
    /// Subscribers to `/transitions` to wait for before acting.
    pub trainers: usize,
}

/// The worker seed of the reference implementation: `seed + 1e6 (rank + 1)`.
pub fn worker_seed(seed: u64, rank: u32) -> u64 {
    seed.wrapping_add(1_000_000 * (u64::from(rank) + 1))
}

impl PolicyConfig {
    pub fn from_params(p: &Params) -> Result<PolicyConfig, ParamError> {
        let task = liayn_env::TaskHandle::open(p.get_str("env")).map_err(|e| p.invalid("env", e.to_string()))?;
        let spec = task.spec();
        let env = liayn_env::Env::with_task(&task, 0).map_err(|e| p.invalid("env", e.to_string()))?;
        let bounds = ActionBounds {
            low: env.action_low().to_vec(),
            high: env.action_high().to_vec(),
        };
        let action_noise = match p.get_str("action_noise") {
            "ou" => ActionNoise::Ou,
            "gaussian" => ActionNoise::Gaussian,
            "none" => ActionNoise::None,
            _ => return Err(p.invalid("action_noise", "must be ou, gaussian or none")),
        };
        let positive = |key: &str| match p.get_u64(key) {
            Ok(0) => Err(p.invalid(key, "must be at least 1")),
            other => other,
        };
        let hidden = p
            .iter()
            .find_map(|(k, v)| match v {
                ParamValue::IntegerArray(items) if k == "actor_hidden" => Some(items.clone()),
                _ => None,
            })
            .unwrap_or_default()
            .iter()
            .map(|&h| usize::try_from(h).ok().filter(|&h| h > 0))
            .collect::<Option<Vec<usize>>>()
            .filter(|h| !h.is_empty())
            .ok_or_else(|| p.invalid("actor_hidden", "must be positive sizes"))?;
        let std = p.get_f64("action_noise_std");
        if !(std.is_finite() && std >= 0.0) {
            return Err(p.invalid("action_noise_std", "must be a finite number >= 0"));
        }
        let rank = u32::try_from(p.get_u64("rank")?).map_err(|_| p.invalid("rank", "too large"))?;
        let absorbing = p.get_bool("absorbing");
        Ok(PolicyConfig {
            env: spec.name.to_owned(),
            rank,
            absorbing: if absorbing {
                AbsorbingMode::On
            } else {
                AbsorbingMode::Off
            },
            explorer: ExplorerConfig {
                obs_dim: spec.obs_dim,
                bounds,
                hidden,
                absorbing_flag: absorbing,
                action_noise,
                action_noise_std: std,
                relative_noise: p.get_bool("relative_noise"),
                param_noise: p.get_bool("param_noise"),
                adapt_every: positive("adapt_every")?,
                seed: worker_seed(p.get_u64("seed")?, rank),
            },
            rollout_len: positive("rollout_len")?,
            // A robot worker cannot wait: it declares no lead.
            max_lead_steps: if p.iter().any(|(k, _)| k == "max_lead_steps") {
                p.get_u64("max_lead_steps")?
            } else {
                0
            },
            max_steps: p.get_u64("max_steps")?,
            trainers: usize::try_from(positive("trainers")?).map_err(|_| p.invalid("trainers", "too large"))?,
        })
    }
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolicySummary {
    pub env_steps: u64,
    pub episodes: u64,
    pub batches: u64,
    pub rows: u64,
    pub actor_version: u64,
    pub refused_weights: u64,
    pub resent_steps: u64,
}

impl PolicySummary {
    /// `summary: key=value ...` for scripts.
    pub fn line(&self) -> String {
        format!(
            "summary: env_steps={} episodes={} batches={} rows={} actor_version={} refused_weights={} resent_steps={}",
            self.env_steps, self.episodes, self.batches, self.rows, self.actor_version, self.refused_weights, self.resent_steps
        )
    }
}

/// Runs the node on DDS until a signal asks it to stop (or `max_steps`).
pub fn run(setup: NodeSetup) -> anyhow::Result<PolicySummary> {
    let config = PolicyConfig::from_params(&setup.params)?;
    let what = format!("worker {} of {}, seed {}", config.rank, config.env, config.explorer.seed);
    crate::on_dds(&setup, NODE_NAME, &what, |t| serve(t, &config, &setup.shutdown))
}

/// The node's loop on any transport (DDS or in-process).
pub fn serve<T: Transport>(
    t: &mut T,
    config: &PolicyConfig,
    shutdown: &Shutdown,
) -> anyhow::Result<PolicySummary> {
    let mut steps = t.subscription::<EnvStep>("step", QosKind::Control)?;
    let actions = t.publisher::<Action>("action", QosKind::Control)?;
    let mut out = BatchOut {
        transitions: t.publisher::<TransitionBatch>("/transitions", QosKind::Stream)?,
        config,
        incarnation: liayn_transport::weights::incarnation(),
        sequence: 0,
        queue: Vec::new(),
    };
    let mut explorer = Explorer::new(config.explorer.clone());
    let mut weights = WeightsReceiver::new(
        t.subscription::<Weights>("/weights/actor", QosKind::Latest)?,
        WeightsDecoder::new(ACTOR_SET, explorer.layout()),
    );
    tracing::info!(
        "answering {} on {}, publishing {}, actor from {}",
        steps.topic(),
        actions.topic(),
        out.transitions.topic(),
        weights.subscription().topic()
    );
    if !wait_for_trainers(t, &out.transitions, config, shutdown) {
        return Ok(PolicySummary::default());
    }
    let obs_dim = config.explorer.obs_dim;
    let mut summary = PolicySummary::default();
    let mut previous: Option<EnvStep> = None;
    let mut last_answer: Option<Action> = None;
    let mut since_publish = 0u64;
    let mut warned_random = false;
    let mut pacing = Pacing::default();
    let mut loads = 0u64;
    // `ros2 param set` of `action_noise_std` (DDS only), applied before the next step.
    let live = t.live_parameters();
    while !shutdown.requested() && (config.max_steps == 0 || summary.env_steps < config.max_steps) {
        if let Some(live) = &live {
            live.apply(|name, value| match (name, value) {
                ("action_noise_std", &liayn_ros::params::ParamValue::Double(std)) => {
                    explorer.set_action_noise_std(std);
                    tracing::info!("parameter action_noise_std set to {std} (from env step {})", summary.env_steps);
                    true
                }
                _ => false,
            });
        }
        if let Some(w) = weights.poll()? {
            accept(&mut explorer, &w, &mut pacing, summary.env_steps, &mut loads, weights.subscription().topic());
        }
        let Some(step) = steps.recv_timeout(Duration::from_millis(50))? else {
            continue;
        };
        if step.observation.len() != obs_dim {
            tracing::error!(
                "{}: observation of {} values, {} has {obs_dim}; ignored",
                steps.topic(),
                step.observation.len(),
                config.env
            );
            continue;
        }
        if previous.as_ref() == Some(&step) {
            // A re-send: our answer was lost or late. Answer again, add nothing.
            summary.resent_steps += 1;
            if let Some(a) = &last_answer {
                let _ = actions.publish(a.clone());
            }
            continue;
        }
        if let Some(prev) = previous.take() {
            if out.add_transition(&prev, &step, steps.topic()) {
                summary.env_steps += 1;
                since_publish += 1;
            }
        }
        let last = step.terminated || step.truncated;
        if since_publish >= config.rollout_len || last {
            if !out.flush(&mut summary, explorer.version, shutdown)? {
                break;
            }
            since_publish = 0;
        }
        if last {
            summary.episodes += 1;
            explorer.begin_episode();
            previous = Some(step);
            continue;
        }
        if config.max_lead_steps > 0 {
            // Ahead of the learner by more than the lead: wait for its weights.
            let lead = pacing.lead(summary.env_steps, config.rollout_len);
            if lead > config.max_lead_steps {
                tracing::debug!("{lead} env steps ahead of the learner; waiting");
            }
            while pacing.lead(summary.env_steps, config.rollout_len) > config.max_lead_steps && !shutdown.requested() {
                if let Some(w) = weights.recv_timeout(Duration::from_millis(50))? {
                    accept(&mut explorer, &w, &mut pacing, summary.env_steps, &mut loads, weights.subscription().topic());
                }
            }
        }
        if explorer.version == 0 && !warned_random {
            tracing::info!("no actor weights yet: acting uniformly at random");
            warned_random = true;
        }
        let data = explorer.act(&step.observation)?;
        let answer = Action {
            header: Header::stamped(step.header.stamp),
            episode: step.episode,
            step: step.step,
            data,
        };
        if let Err(e) = actions.publish(answer.clone()) {
            // The simulator re-sends the step; we answer then.
            tracing::warn!("{}: {e}", actions.topic());
        }
        last_answer = Some(answer);
        previous = Some(step);
    }
    out.flush(&mut summary, explorer.version, shutdown)?;
    summary.actor_version = explorer.version;
    summary.refused_weights = weights.refused();
    tracing::info!("{NODE_NAME}: {}", summary.line());
    Ok(summary)
}

/// Transitions nobody takes would be lost: acts only once the trainers listen (then half a
/// second more, for their side of discovery to see us). False if asked to stop first.
fn wait_for_trainers<T: Transport>(
    t: &mut T,
    transitions: &Publisher<TransitionBatch>,
    config: &PolicyConfig,
    shutdown: &Shutdown,
) -> bool {
    // (The node's graph learns of its own writer a moment after creating it.)
    t.idle(Duration::from_millis(200));
    if transitions.subscription_count() < config.trainers {
        tracing::info!("waiting for {} trainer(s) on {}", config.trainers, transitions.topic());
        while transitions.subscription_count() < config.trainers {
            if shutdown.requested() {
                return false;
            }
            t.idle(Duration::from_millis(50));
        }
        t.idle(Duration::from_millis(500));
    }
    true
}

/// The worker's transitions on their way to the trainers, a batch every `rollout_len` env
/// steps and at each episode's end.
struct BatchOut<'c> {
    transitions: Publisher<TransitionBatch>,
    config: &'c PolicyConfig,
    incarnation: u64,
    sequence: u64,
    queue: Vec<Transition>,
}

impl BatchOut<'_> {
    /// Queues the transition from `prev` to `step` (with the absorbing rows); false, with a
    /// WARN, when `step` does not follow `prev` (a new episode's first step is no
    /// transition).
    fn add_transition(&mut self, prev: &EnvStep, step: &EnvStep, topic: &str) -> bool {
        if step.step > 0 && prev.episode == step.episode && prev.step + 1 == step.step {
            let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
            self.queue.extend(wrap_transition(
                &f(&prev.observation),
                &f(&step.action),
                &f(&step.observation),
                step.terminated,
                step.truncated,
                self.config.absorbing,
            ));
            return true;
        }
        if step.step > 0 {
            tracing::warn!(
                "{topic}: episode {} step {} does not follow episode {} step {}; no transition",
                step.episode,
                step.step,
                prev.episode,
                prev.step
            );
        }
        false
    }

    /// Publishes the queued transitions as one batch, retrying while the trainers are
    /// behind (back-pressure: the worker waits rather than drops); false if asked to stop
    /// while it waited.
    fn flush(&mut self, summary: &mut PolicySummary, actor_version: u64, shutdown: &Shutdown) -> anyhow::Result<bool> {
        if self.queue.is_empty() {
            return Ok(true);
        }
        let config = self.config;
        let origin = BatchOrigin {
            worker: config.rank,
            incarnation: self.incarnation,
            sequence: self.sequence,
            env_steps: summary.env_steps,
            actor_version,
        };
        let stamp = liayn_msgs::builtin_interfaces::Time::default();
        let mut batch = batch_of(
            origin,
            config.absorbing.obs_dim(config.explorer.obs_dim),
            config.explorer.bounds.dim(),
            &self.queue,
            config.absorbing,
            stamp,
        )?;
        loop {
            match self.transitions.publish(batch) {
                Ok(()) => break,
                Err(PublishError::Backpressure { message, .. }) => {
                    if shutdown.requested() {
                        return Ok(false);
                    }
                    tracing::debug!(
                        "{}: learners behind, retrying batch {}",
                        self.transitions.topic(),
                        self.sequence
                    );
                    batch = message;
                }
                Err(e) => anyhow::bail!("{}: {e}", self.transitions.topic()),
            }
        }
        summary.batches += 1;
        summary.rows += self.queue.len() as u64;
        self.sequence += 1;
        self.queue.clear();
        Ok(true)
    }
}

/// How far this worker is ahead of the learner, from the counters: env steps taken minus
/// `rollout_len` per learner iteration, both counted from the moment this worker first heard
/// the learner (a late joiner is paced from then on), or heard a new one (a learner resumed
/// from a checkpoint never received the steps its predecessor had not yet paid for).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Pacing {
    /// (learner incarnation, this worker's env steps, the learner's iteration) when the
    /// count began.
    base: Option<(u64, u64, u64)>,
    /// The learner's iteration, as its latest actor weights say.
    learner_step: u64,
}

impl Pacing {
    fn heard(&mut self, incarnation: u64, learner_step: u64, env_steps: u64) {
        match self.base {
            Some((known, _, _)) if known == incarnation => {}
            Some(_) => {
                tracing::info!(
                    "a new learner (at iteration {learner_step}): pacing counts again from here"
                );
                self.base = Some((incarnation, env_steps, learner_step));
            }
            None => self.base = Some((incarnation, env_steps, learner_step)),
        }
        self.learner_step = learner_step;
    }

    /// Env steps ahead of `rollout_len` per learner iteration (all of them before the
    /// learner is heard).
    fn lead(&self, env_steps: u64, rollout_len: u64) -> u64 {
        let (_, env0, step0) = self.base.unwrap_or((0, 0, 0));
        env_steps
            .saturating_sub(env0)
            .saturating_sub(self.learner_step.saturating_sub(step0) * rollout_len)
    }
}

/// Loads accepted weights into the explorer and notes the learner's iteration; logs the
/// first load and every 100th version (a learner publishes one per iteration).
fn accept(
    explorer: &mut Explorer,
    w: &ReceivedWeights,
    pacing: &mut Pacing,
    env_steps: u64,
    loads: &mut u64,
    topic: &str,
) {
    pacing.heard(w.incarnation, w.counters.learner_step, env_steps);
    match explorer.load(w) {
        Ok(()) => {
            if *loads == 0 || w.version.is_multiple_of(100) {
                tracing::info!(
                    "loaded actor version {} (learner step {})",
                    w.version,
                    w.counters.learner_step
                );
            } else {
                tracing::debug!("loaded actor version {}", w.version);
            }
            *loads += 1;
        }
        Err(e) => tracing::error!("{topic}: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::Pacing;

    #[test]
    fn pacing_counts_from_when_the_learner_was_heard() {
        let mut p = Pacing::default();
        assert_eq!(p.lead(30, 2), 30);
        // From the start: the learner at iteration 0 when this worker had 0 steps.
        p.heard(1, 0, 0);
        p.heard(1, 10, 30);
        assert_eq!(p.lead(30, 2), 10);
        // A late joiner: the learner at iteration 5000 when it had taken 0 steps.
        let mut late = Pacing::default();
        late.heard(1, 5000, 0);
        assert_eq!(late.lead(100, 2), 100);
        late.heard(1, 5040, 100);
        assert_eq!(late.lead(100, 2), 20);
        // A resumed learner (a new incarnation), even at the same iteration as its
        // predecessor: counting begins again.
        p.heard(2, 10, 500);
        assert_eq!(p.lead(500, 2), 0);
        p.heard(2, 12, 520);
        assert_eq!(p.lead(520, 2), 16);
    }
}
