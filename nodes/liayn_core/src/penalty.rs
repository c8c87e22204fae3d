//! Gradient penalties on the discriminator (docs/method.md "Losses"; paper eq. `varphilossgp`):
//!
//! ```text
//! R(k) = E_{x ~ zeta} [ (||grad_x D(x)|| - k)^2 ]            two-sided (default)
//! R(k) = E_{x ~ zeta} [ max(0, ||grad_x D(x)|| - k)^2 ]      one-sided
//! loss = lambda * R(k),  k = 1, lambda = 10
//! ```
//!
//! with `x = (s, a)` and the points `zeta`:
//! - WGAN-GP ("directed", default): `x = u x_agent + (1 - u) x_expert`, `u ~ U(0, 1)` per
//!   pair (option, the authors' reference: one `u` for the state part, another for the action);
//! - DRAGAN: `x = x_expert + eps`, `eps ~ N(0, 10 I)` (variance 10);
//! - NAGARD: `x = x_agent + eps`, `eps ~ N(0, 10 I)`;
//! - NoGP: no penalty.
//!
//! `grad_x D` is built by [`DiscriminatorWeights::logits_and_input_grad`] as explicit
//! differentiable ops, so the gradient of `R` w.r.t. `phi` (a gradient of a gradient) is a
//! first-order backward; see docs/decisions/0001-core-penalty-gradient.md. By default the
//! gradient is that of the probability `D = sigmoid(f)` (the paper: `D in [0, 1]`), that is
//! `D (1 - D) grad_x f`; [`PenaltyConfig::on_logit`] penalises `grad_x f` instead.
//!
//! The norm is `sqrt(|g|^2 + 1e-12)`, differentiable where `g = 0` (a saturated `D`).

use candle_core::{DType, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::DiscriminatorWeights;
use crate::{Error, Result};

/// Where the penalty is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PenaltyKind {
    /// Interpolates between agent and expert pairs (Gulrajani et al. 2017).
    WganGp,
    /// Perturbed expert pairs (Kodali et al. 2017).
    Dragan,
    /// Perturbed agent pairs (the paper's mirror of DRAGAN).
    Nagard,
    /// No penalty.
    NoGp,
}

/// The gradient penalty's options; `Default` is the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PenaltyConfig {
    /// `zeta`, WGAN-GP by default.
    pub kind: PenaltyKind,
    /// Target norm `k`, 1.
    pub k: f64,
    /// Scale `lambda`, 10.
    pub lambda: f64,
    /// `max(0, ||g|| - k)^2` instead of `(||g|| - k)^2`.
    pub one_sided: bool,
    /// WGAN-GP only: separate `u` for the state part and the action part (the reference).
    pub separate_u: bool,
    /// DRAGAN / NAGARD perturbation variance, 10.
    pub noise_variance: f64,
    /// Penalise the logit's gradient instead of `D`'s (off: the paper's `D in [0, 1]`).
    pub on_logit: bool,
}

impl Default for PenaltyConfig {
    fn default() -> Self {
        PenaltyConfig {
            kind: PenaltyKind::WganGp,
            k: 1.0,
            lambda: 10.0,
            one_sided: false,
            separate_u: false,
            noise_variance: 10.0,
            on_logit: false,
        }
    }
}

impl PenaltyConfig {
    /// Checks the domains of the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.k >= 0.0) {
            return Err(config_err("penalty.k", "k >= 0"));
        }
        if !(self.lambda >= 0.0) {
            return Err(config_err("penalty.lambda", "lambda >= 0"));
        }
        if !(self.noise_variance >= 0.0) {
            return Err(config_err("penalty.noise_variance", "variance >= 0"));
        }
        Ok(())
    }
}

