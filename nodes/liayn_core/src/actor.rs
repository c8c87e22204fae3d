//! The deterministic policy gradient step (docs/method.md "Losses"):
//!
//! ```text
//! l_theta = -E_s[ Q_1(s, mu_theta(s)) ]           critic held constant
//! g_m     = grad_theta E[Q_1(s, mu_theta(s))]
//! ```
//!
//! taken every `update_delay` (2) critic steps, with the gradient clipped to global norm 40.
//! Option, the composite gradient: with `g_a = grad_theta E[r_phi(s, mu_theta(s))]`
//! (the reward's action gradient pulled back through the actor),
//! `g_c = g_m + max(0, cos(g_m, g_a)) g_a`: the reward's direction is added only where it
//! agrees with the critic's.
//!
//! Option, a behaviour-cloning term (TD3+BC, Fujimoto & Gu 2021), for demonstrations
//! whose actions the reward alone does not lead back to:
//!
//! ```text
//! l = -E_s[Q_1(s, mu(s))] / E_s|Q_1(s, mu(s))|  +  beta E_(s_e, a_e)[ mean_j ((mu_j(s_e) - a_e,j) / h_j)^2 ]
//! ```
//!
//! with the scale `E|Q_1|` held constant (TD3+BC's `lambda = alpha / E|Q|`, `beta = 1 / alpha`)
//! and `h` each action entry's half-range, so that `beta` means the same on every robot.

use candle_core::{DType, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::{grads_written, member_grads, Actor, TwinCritic};
use crate::ops::{cpu_slice, dot, member_backward, member_forward, run_pair, sum_sq, LayerGrads, Real};
use crate::optim::{clip_scale, global_norm, Adam};
use crate::Result;

/// The actor's options; `Default` is the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorConfig {
    /// Adam learning rate, 2.5e-4.
    pub lr: f64,
    /// Global gradient-norm clip, 40.
    pub clip_norm: f64,
    /// One actor step every `update_delay` critic steps (TD3), 2.
    pub update_delay: u64,
    /// Add the reward's gradient where it agrees with the critic's (off by default).
    pub composite_gradient: bool,
    /// `beta` of the behaviour-cloning term on demonstration pairs; 0: none (the paper).
    pub bc_weight: f64,
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            lr: 2.5e-4,
            clip_norm: 40.0,
            update_delay: 2,
            composite_gradient: false,
            bc_weight: 0.0,
        }
    }
}

impl ActorConfig {
    pub fn validate(&self) -> Result<()> {
        if !(self.lr > 0.0) {
            return Err(config_err("actor.lr", "lr > 0"));
        }
        if !(self.clip_norm > 0.0) {
            return Err(config_err("actor.clip_norm", "> 0"));
        }
        if self.update_delay == 0 {
            return Err(config_err("actor.update_delay", ">= 1"));
        }
        if !(self.bc_weight >= 0.0 && self.bc_weight.is_finite()) {
            return Err(config_err("actor.bc_weight", ">= 0 and finite"));
        }
        Ok(())
    }
}

/// Scalars from one actor step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActorMetrics {
    /// `l_theta`.
    pub loss: f64,
    /// Norm of the gradient before clipping.
    pub grad_norm: f64,
    /// `cos(g_m, g_a)` when the composite gradient is on.
    pub composite_cos: Option<f64>,
    /// The behaviour-cloning term's mean squared error (in half-ranges) when it is on.
    pub bc_loss: Option<f64>,
}

/// Demonstration pairs for the behaviour-cloning term: normalised states `[B, n]` and their
/// actions `[B, m]` (no absorbing rows).
pub struct DemoPairs {
    pub obs: Tensor,
    pub actions: Tensor,
}

/// `l_theta`: a scalar with its graph to the actor only (the critic is frozen, so none of
/// its weight gradients is computed).
pub fn actor_loss(actor: &Actor, critic: &TwinCritic, obs: &Tensor) -> Result<Tensor> {
    let a = actor.forward(obs)?;
    Ok(critic.q1_frozen(obs, &a)?.mean_all()?.neg()?)
}

