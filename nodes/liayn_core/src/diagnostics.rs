//! The Lipschitz diagnostics (docs/method.md "Diagnostics"; paper section "Diagnosing C-validity" and
//! figure "purplepsi"), exact and per sample:
//!
//! ```text
//! G       = ||d f_psi(s, a) / d(s, a)||_F          Jacobian n x (n + m), raw (s, a)
//! M       = ||d mu_theta(s) / ds||_F               Jacobian m x n, through LayerNorm and tanh
//! H       = gamma^2 G^2 max(1, M^2)                the paper's relaxation of gamma^2 C
//! 1_C     = exp(-max(0, ||grad_{s,a} D(s, a)|| - k)^2)     soft C-validity, a = mu(s)
//! ```
//!
//! [`JacobianNorm::SumProxy`] replaces a Frobenius norm by `||J^T 1||_2` (the gradient of the
//! summed outputs), the authors' reference's cheaper proxy; it is neither a bound nor an
//! estimate of `||J||_F` in general (`||J^T 1|| <= sqrt(rows) ||J||_F`; it can be 0 while
//! `||J||_F > 0`).
//!
//! How the Jacobians are computed: reverse mode, all output rows at once. A batch of
//! cotangent matrices `V` (`[B, k, out]`, `k` rows per sample: the identity for the full
//! Jacobian, one row of ones for the proxy) is pulled back through the layers with the exact
//! vector-Jacobian products of each piece (per sample `b`, `W` shared):
//!
//! ```text
//! output scaling (actor)   V <- V diag(half * (1 - tanh(z)^2))
//! activation               V <- V diag(act'(z_b))               act' a 0/1 (or slope) mask
//! LayerNorm                G = V diag(gamma),
//!                          V <- rstd_b (G - mean_j G - xhat_b * mean_j(G xhat_b))   (row-wise)
//! linear                   V <- V W                              ([B k, out] x [out, in])
//! input map                V <- V diag(d norm(s) / ds)           (observation normaliser)
//! ```
//!
//! Why reverse mode: its cost is `B k sum_l h_l h_{l-1}` multiply-adds with `k` the output
//! size, against `k = input size` for forward mode (explicit Jacobian products from the
//! input): `n < n + m` rows for `f_psi` and `m < n` for `mu` (3 against 11 on Hopper), and
//! each pull-back is one dense `[B k, out] x [out, in]` matmul instead of `k` separate
//! backward passes through candle's graph. Batches are cut in row chunks so that `B k h`
//! stays below [`MAX_CHUNK_ELEMS`] (Humanoid: `k = 376`).

use candle_core::{DType, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::forward_model::{standardize_state, ForwardModel, ForwardTarget};
use crate::nets::{Actor, DiscriminatorWeights, Mlp};
use crate::normalizer::RunningMeanStd;
use crate::ops::{Activation, LAYER_NORM_EPS};
use crate::penalty::{input_gradient, row_norms, soft_c_validity};
use crate::reward::RewardForm;
use crate::{Error, Result};

/// The most cotangent entries (`rows * k * widest layer`) pulled back at once.
pub const MAX_CHUNK_ELEMS: usize = 1 << 22;

/// How a Jacobian becomes one number per sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum JacobianNorm {
    /// `||J||_F`, the paper's.
    #[default]
    Frobenius,
    /// `||J^T 1||_2`, the authors' reference.
    SumProxy,
}

/// One layer of an [`Mlp`] member, read from its parameter set (no graph).
struct LayerView {
    /// `[out, in]`.
    w: Tensor,
    /// `[1, out]`.
    bias: Tensor,
    /// `(gamma, beta)`, each `[1, out]`.
    ln: Option<(Tensor, Tensor)>,
    act: Activation,
}

fn layer_views(mlp: &Mlp, member: usize) -> Result<Vec<LayerView>> {
    let cfg = mlp.config();
    if member >= cfg.members {
        return Err(config_err(
            "diagnostics.member",
            format!("{member} >= {}", cfg.members),
        ));
    }
    let (vars, names) = (mlp.params().vars(), mlp.params().names());
    let n_layers = cfg.hidden.len() + 1;
    if vars.len() != 2 * n_layers {
        return Err(Error::Shape {
            context: "diagnostics::layer_views",
            expected: format!("{} parameter tensors", 2 * n_layers),
            got: vars.len().to_string(),
        });
    }
    let mut out = Vec::with_capacity(n_layers);
    for l in 0..n_layers {
        // The layout of `Mlp::new`: `l{l}.weight` [E, out, in], `l{l}.affine` [E, rows, out].
        if names[2 * l] != format!("l{l}.weight") || names[2 * l + 1] != format!("l{l}.affine") {
            return Err(Error::Shape {
                context: "diagnostics::layer_views",
                expected: format!("l{l}.weight, l{l}.affine"),
                got: format!("{}, {}", names[2 * l], names[2 * l + 1]),
            });
        }
        let w = vars[2 * l]
            .as_detached_tensor()
            .narrow(0, member, 1)?
            .squeeze(0)?;
        let p = vars[2 * l + 1]
            .as_detached_tensor()
            .narrow(0, member, 1)?
            .squeeze(0)?;
        let hidden = l + 1 < n_layers;
        let ln = if hidden && cfg.layer_norm {
            Some((p.narrow(0, 1, 1)?, p.narrow(0, 2, 1)?))
        } else {
            None
        };
        out.push(LayerView {
            w,
            bias: p.narrow(0, 0, 1)?,
            ln,
            act: if hidden {
                cfg.activation
            } else {
                Activation::Identity
            },
        });
    }
    Ok(out)
}

