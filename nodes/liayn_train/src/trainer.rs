//! Algorithm 1 (SAM), in one process with `W` rollout workers, top to bottom:
//!
//! ```text
//! every iteration:
//!   each worker: rollout_len (2) env steps with mu_{theta+eps}(s) + eta into its replay
//!   normaliser <- the observations of all workers' new steps
//!   train_steps (2) times:
//!     d_steps (1) D steps     (imitation)  agent batch: B from each worker's replay,
//!                                           expert batch: B per worker from the demos
//!     agent_steps (1) steps                 n-step batch: B from each worker's replay,
//!                                           f_psi: one regression step on the batch's
//!                                           (s, a, s') (forward_model.enabled)
//!                                           rewards r_phi computed now with the latest D,
//!                                           times PURPLE's kappa from G of f_psi (purple)
//!                                           (task_reward: the env's stored reward)
//!   every 50 iterations: adapt the parameter-noise std (mean distance over workers)
//!   every eval.every iterations: evaluate the clean mu_theta (rank 0's own env), measure the
//!                                 Lipschitz diagnostics at its pairs, log a row
//! ```
//!
//! Gradient averaging: the paper averages W per-worker gradients of mean losses over
//! batches of B. Here the W batches are concatenated into one batch of W B rows and one
//! step is taken on its mean loss. For losses that are means over the rows (critic, actor,
//! BCE, entropy, penalty) the two are the same gradient, one backward instead of W.
//! Non-linear functions of the batch differ: the PU risk's hinge, the composite gradient's
//! cosine and the gradient clipping act on the pooled batch / averaged gradient (the paper's
//! MPI code clips after averaging too, since it steps with the aggregate).

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use liayn_core::absorbing::is_absorbing;
use liayn_core::actor::DemoPairs;
use liayn_core::agent::Td3Agent;
use liayn_core::critic::NStepBatch;
use liayn_core::discriminator::DiscriminatorLearner;
use liayn_core::forward_model::{ForwardModel, ForwardModelLearner};
use liayn_core::nets::{ActionBounds, Actor, Discriminator, DiscriminatorConfig, TwinCritic};
use liayn_core::noise::AdaptiveParamNoise;
use liayn_core::purple::Purple;
use liayn_core::replay::TransitionBatch;
use liayn_core::reward::reward_from_logits;
use liayn_env::{Env, EnvSpec, TaskHandle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{Mode, TrainConfig};
use crate::demos::{mean_std, DemoSource, ExpertData};
use crate::diagnostics::{evaluation_diagnostics, DiagnosticsInputs, EvalDiagnostics};
use crate::error::{Result, TrainError};
pub use crate::evaluation::{run_evaluation, EvalRecord, EvalResult, ValueProbe};
use crate::evaluation::eval_seed;
use crate::metrics::Accumulator;
use crate::progress::Progress;
use crate::state::{Checkpointed, StateIn, StateOut};
use crate::worker::{act_clean, ObsNormalizer, Worker};

/// The whole learning state of a run.
pub struct Trainer {
    pub(crate) cfg: TrainConfig,
    /// The run's task, opened once: every env of the run (workers, evaluation) is built from it.
    pub(crate) task: TaskHandle,
    pub(crate) bounds: ActionBounds,
    pub(crate) agent: Td3Agent,
    pub(crate) disc: Option<DiscriminatorLearner>,
    pub(crate) expert: Option<ExpertData>,
    pub(crate) workers: Vec<Worker>,
    pub(crate) norm: ObsNormalizer,
    pub(crate) param_noise: AdaptiveParamNoise,
    pub(crate) learner_rng: ChaCha8Rng,
    pub(crate) eval_env: Env,
    /// Iterations, env steps and evaluations done; the warm-up; the next checkpoint.
    pub(crate) progress: Progress,
    pub(crate) last_distance: f64,
    /// The last evaluation, its diagnostics and values, and the best return.
    pub(crate) record: EvalRecord,
    pub(crate) acc: Accumulator,
    /// The forward model `f_psi` and its Adam (imitation with `forward_model.enabled`).
    pub(crate) forward_model: Option<ForwardModelLearner>,
    /// D is trained elsewhere (a discriminator trainer node) and its weights loaded into
    /// `disc`: [`Trainer::iteration`] then takes no D steps.
    pub(crate) remote_discriminator: bool,
    /// The actor is trained elsewhere (a policy trainer node) and the actor and its target
    /// loaded into `agent`: the agent steps are critic steps only.
    pub(crate) remote_actor: bool,
    /// The rollouts are a node suite's policy nodes' ([`Trainer::take_rollouts_from_nodes`]):
    /// the workers only hold the replays the nodes fill, and the parameter noise is adapted
    /// where the perturbed actors live. The configuration stays as the run's file gave it.
    pub(crate) rollouts_elsewhere: bool,
    /// PURPLE's preconditioner and its running `sigma_on` (with `purple.enabled`).
    pub(crate) purple: Option<Purple>,
}

impl Trainer {
    /// The run's configuration (with any live change applied).
    pub fn cfg(&self) -> &TrainConfig {
        &self.cfg
    }

    pub fn spec(&self) -> &'static EnvSpec {
        self.task.spec()
    }

    /// The run's task, as opened when the trainer was made.
    pub fn task(&self) -> &TaskHandle {
        &self.task
    }

    /// Iterations, env steps and evaluations done.
    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// Iterations done.
    pub fn iterations(&self) -> u64 {
        self.progress.iterations()
    }

    /// Env steps done, all workers.
    pub fn env_steps(&self) -> u64 {
        self.progress.env_steps()
    }

    /// The last evaluation, its diagnostics and values, and the best return.
    pub fn record(&self) -> &EvalRecord {
        &self.record
    }

    pub fn worker_count(&self) -> usize {
        self.workers.len()
    }

    /// Whether worker `rank`'s replay holds any transition.
    pub fn worker_has_data(&self, rank: usize) -> bool {
        self.workers.get(rank).is_some_and(|w| !w.replay.is_empty())
    }

    /// The actor, critics and their targets.
    pub fn agent(&self) -> &Td3Agent {
        &self.agent
    }

    pub fn norm(&self) -> &ObsNormalizer {
        &self.norm
    }

    /// D (imitation).
    pub fn discriminator(&self) -> Option<&DiscriminatorLearner> {
        self.disc.as_ref()
    }

    /// D, to load a discriminator trainer node's weights into.
    pub fn discriminator_mut(&mut self) -> Option<&mut DiscriminatorLearner> {
        self.disc.as_mut()
    }

    /// The mean return of the kept demonstrations (imitation).
    pub fn expert_return(&self) -> Option<f64> {
        self.expert.as_ref().map(|e| e.return_mean)
    }

    /// Wall-clock seconds of training before this process (a resumed run's).
    pub fn elapsed_before_s(&self) -> f64 {
        self.progress.elapsed_before_s()
    }

    /// The Lipschitz diagnostics of the last evaluation (imitation).
    pub fn last_diagnostics(&self) -> Option<&EvalDiagnostics> {
        self.record.diagnostics()
    }

    /// The reward and critic values of the last evaluation.
    pub fn last_values(&self) -> &ValueProbe {
        self.record.values()
    }

    /// The iterations of the warm-up (random actions, no learning), fixed at the start.
    pub fn warmup_iterations(&self) -> u64 {
        self.progress.warmup_iterations()
    }

    /// Kept demonstration pairs `(s, a)` (imitation), 0 without.
    pub fn expert_pairs(&self) -> usize {
        self.expert.as_ref().map_or(0, |e| e.rows)
    }

    /// Whether the replays store the env's task reward (task-reward mode only: in
    /// imitation no learner can read it).
    pub fn replays_hold_task_rewards(&self) -> bool {
        self.workers.iter().any(|w| w.task_rewards.is_some())
    }

    /// Whether some worker is in the middle of an episode.
    pub fn mid_episode(&self) -> bool {
        self.workers.iter().any(|w| !w.episode_actions.is_empty())
    }

    /// The forward model `f_psi` and its optimiser (with `forward_model.enabled`).
    pub fn forward_model(&self) -> Option<&ForwardModelLearner> {
        self.forward_model.as_ref()
    }

    /// PURPLE's preconditioner (with `purple.enabled`).
    pub fn purple(&self) -> Option<&Purple> {
        self.purple.as_ref()
    }

    /// Hands the rollouts to a node suite's policy nodes: from now on an iteration takes
    /// no env steps and adapts no parameter noise; [`Trainer::receive_rows`] fills the
    /// replays. The configuration, and so every checkpoint, stays as the run's file gave it.
    pub fn take_rollouts_from_nodes(&mut self) {
        self.rollouts_elsewhere = true;
    }

    /// D is trained by a discriminator trainer node, whose weights are loaded into
    /// [`Trainer::discriminator`]: iterations take no D steps.
    pub fn take_discriminator_from_node(&mut self) {
        self.remote_discriminator = true;
    }

    /// The actor is trained by a policy trainer node, whose actor and actor target are
    /// loaded into [`Trainer::agent`]: the agent steps are critic steps only.
    pub fn take_actor_from_node(&mut self) {
        self.remote_actor = true;
    }

    /// Stores transitions a policy node of worker `rank` took into that worker's replay,
    /// counts `new_env_steps` (its env steps not counted before) and updates the
    /// normaliser with the rows' non-absorbing observations.
    pub fn receive_rows(
        &mut self,
        rank: usize,
        rows: &[liayn_core::replay::Transition],
        new_env_steps: u64,
    ) -> Result<()> {
        let env_obs_dim = self.task.spec().obs_dim;
        let w = self
            .workers
            .get_mut(rank)
            .ok_or_else(|| TrainError::Config {
                key: "workers",
                problem: format!("no worker {rank} in this run"),
            })?;
        let mut seen = Vec::new();
        for row in rows {
            w.push(row, 0.0)?;
            if !is_absorbing(&row.obs) {
                seen.extend_from_slice(&row.obs[..env_obs_dim]);
            }
        }
        w.env_steps += new_env_steps;
        self.progress.add_env_steps(new_env_steps);
        self.observe_states(&seen)
    }

    /// The agent's states into the observation statistics; a warm-started run keeps its
    /// policy's (the actor was fitted to inputs standardised by them: moving them moves
    /// what the actor does, before it has learnt anything).
    fn observe_states(&mut self, env_rows: &[f32]) -> Result<()> {
        if self.cfg.actor_init.is_empty() {
            self.norm.update(env_rows)?;
        }
        Ok(())
    }

    /// Adds `rows` (a worker's transitions, absorbing-wrapped as the replays hold them: a
    /// human's, who took over a robot) to the demonstrations D trains on, as `(s, a)`
    /// pairs; how many were added. None without demonstrations (not imitation).
    pub fn add_demonstrations(&mut self, rows: &[liayn_core::replay::Transition]) -> Result<usize> {
        let Some(expert) = self.expert.as_mut() else {
            return Ok(0);
        };
        for row in rows {
            if row.obs.len() + row.action.len() != expert.width {
                return Err(TrainError::Demos(format!(
                    "a demonstration row of {} + {} values; D takes pairs of {}",
                    row.obs.len(),
                    row.action.len(),
                    expert.width
                )));
            }
        }
        for row in rows {
            expert.pairs.extend_from_slice(&row.obs);
            expert.pairs.extend_from_slice(&row.action);
        }
        expert.rows += rows.len();
        Ok(rows.len())
    }

    /// Whether a periodic checkpoint is due (every `checkpoint.every_env_steps` env steps);
    /// if so, the next one is scheduled past the current step.
    pub fn checkpoint_due(&mut self) -> bool {
        self.progress.checkpoint_due(self.cfg.checkpoint_every)
    }
}

