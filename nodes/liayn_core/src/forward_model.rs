//! The forward model `f_psi: (s, a) -> s'` of PURPLE and the G/H diagnostics (docs/method.md "Networks",
//! "PURPLE"; paper section "Towards fulfilling the premise"), learned by regression on replay
//! transitions:
//!
//! ```text
//! x        = [norm(s), a]                      norm: the observation normaliser, if given
//! f(s, a)  = MLP_psi(x)                        ForwardTarget::NextState (default)
//! f(s, a)  = s + MLP_psi(x)                    ForwardTarget::Delta
//! l_psi    = mean_{b, j} (f(s_b, a_b)_j - s'_{b, j})^2      (MSE, Adam, one step per agent step)
//! ```
//!
//! With `Delta` the loss is the same MSE (`f - s' = MLP - (s' - s)`), so only the
//! parameterisation changes. Either way `f` is the function that outputs the *next state*,
//! and `G = ||d f / d(s, a)||_F` is its Jacobian (see [`crate::diagnostics`]): with `Delta`
//! that Jacobian is `[I_n, 0] + d MLP / d(s, a)`, not the network's own Jacobian. `NextState`
//! is the default because it is the paper's `f_psi` as written and the authors' reference
//! (`agents/forward.py` regresses `s'` directly); `Delta` usually fits MuJoCo dynamics more
//! accurately (small steps: `s' ~ s`) and starts near `G = sqrt(n)` instead of near 0.
//!
//! Size: the paper gives none. [`ForwardModelConfig::paper`] takes 256-256 ReLU, no
//! normalisation (docs/method.md "Networks": ReLU, none), orthogonal init; the authors' reference is
//! [`ForwardModelConfig::reference`]: 100-100 LeakyReLU(0.1), output gain 0.01.
//! The learning rate is the actor's (2.5e-4), as in the reference.
//!
//! Inputs are the raw stored states (absorbing flag included, if any) and actions; with an
//! observation normaliser the first `norm.dim()` state columns are standardised and clipped to
//! `[-5, 5]` inside `f` (the reference standardises the forward model's state input with the
//! agent's running statistics), and the Jacobian is still taken w.r.t. the raw state, i.e.
//! it includes `d norm(s) / ds = diag(1 / std) * 1[|z| < 5]`. Raw coordinates are the ones
//! the discriminator (hence the reward Lipschitz constant `delta`) lives in.

use candle_core::{DType, Device, Tensor};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::{Mlp, MlpConfig, ParamSet};
use crate::normalizer::{RunningMeanStd, NORMALIZER_CLIP};
use crate::ops::Activation;
use crate::optim::{Adam, AdamConfig};
use crate::replay::TransitionBatch;
use crate::{Error, Result};

/// What the network regresses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ForwardTarget {
    /// `f(s, a) = MLP(x)`: the paper's `f_psi` and the reference.
    NextState,
    /// `f(s, a) = s + MLP(x)`: the network predicts `s' - s`.
    Delta,
}

/// The forward model's options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ForwardModelConfig {
    /// State size `n` (with the absorbing flag, if any).
    pub state_dim: usize,
    /// Action size `m`.
    pub action_dim: usize,
    /// Hidden sizes: 256-256 (not given by the paper); the reference 100-100.
    pub hidden: Vec<usize>,
    /// ReLU (docs/method.md "Networks"); the reference LeakyReLU(0.1).
    pub activation: Activation,
    /// Next state (default) or delta.
    pub target: ForwardTarget,
    /// Adam's learning rate: the actor's, 2.5e-4.
    pub lr: f64,
    /// Orthogonal-init gain of the output layer: 1 (paper choice), 0.01 (reference).
    pub output_gain: f64,
}

impl ForwardModelConfig {
    /// This project's choice for the paper: 256-256 ReLU, next state, lr 2.5e-4.
    pub fn paper(state_dim: usize, action_dim: usize) -> Self {
        ForwardModelConfig {
            state_dim,
            action_dim,
            hidden: vec![256, 256],
            activation: Activation::Relu,
            target: ForwardTarget::NextState,
            lr: 2.5e-4,
            output_gain: 1.0,
        }
    }

