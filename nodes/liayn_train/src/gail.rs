//! On-policy GAIL (`mode: gail`), the baseline of the paper's figure "resplotsgail": PPO
//! ([`liayn_core::ppo`]) on the reward of the same discriminator as SAM's (its sizes, spectral
//! norm, loss, input clip, and the gradient penalty as the switch `penalty.kind`), from the
//! same demonstrations (the first `demos.num`, subsampled with `demos.subsample` and
//! `demos.seed` as SAM's are), evaluated with the same protocol.
//!
//! One iteration:
//! 1. a rollout of `ppo.rollout` env steps with the Gaussian policy, on one env;
//! 2. the observation normaliser takes the rollout's states;
//! 3. `gail.d_steps` discriminator steps, each on `gail.d_batch` of the rollout's pairs
//!    (`(s, a)` raw, `a` as the env applied it: clipped to the bounds) against as many
//!    demonstration pairs drawn with replacement;
//! 4. the rewards of the rollout's pairs from the updated D (`reward.form`, minimax by
//!    default), GAE and PPO's epochs.
//!
//! Unlike SAM it keeps no replay and no absorbing states: PPO learns from the rollout it
//! just took, and a failure termination ends the return (a terminal state), a time limit
//! bootstraps from the value function. Every `eval.every` iterations the clean policy
//! (the Gaussian's mean, an actor) is evaluated; a row goes to `metrics.csv`, in the card's
//! columns plus PPO's own, and the best policy so far to `best_policy/`. The run ends at
//! `total_env_steps` or `wall_clock_hours`, with `final_policy/`. It does not checkpoint:
//! a run stopped early is run again.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use liayn_core::discriminator::DiscriminatorLearner;
use liayn_core::nets::{ActionBounds, Discriminator, DiscriminatorConfig};
use liayn_core::penalty::soft_c_validity;
use liayn_core::ppo::{gae, GaussianPolicy, PpoBatch, PpoConfig, PpoLearner, ValueFunction};
use liayn_env::Env;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::TrainConfig;
use crate::demos::{configured_source, kept_steps, mean_std};
use crate::error::{Result, TrainError};
use crate::metrics::{CsvLog, Keep};
use crate::policy::{Policy, Provenance};
use crate::trainer::run_evaluation;
use crate::worker::{act_clean, worker_seed, ObsNormalizer};

/// The columns of an on-policy GAIL run's `metrics.csv`: the card's first, then PPO's and D's.
pub const GAIL_COLUMNS: &[&str] = &[
    "iteration",
    "env_steps",
    "wall_clock_s",
    "eval_return_mean",
    "eval_return_std",
    "eval_length_mean",
    "eval_c_validity",
    "rollout_return_mean",
    "rollout_episodes",
    "reward_mean",
    "d_expert",
    "d_agent",
    "penalty",
    "penalty_grad_norm",
    "policy_loss",
    "value_loss",
    "entropy",
    "clip_fraction",
    "approx_kl",
    "policy_std_mean",
];

/// What a run ended with.
#[derive(Debug, Clone, PartialEq)]
pub struct GailSummary {
    pub iterations: u64,
    pub env_steps: u64,
    pub best_return: f64,
    pub last_return: f64,
    pub policy: PathBuf,
}

/// One rollout of the Gaussian policy.
#[derive(Default)]
struct Rollout {
    /// Raw `s_t`, `s_{t+1}`, flat.
    states: Vec<f32>,
    next_states: Vec<f32>,
    /// The sample (for the likelihood) and what the env applied (for D).
    sampled: Vec<f32>,
    applied: Vec<f32>,
    terminal: Vec<bool>,
    episode_end: Vec<bool>,
    /// Task returns of the episodes that ended in it.
    finished: Vec<f64>,
}

/// The env, the state it is in, and the return of its episode so far.
struct RolloutEnv {
    env: Env,
    s: Vec<f64>,
    episode_return: f64,
    rng: ChaCha8Rng,
}

impl RolloutEnv {
    fn rollout(&mut self, policy: &GaussianPolicy, norm: &ObsNormalizer, steps: usize) -> Result<Rollout> {
        let std = policy.std()?;
        let (low, high) = (self.env.action_low().to_vec(), self.env.action_high().to_vec());
        let mut r = Rollout::default();
        for t in 0..steps {
            let mean = act_clean(&policy.mean, norm.input(&self.s))?;
            let sample: Vec<f64> = mean
                .iter()
                .zip(&std)
                .map(|(m, sd)| m + sd * self.rng.sample::<f64, _>(StandardNormal))
                .collect();
            let applied: Vec<f64> = sample.iter().enumerate().map(|(i, a)| a.clamp(low[i], high[i])).collect();
            let step = self.env.step(&applied)?;
            self.episode_return += step.reward;
            let end = step.terminated || step.truncated || t + 1 == steps;
            r.states.extend(self.s.iter().map(|&x| x as f32));
            r.next_states.extend(step.obs.iter().map(|&x| x as f32));
            r.sampled.extend(sample.iter().map(|&x| x as f32));
            r.applied.extend(applied.iter().map(|&x| x as f32));
            r.terminal.push(step.terminated);
            // The rollout's last step ends its estimate (it bootstraps), not the episode.
            r.episode_end.push(end);
            if step.terminated || step.truncated {
                r.finished.push(self.episode_return);
                self.episode_return = 0.0;
                self.s = self.env.reset();
            } else {
                self.s = step.obs;
            }
        }
        Ok(r)
    }
}

