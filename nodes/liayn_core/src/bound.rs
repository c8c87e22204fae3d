//! The paper's bound on the state-action value's Lipschitz constant, from measured quantities
//! (paper section "Theoretical guarantees": Lemma `lemma`, Theorem `theorem2` "state-action
//! value Lipschitzness", Corollary `corollary1` "infinite-horizon regime"; their PURPLE
//! counterparts Theorem `theorem2purple` and Corollary `corollary1purple`).
//!
//! Inputs: `delta`, the reward's Lipschitz constant (`||grad_{s,a} r|| <= delta` everywhere),
//! `A >= ||d f / d(s, a)||_F` and `B >= ||d mu / ds||_F` everywhere (eq. `aandb`: supremum
//! Frobenius norms), `gamma`, optionally the remaining horizon `T - t` and PURPLE's `kappa`
//! (an upper bound of every `kappa_u`, `<= 1`). For the minimax reward
//! `r = -log(1 - D + eps)`: `||grad r|| = ||grad D|| / (1 - D + eps)`; see
//! [`reward_grad_norms`] for the three forms.
//!
//! [`BoundForm::Paper`], exactly as printed (Lemma (b), Theorem 2, Corollary 1):
//!
//! ```text
//! C = A^2 max(1, B^2)                                           Lemma (b)
//! ||grad Q|| <= kappa delta sqrt((1 - (gamma^2 C)^(T-t)) / (1 - gamma^2 C))   gamma^2 C != 1
//! ||grad Q|| <= kappa delta sqrt(T - t)                                        gamma^2 C == 1
//! ||grad Q|| <= kappa delta / sqrt(1 - gamma^2 C)     infinite horizon, premise gamma^2 C < 1
//! ```
//!
//! (`kappa = 1` without PURPLE.) The premise of Corollary 1 is `gamma^2 C < 1`; without it
//! the infinite-horizon bound is `+inf`. The `H = gamma^2 G^2 max(1, M^2)` of docs/method.md "Diagnostics" is this
//! `gamma^2 C` with the suprema dropped.
//!
//! Two steps of the printed proofs do not hold, and a linear counterexample violates the
//! printed Corollary 1 (tested below): with `f(s, a) = s`, `mu = 0`, `r(s, a) = s`
//! (`A = 1, B = 0, C = 1, delta = 1`), `Q(s, a) = s / (1 - gamma)`, so `||grad Q|| = 100` at
//! `gamma = 0.99`, while `delta / sqrt(1 - gamma^2) = 7.09`. The steps:
//! 1. Theorem 2 writes `||sum_k gamma^k g_k||^2 <= sum_k gamma^{2k} ||g_k||^2` ("triangular
//!    inequality"); that holds for orthogonal `g_k` only. The triangle inequality gives
//!    `||sum_k gamma^k g_k|| <= sum_k gamma^k ||g_k||`.
//! 2. Lemma (a) writes `||u + v||^2 <= ||u||^2 + ||v||^2` for
//!    `grad_{s_t} r = (g_s + g_a dmu) df/ds`; the correct chain is
//!    `||(g_s + g_a dmu) J_f|| <= A (||g_s|| + B ||g_a||) <= A sqrt(1 + B^2) ||(g_s, g_a)||`
//!    (Cauchy-Schwarz), so `C' = A^2 (1 + B^2)`, at most twice the printed `C`.
//!
//! [`BoundForm::Corrected`] is what the same argument gives with both steps repaired,
//! `x = gamma sqrt(C')`:
//!
//! ```text
//! C' = A^2 (1 + B^2)
//! ||grad Q|| <= kappa delta (1 - x^(T-t)) / (1 - x)      x != 1;    kappa delta (T - t)  x == 1
//! ||grad Q|| <= kappa delta / (1 - x)                    infinite horizon, premise gamma^2 C' < 1
//! ```
//!
//! The premise keeps its form (`gamma^2 C < 1`), with `C'` for `C`. Both are bounds only when
//! `A`, `B`, `delta` are true suprema; from a batch's maxima they are estimates.