/// What the pull-back needs from the forward pass of one layer.
struct LayerTape {
    /// `act'(z)`, `[B, out]` (`None` for the identity).
    mask: Option<Tensor>,
    /// `xhat [B, out]`, `rstd [B, 1]`.
    ln: Option<(Tensor, Tensor)>,
}

/// The forward pass with the quantities of the backward kept; returns the output `[B, out]`.
fn forward_taped(layers: &[LayerView], x: &Tensor) -> Result<(Tensor, Vec<LayerTape>)> {
    let mut a = x.clone();
    let mut tapes = Vec::with_capacity(layers.len());
    for l in layers {
        let h = a.matmul(&l.w.t()?)?.broadcast_add(&l.bias)?;
        let (z, ln) = match &l.ln {
            Some((gamma, beta)) => {
                let c = h.broadcast_sub(&h.mean_keepdim(1)?)?;
                let rstd = (c.sqr()?.mean_keepdim(1)? + LAYER_NORM_EPS)?
                    .sqrt()?
                    .recip()?;
                let xhat = c.broadcast_mul(&rstd)?;
                let z = xhat.broadcast_mul(gamma)?.broadcast_add(beta)?;
                (z, Some((xhat, rstd)))
            }
            None => (h, None),
        };
        let mask = match l.act {
            Activation::Identity => None,
            act => Some(act.derivative(&z)?),
        };
        a = l.act.apply(&z)?;
        tapes.push(LayerTape { mask, ln });
    }
    Ok((a, tapes))
}

/// Pulls the cotangents `v` (`[B, k, out]`) back to the input: `[B, k, in]`.
fn pull_back(layers: &[LayerView], tapes: &[LayerTape], mut v: Tensor) -> Result<Tensor> {
    let (b, k, _) = v.dims3()?;
    for (l, t) in layers.iter().zip(tapes).rev() {
        if let Some(mask) = &t.mask {
            v = v.broadcast_mul(&mask.unsqueeze(1)?)?;
        }
        if let (Some((gamma, _)), Some((xhat, rstd))) = (&l.ln, &t.ln) {
            let g = v.broadcast_mul(&gamma.unsqueeze(0)?)?;
            let xhat = xhat.unsqueeze(1)?; // [B, 1, out]
            let mean_g = g.mean_keepdim(2)?;
            let mean_gx = g.broadcast_mul(&xhat)?.mean_keepdim(2)?;
            v = g
                .broadcast_sub(&mean_g)?
                .sub(&xhat.broadcast_mul(&mean_gx)?)?
                .broadcast_mul(&rstd.unsqueeze(1)?)?;
        }
        let (out, inp) = l.w.dims2()?;
        v = v
            .reshape((b * k, out))?
            .matmul(&l.w)?
            .reshape((b, k, inp))?;
    }
    Ok(v)
}

/// Rows per chunk so that `rows * k * widest` stays under [`MAX_CHUNK_ELEMS`].
fn chunk_rows(layers: &[LayerView], k: usize) -> usize {
    let widest = layers
        .iter()
        .flat_map(|l| l.w.dims().to_vec())
        .max()
        .unwrap_or(1);
    (MAX_CHUNK_ELEMS / (k.max(1) * widest)).max(1)
}

/// Runs `per_chunk(x_chunk) -> [rows, ...]` over row chunks of `x` and concatenates.
fn by_chunks(
    x: &Tensor,
    rows: usize,
    mut per_chunk: impl FnMut(&Tensor) -> Result<Tensor>,
) -> Result<Tensor> {
    let b = x.dim(0)?;
    if b <= rows {
        return per_chunk(x);
    }
    let mut parts = Vec::with_capacity(b.div_ceil(rows));
    let mut start = 0;
    while start < b {
        let len = rows.min(b - start);
        parts.push(per_chunk(&x.narrow(0, start, len)?)?);
        start += len;
    }
    Ok(Tensor::cat(&parts, 0)?)
}

