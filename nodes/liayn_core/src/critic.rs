//! The TD3 critic step with an n-step target (docs/method.md "Losses"):
//!
//! ```text
//! a'  = clip(mu'(s_{t+n}) + clip(N(0, sigma^2), -c, c), low, high)      target smoothing (TS)
//! y   = sum_{k<L} gamma^k r_{t+k} + d * min_i Q'_i(s_{t+n}, a')           clipped double Q (CD)
//! l_w = sum_i E[ huber(Q_i(s_t, a_t) - y) ]
//! ```
//!
//! `L <= n` is the length of the lookahead window and `d = gamma^L`, or 0 where the window
//! ends on a failure termination that is not wrapped in absorbing states (the replay computes
//! both, see [`crate::replay`]). Without TS, `a' = mu'(s_{t+n})`; without CD, `Q'_1` alone.
//!
//! Where `s_{t+n}` is the absorbing state (the rows flagged in
//! [`NStepBatch::bootstrap_absorbing`]), `a' = 0`, as in DAC's code: the only action ever
//! stored at `s_abs` is 0, so `Q'(s_abs, 0)` is the only value there that the critic fits.
//! Bootstrapping from `mu'(s_abs) + noise` would read a value nothing trains, and through
//! the absorbing self-loop its error grows by about `1 / (1 - gamma)`.
//!
//! `huber` is PyTorch's `smooth_l1_loss` with `beta = delta`:
//! `0.5 d^2` for `|d| <= delta`, `delta (|d| - delta / 2)` beyond.
//!
//! The TD3 code knows nothing of imitation: the rewards are in the batch.

use candle_core::{DType, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::{grads_written, member_grads, Actor, TwinCritic};
use crate::ops::{cpu_slice, member_backward, member_forward, run_pair, LayerGrads, MemberLayer, Real};
use crate::Result;

/// The critic's options; `Default` is the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriticConfig {
    /// Adam learning rate, 2.5e-4.
    pub lr: f64,
    /// Clipped double Q: the minimum of the twin targets (TD3). Off: `Q'_1` only.
    pub clipped_double_q: bool,
    /// Target policy smoothing (TD3).
    pub target_smoothing: bool,
    /// Target smoothing noise std `sigma`, 0.2 (in action units).
    pub target_noise: f64,
    /// Target smoothing noise clip `c`, 0.5.
    pub target_noise_clip: f64,
    /// `sigma` and `c` in units of each action entry's half-range
    /// ([`noise_units`](crate::noise::noise_units)); off: in action units.
    #[serde(default)]
    pub relative_noise: bool,
    /// Huber threshold `delta`, 1.
    pub huber_delta: f64,
    /// Optional gradient clipping of the critic by global norm (the paper: none).
    pub clip_norm: Option<f64>,
    /// L2 weight decay of the critic's Adam (PyTorch's `weight_decay`; the paper: 0).
    #[serde(default)]
    pub weight_decay: f64,
}

impl Default for CriticConfig {
    fn default() -> Self {
        CriticConfig {
            lr: 2.5e-4,
            clipped_double_q: true,
            target_smoothing: true,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            relative_noise: false,
            huber_delta: 1.0,
            clip_norm: None,
            weight_decay: 0.0,
        }
    }
}

impl CriticConfig {
    pub fn validate(&self) -> Result<()> {
        if !(self.lr > 0.0) {
            return Err(config_err("critic.lr", "lr > 0"));
        }
        if !(self.target_noise >= 0.0 && self.target_noise_clip >= 0.0) {
            return Err(config_err("critic.target_noise", "noise and clip >= 0"));
        }
        if !(self.huber_delta > 0.0) {
            return Err(config_err("critic.huber_delta", "delta > 0"));
        }
        if !(self.weight_decay >= 0.0) {
            return Err(config_err("critic.weight_decay", ">= 0"));
        }
        Ok(())
    }
}

