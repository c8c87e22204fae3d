//! The networks: actor `mu_theta`, twin critics `Q_omega1/2`, discriminator `D_phi` and the
//! generic MLP they are made of (docs/method.md "Networks").
//!
//! | net | layers | activation | normalisation |
//! |---|---|---|---|
//! | [`Actor`] | 300-200, tanh out scaled to the action bounds | ReLU | LayerNorm every hidden layer |
//! | [`TwinCritic`] | 400-300 -> 1, two members stacked | ReLU | LayerNorm every hidden layer |
//! | [`Discriminator`] | 100-100 -> 1 (a logit) | LeakyReLU 0.1 | spectral norm on every layer |
//!
//! Every network owns exactly one [`ParamSet`]; optimisers and Polyak averaging walk that set,
//! never string filters on names. Weights use orthogonal initialisation ([`orthogonal`]),
//! biases zero, LayerNorm gains one and shifts zero.
//!
//! Hidden layers of the MLPs are the fused op [`crate::ops::dense`]. The twin critics are one
//! [`Mlp`] with two stacked members (weights `[2, out, in]`), so one call evaluates both.

use candle_core::{DType, Device, Tensor, Var};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::ops::{activation_mask, dense, dense_reference, Activation};
use crate::{Error, Result};

/// The parameters of one network, in a fixed order, with their names.
#[derive(Clone, Debug)]
pub struct ParamSet {
    vars: Vec<Var>,
    names: Vec<String>,
}

impl ParamSet {
    pub(crate) fn new() -> Self {
        ParamSet {
            vars: Vec::new(),
            names: Vec::new(),
        }
    }

    /// The variables of both sets, this one's first (one optimiser over two networks); the
    /// variables are shared, not copied.
    pub(crate) fn joined(&self, other: &ParamSet) -> ParamSet {
        ParamSet {
            vars: self.vars.iter().chain(&other.vars).cloned().collect(),
            names: self.names.iter().chain(&other.names).cloned().collect(),
        }
    }

    /// Adds an existing variable (shared, not copied).
    pub(crate) fn push_var(&mut self, name: String, v: Var) {
        self.vars.push(v);
        self.names.push(name);
    }

    pub(crate) fn push(&mut self, name: String, t: Tensor) -> Result<Var> {
        let v = Var::from_tensor(&t)?;
        self.vars.push(v.clone());
        self.names.push(name);
        Ok(v)
    }

    /// The variables, in construction order.
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// The names (`l0.weight`, `l0.affine`, ...), aligned with [`ParamSet::vars`].
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The number of scalar parameters.
    pub fn elem_count(&self) -> usize {
        self.vars.iter().map(|v| v.elem_count()).sum()
    }

    /// Copies every value of `other` (same structure) into this set, in place.
    pub fn copy_from(&self, other: &ParamSet) -> Result<()> {
        self.check_same_structure(other)?;
        for (d, s) in self.vars.iter().zip(&other.vars) {
            d.set(s.as_tensor())?;
        }
        Ok(())
    }

    pub(crate) fn check_same_structure(&self, other: &ParamSet) -> Result<()> {
        let same = self.vars.len() == other.vars.len()
            && self
                .vars
                .iter()
                .zip(&other.vars)
                .all(|(a, b)| a.shape() == b.shape());
        if same {
            Ok(())
        } else {
            Err(Error::Shape {
                context: "ParamSet",
                expected: format!("{:?}", self.names),
                got: format!("{:?}", other.names),
            })
        }
    }

    /// All parameters flattened into one f64 vector (checkpoints, tests, diagnostics).
    pub fn to_flat(&self) -> Result<Vec<f64>> {
        let mut out = Vec::with_capacity(self.elem_count());
        for v in &self.vars {
            out.extend(
                v.as_tensor()
                    .flatten_all()?
                    .to_dtype(DType::F64)?
                    .to_vec1::<f64>()?,
            );
        }
        Ok(out)
    }

    /// Sets all parameters from one flat vector (the layout of [`ParamSet::to_flat`]).
    pub fn set_flat(&self, flat: &[f64]) -> Result<()> {
        if flat.len() != self.elem_count() {
            return Err(Error::Shape {
                context: "ParamSet::set_flat",
                expected: self.elem_count().to_string(),
                got: flat.len().to_string(),
            });
        }
        let mut off = 0;
        for v in &self.vars {
            let n = v.elem_count();
            let t = Tensor::from_slice(&flat[off..off + n], v.shape(), v.device())?
                .to_dtype(v.dtype())?;
            v.set(&t)?;
            off += n;
        }
        Ok(())
    }

    /// A new set with the same structure holding copies of the values (target networks).
    fn deep_copy(&self) -> Result<ParamSet> {
        let mut out = ParamSet::new();
        for (v, n) in self.vars.iter().zip(&self.names) {
            out.push(n.clone(), v.as_tensor().copy()?)?;
        }
        Ok(out)
    }
}

/// A `rows x cols` matrix with orthonormal rows (`rows <= cols`) or columns, times `gain`:
/// the QR of a standard normal matrix with the signs of `diag(R)` folded into `Q`, as
/// PyTorch's `orthogonal_`. Returned row-major, in f64.
pub fn orthogonal<R: Rng + ?Sized>(rows: usize, cols: usize, gain: f64, rng: &mut R) -> Vec<f64> {
    // Work on a tall r x c matrix (r >= c) and orthonormalise its columns.
    let (r, c) = if rows < cols {
        (cols, rows)
    } else {
        (rows, cols)
    };
    // Column-major storage of the tall matrix: q[j] is column j.
    let mut q: Vec<Vec<f64>> = (0..c)
        .map(|_| {
            (0..r)
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect()
        })
        .collect();
    for j in 0..c {
        // Modified Gram-Schmidt, run twice for orthogonality to machine precision. The
        // normalisation leaves R with a positive diagonal, the sign convention above.
        for _ in 0..2 {
            for i in 0..j {
                let (done, rest) = q.split_at_mut(j);
                let proj: f64 = done[i].iter().zip(&rest[0]).map(|(a, b)| a * b).sum();
                for (x, &qi) in rest[0].iter_mut().zip(&done[i]) {
                    *x -= proj * qi;
                }
            }
        }
        let norm = q[j].iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        q[j].iter_mut().for_each(|x| *x /= norm);
    }
    let mut out = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            // Tall case: W = Q (rows x cols). Wide case: W = Q^T.
            out[i * cols + j] = gain * if rows >= cols { q[j][i] } else { q[i][j] };
        }
    }
    out
}