/// The seed of the pull-back at the network's output `[B, out]`: `diag(d)` per sample for the
/// full Jacobian (`[B, out, out]`), `d^T` for the proxy (`[B, 1, out]`); `d` the derivative of
/// an element-wise output map (ones: none).
fn seed(d: &Tensor, norm: JacobianNorm) -> Result<Tensor> {
    let (_, out) = d.dims2()?;
    Ok(match norm {
        JacobianNorm::Frobenius => {
            let eye = Tensor::eye(out, d.dtype(), d.device())?.unsqueeze(0)?;
            eye.broadcast_mul(&d.unsqueeze(2)?)?
        }
        JacobianNorm::SumProxy => d.unsqueeze(1)?,
    })
}

/// `sqrt(sum_{i,j} J_ij^2)` per sample of `[B, k, in]`, as f64.
fn frobenius_rows(j: &Tensor) -> Result<Vec<f64>> {
    Ok(j.to_dtype(DType::F64)?
        .sqr()?
        .sum(2)?
        .sum(1)?
        .sqrt()?
        .to_vec1::<f64>()?)
}

/// The exact per-sample Jacobian `d MLP(x) / dx` of member `member`, `[B, out, in]`.
pub fn mlp_jacobian(mlp: &Mlp, member: usize, x: &Tensor) -> Result<Tensor> {
    let layers = layer_views(mlp, member)?;
    let out = mlp.config().output;
    by_chunks(x, chunk_rows(&layers, out), |x| {
        let (y, tapes) = forward_taped(&layers, x)?;
        pull_back(
            &layers,
            &tapes,
            seed(&y.ones_like()?, JacobianNorm::Frobenius)?,
        )
    })
}

/// The pieces of the actor's Jacobian: `(pulled-back cotangents [B, k, n], actions [B, m])`.
fn actor_pull_back(
    actor: &Actor,
    s: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
    norm: JacobianNorm,
) -> Result<(Tensor, Tensor)> {
    let layers = layer_views(actor.mlp(), 0)?;
    let (x, dx) = match obs_norm {
        Some(n) => standardize_state(s, n)?,
        None => (s.clone(), s.ones_like()?),
    };
    let b = actor.bounds();
    let (dt, dev) = (s.dtype(), s.device());
    let half: Vec<f64> = b
        .low
        .iter()
        .zip(&b.high)
        .map(|(l, h)| (h - l) / 2.0)
        .collect();
    let mid: Vec<f64> = b
        .low
        .iter()
        .zip(&b.high)
        .map(|(l, h)| (h + l) / 2.0)
        .collect();
    let half = Tensor::from_slice(&half, (1, half.len()), dev)?.to_dtype(dt)?;
    let mid = Tensor::from_slice(&mid, (1, mid.len()), dev)?.to_dtype(dt)?;
    let k = match norm {
        JacobianNorm::Frobenius => b.dim(),
        JacobianNorm::SumProxy => 1,
    };
    let rows = chunk_rows(&layers, k);
    let mut actions = Vec::new();
    let v = by_chunks(&Tensor::cat(&[&x, &dx], 1)?, rows, |xdx| {
        let n = xdx.dim(1)? / 2;
        let (x, dx) = (xdx.narrow(1, 0, n)?, xdx.narrow(1, n, n)?);
        let (z, tapes) = forward_taped(&layers, &x)?;
        let t = z.tanh()?;
        actions.push(t.broadcast_mul(&half)?.broadcast_add(&mid)?);
        // d mu / dz = half * (1 - tanh(z)^2)
        let d = (1.0 - t.sqr()?)?.broadcast_mul(&half)?;
        let v = pull_back(&layers, &tapes, seed(&d, norm)?)?;
        Ok(v.broadcast_mul(&dx.unsqueeze(1)?)?)
    })?;
    Ok((v, Tensor::cat(&actions, 0)?))
}

/// The exact per-sample Jacobian `d mu_theta(s) / ds`, `[B, m, n]`. With `obs_norm`, `s` is
/// the raw stored state and the actor sees `norm(s)` (the Jacobian includes the normaliser);
/// without, `s` is the actor's input itself.
pub fn actor_jacobian(
    actor: &Actor,
    s: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
) -> Result<Tensor> {
    Ok(actor_pull_back(actor, s, obs_norm, JacobianNorm::Frobenius)?.0)
}

/// `||d mu / ds||` per sample (see [`actor_jacobian`]) and the actions `mu(s)` `[B, m]`.
pub fn actor_jacobian_norms(
    actor: &Actor,
    s: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
    norm: JacobianNorm,
) -> Result<(Vec<f64>, Tensor)> {
    let (v, a) = actor_pull_back(actor, s, obs_norm, norm)?;
    Ok((frobenius_rows(&v)?, a))
}