/// The deterministic policy gradient of [`actor_loss`] (aligned with the actor's
/// [`crate::nets::ParamSet`]), the loss and `E|Q_1|`, without candle's autograd: actor forward,
/// squashing, `Q_1` forward, then `Q_1`'s backward to the action (no critic weight gradient)
/// and the actor's backward, on each half of the batch, the halves side by side when two
/// kernel threads are allowed. The halves' gradients are summed in the same order either
/// way. `None` off the CPU or for a dtype other than f32/f64 (the caller then takes the
/// autograd path).
pub fn policy_gradients(
    actor: &Actor,
    critic: &TwinCritic,
    obs: &Tensor,
) -> Result<Option<(Vec<Option<Tensor>>, f64, f64)>> {
    if !obs.device().is_cpu() {
        return Ok(None);
    }
    let obs = obs.contiguous()?;
    match obs.dtype() {
        DType::F32 => policy_gradients_typed::<f32>(actor, critic, &obs),
        DType::F64 => policy_gradients_typed::<f64>(actor, critic, &obs),
        _ => Ok(None),
    }
}

fn policy_gradients_typed<T: Real>(
    actor: &Actor,
    critic: &TwinCritic,
    obs: &Tensor,
) -> Result<Option<(Vec<Option<Tensor>>, f64, f64)>> {
    let (batch, n) = obs.dims2()?;
    let m = actor.bounds().dim();
    if actor.mlp().config().input != n || critic.mlp().config().input != n + m {
        return Err(crate::Error::Shape {
            context: "policy_gradients",
            expected: format!(
                "states of {} dims",
                actor.mlp().config().input
            ),
            got: format!("{n}"),
        });
    }
    let (Some(actor_view), Some(critic_view)) = (actor.mlp().view(), critic.mlp().view()) else {
        return Ok(None);
    };
    let actor_layers = actor_view.member::<T>(0)?;
    let q1_layers = critic_view.member::<T>(0)?;
    let (half, mid) = actor.squash_affine();
    let half: Vec<T> = half.flatten_all()?.to_vec1::<T>()?;
    let mid: Vec<T> = mid.flatten_all()?.to_vec1::<T>()?;
    let (os, ol) = obs.storage_and_layout();
    let s_all: &[T] = cpu_slice(&os, ol)?;
    let neg_inv_b = T::zero() - T::from_f64(1.0 / batch as f64);
    // One block of rows: its shares of the loss and of E|Q_1|, and its gradients into `grads`.
    let run = |rows: std::ops::Range<usize>, grads: &mut [LayerGrads<'_, T>]| -> (f64, f64) {
        let nb = rows.len();
        let s = &s_all[rows.start * n..rows.end * n];
        let tape = member_forward(&actor_layers, s, nb);
        // a = half * tanh(z) + mid, and Q_1's input [s, a].
        let t: Vec<T> = tape.output().iter().map(|&z| z.tanh()).collect();
        let mut xq: Vec<T> = Vec::with_capacity(nb * (n + m));
        for (sr, tr) in s.chunks_exact(n).zip(t.chunks_exact(m)) {
            xq.extend_from_slice(sr);
            xq.extend(tr.iter().zip(&half).zip(&mid).map(|((&tj, &h), &c)| h * tj + c));
        }
        let q_tape = member_forward(&q1_layers, &xq, nb);
        let loss: f64 = q_tape.output().iter().map(|q| -q.to_f64()).sum::<f64>() / batch as f64;
        let abs_q: f64 = q_tape.output().iter().map(|q| q.to_f64().abs()).sum::<f64>() / batch as f64;
        // d loss / d Q_1 = -1/B per row; Q_1 is frozen: only the gradient to its input.
        let dxq = member_backward(&q1_layers, &xq, nb, &q_tape, vec![neg_inv_b; nb], None, true)
            .expect("asked for dx");
        // d a / d z = half * (1 - tanh^2), on the action columns of Q_1's input gradient.
        let mut dz: Vec<T> = Vec::with_capacity(nb * m);
        for (dr, tr) in dxq.chunks_exact(n + m).zip(t.chunks_exact(m)) {
            dz.extend(
                dr[n..]
                    .iter()
                    .zip(tr)
                    .zip(&half)
                    .map(|((&da, &tj), &h)| da * h * (T::one() - tj * tj)),
            );
        }
        member_backward(&actor_layers, s, nb, &tape, dz, Some(grads), false);
        (loss, abs_q)
    };
    // Two blocks of rows, each with its own gradient buffers, summed after.
    let b1 = batch / 2;
    let (mut bufs_a, mut bufs_b) = (actor_view.grad_buffers::<T>(), actor_view.grad_buffers::<T>());
    let (mut loss_a, mut loss_b) = ((0.0, 0.0), (0.0, 0.0));
    {
        let mut ga = member_grads(&mut bufs_a, 1);
        let mut gb = member_grads(&mut bufs_b, 1);
        let (ga, gb) = (&mut ga[0], &mut gb[0]);
        run_pair(|| loss_a = run(0..b1, ga), || loss_b = run(b1..batch, gb));
    }
    // SAFETY: both blocks' member_backward wrote their whole dW.
    unsafe {
        grads_written(&mut bufs_a);
        grads_written(&mut bufs_b);
    }
    for ((dw_a, dp_a), (dw_b, dp_b)) in bufs_a.iter_mut().zip(&bufs_b) {
        for (u, &v) in dw_a.iter_mut().chain(dp_a.iter_mut()).zip(dw_b.iter().chain(dp_b)) {
            *u += v;
        }
    }
    let grads = actor_view.grads_to_tensors(bufs_a)?;
    Ok(Some((grads, loss_a.0 + loss_b.0, loss_a.1 + loss_b.1)))
}

