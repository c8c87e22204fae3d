//! One rollout worker (rank `r`): its environment, exploration noise, random generator and
//! replay buffer (the paper: each worker samples its mini-batch from its own replay).
//!
//! Seeds (documented in docs/decisions/0002-trainer.md):
//!
//! ```text
//! s_r           = seed + 1_000_000 (r + 1)        the reference implementation's formula
//! worker rng    = ChaCha8Rng::seed_from_u64(s_r)  noise, perturbations, batch indices
//! episode e     : env.reseed(mix_seed(s_r, e)) then env.reset()
//! ```
//!
//! Reseeding each episode from `(s_r, e)` makes an episode's start state a function of
//! its index alone, so a checkpoint taken mid-episode resumes exactly: the episode is
//! replayed from its reset with the actions already taken (MuJoCo is deterministic; the
//! solver's warm start comes out the same, which restoring `qpos, qvel` would not give).

use std::collections::VecDeque;

use candle_core::{DType, Device, Tensor};
use liayn_core::absorbing::{is_absorbing, wrap_transition, AbsorbingMode};
use liayn_core::nets::{ActionBounds, Actor};
use liayn_core::noise::{action_distance_in, add_action_noise, noise_units, GaussianActionNoise, OrnsteinUhlenbeck};
use liayn_core::normalizer::RunningMeanStd;
use liayn_core::replay::ReplayBuffer;
use liayn_env::Env;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ActionNoiseKind, TrainConfig};
use crate::error::{Result, TrainError};

/// `splitmix64`, the finaliser used to derive seeds.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from a base seed and an index: `splitmix64(base ^ splitmix64(index))`.
pub fn mix_seed(base: u64, index: u64) -> u64 {
    splitmix64(base ^ splitmix64(index))
}

/// The seed of worker `rank`: `seed + 1e6 (rank + 1)` (the reference implementation's).
pub fn worker_seed(seed: u64, rank: usize) -> u64 {
    seed.wrapping_add(1_000_000 * (rank as u64 + 1))
}

/// The actor's and critic's view of observations: the env part standardised by the running
/// statistics and clipped to [-5, 5], the absorbing flag (if any) passed through as is.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNormalizer {
    pub rms: RunningMeanStd,
    pub enabled: bool,
    pub absorbing: bool,
}

impl ObsNormalizer {
    pub fn new(env_obs_dim: usize, enabled: bool, absorbing: bool) -> Self {
        ObsNormalizer {
            rms: RunningMeanStd::new(env_obs_dim),
            enabled,
            absorbing,
        }
    }

    fn env_dim(&self) -> usize {
        self.rms.dim()
    }

    /// Stored width (env part plus flag).
    pub fn width(&self) -> usize {
        self.env_dim() + self.absorbing as usize
    }

    /// Adds env-sized observations (flat rows) to the statistics.
    pub fn update(&mut self, env_rows: &[f32]) -> Result<()> {
        if self.enabled && !env_rows.is_empty() {
            self.rms.update(env_rows)?;
        }
        Ok(())
    }

    /// Normalises stored-width rows (flat).
    pub fn normalize(&self, rows: &[f32]) -> Vec<f32> {
        if !self.enabled {
            return rows.to_vec();
        }
        let (d, w) = (self.env_dim(), self.width());
        let mut out = Vec::with_capacity(rows.len());
        for row in rows.chunks_exact(w) {
            out.extend(self.rms.normalize(&row[..d]));
            out.extend_from_slice(&row[d..]);
        }
        out
    }

    /// The network input for one env-sized observation: normalised, flag 0 appended.
    pub fn input(&self, env_obs: &[f64]) -> Vec<f32> {
        let mut row: Vec<f32> = env_obs.iter().map(|&x| x as f32).collect();
        if self.absorbing {
            row.push(0.0);
        }
        self.normalize(&row)
    }
}