fn tensor_from_f64(data: &[f64], shape: &[usize], dtype: DType, device: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(data, shape, device)?.to_dtype(dtype)?)
}

/// Shape and options of an [`Mlp`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpConfig {
    /// Input size.
    pub input: usize,
    /// Hidden layer sizes, e.g. `[400, 300]`.
    pub hidden: Vec<usize>,
    /// Output size.
    pub output: usize,
    /// Number of stacked members (2 for the twin critics, 1 otherwise).
    pub members: usize,
    /// Activation of the hidden layers.
    pub activation: Activation,
    /// LayerNorm after every hidden linear map, before the activation.
    pub layer_norm: bool,
    /// Orthogonal-init gain of the hidden layers.
    pub hidden_gain: f64,
    /// Orthogonal-init gain of the output layer.
    pub output_gain: f64,
}

impl MlpConfig {
    fn validate(&self) -> Result<()> {
        if self.input == 0 || self.output == 0 || self.hidden.contains(&0) {
            return Err(config_err(
                "mlp.sizes",
                "every layer needs at least one unit",
            ));
        }
        if self.members == 0 {
            return Err(config_err("mlp.members", "at least one member"));
        }
        Ok(())
    }
}

#[derive(Clone, Debug)]
struct DenseLayer {
    /// `[E, out, in]`.
    w: Var,
    /// `[E, 3, out]` (bias, gamma, beta) with LayerNorm, `[E, 1, out]` (bias) without.
    p: Var,
    layer_norm: bool,
    act: Activation,
}

/// A parameter's storage held for reading (candle's lock guard, type-erased), and its layout.
type ReadGuard<'a> = (
    Box<dyn std::ops::Deref<Target = candle_core::Storage> + 'a>,
    &'a candle_core::Layout,
);

fn read_guard(v: &Var) -> ReadGuard<'_> {
    let (storage, layout) = v.storage_and_layout();
    (Box::new(storage), layout)
}

/// An [`Mlp`]'s parameters held for reading (the parameter set holds `W_0, p_0, W_1, p_1,
/// ...`, one layer after another): nothing writes them while a view lives.
pub(crate) struct MlpView<'a> {
    layers: Vec<(&'a DenseLayer, ReadGuard<'a>, ReadGuard<'a>)>,
}

impl MlpView<'_> {
    /// Member `e`'s layers as slices.
    pub(crate) fn member<T: crate::ops::Real>(&self, e: usize) -> Result<Vec<crate::ops::MemberLayer<'_, T>>> {
        self.layers
            .iter()
            .map(|(l, (ws, wl), (ps, pl))| {
                let (_, out, inp) = l.w.dims3()?;
                let rows = l.p.dims3()?.1;
                let w: &[T] = crate::ops::cpu_slice(ws, wl)?;
                let p: &[T] = crate::ops::cpu_slice(ps, pl)?;
                Ok(crate::ops::MemberLayer {
                    w: &w[e * out * inp..(e + 1) * out * inp],
                    p: &p[e * rows * out..(e + 1) * rows * out],
                    inp,
                    out,
                    layer_norm: l.layer_norm,
                    act: l.act,
                })
            })
            .collect()
    }

    /// Gradient buffers, one `(dW, dp)` per layer for all members: `dW` empty with the
    /// capacity of `W` (to be written whole, [`member_grads`]), `dp` zeroed (accumulated).
    pub(crate) fn grad_buffers<T: crate::ops::Real>(&self) -> Vec<(Vec<T>, Vec<T>)> {
        self.layers
            .iter()
            .map(|(l, ..)| (Vec::with_capacity(l.w.elem_count()), vec![T::zero(); l.p.elem_count()]))
            .collect()
    }

    /// The buffers of [`MlpView::grad_buffers`], once written, as gradient tensors in the
    /// order of the parameter set.
    pub(crate) fn grads_to_tensors<T: crate::ops::Real>(
        &self,
        grads: Vec<(Vec<T>, Vec<T>)>,
    ) -> Result<Vec<Option<Tensor>>> {
        let mut out = Vec::with_capacity(2 * grads.len());
        for ((dw, dp), (l, ..)) in grads.into_iter().zip(&self.layers) {
            out.push(Some(Tensor::from_vec(dw, l.w.shape(), l.w.device())?));
            out.push(Some(Tensor::from_vec(dp, l.p.shape(), l.p.device())?));
        }
        Ok(out)
    }
}

/// Marks every `dW` of [`MlpView::grad_buffers`]' buffers as written (its full length).
///
/// # Safety
/// Every member's block of every `dW` has been written whole through [`member_grads`].
pub(crate) unsafe fn grads_written<T>(bufs: &mut [(Vec<T>, Vec<T>)]) {
    for (dw, _) in bufs {
        // SAFETY: the caller's promise; grad_buffers made the capacity exactly W's size.
        unsafe { dw.set_len(dw.capacity()) };
    }
}

/// Per member, per layer, the `(dW, dp)` blocks of [`MlpView::grad_buffers`]' buffers.
pub(crate) type MemberGrads<'a, T> = Vec<crate::ops::LayerGrads<'a, T>>;

/// Cuts [`MlpView::grad_buffers`]' buffers into each of `members` members' blocks.
pub(crate) fn member_grads<T>(bufs: &mut [(Vec<T>, Vec<T>)], members: usize) -> Vec<MemberGrads<'_, T>> {
    let mut per: Vec<MemberGrads<'_, T>> = (0..members).map(|_| Vec::new()).collect();
    for (dw, dp) in bufs.iter_mut() {
        let (n_w, n_p) = (dw.capacity() / members, dp.len() / members);
        let dw_blocks = dw.spare_capacity_mut()[..n_w * members].chunks_mut(n_w.max(1));
        for ((e, dwe), dpe) in dw_blocks.enumerate().zip(dp.chunks_mut(n_p.max(1))) {
            per[e].push((dwe, dpe));
        }
    }
    per
}

/// The shapes of a discriminator's power-iteration vectors `(u, v)`, per layer.
pub type SnShapes = Vec<Option<(Vec<usize>, Vec<usize>)>>;

/// A multi-layer perceptron with `E` stacked members: `[B, in]` or `[E, B, in]` ->
/// `[E, B, out]`. Hidden layers are `act(LN(W x + b))`, the output layer is linear.
#[derive(Clone, Debug)]
pub struct Mlp {
    cfg: MlpConfig,
    layers: Vec<DenseLayer>,
    params: ParamSet,
}