/// The reward of actions for the states of the batch, `[B, m] -> [B]`, differentiable in the
/// actions (the closure captures the states in D's input space).
pub type RewardOfActions<'a> = &'a dyn Fn(&Tensor) -> Result<Tensor>;

/// The descent direction for the actor's parameters (aligned with its [`crate::nets::ParamSet`])
/// and what it was made of.
pub struct ActorGradients {
    pub grads: Vec<Option<Tensor>>,
    /// `l_theta = -E[Q_1(s, mu(s))]`, before any scaling.
    pub loss: f64,
    /// `cos(g_m, g_a)` when the composite gradient is on.
    pub composite_cos: Option<f64>,
    /// The behaviour-cloning term's error when it is on.
    pub bc_loss: Option<f64>,
}

/// `-g_m`, or `-g_c` with `reward` given and the composite gradient on; with `demos` given
/// and `bc_weight > 0`, that divided by `E|Q_1|` plus `beta` times the behaviour-cloning
/// term's gradient (the module's doc).
pub fn actor_gradients(
    actor: &Actor,
    critic: &TwinCritic,
    obs: &Tensor,
    reward: Option<RewardOfActions<'_>>,
    demos: Option<&DemoPairs>,
    cfg: &ActorConfig,
) -> Result<ActorGradients> {
    let (grads, loss, abs_q, composite_cos) = q_gradients(actor, critic, obs, reward, cfg)?;
    let (Some(demos), true) = (demos, cfg.bc_weight > 0.0) else {
        return Ok(ActorGradients { grads, loss, composite_cos, bc_loss: None });
    };
    let bc = bc_loss(actor, demos)?;
    let bc_value = bc.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    let bc_grads = bc.backward()?;
    // TD3+BC's lambda: the critic's term in units of its own scale, held constant.
    let q_scale = 1.0 / abs_q.max(1e-6);
    let grads = grads
        .into_iter()
        .zip(actor.params().vars())
        .map(|(g, v)| -> Result<Option<Tensor>> {
            let b = bc_grads.get(v.as_tensor());
            Ok(match (g, b) {
                (Some(g), Some(b)) => Some(((g * q_scale)? + (b * cfg.bc_weight)?)?),
                (Some(g), None) => Some((g * q_scale)?),
                (None, Some(b)) => Some((b * cfg.bc_weight)?),
                (None, None) => None,
            })
        })
        .collect::<Result<_>>()?;
    Ok(ActorGradients { grads, loss, composite_cos, bc_loss: Some(bc_value) })
}