use candle_core::{DType, Tensor};
use serde::{Deserialize, Serialize};

use crate::logistic::sigmoid;
use crate::nets::DiscriminatorWeights;
use crate::penalty::row_norms;
use crate::reward::{RewardForm, REWARD_EPS};
use crate::Result;

/// Which statement of the bound.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoundForm {
    /// As printed in the paper (Theorem 2, Corollary 1).
    #[default]
    Paper,
    /// With the two proof steps repaired (see the module docs).
    Corrected,
}

/// `C = A^2 max(1, B^2)` (paper) or `C' = A^2 (1 + B^2)` (corrected).
pub fn c_constant(a: f64, b: f64, form: BoundForm) -> f64 {
    match form {
        BoundForm::Paper => a * a * (b * b).max(1.0),
        BoundForm::Corrected => a * a * (1.0 + b * b),
    }
}

/// The premise of Corollary 1, `gamma^2 C < 1`.
pub fn premise_holds(gamma: f64, c: f64) -> bool {
    gamma * gamma * c < 1.0
}

/// The bound on `||grad_{s,a} Q||` for the constant `c` (from [`c_constant`] with the same
/// `form`), `remaining = Some(T - t)` (Theorem 2) or `None` (Corollary 1; `+inf` without
/// the premise), and `kappa` (1 without PURPLE).
pub fn q_lipschitz_bound(
    delta: f64,
    gamma: f64,
    c: f64,
    remaining: Option<u64>,
    kappa: f64,
    form: BoundForm,
) -> f64 {
    let scale = kappa * delta;
    match form {
        BoundForm::Paper => {
            let q = gamma * gamma * c;
            match remaining {
                Some(t) if q == 1.0 => scale * (t as f64).sqrt(),
                Some(t) => scale * ((1.0 - q.powf(t as f64)) / (1.0 - q)).sqrt(),
                None if q < 1.0 => scale / (1.0 - q).sqrt(),
                None => f64::INFINITY,
            }
        }
        BoundForm::Corrected => {
            let x = gamma * c.sqrt();
            match remaining {
                Some(t) if x == 1.0 => scale * t as f64,
                Some(t) => scale * (1.0 - x.powf(t as f64)) / (1.0 - x),
                None if x < 1.0 => scale / (1.0 - x),
                None => f64::INFINITY,
            }
        }
    }
}

/// Everything of one bound evaluation, for logging.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundReport {
    pub form: BoundForm,
    /// The reward's Lipschitz estimate.
    pub delta: f64,
    /// `A`, the sup estimate of `G`.
    pub a: f64,
    /// `B`, the sup estimate of `||d mu / ds||`.
    pub b: f64,
    pub gamma: f64,
    /// `C` (or `C'`).
    pub c: f64,
    /// `gamma^2 C`.
    pub gamma_sq_c: f64,
    /// `gamma^2 C < 1`.
    pub premise: bool,
    pub kappa: f64,
    /// Infinite-horizon bound (Corollary 1), `+inf` without the premise.
    pub bound: f64,
}

impl BoundReport {
    /// The infinite-horizon report from the sup estimates (e.g. the batch maxima of
    /// [`reward_grad_norms`], `G` and `||d mu / ds||`).
    pub fn new(delta: f64, a: f64, b: f64, gamma: f64, kappa: f64, form: BoundForm) -> Self {
        let c = c_constant(a, b, form);
        BoundReport {
            form,
            delta,
            a,
            b,
            gamma,
            c,
            gamma_sq_c: gamma * gamma * c,
            premise: premise_holds(gamma, c),
            kappa,
            bound: q_lipschitz_bound(delta, gamma, c, None, kappa, form),
        }
    }