/// Runs the actor on one network input row.
pub fn act_clean(actor: &Actor, input: Vec<f32>) -> Result<Vec<f64>> {
    let n = input.len();
    let x = Tensor::from_vec(input, (1, n), &Device::Cpu)?;
    Ok(actor
        .forward_frozen(&x)?
        .flatten_all()?
        .to_dtype(DType::F64)?
        .to_vec1::<f64>()?)
}

/// Episodes finished since the last metrics row: `(return, length)`.
pub type Finished = Vec<(f64, usize)>;

/// One rollout worker.
pub struct Worker {
    pub rank: usize,
    /// `s_r`.
    pub seed: u64,
    pub env: Env,
    pub rng: ChaCha8Rng,
    pub replay: ReplayBuffer,
    /// The task reward of each stored transition, aligned with the replay's ages; only in
    /// `task_reward` mode (in imitation the reward comes from D and the task reward is never
    /// stored where a learner could read it).
    pub task_rewards: Option<VecDeque<f32>>,
    /// `episode_end` of each stored transition, aligned with the replay's ages.
    pub episode_ends: VecDeque<bool>,
    /// The current observation (env-sized).
    pub obs: Vec<f64>,
    /// Index `e` of the current episode.
    pub episode: u64,
    /// The actions taken so far in the current episode, flat.
    pub episode_actions: Vec<f64>,
    pub episode_return: f64,
    pub env_steps: u64,
    /// The actor with this episode's parameter noise (param noise on).
    pub perturbed: Option<Actor>,
    pub ou: Option<OrnsteinUhlenbeck>,
    pub gaussian: Option<GaussianActionNoise>,
    pub finished: Finished,
    absorbing: AbsorbingMode,
    /// `absorbing_bootstrap: false`: the stored self-loop `(s_abs, 0, s_abs)` is terminal.
    absorbing_loop_terminal: bool,
    act_dim: usize,
    /// Each action entry's noise unit (`noise.relative`).
    noise_units: Vec<f64>,
}

impl Worker {
    /// A worker with an empty replay, at the start of its first episode, on an env of the
    /// run's `task`.
    pub fn new(cfg: &TrainConfig, task: &liayn_env::TaskHandle, rank: usize, actor: &Actor, param_std: f64) -> Result<Self> {
        let seed = worker_seed(cfg.seed, rank);
        let env = Env::with_task(task, seed)?;
        let spec = env.spec();
        let (act_dim, absorbing) = (spec.act_dim, cfg.absorbing_mode());
        let bounds = ActionBounds { low: env.action_low().to_vec(), high: env.action_high().to_vec() };
        let noise_units = noise_units(&bounds, cfg.noise_relative);
        let mut w = Worker {
            rank,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            replay: ReplayBuffer::new(
                cfg.replay_capacity,
                absorbing.obs_dim(spec.obs_dim),
                act_dim,
            )?,
            task_rewards: (cfg.mode == crate::config::Mode::TaskReward).then(VecDeque::new),
            episode_ends: VecDeque::new(),
            obs: Vec::new(),
            episode: 0,
            episode_actions: Vec::new(),
            episode_return: 0.0,
            env_steps: 0,
            perturbed: None,
            ou: (cfg.action_noise == ActionNoiseKind::Ou).then(|| {
                let mut ou = OrnsteinUhlenbeck::new(act_dim, cfg.action_noise_std);
                ou.theta = cfg.ou_theta;
                ou.dt = cfg.ou_dt;
                ou
            }),
            gaussian: (cfg.action_noise == ActionNoiseKind::Gaussian)
                .then(|| GaussianActionNoise::new(act_dim, cfg.action_noise_std)),
            finished: Vec::new(),
            absorbing,
            absorbing_loop_terminal: cfg.absorbing && !cfg.absorbing_bootstrap,
            act_dim,
            noise_units,
            env,
        };
        w.begin_episode(cfg.param_noise.then_some((actor, param_std)))?;
        Ok(w)
    }

