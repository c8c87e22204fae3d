//! The Lipschitz diagnostics of one evaluation (docs/method.md "Diagnostics"; paper sections
//! "Diagnosing C-validity", "Towards fulfilling the premise" and Corollary 1), measured on the
//! evaluation pairs `(s, a = mu(s))` of the clean actor (every 10th evaluation step, raw state
//! with the absorbing flag 0, the action the evaluation took):
//!
//! ```text
//! 1_C        = exp(-max(0, ||grad_{s,a} D|| - k)^2)       soft C-validity (the penalty's norm)
//! delta      = ||grad_{s,a} r||                           minimax r: ||grad D|| / (1 - D + eps)
//! M          = ||d mu(s) / ds||                           through the normaliser, LayerNorm, tanh
//! G          = ||d f_psi(s, a) / d(s, a)||                with a forward model
//! H          = gamma^2 G^2 max(1, M^2)
//! ||grad Q|| = ||grad_{s,a} Q_1(s, a)||                   raw coordinates (normaliser included)
//! bound      = kappa delta / sqrt(1 - gamma^2 C),  C = max(G)^2 max(1, max(M)^2)   (Corollary 1
//!              as printed, liayn_core::bound; "corrected" form beside it)
//! ```
//!
//! All Jacobians are w.r.t. the raw `(s, a)`: `M` and `||grad Q||` include the observation
//! normaliser's derivative `1 / std` (the actor and critic see `norm(s)`), and so does `G`
//! where `f_psi` standardises its input (`forward_model.normalize_input`). On a state
//! dimension that never varies (`std = 1e-4`) that factor is 1e4: InvertedDoublePendulum's
//! two constraint-force entries (the hinges'; the rail's varies) are such, which makes `M` and `||grad Q||` large there;
//! `diagnostics.skip_constant_dims` leaves those entries out (the trainer hands in
//! `RunningMeanStd::without_constant_dims`).
//!
//! `G` and `M` use `diagnostics.jacobian` (Frobenius, or the reference's `||J^T 1||`). The
//! Jacobians are liayn_core's exact batched ones (`liayn_core::diagnostics`, tested against
//! finite differences there); D is the trainer's own ([`DiscriminatorLearner::probe`]: its
//! spectral-norm vectors live in the trainer, so core's `diagnose`, which takes core's
//! `DiscriminatorWeights`, cannot see them), hence this module composes the pieces itself.
//! [`lipschitz_message`] turns the result into the `liayn_msgs/LipschitzDiagnostics` a
//! diagnostics topic publishes, with nothing left to compute.

use candle_core::{DType, Tensor};
use liayn_core::bound::{BoundForm, BoundReport};
use liayn_core::diagnostics::{
    actor_jacobian_norms, forward_model_jacobian_norms, h_values, mlp_jacobian, Stats,
};
use liayn_core::forward_model::{standardize_state, ForwardModel};
use liayn_core::nets::{Actor, TwinCritic};
use liayn_core::normalizer::RunningMeanStd;
use liayn_core::penalty::soft_c_validity;
use liayn_core::purple::Purple;
use liayn_core::reward::{RewardForm, REWARD_EPS};
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::LipschitzDiagnostics;
use liayn_msgs::std_msgs::Header;

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use liayn_core::discriminator::DiscriminatorLearner;