/// The pulled-back cotangents of `f_psi` w.r.t. the raw `(s, a)`, `[B, k, n + m]`.
fn forward_model_pull_back(
    fm: &ForwardModel,
    s: &Tensor,
    a: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
    norm: JacobianNorm,
) -> Result<Tensor> {
    let layers = layer_views(fm.mlp(), 0)?;
    let (x, dx) = fm.input(s, a, obs_norm)?;
    let (n, m) = (fm.config().state_dim, fm.config().action_dim);
    let k = match norm {
        JacobianNorm::Frobenius => n,
        JacobianNorm::SumProxy => 1,
    };
    let v = by_chunks(
        &Tensor::cat(&[&x, &dx], 1)?,
        chunk_rows(&layers, k),
        |xdx| {
            let (x, dx) = (xdx.narrow(1, 0, n + m)?, xdx.narrow(1, n + m, n + m)?);
            let (y, tapes) = forward_taped(&layers, &x)?;
            let v = pull_back(&layers, &tapes, seed(&y.ones_like()?, norm)?)?;
            Ok(v.broadcast_mul(&dx.unsqueeze(1)?)?)
        },
    )?;
    if fm.config().target == ForwardTarget::NextState {
        return Ok(v);
    }
    // f = s + MLP: add d s / d(s, a) = [I_n, 0] (or its row sums [1_n, 0] for the proxy).
    let (dt, dev) = (v.dtype(), v.device());
    let ident = match norm {
        JacobianNorm::Frobenius => Tensor::cat(
            &[&Tensor::eye(n, dt, dev)?, &Tensor::zeros((n, m), dt, dev)?],
            1,
        )?,
        JacobianNorm::SumProxy => Tensor::cat(
            &[
                &Tensor::ones((1, n), dt, dev)?,
                &Tensor::zeros((1, m), dt, dev)?,
            ],
            1,
        )?,
    };
    Ok(v.broadcast_add(&ident.unsqueeze(0)?)?)
}

/// The exact per-sample Jacobian `d f_psi(s, a) / d(s, a)` of the next-state function,
/// `[B, n, n + m]`, w.r.t. the raw state and action (see [`crate::forward_model`]).
pub fn forward_model_jacobian(
    fm: &ForwardModel,
    s: &Tensor,
    a: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
) -> Result<Tensor> {
    forward_model_pull_back(fm, s, a, obs_norm, JacobianNorm::Frobenius)
}

/// `G` per sample: `||d f_psi / d(s, a)||_F` (or the proxy).
pub fn forward_model_jacobian_norms(
    fm: &ForwardModel,
    s: &Tensor,
    a: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
    norm: JacobianNorm,
) -> Result<Vec<f64>> {
    frobenius_rows(&forward_model_pull_back(fm, s, a, obs_norm, norm)?)
}

/// `H = gamma^2 G^2 max(1, M^2)` per sample (figure "purplepsi").
pub fn h_values(gamma: f64, g: &[f64], actor_norms: &[f64]) -> Vec<f64> {
    g.iter()
        .zip(actor_norms)
        .map(|(g, m)| gamma * gamma * g * g * (m * m).max(1.0))
        .collect()
}

/// `||grad_x D(x)||` per row of `x = (s, a)` (`D` the probability, as the penalty's).
pub fn discriminator_grad_norms(w: &DiscriminatorWeights, x: &Tensor) -> Result<Vec<f64>> {
    Ok(row_norms(&input_gradient(w, &x.detach(), false)?.detach())?
        .to_dtype(DType::F64)?
        .to_vec1::<f64>()?)
}

/// The soft C-validity indicator `exp(-max(0, ||grad_x D|| - k)^2)` per row of `x`.
pub fn c_validity(w: &DiscriminatorWeights, x: &Tensor, k: f64) -> Result<Vec<f64>> {
    Ok(soft_c_validity(&discriminator_grad_norms(w, x)?, k))
}

/// Mean, min and max of a batch of values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