    /// The authors' reference (`agents/forward.py`): 100-100 LeakyReLU(0.1), head gain 0.01.
    pub fn reference(state_dim: usize, action_dim: usize) -> Self {
        ForwardModelConfig {
            hidden: vec![100, 100],
            activation: Activation::LeakyRelu(0.1),
            output_gain: 0.01,
            ..Self::paper(state_dim, action_dim)
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.state_dim == 0 || self.hidden.contains(&0) {
            return Err(config_err(
                "forward_model.sizes",
                "a state and every hidden layer need a unit",
            ));
        }
        if !(self.lr > 0.0) {
            return Err(config_err("forward_model.lr", "lr > 0"));
        }
        if let Activation::LeakyRelu(s) = self.activation {
            if !(s > 0.0 && s < 1.0) {
                return Err(config_err("forward_model.activation", "slope in (0, 1)"));
            }
        }
        Ok(())
    }
}

/// `x -> clip((x - mean) / std, -5, 5)` on the first `norm.dim()` columns of `s` (the rest,
/// the absorbing flag, passed through), and the derivative of that map per entry (a constant:
/// `1 / std` inside the clip, 0 where clipped, 1 on the passed-through columns), both `[B, n]`.
pub fn standardize_state(s: &Tensor, norm: &RunningMeanStd) -> Result<(Tensor, Tensor)> {
    let (b, n) = s.dims2()?;
    let d = norm.dim();
    if d > n {
        return Err(Error::Shape {
            context: "standardize_state",
            expected: format!("at least {d} state columns"),
            got: n.to_string(),
        });
    }
    let (dt, dev) = (s.dtype(), s.device());
    let mean = Tensor::from_slice(norm.mean(), (1, d), dev)?.to_dtype(dt)?;
    let std = Tensor::from_slice(&norm.std(), (1, d), dev)?.to_dtype(dt)?;
    let z = s
        .narrow(1, 0, d)?
        .broadcast_sub(&mean)?
        .broadcast_div(&std)?;
    let inside = z
        .abs()?
        .lt(NORMALIZER_CLIP)?
        .to_dtype(dt)?
        .broadcast_div(&std)?;
    let z = z.clamp(-NORMALIZER_CLIP, NORMALIZER_CLIP)?;
    if d == n {
        return Ok((z, inside));
    }
    let rest = s.narrow(1, d, n - d)?;
    Ok((
        Tensor::cat(&[&z, &rest], 1)?,
        Tensor::cat(&[&inside, &Tensor::ones((b, n - d), dt, dev)?], 1)?,
    ))
}

/// `f_psi`, one MLP (see the module docs).
#[derive(Clone, Debug)]
pub struct ForwardModel {
    cfg: ForwardModelConfig,
    mlp: Mlp,
}

impl ForwardModel {
    pub fn new<R: Rng + ?Sized>(
        cfg: ForwardModelConfig,
        dtype: DType,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        cfg.validate()?;
        let hidden_gain = match cfg.activation {
            Activation::LeakyRelu(s) => (2.0 / (1.0 + s * s)).sqrt(),
            _ => 2f64.sqrt(),
        };
        let mlp = Mlp::new(
            MlpConfig {
                input: cfg.state_dim + cfg.action_dim,
                hidden: cfg.hidden.clone(),
                output: cfg.state_dim,
                members: 1,
                activation: cfg.activation,
                layer_norm: false,
                hidden_gain,
                output_gain: cfg.output_gain,
            },
            dtype,
            device,
            rng,
        )?;
        Ok(ForwardModel { cfg, mlp })
    }

    pub fn config(&self) -> &ForwardModelConfig {
        &self.cfg
    }
    pub fn params(&self) -> &ParamSet {
        self.mlp.params()
    }
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    fn check(&self, s: &Tensor, a: &Tensor) -> Result<()> {
        let (bs, n) = s.dims2()?;
        let (ba, m) = a.dims2()?;
        if bs != ba || n != self.cfg.state_dim || m != self.cfg.action_dim {
            return Err(Error::Shape {
                context: "ForwardModel",
                expected: format!(
                    "[B, {}] and [B, {}]",
                    self.cfg.state_dim, self.cfg.action_dim
                ),
                got: format!("{:?} and {:?}", s.dims(), a.dims()),
            });
        }
        Ok(())
    }