/// Every diagnostic of one evaluation, as batch statistics over its pairs.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalDiagnostics {
    /// Evaluation pairs the statistics are over.
    pub pairs: usize,
    /// Soft C-validity `1_C`.
    pub c_validity: Stats,
    /// `||grad_{s,a} D||` (the penalty's norm: of D, or of its logit with `penalty.on_logit`).
    pub grad_d_norm: Stats,
    /// Mean `D` on the evaluation pairs.
    pub d_agent_mean: f64,
    /// Mean `D` on every demonstration pair.
    pub d_expert_mean: f64,
    /// `||grad_{s,a} r||` of the configured reward form; its max is `delta` of the bound.
    pub reward_lipschitz: Stats,
    /// `M = ||d mu / ds||`.
    pub actor_jacobian: Stats,
    /// `||grad_{s,a} Q_1||` at the pairs.
    pub q_grad_norm: Stats,
    /// `G` (with a forward model) and its 90th percentile (nearest rank).
    pub g: Option<Stats>,
    pub g_p90: f64,
    /// `H` (with a forward model) and its 90th percentile.
    pub h: Option<Stats>,
    pub h_p90: f64,
    /// PURPLE's `kappa` at the evaluation pairs with the running `sigma_on` as it is.
    pub eval_kappa: Option<Stats>,
    /// PURPLE's `kappa` on the training rewards since the previous evaluation (NaN without).
    pub train_kappa_mean: f64,
    pub train_kappa_min: f64,
    /// Corollary 1 as printed (`A = max G`, `B = max M`, `delta = max ||grad r||`, `kappa`
    /// the largest evaluation kappa, 1 without PURPLE); `None` without a forward model.
    pub bound: Option<BoundReport>,
    /// The same with liayn_core's corrected statement (`BoundForm::Corrected`).
    pub bound_corrected: Option<BoundReport>,
}

/// What [`evaluation_diagnostics`] reads besides D.
pub struct DiagnosticsInputs<'a> {
    pub cfg: &'a TrainConfig,
    pub actor: &'a Actor,
    pub critic: &'a TwinCritic,
    pub forward_model: Option<&'a ForwardModel>,
    pub purple: Option<&'a Purple>,
    /// The observation normaliser the actor and critic see (`None`: raw inputs).
    pub obs_norm: Option<&'a RunningMeanStd>,
    /// The one inside `f_psi` (`forward_model.normalize_input`; `None`: raw inputs).
    pub fm_obs_norm: Option<&'a RunningMeanStd>,
    /// PURPLE's training kappa since the previous evaluation, `(mean, min)` (NaN without).
    pub train_kappa: (f64, f64),
}

/// `||grad_x r||` from `D` and `||grad_x f||` (`f` the logit, `grad D = D (1 - D) grad f`),
/// for each reward form; liayn_core's `bound::reward_grad_norms` computes the same from
/// core's discriminator weights, which the trainer's D does not hand out.
pub fn reward_lipschitz(d: f64, logit_grad_norm: f64, form: RewardForm) -> f64 {
    let dd = d * (1.0 - d) * logit_grad_norm;
    match form {
        RewardForm::Minimax => dd / (1.0 - d + REWARD_EPS),
        RewardForm::NonSaturating => dd / (d + REWARD_EPS),
        RewardForm::Sum => dd * (1.0 / (1.0 - d + REWARD_EPS) + 1.0 / (d + REWARD_EPS)),
    }
}

/// `||grad_{s,a} Q_1(s, a)||` per row w.r.t. the raw stored state (the critic sees
/// `norm(s)`; the normaliser's derivative is included) and the action.
pub fn q_input_grad_norms(
    critic: &TwinCritic,
    s: &Tensor,
    a: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
) -> Result<Vec<f64>> {
    let (s_in, ds) = match obs_norm {
        Some(n) => standardize_state(s, n)?,
        None => (s.clone(), s.ones_like()?),
    };
    let x = Tensor::cat(&[&s_in, a], 1)?;
    let dx = Tensor::cat(&[&ds, &a.ones_like()?], 1)?;
    let g = mlp_jacobian(critic.mlp(), 0, &x)?.squeeze(1)?.mul(&dx)?;
    Ok(g.to_dtype(DType::F64)?
        .sqr()?
        .sum(1)?
        .sqrt()?
        .to_vec1::<f64>()?)
}

/// The `q`-quantile (nearest rank) of `v`; NaN for an empty batch.
pub fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
    s[rank - 1]
}

fn stats(v: &[f64]) -> Result<Stats> {
    Stats::of(v).ok_or_else(|| TrainError::Demos("diagnostics of an empty batch".into()))
}