/// Draws the penalty points `zeta` from equally sized agent and expert batches `[B, d]`
/// whose first `state_dim` columns are the state. `None` for NoGP. No gradient flows
/// through the points.
pub fn penalty_points<R: Rng + ?Sized>(
    cfg: &PenaltyConfig,
    agent: &Tensor,
    expert: &Tensor,
    state_dim: usize,
    rng: &mut R,
) -> Result<Option<Tensor>> {
    let (b, d) = agent.dims2()?;
    if expert.dims() != agent.dims() {
        return Err(Error::Shape {
            context: "penalty_points",
            expected: format!("{:?}", agent.dims()),
            got: format!("{:?}", expert.dims()),
        });
    }
    if state_dim > d {
        return Err(config_err("penalty.state_dim", "larger than the input"));
    }
    let (agent, expert) = (agent.detach(), expert.detach());
    let (dt, dev) = (agent.dtype(), agent.device().clone());
    let points = match cfg.kind {
        PenaltyKind::NoGp => return Ok(None),
        PenaltyKind::WganGp => {
            let mut u = vec![0f64; b * d];
            for row in u.chunks_exact_mut(d) {
                let u_s: f64 = rng.random();
                let u_a: f64 = if cfg.separate_u { rng.random() } else { u_s };
                row[..state_dim].fill(u_s);
                row[state_dim..].fill(u_a);
            }
            let u = Tensor::from_vec(u, (b, d), &dev)?.to_dtype(dt)?;
            // u * agent + (1 - u) * expert = expert + u * (agent - expert)
            (&expert + u.mul(&(&agent - &expert)?)?)?
        }
        PenaltyKind::Dragan | PenaltyKind::Nagard => {
            let std = cfg.noise_variance.sqrt();
            let eps: Vec<f64> = (0..b * d)
                .map(|_| std * rng.sample::<f64, _>(StandardNormal))
                .collect();
            let eps = Tensor::from_vec(eps, (b, d), &dev)?.to_dtype(dt)?;
            let base = if cfg.kind == PenaltyKind::Dragan {
                &expert
            } else {
                &agent
            };
            (base + eps)?
        }
    };
    Ok(Some(points))
}

/// `grad_x D(x)` (or `grad_x f(x)` with `on_logit`), `[B, d]`, differentiable w.r.t. `phi`.
pub fn input_gradient(w: &DiscriminatorWeights, x: &Tensor, on_logit: bool) -> Result<Tensor> {
    let (logits, g) = w.logits_and_input_grad(x)?;
    chain_sigmoid(&logits, &g, on_logit)
}

/// `grad_x D = D (1 - D) grad_x f` from the logits and `grad_x f` (unchanged with `on_logit`).
fn chain_sigmoid(logits: &Tensor, g: &Tensor, on_logit: bool) -> Result<Tensor> {
    if on_logit {
        return Ok(g.clone());
    }
    // dD/df = D (1 - D), from the logits with differentiable primitives (a sigmoid whose
    // own gradient stays finite at saturated logits).
    let p = crate::logistic::sigmoid(logits)?;
    let dsig = (&p * (1.0 - &p)?)?;
    Ok(g.broadcast_mul(&dsig.unsqueeze(1)?)?)
}

/// `||g||` per row, `[B]`, differentiable (see the module docs for the epsilon).
pub fn row_norms(g: &Tensor) -> Result<Tensor> {
    Ok((g.sqr()?.sum(1)? + 1e-12)?.sqrt()?)
}

/// What one penalty evaluation gives.
pub struct PenaltyOutput {
    /// `lambda * R(k)`, a scalar with its graph to `phi`.
    pub loss: Tensor,
    /// `R(k)` (without `lambda`).
    pub value: f64,
    /// Mean `||grad_x D||` over the points.
    pub grad_norm_mean: f64,
}

/// The penalty on `points` (see [`penalty_points`]).
pub fn gradient_penalty(
    w: &DiscriminatorWeights,
    points: &Tensor,
    cfg: &PenaltyConfig,
) -> Result<PenaltyOutput> {
    let (logits, g) = w.logits_and_input_grad(points)?;
    penalty_from_gradient(&logits, &g, cfg)
}

/// The penalty from the points' logits `[B]` and logit input gradients `[B, d]` (as given by
/// [`DiscriminatorWeights::evaluate`]).
pub fn penalty_from_gradient(
    logits: &Tensor,
    grad_f: &Tensor,
    cfg: &PenaltyConfig,
) -> Result<PenaltyOutput> {
    let norms = row_norms(&chain_sigmoid(logits, grad_f, cfg.on_logit)?)?;
    let excess = (&norms - cfg.k)?;
    let excess = if cfg.one_sided {
        excess.relu()?
    } else {
        excess
    };
    let r = excess.sqr()?.mean_all()?;
    let value = r.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    let grad_norm_mean = norms.mean_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    Ok(PenaltyOutput {
        loss: (r * cfg.lambda)?,
        value,
        grad_norm_mean,
    })
}