/// The demonstrations' kept pairs, raw `(s, a)` rows as D sees them (flat), and their count.
fn expert_pairs(cfg: &TrainConfig, trajectories: &[crate::demos::DemoTrajectory], width: usize) -> Result<(Vec<f32>, usize)> {
    let expert: Vec<f32> = trajectories
        .iter()
        .enumerate()
        .flat_map(|(j, t)| {
            kept_steps(cfg.demo_seed, j, t.obs.len(), cfg.demo_subsample)
                .flat_map(move |i| t.obs[i].iter().chain(&t.actions[i]).map(|&x| x as f32))
        })
        .collect();
    let rows = expert.len() / width;
    if rows == 0 {
        return Err(TrainError::Config { key: "demos.num", problem: "the demonstrations kept no pair".into() });
    }
    Ok((expert, rows))
}

/// PPO's learner and the discriminator, as `cfg` sizes them.
fn learners(cfg: &TrainConfig, env: &Env, rng: &mut ChaCha8Rng) -> Result<(PpoLearner, DiscriminatorLearner)> {
    let (n, m) = (env.spec().obs_dim, env.spec().act_dim);
    let bounds = ActionBounds { low: env.action_low().to_vec(), high: env.action_high().to_vec() };
    let policy = GaussianPolicy::new(n, bounds, cfg.ppo_hidden.clone(), cfg.ppo_log_std_init, rng)?;
    let value = ValueFunction::new(n, cfg.ppo_hidden.clone(), rng)?;
    let ppo_cfg = PpoConfig {
        gamma: cfg.gamma,
        gae_lambda: cfg.ppo_gae_lambda,
        clip: cfg.ppo_clip,
        epochs: cfg.ppo_epochs,
        minibatch: cfg.ppo_minibatch,
        lr: cfg.ppo_lr,
        max_grad_norm: cfg.ppo_max_grad_norm,
        entropy_coef: cfg.ppo_entropy_coef,
        log_std_init: cfg.ppo_log_std_init,
    };
    let d_cfg = DiscriminatorConfig {
        input: n + m,
        hidden: cfg.d_hidden.clone(),
        slope: cfg.d_leaky_slope,
        spectral_norm: cfg.spectral_norm,
    };
    let disc = DiscriminatorLearner::new(
        Discriminator::new(d_cfg, DType::F32, &Device::Cpu, rng)?,
        cfg.d_lr,
        cfg.d_loss_config(),
        cfg.penalty_config(),
        n,
    )?
    .with_input_clip(cfg.d_input_clip)?;
    Ok((PpoLearner::new(policy, value, ppo_cfg)?, disc))
}

/// What D's steps of one rollout reported, averaged.
#[derive(Default)]
struct DiscriminatorRound {
    d_expert: f64,
    d_agent: f64,
    penalty: f64,
    penalty_grad_norm: f64,
}

/// `gail.d_steps` steps of D, each on `gail.d_batch` agent pairs of `agent` (the rollout's)
/// against as many of `expert`, drawn with replacement.
fn train_discriminator(
    disc: &mut DiscriminatorLearner,
    cfg: &TrainConfig,
    (expert, agent): (&[f32], &[f32]),
    width: usize,
    rng: &mut ChaCha8Rng,
) -> Result<DiscriminatorRound> {
    let b = cfg.gail_d_batch;
    let pick = |data: &[f32], rng: &mut ChaCha8Rng| -> Result<Tensor> {
        let total = data.len() / width;
        let rows: Vec<f32> = (0..b)
            .flat_map(|_| {
                let i = rng.random_range(0..total);
                data[i * width..(i + 1) * width].to_vec()
            })
            .collect();
        Ok(Tensor::from_vec(rows, (b, width), &Device::Cpu)?)
    };
    let mut round = DiscriminatorRound::default();
    let k = cfg.gail_d_steps as f64;
    for _ in 0..cfg.gail_d_steps {
        let (e, a) = (pick(expert, rng)?, pick(agent, rng)?);
        let step = disc.update(&e, &a, rng)?;
        round.d_expert += step.d_expert / k;
        round.d_agent += step.d_agent / k;
        round.penalty += step.penalty / k;
        round.penalty_grad_norm += step.penalty_grad_norm / k;
    }
    Ok(round)
}