impl Stats {
    /// `None` for an empty batch.
    pub fn of(v: &[f64]) -> Option<Stats> {
        if v.is_empty() {
            return None;
        }
        Some(Stats {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// The diagnostics' options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticsConfig {
    /// Discount `gamma` inside `H`, 0.99.
    pub gamma: f64,
    /// The penalty's target norm `k` inside the indicator, 1.
    pub k: f64,
    /// Frobenius (paper) or the reference's proxy, for `G` and `M`.
    pub norm: JacobianNorm,
    /// The reward form whose Lipschitz estimate `delta` is reported.
    pub reward_form: RewardForm,
}

impl Default for DiagnosticsConfig {
    fn default() -> Self {
        DiagnosticsConfig {
            gamma: 0.99,
            k: 1.0,
            norm: JacobianNorm::Frobenius,
            reward_form: RewardForm::Minimax,
        }
    }
}

/// Batch statistics of every diagnostic, at pairs `(s, mu(s))`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// Soft C-validity `1_C`.
    pub c_validity: Stats,
    /// `||grad_{s,a} D||`.
    pub d_grad_norm: Stats,
    /// `||grad_{s,a} r||`, the reward's Lipschitz estimate `delta` (see [`crate::bound`]).
    pub reward_grad_norm: Stats,
    /// `M = ||d mu / ds||`.
    pub actor_jacobian: Stats,
    /// `G` (with a forward model).
    pub g: Option<Stats>,
    /// `H` (with a forward model).
    pub h: Option<Stats>,
}

impl Diagnostics {
    /// Flat `(name, value)` pairs, `c_validity.mean`, `g.max`, ... (the Lipschitz message).
    pub fn named(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        let mut push = |name: &str, s: &Stats| {
            out.push((format!("{name}.mean"), s.mean));
            out.push((format!("{name}.min"), s.min));
            out.push((format!("{name}.max"), s.max));
        };
        push("c_validity", &self.c_validity);
        push("d_grad_norm", &self.d_grad_norm);
        push("reward_grad_norm", &self.reward_grad_norm);
        push("actor_jacobian", &self.actor_jacobian);
        if let Some(g) = &self.g {
            push("g", g);
        }
        if let Some(h) = &self.h {
            push("h", h);
        }
        out
    }
}

/// Every diagnostic at the raw stored states `s` (`[B, n]`) with the clean policy's actions
/// `a = mu(norm(s))`. `D` and `f_psi` see the raw `(s, a)`.
pub fn diagnose(
    cfg: &DiagnosticsConfig,
    actor: &Actor,
    d: &DiscriminatorWeights,
    fm: Option<&ForwardModel>,
    s: &Tensor,
    obs_norm: Option<&RunningMeanStd>,
) -> Result<Diagnostics> {
    let empty = || Error::NotEnoughData("diagnostics of an empty batch".into());
    let (mu_norms, a) = actor_jacobian_norms(actor, s, obs_norm, cfg.norm)?;
    let x = Tensor::cat(&[s, &a], 1)?;
    let d_norms = discriminator_grad_norms(d, &x)?;
    let r_norms = crate::bound::reward_grad_norms(d, &x, cfg.reward_form)?;
    let (g, h) = match fm {
        Some(fm) => {
            let g = forward_model_jacobian_norms(fm, s, &a, obs_norm, cfg.norm)?;
            let h = h_values(cfg.gamma, &g, &mu_norms);
            (Stats::of(&g), Stats::of(&h))
        }
        None => (None, None),
    };
    Ok(Diagnostics {
        c_validity: Stats::of(&soft_c_validity(&d_norms, cfg.k)).ok_or_else(empty)?,
        d_grad_norm: Stats::of(&d_norms).ok_or_else(empty)?,
        reward_grad_norm: Stats::of(&r_norms).ok_or_else(empty)?,
        actor_jacobian: Stats::of(&mu_norms).ok_or_else(empty)?,
        g,
        h,
    })
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // per-row finite differences read best indexed
mod tests {
    use super::*;
    use crate::forward_model::ForwardModelConfig;
    use crate::nets::{ActionBounds, Discriminator, DiscriminatorConfig, SpectralNormScope};
    use crate::testutil::*;
    use candle_core::{Device, Var};

    /// Central differences of a vector function of one row: `J[i][j] = d out_i / d x_j`.
    fn fd_jacobian(x: &[f64], h: f64, f: &dyn Fn(&[f64]) -> Vec<f64>) -> Vec<Vec<f64>> {
        let out = f(x).len();
        let mut jac = vec![vec![0.0; x.len()]; out];
        for j in 0..x.len() {
            let (mut p, mut q) = (x.to_vec(), x.to_vec());
            p[j] += h;
            q[j] -= h;
            let (fp, fq) = (f(&p), f(&q));
            for i in 0..out {
                jac[i][j] = (fp[i] - fq[i]) / (2.0 * h);
            }
        }
        jac
    }

    fn row(t: &Tensor, b: usize) -> Vec<f64> {
        to_vec(&t.get(b).unwrap())
    }

    fn one_row(v: &[f64]) -> Tensor {
        Tensor::from_slice(v, (1, v.len()), &Device::Cpu).unwrap()
    }

    /// Perturbs every parameter so that no structure of the initialisation (zero biases,
    /// unit LayerNorm gains) hides a missing term.
    fn scramble(params: &crate::nets::ParamSet, scale: f64, seed: u64) {
        let mut r = rng(seed);
        for v in params.vars() {
            let noisy = (v.as_tensor() + randn(v.dims(), scale, &mut r)).unwrap();
            v.set(&noisy).unwrap();
        }
    }

    fn frob(j: &[Vec<f64>]) -> f64 {
        j.iter().flatten().map(|x| x * x).sum::<f64>().sqrt()
    }

    fn column_sums_norm(j: &[Vec<f64>]) -> f64 {
        (0..j[0].len())
            .map(|c| j.iter().map(|r| r[c]).sum::<f64>().powi(2))
            .sum::<f64>()
            .sqrt()
    }

    fn forward_model(target: ForwardTarget, act: Activation, seed: u64) -> ForwardModel {
        forward_model_m(target, act, 2, seed)
    }

    fn forward_model_m(
        target: ForwardTarget,
        act: Activation,
        m: usize,
        seed: u64,
    ) -> ForwardModel {
        let cfg = ForwardModelConfig {
            hidden: vec![9, 7],
            activation: act,
            target,
            ..ForwardModelConfig::paper(4, m)
        };
        let fm = ForwardModel::new(cfg, DType::F64, &Device::Cpu, &mut rng(seed)).unwrap();
        scramble(fm.params(), 0.3, seed + 1);
        fm
    }

    fn normaliser(seed: u64) -> RunningMeanStd {
        let mut n = RunningMeanStd::new(3); // the 4th state column is a flag
        let data: Vec<f32> = to_vec(&randn(&[50, 3], 2.0, &mut rng(seed)))
            .into_iter()
            .map(|x| x as f32)
            .collect();
        n.update(&data).unwrap();
        n
    }

    #[test]
    fn g_matches_finite_differences_of_the_full_jacobian() {
        let cases = [
            (ForwardTarget::NextState, Activation::Relu, false),
            (ForwardTarget::Delta, Activation::Relu, true),
            (ForwardTarget::NextState, Activation::LeakyRelu(0.1), true),
            (ForwardTarget::Delta, Activation::LeakyRelu(0.1), false),
        ];
        for (c, (target, act, with_norm)) in cases.into_iter().enumerate() {
            let fm = forward_model(target, act, 10 + c as u64);
            let norm = with_norm.then(|| normaliser(20 + c as u64));
            let mut r = rng(30 + c as u64);
            let s = randn(&[6, 4], 1.0, &mut r);
            let a = randn(&[6, 2], 1.0, &mut r);
            let jac = forward_model_jacobian(&fm, &s, &a, norm.as_ref()).unwrap();
            assert_eq!(jac.dims(), &[6, 4, 6]);
            let g =
                forward_model_jacobian_norms(&fm, &s, &a, norm.as_ref(), JacobianNorm::Frobenius)
                    .unwrap();
            let proxy =
                forward_model_jacobian_norms(&fm, &s, &a, norm.as_ref(), JacobianNorm::SumProxy)
                    .unwrap();
            for b in 0..6 {
                let x: Vec<f64> = [row(&s, b), row(&a, b)].concat();
                let f = |x: &[f64]| -> Vec<f64> {
                    to_vec(
                        &fm.predict(&one_row(&x[..4]), &one_row(&x[4..]), norm.as_ref())
                            .unwrap(),
                    )
                };
                let fd = fd_jacobian(&x, 1e-6, &f);
                let an = row(&jac, b);
                assert_close(&an, &fd.concat(), 1e-7, 1e-6, &format!("case {c} row {b}"));
                assert!((g[b] - frob(&fd)).abs() < 1e-6 * (1.0 + frob(&fd)));
                // The proxy is ||J^T 1||, the gradient of the summed outputs.
                let fd_sum = fd_jacobian(&x, 1e-6, &|x| vec![f(x).iter().sum()]);
                let want = frob(&fd_sum);
                assert!(
                    (proxy[b] - want).abs() < 1e-6 * (1.0 + want),
                    "{} vs {want}",
                    proxy[b]
                );
                assert!((want - column_sums_norm(&fd)).abs() < 1e-6 * (1.0 + want));
            }
            // Non-trivial: the identity of Delta and the normaliser both change G.
            assert!(g.iter().all(|&v| v > 1e-3));
        }
    }

    fn actor(seed: u64) -> Actor {
        let bounds = ActionBounds {
            low: vec![-2.0, 0.0, -1.0],
            high: vec![2.0, 1.0, 3.0],
        };
        let a = Actor::new(
            4,
            bounds,
            vec![10, 8],
            DType::F64,
            &Device::Cpu,
            &mut rng(seed),
        )
        .unwrap();
        // Larger output weights push tanh off its linear part; LayerNorm gains and shifts
        // away from (1, 0).
        scramble(a.params(), 0.5, seed + 1);
        a
    }

    #[test]
    fn actor_jacobian_matches_finite_differences_through_layer_norm_and_tanh() {
        for (c, with_norm) in [false, true].into_iter().enumerate() {
            let actor = actor(40 + c as u64);
            let norm = with_norm.then(|| normaliser(50));
            let s = randn(&[5, 4], 1.5, &mut rng(60 + c as u64));
            let jac = actor_jacobian(&actor, &s, norm.as_ref()).unwrap();
            assert_eq!(jac.dims(), &[5, 3, 4]);
            let (m, a) =
                actor_jacobian_norms(&actor, &s, norm.as_ref(), JacobianNorm::Frobenius).unwrap();
            let (proxy, _) =
                actor_jacobian_norms(&actor, &s, norm.as_ref(), JacobianNorm::SumProxy).unwrap();
            let input = |x: &Tensor| match &norm {
                Some(n) => standardize_state(x, n).unwrap().0,
                None => x.clone(),
            };
            // The actions returned are the actor's own.
            assert_close(
                &to_vec(&a),
                &to_vec(&actor.forward(&input(&s)).unwrap()),
                1e-12,
                1e-10,
                "mu",
            );
            let mut saturated = 0;
            for b in 0..5 {
                let f = |x: &[f64]| to_vec(&actor.forward(&input(&one_row(x))).unwrap());
                let fd = fd_jacobian(&row(&s, b), 1e-6, &f);
                assert_close(
                    &row(&jac, b),
                    &fd.concat(),
                    1e-7,
                    1e-6,
                    &format!("case {c} row {b}"),
                );
                assert!((m[b] - frob(&fd)).abs() < 1e-6 * (1.0 + frob(&fd)));
                let want = column_sums_norm(&fd);
                assert!((proxy[b] - want).abs() < 1e-6 * (1.0 + want));
                // tanh is off its linear part somewhere: |mu - mid| / half > 0.5.
                let mu = f(&row(&s, b));
                saturated += (((mu[0]) / 2.0).abs() > 0.5) as usize;
            }
            assert!(
                saturated > 0,
                "tanh never left its linear part: a weak test"
            );
        }
    }

    #[test]
    fn mlp_jacobian_of_twin_members_differ_and_match_fd() {
        let mut r = rng(70);
        let critic =
            crate::nets::TwinCritic::new(3, 2, vec![6, 5], DType::F64, &Device::Cpu, &mut r)
                .unwrap();
        scramble(critic.params(), 0.3, 71);
        let x = randn(&[3, 5], 1.0, &mut r);
        for e in 0..2 {
            let jac = mlp_jacobian(critic.mlp(), e, &x).unwrap();
            let xv = Var::from_tensor(&x).unwrap();
            let q = critic.mlp().forward(xv.as_tensor()).unwrap();
            let g = q.get(e).unwrap().sum_all().unwrap().backward().unwrap();
            // Each row's output depends on its own input only: the batch-summed gradient is
            // the per-row Jacobian.
            assert_close(
                &to_vec(&jac),
                &to_vec(g.get(xv.as_tensor()).unwrap()),
                1e-12,
                1e-10,
                &format!("member {e}"),
            );
        }
        assert!(mlp_jacobian(critic.mlp(), 2, &x).is_err());
    }

    #[test]
    fn chunked_batches_equal_one_pass() {
        let fm = forward_model(ForwardTarget::NextState, Activation::Relu, 80);
        let mut r = rng(81);
        // More rows than one chunk holds (k = 4, widest 9: MAX / 36 rows per chunk).
        let b = MAX_CHUNK_ELEMS / 36 + 3;
        let s = randn(&[b, 4], 1.0, &mut r);
        let a = randn(&[b, 2], 1.0, &mut r);
        let g = forward_model_jacobian_norms(&fm, &s, &a, None, JacobianNorm::Frobenius).unwrap();
        assert_eq!(g.len(), b);
        let tail = b - 5;
        let g_tail = forward_model_jacobian_norms(
            &fm,
            &s.narrow(0, tail, 5).unwrap(),
            &a.narrow(0, tail, 5).unwrap(),
            None,
            JacobianNorm::Frobenius,
        )
        .unwrap();
        assert_close(&g[tail..], &g_tail, 1e-12, 1e-12, "chunked");
    }

    #[test]
    fn h_combines_g_and_the_actor_norm() {
        let h = h_values(0.99, &[2.0, 3.0, 0.5], &[0.5, 2.0, 1.5]);
        let want = [0.9801 * 4.0, 0.9801 * 9.0 * 4.0, 0.9801 * 0.25 * 2.25];
        assert_close(&h, &want, 1e-12, 1e-12, "H");
    }

    #[test]
    fn h_from_measured_jacobians_matches_fd() {
        let fm = forward_model_m(ForwardTarget::Delta, Activation::Relu, 3, 90);
        let actor = actor(91);
        let s = randn(&[4, 4], 1.0, &mut rng(92));
        let (m, a) = actor_jacobian_norms(&actor, &s, None, JacobianNorm::Frobenius).unwrap();
        let g = forward_model_jacobian_norms(&fm, &s, &a, None, JacobianNorm::Frobenius).unwrap();
        let h = h_values(0.995, &g, &m);
        for b in 0..4 {
            let sb = row(&s, b);
            let ab = to_vec(&actor.forward(&one_row(&sb)).unwrap());
            let fd_mu = fd_jacobian(&sb, 1e-6, &|x| to_vec(&actor.forward(&one_row(x)).unwrap()));
            let fd_f = fd_jacobian(&[sb.clone(), ab].concat(), 1e-6, &|x| {
                to_vec(
                    &fm.predict(&one_row(&x[..4]), &one_row(&x[4..]), None)
                        .unwrap(),
                )
            });
            let want = 0.995f64.powi(2) * frob(&fd_f).powi(2) * frob(&fd_mu).powi(2).max(1.0);
            assert!((h[b] - want).abs() < 1e-5 * want, "{} vs {want}", h[b]);
        }
    }

    fn discriminator(scope: SpectralNormScope, scale: f64, seed: u64) -> Discriminator {
        let mut r = rng(seed);
        let cfg = DiscriminatorConfig {
            input: 5,
            hidden: vec![8, 6],
            slope: 0.1,
            spectral_norm: scope,
        };
        let mut d = Discriminator::new(cfg, DType::F64, &Device::Cpu, &mut r).unwrap();
        // Random weights, zero biases: near the origin D stays near 1/2, not saturated, so
        // large weights give large input gradients.
        for (i, v) in d.params().vars().iter().enumerate() {
            let t = randn(v.dims(), scale, &mut r);
            v.set(&if i % 2 == 0 {
                t
            } else {
                t.zeros_like().unwrap()
            })
            .unwrap();
        }
        for _ in 0..50 {
            d.weights(true).unwrap();
        }
        d
    }

    #[test]
    fn indicator_matches_fd_of_the_input_gradient_norm() {
        // Spectral norm on every layer: ||grad D|| <= 1/4 < k, the indicator is exactly 1.
        // No spectral norm, large weights, zero biases: near the origin D ~ 1/2 and
        // ||grad D|| > k (indicator < 1); far from it D saturates and the indicator is 1 again.
        for (scope, scale, near) in [
            (SpectralNormScope::AllLayers, 1.0, 1.0),
            (SpectralNormScope::Off, 3.0, 0.01),
        ] {
            let mut d = discriminator(scope, scale, 100);
            let w = d.weights(false).unwrap();
            let mut r = rng(101);
            let x = Tensor::cat(
                &[randn(&[6, 5], near, &mut r), randn(&[6, 5], 3.0, &mut r)],
                0,
            )
            .unwrap();
            let ind = c_validity(&w, &x, 1.0).unwrap();
            let mut fd_ind = Vec::new();
            for b in 0..12 {
                let fd = fd_jacobian(&row(&x, b), 1e-7, &|v| {
                    to_vec(&w.probabilities(&one_row(v)).unwrap())
                });
                let e = (frob(&fd) - 1.0).max(0.0);
                fd_ind.push((-e * e).exp());
            }
            assert_close(&ind, &fd_ind, 1e-7, 1e-6, &format!("{scope:?}"));
            let below = ind.iter().filter(|&&v| v < 0.99).count();
            let one = ind.iter().filter(|&&v| v == 1.0).count();
            if scope == SpectralNormScope::AllLayers {
                assert_eq!(one, 12, "{ind:?}");
            } else {
                assert!(below >= 3 && one >= 3, "{ind:?}");
            }
        }
    }

    #[test]
    fn diagnose_reports_every_statistic() {
        let fm = forward_model_m(ForwardTarget::NextState, Activation::Relu, 3, 110);
        let actor = actor(111);
        // D sees (s, a): 4 + 3 columns.
        let mut r = rng(112);
        let mut d = Discriminator::new(
            DiscriminatorConfig::paper(7),
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let w = d.weights(false).unwrap();
        let s = randn(&[9, 4], 1.0, &mut r);
        let cfg = DiagnosticsConfig::default();
        let diag = diagnose(&cfg, &actor, &w, Some(&fm), &s, None).unwrap();
        let (m, a) = actor_jacobian_norms(&actor, &s, None, JacobianNorm::Frobenius).unwrap();
        let g = forward_model_jacobian_norms(&fm, &s, &a, None, JacobianNorm::Frobenius).unwrap();
        let h = h_values(0.99, &g, &m);
        assert_eq!(diag.g, Stats::of(&g));
        assert_eq!(diag.h, Stats::of(&h));
        assert_eq!(diag.actor_jacobian, Stats::of(&m).unwrap());
        let st = diag.h.unwrap();
        assert!(st.min <= st.mean && st.mean <= st.max && st.min < st.max);
        let named = diag.named();
        assert_eq!(named.len(), 18);
        assert!(named
            .iter()
            .any(|(n, v)| n == "g.max" && *v == diag.g.unwrap().max));
        let without = diagnose(&cfg, &actor, &w, None, &s, None).unwrap();
        assert!(without.g.is_none() && without.named().len() == 12);
        assert!(Stats::of(&[]).is_none());
    }
}