impl Mlp {
    /// A freshly initialised MLP.
    pub fn new<R: Rng + ?Sized>(
        cfg: MlpConfig,
        dtype: DType,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        cfg.validate()?;
        let e = cfg.members;
        let mut sizes = vec![cfg.input];
        sizes.extend(&cfg.hidden);
        sizes.push(cfg.output);
        let mut params = ParamSet::new();
        let mut layers = Vec::new();
        let n_layers = sizes.len() - 1;
        for l in 0..n_layers {
            let (inp, out) = (sizes[l], sizes[l + 1]);
            let hidden = l + 1 < n_layers;
            let gain = if hidden {
                cfg.hidden_gain
            } else {
                cfg.output_gain
            };
            let w: Vec<f64> = (0..e)
                .flat_map(|_| orthogonal(out, inp, gain, rng))
                .collect();
            let layer_norm = hidden && cfg.layer_norm;
            let rows = if layer_norm { 3 } else { 1 };
            let mut p = vec![0.0; e * rows * out];
            if layer_norm {
                for m in 0..e {
                    p[(m * 3 + 1) * out..(m * 3 + 2) * out].fill(1.0); // gamma
                }
            }
            let w = params.push(
                format!("l{l}.weight"),
                tensor_from_f64(&w, &[e, out, inp], dtype, device)?,
            )?;
            let p = params.push(
                format!("l{l}.affine"),
                tensor_from_f64(&p, &[e, rows, out], dtype, device)?,
            )?;
            layers.push(DenseLayer {
                w,
                p,
                layer_norm,
                act: if hidden {
                    cfg.activation
                } else {
                    Activation::Identity
                },
            });
        }
        Ok(Mlp {
            cfg,
            layers,
            params,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MlpConfig {
        &self.cfg
    }

    /// The network's parameters.
    pub fn params(&self) -> &ParamSet {
        &self.params
    }

    /// Read access to the parameters as CPU slices (the tape-free passes); `None` for
    /// parameters off the CPU.
    pub(crate) fn view(&self) -> Option<MlpView<'_>> {
        if !self.params.vars.iter().all(|v| v.device().is_cpu()) {
            return None;
        }
        Some(MlpView {
            layers: self
                .layers
                .iter()
                .map(|l| (l, read_guard(&l.w), read_guard(&l.p)))
                .collect(),
        })
    }

    /// `[B, in]` or `[E, B, in]` -> `[E, B, out]`, gradients to the parameters.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false, false)
    }

    /// Like [`Mlp::forward`] with the parameters held constant: gradients reach `x` only,
    /// and no parameter gradient is computed (the critic inside the actor's loss).
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true, false)
    }

    /// [`Mlp::forward_frozen`] of member `e` alone, `[B, in] -> [1, B, out]` (the actor's
    /// loss needs `Q_1` only: half the critic's work).
    pub fn forward_member_frozen(&self, x: &Tensor, e: usize) -> Result<Tensor> {
        if e >= self.cfg.members {
            return Err(config_err(
                "mlp.member",
                format!("{e} >= {}", self.cfg.members),
            ));
        }
        self.run_with(x, true, false, Some(e))
    }

    /// [`Mlp::forward`] from plain candle primitives (the reference of the tests).
    pub fn forward_reference(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false, true)
    }

    fn run(&self, x: &Tensor, frozen: bool, reference: bool) -> Result<Tensor> {
        self.run_with(x, frozen, reference, None)
    }

    fn run_with(
        &self,
        x: &Tensor,
        frozen: bool,
        reference: bool,
        member: Option<usize>,
    ) -> Result<Tensor> {
        let mut h = x.clone();
        for l in &self.layers {
            let (w, p) = if frozen {
                (l.w.as_detached_tensor(), l.p.as_detached_tensor())
            } else {
                (l.w.as_tensor().clone(), l.p.as_tensor().clone())
            };
            // A narrowed leading dimension stays contiguous: no copy.
            let (w, p) = match member {
                Some(e) => (w.narrow(0, e, 1)?, p.narrow(0, e, 1)?),
                None => (w, p),
            };
            h = if reference {
                dense_reference(&h, &w, &p, l.layer_norm, l.act)?
            } else {
                dense(&h, &w, &p, l.layer_norm, l.act)?
            };
        }
        Ok(h)
    }

    /// A copy with its own parameters (a target network).
    pub fn deep_copy(&self) -> Result<Mlp> {
        let params = self.params.deep_copy()?;
        let layers = self
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| DenseLayer {
                w: params.vars[2 * i].clone(),
                p: params.vars[2 * i + 1].clone(),
                ..l.clone()
            })
            .collect();
        Ok(Mlp {
            cfg: self.cfg.clone(),
            layers,
            params,
        })
    }

    /// A copy whose weights and biases carry `N(0, std^2)` noise; LayerNorm gains and shifts
    /// are left as they are (parameter-space noise, Plappert et al. 2018).
    pub fn perturbed<R: Rng + ?Sized>(&self, std: f64, rng: &mut R) -> Result<Mlp> {
        let out = self.deep_copy()?;
        for l in &out.layers {
            let w = l.w.as_tensor();
            let noise = gaussian_like(w, std, rng)?;
            l.w.set(&(w + noise)?)?;
            let p = l.p.as_tensor();
            // Only row 0 (the bias) of the affine parameters.
            let bias = p.narrow(1, 0, 1)?;
            let noisy_bias = (&bias + gaussian_like(&bias, std, rng)?)?;
            let rest = p.narrow(1, 1, p.dim(1)? - 1)?;
            l.p.set(&Tensor::cat(&[&noisy_bias, &rest], 1)?)?;
        }
        Ok(out)
    }
}

/// A tensor shaped as `t` with i.i.d. `N(0, std^2)` entries drawn from `rng`.
pub(crate) fn gaussian_like<R: Rng + ?Sized>(t: &Tensor, std: f64, rng: &mut R) -> Result<Tensor> {
    let v: Vec<f64> = (0..t.elem_count())
        .map(|_| std * rng.sample::<f64, _>(StandardNormal))
        .collect();
    tensor_from_f64(&v, t.dims(), t.dtype(), t.device())
}