/// One batch of n-step transitions, already in the networks' input space (normalised
/// states). Rewards were computed at sampling time.
#[derive(Clone, Debug)]
pub struct NStepBatch {
    /// `s_t`, `[B, n]`.
    pub obs: Tensor,
    /// `a_t`, `[B, m]`.
    pub action: Tensor,
    /// `sum_{k<L} gamma^k r_{t+k}`, `[B]`.
    pub returns: Tensor,
    /// `s_{t+L}`, `[B, n]`.
    pub bootstrap_obs: Tensor,
    /// `gamma^L`, or 0 after a non-absorbing termination, `[B]`.
    pub discount: Tensor,
    /// 1 where `s_{t+L}` is the absorbing state, else 0, `[B]` (dtype of `discount`): the
    /// target's next action is 0 there (module docs). `None`: no row is.
    pub bootstrap_absorbing: Option<Tensor>,
    /// The rows whose `s_t` is not the absorbing state (`u32` indices), the only ones the
    /// actor loss sees, as in DAC: the policy never acts in `s_abs`. `None`: every row.
    pub actor_rows: Option<Tensor>,
}

impl NStepBatch {
    /// The flags of absorbing rows, from the raw rows' flags: `obs_absorbing[i]` (`s_t`)
    /// and `bootstrap_absorbing[i]` (`s_{t+L}`).
    pub fn with_absorbing_rows(mut self, obs_absorbing: &[bool], bootstrap_absorbing: &[bool]) -> Result<Self> {
        let b = self.discount.dim(0)?;
        if obs_absorbing.len() != b || bootstrap_absorbing.len() != b {
            return Err(crate::Error::Shape {
                context: "absorbing row flags",
                expected: b.to_string(),
                got: format!("{} and {}", obs_absorbing.len(), bootstrap_absorbing.len()),
            });
        }
        let dev = self.discount.device().clone();
        let flags: Vec<f32> = bootstrap_absorbing.iter().map(|&f| f as u8 as f32).collect();
        self.bootstrap_absorbing =
            Some(Tensor::from_vec(flags, b, &dev)?.to_dtype(self.discount.dtype())?);
        let rows: Vec<u32> = (0..b as u32).filter(|&i| !obs_absorbing[i as usize]).collect();
        let n = rows.len();
        self.actor_rows = Some(Tensor::from_vec(rows, n, &dev)?);
        Ok(self)
    }

    /// The states of the actor loss: `obs` without the absorbing rows; `None` when every
    /// row is absorbing (the actor then takes no step, as in DAC).
    pub fn actor_obs(&self) -> Result<Option<Tensor>> {
        match &self.actor_rows {
            None => Ok(Some(self.obs.clone())),
            Some(rows) if rows.dim(0)? == 0 => Ok(None),
            Some(rows) if rows.dim(0)? == self.obs.dim(0)? => Ok(Some(self.obs.clone())),
            Some(rows) => Ok(Some(self.obs.index_select(rows, 0)?)),
        }
    }
}

/// `y` of the module docs, `[B]`, without a graph.
pub fn td_target<R: Rng + ?Sized>(
    batch: &NStepBatch,
    actor_target: &Actor,
    critic_target: &TwinCritic,
    cfg: &CriticConfig,
    rng: &mut R,
) -> Result<Tensor> {
    let s_n = batch.bootstrap_obs.detach();
    let mut a_n = target_action(&s_n, actor_target, cfg, rng)?;
    if let Some(abs) = &batch.bootstrap_absorbing {
        // a' = 0 at s_abs (module docs).
        let keep = abs.to_dtype(a_n.dtype())?.affine(-1.0, 1.0)?.unsqueeze(1)?;
        a_n = a_n.broadcast_mul(&keep)?;
    }
    let q_n = critic_target.forward_frozen(&s_n, &a_n)?.detach(); // [2, B]
    let q_n = if cfg.clipped_double_q {
        q_n.min(0)?
    } else {
        q_n.get(0)?
    };
    Ok((&batch.returns + batch.discount.mul(&q_n)?)?.detach())
}