    /// The network's input `[norm(s), a]`, `[B, n + m]`, and `d x / d(s, a)` per entry (the
    /// diagonal of the input map; ones without a normaliser), `[B, n + m]`.
    pub fn input(
        &self,
        s: &Tensor,
        a: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<(Tensor, Tensor)> {
        self.check(s, a)?;
        let (s_in, ds) = match obs_norm {
            Some(norm) => standardize_state(s, norm)?,
            None => (s.clone(), s.ones_like()?),
        };
        Ok((
            Tensor::cat(&[&s_in, a], 1)?,
            Tensor::cat(&[&ds, &a.ones_like()?], 1)?,
        ))
    }

    /// The predicted next states `f(s, a)`, `[B, n]`, with the graph to `psi`.
    pub fn predict(
        &self,
        s: &Tensor,
        a: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<Tensor> {
        let (x, _) = self.input(s, a, obs_norm)?;
        let out = self.mlp.forward(&x)?.squeeze(0)?;
        Ok(match self.cfg.target {
            ForwardTarget::NextState => out,
            ForwardTarget::Delta => (out + s)?,
        })
    }

    /// The regression loss `mean (f(s, a) - s')^2`, a scalar with its graph to `psi`.
    pub fn loss(
        &self,
        s: &Tensor,
        a: &Tensor,
        s_next: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<Tensor> {
        if s_next.dims() != s.dims() {
            return Err(Error::Shape {
                context: "ForwardModel::loss",
                expected: format!("{:?}", s.dims()),
                got: format!("{:?}", s_next.dims()),
            });
        }
        Ok((self.predict(s, a, obs_norm)? - s_next)?
            .sqr()?
            .mean_all()?)
    }
}

/// `(s, a, s')` tensors of a replay batch, `[B, n]`, `[B, m]`, `[B, n]`.
pub fn batch_tensors(
    batch: &TransitionBatch,
    device: &Device,
    dtype: DType,
) -> Result<(Tensor, Tensor, Tensor)> {
    let b = batch.rows;
    if b == 0 {
        return Err(Error::NotEnoughData("an empty transition batch".into()));
    }
    let (n, m) = (batch.obs.len() / b, batch.action.len() / b);
    let t = |v: &[f32], c: usize| -> Result<Tensor> {
        Ok(Tensor::from_slice(v, (b, c), device)?.to_dtype(dtype)?)
    };
    Ok((
        t(&batch.obs, n)?,
        t(&batch.action, m)?,
        t(&batch.next_obs, n)?,
    ))
}

/// What one regression step reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ForwardModelMetrics {
    /// The MSE before the step.
    pub loss: f64,
}

/// The forward model and its Adam: one [`ForwardModelLearner::update`] per agent step.
pub struct ForwardModelLearner {
    pub model: ForwardModel,
    opt: Adam,
}

impl ForwardModelLearner {
    pub fn new(model: ForwardModel) -> Result<Self> {
        let opt = Adam::new(model.params(), AdamConfig::with_lr(model.cfg.lr))?;
        Ok(ForwardModelLearner { model, opt })
    }

    /// Adam steps taken.
    pub fn steps(&self) -> u64 {
        self.opt.steps()
    }

    /// Its Adam, for a checkpoint to save and restore.
    pub fn opt(&self) -> &Adam {
        &self.opt
    }
    pub fn opt_mut(&mut self) -> &mut Adam {
        &mut self.opt
    }

    /// One Adam step on the MSE of `(s, a, s')`.
    pub fn update(
        &mut self,
        s: &Tensor,
        a: &Tensor,
        s_next: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<ForwardModelMetrics> {
        let loss = self.model.loss(s, a, s_next, obs_norm)?;
        let value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
        self.opt.step(&loss.backward()?)?;
        Ok(ForwardModelMetrics { loss: value })
    }

    /// [`ForwardModelLearner::update`] on a replay batch (one-step transitions `(s, a, s')`,
    /// not the n-step bootstrap state).
    pub fn update_on_batch(
        &mut self,
        batch: &TransitionBatch,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<ForwardModelMetrics> {
        let p = &self.model.params().vars()[0];
        let (s, a, s_next) = batch_tensors(batch, p.device(), p.dtype())?;
        self.update(&s, &a, &s_next, obs_norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;

    #[test]
    fn learns_linear_dynamics_in_both_parameterisations() {
        // s' = A s + B a, a smooth map both parameterisations can fit.
        let (n, m) = (3, 2);
        let a_mat = [0.9, 0.1, 0.0, -0.1, 0.95, 0.05, 0.0, 0.2, 0.8];
        let b_mat = [0.5, 0.0, 0.0, 0.3, 0.2, -0.4];
        for target in [ForwardTarget::NextState, ForwardTarget::Delta] {
            let mut r = rng(31);
            let cfg = ForwardModelConfig {
                hidden: vec![64, 64],
                target,
                lr: 3e-3,
                ..ForwardModelConfig::paper(n, m)
            };
            let model = ForwardModel::new(cfg, DType::F32, &Device::Cpu, &mut r).unwrap();
            let mut learner = ForwardModelLearner::new(model).unwrap();
            let make = |r: &mut rand_chacha::ChaCha8Rng| {
                let s = to_vec(&randn(&[128, n], 1.0, r));
                let a = to_vec(&randn(&[128, m], 1.0, r));
                let mut sn = vec![0.0; 128 * n];
                for b in 0..128 {
                    for i in 0..n {
                        sn[b * n + i] =
                            (0..n).map(|j| a_mat[i * n + j] * s[b * n + j]).sum::<f64>()
                                + (0..m).map(|j| b_mat[i * m + j] * a[b * m + j]).sum::<f64>();
                    }
                }
                let t = |v: Vec<f64>, c: usize| {
                    Tensor::from_vec(v, (128, c), &Device::Cpu)
                        .unwrap()
                        .to_dtype(DType::F32)
                        .unwrap()
                };
                (t(s, n), t(a, m), t(sn, n))
            };
            let (ts, ta, tn) = make(&mut r);
            let first = learner.model.loss(&ts, &ta, &tn, None).unwrap();
            let first = first.to_scalar::<f32>().unwrap();
            for _ in 0..400 {
                let (s, a, sn) = make(&mut r);
                learner.update(&s, &a, &sn, None).unwrap();
            }
            let last = learner.model.loss(&ts, &ta, &tn, None).unwrap();
            let last = last.to_scalar::<f32>().unwrap();
            assert!(last < 0.05 * first, "{target:?}: {first} -> {last}");
            assert_eq!(learner.steps(), 400);
        }
    }

    #[test]
    fn standardisation_passes_the_flag_and_reports_its_derivative() {
        let mut norm = RunningMeanStd::new(2);
        norm.update(&[0.0, 10.0, 2.0, 14.0]).unwrap(); // mean (1, 12), std (1, 2)
        let s = Tensor::new(&[[2.0f64, 12.0, 1.0], [1.0, 30.0, 0.0]], &Device::Cpu).unwrap();
        let (z, dz) = standardize_state(&s, &norm).unwrap();
        let (z, dz) = (to_vec(&z), to_vec(&dz));
        let std1 = (1.0f64 + 1e-8).sqrt();
        let std2 = (4.0f64 + 1e-8).sqrt();
        assert_close(&z, &[1.0 / std1, 0.0, 1.0, 0.0, 5.0, 0.0], 1e-7, 0.0, "z");
        // Clipped (30 -> 9 std away): derivative 0; the flag column: 1.
        assert_close(
            &dz,
            &[1.0 / std1, 1.0 / std2, 1.0, 1.0 / std1, 0.0, 1.0],
            1e-12,
            0.0,
            "dz",
        );
    }

    #[test]
    fn rejects_mismatched_shapes() {
        let model = ForwardModel::new(
            ForwardModelConfig::reference(4, 2),
            DType::F64,
            &Device::Cpu,
            &mut rng(1),
        )
        .unwrap();
        let s = randn(&[5, 4], 1.0, &mut rng(2));
        let a = randn(&[5, 3], 1.0, &mut rng(3));
        assert!(model.predict(&s, &a, None).is_err());
        assert!(ForwardModelConfig {
            lr: 0.0,
            ..ForwardModelConfig::paper(4, 2)
        }
        .validate()
        .is_err());
    }
}
