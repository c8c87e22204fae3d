//! Plain Adam (no weight decay, PyTorch's bias correction) and Polyak averaging, both in
//! place over a network's [`ParamSet`]:
//!
//! ```text
//! m <- b1 m + (1 - b1) g          v <- b2 v + (1 - b2) g^2
//! p <- p - (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
//! target <- (1 - tau) target + tau online
//! ```
//!
//! On the CPU the update is one candle in-place op per tensor (no allocation; the moments
//! live in plain vectors owned by the optimiser); elsewhere it is written with tensor ops.
//! Gradient clipping by global norm (PyTorch's `clip_grad_norm_`) is folded into the same
//! pass as a scale on `g`.

use std::cell::RefCell;

use candle_core::backprop::GradStore;
use candle_core::{bail, CpuStorage, DType, InplaceOp2, Layout, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::ParamSet;
use crate::ops::{sum_sq, PolyakOp, Real};
use crate::Result;

/// Adam's hyper-parameters; `Default` is PyTorch's (`lr` 1e-3, betas (0.9, 0.999), eps 1e-8,
/// no weight decay).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// PyTorch's L2 weight decay: `g <- g + weight_decay * p` after the gradient's scaling.
    #[serde(default)]
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

impl AdamConfig {
    /// PyTorch's defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        AdamConfig {
            lr,
            ..Default::default()
        }
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.lr > 0.0) {
            return Err(config_err("adam.lr", "lr > 0"));
        }
        if !((0.0..1.0).contains(&self.beta1) && (0.0..1.0).contains(&self.beta2)) {
            return Err(config_err("adam.betas", "in [0, 1)"));
        }
        if !(self.eps > 0.0) {
            return Err(config_err("adam.eps", "eps > 0"));
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return Err(config_err("adam.weight_decay", "a finite weight decay >= 0"));
        }
        Ok(())
    }
}

enum Moments {
    F32(Vec<f32>, Vec<f32>),
    F64(Vec<f64>, Vec<f64>),
    /// Non-CPU devices (and the reference path of the tests).
    Tensors(Tensor, Tensor),
}

/// What a checkpoint of an f32 [`Adam`] holds: the step count and, per parameter tensor,
/// the first and second moments.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamState {
    pub t: u64,
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

/// Adam over one [`ParamSet`].
pub struct Adam {
    cfg: AdamConfig,
    params: ParamSet,
    moments: Vec<Moments>,
    t: u64,
}

struct AdamOp<'a> {
    moments: RefCell<&'a mut Moments>,
    /// `lr / (1 - b1^t)`.
    step_size: f64,
    /// `sqrt(1 - b2^t)`.
    sqrt_bc2: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    /// Multiplies the gradient (clipping).
    grad_scale: f64,
    weight_decay: f64,
}

impl InplaceOp2 for AdamOp<'_> {
    fn name(&self) -> &'static str {
        "liayn-adam"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dl: &Layout,
        src: &CpuStorage,
        sl: &Layout,
    ) -> candle_core::Result<()> {
        let (Some((ds, de)), Some((ss, se))) = (dl.contiguous_offsets(), sl.contiguous_offsets())
        else {
            bail!("adam: contiguous tensors expected")
        };
        if de - ds != se - ss {
            bail!("adam: gradient size mismatch")
        }
        let mut moments = self.moments.borrow_mut();
        let h = AdamHyper {
            b1: self.beta1,
            b2: self.beta2,
            scale: self.grad_scale,
            step: self.step_size,
            inv_bc2: 1.0 / self.sqrt_bc2,
            eps: self.eps,
            wd: self.weight_decay,
        };
        match (dst, src, &mut **moments) {
            (CpuStorage::F32(p), CpuStorage::F32(g), Moments::F32(m, v)) => {
                adam_dispatch(h, &mut p[ds..de], &g[ss..se], m, v)
            }
            (CpuStorage::F64(p), CpuStorage::F64(g), Moments::F64(m, v)) => {
                adam_dispatch(h, &mut p[ds..de], &g[ss..se], m, v)
            }
            _ => bail!("adam: dtype mismatch between parameter, gradient and moments"),
        }
        Ok(())
    }
}