/// `a'` of the module docs at the bootstrap states `s_n`: the target actor's action, with
/// TD3's clipped smoothing noise when it is on, kept inside the action bounds.
fn target_action<R: Rng + ?Sized>(
    s_n: &Tensor,
    actor_target: &Actor,
    cfg: &CriticConfig,
    rng: &mut R,
) -> Result<Tensor> {
    // Frozen forward: the target network gets no gradient, so no graph or LayerNorm
    // statistics are kept for it.
    let a_n = actor_target.forward_frozen(s_n)?.detach();
    if !cfg.target_smoothing {
        return Ok(a_n);
    }
    let c = cfg.target_noise_clip;
    let b = actor_target.bounds();
    let m = b.dim();
    let units = crate::noise::noise_units(b, cfg.relative_noise);
    // Row-major (batch, m): entry k of the flat noise belongs to action entry k % m.
    let noise: Vec<f64> = (0..a_n.elem_count())
        .map(|k| (cfg.target_noise * rng.sample::<f64, _>(StandardNormal)).clamp(-c, c) * units[k % m])
        .collect();
    let noise = Tensor::from_vec(noise, a_n.shape(), a_n.device())?.to_dtype(a_n.dtype())?;
    let low = Tensor::from_slice(&b.low, (1, m), a_n.device())?.to_dtype(a_n.dtype())?;
    let high = Tensor::from_slice(&b.high, (1, m), a_n.device())?.to_dtype(a_n.dtype())?;
    Ok((a_n + noise)?
        .broadcast_maximum(&low)?
        .broadcast_minimum(&high)?)
}

/// Element-wise Huber loss of `d` (PyTorch's `smooth_l1_loss`, `beta = delta`).
pub fn huber(d: &Tensor, delta: f64) -> Result<Tensor> {
    let ad = d.abs()?;
    let quad = ad.clamp(0.0, delta)?;
    let lin = (&ad - &quad)?;
    Ok(((quad.sqr()? * 0.5)? + (lin * delta)?)?)
}

/// Scalars from one critic loss.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CriticMetrics {
    pub loss: f64,
    pub q1_mean: f64,
    pub target_mean: f64,
    /// Gradient norm before any clipping.
    pub grad_norm: f64,
}

/// `l_w` of the module docs (a scalar with its graph to the critics) and its metrics
/// (`grad_norm` left at 0).
pub fn critic_loss(
    critic: &TwinCritic,
    batch: &NStepBatch,
    target: &Tensor,
    cfg: &CriticConfig,
) -> Result<(Tensor, CriticMetrics)> {
    let q = critic.forward(&batch.obs, &batch.action)?; // [2, B]
    let d = q.broadcast_sub(&target.unsqueeze(0)?)?;
    // Sum over the members of the mean over the batch.
    let loss = (huber(&d, cfg.huber_delta)?.mean_all()? * q.dim(0)? as f64)?;
    let f = |t: &Tensor| -> Result<f64> { Ok(t.to_dtype(DType::F64)?.to_scalar::<f64>()?) };
    let metrics = CriticMetrics {
        loss: f(&loss)?,
        q1_mean: f(&q.get(0)?.mean_all()?)?,
        target_mean: f(&target.mean_all()?)?,
        grad_norm: 0.0,
    };
    Ok((loss, metrics))
}

/// [`critic_loss`] and its gradients (aligned with the critic's [`crate::nets::ParamSet`]) in
/// one pass per critic, without candle's autograd: the forward, the Huber cotangent
/// `clamp(Q_i - y, -delta, delta) / B` and the backward of each critic run back to back on
/// one thread, the two critics side by side when two kernel threads are allowed. Same
/// kernels as the layers' own forward and backward. `None` off the CPU or for a dtype other
/// than f32/f64: the caller then takes the autograd path.
pub fn critic_gradients(
    critic: &TwinCritic,
    batch: &NStepBatch,
    target: &Tensor,
    cfg: &CriticConfig,
) -> Result<Option<(Vec<Option<Tensor>>, CriticMetrics)>> {
    let x = TwinCritic::input(&batch.obs, &batch.action)?.contiguous()?;
    if !x.device().is_cpu() {
        return Ok(None);
    }
    match x.dtype() {
        DType::F32 => critic_gradients_typed::<f32>(critic, &x, target, cfg),
        DType::F64 => critic_gradients_typed::<f64>(critic, &x, target, cfg),
        _ => Ok(None),
    }
}