/// Action bounds of a box action space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionBounds {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl ActionBounds {
    /// `[-1, 1]^m`.
    pub fn symmetric(m: usize, limit: f64) -> Self {
        ActionBounds {
            low: vec![-limit; m],
            high: vec![limit; m],
        }
    }
    pub fn dim(&self) -> usize {
        self.low.len()
    }
}

/// The deterministic policy `mu_theta(s) = mid + half * tanh(MLP(s))`, with
/// `mid = (high + low) / 2` and `half = (high - low) / 2`.
#[derive(Clone, Debug)]
pub struct Actor {
    mlp: Mlp,
    bounds: ActionBounds,
    mid: Tensor,
    half: Tensor,
}

impl Actor {
    /// The paper's actor: 300-200 ReLU, LayerNorm, tanh scaled to `bounds`.
    pub fn new<R: Rng + ?Sized>(
        state_dim: usize,
        bounds: ActionBounds,
        hidden: Vec<usize>,
        dtype: DType,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        if bounds.low.len() != bounds.high.len()
            || bounds.low.iter().zip(&bounds.high).any(|(l, h)| l >= h)
        {
            return Err(config_err("actor.bounds", "low < high, same length"));
        }
        let cfg = MlpConfig {
            input: state_dim,
            hidden,
            output: bounds.dim(),
            members: 1,
            activation: Activation::Relu,
            layer_norm: true,
            hidden_gain: 2f64.sqrt(),
            // A small last layer keeps tanh away from saturation at the start.
            output_gain: 0.01,
        };
        let mlp = Mlp::new(cfg, dtype, device, rng)?;
        Self::from_mlp(mlp, bounds)
    }

    fn from_mlp(mlp: Mlp, bounds: ActionBounds) -> Result<Self> {
        let dev = mlp.params.vars[0].device().clone();
        let dt = mlp.params.vars[0].dtype();
        let m = bounds.dim();
        let mid: Vec<f64> = bounds
            .low
            .iter()
            .zip(&bounds.high)
            .map(|(l, h)| (h + l) / 2.0)
            .collect();
        let half: Vec<f64> = bounds
            .low
            .iter()
            .zip(&bounds.high)
            .map(|(l, h)| (h - l) / 2.0)
            .collect();
        Ok(Actor {
            mid: tensor_from_f64(&mid, &[1, m], dt, &dev)?,
            half: tensor_from_f64(&half, &[1, m], dt, &dev)?,
            mlp,
            bounds,
        })
    }

    /// `[B, n]` (normalised states) -> `[B, m]` actions inside the bounds.
    pub fn forward(&self, s: &Tensor) -> Result<Tensor> {
        self.squash(&self.mlp.forward(s)?)
    }

    /// [`Actor::forward`] with the parameters held constant: no graph to them and no
    /// LayerNorm statistics kept for a backward (acting, and the target actor).
    pub fn forward_frozen(&self, s: &Tensor) -> Result<Tensor> {
        self.squash(&self.mlp.forward_frozen(s)?)
    }

    /// [`Actor::forward`] from plain candle primitives.
    pub fn forward_reference(&self, s: &Tensor) -> Result<Tensor> {
        self.squash(&self.mlp.forward_reference(s)?)
    }

    /// `(half, mid)` of the squashing `a = half * tanh(z) + mid`, `[1, m]` each.
    pub(crate) fn squash_affine(&self) -> (&Tensor, &Tensor) {
        (&self.half, &self.mid)
    }

    fn squash(&self, z: &Tensor) -> Result<Tensor> {
        Ok(z.squeeze(0)?
            .tanh()?
            .broadcast_mul(&self.half)?
            .broadcast_add(&self.mid)?)
    }

    pub fn params(&self) -> &ParamSet {
        self.mlp.params()
    }
    pub fn bounds(&self) -> &ActionBounds {
        &self.bounds
    }
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    /// A target copy.
    pub fn deep_copy(&self) -> Result<Actor> {
        Self::from_mlp(self.mlp.deep_copy()?, self.bounds.clone())
    }
    /// A copy with parameter-space noise (see [`Mlp::perturbed`]).
    pub fn perturbed<R: Rng + ?Sized>(&self, std: f64, rng: &mut R) -> Result<Actor> {
        Self::from_mlp(self.mlp.perturbed(std, rng)?, self.bounds.clone())
    }
}

/// Two critics `Q_1, Q_2` stacked in one [`Mlp`] (members = 2): `(s, a) -> [2, B]`.
#[derive(Clone, Debug)]
pub struct TwinCritic {
    mlp: Mlp,
}

impl TwinCritic {
    /// The paper's critics: 400-300 ReLU with LayerNorm, input `[s, a]`.
    pub fn new<R: Rng + ?Sized>(
        state_dim: usize,
        action_dim: usize,
        hidden: Vec<usize>,
        dtype: DType,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        let cfg = MlpConfig {
            input: state_dim + action_dim,
            hidden,
            output: 1,
            members: 2,
            activation: Activation::Relu,
            layer_norm: true,
            hidden_gain: 2f64.sqrt(),
            output_gain: 1.0,
        };
        Ok(TwinCritic {
            mlp: Mlp::new(cfg, dtype, device, rng)?,
        })
    }

    pub(crate) fn input(s: &Tensor, a: &Tensor) -> Result<Tensor> {
        Ok(Tensor::cat(&[s, a], 1)?)
    }

    /// Both critics, `[2, B]`, gradients to the parameters.
    pub fn forward(&self, s: &Tensor, a: &Tensor) -> Result<Tensor> {
        Ok(self.mlp.forward(&Self::input(s, a)?)?.squeeze(2)?)
    }

    /// Both critics with the parameters held constant (gradients reach `s` and `a` only).
    pub fn forward_frozen(&self, s: &Tensor, a: &Tensor) -> Result<Tensor> {
        Ok(self.mlp.forward_frozen(&Self::input(s, a)?)?.squeeze(2)?)
    }

    /// `Q_1` alone with the parameters held constant, `[B]` (the actor's loss).
    pub fn q1_frozen(&self, s: &Tensor, a: &Tensor) -> Result<Tensor> {
        Ok(self
            .mlp
            .forward_member_frozen(&Self::input(s, a)?, 0)?
            .squeeze(0)?
            .squeeze(1)?)
    }

    /// [`TwinCritic::forward`] from plain candle primitives.
    pub fn forward_reference(&self, s: &Tensor, a: &Tensor) -> Result<Tensor> {
        Ok(self
            .mlp
            .forward_reference(&Self::input(s, a)?)?
            .squeeze(2)?)
    }