/// `actor.init`: `actor` and `norm` take the policy's parameters and statistics; refused
/// where the policy's task, observation or actor sizes are not this run's. Two task files
/// with one `name:` are one task (a randomised version of a task, say), as for demonstrations.
fn warm_start(cfg: &TrainConfig, actor: &liayn_core::nets::Actor, norm: &mut ObsNormalizer, p: &crate::policy::Policy) -> Result<()> {
    let refuse = |problem: String| TrainError::Config { key: "actor.init", problem: format!("{}: {problem}", cfg.actor_init) };
    if p.env != cfg.env {
        let name = |env: &str| TaskHandle::open(env).map(|t| t.name());
        match (name(&p.env), name(&cfg.env)) {
            (Ok(a), Ok(b)) if a == b => {}
            (a, b) => {
                let said = |n: std::result::Result<&str, liayn_env::EnvError>| n.map_or_else(|e| e.to_string(), |n| format!("task {n}"));
                return Err(refuse(format!(
                    "its policy is of env {} ({}), this run's is {} ({})",
                    p.env,
                    said(a),
                    cfg.env,
                    said(b)
                )));
            }
        }
    }
    if (p.norm.width(), p.norm.enabled) != (norm.width(), norm.enabled) {
        return Err(refuse(format!(
            "its observations are {} wide (normalised: {}), this run's {} (normalised: {})",
            p.norm.width(),
            p.norm.enabled,
            norm.width(),
            norm.enabled
        )));
    }
    actor.params().copy_from(p.actor.params()).map_err(|_| {
        refuse(format!(
            "its actor's hidden sizes are {:?}, this run's actor.hidden {:?}",
            p.actor.mlp().config().hidden,
            cfg.actor_hidden
        ))
    })?;
    *norm = p.norm.clone();
    Ok(())
}