/// The soft C-validity pseudo-indicator `exp(-max(0, ||g|| - k)^2)` of each norm
/// (docs/method.md "Diagnostics"): 1 where the `k`-Lipschitz premise holds.
pub fn soft_c_validity(norms: &[f64], k: f64) -> Vec<f64> {
    norms
        .iter()
        .map(|&n| {
            let e = (n - k).max(0.0);
            (-e * e).exp()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{Discriminator, DiscriminatorConfig, SpectralNormScope};
    use crate::testutil::*;
    use candle_core::Device;

    fn small_d(scope: SpectralNormScope, seed: u64) -> Discriminator {
        let mut r = rng(seed);
        let cfg = DiscriminatorConfig {
            input: 5,
            hidden: vec![7, 6],
            slope: 0.1,
            spectral_norm: scope,
        };
        let mut d = Discriminator::new(cfg, DType::F64, &Device::Cpu, &mut r).unwrap();
        for v in d.params().vars() {
            v.set(&randn(v.dims(), 0.9, &mut r)).unwrap();
        }
        d.weights(true).unwrap();
        d
    }

    /// The gradient of a gradient: d(lambda R)/d phi by backward vs central differences
    /// of the penalty value, u frozen (the stored u, v are reused by `weights(false)`).
    #[test]
    fn penalty_gradient_wrt_phi_matches_finite_differences() {
        let cases = [
            (SpectralNormScope::AllLayers, false, false, 1.0),
            (SpectralNormScope::AllLayers, true, false, 0.05),
            (SpectralNormScope::HiddenOnly, false, true, 0.02),
            (SpectralNormScope::Off, true, true, 0.5),
        ];
        for (i, (scope, on_logit, one_sided, k)) in cases.into_iter().enumerate() {
            let mut d = small_d(scope, 100 + i as u64);
            let mut r = rng(200 + i as u64);
            let points = randn(&[9, 5], 1.0, &mut r);
            let cfg = PenaltyConfig {
                k,
                on_logit,
                one_sided,
                ..Default::default()
            };
            let out = gradient_penalty(&d.weights(false).unwrap(), &points, &cfg).unwrap();
            assert!(
                out.value > 1e-6,
                "case {i}: penalty inactive, the test would be vacuous"
            );
            let grads = out.loss.backward().unwrap();
            let vars = d.params().vars().to_vec();
            for (j, v) in vars.iter().enumerate() {
                // On the logit, the biases reach the penalty only through the (piecewise
                // constant) activation masks: no gradient, and the FD must then be 0 too.
                let an = match grads.get(v.as_tensor()) {
                    Some(g) => to_vec(g),
                    None => {
                        assert!(
                            on_logit && j % 2 == 1,
                            "case {i}: no gradient for param {j}"
                        );
                        vec![0.0; v.elem_count()]
                    }
                };
                let fd = finite_diff(v, 1e-6, || {
                    gradient_penalty(&d.weights(false).unwrap(), &points, &cfg)
                        .unwrap()
                        .loss
                        .to_scalar::<f64>()
                        .unwrap()
                });
                assert_close(&an, &fd, 1e-6, 1e-5, &format!("case {i} param {j}"));
            }
        }
    }

    #[test]
    fn probability_gradient_is_logit_gradient_times_dsigmoid() {
        let mut d = small_d(SpectralNormScope::AllLayers, 7);
        let w = d.weights(false).unwrap();
        let x = Var::from_tensor(&randn(&[4, 5], 1.0, &mut rng(8))).unwrap();
        let g = to_vec(&input_gradient(&w, x.as_tensor(), false).unwrap());
        // Autograd of sum D(x) w.r.t. x is the same row-wise gradient.
        let p = w.probabilities(x.as_tensor()).unwrap();
        let auto = p.sum_all().unwrap().backward().unwrap();
        assert_close(
            &g,
            &to_vec(auto.get(x.as_tensor()).unwrap()),
            1e-12,
            1e-9,
            "grad D",
        );
    }
    use candle_core::Var;

    #[test]
    fn points_lie_where_each_variant_puts_them() {
        let mut r = rng(9);
        let agent = randn(&[2000, 3], 1.0, &mut r);
        let expert = (randn(&[2000, 3], 1.0, &mut r) + 5.0).unwrap();
        let (a, e) = (to_vec(&agent), to_vec(&expert));
        // WGAN-GP, one u per pair: every row is on the segment with a single u.
        let cfg = PenaltyConfig::default();
        let x = to_vec(
            &penalty_points(&cfg, &agent, &expert, 2, &mut r)
                .unwrap()
                .unwrap(),
        );
        let mut us = Vec::new();
        for i in 0..2000 {
            let u: Vec<f64> = (0..3)
                .map(|j| (x[i * 3 + j] - e[i * 3 + j]) / (a[i * 3 + j] - e[i * 3 + j]))
                .collect();
            assert!(
                u.iter()
                    .all(|&v| (v - u[0]).abs() < 1e-9 && (0.0..=1.0).contains(&v)),
                "{u:?}"
            );
            us.push(u[0]);
        }
        let mean_u = us.iter().sum::<f64>() / us.len() as f64;
        assert!((mean_u - 0.5).abs() < 0.03, "u not uniform: mean {mean_u}");
        // Separate u: state columns share one u, the action column has its own.
        let cfg = PenaltyConfig {
            separate_u: true,
            ..Default::default()
        };
        let x = to_vec(
            &penalty_points(&cfg, &agent, &expert, 2, &mut r)
                .unwrap()
                .unwrap(),
        );
        let mut differ = 0;
        for i in 0..2000 {
            let u = |j: usize| (x[i * 3 + j] - e[i * 3 + j]) / (a[i * 3 + j] - e[i * 3 + j]);
            assert!((u(0) - u(1)).abs() < 1e-9);
            differ += ((u(0) - u(2)).abs() > 1e-6) as usize;
        }
        assert!(differ > 1900);
        // DRAGAN: around the expert with variance 10; NAGARD: around the agent.
        for (kind, base) in [(PenaltyKind::Dragan, &e), (PenaltyKind::Nagard, &a)] {
            let cfg = PenaltyConfig {
                kind,
                ..Default::default()
            };
            let x = to_vec(
                &penalty_points(&cfg, &agent, &expert, 2, &mut r)
                    .unwrap()
                    .unwrap(),
            );
            let n = x.len() as f64;
            let mean: f64 = x.iter().zip(base.iter()).map(|(p, b)| p - b).sum::<f64>() / n;
            let var: f64 = x
                .iter()
                .zip(base.iter())
                .map(|(p, b)| (p - b - mean).powi(2))
                .sum::<f64>()
                / n;
            assert!(
                mean.abs() < 0.15 && (var - 10.0).abs() < 0.6,
                "{kind:?}: mean {mean} var {var}"
            );
        }
        let none = PenaltyConfig {
            kind: PenaltyKind::NoGp,
            ..Default::default()
        };
        assert!(penalty_points(&none, &agent, &expert, 2, &mut r)
            .unwrap()
            .is_none());
    }

    #[test]
    fn one_sided_penalty_ignores_small_gradients_and_two_sided_does_not() {
        let mut d = small_d(SpectralNormScope::AllLayers, 11);
        // Converge the power iteration: one step may underestimate sigma.
        for _ in 0..100 {
            d.weights(true).unwrap();
        }
        let w = d.weights(false).unwrap();
        let x = randn(&[16, 5], 1.0, &mut rng(12));
        // With SN every layer, ||grad D|| <= 1/4 < k = 1.
        let one = PenaltyConfig {
            one_sided: true,
            ..Default::default()
        };
        let two = PenaltyConfig::default();
        let p1 = gradient_penalty(&w, &x, &one).unwrap();
        let p2 = gradient_penalty(&w, &x, &two).unwrap();
        assert!(p1.grad_norm_mean < 0.25);
        assert_eq!(p1.value, 0.0);
        assert!(p2.value > 0.5, "{}", p2.value);
        let lam = PenaltyConfig {
            lambda: 3.0,
            ..Default::default()
        };
        let p3 = gradient_penalty(&w, &x, &lam).unwrap();
        assert!((p3.loss.to_scalar::<f64>().unwrap() - 3.0 * p2.value).abs() < 1e-12);
    }

    #[test]
    fn soft_indicator_is_one_inside_and_decays_outside() {
        let v = soft_c_validity(&[0.2, 1.0, 2.0, 3.0], 1.0);
        assert_eq!(&v[..2], &[1.0, 1.0]);
        assert!((v[2] - (-1f64).exp()).abs() < 1e-15 && (v[3] - (-4f64).exp()).abs() < 1e-15);
    }
}