/// The rollout as PPO's batch: normalised states, GAE advantages and value targets from the
/// value function, and the samples' log-likelihoods under the policy that drew them.
fn ppo_batch(ppo: &PpoLearner, norm: &ObsNormalizer, rollout: Rollout, rewards: &[f64], cfg: &TrainConfig) -> Result<PpoBatch> {
    let rows = rollout.terminal.len();
    let (n, m) = (rollout.states.len() / rows, rollout.sampled.len() / rows);
    let states = norm.normalize(&rollout.states);
    let next_states = norm.normalize(&rollout.next_states);
    let value_of = |flat: &[f32]| -> Result<Vec<f64>> {
        let t = Tensor::from_vec(flat.to_vec(), (rows, n), &Device::Cpu)?;
        Ok(ppo.value.forward(&t)?.to_dtype(DType::F64)?.to_vec1()?)
    };
    let (values, next_values) = (value_of(&states)?, value_of(&next_states)?);
    let (advantages, returns) =
        gae(rewards, &values, &next_values, &rollout.terminal, &rollout.episode_end, cfg.gamma, cfg.ppo_gae_lambda);
    let s = Tensor::from_vec(states.clone(), (rows, n), &Device::Cpu)?;
    let a = Tensor::from_vec(rollout.sampled.clone(), (rows, m), &Device::Cpu)?;
    let old_logp: Vec<f32> = ppo.policy.log_prob(&s, &a)?.detach().to_vec1()?;
    Ok(PpoBatch {
        states,
        actions: rollout.sampled,
        old_logp,
        advantages: advantages.iter().map(|&x| x as f32).collect(),
        returns: returns.iter().map(|&x| x as f32).collect(),
        state_dim: n,
        action_dim: m,
    })
}


/// Where a run is, between its iterations.
struct Progress {
    iteration: u64,
    env_steps: u64,
    evaluations: u64,
    best: f64,
    last: f64,
    /// Task returns of the training episodes since the last evaluation.
    finished: Vec<f64>,
    started: Instant,
}