/// Behaviour cloning has no replay, critic or discriminator: `bc::run` trains it.
fn bc_trains_no_agent() -> TrainError {
    TrainError::Config {
        key: "mode",
        problem: "bc trains the actor alone (liayn train runs it through liayn_train::bc), not an agent".into(),
    }
}

fn gail_trains_no_sam_agent() -> TrainError {
    TrainError::Config {
        key: "mode",
        problem: "gail trains PPO (liayn train runs it through liayn_train::gail), not SAM's agent".into(),
    }
}

impl Trainer {
    /// A fresh trainer (iteration 0). `expert` is required in imitation mode.
    pub fn new(cfg: TrainConfig, expert: Option<ExpertData>) -> Result<Self> {
        Self::new_from(cfg, expert, None)
    }

    /// [`Trainer::new`] with the actor and the observation normaliser of `start` (a warm
    /// start, `actor.init`) in place of fresh ones.
    fn new_from(cfg: TrainConfig, expert: Option<ExpertData>, start: Option<&crate::policy::Policy>) -> Result<Self> {
        cfg.validate()?;
        liayn_core::ops::set_num_threads(cfg.threads);
        let task = cfg.open_task()?;
        let spec = task.spec();
        let eval_env = Env::with_task(&task, eval_seed(cfg.seed))?;
        let bounds = ActionBounds {
            low: eval_env.action_low().to_vec(),
            high: eval_env.action_high().to_vec(),
        };
        let obs_dim = cfg.obs_dim(spec.obs_dim);
        let dev = Device::Cpu;
        // Stream 0 of the base seed: the networks' initial parameters, in this order.
        let mut init_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let actor = Actor::new(
            obs_dim,
            bounds.clone(),
            cfg.actor_hidden.clone(),
            DType::F32,
            &dev,
            &mut init_rng,
        )?;
        let critic = TwinCritic::new(
            obs_dim,
            spec.act_dim,
            cfg.critic_hidden.clone(),
            DType::F32,
            &dev,
            &mut init_rng,
        )?;
        let mut norm = ObsNormalizer::new(spec.obs_dim, cfg.normalize_obs, cfg.absorbing);
        if let Some(p) = start {
            warm_start(&cfg, &actor, &mut norm, p)?;
        }
        let disc = match cfg.mode {
            Mode::BehaviourCloning => return Err(bc_trains_no_agent()),
            Mode::Gail => return Err(gail_trains_no_sam_agent()),
            Mode::Imitation => {
                let d_cfg = DiscriminatorConfig {
                    input: obs_dim + spec.act_dim,
                    hidden: cfg.d_hidden.clone(),
                    slope: cfg.d_leaky_slope,
                    spectral_norm: cfg.spectral_norm,
                };
                Some(
                    DiscriminatorLearner::new(
                        Discriminator::new(d_cfg, DType::F32, &dev, &mut init_rng)?,
                        cfg.d_lr,
                        cfg.d_loss_config(),
                        cfg.penalty_config(),
                        obs_dim,
                    )?
                    .with_input_clip(cfg.d_input_clip)?,
                )
            }
            Mode::TaskReward => None,
        };
        if cfg.mode == Mode::Imitation {
            match &expert {
                Some(e) if e.width == obs_dim + spec.act_dim => {}
                Some(e) => {
                    return Err(TrainError::Demos(format!(
                        "expert pairs have width {}, D takes {}",
                        e.width,
                        obs_dim + spec.act_dim
                    )))
                }
                None => return Err(TrainError::Demos("imitation needs demonstrations".into())),
            }
        }
        // f_psi's initial parameters come last from stream 0, so a run without the forward
        // model draws the same actor, critic and D.
        let forward_model = if cfg.uses_forward_model() {
            let fm = ForwardModel::new(
                cfg.forward_model_config(obs_dim, spec.act_dim),
                DType::F32,
                &dev,
                &mut init_rng,
            )?;
            Some(ForwardModelLearner::new(fm)?)
        } else {
            None
        };
        let purple = if cfg.uses_purple() {
            Some(Purple::new(cfg.purple_config())?)
        } else {
            None
        };
        let agent = Td3Agent::new(actor, critic, cfg.agent_config())?;
        let param_noise = AdaptiveParamNoise {
            std: cfg.param_noise_std,
            desired_distance: cfg.param_noise_distance,
            coefficient: cfg.param_noise_coefficient,
        };
        let workers = (0..cfg.workers)
            .map(|r| Worker::new(&cfg, &task, r, &agent.actor, param_noise.std))
            .collect::<Result<Vec<_>>>()?;
        let mut learner_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        learner_rng.set_stream(1);
        Ok(Trainer {
            norm,
            progress: Progress::new(&cfg),
            cfg,
            task,
            bounds,
            agent,
            disc,
            expert,
            workers,
            param_noise,
            learner_rng,
            eval_env,
            remote_discriminator: false,
            remote_actor: false,
            rollouts_elsewhere: false,
            last_distance: f64::NAN,
            record: EvalRecord::default(),
            acc: Accumulator::new(),
            forward_model,
            purple,
        })
    }

    /// A fresh trainer with its demonstrations from the configured source.
    pub fn from_config(cfg: TrainConfig) -> Result<Self> {
        Self::from_config_with(cfg, None)
    }

