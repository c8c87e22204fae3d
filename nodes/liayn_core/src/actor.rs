//! The deterministic policy gradient step (SPEC "Losses"):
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

use candle_core::{DType, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::{Actor, TwinCritic};
use crate::ops::{dot, sum_sq};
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
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            lr: 2.5e-4,
            clip_norm: 40.0,
            update_delay: 2,
            composite_gradient: false,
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
}

/// `l_theta`: a scalar with its graph to the actor only (the critic is frozen, so none of
/// its weight gradients is computed).
pub fn actor_loss(actor: &Actor, critic: &TwinCritic, obs: &Tensor) -> Result<Tensor> {
    let a = actor.forward(obs)?;
    Ok(critic.q1_frozen(obs, &a)?.mean_all()?.neg()?)
}

/// The reward of actions for the states of the batch, `[B, m] -> [B]`, differentiable in the
/// actions (the closure captures the states in D's input space).
pub type RewardOfActions<'a> = &'a dyn Fn(&Tensor) -> Result<Tensor>;

/// The descent direction for the actor's parameters (aligned with its [`crate::nets::ParamSet`]):
/// `-g_m`, or `-g_c` with `reward` given and the composite gradient on. Returns the
/// gradients, the loss and the composite cosine.
pub fn actor_gradients(
    actor: &Actor,
    critic: &TwinCritic,
    obs: &Tensor,
    reward: Option<RewardOfActions<'_>>,
    cfg: &ActorConfig,
) -> Result<(Vec<Option<Tensor>>, f64, Option<f64>)> {
    let loss = actor_loss(actor, critic, obs)?;
    let grads = loss.backward()?;
    let vars = actor.params().vars();
    let g_m: Vec<Option<Tensor>> = vars
        .iter()
        .map(|v| grads.get(v.as_tensor()).cloned())
        .collect();
    let loss_value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    let (true, Some(reward)) = (cfg.composite_gradient, reward) else {
        return Ok((g_m, loss_value, None));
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
    Ok((g_c, loss_value, Some(cos)))
}

/// One actor step: gradients, clipping to `clip_norm`, Adam.
pub fn actor_update(
    actor: &Actor,
    critic: &TwinCritic,
    opt: &mut Adam,
    obs: &Tensor,
    reward: Option<RewardOfActions<'_>>,
    cfg: &ActorConfig,
) -> Result<ActorMetrics> {
    let (g, loss, composite_cos) = actor_gradients(actor, critic, obs, reward, cfg)?;
    let grad_norm = global_norm(&g)?;
    opt.step_with(&g, clip_scale(grad_norm, cfg.clip_norm))?;
    Ok(ActorMetrics {
        loss,
        grad_norm,
        composite_cos,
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
        let (g, _, cos) = actor_gradients(&actor, &critic, &obs, None, &cfg).unwrap();
        assert!(cos.is_none());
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
        let (g_m, _, _) = actor_gradients(&actor, &critic, &obs, None, &cfg).unwrap();
        let g_m = flat(&g_m);
        // r = the critic itself: g_a = g_m, cos = 1, g_c = 2 g_m.
        let same = |a: &Tensor| -> Result<Tensor> { Ok(critic.forward_frozen(&obs, a)?.get(0)?) };
        let (g_c, _, cos) = actor_gradients(&actor, &critic, &obs, Some(&same), &cfg).unwrap();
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
        let (g_c, _, cos) = actor_gradients(&actor, &critic, &obs, Some(&opposite), &cfg).unwrap();
        assert!((cos.unwrap() + 1.0).abs() < 1e-9);
        assert_close(&flat(&g_c), &g_m, 1e-12, 1e-9, "opposed");
    }
}