    pub fn params(&self) -> &ParamSet {
        self.mlp.params()
    }
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    pub fn deep_copy(&self) -> Result<TwinCritic> {
        Ok(TwinCritic {
            mlp: self.mlp.deep_copy()?,
        })
    }
}

/// Where the discriminator applies spectral normalisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SpectralNormScope {
    /// No spectral norm (the NoGP / GP baselines).
    Off,
    /// Every layer, the output layer included (the paper).
    AllLayers,
    /// Hidden layers only (the authors' reference code).
    HiddenOnly,
}

/// Shape and options of the [`Discriminator`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiscriminatorConfig {
    /// Input size: state (with the absorbing flag, if any) plus action.
    pub input: usize,
    /// Hidden sizes, `[100, 100]`.
    pub hidden: Vec<usize>,
    /// LeakyReLU slope, 0.1.
    pub slope: f64,
    /// Spectral norm scope, every layer by default.
    pub spectral_norm: SpectralNormScope,
}

impl DiscriminatorConfig {
    /// The paper's discriminator for inputs of size `input`.
    pub fn paper(input: usize) -> Self {
        DiscriminatorConfig {
            input,
            hidden: vec![100, 100],
            slope: 0.1,
            spectral_norm: SpectralNormScope::AllLayers,
        }
    }
}

#[derive(Clone, Debug)]
struct SnLayer {
    /// `[out, in]`.
    w: Var,
    /// `[out]`.
    b: Var,
    /// Power-iteration state `u` (`[out]`) and `v` (`[in]`), unit norm, no gradient.
    sn: Option<(Tensor, Tensor)>,
}

/// `D_phi(x) = sigmoid(f(x))`, `f` a LeakyReLU MLP whose weights are divided by their
/// spectral norm: `W_SN = W / sigma(W)`, `sigma(W) = u^T W v`, with `u, v` from one power
/// iteration per training forward (`v <- W^T u / |W^T u|`, `u <- W v / |W v|`), `u`
/// persisted across steps, as PyTorch's `spectral_norm`. The gradient of `sigma` flows
/// through `W` only (`u`, `v` are constants).
#[derive(Clone, Debug)]
pub struct Discriminator {
    cfg: DiscriminatorConfig,
    layers: Vec<SnLayer>,
    params: ParamSet,
}

/// Power-iteration steps at construction, so that the first `sigma` is already close.
const SN_INIT_ITERATIONS: usize = 15;
const SN_EPS: f64 = 1e-12;

fn normalize_vec(v: &Tensor) -> Result<Tensor> {
    let n = v.sqr()?.sum_all()?.sqrt()?;
    Ok(v.broadcast_div(&(n + SN_EPS)?)?)
}

/// One power iteration on `w` (`[out, in]`) from `u`: returns the new `(u, v)`, both
/// detached. Detaching matters: were `u` to keep a graph to `W` (say from the iterations at
/// construction), the gradient of `sigma = u^T W v` would flow back through every past
/// iteration and be wrong; the test `penalty_gradient_wrt_phi_matches_finite_differences`
/// catches that.
fn power_iteration(w: &Tensor, u: &Tensor) -> Result<(Tensor, Tensor)> {
    let (w, u) = (w.detach(), u.detach());
    let v = normalize_vec(&w.t()?.matmul(&u.unsqueeze(1)?)?.squeeze(1)?)?;
    let u = normalize_vec(&w.matmul(&v.unsqueeze(1)?)?.squeeze(1)?)?;
    Ok((u.detach(), v.detach()))
}

impl Discriminator {
    /// A freshly initialised discriminator.
    pub fn new<R: Rng + ?Sized>(
        cfg: DiscriminatorConfig,
        dtype: DType,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        if cfg.input == 0 || cfg.hidden.contains(&0) {
            return Err(config_err(
                "discriminator.sizes",
                "every layer needs a unit",
            ));
        }
        if !(cfg.slope > 0.0 && cfg.slope < 1.0) {
            return Err(config_err("discriminator.slope", "in (0, 1)"));
        }
        let mut sizes = vec![cfg.input];
        sizes.extend(&cfg.hidden);
        sizes.push(1);
        let n = sizes.len() - 1;
        let gain = (2.0 / (1.0 + cfg.slope * cfg.slope)).sqrt();
        let mut params = ParamSet::new();
        let mut layers = Vec::new();
        for l in 0..n {
            let (inp, out) = (sizes[l], sizes[l + 1]);
            let hidden = l + 1 < n;
            let w_host = orthogonal(out, inp, if hidden { gain } else { 1.0 }, rng);
            let w = params.push(
                format!("l{l}.weight"),
                tensor_from_f64(&w_host, &[out, inp], dtype, device)?,
            )?;
            let b = params.push(format!("l{l}.bias"), Tensor::zeros(out, dtype, device)?)?;
            let with_sn = match cfg.spectral_norm {
                SpectralNormScope::Off => false,
                SpectralNormScope::AllLayers => true,
                SpectralNormScope::HiddenOnly => hidden,
            };
            let sn = if with_sn {
                let u0: Vec<f64> = (0..out).map(|_| rng.sample(StandardNormal)).collect();
                let mut u = normalize_vec(&tensor_from_f64(&u0, &[out], dtype, device)?)?;
                let mut v = Tensor::zeros(inp, dtype, device)?;
                for _ in 0..SN_INIT_ITERATIONS {
                    (u, v) = power_iteration(w.as_tensor(), &u)?;
                }
                Some((u, v))
            } else {
                None
            };
            layers.push(SnLayer { w, b, sn });
        }
        Ok(Discriminator {
            cfg,
            layers,
            params,
        })
    }

    pub fn config(&self) -> &DiscriminatorConfig {
        &self.cfg
    }
    pub fn params(&self) -> &ParamSet {
        &self.params
    }