/// Trains on-policy GAIL as `cfg` says into `run_dir` (which must not hold a run); `log`
/// prints a line per evaluation to stderr.
pub fn run(cfg: &TrainConfig, run_dir: &Path, log: bool) -> Result<GailSummary> {
    let csv_path = crate::run::begin_fresh_run(cfg, run_dir, "metrics.csv", ("gail", "gail"))?;
    let mut csv = CsvLog::open_with(&csv_path, GAIL_COLUMNS, GAIL_COLUMNS.len(), Keep::Nothing)?;
    let say = |line: String| {
        if log {
            eprintln!("{line}");
        }
    };
    let mut source = configured_source(cfg)?;
    let trajectories = source.trajectories(cfg.demo_count)?;
    let mut actor = RolloutEnv {
        env: Env::new(&cfg.env, worker_seed(cfg.seed, 0))?,
        s: Vec::new(),
        episode_return: 0.0,
        rng: ChaCha8Rng::seed_from_u64(worker_seed(cfg.seed, 0).wrapping_add(1)),
    };
    actor.s = actor.env.reset();
    let mut eval_env = Env::new(&cfg.env, cfg.seed)?;
    let (n, m) = (eval_env.spec().obs_dim, eval_env.spec().act_dim);
    let (expert, expert_rows) = expert_pairs(cfg, &trajectories, n + m)?;
    let mut norm = ObsNormalizer::new(n, cfg.normalize_obs, false);
    let (mut ppo, mut disc) = learners(cfg, &eval_env, &mut ChaCha8Rng::seed_from_u64(cfg.seed))?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(11));
    say(format!(
        "liayn_train: on-policy GAIL (PPO, penalty {:?}) on {} from {} ({expert_rows} expert pairs of {} demonstrations), seed {}, run dir {}",
        cfg.penalty_kind,
        cfg.env,
        source.describe(),
        trajectories.len(),
        cfg.seed,
        run_dir.display()
    ));

    let wall_limit = (cfg.wall_clock_hours > 0.0).then(|| cfg.wall_clock_hours * 3600.0);
    let mut p = Progress {
        iteration: 0,
        env_steps: 0,
        evaluations: 0,
        best: f64::NEG_INFINITY,
        last: f64::NAN,
        finished: Vec::new(),
        started: Instant::now(),
    };
    let over = |p: &Progress| {
        (cfg.total_env_steps > 0 && p.env_steps >= cfg.total_env_steps)
            || wall_limit.is_some_and(|w| p.started.elapsed().as_secs_f64() >= w)
    };
    while !over(&p) {
        let rollout = actor.rollout(&ppo.policy, &norm, cfg.ppo_rollout)?;
        let rows = rollout.terminal.len();
        p.env_steps += rows as u64;
        p.iteration += 1;
        p.finished.extend(&rollout.finished);
        norm.update(&rollout.states)?;
        let agent_pairs: Vec<f32> = (0..rows)
            .flat_map(|i| rollout.states[i * n..(i + 1) * n].iter().chain(&rollout.applied[i * m..(i + 1) * m]).copied())
            .collect();
        let round = train_discriminator(&mut disc, cfg, (&expert, &agent_pairs), n + m, &mut rng)?;
        let x = Tensor::from_vec(agent_pairs, (rows, n + m), &Device::Cpu)?;
        let rewards: Vec<f64> = disc.reward(&x, cfg.reward_form)?.to_dtype(DType::F64)?.to_vec1()?;
        let batch = ppo_batch(&ppo, &norm, rollout, &rewards, cfg)?;
        let metrics = ppo.update(&batch, &mut rng)?;
        if p.iteration.is_multiple_of(cfg.eval_every.max(1)) || over(&p) {
            let mut row = vec![p.iteration as f64, p.env_steps as f64, p.started.elapsed().as_secs_f64()];
            let mean = &ppo.policy.mean;
            let (returns, lengths) =
                run_evaluation(&mut eval_env, cfg.seed, p.evaluations, cfg.eval_episodes, |s, _| act_clean(mean, norm.input(s)))?;
            p.evaluations += 1;
            let (ret, ret_std) = mean_std(&returns);
            let len = lengths.iter().map(|&l| f64::from(l)).sum::<f64>() / lengths.len().max(1) as f64;
            // The indicator at the agent's pairs of this rollout (the last 1024 of them).
            let probed = rows.min(1024);
            let c = soft_c_validity(&disc.probe(&x.narrow(0, rows - probed, probed)?)?.grad_norm, cfg.penalty_k);
            let c_validity = c.iter().sum::<f64>() / c.len().max(1) as f64;
            let std_mean = ppo.policy.std()?.iter().sum::<f64>() / m as f64;
            row.extend([ret, ret_std, len, c_validity, mean_std(&p.finished).0, p.finished.len() as f64]);
            row.extend([rewards.iter().sum::<f64>() / rows as f64, round.d_expert, round.d_agent, round.penalty]);
            row.extend([round.penalty_grad_norm, metrics.policy_loss, metrics.value_loss, metrics.entropy]);
            row.extend([metrics.clip_fraction, metrics.approx_kl, std_mean]);
            csv.write(&row)?;
            say(format!(
                "gail it {:>5} | env steps {:>9} | eval return {ret:>9.2} +- {ret_std:>7.2} (len {len:.1}) | \
                 D(e) {:.3} D(a) {:.3} pen {:.4} C {c_validity:.3} | kl {:.4} clip {:.2} std {std_mean:.3} | {:.0} steps/s, {:.0} s",
                p.iteration,
                p.env_steps,
                round.d_expert,
                round.d_agent,
                round.penalty,
                metrics.approx_kl,
                metrics.clip_fraction,
                p.env_steps as f64 / row[2].max(1e-9),
                row[2]
            ));
            p.finished.clear();
            p.last = ret;
            if ret > p.best {
                p.best = ret;
                export(cfg, &ppo.policy, &norm, run_dir, "best_policy", p.env_steps, (ret, ret_std))?;
            }
        }
    }
    let policy = export(cfg, &ppo.policy, &norm, run_dir, "final_policy", p.env_steps, (p.last, f64::NAN))?;
    say(format!(
        "liayn_train: on-policy GAIL done: {} iterations, {} env steps, {:.0} s; best eval return {:.2}; policy {}",
        p.iteration,
        p.env_steps,
        p.started.elapsed().as_secs_f64(),
        p.best,
        policy.display()
    ));
    Ok(GailSummary { iterations: p.iteration, env_steps: p.env_steps, best_return: p.best, last_return: p.last, policy })
}

/// The clean policy (the Gaussian's mean) as a policy file in `run_dir/name`.
fn export(
    cfg: &TrainConfig,
    policy: &GaussianPolicy,
    norm: &ObsNormalizer,
    run_dir: &Path,
    name: &str,
    env_steps: u64,
    eval: (f64, f64),
) -> Result<PathBuf> {
    let file = Policy {
        env: cfg.env.clone(),
        actor: policy.mean.deep_copy()?,
        norm: norm.clone(),
        provenance: Provenance {
            source: format!("on-policy GAIL, {} at {env_steps} env steps", run_dir.display()),
            env_steps,
            eval_return: Some(eval),
        },
    };
    file.export(&run_dir.join(name))
}