    /// [`Trainer::from_config`], the demonstrations from `demos` if given (e.g. a node's
    /// episodes heard on a topic) instead of the configured source; kept, subsampled and
    /// wrapped by `demos.num`, `demos.subsample` and `demos.seed` all the same.
    pub fn from_config_with(cfg: TrainConfig, demos: Option<&mut dyn DemoSource>) -> Result<Self> {
        let expert = match (cfg.mode, demos) {
            (Mode::TaskReward, _) => None,
            (Mode::BehaviourCloning, _) => return Err(bc_trains_no_agent()),
            (Mode::Gail, _) => return Err(gail_trains_no_sam_agent()),
            (Mode::Imitation, Some(src)) => Some(ExpertData::build(
                src,
                cfg.demo_count,
                cfg.demo_subsample,
                cfg.demo_seed,
                cfg.absorbing_mode(),
            )?),
            (Mode::Imitation, None) => {
                let mut src = crate::demos::configured_source(&cfg)?;
                Some(ExpertData::build(
                    src.as_mut(),
                    cfg.demo_count,
                    cfg.demo_subsample,
                    cfg.demo_seed,
                    cfg.absorbing_mode(),
                )?)
            }
        };
        let start = match cfg.actor_init.as_str() {
            "" => None,
            path => Some(crate::policy::Policy::load(std::path::Path::new(path)).map_err(|e| TrainError::Config {
                key: "actor.init",
                problem: format!("{path}: {e}"),
            })?),
        };
        Self::new_from(cfg, expert, start.as_ref())
    }

    /// One iteration of Algorithm 1 (without the evaluation).
    pub fn run_iteration(&mut self) -> Result<()> {
        let warm = self.progress.begin_iteration();
        // In a node suite the policy nodes roll out (and their batches are received into
        // the replays, see `receive_rows`): no env steps here.
        let rollout_len = if self.rollouts_elsewhere { 0 } else { self.cfg.rollout_len };
        let param_noise = self.cfg.param_noise && !self.rollouts_elsewhere;
        let mut seen = Vec::with_capacity(self.workers.len() * rollout_len * self.task.spec().obs_dim);
        let std = self.param_noise.std;
        for w in &mut self.workers {
            for _ in 0..rollout_len {
                seen.extend(w.obs.iter().map(|&x| x as f32));
                let a = w.act(&self.agent.actor, &self.norm, &self.bounds, warm)?;
                if w.step(&a)? {
                    w.episode += 1;
                    w.begin_episode(param_noise.then_some((&self.agent.actor, std)))?;
                }
            }
        }
        if !self.rollouts_elsewhere {
            self.progress.add_env_steps(self.cfg.env_steps_per_iteration());
        }
        self.observe_states(&seen)?;
        if warm {
            return Ok(());
        }
        for _ in 0..self.cfg.train_steps {
            if self.cfg.mode == Mode::Imitation && !self.remote_discriminator {
                for _ in 0..self.cfg.d_steps {
                    self.d_step()?;
                }
            }
            for _ in 0..self.cfg.agent_steps {
                self.agent_step()?;
            }
        }
        if param_noise && self.progress.iterations().is_multiple_of(self.cfg.param_noise_every) {
            let mut d = 0.0;
            for w in &mut self.workers {
                d += w.param_noise_distance(
                    &self.agent.actor,
                    self.param_noise.std,
                    &self.norm,
                    self.cfg.batch_size,
                )?;
            }
            self.last_distance = d / self.workers.len() as f64;
            self.param_noise.adapt(self.last_distance);
        }
        self.acc.add(
            "param_noise_std",
            if param_noise {
                self.param_noise.std
            } else {
                f64::NAN
            },
        );
        if !self.last_distance.is_nan() {
            self.acc.add("param_noise_distance", self.last_distance);
        }
        Ok(())
    }

    /// The discriminator's share of one iteration (a discriminator trainer node's): the
    /// `train_steps x d_steps` D steps of [`Trainer::run_iteration`] on the replays as they
    /// stand, none during the warm-up, no rollouts and no agent steps.
    pub fn discriminator_iteration(&mut self) -> Result<()> {
        if self.progress.begin_iteration() || self.cfg.mode != Mode::Imitation {
            return Ok(());
        }
        for _ in 0..self.cfg.train_steps * self.cfg.d_steps {
            self.d_step()?;
        }
        Ok(())
    }

    /// The actor's share of one iteration (a policy trainer node's, against the critic it
    /// holds): for every `update_delay`-th of the iteration's `train_steps x agent_steps`
    /// critic steps, one actor step on `B` states from each worker's replay (normalised),
    /// then the actor target's Polyak step. None in the warm-up. Returns the actor steps.
    pub fn actor_iteration(&mut self) -> Result<usize> {
        if self.progress.begin_iteration() {
            return Ok(0);
        }
        let mut steps = 0;
        for _ in 0..self.cfg.train_steps * self.cfg.agent_steps {
            self.agent.count_remote_critic_step();
            if !self.agent.actor_due() {
                if self.agent.targets_due() {
                    self.agent.polyak_actor_target()?;
                }
                continue;
            }
            let b = self.cfg.batch_size;
            let mut obs = Vec::new();
            let od = self.norm.width();
            let zero_action = self.cfg.absorbing && self.cfg.absorbing_zero_action;
            for w in self.workers.iter_mut().filter(|w| !w.replay.is_empty()) {
                let ages = w.replay.sample_indices(b, &mut w.rng)?;
                let sampled = w.replay.gather(&ages).obs;
                // As in the agent step: no actor loss on the absorbing rows.
                obs.extend(
                    sampled
                        .chunks_exact(od)
                        .filter(|s| !(zero_action && is_absorbing(s)))
                        .flatten(),
                );
            }
            if obs.is_empty() {
                self.agent.polyak_actor_target()?;
                continue;
            }
            let rows = obs.len() / od;
            let x = Tensor::from_vec(self.norm.normalize(&obs), (rows, od), &Device::Cpu)?;
            let demos = self.bc_demos()?;
            let m = self.agent.actor_update(&x, None, demos.as_ref())?;
            self.agent.polyak_actor_target()?;
            self.acc.add("actor_loss", m.loss);
            self.acc.add("actor_grad_norm", m.grad_norm);
            if let Some(l) = m.bc_loss {
                self.acc.add("actor_bc_loss", l);
            }
            steps += 1;
        }
        Ok(steps)
    }