#[derive(Clone, Copy)]
struct AdamHyper {
    b1: f64,
    b2: f64,
    scale: f64,
    step: f64,
    inv_bc2: f64,
    eps: f64,
    wd: f64,
}

#[inline(always)]
fn adam_kernel<T: Real>(h: AdamHyper, p: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
    let (b1, b2) = (T::from_f64(h.b1), T::from_f64(h.b2));
    let (c1, c2) = (T::from_f64(1.0 - h.b1), T::from_f64(1.0 - h.b2));
    let (scale, step, inv_bc2, eps, wd) = (
        T::from_f64(h.scale),
        T::from_f64(h.step),
        T::from_f64(h.inv_bc2),
        T::from_f64(h.eps),
        T::from_f64(h.wd),
    );
    let decay = h.wd != 0.0;
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let mut g = g * scale;
        if decay {
            g += wd * *p;
        }
        *m = b1 * *m + c1 * g;
        *v = b2 * *v + c2 * g * g;
        *p -= step * *m / (v.sqrt() * inv_bc2 + eps);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
unsafe fn adam_kernel_v4<T: Real>(h: AdamHyper, p: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
    adam_kernel(h, p, g, m, v)
}

/// The update loop, compiled for AVX-512 where the CPU has it.
fn adam_dispatch<T: Real>(h: AdamHyper, p: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
    #[cfg(target_arch = "x86_64")]
    if crate::ops::has_avx512() {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { adam_kernel_v4(h, p, g, m, v) };
    }
    adam_kernel(h, p, g, m, v)
}

impl Adam {
    /// An optimiser for `params` (shares the variables: updates are seen by the network).
    pub fn new(params: &ParamSet, cfg: AdamConfig) -> Result<Self> {
        cfg.validate()?;
        let moments = params
            .vars()
            .iter()
            .map(|v| -> Result<Moments> {
                let n = v.elem_count();
                Ok(match (v.device().is_cpu(), v.dtype()) {
                    (true, DType::F32) => Moments::F32(vec![0.0; n], vec![0.0; n]),
                    (true, DType::F64) => Moments::F64(vec![0.0; n], vec![0.0; n]),
                    _ => Moments::Tensors(v.zeros_like()?, v.zeros_like()?),
                })
            })
            .collect::<Result<_>>()?;
        Ok(Adam {
            cfg,
            params: params.clone(),
            moments,
            t: 0,
        })
    }

    /// Same, with the moments as tensors updated by tensor ops (the path of non-CPU devices).
    #[cfg(test)]
    fn new_tensor_path(params: &ParamSet, cfg: AdamConfig) -> Result<Self> {
        let mut a = Self::new(params, cfg)?;
        for (m, v) in a.moments.iter_mut().zip(params.vars()) {
            *m = Moments::Tensors(v.zeros_like()?, v.zeros_like()?);
        }
        Ok(a)
    }

    pub fn config(&self) -> &AdamConfig {
        &self.cfg
    }

    /// The number of steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// The state a checkpoint saves (f32 moments on the CPU; other optimisers have none to give).
    pub fn state(&self) -> Result<AdamState> {
        let (m, v) = self
            .moments()?
            .into_iter()
            .map(|(m, v)| (m.to_vec(), v.to_vec()))
            .unzip();
        Ok(AdamState { t: self.t, m, v })
    }

    /// The f32 moments `(m, v)` of each parameter tensor, borrowed (what [`Adam::state`]
    /// copies): a checkpoint writes them without a copy.
    pub fn moments(&self) -> Result<Vec<(&[f32], &[f32])>> {
        self.moments
            .iter()
            .map(|moments| match moments {
                Moments::F32(m, v) => Ok((m.as_slice(), v.as_slice())),
                _ => Err(config_err("adam.state", "the state of an f32 optimiser on the CPU")),
            })
            .collect()
    }

    /// The number of parameter tensors it steps.
    pub fn tensor_count(&self) -> usize {
        self.moments.len()
    }

    /// Restores a state saved by [`Adam::state`]: the same parameter shapes, f32 on the CPU.
    pub fn set_state(&mut self, s: AdamState) -> Result<()> {
        let sizes: Vec<usize> = self.params.vars().iter().map(|v| v.elem_count()).collect();
        let fits = |x: &[Vec<f32>]| x.len() == sizes.len() && x.iter().zip(&sizes).all(|(a, &n)| a.len() == n);
        if !fits(&s.m) || !fits(&s.v) {
            return Err(crate::Error::Shape {
                context: "Adam::set_state",
                expected: format!("moments of sizes {sizes:?}"),
                got: format!("{:?}", s.m.iter().map(Vec::len).collect::<Vec<_>>()),
            });
        }
        if !self.moments.iter().all(|m| matches!(m, Moments::F32(..))) {
            return Err(config_err("adam.state", "the state of an f32 optimiser on the CPU"));
        }
        for ((moments, m), v) in self.moments.iter_mut().zip(s.m).zip(s.v) {
            *moments = Moments::F32(m, v);
        }
        self.t = s.t;
        Ok(())
    }

    /// The gradients of this optimiser's parameters, in order (`None`: not reached).
    pub fn gradients(&self, grads: &GradStore) -> Vec<Option<Tensor>> {
        self.params
            .vars()
            .iter()
            .map(|v| grads.get(v.as_tensor()).cloned())
            .collect()
    }

    /// One step on the gradients found in `grads` (parameters without one are left alone, as
    /// PyTorch does for `grad = None`).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        let g = self.gradients(grads);
        self.step_with(&g, 1.0)
    }

    /// One step after clipping the global gradient norm to `max_norm`; returns the norm
    /// before clipping.
    pub fn step_clipped(&mut self, grads: &GradStore, max_norm: f64) -> Result<f64> {
        let g = self.gradients(grads);
        let norm = global_norm(&g)?;
        self.step_with(&g, clip_scale(norm, max_norm))?;
        Ok(norm)
    }

    /// One step on explicit gradients (aligned with the parameter set), each scaled by
    /// `grad_scale`.
    pub fn step_with(&mut self, grads: &[Option<Tensor>], grad_scale: f64) -> Result<()> {
        if grads.len() != self.moments.len() {
            return Err(crate::Error::Shape {
                context: "Adam::step_with",
                expected: self.moments.len().to_string(),
                got: grads.len().to_string(),
            });
        }
        self.t += 1;
        let t = self.t as i32;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            weight_decay,
        } = self.cfg;
        let step_size = lr / (1.0 - beta1.powi(t));
        let sqrt_bc2 = (1.0 - beta2.powi(t)).sqrt();
        for ((var, g), moments) in self.params.vars().iter().zip(grads).zip(&mut self.moments) {
            let Some(g) = g else { continue };
            let g = g.contiguous()?;
            if let Moments::Tensors(m, v) = moments {
                let mut g = (g * grad_scale)?;
                if weight_decay != 0.0 {
                    g = (g + (var.as_tensor() * weight_decay)?)?;
                }
                *m = ((&*m * beta1)? + (&g * (1.0 - beta1))?)?;
                *v = ((&*v * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
                let denom = ((v.sqrt()? / sqrt_bc2)? + eps)?;
                let update = (m.div(&denom)? * step_size)?;
                var.set(&(var.as_tensor() - update)?)?;
                continue;
            }
            let op = AdamOp {
                moments: RefCell::new(moments),
                step_size,
                sqrt_bc2,
                beta1,
                beta2,
                eps,
                grad_scale,
                weight_decay,
            };
            var.as_tensor().inplace_op2(&g, &op)?;
        }
        Ok(())
    }
}

/// `sqrt(sum_i |g_i|^2)` over the gradients present.
pub fn global_norm(grads: &[Option<Tensor>]) -> Result<f64> {
    let mut s = 0.0;
    for g in grads.iter().flatten() {
        s += sum_sq(&g.contiguous()?)?;
    }
    Ok(s.sqrt())
}

/// PyTorch's `clip_grad_norm_` factor: `min(1, max_norm / (norm + 1e-6))`.
pub fn clip_scale(norm: f64, max_norm: f64) -> f64 {
    (max_norm / (norm + 1e-6)).min(1.0)
}

/// `target <- (1 - tau) target + tau online`, in place, parameter by parameter.
pub fn polyak_update(target: &ParamSet, online: &ParamSet, tau: f64) -> Result<()> {
    target.check_same_structure(online)?;
    for (t, o) in target.vars().iter().zip(online.vars()) {
        if t.device().is_cpu() && t.is_contiguous() {
            t.as_tensor()
                .inplace_op2(&o.as_tensor().contiguous()?, &PolyakOp { tau })?;
        } else {
            t.set(&((t.as_tensor() * (1.0 - tau))? + (o.as_tensor() * tau)?)?)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{Mlp, MlpConfig};
    use crate::ops::Activation;
    use crate::testutil::*;
    use candle_core::Device;

    fn net(seed: u64, dtype: DType) -> Mlp {
        let cfg = MlpConfig {
            input: 3,
            hidden: vec![5],
            output: 2,
            members: 2,
            activation: Activation::Relu,
            layer_norm: true,
            hidden_gain: 1.0,
            output_gain: 1.0,
        };
        Mlp::new(cfg, dtype, &Device::Cpu, &mut rng(seed)).unwrap()
    }

    fn loss(n: &Mlp, x: &Tensor) -> Tensor {
        n.forward(x).unwrap().sqr().unwrap().sum_all().unwrap()
    }

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_the_gradient_sign() {
        let n = net(1, DType::F64);
        let x = randn(&[4, 3], 1.0, &mut rng(2));
        let before = n.params().to_flat().unwrap();
        let grads = loss(&n, &x).backward().unwrap();
        let mut opt = Adam::new(n.params(), AdamConfig::with_lr(0.01)).unwrap();
        let g: Vec<f64> = opt
            .gradients(&grads)
            .iter()
            .flat_map(|g| to_vec(g.as_ref().unwrap()))
            .collect();
        opt.step(&grads).unwrap();
        let after = n.params().to_flat().unwrap();
        for i in 0..g.len() {
            // m_hat = g, v_hat = g^2: the step is lr * g / (|g| + eps).
            let want = before[i] - 0.01 * g[i] / (g[i].abs() + 1e-8);
            assert!(
                (after[i] - want).abs() < 1e-12,
                "param {i}: {} vs {want}",
                after[i]
            );
        }
    }

    #[test]
    fn in_place_op_matches_tensor_path_over_several_steps_with_clipping_and_weight_decay() {
        for (dtype, weight_decay) in [(DType::F64, 0.0), (DType::F32, 0.0), (DType::F64, 0.05), (DType::F32, 0.05)] {
            let (a, b) = (net(3, dtype), net(3, dtype));
            let x = randn(&[6, 3], 1.0, &mut rng(4)).to_dtype(dtype).unwrap();
            let cfg = AdamConfig {
                weight_decay,
                ..AdamConfig::with_lr(0.003)
            };
            let mut oa = Adam::new(a.params(), cfg.clone()).unwrap();
            let mut ob = Adam::new_tensor_path(b.params(), cfg).unwrap();
            for _ in 0..5 {
                let na = oa
                    .step_clipped(&loss(&a, &x).backward().unwrap(), 0.5)
                    .unwrap();
                let nb = ob
                    .step_clipped(&loss(&b, &x).backward().unwrap(), 0.5)
                    .unwrap();
                assert!(na > 0.5, "clipping inactive");
                assert!((na - nb).abs() < 1e-4 * na);
            }
            let tol = if dtype == DType::F64 { 1e-12 } else { 1e-5 };
            assert_close(
                &a.params().to_flat().unwrap(),
                &b.params().to_flat().unwrap(),
                tol,
                tol,
                "adam paths",
            );
            assert!(a.params().to_flat().unwrap() != net(3, dtype).params().to_flat().unwrap());
        }
    }

    #[test]
    fn weight_decay_adds_lambda_p_to_the_gradient() {
        // One step from a zero gradient: m = wd p (1 - b1), v = (wd p)^2 (1 - b2), so the
        // bias-corrected step is lr * sign(p).
        let n = net(9, DType::F64);
        let before = n.params().to_flat().unwrap();
        let zeros: Vec<Option<Tensor>> = n.params().vars().iter().map(|v| Some(v.zeros_like().unwrap())).collect();
        let mut opt = Adam::new(n.params(), AdamConfig { weight_decay: 0.1, ..AdamConfig::with_lr(0.01) }).unwrap();
        opt.step_with(&zeros, 1.0).unwrap();
        for (b, a) in before.iter().zip(n.params().to_flat().unwrap()) {
            let want = b - 0.01 * (0.1 * b) / ((0.1 * b).abs() + 1e-8);
            assert!((a - want).abs() < 1e-12, "{a} vs {want}");
        }
        assert!(AdamConfig { weight_decay: -1.0, ..AdamConfig::default() }.validate().is_err());
    }

    #[test]
    fn a_restored_state_goes_on_bit_for_bit_and_a_foreign_one_is_refused() {
        let (a, b) = (net(11, DType::F32), net(11, DType::F32));
        let x = randn(&[6, 3], 1.0, &mut rng(12)).to_dtype(DType::F32).unwrap();
        let cfg = AdamConfig { weight_decay: 1e-3, ..AdamConfig::with_lr(0.01) };
        let mut oa = Adam::new(a.params(), cfg.clone()).unwrap();
        for _ in 0..3 {
            oa.step(&loss(&a, &x).backward().unwrap()).unwrap();
        }
        // b: the same weights and optimiser state, restored.
        for (vb, va) in b.params().vars().iter().zip(a.params().vars()) {
            vb.set(va.as_tensor()).unwrap();
        }
        let mut ob = Adam::new(b.params(), cfg.clone()).unwrap();
        ob.set_state(oa.state().unwrap()).unwrap();
        assert_eq!(ob.steps(), 3);
        for _ in 0..3 {
            oa.step(&loss(&a, &x).backward().unwrap()).unwrap();
            ob.step(&loss(&b, &x).backward().unwrap()).unwrap();
        }
        assert_eq!(a.params().to_flat().unwrap(), b.params().to_flat().unwrap());
        assert_eq!(oa.state().unwrap(), ob.state().unwrap());
        let (state, borrowed) = (oa.state().unwrap(), oa.moments().unwrap());
        assert_eq!(borrowed.len(), oa.tensor_count());
        assert!(borrowed.iter().zip(&state.m).zip(&state.v).all(|(((m, v), sm), sv)| m == sm && v == sv));
        let mut small = oa.state().unwrap();
        small.m[0].pop();
        assert!(ob.set_state(small).is_err());
        let f64_opt = Adam::new(net(11, DType::F64).params(), cfg).unwrap();
        assert!(f64_opt.state().is_err() && f64_opt.moments().is_err());
    }

    #[test]
    fn adam_decreases_a_quadratic() {
        let n = net(5, DType::F32);
        let x = randn(&[8, 3], 1.0, &mut rng(6))
            .to_dtype(DType::F32)
            .unwrap();
        let mut opt = Adam::new(n.params(), AdamConfig::with_lr(0.01)).unwrap();
        let l0 = loss(&n, &x).to_scalar::<f32>().unwrap();
        for _ in 0..100 {
            opt.step(&loss(&n, &x).backward().unwrap()).unwrap();
        }
        assert!(loss(&n, &x).to_scalar::<f32>().unwrap() < 0.1 * l0);
    }

    #[test]
    fn polyak_update_interpolates_every_parameter() {
        let (t, o) = (net(7, DType::F64), net(8, DType::F64));
        let (t0, o0) = (t.params().to_flat().unwrap(), o.params().to_flat().unwrap());
        polyak_update(t.params(), o.params(), 0.005).unwrap();
        let t1 = t.params().to_flat().unwrap();
        for i in 0..t0.len() {
            assert!((t1[i] - (0.995 * t0[i] + 0.005 * o0[i])).abs() < 1e-15);
        }
    }

    #[test]
    fn clip_scale_follows_pytorch() {
        assert_eq!(clip_scale(10.0, 40.0), 1.0);
        assert!((clip_scale(80.0, 40.0) - 40.0 / (80.0 + 1e-6)).abs() < 1e-15);
    }
}