    /// From per-sample measurements: `delta`, `A`, `B` are their maxima (`0` if empty).
    pub fn from_samples(
        reward_grad_norms: &[f64],
        g: &[f64],
        actor_norms: &[f64],
        gamma: f64,
        kappa: f64,
        form: BoundForm,
    ) -> Self {
        let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        Self::new(
            max(reward_grad_norms),
            max(g),
            max(actor_norms),
            gamma,
            kappa,
            form,
        )
    }
}

/// `||grad_x r(x)||` per row of `x = (s, a)`, for `r` of the given form, from the logits `f`
/// and their input gradient (`D = sigmoid(f)`, `grad D = D (1 - D) grad f`):
///
/// ```text
/// minimax        r = -log(1 - D + eps)       ||grad r|| = D (1 - D) ||grad f|| / (1 - D + eps)
/// non-saturating r =  log(D + eps)           ||grad r|| = D (1 - D) ||grad f|| / (D + eps)
/// sum            r = both                    ||grad r|| = D (1 - D) ||grad f|| |1/(1-D+eps) + 1/(D+eps)|
/// ```
///
/// i.e. `||grad D|| / (1 - D)` for the minimax reward, up to `eps`.
pub fn reward_grad_norms(
    w: &DiscriminatorWeights,
    x: &Tensor,
    form: RewardForm,
) -> Result<Vec<f64>> {
    let (logits, g) = w.logits_and_input_grad(&x.detach())?;
    let d = sigmoid(&logits.detach())?
        .to_dtype(DType::F64)?
        .to_vec1::<f64>()?;
    let gf = row_norms(&g.detach())?
        .to_dtype(DType::F64)?
        .to_vec1::<f64>()?;
    Ok(d.iter()
        .zip(&gf)
        .map(|(&d, &gf)| {
            let dd = d * (1.0 - d) * gf;
            match form {
                RewardForm::Minimax => dd / (1.0 - d + REWARD_EPS),
                RewardForm::NonSaturating => dd / (d + REWARD_EPS),
                RewardForm::Sum => dd * (1.0 / (1.0 - d + REWARD_EPS) + 1.0 / (d + REWARD_EPS)),
            }
        })
        .collect())
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // per-row finite differences read best indexed
mod tests {
    use super::*;
    use crate::nets::{Discriminator, DiscriminatorConfig, SpectralNormScope};
    use crate::reward::reward_from_logits;
    use crate::testutil::*;
    use candle_core::Device;

    #[test]
    fn paper_bound_by_hand() {
        // A = 2, B = 0.5: C = 4 max(1, 0.25) = 4; gamma = 0.45: gamma^2 C = 0.81.
        let c = c_constant(2.0, 0.5, BoundForm::Paper);
        assert_eq!(c, 4.0);
        let q = 0.45f64 * 0.45 * 4.0;
        assert!((q - 0.81).abs() < 1e-12 && premise_holds(0.45, c));
        let inf = q_lipschitz_bound(3.0, 0.45, c, None, 1.0, BoundForm::Paper);
        assert!((inf - 3.0 / 0.19f64.sqrt()).abs() < 1e-12, "{inf}");
        // T - t = 2: delta sqrt((1 - 0.81^2) / 0.19) = delta sqrt(1 + 0.81).
        let two = q_lipschitz_bound(3.0, 0.45, c, Some(2), 1.0, BoundForm::Paper);
        assert!((two - 3.0 * 1.81f64.sqrt()).abs() < 1e-12, "{two}");
        // T - t = 1: the reward alone, delta.
        assert!(
            (q_lipschitz_bound(3.0, 0.45, c, Some(1), 1.0, BoundForm::Paper) - 3.0).abs() < 1e-12
        );
        // B > 1 enters squared: A = 1, B = 2 -> C = 4.
        assert_eq!(c_constant(1.0, 2.0, BoundForm::Paper), 4.0);
        // gamma^2 C = 1: delta sqrt(T - t); infinite horizon: no bound.
        let c1 = 1.0 / (0.5 * 0.5);
        assert!(
            (q_lipschitz_bound(2.0, 0.5, c1, Some(9), 1.0, BoundForm::Paper) - 6.0).abs() < 1e-12
        );
        assert!(!premise_holds(0.5, c1));
        assert_eq!(
            q_lipschitz_bound(2.0, 0.5, c1, None, 1.0, BoundForm::Paper),
            f64::INFINITY
        );
        // PURPLE scales by kappa.
        let k = q_lipschitz_bound(3.0, 0.45, c, None, 0.7, BoundForm::Paper);
        assert!((k - 0.7 * inf).abs() < 1e-12);
        // The finite bound tends to the infinite one.
        let long = q_lipschitz_bound(3.0, 0.45, c, Some(1000), 1.0, BoundForm::Paper);
        assert!((long - inf).abs() < 1e-9);
    }

    #[test]
    fn corrected_bound_by_hand() {
        // A = 2, B = 0.5: C' = 4 * 1.25 = 5; gamma = 0.4: x = 0.4 sqrt(5) = 0.894...
        let c = c_constant(2.0, 0.5, BoundForm::Corrected);
        assert_eq!(c, 5.0);
        let x = 0.4 * 5f64.sqrt();
        let inf = q_lipschitz_bound(3.0, 0.4, c, None, 1.0, BoundForm::Corrected);
        assert!((inf - 3.0 / (1.0 - x)).abs() < 1e-12);
        let two = q_lipschitz_bound(3.0, 0.4, c, Some(2), 1.0, BoundForm::Corrected);
        assert!((two - 3.0 * (1.0 + x)).abs() < 1e-12);
        assert!(
            (q_lipschitz_bound(3.0, 0.5, 4.0, Some(7), 1.0, BoundForm::Corrected) - 21.0).abs()
                < 1e-12
        );
        // Never tighter than the printed one (1/(1-x) >= 1/sqrt(1-x^2), C' >= C).
        for &(a, b, g) in &[(0.5, 0.3, 0.99), (0.9, 1.1, 0.8), (0.2, 3.0, 0.95)] {
            let p = q_lipschitz_bound(
                1.0,
                g,
                c_constant(a, b, BoundForm::Paper),
                None,
                1.0,
                BoundForm::Paper,
            );
            let q = q_lipschitz_bound(
                1.0,
                g,
                c_constant(a, b, BoundForm::Corrected),
                None,
                1.0,
                BoundForm::Corrected,
            );
            assert!(q >= p, "{a} {b} {g}: {q} < {p}");
        }
    }

    /// The linear system of the module docs: exact `Q` by summing the discounted rewards of
    /// the rollout, its gradient by central differences, against both bounds.
    #[test]
    fn linear_counterexample_breaks_the_printed_corollary_not_the_corrected_one() {
        let gamma = 0.99;
        // f(s, a) = s + 0 a, mu(s) = 0, r(s, a) = s: A = ||[1, 0]||_F = 1, B = 0, delta = 1.
        let q = |s: f64, a: f64| -> f64 {
            let (mut s, mut a, mut total, mut disc) = (s, a, 0.0, 1.0);
            for _ in 0..20_000 {
                total += disc * s; // r(s, a) = s
                let next = s + 0.0 * a;
                s = next;
                a = 0.0; // mu
                disc *= gamma;
            }
            let _ = a;
            total
        };
        let h = 1e-3;
        let dq_ds = (q(1.0 + h, 0.5) - q(1.0 - h, 0.5)) / (2.0 * h);
        let dq_da = (q(1.0, 0.5 + h) - q(1.0, 0.5 - h)) / (2.0 * h);
        let grad = (dq_ds * dq_ds + dq_da * dq_da).sqrt();
        assert!((grad - 100.0).abs() < 1e-6, "{grad}");
        let paper = BoundReport::new(1.0, 1.0, 0.0, gamma, 1.0, BoundForm::Paper);
        let fixed = BoundReport::new(1.0, 1.0, 0.0, gamma, 1.0, BoundForm::Corrected);
        assert!(paper.premise && fixed.premise);
        assert!(
            paper.bound < 7.1 && grad > paper.bound,
            "the printed bound holds: {}",
            paper.bound
        );
        assert!(
            grad <= fixed.bound * (1.0 + 1e-9),
            "{grad} > {}",
            fixed.bound
        );
        // And the one-step gap of the Lemma: r(s, a) = s + a with f(s, a) = s, mu(s) = s
        // (A = 1, B = 1): r_{t+1} = 2 s_t, ||grad^t r_{t+1}||^2 = 4 > C ||grad r||^2 = 2.
        let (c_paper, c_fixed) = (
            c_constant(1.0, 1.0, BoundForm::Paper),
            c_constant(1.0, 1.0, BoundForm::Corrected),
        );
        let (lhs, grad_r_sq) = (4.0, 2.0);
        assert!(lhs > c_paper * grad_r_sq && lhs <= c_fixed * grad_r_sq);
    }

    #[test]
    fn report_takes_the_batch_maxima() {
        let r = BoundReport::from_samples(
            &[0.1, 0.4, 0.2],
            &[0.5, 0.9],
            &[1.5, 0.3],
            0.99,
            1.0,
            BoundForm::Paper,
        );
        assert_eq!((r.delta, r.a, r.b), (0.4, 0.9, 1.5));
        assert!((r.c - 0.81 * 2.25).abs() < 1e-12);
        assert!((r.gamma_sq_c - 0.9801 * 0.81 * 2.25).abs() < 1e-12);
        assert!(!r.premise && r.bound.is_infinite());
    }

    #[test]
    fn reward_gradient_norm_matches_finite_differences() {
        let mut r = rng(5);
        let cfg = DiscriminatorConfig {
            input: 4,
            hidden: vec![7, 5],
            slope: 0.1,
            spectral_norm: SpectralNormScope::Off,
        };
        let mut d = Discriminator::new(cfg, DType::F64, &Device::Cpu, &mut r).unwrap();
        for v in d.params().vars() {
            v.set(&randn(v.dims(), 1.2, &mut r)).unwrap();
        }
        let w = d.weights(false).unwrap();
        let x = randn(&[8, 4], 1.0, &mut r);
        for form in [
            RewardForm::Minimax,
            RewardForm::NonSaturating,
            RewardForm::Sum,
        ] {
            let an = reward_grad_norms(&w, &x, form).unwrap();
            for b in 0..8 {
                let xb = to_vec(&x.get(b).unwrap());
                let rew = |v: &[f64]| {
                    let t = Tensor::from_slice(v, (1, 4), &Device::Cpu).unwrap();
                    to_vec(&reward_from_logits(&w.logits(&t).unwrap(), form).unwrap())[0]
                };
                let fd: f64 = (0..4)
                    .map(|j| {
                        let (mut p, mut q) = (xb.clone(), xb.clone());
                        p[j] += 1e-6;
                        q[j] -= 1e-6;
                        ((rew(&p) - rew(&q)) / 2e-6).powi(2)
                    })
                    .sum::<f64>()
                    .sqrt();
                assert!(
                    (an[b] - fd).abs() < 1e-6 * (1.0 + fd),
                    "{form:?} row {b}: {} vs {fd}",
                    an[b]
                );
            }
            assert!(an.iter().any(|&v| v > 1e-3));
        }
        // Minimax: ||grad D|| / (1 - D).
        let gd = crate::diagnostics::discriminator_grad_norms(&w, &x).unwrap();
        let p = to_vec(&w.probabilities(&x).unwrap());
        let mm = reward_grad_norms(&w, &x, RewardForm::Minimax).unwrap();
        for b in 0..8 {
            assert!((mm[b] - gd[b] / (1.0 - p[b])).abs() < 1e-6 * (1.0 + mm[b]));
        }
    }
}