    /// Resets the env for episode `self.episode`, the OU process, and draws this episode's
    /// parameter perturbation.
    pub fn begin_episode(&mut self, perturb: Option<(&Actor, f64)>) -> Result<()> {
        self.env.reseed(mix_seed(self.seed, self.episode));
        self.obs = self.env.reset();
        self.episode_actions.clear();
        self.episode_return = 0.0;
        if let Some(ou) = &mut self.ou {
            ou.reset();
        }
        self.perturbed = match perturb {
            Some((actor, std)) => Some(actor.perturbed(std, &mut self.rng)?),
            None => None,
        };
        Ok(())
    }

    /// The action for the current observation: uniform in the bounds during warm-up, else
    /// `mu_{theta + eps}(s) + eta`, clipped to the bounds.
    pub fn act(
        &mut self,
        actor: &Actor,
        norm: &ObsNormalizer,
        bounds: &ActionBounds,
        warmup: bool,
    ) -> Result<Vec<f64>> {
        if warmup {
            return Ok((0..self.act_dim)
                .map(|i| self.rng.random_range(bounds.low[i]..=bounds.high[i]))
                .collect());
        }
        let policy = self.perturbed.as_ref().unwrap_or(actor);
        let mut a = act_clean(policy, norm.input(&self.obs))?;
        add_action_noise(&mut a, self.ou.as_mut(), self.gaussian.as_ref(), &self.noise_units, bounds, &mut self.rng);
        Ok(a)
    }

    /// Steps the env with `action` and stores the (wrapped) transitions. Returns whether the
    /// episode ended; the caller then calls [`Worker::begin_episode`] after `episode += 1`.
    pub fn step(&mut self, action: &[f64]) -> Result<bool> {
        let step = self.env.step(action)?;
        self.episode_actions.extend_from_slice(action);
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let transitions = wrap_transition(
            &f(&self.obs),
            &f(action),
            &f(&step.obs),
            step.terminated,
            step.truncated,
            self.absorbing,
        );
        for (i, t) in transitions.iter().enumerate() {
            // The absorbing self-loop (i = 1) earns no task reward.
            let r = if i == 0 { step.reward as f32 } else { 0.0 };
            self.push(t, r)?;
        }
        self.obs = step.obs;
        self.episode_return += step.reward;
        self.env_steps += 1;
        let done = step.terminated || step.truncated;
        if done {
            self.finished.push((
                self.episode_return,
                self.episode_actions.len() / self.act_dim,
            ));
        }
        Ok(done)
    }

    /// Pushes one transition with its task reward (kept only in task_reward mode). With
    /// `absorbing_bootstrap: false` the absorbing self-loop is stored as terminal: its value
    /// is its one reward (gamma = 0 once `s_abs` is reached).
    pub fn push(&mut self, t: &liayn_core::replay::Transition, task_reward: f32) -> Result<()> {
        if self.absorbing_loop_terminal && is_absorbing(&t.obs) && !t.terminal {
            let t = liayn_core::replay::Transition {
                terminal: true,
                ..t.clone()
            };
            return self.push(&t, task_reward);
        }
        if self.replay.len() == self.replay.capacity() {
            self.episode_ends.pop_front();
            if let Some(r) = &mut self.task_rewards {
                r.pop_front();
            }
        }
        self.replay.push(t)?;
        self.episode_ends.push_back(t.episode_end);
        if let Some(r) = &mut self.task_rewards {
            r.push_back(task_reward);
        }
        Ok(())
    }

    /// The stored task rewards of every transition of the n-step windows at `ages`, in the
    /// order liayn_core's `ReplayBuffer::n_step` asks for them, with the window lengths.
    pub fn task_rewards_for(&self, ages: &[usize], n: usize) -> Result<(Vec<f32>, Vec<usize>)> {
        let rewards = self
            .task_rewards
            .as_ref()
            .ok_or_else(|| TrainError::Config {
                key: "mode",
                problem: "task rewards are only stored in task_reward mode".into(),
            })?;
        let len = self.episode_ends.len();
        let (mut out, mut windows) = (Vec::new(), Vec::with_capacity(ages.len()));
        for &k in ages {
            let mut l = 0;
            while l < n && k + l < len {
                l += 1;
                out.push(rewards[k + l - 1]);
                if self.episode_ends[k + l - 1] {
                    break;
                }
            }
            windows.push(l);
        }
        Ok((out, windows))
    }