    /// One discriminator step: `B` agent pairs from each worker's replay, `B` expert pairs
    /// per worker, pooled.
    fn d_step(&mut self) -> Result<()> {
        let (Some(disc), Some(expert)) = (self.disc.as_mut(), self.expert.as_ref()) else {
            return Ok(());
        };
        let b = self.cfg.batch_size;
        let width = expert.width;
        let (mut agent_rows, mut expert_rows) = (
            Vec::with_capacity(b * width * self.workers.len()),
            Vec::new(),
        );
        // A worker the learner has not heard from yet (left out at start, see the node
        // suite's feed) has an empty replay: it adds no rows until it sends.
        for w in self.workers.iter_mut().filter(|w| !w.replay.is_empty()) {
            let ages = w.replay.sample_indices(b, &mut w.rng)?;
            let tb = w.replay.gather(&ages);
            let (o, a) = (w.replay.obs_dim(), w.replay.act_dim());
            for i in 0..tb.rows {
                agent_rows.extend_from_slice(&tb.obs[i * o..(i + 1) * o]);
                agent_rows.extend_from_slice(&tb.action[i * a..(i + 1) * a]);
            }
            expert.sample(b, &mut w.rng, &mut expert_rows);
        }
        let n = agent_rows.len() / width;
        let agent = Tensor::from_vec(agent_rows, (n, width), &Device::Cpu)?;
        let expert = Tensor::from_vec(expert_rows, (n, width), &Device::Cpu)?;
        let m = disc.update(&expert, &agent, &mut self.learner_rng)?;
        let acc = &mut self.acc;
        acc.add("d_loss", m.loss.loss);
        acc.add("d_expert_loss", m.loss.expert_loss);
        acc.add("d_agent_loss", m.loss.agent_loss);
        acc.add("d_entropy", m.loss.entropy);
        acc.add("d_expert_accuracy", m.loss.expert_accuracy);
        acc.add("d_agent_accuracy", m.loss.agent_accuracy);
        acc.add("d_expert", m.d_expert);
        acc.add("d_agent", m.d_agent);
        acc.add("penalty", m.penalty);
        acc.add("penalty_grad_norm", m.penalty_grad_norm);
        Ok(())
    }