/// Every diagnostic at the evaluation pairs `(s [B, n], a [B, m])`, raw; `expert` holds the
/// demonstration pairs `[E, n + m]`.
pub fn evaluation_diagnostics(
    inp: &DiagnosticsInputs<'_>,
    disc: &mut DiscriminatorLearner,
    expert: &Tensor,
    s: &Tensor,
    a: &Tensor,
) -> Result<EvalDiagnostics> {
    let cfg = inp.cfg;
    let norm = cfg.diag_jacobian;
    let x = Tensor::cat(&[s, a], 1)?;
    let probe = disc.probe(&x)?;
    let r_lips: Vec<f64> = probe
        .d
        .iter()
        .zip(&probe.logit_grad_norm)
        .map(|(&d, &gf)| reward_lipschitz(d, gf, cfg.reward_form))
        .collect();
    let d_expert = disc.probe(expert)?.d;
    let (m, _) = actor_jacobian_norms(inp.actor, s, inp.obs_norm, norm)?;
    let q = q_input_grad_norms(inp.critic, s, a, inp.obs_norm)?;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut out = EvalDiagnostics {
        pairs: probe.d.len(),
        c_validity: stats(&soft_c_validity(&probe.grad_norm, cfg.penalty_k))?,
        grad_d_norm: stats(&probe.grad_norm)?,
        d_agent_mean: mean(&probe.d),
        d_expert_mean: if d_expert.is_empty() {
            f64::NAN
        } else {
            mean(&d_expert)
        },
        reward_lipschitz: stats(&r_lips)?,
        actor_jacobian: stats(&m)?,
        q_grad_norm: stats(&q)?,
        g: None,
        g_p90: f64::NAN,
        h: None,
        h_p90: f64::NAN,
        eval_kappa: None,
        train_kappa_mean: inp.train_kappa.0,
        train_kappa_min: inp.train_kappa.1,
        bound: None,
        bound_corrected: None,
    };
    if let Some(fm) = inp.forward_model {
        let g = forward_model_jacobian_norms(fm, s, a, inp.fm_obs_norm, norm)?;
        let h = h_values(cfg.gamma, &g, &m);
        let kappa = inp.purple.map(|p| p.kappa_frozen(&g));
        let kappa_sup = kappa
            .as_ref()
            .map_or(1.0, |k| k.iter().copied().fold(0.0, f64::max));
        let report = |form| BoundReport::from_samples(&r_lips, &g, &m, cfg.gamma, kappa_sup, form);
        out.bound = Some(report(BoundForm::Paper));
        out.bound_corrected = Some(report(BoundForm::Corrected));
        out.g = Some(stats(&g)?);
        out.g_p90 = percentile(&g, 0.9);
        out.h = Some(stats(&h)?);
        out.h_p90 = percentile(&h, 0.9);
        out.eval_kappa = kappa.as_deref().map(stats).transpose()?;
    }
    Ok(out)
}