    /// The action distance between a fresh perturbation of `actor` (std `std`) and `actor`
    /// itself on `batch` states of this worker's replay (normalised).
    pub fn param_noise_distance(
        &mut self,
        actor: &Actor,
        std: f64,
        norm: &ObsNormalizer,
        batch: usize,
    ) -> Result<f64> {
        let ages = self.replay.sample_indices(batch, &mut self.rng)?;
        let tb = self.replay.gather(&ages);
        let x = Tensor::from_vec(
            norm.normalize(&tb.obs),
            (tb.rows, self.replay.obs_dim()),
            &Device::Cpu,
        )?;
        let noisy = actor.perturbed(std, &mut self.rng)?;
        Ok(action_distance_in(&noisy.forward(&x)?, &actor.forward(&x)?, &self.noise_units)?)
    }

    /// Replays the current episode after a restore: reseed, reset, the saved actions. The
    /// final observation must equal `expect_obs` bit for bit.
    pub fn replay_episode(&mut self, actions: Vec<f64>, expect_obs: &[f64]) -> Result<()> {
        self.env.reseed(mix_seed(self.seed, self.episode));
        let mut obs = self.env.reset();
        for a in actions.chunks(self.act_dim) {
            obs = self.env.step(a)?.obs;
        }
        if obs
            .iter()
            .map(|x| x.to_bits())
            .ne(expect_obs.iter().map(|x| x.to_bits()))
        {
            return Err(TrainError::Checkpoint {
                path: Default::default(),
                problem: format!(
                    "worker {}: replaying episode {} did not reproduce its state",
                    self.rank, self.episode
                ),
            });
        }
        self.obs = obs;
        self.episode_actions = actions;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Mode;
    use liayn_core::nets::ActionBounds;
    use liayn_core::replay::TransitionBatch;

    /// The stored task rewards stay aligned with liayn_core's replay ages across FIFO
    /// overwrites, episode ends and absorbing transitions: each transition's reward is its
    /// own id (`obs[0]`), so the rewards handed to `n_step` must be the ids of the rows it
    /// asks about, and the windows must agree.
    #[test]
    fn task_rewards_follow_the_replay_through_overwrites() {
        let cfg = TrainConfig {
            env: "InvertedDoublePendulum".into(),
            mode: Mode::TaskReward,
            replay_capacity: 7,
            workers: 1,
            param_noise: false,
            ..TrainConfig::default()
        };
        let mut r = ChaCha8Rng::seed_from_u64(0);
        let actor = Actor::new(
            12,
            ActionBounds::symmetric(1, 1.0),
            vec![4],
            DType::F32,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let mut w = Worker::new(&cfg, &cfg.open_task().unwrap(), 0, &actor, 0.2).unwrap();
        let mut id = 0.0f32;
        // Episodes of 3, 2 (failure, wrapped into 2 + absorbing self-loop), 4 steps.
        for (len, fail) in [(3, false), (2, true), (4, false), (1, true), (3, false)] {
            for t in 0..len {
                let last = t + 1 == len;
                let s = [id; 11];
                for tr in wrap_transition(
                    &s,
                    &[0.0],
                    &s,
                    last && fail,
                    last && !fail,
                    AbsorbingMode::On,
                ) {
                    let mut tr = tr;
                    tr.obs[0] = id; // the id, also on the absorbing self-loop
                    w.push(&tr, id).unwrap();
                    id += 1.0;
                }
            }
        }
        assert_eq!(w.replay.len(), 7);
        assert_eq!(
            (w.episode_ends.len(), w.task_rewards.as_ref().unwrap().len()),
            (7, 7)
        );
        let ages: Vec<usize> = (0..7).collect();
        for n in [1, 2, 3, 10] {
            let (rewards, windows) = w.task_rewards_for(&ages, n).unwrap();
            let mut seen = Vec::new();
            let mut rf = |tb: &TransitionBatch| -> liayn_core::Result<Vec<f32>> {
                seen = (0..tb.rows).map(|i| tb.obs[i * 12]).collect();
                Ok(rewards.clone())
            };
            let s = w.replay.n_step(&ages, n, 0.5, &mut rf).unwrap();
            assert_eq!(s.window, windows, "n = {n}");
            assert_eq!(seen, rewards, "n = {n}: rewards of other transitions");
        }
    }

    #[test]
    fn without_absorbing_bootstrap_the_self_loop_is_stored_terminal_and_ends_the_target() {
        let mut r = ChaCha8Rng::seed_from_u64(0);
        let actor = Actor::new(12, ActionBounds::symmetric(1, 1.0), vec![4], DType::F32, &Device::Cpu, &mut r)
            .unwrap();
        for bootstrap in [true, false] {
            let cfg = TrainConfig {
                env: "InvertedDoublePendulum".into(),
                workers: 1,
                param_noise: false,
                absorbing_bootstrap: bootstrap,
                ..TrainConfig::default()
            };
            let mut w = Worker::new(&cfg, &cfg.open_task().unwrap(), 0, &actor, 0.2).unwrap();
            let s = [1.0f32; 11];
            // A failure after 2 steps: (s, a, s), (s, a, s_abs), (s_abs, 0, s_abs).
            for (t, fail) in [(0, false), (1, true)] {
                for tr in wrap_transition(&s, &[0.5], &s, fail, false, AbsorbingMode::On) {
                    w.push(&tr, t as f32).unwrap();
                }
            }
            let terminal: Vec<bool> = (0..3).map(|k| w.replay.get(k).unwrap().terminal).collect();
            assert_eq!(terminal, vec![false, false, !bootstrap], "bootstrap {bootstrap}");
            let mut ones = |tb: &TransitionBatch| -> liayn_core::Result<Vec<f32>> { Ok(vec![1.0; tb.rows]) };
            let n = w.replay.n_step(&[0, 2], 10, 0.5, &mut ones).unwrap();
            // From the first state: r + 0.5 r + 0.25 r_abs, then gamma^3 Q'(s_abs) or nothing.
            assert_eq!(n.returns, vec![1.75, 1.0]);
            let want = if bootstrap { vec![0.125, 0.5] } else { vec![0.0, 0.0] };
            assert_eq!(n.discount, want, "bootstrap {bootstrap}");
        }
    }
}

/// Worker `rank`'s replay (obs, action, next obs, terminal, episode end, task reward), its
/// perturbed actor, counters, generator, OU state and the episode in progress: its actions
/// in the tensors, and an entry of the manifest's `workers`, in rank order. Restoring
/// replays the episode from its reset with the saved actions, which must land on the saved
/// observation bit for bit.
impl crate::state::Checkpointed for Worker {
    fn save_state(&self, out: &mut crate::state::StateOut) -> Result<()> {
        use serde_json::json;
        let p = format!("w{}", self.rank);
        let (len, o, a) = (self.replay.len(), self.replay.obs_dim(), self.replay.act_dim());
        let (mut obs, mut act, mut next) = (
            Vec::with_capacity(len * o),
            Vec::with_capacity(len * a),
            Vec::with_capacity(len * o),
        );
        let (mut term, mut end) = (Vec::with_capacity(len), Vec::with_capacity(len));
        for k in 0..len {
            let tr = self
                .replay
                .get(k)
                .ok_or_else(|| crate::error::ckpt_err(&out.dir, "replay shorter than its length"))?;
            obs.extend(tr.obs);
            act.extend(tr.action);
            next.extend(tr.next_obs);
            term.push(tr.terminal as u8);
            end.push(tr.episode_end as u8);
        }
        let ts = &mut out.tensors;
        ts.f32(format!("{p}.replay.obs"), vec![len, o], &obs);
        ts.f32(format!("{p}.replay.action"), vec![len, a], &act);
        ts.f32(format!("{p}.replay.next_obs"), vec![len, o], &next);
        ts.u8(format!("{p}.replay.terminal"), term);
        ts.u8(format!("{p}.replay.episode_end"), end);
        if let Some(r) = &self.task_rewards {
            let r: Vec<f32> = r.iter().copied().collect();
            ts.f32(format!("{p}.replay.task_reward"), vec![r.len()], &r);
        }
        if let Some(pa) = &self.perturbed {
            ts.params(&format!("{p}.perturbed"), pa.params())?;
        }
        ts.f64(format!("{p}.episode_actions"), &self.episode_actions);
        ts.f64(format!("{p}.obs"), &self.obs);
        let ou = self.ou.as_ref().map(|ou| out.json(ou)).transpose()?;
        out.push(
            "workers",
            json!({
                "rank": self.rank,
                "episode": self.episode,
                "env_steps": self.env_steps,
                "episode_return": self.episode_return,
                "rng": crate::state::rng_json(&self.rng),
                "ou": ou,
                "finished": self.finished.iter().map(|(r, l)| json!([r, l])).collect::<Vec<_>>(),
            }),
        );
        Ok(())
    }

    fn load_state(&mut self, from: &crate::state::StateIn) -> Result<()> {
        use crate::error::ckpt_err;
        use crate::state::{from_json, get_f64, get_u64, rng_from_json};
        let (st, dir) = (from.tensors, from.dir);
        let wm = &from.manifest["workers"][self.rank];
        let p = format!("w{}", self.rank);
        let (o, a) = (self.replay.obs_dim(), self.replay.act_dim());
        let (obs, act, next) = (
            st.f32(&format!("{p}.replay.obs"))?,
            st.f32(&format!("{p}.replay.action"))?,
            st.f32(&format!("{p}.replay.next_obs"))?,
        );
        let (term, end) = (
            st.u8(&format!("{p}.replay.terminal"))?,
            st.u8(&format!("{p}.replay.episode_end"))?,
        );
        let rewards = match self.task_rewards {
            Some(_) => Some(st.f32(&format!("{p}.replay.task_reward"))?),
            None => None,
        };
        let len = term.len();
        if obs.len() != len * o || act.len() != len * a || next.len() != len * o || end.len() != len {
            return Err(ckpt_err(st.path, format!("{p}: replay arrays of inconsistent sizes")));
        }
        for k in 0..len {
            let tr = liayn_core::replay::Transition {
                obs: obs[k * o..(k + 1) * o].to_vec(),
                action: act[k * a..(k + 1) * a].to_vec(),
                next_obs: next[k * o..(k + 1) * o].to_vec(),
                terminal: term[k] != 0,
                episode_end: end[k] != 0,
            };
            self.push(&tr, rewards.as_ref().map_or(0.0, |r| r[k]))?;
        }
        if let Some(pa) = &self.perturbed {
            st.params(&format!("{p}.perturbed"), pa.params())?;
        }
        self.episode = get_u64(wm, "episode", dir)?;
        self.env_steps = get_u64(wm, "env_steps", dir)?;
        self.episode_return = get_f64(wm, "episode_return", dir)?;
        self.rng = rng_from_json(&wm["rng"], dir)?;
        if let Some(ou) = self.ou.as_mut() {
            *ou = from_json::<OrnsteinUhlenbeck>(&wm["ou"], "ou", dir)?;
        }
        self.finished = wm["finished"]
            .as_array()
            .map(|v| {
                v.iter()
                    .filter_map(|x| Some((x[0].as_f64()?, x[1].as_u64()? as usize)))
                    .collect()
            })
            .unwrap_or_default();
        let expect = st.f64(&format!("{p}.obs"))?;
        self.replay_episode(st.f64(&format!("{p}.episode_actions"))?, &expect)
            .map_err(|e| ckpt_err(dir, e.to_string()))?;
        Ok(())
    }
}