    /// One agent step on `B` n-step samples from each worker's replay, pooled; first the
    /// forward model's regression step on the same samples' one-step transitions.
    fn agent_step(&mut self) -> Result<()> {
        let (b, n, gamma) = (self.cfg.batch_size, self.cfg.n_step, self.cfg.gamma);
        let form = self.cfg.reward_form;
        let (mut obs, mut act, mut ret, mut boot, mut disc_v) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut reward_sum, mut reward_n) = (0.0f64, 0usize);
        // Each worker's indices from its own generator (drawn before any reward: the same
        // draws as sampling worker by worker).
        // A worker with an empty replay (not heard from yet) adds no rows.
        let all_ages = self
            .workers
            .iter_mut()
            .map(|w| (!w.replay.is_empty()).then(|| w.replay.sample_indices(b, &mut w.rng)).transpose())
            .collect::<liayn_core::Result<Vec<_>>>()?;
        // f_psi sees raw (s, a), or (forward_model.normalize_input, the reference) the
        // agent's observation statistics inside f.
        let obs_norm = (self.norm.enabled && self.cfg.fm_normalize_input).then_some(&self.norm.rms);
        if let Some(fm) = self.forward_model.as_mut() {
            let mut tb = TransitionBatch::default();
            for (w, ages) in self.workers.iter().zip(&all_ages) {
                let Some(ages) = ages else { continue };
                let t = w.replay.gather(ages);
                tb.rows += t.rows;
                tb.obs.extend(t.obs);
                tb.action.extend(t.action);
                tb.next_obs.extend(t.next_obs);
            }
            let m = fm.update_on_batch(&tb, obs_norm)?;
            self.acc.add("fm_loss", m.loss);
        }
        let fm = self.forward_model.as_ref().map(|f| &f.model);
        let (mut kappa_sum, mut kappa_n, mut kappa_min) = (0.0f64, 0usize, f64::INFINITY);
        for (w, ages) in self.workers.iter_mut().zip(all_ages) {
            let Some(ages) = ages else { continue };
            let sample = match self.disc.as_mut() {
                Some(disc) => {
                    let mut rf =
                        |tb: &liayn_core::replay::TransitionBatch| -> liayn_core::Result<Vec<f32>> {
                            let (o, a) = (
                                tb.obs.len() / tb.rows.max(1),
                                tb.action.len() / tb.rows.max(1),
                            );
                            let s = Tensor::from_slice(&tb.obs, (tb.rows, o), &Device::Cpu)?;
                            let ac = Tensor::from_slice(&tb.action, (tb.rows, a), &Device::Cpu)?;
                            let x = Tensor::cat(&[&s, &ac], 1)?;
                            let mut r = disc.reward(&x, form)?.to_vec1::<f32>()?;
                            if let (Some(p), Some(fm)) = (self.purple.as_mut(), fm) {
                                // r~ = kappa r at every (s, a) of every window.
                                let k = p.kappa_at(fm, &s, &ac, obs_norm)?;
                                kappa_sum += k.iter().sum::<f64>();
                                kappa_n += k.len();
                                kappa_min = k.iter().copied().fold(kappa_min, f64::min);
                                r = Purple::precondition(&r, &k)?;
                            }
                            reward_sum += r.iter().map(|&x| x as f64).sum::<f64>();
                            reward_n += r.len();
                            Ok(r)
                        };
                    w.replay.n_step(&ages, n, gamma, &mut rf)?
                }
                None => {
                    let (rewards, windows) = w.task_rewards_for(&ages, n)?;
                    reward_sum += rewards.iter().map(|&x| x as f64).sum::<f64>();
                    reward_n += rewards.len();
                    let mut rf =
                        |tb: &liayn_core::replay::TransitionBatch| -> liayn_core::Result<Vec<f32>> {
                            if tb.rows != rewards.len() {
                                return Err(liayn_core::Error::NotEnoughData(
                                    "task reward windows differ from the replay's".into(),
                                ));
                            }
                            Ok(rewards.clone())
                        };
                    let s = w.replay.n_step(&ages, n, gamma, &mut rf)?;
                    if s.window != windows {
                        return Err(TrainError::Config {
                            key: "n_step",
                            problem: "task reward windows differ from the replay's".into(),
                        });
                    }
                    s
                }
            };
            obs.extend(sample.obs);
            act.extend(sample.action);
            ret.extend(sample.returns);
            boot.extend(sample.bootstrap_obs);
            disc_v.extend(sample.discount);
        }
        let rows = ret.len();
        let (od, ad) = (self.norm.width(), self.task.spec().act_dim);
        let mut raw_obs = Tensor::from_slice(&obs, (rows, od), &Device::Cpu)?;
        let mut batch = NStepBatch {
            obs: Tensor::from_vec(self.norm.normalize(&obs), (rows, od), &Device::Cpu)?,
            action: Tensor::from_vec(act, (rows, ad), &Device::Cpu)?,
            returns: Tensor::from_vec(ret, rows, &Device::Cpu)?,
            bootstrap_obs: Tensor::from_vec(self.norm.normalize(&boot), (rows, od), &Device::Cpu)?,
            discount: Tensor::from_vec(disc_v, rows, &Device::Cpu)?,
            bootstrap_absorbing: None,
            actor_rows: None,
        };
        if self.cfg.absorbing && self.cfg.absorbing_zero_action {
            let flags = |v: &[f32]| v.chunks_exact(od).map(is_absorbing).collect::<Vec<bool>>();
            batch = batch.with_absorbing_rows(&flags(&obs), &flags(&boot))?;
            match &batch.actor_rows {
                // The composite gradient's reward sees the actor's rows.
                Some(r) if self.cfg.composite_gradient && r.dim(0)? < rows => raw_obs = raw_obs.index_select(r, 0)?,
                _ => {}
            }
        }
        let m = self.update_agent(&batch, &raw_obs)?;
        let acc = &mut self.acc;
        if let Some(p) = &self.purple {
            acc.add("kappa_mean", kappa_sum / kappa_n.max(1) as f64);
            acc.min("kappa_min", kappa_min);
            acc.add("purple_sigma", p.sigma());
        }
        acc.add("reward_mean", reward_sum / reward_n.max(1) as f64);
        acc.add("critic_loss", m.critic.loss);
        acc.add("q1_mean", m.critic.q1_mean);
        acc.add("td_target_mean", m.critic.target_mean);
        acc.add("critic_grad_norm", m.critic.grad_norm);
        if let Some(a) = m.actor {
            acc.add("actor_loss", a.loss);
            acc.add("actor_grad_norm", a.grad_norm);
            if let Some(c) = a.composite_cos {
                acc.add("composite_cos", c);
            }
            if let Some(l) = a.bc_loss {
                acc.add("actor_bc_loss", l);
            }
        }
        Ok(())
    }

    /// The agent's step on an n-step batch: critic, then (every `update_delay`-th) actor and
    /// the targets; with `actor.composite_gradient` the actor's gradient also goes through
    /// D's reward at `(raw_obs, mu(s))`. With a policy trainer holding the actor: the critic
    /// step, and the critic target's Polyak step where the actor step would follow.
    fn update_agent(&mut self, batch: &NStepBatch, raw_obs: &Tensor) -> Result<liayn_core::agent::AgentMetrics> {
        // The actor's warm-up (`actor.warmup_env_steps`) takes the critic's half alone, as a
        // run whose actor a policy trainer holds does.
        if self.remote_actor || self.progress.env_steps() < self.cfg.actor_warmup_env_steps {
            let critic = self.agent.critic_update(batch, &mut self.learner_rng)?;
            if self.agent.targets_due() {
                self.agent.polyak_critic_target()?;
            }
            return Ok(liayn_core::agent::AgentMetrics { critic, actor: None });
        }
        let form = self.cfg.reward_form;
        // Demonstration pairs only for the calls whose critic step the actor step follows.
        let demos = if self.agent.actor_due_after_next_critic_step() { self.bc_demos()? } else { None };
        let demos = demos.as_ref();
        Ok(match (self.cfg.composite_gradient, self.disc.as_mut()) {
            (true, Some(disc)) => {
                // D's graph to the actions stays: the composite gradient goes through it.
                let w = disc.d.weights(false)?;
                let disc = &*disc;
                let r = |a: &Tensor| -> liayn_core::Result<Tensor> {
                    let x = disc.clip_inputs(&Tensor::cat(&[raw_obs, a], 1)?)?;
                    reward_from_logits(&w.logits(&x)?, form)
                };
                self.agent.update(batch, Some(&r), demos, &mut self.learner_rng)?
            }
            _ => self.agent.update(batch, None, demos, &mut self.learner_rng)?,
        })
    }

    /// With `actor.bc_weight` > 0: `B` demonstration pairs per worker for the actor's
    /// behaviour-cloning term, the states normalised as the actor sees them and the absorbing
    /// rows left out (the actor loss leaves them out of the agent's too).
    fn bc_demos(&mut self) -> Result<Option<DemoPairs>> {
        let (true, Some(expert)) = (self.cfg.actor_bc_weight > 0.0, self.expert.as_ref()) else {
            return Ok(None);
        };
        if expert.rows == 0 {
            return Ok(None); // a learner node's demonstrations on a topic, not heard yet
        }
        let od = self.norm.width();
        let ad = expert.width - od;
        let mut rows = Vec::new();
        expert.sample(self.cfg.batch_size * self.workers.len().max(1), &mut self.learner_rng, &mut rows);
        let (mut obs, mut actions) = (Vec::new(), Vec::new());
        for row in rows.chunks_exact(expert.width) {
            let (s, a) = row.split_at(od);
            if !(self.cfg.absorbing && is_absorbing(s)) {
                obs.extend_from_slice(s);
                actions.extend_from_slice(a);
            }
        }
        let n = actions.len() / ad.max(1);
        if n == 0 {
            return Ok(None);
        }
        Ok(Some(DemoPairs {
            obs: Tensor::from_vec(self.norm.normalize(&obs), (n, od), &Device::Cpu)?,
            actions: Tensor::from_vec(actions, (n, ad), &Device::Cpu)?,
        }))
    }

    /// Evaluates the clean actor for `eval.episodes` episodes with the task reward on the
    /// evaluation env. Episode `j` of evaluation `e` starts after
    /// `reseed(mix_seed(mix_seed(seed + 1e6, e), j))`.
    pub fn evaluate(&mut self) -> Result<EvalResult> {
        let index = self.progress.begin_evaluation();
        let mut pairs = Vec::new();
        let (actor, norm, absorbing, collect) = (&self.agent.actor, &self.norm, self.cfg.absorbing, self.disc.is_some());
        let (returns, lengths) = run_evaluation(&mut self.eval_env, self.cfg.seed, index, self.cfg.eval_episodes, |s, t| {
            let a = act_clean(actor, norm.input(s))?;
            // Every 10th visited pair, for the diagnostics (the indicator on the agent's states).
            if collect && t % 10 == 0 {
                pairs.extend(s.iter().map(|&x| x as f32));
                if absorbing {
                    pairs.push(0.0);
                }
                pairs.extend(a.iter().map(|&x| x as f32));
            }
            Ok(a)
        })?;
        let lengths_f: Vec<f64> = lengths.iter().map(|&l| f64::from(l)).collect();
        let (return_mean, return_std) = mean_std(&returns);
        let values = self.value_probe(&pairs)?;
        let diagnostics = self.diagnose(pairs)?;
        let c_validity = diagnostics.as_ref().map_or(f64::NAN, |d| d.c_validity.mean);
        let r = EvalResult {
            return_mean,
            return_std,
            length_mean: mean_std(&lengths_f).0,
            c_validity,
            returns,
            lengths,
        };
        self.record.record(r.clone(), diagnostics, values);
        Ok(r)
    }

    /// What the reward and the critics say at the evaluation pairs (flat `(s, a)` rows, as
    /// [`Trainer::diagnose`] takes them) and at the absorbing pair `(s_abs, 0)`: the values a
    /// collapse into early falls moves (metrics columns `eval_reward_mean` ...
    /// `replay_absorbing_fraction`, [`ValueProbe`]).
    fn value_probe(&mut self, pairs: &[f32]) -> Result<ValueProbe> {
        let mut v = ValueProbe::default();
        let (width, m) = (self.norm.width(), self.task.spec().act_dim);
        let form = self.cfg.reward_form;
        let dev = Device::Cpu;
        let mean = |t: &Tensor| -> Result<f64> { Ok(t.to_dtype(DType::F64)?.mean_all()?.to_scalar::<f64>()?) };
        let rows = pairs.len() / (width + m);
        if rows > 0 {
            let x = Tensor::from_slice(pairs, (rows, width + m), &dev)?;
            let (s, a) = (x.narrow(1, 0, width)?, x.narrow(1, width, m)?);
            let s_raw: Vec<f32> = s.flatten_all()?.to_vec1()?;
            let s_n = Tensor::from_vec(self.norm.normalize(&s_raw), (rows, width), &dev)?;
            v.eval_q1_mean = mean(&self.agent.critic.forward_frozen(&s_n, &a)?.get(0)?)?;
            if let Some(disc) = self.disc.as_mut() {
                v.eval_reward_mean = mean(&disc.reward(&x, form)?)?;
            }
        }
        if !self.cfg.absorbing {
            return Ok(v);
        }
        let s_abs = liayn_core::absorbing::absorbing_state(self.task.spec().obs_dim);
        let s_n = Tensor::from_vec(self.norm.normalize(&s_abs), (1, width), &dev)?;
        let zero = Tensor::zeros((1, m), DType::F32, &dev)?;
        let q = self.agent.critic.forward_frozen(&s_n, &zero)?.flatten_all()?.to_vec1::<f32>()?;
        (v.q1_absorbing, v.q2_absorbing) = (f64::from(q[0]), f64::from(q[1]));
        let min_q = |q: Tensor| -> Result<f64> { Ok(f64::from(q.min(0)?.flatten_all()?.to_vec1::<f32>()?[0])) };
        v.q_target_absorbing_zero = min_q(self.agent.critic_target.forward_frozen(&s_n, &zero)?)?;
        let mu = self.agent.actor_target.forward_frozen(&s_n)?;
        v.q_target_absorbing_policy = min_q(self.agent.critic_target.forward_frozen(&s_n, &mu)?)?;
        if let Some(disc) = self.disc.as_mut() {
            let x = Tensor::cat(&[&Tensor::from_vec(s_abs, (1, width), &dev)?, &zero], 1)?;
            v.d_absorbing = mean(&liayn_core::discriminator::sigmoid(&disc.logits(&x)?)?)?;
            v.reward_absorbing = mean(&disc.reward(&x, form)?)?;
        }
        let (mut absorbing, mut stored) = (0usize, 0usize);
        for w in &self.workers {
            absorbing += w.replay.count_obs(is_absorbing);
            stored += w.replay.len();
        }
        v.replay_absorbing_fraction = absorbing as f64 / stored.max(1) as f64;
        Ok(v)
    }

    /// The Lipschitz diagnostics at the evaluation pairs (flat `(s, a)` rows), `None` without
    /// a discriminator or pairs.
    fn diagnose(&mut self, pairs: Vec<f32>) -> Result<Option<EvalDiagnostics>> {
        let (Some(disc), Some(expert)) = (self.disc.as_mut(), self.expert.as_ref()) else {
            return Ok(None);
        };
        if pairs.is_empty() {
            return Ok(None);
        }
        let (width, m) = (self.norm.width(), self.task.spec().act_dim);
        let rows = pairs.len() / (width + m);
        let x = Tensor::from_vec(pairs, (rows, width + m), &Device::Cpu)?;
        let expert = Tensor::from_slice(&expert.pairs, (expert.rows, expert.width), &Device::Cpu)?;
        // The normaliser the Jacobians go through (diagnostics.skip_constant_dims: its
        // constant dimensions left out; the actor and PURPLE's training kappa keep the real one).
        let diag_norm = if self.cfg.diag_skip_constant_dims {
            std::borrow::Cow::Owned(self.norm.rms.without_constant_dims())
        } else {
            std::borrow::Cow::Borrowed(&self.norm.rms)
        };
        let inputs = DiagnosticsInputs {
            cfg: &self.cfg,
            actor: &self.agent.actor,
            critic: &self.agent.critic,
            forward_model: self.forward_model.as_ref().map(|f| &f.model),
            purple: self.purple.as_ref(),
            obs_norm: self.norm.enabled.then_some(&*diag_norm),
            fm_obs_norm: (self.norm.enabled && self.cfg.fm_normalize_input).then_some(&*diag_norm),
            train_kappa: (self.acc.peek("kappa_mean"), self.acc.peek("kappa_min")),
        };
        let d = evaluation_diagnostics(
            &inputs,
            disc,
            &expert,
            &x.narrow(1, 0, width)?,
            &x.narrow(1, width, m)?,
        )?;
        Ok(Some(d))
    }

    /// The metrics row of the evaluation just done.
    pub(crate) fn metrics_row(&mut self, eval: &EvalResult, wall_clock_s: f64, steps_per_s: f64) -> Vec<f64> {
        let finished: Vec<(f64, usize)> = self
            .workers
            .iter_mut()
            .flat_map(|w| std::mem::take(&mut w.finished))
            .collect();
        let acc = &mut self.acc;
        acc.set("iteration", self.progress.iterations() as f64);
        acc.set("env_steps", self.progress.env_steps() as f64);
        acc.set("eval_return_mean", eval.return_mean);
        acc.set("eval_return_std", eval.return_std);
        acc.set("eval_length_mean", eval.length_mean);
        acc.set("eval_c_validity", eval.c_validity);
        acc.set("train_episodes", finished.len() as f64);
        for (r, l) in &finished {
            acc.add("train_return_mean", *r);
            acc.add("train_length_mean", *l as f64);
        }
        acc.set("wall_clock_s", wall_clock_s);
        acc.set("env_steps_per_s", steps_per_s);
        let v = self.record.values();
        for (name, x) in [
            ("eval_reward_mean", v.eval_reward_mean),
            ("eval_q1_mean", v.eval_q1_mean),
            ("eval_d_absorbing", v.d_absorbing),
            ("eval_reward_absorbing", v.reward_absorbing),
            ("eval_q1_absorbing", v.q1_absorbing),
            ("eval_q2_absorbing", v.q2_absorbing),
            ("eval_q_target_absorbing_zero", v.q_target_absorbing_zero),
            ("eval_q_target_absorbing_policy", v.q_target_absorbing_policy),
            ("replay_absorbing_fraction", v.replay_absorbing_fraction),
        ] {
            acc.set(name, x);
        }
        if let Some(d) = self.record.diagnostics() {
            let opt = |s: Option<&liayn_core::diagnostics::Stats>,
                       f: fn(&liayn_core::diagnostics::Stats) -> f64| {
                s.map_or(f64::NAN, f)
            };
            let bound = |b: Option<liayn_core::bound::BoundReport>,
                         f: fn(&liayn_core::bound::BoundReport) -> f64| {
                b.as_ref().map_or(f64::NAN, f)
            };
            for (name, v) in [
                ("eval_c_validity_min", d.c_validity.min),
                ("eval_grad_d_norm_mean", d.grad_d_norm.mean),
                ("eval_grad_d_norm_max", d.grad_d_norm.max),
                ("eval_d_expert", d.d_expert_mean),
                ("eval_d_agent", d.d_agent_mean),
                ("eval_reward_lipschitz_max", d.reward_lipschitz.max),
                ("eval_g_mean", opt(d.g.as_ref(), |s| s.mean)),
                ("eval_g_p90", d.g_p90),
                ("eval_g_max", opt(d.g.as_ref(), |s| s.max)),
                ("eval_actor_jacobian_mean", d.actor_jacobian.mean),
                ("eval_actor_jacobian_max", d.actor_jacobian.max),
                ("eval_h_mean", opt(d.h.as_ref(), |s| s.mean)),
                ("eval_h_p90", d.h_p90),
                ("eval_h_max", opt(d.h.as_ref(), |s| s.max)),
                ("eval_q_grad_norm_mean", d.q_grad_norm.mean),
                ("eval_q_grad_norm_max", d.q_grad_norm.max),
                ("eval_gamma_sq_c", bound(d.bound, |b| b.gamma_sq_c)),
                (
                    "eval_premise_holds",
                    bound(d.bound, |b| b.premise as u8 as f64),
                ),
                ("eval_q_lipschitz_bound", bound(d.bound, |b| b.bound)),
                (
                    "eval_q_lipschitz_bound_corrected",
                    bound(d.bound_corrected, |b| b.bound),
                ),
                ("eval_kappa_mean", opt(d.eval_kappa.as_ref(), |s| s.mean)),
                ("eval_kappa_min", opt(d.eval_kappa.as_ref(), |s| s.min)),
            ] {
                acc.set(name, v);
            }
        }
        acc.take()
    }

    /// Adds every part's state to a checkpoint being written ([`crate::checkpoint`]):
    /// the agent, D, the forward model, the normaliser, the workers, the progress and the
    /// evaluation record.
    pub(crate) fn save_parts(&self, out: &mut StateOut) -> Result<()> {
        self.agent.save_state(out)?;
        match &self.disc {
            Some(d) => d.save_state(out)?,
            None => out.adam_steps("discriminator", None),
        }
        match &self.forward_model {
            Some(f) => f.save_state(out)?,
            None => out.adam_steps("forward_model", None),
        }
        self.norm.save_state(out)?;
        for w in &self.workers {
            w.save_state(out)?;
        }
        self.progress.save_state(out)?;
        self.record.save_state(out)
    }

    /// Restores every part that [`Trainer::save_parts`] saved into this fresh trainer.
    pub(crate) fn load_parts(&mut self, from: &StateIn) -> Result<()> {
        self.agent.load_state(from)?;
        if let Some(d) = self.disc.as_mut() {
            d.load_state(from)?;
        }
        if let Some(f) = self.forward_model.as_mut() {
            f.load_state(from)?;
        }
        self.norm.load_state(from)?;
        for w in &mut self.workers {
            w.load_state(from)?;
        }
        self.progress.load_state(from)?;
        self.record.load_state(from)
    }

    /// Exports the clean actor and the normaliser as it is now (see [`crate::policy`]).
    pub fn export_policy(
        &self,
        dir: &Path,
        source: String,
        eval: Option<&EvalResult>,
    ) -> Result<PathBuf> {
        let policy = crate::policy::Policy {
            env: self.cfg.env.clone(),
            actor: self.agent.actor.deep_copy()?,
            norm: self.norm.clone(),
            provenance: crate::policy::Provenance {
                source: format!("{source}, iteration {}", self.progress.iterations()),
                env_steps: self.progress.env_steps(),
                eval_return: eval.map(|e| (e.return_mean, e.return_std)),
            },
        };
        policy.export(dir)
    }

}
