//! The replay buffer: FIFO of `capacity` (100k) reward-less transitions, sampled with an
//! n-step lookahead whose rewards are computed at sampling time by a function passed in (the
//! latest discriminator), never stored (docs/method.md "Losses", "The loop").
//!
//! For a sampled index `t`, the window is `t, t+1, ..., t+L-1` with `L <= n`: it stops after
//! a transition that ends its episode, or at the newest transition stored. Then
//!
//! ```text
//! R_t = sum_{k<L} gamma^k r(s_{t+k}, a_{t+k}, s_{t+k+1})
//! s_boot = s'_{t+L-1}
//! d_t = 0 if transition t+L-1 is terminal (a failure termination without absorbing
//!       wrapping), else gamma^L
//! ```
//!
//! A time-out ends the episode but is not terminal: it bootstraps. With absorbing states
//! ([`crate::absorbing`]) a failure ends on `(s_abs, a, s_abs)`, not terminal either, so the
//! target bootstraps from the absorbing state.

use candle_core::{DType, Device, Tensor};
use rand::Rng;

use crate::critic::NStepBatch;
use crate::{Error, Result};

/// The paper's replay capacity, 100k transitions.
pub const PAPER_CAPACITY: usize = 100_000;
/// The paper's lookahead `n`, 10.
pub const PAPER_N_STEP: usize = 10;
/// The paper's discount `gamma`, 0.99 (its Hopper configs use 0.995).
pub const PAPER_GAMMA: f64 = 0.99;

/// One stored transition (owned).
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// No bootstrap from `next_obs` (failure termination, not wrapped).
    pub terminal: bool,
    /// Last transition of its episode (terminal, time-out, or the absorbing self-loop).
    pub episode_end: bool,
}

/// Rows of transitions in flat row-major arrays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransitionBatch {
    pub rows: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub next_obs: Vec<f32>,
}

impl TransitionBatch {
    /// D's input `(s, a)`, `[rows, obs_dim + act_dim]` (raw, not normalised).
    pub fn state_action(&self, device: &Device, dtype: DType) -> Result<Tensor> {
        let (o, a) = (
            self.obs.len() / self.rows.max(1),
            self.action.len() / self.rows.max(1),
        );
        let mut x = Vec::with_capacity(self.rows * (o + a));
        for (s, u) in self
            .obs
            .chunks_exact(o.max(1))
            .zip(self.action.chunks_exact(a.max(1)))
        {
            x.extend_from_slice(s);
            x.extend_from_slice(u);
        }
        Ok(Tensor::from_vec(x, (self.rows, o + a), device)?.to_dtype(dtype)?)
    }
}

/// An n-step sample in flat row-major arrays (see the module docs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NStepSample {
    pub rows: usize,
    /// `s_t`, `[B * obs_dim]`.
    pub obs: Vec<f32>,
    /// `a_t`, `[B * act_dim]`.
    pub action: Vec<f32>,
    /// `R_t`.
    pub returns: Vec<f32>,
    /// `s_boot`, `[B * obs_dim]`.
    pub bootstrap_obs: Vec<f32>,
    /// `d_t`.
    pub discount: Vec<f32>,
    /// `L` of each row.
    pub window: Vec<usize>,
}

impl NStepSample {
    /// The tensors of the agent step; `normalize` maps flat raw state rows to the networks'
    /// input space (e.g. [`crate::normalizer::RunningMeanStd::normalize_rows`]).
    pub fn to_batch(
        &self,
        normalize: &dyn Fn(&[f32]) -> Vec<f32>,
        device: &Device,
        dtype: DType,
    ) -> Result<NStepBatch> {
        let b = self.rows;
        let t = |v: Vec<f32>, cols: Option<usize>| -> Result<Tensor> {
            let t = match cols {
                Some(c) => Tensor::from_vec(v, (b, c), device)?,
                None => Tensor::from_vec(v, b, device)?,
            };
            Ok(t.to_dtype(dtype)?)
        };
        let obs = normalize(&self.obs);
        let boot = normalize(&self.bootstrap_obs);
        let (o, a) = (obs.len() / b.max(1), self.action.len() / b.max(1));
        Ok(NStepBatch {
            obs: t(obs, Some(o))?,
            action: t(self.action.clone(), Some(a))?,
            returns: t(self.returns.clone(), None)?,
            bootstrap_obs: t(boot, Some(o))?,
            discount: t(self.discount.clone(), None)?,
            bootstrap_absorbing: None,
            actor_rows: None,
        })
    }
}

/// A function from a batch of transitions to their rewards (one per row).
pub type RewardFn<'a> = dyn FnMut(&TransitionBatch) -> Result<Vec<f32>> + 'a;

/// The FIFO buffer.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    next_obs: Vec<f32>,
    terminal: Vec<bool>,
    episode_end: Vec<bool>,
    /// Next slot written.
    head: usize,
    len: usize,
}