    /// The effective (spectrally normalised) weights for this step. With `train`, one power
    /// iteration first updates the persisted `u, v`; without, the stored ones are used.
    /// Take it once per discriminator step and evaluate every batch of the step with it.
    pub fn weights(&mut self, train: bool) -> Result<DiscriminatorWeights> {
        let mut layers = Vec::with_capacity(self.layers.len());
        let mut sigmas = Vec::new();
        for l in &mut self.layers {
            let w = l.w.as_tensor();
            let w_eff = match l.sn.as_mut() {
                Some((u, v)) => {
                    if train {
                        (*u, *v) = power_iteration(w, u)?;
                    }
                    // sigma = u^T W v, differentiable through W.
                    let sigma = u.unsqueeze(0)?.matmul(w)?.matmul(&v.unsqueeze(1)?)?; // [1,1]
                    sigmas.push(
                        sigma
                            .to_dtype(DType::F64)?
                            .flatten_all()?
                            .to_vec1::<f64>()?[0],
                    );
                    w.broadcast_div(&sigma)?
                }
                None => w.clone(),
            };
            layers.push((w_eff, l.b.as_tensor().clone()));
        }
        Ok(DiscriminatorWeights {
            layers,
            slope: self.cfg.slope,
            sigmas,
        })
    }

    /// The power-iteration vectors `(u [out], v [in])` of each layer (`None`: a layer
    /// without spectral norm). They are state like the weights: a checkpoint or a weight
    /// message carries them, so that a copy computes the same `sigma`.
    pub fn sn_vectors(&self) -> Vec<Option<(&Tensor, &Tensor)>> {
        self.layers
            .iter()
            .map(|l| l.sn.as_ref().map(|(u, v)| (u, v)))
            .collect()
    }

    /// The shapes `(u, v)` of [`Discriminator::sn_vectors`], one entry per layer (`None`
    /// where the layer has no spectral norm).
    pub fn sn_shapes(&self) -> SnShapes {
        self.sn_vectors()
            .into_iter()
            .map(|uv| uv.map(|(u, v)| (u.dims().to_vec(), v.dims().to_vec())))
            .collect()
    }

    /// Replaces the vectors of [`Discriminator::sn_vectors`], one entry per layer, each of
    /// the shape it replaces (converted to the weights' dtype and device).
    pub fn set_sn_vectors(&mut self, uv: Vec<Option<(Tensor, Tensor)>>) -> Result<()> {
        let got: SnShapes = uv
            .iter()
            .map(|x| x.as_ref().map(|(u, v)| (u.dims().to_vec(), v.dims().to_vec())))
            .collect();
        let expected = self.sn_shapes();
        if got != expected {
            return Err(crate::Error::Shape {
                context: "Discriminator::set_sn_vectors",
                expected: format!("{expected:?}"),
                got: format!("{got:?}"),
            });
        }
        for (l, new) in self.layers.iter_mut().zip(uv) {
            if let Some((u, v)) = new {
                let w = l.w.as_tensor();
                let to = |x: Tensor| -> Result<Tensor> {
                    Ok(x.to_device(w.device())?.to_dtype(w.dtype())?.detach())
                };
                l.sn = Some((to(u)?, to(v)?));
            }
        }
        Ok(())
    }

    /// The stored `sigma = u^T W v` of each normalised layer (no iteration).
    pub fn sigmas(&self) -> Result<Vec<f64>> {
        let mut out = Vec::new();
        for l in &self.layers {
            if let Some((u, v)) = &l.sn {
                let s = u
                    .unsqueeze(0)?
                    .matmul(&l.w.as_detached_tensor())?
                    .matmul(&v.unsqueeze(1)?)?;
                out.push(s.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?[0]);
            }
        }
        Ok(out)
    }
}

/// The discriminator's effective weights for one step (see [`Discriminator::weights`]).
/// Every tensor keeps its graph to the parameters `phi`.
pub struct DiscriminatorWeights {
    /// `(W_eff [out, in], b [out])` per layer.
    layers: Vec<(Tensor, Tensor)>,
    slope: f64,
    /// `sigma` of each normalised layer, for logging.
    pub sigmas: Vec<f64>,
}

impl DiscriminatorWeights {
    /// The same weights without their graph (inference: rewards, diagnostics).
    pub fn detached(&self) -> DiscriminatorWeights {
        DiscriminatorWeights {
            layers: self
                .layers
                .iter()
                .map(|(w, b)| (w.detach(), b.detach()))
                .collect(),
            slope: self.slope,
            sigmas: self.sigmas.clone(),
        }
    }

    /// The hidden outputs `a_l = act(W_l a_{l-1} + b_l)` and the logits `[N]`, each layer one
    /// fused op ([`crate::ops::dense`], differentiable w.r.t. its input and weights).
    fn forward_layers(&self, x: &Tensor) -> Result<(Vec<Tensor>, Tensor)> {
        let n = self.layers.len();
        let mut hidden = Vec::with_capacity(n - 1);
        let mut a = x.clone();
        for (i, (w, b)) in self.layers.iter().enumerate() {
            let act = if i + 1 < n {
                Activation::LeakyRelu(self.slope)
            } else {
                Activation::Identity
            };
            let out = b.dim(0)?;
            let y =
                dense(&a, &w.unsqueeze(0)?, &b.reshape((1, 1, out))?, false, act)?.squeeze(0)?;
            if i + 1 < n {
                hidden.push(y.clone());
            }
            a = y;
        }
        Ok((hidden, a.squeeze(1)?))
    }