/// `mean_(rows, j) ((mu_j(s_e) - a_e,j) / h_j)^2`, with its graph to the actor.
pub fn bc_loss(actor: &Actor, demos: &DemoPairs) -> Result<Tensor> {
    let (half, _) = actor.squash_affine();
    let err = (actor.forward(&demos.obs)? - &demos.actions)?.broadcast_div(half)?;
    Ok(err.sqr()?.mean_all()?)
}

/// `-g_m` or `-g_c`, the loss, `E|Q_1|` and the composite cosine.
fn q_gradients(
    actor: &Actor,
    critic: &TwinCritic,
    obs: &Tensor,
    reward: Option<RewardOfActions<'_>>,
    cfg: &ActorConfig,
) -> Result<(Vec<Option<Tensor>>, f64, f64, Option<f64>)> {
    let composite = cfg.composite_gradient && reward.is_some();
    if !composite {
        if let Some((g, loss, abs_q)) = policy_gradients(actor, critic, obs)? {
            return Ok((g, loss, abs_q, None));
        }
    }
    let q = critic.q1_frozen(obs, &actor.forward(obs)?)?;
    let loss = q.mean_all()?.neg()?;
    let abs_q = q.abs()?.mean_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    let grads = loss.backward()?;
    let vars = actor.params().vars();
    let g_m: Vec<Option<Tensor>> = vars
        .iter()
        .map(|v| grads.get(v.as_tensor()).cloned())
        .collect();
    let loss_value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    let (true, Some(reward)) = (cfg.composite_gradient, reward) else {
        return Ok((g_m, loss_value, abs_q, None));
    };
    let r = reward(&actor.forward(obs)?)?.mean_all()?.neg()?;
    let grads_r = r.backward()?;
    let g_a: Vec<Option<Tensor>> = vars
        .iter()
        .map(|v| grads_r.get(v.as_tensor()).cloned())
        .collect();
    // Both are descent directions (negated ascent ones); the cosine is the same.
    let (mut ip, mut nm, mut na) = (0.0, 0.0, 0.0);
    for (m, a) in g_m.iter().zip(&g_a) {
        if let Some(m) = m {
            nm += sum_sq(m)?;
        }
        if let Some(a) = a {
            na += sum_sq(a)?;
        }
        if let (Some(m), Some(a)) = (m, a) {
            ip += dot(m, a)?;
        }
    }
    let cos = ip / (nm.sqrt() * na.sqrt()).max(1e-12);
    let w = cos.max(0.0);
    let g_c = g_m
        .into_iter()
        .zip(g_a)
        .map(|(m, a)| -> Result<Option<Tensor>> {
            Ok(match (m, a) {
                (Some(m), Some(a)) => Some((m + (a * w)?)?),
                (Some(m), None) => Some(m),
                (None, Some(a)) => Some((a * w)?),
                (None, None) => None,
            })
        })
        .collect::<Result<_>>()?;
    Ok((g_c, loss_value, abs_q, Some(cos)))
}