/// `liayn_msgs/LipschitzDiagnostics` of one evaluation: `stamp` when it ended, the env steps
/// and iteration it ran at, and the weight staleness of the evaluated actor (learner updates
/// behind the newest; 0 in the single-process trainer, which evaluates its current actor).
/// Unmeasured quantities are NaN, `premise_holds` false.
pub fn lipschitz_message(
    d: &EvalDiagnostics,
    env_steps: u64,
    iteration: u64,
    stamp: Time,
    weight_staleness: u32,
) -> LipschitzDiagnostics {
    let nan = f64::NAN;
    let (g, h) = (d.g.as_ref(), d.h.as_ref());
    LipschitzDiagnostics {
        header: Header::stamped(stamp),
        env_steps,
        iteration,
        pairs: u32::try_from(d.pairs).unwrap_or(u32::MAX),
        c_validity_mean: d.c_validity.mean,
        c_validity_min: d.c_validity.min,
        grad_d_norm_mean: d.grad_d_norm.mean,
        grad_d_norm_max: d.grad_d_norm.max,
        d_expert_mean: d.d_expert_mean,
        d_agent_mean: d.d_agent_mean,
        reward_lipschitz_max: d.reward_lipschitz.max,
        g_mean: g.map_or(nan, |s| s.mean),
        g_max: g.map_or(nan, |s| s.max),
        actor_jacobian_mean: d.actor_jacobian.mean,
        actor_jacobian_max: d.actor_jacobian.max,
        h_mean: h.map_or(nan, |s| s.mean),
        h_max: h.map_or(nan, |s| s.max),
        kappa_mean: d.train_kappa_mean,
        kappa_min: d.train_kappa_min,
        q_grad_norm_mean: d.q_grad_norm.mean,
        q_grad_norm_max: d.q_grad_norm.max,
        gamma_sq_c: d.bound.map_or(nan, |b| b.gamma_sq_c),
        q_lipschitz_bound: d.bound.map_or(nan, |b| b.bound),
        premise_holds: d.bound.is_some_and(|b| b.premise),
        weight_staleness,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    fn randn(rows: usize, cols: usize, scale: f64, r: &mut ChaCha8Rng) -> Tensor {
        let v: Vec<f64> = (0..rows * cols)
            .map(|_| scale * r.sample::<f64, _>(StandardNormal))
            .collect();
        Tensor::from_vec(v, (rows, cols), &Device::Cpu).unwrap()
    }

    /// `||grad Q_1||` w.r.t. the raw state and action, normaliser included, against
    /// candle's autograd through the critic's own forward pass.
    #[test]
    fn q_input_gradient_matches_autograd_through_the_normaliser() {
        let mut r = ChaCha8Rng::seed_from_u64(5);
        let critic = TwinCritic::new(4, 2, vec![12, 9], DType::F64, &Device::Cpu, &mut r).unwrap();
        for v in critic.params().vars() {
            v.set(
                &(v.as_tensor()
                    + randn(1, v.elem_count(), 0.3, &mut r)
                        .reshape(v.dims())
                        .unwrap())
                .unwrap(),
            )
            .unwrap();
        }
        let mut norm = RunningMeanStd::new(3); // the 4th column is the absorbing flag
        let data: Vec<f32> = (0..60)
            .map(|_| 3.0 * r.sample::<f32, _>(StandardNormal) + 1.0)
            .collect();
        norm.update(&data).unwrap();
        let s = randn(6, 4, 2.0, &mut r);
        let a = randn(6, 2, 1.0, &mut r);
        let got = q_input_grad_norms(&critic, &s, &a, Some(&norm)).unwrap();
        let (sv, av) = (Var::from_tensor(&s).unwrap(), Var::from_tensor(&a).unwrap());
        let s_in = standardize_state(sv.as_tensor(), &norm).unwrap().0;
        let q1 = critic
            .forward(&s_in, av.as_tensor())
            .unwrap()
            .get(0)
            .unwrap();
        let grads = q1.sum_all().unwrap().backward().unwrap();
        let (gs, ga) = (
            grads.get(sv.as_tensor()).unwrap(),
            grads.get(av.as_tensor()).unwrap(),
        );
        let want: Vec<f64> = Tensor::cat(&[gs, ga], 1)
            .unwrap()
            .sqr()
            .unwrap()
            .sum(1)
            .unwrap()
            .sqrt()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-9 * (1.0 + w), "{got:?} vs {want:?}");
        }
        assert!(got.iter().all(|&g| g > 1e-3));
    }

    #[test]
    fn reward_lipschitz_is_grad_d_over_one_minus_d() {
        let (d, gf) = (0.8, 2.0);
        let grad_d = d * (1.0 - d) * gf;
        let m = reward_lipschitz(d, gf, RewardForm::Minimax);
        assert!((m - grad_d / (1.0 - d + REWARD_EPS)).abs() < 1e-15);
        let n = reward_lipschitz(d, gf, RewardForm::NonSaturating);
        assert!((n - grad_d / (d + REWARD_EPS)).abs() < 1e-15);
        assert!((reward_lipschitz(d, gf, RewardForm::Sum) - (m + n)).abs() < 1e-12);
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=10).rev().map(f64::from).collect();
        assert_eq!(percentile(&v, 0.9), 9.0);
        assert_eq!(percentile(&v, 1.0), 10.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert!(percentile(&[], 0.5).is_nan());
    }

    fn some_stats(base: f64) -> Stats {
        Stats {
            mean: base,
            min: base - 0.5,
            max: base + 0.5,
        }
    }

    #[test]
    fn the_message_carries_every_statistic_and_nan_where_unmeasured() {
        let bound = BoundReport::new(2.0, 3.0, 0.5, 0.99, 1.0, BoundForm::Paper);
        let d = EvalDiagnostics {
            pairs: 40,
            c_validity: some_stats(0.9),
            grad_d_norm: some_stats(1.2),
            d_agent_mean: 0.3,
            d_expert_mean: 0.7,
            reward_lipschitz: some_stats(2.0),
            actor_jacobian: some_stats(4.0),
            q_grad_norm: some_stats(30.0),
            g: Some(some_stats(5.0)),
            g_p90: 5.3,
            h: Some(some_stats(60.0)),
            h_p90: 60.2,
            eval_kappa: Some(some_stats(0.95)),
            train_kappa_mean: 0.93,
            train_kappa_min: 0.7,
            bound: Some(bound),
            bound_corrected: None,
        };
        let stamp = Time {
            sec: 12,
            nanosec: 34,
        };
        let m = lipschitz_message(&d, 5000, 1250, stamp.clone(), 0);
        assert_eq!(
            (m.env_steps, m.iteration, m.pairs, m.weight_staleness),
            (5000, 1250, 40, 0)
        );
        assert_eq!(m.header.stamp, stamp);
        assert_eq!((m.c_validity_mean, m.c_validity_min), (0.9, 0.4));
        assert_eq!((m.grad_d_norm_mean, m.grad_d_norm_max), (1.2, 1.7));
        assert_eq!(
            (m.d_expert_mean, m.d_agent_mean, m.reward_lipschitz_max),
            (0.7, 0.3, 2.5)
        );
        assert_eq!(
            (m.g_mean, m.g_max, m.h_mean, m.h_max),
            (5.0, 5.5, 60.0, 60.5)
        );
        assert_eq!((m.actor_jacobian_mean, m.actor_jacobian_max), (4.0, 4.5));
        assert_eq!((m.kappa_mean, m.kappa_min), (0.93, 0.7));
        assert_eq!((m.q_grad_norm_mean, m.q_grad_norm_max), (30.0, 30.5));
        // A = 3, B = 0.5: C = 9, gamma^2 C = 8.82 > 1: no infinite-horizon bound.
        assert!((m.gamma_sq_c - 0.99f64.powi(2) * 9.0).abs() < 1e-12);
        assert!(!m.premise_holds && m.q_lipschitz_bound == f64::INFINITY);
        // Without a forward model (and PURPLE): NaN for G, H, kappa and the bound.
        let plain = EvalDiagnostics {
            g: None,
            h: None,
            eval_kappa: None,
            train_kappa_mean: f64::NAN,
            train_kappa_min: f64::NAN,
            bound: None,
            ..d
        };
        let m = lipschitz_message(&plain, 1, 2, Time::default(), 7);
        assert!(m.g_mean.is_nan() && m.h_max.is_nan() && m.kappa_mean.is_nan());
        assert!(m.q_lipschitz_bound.is_nan() && m.gamma_sq_c.is_nan() && !m.premise_holds);
        assert_eq!((m.c_validity_mean, m.weight_staleness), (0.9, 7));
        // A small G and M: the premise holds and the bound is finite.
        let tight = BoundReport::new(2.0, 0.5, 0.8, 0.99, 0.8, BoundForm::Paper);
        let m = lipschitz_message(
            &EvalDiagnostics {
                bound: Some(tight),
                ..plain
            },
            1,
            2,
            Time::default(),
            0,
        );
        assert!(m.premise_holds && (m.q_lipschitz_bound - tight.bound).abs() < 1e-12);
    }
}