    /// The logits `f(x)`, `[B]` (`D = sigmoid(f)`).
    pub fn logits(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_layers(x)?.1)
    }

    /// `D(x) = sigmoid(f(x))`, `[B]`.
    pub fn probabilities(&self, x: &Tensor) -> Result<Tensor> {
        Ok(candle_nn::ops::sigmoid(&self.logits(x)?)?)
    }

    /// The logits and their input gradient `grad_x f(x)`, `[B]` and `[B, in]`, the gradient
    /// written as explicit differentiable ops (no double backward):
    ///
    /// ```text
    /// g_L = W_L                           (row of the output layer, [1, h_L])
    /// g_l = (g_{l+1} * act'(z_l)) W_l     for l = L-1 .. 1, act' a constant mask
    /// ```
    ///
    /// so that a loss on the gradient (the penalty) is differentiated w.r.t. `phi` by an
    /// ordinary first-order backward (see docs/decisions/0001-core-penalty-gradient.md).
    /// Note `grad_x D = D (1 - D) grad_x f`; the penalty uses `grad_x D` (see
    /// [`crate::penalty`]).
    pub fn logits_and_input_grad(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        self.evaluate(x, 0)
    }

    /// The logits of all `N` rows of `x`, and the input gradient of the rows `grad_from..N`
    /// only, `[N - grad_from, in]`: one forward for a discriminator step's expert, agent and
    /// penalty rows together.
    pub fn evaluate(&self, x: &Tensor, grad_from: usize) -> Result<(Tensor, Tensor)> {
        let (hidden, logits) = self.forward_layers(x)?;
        let rows = x.dim(0)? - grad_from.min(x.dim(0)?);
        if rows == 0 {
            return Ok((
                logits,
                Tensor::zeros((0, x.dim(1)?), x.dtype(), x.device())?,
            ));
        }
        let n = self.layers.len();
        // [1, h] -> broadcast over the rows at the first mask.
        let mut g = self.layers[n - 1].0.clone();
        for l in (0..n - 1).rev() {
            let mask = activation_mask(&hidden[l].narrow(0, grad_from, rows)?, self.act())?;
            g = mask.broadcast_mul(&g)?.matmul(&self.layers[l].0)?;
        }
        let g = if n == 1 {
            g.broadcast_as((rows, x.dim(1)?))?.contiguous()?
        } else {
            g
        };
        Ok((logits, g))
    }

    fn act(&self) -> Activation {
        Activation::LeakyRelu(self.slope)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;

    /// Largest eigenvalue of a symmetric matrix by cyclic Jacobi rotations (an SVD reference
    /// independent of power iteration).
    #[allow(clippy::needless_range_loop)]
    fn jacobi_max_eigenvalue(mut a: Vec<Vec<f64>>) -> f64 {
        let n = a.len();
        for _sweep in 0..100 {
            let off: f64 = (0..n)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .filter(|(i, j)| i != j)
                .map(|(i, j)| a[i][j] * a[i][j])
                .sum();
            if off < 1e-22 {
                break;
            }
            for p in 0..n {
                for q in p + 1..n {
                    if a[p][q].abs() < 1e-300 {
                        continue;
                    }
                    let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                    let t = if theta == 0.0 { 1.0 } else { t };
                    let c = 1.0 / (t * t + 1.0).sqrt();
                    let s = t * c;
                    for k in 0..n {
                        let (akp, akq) = (a[k][p], a[k][q]);
                        a[k][p] = c * akp - s * akq;
                        a[k][q] = s * akp + c * akq;
                    }
                    for k in 0..n {
                        let (apk, aqk) = (a[p][k], a[q][k]);
                        a[p][k] = c * apk - s * aqk;
                        a[q][k] = s * apk + c * aqk;
                    }
                }
            }
        }
        (0..n).map(|i| a[i][i]).fold(f64::MIN, f64::max)
    }

    #[test]
    fn orthogonal_init_has_orthonormal_rows_or_columns() {
        let mut r = rng(1);
        for (rows, cols) in [(3, 7), (7, 3), (5, 5)] {
            let w = orthogonal(rows, cols, 2.0, &mut r);
            let (k, n) = if rows <= cols {
                (rows, cols)
            } else {
                (cols, rows)
            };
            for i in 0..k {
                for j in 0..k {
                    // Inner product of rows (wide) or columns (tall) i and j.
                    let ip: f64 = (0..n)
                        .map(|t| {
                            if rows <= cols {
                                w[i * cols + t] * w[j * cols + t]
                            } else {
                                w[t * cols + i] * w[t * cols + j]
                            }
                        })
                        .sum();
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!((ip - want).abs() < 1e-10, "{rows}x{cols} ({i},{j}): {ip}");
                }
            }
        }
    }

    #[test]
    fn twin_critic_fused_matches_reference_and_members_differ() {
        let mut r = rng(2);
        let critic = TwinCritic::new(5, 2, vec![16, 12], DType::F64, &Device::Cpu, &mut r).unwrap();
        let s = randn(&[7, 5], 1.0, &mut r);
        let a = randn(&[7, 2], 1.0, &mut r);
        let q = critic.forward(&s, &a).unwrap();
        assert_eq!(q.dims(), &[2, 7]);
        let q_ref = critic.forward_reference(&s, &a).unwrap();
        assert_close(&to_vec(&q), &to_vec(&q_ref), 1e-12, 1e-10, "q");
        let qv = to_vec(&q);
        assert_close(
            &to_vec(&critic.q1_frozen(&s, &a).unwrap()),
            &qv[..7],
            1e-12,
            1e-10,
            "q1 alone",
        );
        assert!(
            qv[..7]
                .iter()
                .zip(&qv[7..])
                .any(|(a, b)| (a - b).abs() > 1e-6),
            "members identical"
        );
        let g = q.sum_all().unwrap().backward().unwrap();
        let g_ref = q_ref.sum_all().unwrap().backward().unwrap();
        for v in critic.params().vars() {
            let a = to_vec(g.get(v.as_tensor()).unwrap());
            let b = to_vec(g_ref.get(v.as_tensor()).unwrap());
            assert_close(&a, &b, 1e-11, 1e-9, "critic param grad");
        }
    }

    #[test]
    fn actor_stays_inside_bounds_and_target_copy_is_independent() {
        let mut r = rng(3);
        let bounds = ActionBounds {
            low: vec![-2.0, 0.0],
            high: vec![2.0, 1.0],
        };
        let actor = Actor::new(4, bounds, vec![8, 8], DType::F64, &Device::Cpu, &mut r).unwrap();
        // Scale the output layer up so tanh saturates.
        let last = &actor.params().vars()[4];
        last.set(&(last.as_tensor() * 1e4).unwrap()).unwrap();
        let s = randn(&[64, 4], 3.0, &mut r);
        let a = to_vec(&actor.forward(&s).unwrap());
        for row in a.chunks(2) {
            assert!(
                (-2.0..=2.0).contains(&row[0]) && (0.0..=1.0).contains(&row[1]),
                "{row:?}"
            );
        }
        assert!(a.chunks(2).any(|r| r[0] > 1.9) && a.chunks(2).any(|r| r[1] < 0.1));
        let target = actor.deep_copy().unwrap();
        last.set(&last.as_tensor().zeros_like().unwrap()).unwrap();
        let moved = to_vec(&target.forward(&s).unwrap());
        assert_close(&moved, &a, 0.0, 0.0, "target changed with the online actor");
    }

    #[test]
    fn perturbation_leaves_layer_norm_parameters() {
        let mut r = rng(4);
        let actor = Actor::new(
            4,
            ActionBounds::symmetric(2, 1.0),
            vec![8],
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let noisy = actor.perturbed(0.1, &mut r).unwrap();
        let (a, b) = (actor.params().vars(), noisy.params().vars());
        let dw = to_vec(&(a[0].as_tensor() - b[0].as_tensor()).unwrap());
        assert!(dw.iter().all(|d| d.abs() > 0.0));
        let (pa, pb) = (to_vec(a[1].as_tensor()), to_vec(b[1].as_tensor()));
        // rows: bias (perturbed), gamma and beta (untouched).
        assert!(pa[..8].iter().zip(&pb[..8]).all(|(x, y)| x != y));
        assert_eq!(&pa[8..], &pb[8..]);
    }

    #[test]
    fn spectral_norm_matches_top_singular_value() {
        let mut r = rng(5);
        let mut d = Discriminator::new(
            DiscriminatorConfig::paper(6),
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        // Make the weights far from orthogonal, so the check is not trivial.
        for v in d.params().vars().iter().step_by(2) {
            v.set(&randn(v.dims(), 1.0, &mut r)).unwrap();
        }
        for _ in 0..500 {
            d.weights(true).unwrap();
        }
        let sigmas = d.sigmas().unwrap();
        assert_eq!(sigmas.len(), 3);
        for (l, v) in d.params().vars().iter().step_by(2).enumerate() {
            let (out, inp) = v.dims2().unwrap();
            let w = to_vec(v.as_tensor());
            let wtw: Vec<Vec<f64>> = (0..inp)
                .map(|i| {
                    (0..inp)
                        .map(|j| (0..out).map(|k| w[k * inp + i] * w[k * inp + j]).sum())
                        .collect()
                })
                .collect();
            let top = jacobi_max_eigenvalue(wtw).sqrt();
            assert!(
                (sigmas[l] - top).abs() < 1e-6 * top,
                "layer {l}: {} vs {top}",
                sigmas[l]
            );
        }
        // The normalised weights have unit spectral norm, so the whole map is 1-Lipschitz in
        // f: check a crude bound on random pairs.
        let wts = d.weights(false).unwrap();
        let x = randn(&[32, 6], 3.0, &mut r);
        let y = randn(&[32, 6], 3.0, &mut r);
        let (fx, fy) = (
            to_vec(&wts.logits(&x).unwrap()),
            to_vec(&wts.logits(&y).unwrap()),
        );
        let (xv, yv) = (to_vec(&x), to_vec(&y));
        for i in 0..32 {
            let dist: f64 = (0..6)
                .map(|j| (xv[i * 6 + j] - yv[i * 6 + j]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!((fx[i] - fy[i]).abs() <= dist * (1.0 + 1e-6));
        }
    }

    #[test]
    fn hidden_only_scope_leaves_output_layer_unnormalised() {
        let mut r = rng(6);
        let cfg = DiscriminatorConfig {
            spectral_norm: SpectralNormScope::HiddenOnly,
            ..DiscriminatorConfig::paper(4)
        };
        let mut d = Discriminator::new(cfg, DType::F64, &Device::Cpu, &mut r).unwrap();
        assert_eq!(d.weights(true).unwrap().sigmas.len(), 2);
        let off = DiscriminatorConfig {
            spectral_norm: SpectralNormScope::Off,
            ..DiscriminatorConfig::paper(4)
        };
        let mut d = Discriminator::new(off, DType::F64, &Device::Cpu, &mut r).unwrap();
        assert!(d.weights(true).unwrap().sigmas.is_empty());
    }

    #[test]
    fn sn_vectors_copied_into_a_twin_give_its_sigmas_and_foreign_ones_are_refused() {
        let cfg = DiscriminatorConfig {
            spectral_norm: SpectralNormScope::HiddenOnly,
            ..DiscriminatorConfig::paper(4)
        };
        let mut a = Discriminator::new(cfg.clone(), DType::F32, &Device::Cpu, &mut rng(8)).unwrap();
        for _ in 0..3 {
            a.weights(true).unwrap();
        }
        // b: a's weights with the initial u, v of another seed.
        let mut b = Discriminator::new(cfg, DType::F32, &Device::Cpu, &mut rng(9)).unwrap();
        b.params().copy_from(a.params()).unwrap();
        assert_ne!(a.sigmas().unwrap(), b.sigmas().unwrap());
        let owned = |d: &Discriminator| -> Vec<Option<(Tensor, Tensor)>> {
            d.sn_vectors()
                .into_iter()
                .map(|x| x.map(|(u, v)| (u.clone(), v.clone())))
                .collect()
        };
        assert!(owned(&a)[2].is_none(), "the output layer has no spectral norm");
        b.set_sn_vectors(owned(&a)).unwrap();
        assert_eq!(a.sigmas().unwrap(), b.sigmas().unwrap());
        assert_eq!(a.weights(true).unwrap().sigmas, b.weights(true).unwrap().sigmas);
        let mut short = owned(&a);
        short.pop();
        assert!(b.set_sn_vectors(short).is_err());
        let mut swapped = owned(&a);
        swapped.swap(0, 1);
        assert!(b.set_sn_vectors(swapped).is_err());
        let mut missing = owned(&a);
        missing[0] = None;
        assert!(b.set_sn_vectors(missing).is_err());
    }

    #[test]
    fn discriminator_input_gradient_matches_finite_differences() {
        let mut r = rng(7);
        let mut d = Discriminator::new(
            DiscriminatorConfig::paper(5),
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        for v in d.params().vars() {
            v.set(&randn(v.dims(), 0.8, &mut r)).unwrap();
        }
        d.weights(true).unwrap();
        // u frozen: the same effective weights for the analytic gradient and every FD probe.
        let wts = d.weights(false).unwrap();
        let x = Var::from_tensor(&randn(&[6, 5], 1.5, &mut r)).unwrap();
        let c = randn(&[6], 1.0, &mut r);
        let (_, g) = wts.logits_and_input_grad(x.as_tensor()).unwrap();
        // sum_b c_b f(x_b): its x-gradient is c_b * grad f(x_b), row by row.
        let analytic = to_vec(&g.broadcast_mul(&c.unsqueeze(1).unwrap()).unwrap());
        let fd = finite_diff(&x, 1e-6, || {
            wts.logits(x.as_tensor())
                .unwrap()
                .mul(&c)
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f64>()
                .unwrap()
        });
        assert_close(&analytic, &fd, 1e-7, 1e-6, "grad_x f");
        // And it equals candle's own first-order input gradient.
        let auto = wts
            .logits(x.as_tensor())
            .unwrap()
            .mul(&c)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert_close(
            &analytic,
            &to_vec(auto.get(x.as_tensor()).unwrap()),
            1e-12,
            1e-10,
            "vs autograd",
        );
    }
}