impl ReplayBuffer {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self> {
        if capacity == 0 {
            return Err(crate::error::config_err("replay.capacity", "at least 1"));
        }
        Ok(ReplayBuffer {
            capacity,
            obs_dim,
            act_dim,
            obs: vec![0.0; capacity * obs_dim],
            action: vec![0.0; capacity * act_dim],
            next_obs: vec![0.0; capacity * obs_dim],
            terminal: vec![false; capacity],
            episode_end: vec![false; capacity],
            head: 0,
            len: 0,
        })
    }

    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Appends one transition, overwriting the oldest when full.
    pub fn push(&mut self, t: &Transition) -> Result<()> {
        let shape_err = |what: &'static str, want: usize, got: usize| Error::Shape {
            context: what,
            expected: want.to_string(),
            got: got.to_string(),
        };
        if t.obs.len() != self.obs_dim || t.next_obs.len() != self.obs_dim {
            return Err(shape_err(
                "replay obs",
                self.obs_dim,
                t.obs.len().max(t.next_obs.len()),
            ));
        }
        if t.action.len() != self.act_dim {
            return Err(shape_err("replay action", self.act_dim, t.action.len()));
        }
        let i = self.head;
        let (o, a) = (self.obs_dim, self.act_dim);
        self.obs[i * o..(i + 1) * o].copy_from_slice(&t.obs);
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(&t.next_obs);
        self.action[i * a..(i + 1) * a].copy_from_slice(&t.action);
        self.terminal[i] = t.terminal;
        self.episode_end[i] = t.episode_end;
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        Ok(())
    }

    /// How many stored transitions have a state `s` with `pred(s)`.
    pub fn count_obs(&self, pred: impl Fn(&[f32]) -> bool) -> usize {
        (0..self.len)
            .filter(|&k| {
                let i = self.slot(k);
                pred(&self.obs[i * self.obs_dim..(i + 1) * self.obs_dim])
            })
            .count()
    }

    /// The slot of the `k`-th oldest transition.
    fn slot(&self, k: usize) -> usize {
        (self.head + self.capacity - self.len + k) % self.capacity
    }

    /// The `k`-th oldest transition (0 = oldest).
    pub fn get(&self, k: usize) -> Option<Transition> {
        (k < self.len).then(|| {
            let i = self.slot(k);
            let (o, a) = (self.obs_dim, self.act_dim);
            Transition {
                obs: self.obs[i * o..(i + 1) * o].to_vec(),
                action: self.action[i * a..(i + 1) * a].to_vec(),
                next_obs: self.next_obs[i * o..(i + 1) * o].to_vec(),
                terminal: self.terminal[i],
                episode_end: self.episode_end[i],
            }
        })
    }

    fn append_rows(&self, slots: impl Iterator<Item = usize>, out: &mut TransitionBatch) {
        let (o, a) = (self.obs_dim, self.act_dim);
        for i in slots {
            out.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            out.action
                .extend_from_slice(&self.action[i * a..(i + 1) * a]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.rows += 1;
        }
    }

    /// `batch` uniform indices (ages, 0 = oldest), with replacement.
    pub fn sample_indices<R: Rng + ?Sized>(&self, batch: usize, rng: &mut R) -> Result<Vec<usize>> {
        if self.len == 0 {
            return Err(Error::NotEnoughData("empty replay buffer".into()));
        }
        Ok((0..batch).map(|_| rng.random_range(0..self.len)).collect())
    }

    /// One-step transitions at the given ages (the discriminator's agent batch).
    pub fn gather(&self, ages: &[usize]) -> TransitionBatch {
        let mut out = TransitionBatch::default();
        self.append_rows(ages.iter().map(|&k| self.slot(k)), &mut out);
        out
    }

    /// The lookahead window of the transition of age `k`: ages `k..k+L`.
    fn window(&self, k: usize, n: usize) -> usize {
        let mut l = 0;
        while l < n && k + l < self.len {
            l += 1;
            if self.episode_end[self.slot(k + l - 1)] {
                break;
            }
        }
        l
    }

    /// n-step samples at the given ages (see the module docs). `reward` is called once, on
    /// every transition of every window, in order.
    pub fn n_step(
        &self,
        ages: &[usize],
        n: usize,
        gamma: f64,
        reward: &mut RewardFn<'_>,
    ) -> Result<NStepSample> {
        if n == 0 {
            return Err(crate::error::config_err("replay.n_step", "at least 1"));
        }
        if let Some(&k) = ages.iter().find(|&&k| k >= self.len) {
            return Err(Error::NotEnoughData(format!(
                "age {k} >= {} stored",
                self.len
            )));
        }
        let windows: Vec<usize> = ages.iter().map(|&k| self.window(k, n)).collect();
        let mut all = TransitionBatch::default();
        for (&k, &l) in ages.iter().zip(&windows) {
            self.append_rows((k..k + l).map(|j| self.slot(j)), &mut all);
        }
        let r = reward(&all)?;
        if r.len() != all.rows {
            return Err(Error::Shape {
                context: "replay reward function",
                expected: all.rows.to_string(),
                got: r.len().to_string(),
            });
        }
        let o = self.obs_dim;
        let mut out = NStepSample {
            rows: ages.len(),
            window: windows.clone(),
            ..Default::default()
        };
        let mut first = TransitionBatch::default();
        self.append_rows(ages.iter().map(|&k| self.slot(k)), &mut first);
        out.obs = first.obs;
        out.action = first.action;
        let mut offset = 0;
        for (&k, &l) in ages.iter().zip(&windows) {
            let mut ret = 0.0f64;
            let mut g = 1.0f64;
            for &rk in &r[offset..offset + l] {
                ret += g * rk as f64;
                g *= gamma;
            }
            offset += l;
            let last = self.slot(k + l - 1);
            out.returns.push(ret as f32);
            out.discount
                .push(if self.terminal[last] { 0.0 } else { g as f32 });
            out.bootstrap_obs
                .extend_from_slice(&self.next_obs[last * o..(last + 1) * o]);
        }
        Ok(out)
    }

    /// [`ReplayBuffer::sample_indices`] then [`ReplayBuffer::n_step`].
    pub fn sample_n_step<R: Rng + ?Sized>(
        &self,
        batch: usize,
        n: usize,
        gamma: f64,
        reward: &mut RewardFn<'_>,
        rng: &mut R,
    ) -> Result<NStepSample> {
        let ages = self.sample_indices(batch, rng)?;
        self.n_step(&ages, n, gamma, reward)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absorbing::{wrap_transition, AbsorbingMode};
    use crate::testutil::rng;

    /// Transitions whose state is the time step, reward = obs[0] + 1 (so r_t = t + 1).
    fn reward_from_obs(b: &TransitionBatch) -> Result<Vec<f32>> {
        Ok((0..b.rows).map(|i| b.obs[i * 2] + 1.0).collect())
    }

    fn push_episode(
        buf: &mut ReplayBuffer,
        start: f32,
        len: usize,
        terminated: bool,
        mode: AbsorbingMode,
    ) {
        for t in 0..len {
            let s = start + t as f32;
            let last = t + 1 == len;
            for tr in wrap_transition(
                &[s],
                &[0.5],
                &[s + 1.0],
                last && terminated,
                last && !terminated,
                mode,
            ) {
                buf.push(&tr).unwrap();
            }
        }
    }

    #[test]
    fn n_step_return_hand_computed_with_absorbing_and_time_out() {
        let gamma = 0.5f64;
        // Episode A: states 0..4, a failure termination after state 3, absorbing wrapping on.
        // Stored: (0,1) (1,2) (2,3) (3,abs) (abs,abs, end). Episode B: states 10..12, time-out.
        let mut buf = ReplayBuffer::new(100, 2, 1).unwrap();
        push_episode(&mut buf, 0.0, 4, true, AbsorbingMode::On);
        push_episode(&mut buf, 10.0, 3, false, AbsorbingMode::On);
        assert_eq!(buf.len(), 5 + 3);
        let mut rf = reward_from_obs;
        // n = 3 from age 2 (state 2): r = 3, 4, then the absorbing step (obs [0, 1] -> r = 1).
        let s = buf.n_step(&[2], 3, gamma, &mut rf).unwrap();
        assert_eq!(s.window, vec![3]);
        assert!((s.returns[0] - (3.0 + 0.5 * 4.0 + 0.25 * 1.0)).abs() < 1e-6);
        assert_eq!(
            s.bootstrap_obs,
            vec![0.0, 1.0],
            "bootstraps from the absorbing state"
        );
        assert!(
            (s.discount[0] - 0.125).abs() < 1e-7,
            "absorbing is not terminal"
        );
        // From age 3 (state 3) with n = 10: stops at the absorbing self-loop (episode end).
        let s = buf.n_step(&[3], 10, gamma, &mut rf).unwrap();
        assert_eq!(s.window, vec![2]);
        assert!((s.returns[0] - (4.0 + 0.5 * 1.0)).abs() < 1e-6);
        // Episode B from its first state, n = 10: window stops at the time-out and
        // bootstraps from the last next state with gamma^3.
        let s = buf.n_step(&[5], 10, gamma, &mut rf).unwrap();
        assert_eq!(s.window, vec![3]);
        assert!((s.returns[0] - (11.0 + 0.5 * 12.0 + 0.25 * 13.0)).abs() < 1e-5);
        assert_eq!(s.bootstrap_obs, vec![13.0, 0.0]);
        assert!((s.discount[0] - 0.125).abs() < 1e-7);
        // The newest transition (an episode end too): a window of one.
        let s = buf.n_step(&[7], 10, gamma, &mut rf).unwrap();
        assert_eq!(s.window, vec![1]);
    }

    #[test]
    fn n_step_without_absorbing_has_zero_discount_after_termination() {
        let mut buf = ReplayBuffer::new(100, 1, 1).unwrap();
        push_episode(&mut buf, 0.0, 3, true, AbsorbingMode::Off);
        push_episode(&mut buf, 10.0, 2, false, AbsorbingMode::Off);
        let mut rf = |b: &TransitionBatch| -> Result<Vec<f32>> {
            Ok(b.obs.iter().map(|s| s + 1.0).collect())
        };
        let s = buf.n_step(&[1, 0], 10, 0.9, &mut rf).unwrap();
        assert_eq!(s.window, vec![2, 3]);
        assert!((s.returns[0] - (2.0 + 0.9 * 3.0)).abs() < 1e-6);
        assert_eq!(s.discount, vec![0.0, 0.0]);
        // Not crossing into the next episode: the time-out episode alone.
        let s = buf.n_step(&[3], 10, 0.9, &mut rf).unwrap();
        assert_eq!(s.window, vec![2]);
        assert!((s.discount[0] - 0.81).abs() < 1e-6);
        assert_eq!(s.obs, vec![10.0]);
    }

    #[test]
    fn rewards_are_recomputed_at_every_sampling() {
        let mut buf = ReplayBuffer::new(10, 1, 1).unwrap();
        push_episode(&mut buf, 0.0, 3, false, AbsorbingMode::Off);
        let mut scale = 1.0f32;
        for want in [1.0f32, 2.0] {
            let mut rf = |b: &TransitionBatch| -> Result<Vec<f32>> { Ok(vec![scale; b.rows]) };
            let s = buf.n_step(&[2], 1, 0.9, &mut rf).unwrap();
            assert_eq!(s.returns, vec![want]);
            scale = 2.0;
        }
    }

    #[test]
    fn fifo_overwrites_the_oldest() {
        let mut buf = ReplayBuffer::new(3, 1, 1).unwrap();
        for i in 0..5 {
            let t = Transition {
                obs: vec![i as f32],
                action: vec![0.0],
                next_obs: vec![0.0],
                terminal: false,
                episode_end: false,
            };
            buf.push(&t).unwrap();
        }
        assert_eq!(buf.len(), 3);
        let olds: Vec<f32> = (0..3).map(|k| buf.get(k).unwrap().obs[0]).collect();
        assert_eq!(olds, vec![2.0, 3.0, 4.0]);
        assert!(buf.get(3).is_none());
        let ages = buf.sample_indices(1000, &mut rng(1)).unwrap();
        assert!(ages.iter().all(|&k| k < 3) && (0..3).all(|k| ages.contains(&k)));
        assert_eq!(buf.gather(&[0, 2]).obs, vec![2.0, 4.0]);
        assert!(buf
            .push(&Transition {
                obs: vec![],
                action: vec![0.0],
                next_obs: vec![],
                terminal: false,
                episode_end: false
            })
            .is_err());
    }

    #[test]
    fn samples_become_tensors_for_d_and_the_agent() {
        let mut buf = ReplayBuffer::new(10, 2, 1).unwrap();
        push_episode(&mut buf, 0.0, 3, false, AbsorbingMode::On);
        let d_in = buf
            .gather(&[1, 2])
            .state_action(&Device::Cpu, DType::F64)
            .unwrap();
        assert_eq!(
            d_in.to_vec2::<f64>().unwrap(),
            vec![vec![1.0, 0.0, 0.5], vec![2.0, 0.0, 0.5]]
        );
        let mut rf = reward_from_obs;
        let s = buf.n_step(&[0, 1], 2, 0.5, &mut rf).unwrap();
        let double = |v: &[f32]| v.iter().map(|x| 2.0 * x).collect::<Vec<f32>>();
        let b = s.to_batch(&double, &Device::Cpu, DType::F32).unwrap();
        assert_eq!(b.obs.dims(), &[2, 2]);
        assert_eq!(
            b.obs.to_vec2::<f32>().unwrap(),
            vec![vec![0.0, 0.0], vec![2.0, 0.0]]
        );
        assert_eq!(b.bootstrap_obs.to_vec2::<f32>().unwrap()[0], vec![4.0, 0.0]);
        assert_eq!(
            b.returns.to_vec1::<f32>().unwrap(),
            vec![1.0 + 0.5 * 2.0, 2.0 + 0.5 * 3.0]
        );
        assert_eq!(b.discount.to_vec1::<f32>().unwrap(), vec![0.25, 0.25]);
    }
}