fn critic_gradients_typed<T: Real>(
    critic: &TwinCritic,
    x: &Tensor,
    target: &Tensor,
    cfg: &CriticConfig,
) -> Result<Option<(Vec<Option<Tensor>>, CriticMetrics)>> {
    let (batch, inp) = x.dims2()?;
    let mlp = critic.mlp();
    let members = mlp.config().members;
    let y: Vec<T> = target.to_dtype(x.dtype())?.flatten_all()?.to_vec1::<T>()?;
    if y.len() != batch || mlp.config().output != 1 || mlp.config().input != inp {
        return Err(crate::Error::Shape {
            context: "critic_gradients",
            expected: format!("a target of {batch} and a critic of input {inp}, output 1"),
            got: format!(
                "a target of {} and a critic of input {}, output {}",
                y.len(),
                mlp.config().input,
                mlp.config().output
            ),
        });
    }
    let Some(view) = mlp.view() else {
        return Ok(None);
    };
    let (xs, xl) = x.storage_and_layout();
    let x_data: &[T] = cpu_slice(&xs, xl)?;
    let layers: Vec<Vec<MemberLayer<'_, T>>> =
        (0..members).map(|e| view.member(e)).collect::<Result<_>>()?;
    let mut bufs = view.grad_buffers::<T>();
    let delta = T::from_f64(cfg.huber_delta);
    let inv_b = T::from_f64(1.0 / batch as f64);
    // One critic: forward, Huber loss and cotangent, backward. Returns (loss, mean Q).
    let run = |layers: &[MemberLayer<'_, T>], grads: &mut [LayerGrads<'_, T>]| {
        let tape = member_forward(layers, x_data, batch);
        let (mut loss, mut q_sum) = (0.0f64, 0.0f64);
        let dq: Vec<T> = tape
            .output()
            .iter()
            .zip(&y)
            .map(|(&qi, &yi)| {
                let d = qi - yi;
                let ad = d.to_f64().abs();
                let dl = cfg.huber_delta;
                loss += if ad <= dl { 0.5 * ad * ad } else { dl * (ad - 0.5 * dl) };
                q_sum += qi.to_f64();
                // d huber / d Q = clamp(Q - y, -delta, delta), then the batch mean's 1/B.
                let g = if d > delta {
                    delta
                } else if d < T::zero() - delta {
                    T::zero() - delta
                } else {
                    d
                };
                g * inv_b
            })
            .collect();
        member_backward(layers, x_data, batch, &tape, dq, Some(grads), false);
        (loss / batch as f64, q_sum / batch as f64)
    };
    let mut results = vec![(0.0, 0.0); members];
    {
        let mut per = member_grads(&mut bufs, members);
        if members == 2 {
            let (g0, g1) = per.split_at_mut(1);
            let (r0, r1) = results.split_at_mut(1);
            let (l0, l1) = (&layers[0], &layers[1]);
            run_pair(|| r0[0] = run(l0, &mut g0[0]), || r1[0] = run(l1, &mut g1[0]));
        } else {
            for ((r, g), l) in results.iter_mut().zip(per.iter_mut()).zip(&layers) {
                *r = run(l, g);
            }
        }
    }
    // SAFETY: member_backward wrote every member's dW whole.
    unsafe { grads_written(&mut bufs) };
    let grads = view.grads_to_tensors(bufs)?;
    let metrics = CriticMetrics {
        loss: results.iter().map(|r| r.0).sum(),
        q1_mean: results[0].1,
        target_mean: y.iter().map(|v| v.to_f64()).sum::<f64>() / batch as f64,
        grad_norm: 0.0,
    };
    Ok(Some((grads, metrics)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::ActionBounds;
    use crate::testutil::*;
    use candle_core::Device;

    fn nets(seed: u64) -> (Actor, TwinCritic) {
        let mut r = rng(seed);
        let actor = Actor::new(
            3,
            ActionBounds::symmetric(2, 1.0),
            vec![8],
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let critic = TwinCritic::new(3, 2, vec![8, 8], DType::F64, &Device::Cpu, &mut r).unwrap();
        (actor, critic)
    }

    fn batch(b: usize, seed: u64) -> NStepBatch {
        let mut r = rng(seed);
        NStepBatch {
            obs: randn(&[b, 3], 1.0, &mut r),
            action: randn(&[b, 2], 0.5, &mut r),
            returns: randn(&[b], 1.0, &mut r),
            bootstrap_obs: randn(&[b, 3], 1.0, &mut r),
            discount: Tensor::new(&[0.9f64, 0.0, 0.81, 0.5][..b], &Device::Cpu).unwrap(),
            bootstrap_absorbing: None,
            actor_rows: None,
        }
    }

    #[test]
    fn target_without_smoothing_is_returns_plus_discounted_min_q() {
        let (actor, critic) = nets(1);
        let bt = batch(4, 2);
        let cfg = CriticConfig {
            target_smoothing: false,
            ..Default::default()
        };
        let y = to_vec(&td_target(&bt, &actor, &critic, &cfg, &mut rng(0)).unwrap());
        let a_n = actor.forward(&bt.bootstrap_obs).unwrap();
        let q = to_vec(&critic.forward(&bt.bootstrap_obs, &a_n).unwrap());
        let (ret, disc) = (to_vec(&bt.returns), to_vec(&bt.discount));
        for i in 0..4 {
            let want = ret[i] + disc[i] * q[i].min(q[4 + i]);
            assert!((y[i] - want).abs() < 1e-12, "{i}: {} vs {want}", y[i]);
        }
        // The terminal row (discount 0) is the return alone.
        assert!((y[1] - ret[1]).abs() < 1e-15);
        // Without CD: Q'_1.
        let cfg1 = CriticConfig {
            clipped_double_q: false,
            ..cfg
        };
        let y1 = to_vec(&td_target(&bt, &actor, &critic, &cfg1, &mut rng(0)).unwrap());
        assert!((y1[0] - (ret[0] + disc[0] * q[0])).abs() < 1e-12);
    }

    #[test]
    fn the_target_action_at_an_absorbing_bootstrap_state_is_zero_even_with_smoothing() {
        let (actor, critic) = nets(11);
        let flags = [false, true, false, true];
        let bt = batch(4, 12).with_absorbing_rows(&[true, false, false, false], &flags).unwrap();
        let y = to_vec(&td_target(&bt, &actor, &critic, &CriticConfig::default(), &mut rng(3)).unwrap());
        let zero = Tensor::zeros((4, 2), DType::F64, &Device::Cpu).unwrap();
        let q0 = to_vec(&critic.forward(&bt.bootstrap_obs, &zero).unwrap());
        let a_n = actor.forward(&bt.bootstrap_obs).unwrap();
        let q_pi = to_vec(&critic.forward(&bt.bootstrap_obs, &a_n).unwrap());
        let (ret, disc) = (to_vec(&bt.returns), to_vec(&bt.discount));
        for i in [1, 3] {
            let want = ret[i] + disc[i] * q0[i].min(q0[4 + i]);
            assert!((y[i] - want).abs() < 1e-12, "row {i}: {} vs {want}", y[i]);
        }
        // The other rows bootstrap from the (smoothed) policy action, not from 0.
        let plain0 = ret[0] + disc[0] * q0[0].min(q0[4]);
        assert!((y[0] - plain0).abs() > 1e-9, "row 0 must use mu'(s)");
        assert!((y[0] - (ret[0] + disc[0] * q_pi[0].min(q_pi[4]))).abs() < 0.5);
        // The actor sees the non-absorbing rows only, in order.
        let o = to_vec(&bt.actor_obs().unwrap().unwrap());
        assert_eq!(o, to_vec(&bt.obs)[3..].to_vec());
        let all = batch(2, 1).with_absorbing_rows(&[true, true], &[true, true]).unwrap();
        assert!(all.actor_obs().unwrap().is_none(), "no row left for the actor");
        assert!(batch(2, 1).with_absorbing_rows(&[true], &[true, true]).is_err());
    }

    #[test]
    fn target_smoothing_noise_is_clipped_and_actions_stay_in_bounds() {
        let (actor, critic) = nets(3);
        let bt = batch(4, 4);
        // Huge noise, tiny clip: the smoothed target stays within the clip's reach of the
        // unsmoothed one (Q is Lipschitz on a bounded set, so a tiny clip moves y little).
        let cfg = CriticConfig {
            target_noise: 100.0,
            target_noise_clip: 1e-6,
            ..Default::default()
        };
        let plain = CriticConfig {
            target_smoothing: false,
            ..Default::default()
        };
        let y = to_vec(&td_target(&bt, &actor, &critic, &cfg, &mut rng(5)).unwrap());
        let y0 = to_vec(&td_target(&bt, &actor, &critic, &plain, &mut rng(5)).unwrap());
        assert_close(&y, &y0, 1e-4, 0.0, "clipped noise");
        let wide = CriticConfig {
            target_noise: 0.2,
            target_noise_clip: 0.5,
            ..Default::default()
        };
        let y2 = to_vec(&td_target(&bt, &actor, &critic, &wide, &mut rng(5)).unwrap());
        assert!(
            y2.iter().zip(&y0).any(|(a, b)| (a - b).abs() > 1e-6),
            "smoothing inactive"
        );
        // Noise far beyond the bounds, no clip: every smoothed action is still inside
        // them, and some sit on a bound (the noise did push them out).
        let huge = CriticConfig {
            target_noise: 100.0,
            target_noise_clip: 1e3,
            ..Default::default()
        };
        let a = target_action(&bt.bootstrap_obs, &actor, &huge, &mut rng(6)).unwrap();
        let (low, high) = (&actor.bounds().low, &actor.bounds().high);
        let rows = a.to_dtype(DType::F64).unwrap().to_vec2::<f64>().unwrap();
        let mut on_a_bound = 0;
        for row in &rows {
            for (j, v) in row.iter().enumerate() {
                assert!(low[j] <= *v && *v <= high[j], "action {v} outside [{}, {}]", low[j], high[j]);
                on_a_bound += usize::from(*v == low[j] || *v == high[j]);
            }
        }
        assert!(on_a_bound > rows.len(), "the noise never reached a bound: {rows:?}");
    }

    #[test]
    fn relative_target_noise_is_drawn_in_each_entrys_half_range() {
        // Entry 0 spans +-10, entry 1 +-0.01: with noise.relative the clip c = 0.5 moves
        // them by at most 5 and 0.005 from the unsmoothed target action, and the first
        // entry's noise does reach past the second's reach.
        let mut r = rng(8);
        let bounds = ActionBounds { low: vec![-10.0, -0.01], high: vec![10.0, 0.01] };
        let actor = Actor::new(3, bounds, vec![8], DType::F64, &Device::Cpu, &mut r).unwrap();
        let obs = randn(&[64, 3], 1.0, &mut r);
        let cfg = CriticConfig { relative_noise: true, ..Default::default() };
        let clean = actor.forward_frozen(&obs).unwrap().to_dtype(DType::F64).unwrap().to_vec2::<f64>().unwrap();
        let noisy = target_action(&obs, &actor, &cfg, &mut rng(10)).unwrap();
        let noisy = noisy.to_dtype(DType::F64).unwrap().to_vec2::<f64>().unwrap();
        let moved: Vec<[f64; 2]> = clean.iter().zip(&noisy).map(|(c, n)| [(n[0] - c[0]).abs(), (n[1] - c[1]).abs()]).collect();
        assert!(moved.iter().all(|m| m[0] <= 5.0 + 1e-9 && m[1] <= 0.005 + 1e-12), "{moved:?}");
        assert!(moved.iter().any(|m| m[0] > 0.5), "the wide entry's noise is in its own units: {moved:?}");
        assert_eq!(crate::noise::noise_units(actor.bounds(), false), vec![1.0, 1.0]);
        assert_eq!(crate::noise::noise_units(actor.bounds(), true), vec![10.0, 0.01]);
    }

    #[test]
    fn huber_is_quadratic_then_linear() {
        let d = Tensor::new(&[-3.0f64, -1.0, -0.5, 0.0, 0.5, 2.0], &Device::Cpu).unwrap();
        let h = to_vec(&huber(&d, 1.0).unwrap());
        assert_eq!(h, vec![2.5, 0.5, 0.125, 0.0, 0.125, 1.5]);
        let h2 = to_vec(&huber(&d, 2.0).unwrap());
        assert_eq!(h2[0], 2.0 * (3.0 - 1.0));
        assert_eq!(h2[5], 2.0);
    }

    #[test]
    fn critic_loss_sums_both_members() {
        let (_, critic) = nets(6);
        let bt = batch(4, 7);
        let target = Tensor::new(&[0.5f64, -0.2, 1.0, 0.0], &Device::Cpu).unwrap();
        let (loss, m) = critic_loss(&critic, &bt, &target, &CriticConfig::default()).unwrap();
        let q = to_vec(&critic.forward(&bt.obs, &bt.action).unwrap());
        let t = to_vec(&target);
        let hub = |d: f64| {
            if d.abs() <= 1.0 {
                0.5 * d * d
            } else {
                d.abs() - 0.5
            }
        };
        let want: f64 = (0..4)
            .map(|i| hub(q[i] - t[i]) + hub(q[4 + i] - t[i]))
            .sum::<f64>()
            / 4.0;
        assert!((loss.to_scalar::<f64>().unwrap() - want).abs() < 1e-12);
        assert!((m.q1_mean - q[..4].iter().sum::<f64>() / 4.0).abs() < 1e-12);
    }

    /// The tape-free pass gives candle autograd's loss, metrics and gradients (f64, with
    /// LayerNorm, both Huber regimes in the batch), at 1 and at 2 kernel threads.
    #[test]
    fn tape_free_critic_gradients_match_autograd() {
        let (_, critic) = nets(31);
        let mut bt = batch(4, 32);
        // Targets far from Q for some rows: the linear part of the Huber loss.
        bt.returns = Tensor::new(&[3.0f64, -0.2, 0.1, -4.0], &Device::Cpu).unwrap();
        let cfg = CriticConfig::default();
        let target = (&bt.returns + 0.0).unwrap();
        let (loss, m_ref) = critic_loss(&critic, &bt, &target, &cfg).unwrap();
        let g_ref = loss.backward().unwrap();
        for threads in [1, 2] {
            let (g, m) = crate::ops::with_num_threads(threads, || {
                critic_gradients(&critic, &bt, &target, &cfg).unwrap().unwrap()
            });
            assert!((m.loss - m_ref.loss).abs() < 1e-12, "{} vs {}", m.loss, m_ref.loss);
            assert!((m.q1_mean - m_ref.q1_mean).abs() < 1e-12);
            assert!((m.target_mean - m_ref.target_mean).abs() < 1e-12);
            let vars = critic.params().vars();
            assert_eq!(g.len(), vars.len());
            for (gi, v) in g.iter().zip(vars) {
                let a = to_vec(gi.as_ref().unwrap());
                let b = to_vec(g_ref.get(v.as_tensor()).unwrap());
                assert_close(&a, &b, 1e-12, 1e-10, &format!("{threads} threads"));
            }
        }
    }
}