/// One actor step: gradients, clipping to `clip_norm`, Adam.
pub fn actor_update(
    actor: &Actor,
    critic: &TwinCritic,
    opt: &mut Adam,
    obs: &Tensor,
    reward: Option<RewardOfActions<'_>>,
    demos: Option<&DemoPairs>,
    cfg: &ActorConfig,
) -> Result<ActorMetrics> {
    let g = actor_gradients(actor, critic, obs, reward, demos, cfg)?;
    let grad_norm = global_norm(&g.grads)?;
    opt.step_with(&g.grads, clip_scale(grad_norm, cfg.clip_norm))?;
    Ok(ActorMetrics {
        loss: g.loss,
        grad_norm,
        composite_cos: g.composite_cos,
        bc_loss: g.bc_loss,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::ActionBounds;
    use crate::optim::AdamConfig;
    use crate::testutil::*;
    use candle_core::Device;

    fn nets(seed: u64) -> (Actor, TwinCritic) {
        let mut r = rng(seed);
        let actor = Actor::new(
            3,
            ActionBounds::symmetric(2, 1.0),
            vec![6, 5],
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        // Larger last layer so tanh is not in its linear regime only.
        let last = &actor.params().vars()[4];
        last.set(&(last.as_tensor() * 100.0).unwrap()).unwrap();
        let critic = TwinCritic::new(3, 2, vec![7, 6], DType::F64, &Device::Cpu, &mut r).unwrap();
        (actor, critic)
    }

    /// The deterministic policy gradient (through the fused LayerNorm layers of both nets and
    /// the tanh squashing) against central differences of l_theta over every actor parameter.
    #[test]
    fn policy_gradient_matches_finite_differences() {
        let (actor, critic) = nets(1);
        let obs = randn(&[5, 3], 1.0, &mut rng(2));
        let cfg = ActorConfig::default();
        let ActorGradients { grads: g, composite_cos: cos, bc_loss, .. } =
            actor_gradients(&actor, &critic, &obs, None, None, &cfg).unwrap();
        assert!(cos.is_none() && bc_loss.is_none());
        for (i, v) in actor.params().vars().iter().enumerate() {
            let fd = finite_diff(v, 1e-6, || {
                actor_loss(&actor, &critic, &obs)
                    .unwrap()
                    .to_scalar::<f64>()
                    .unwrap()
            });
            let an = to_vec(g[i].as_ref().unwrap());
            assert!(
                an.iter().any(|x| x.abs() > 1e-6),
                "param {i}: zero gradient"
            );
            assert_close(&an, &fd, 1e-6, 1e-5, &format!("actor param {i}"));
        }
    }

    #[test]
    fn actor_step_leaves_the_critic_untouched_and_raises_q() {
        let (actor, critic) = nets(3);
        let obs = randn(&[32, 3], 1.0, &mut rng(4));
        let c0 = critic.params().to_flat().unwrap();
        let mut opt = Adam::new(actor.params(), AdamConfig::with_lr(1e-3)).unwrap();
        let l0 = actor_loss(&actor, &critic, &obs)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap();
        for _ in 0..20 {
            actor_update(
                &actor,
                &critic,
                &mut opt,
                &obs,
                None,
                None,
                &ActorConfig::default(),
            )
            .unwrap();
        }
        let l1 = actor_loss(&actor, &critic, &obs)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap();
        assert!(l1 < l0, "{l1} !< {l0}");
        assert_eq!(critic.params().to_flat().unwrap(), c0);
    }

    #[test]
    fn composite_gradient_adds_the_reward_direction_only_when_aligned() {
        let (actor, critic) = nets(5);
        let obs = randn(&[8, 3], 1.0, &mut rng(6));
        let cfg = ActorConfig {
            composite_gradient: true,
            ..Default::default()
        };
        let flat = |g: &[Option<Tensor>]| -> Vec<f64> {
            g.iter().flat_map(|t| to_vec(t.as_ref().unwrap())).collect()
        };
        let g_m = flat(&actor_gradients(&actor, &critic, &obs, None, None, &cfg).unwrap().grads);
        // r = the critic itself: g_a = g_m, cos = 1, g_c = 2 g_m.
        let same = |a: &Tensor| -> Result<Tensor> { Ok(critic.forward_frozen(&obs, a)?.get(0)?) };
        let ActorGradients { grads: g_c, composite_cos: cos, .. } =
            actor_gradients(&actor, &critic, &obs, Some(&same), None, &cfg).unwrap();
        assert!((cos.unwrap() - 1.0).abs() < 1e-9);
        assert_close(
            &flat(&g_c),
            &g_m.iter().map(|x| 2.0 * x).collect::<Vec<_>>(),
            1e-12,
            1e-9,
            "aligned",
        );
        // r = -Q_1: cos = -1, the reward's direction is dropped.
        let opposite =
            |a: &Tensor| -> Result<Tensor> { Ok(critic.forward_frozen(&obs, a)?.get(0)?.neg()?) };
        let ActorGradients { grads: g_c, composite_cos: cos, .. } =
            actor_gradients(&actor, &critic, &obs, Some(&opposite), None, &cfg).unwrap();
        assert!((cos.unwrap() + 1.0).abs() < 1e-9);
        assert_close(&flat(&g_c), &g_m, 1e-12, 1e-9, "opposed");
    }

    /// With demonstrations and `bc_weight`, the gradient is that of
    /// `l_theta / E|Q_1| + beta * bc`, the scale held at its value: against central differences
    /// over every actor parameter, on an action range that is not +-1.
    #[test]
    fn bc_term_gradient_matches_finite_differences() {
        let mut r = rng(11);
        let bounds = ActionBounds { low: vec![-2.0, 0.0], high: vec![2.0, 0.5] };
        let actor = Actor::new(3, bounds, vec![8, 6], DType::F64, &Device::Cpu, &mut r).unwrap();
        let critic = TwinCritic::new(3, 2, vec![7, 6], DType::F64, &Device::Cpu, &mut r).unwrap();
        let obs = randn(&[6, 3], 1.0, &mut rng(12));
        let demos = DemoPairs {
            obs: randn(&[4, 3], 1.0, &mut rng(13)),
            actions: Tensor::new(&[[1.5f64, 0.1], [-0.5, 0.4], [0.0, 0.25], [1.9, 0.0]], &Device::Cpu).unwrap(),
        };
        let cfg = ActorConfig { bc_weight: 0.4, ..Default::default() };
        let g = actor_gradients(&actor, &critic, &obs, None, Some(&demos), &cfg).unwrap();
        let q = critic.q1_frozen(&obs, &actor.forward_frozen(&obs).unwrap()).unwrap();
        let abs_q = q.abs().unwrap().mean_all().unwrap().to_scalar::<f64>().unwrap();
        let bc0 = bc_loss(&actor, &demos).unwrap().to_scalar::<f64>().unwrap();
        assert!((g.bc_loss.unwrap() - bc0).abs() < 1e-12);
        assert!(bc0 > 0.01, "the demonstrations' actions are off the actor's: {bc0}");
        for (i, v) in actor.params().vars().iter().enumerate() {
            let fd = finite_diff(v, 1e-6, || {
                let l = actor_loss(&actor, &critic, &obs).unwrap().to_scalar::<f64>().unwrap();
                l / abs_q + 0.4 * bc_loss(&actor, &demos).unwrap().to_scalar::<f64>().unwrap()
            });
            assert_close(&to_vec(g.grads[i].as_ref().unwrap()), &fd, 1e-6, 1e-5, &format!("actor param {i}"));
        }
        // Weight 0, or no demonstrations: the plain policy gradient.
        let plain = actor_gradients(&actor, &critic, &obs, None, None, &cfg).unwrap();
        let off = actor_gradients(&actor, &critic, &obs, None, Some(&demos), &ActorConfig::default()).unwrap();
        assert!(plain.bc_loss.is_none() && off.bc_loss.is_none());
        for (a, b) in plain.grads.iter().zip(&off.grads) {
            assert_eq!(to_vec(a.as_ref().unwrap()), to_vec(b.as_ref().unwrap()));
        }
    }

    /// The tape-free policy gradient gives autograd's loss and gradients (f64, LayerNorm in
    /// both nets, tanh off its linear regime), at 1 and 2 kernel threads, for an even, an odd
    /// and a one-row batch.
    #[test]
    fn tape_free_policy_gradient_matches_autograd() {
        let (actor, critic) = nets(7);
        for b in [6, 5, 1] {
            let obs = randn(&[b, 3], 1.0, &mut rng(8 + b as u64));
            let loss = actor_loss(&actor, &critic, &obs).unwrap();
            let g_ref = loss.backward().unwrap();
            let loss_ref = loss.to_scalar::<f64>().unwrap();
            for threads in [1, 2] {
                let (g, l, _) = crate::ops::with_num_threads(threads, || {
                    policy_gradients(&actor, &critic, &obs).unwrap().unwrap()
                });
                assert!((l - loss_ref).abs() < 1e-12, "batch {b}: {l} vs {loss_ref}");
                for (gi, v) in g.iter().zip(actor.params().vars()) {
                    let a = to_vec(gi.as_ref().unwrap());
                    let r = to_vec(g_ref.get(v.as_tensor()).unwrap());
                    assert_close(&a, &r, 1e-12, 1e-10, &format!("batch {b}, {threads} threads"));
                }
            }
        }
    }
}
