//! RED, random expert distillation (Wang et al. 2019), the paper's non-adversarial baseline
//! (docs/method.md "Baselines and ablations"; paper section on RED and PU): a fixed random target network `f` and a
//! predictor `f_hat` trained on expert pairs only, before (or alongside) the policy; the
//! reward is high where the predictor has learned the target, i.e. on the expert's support.
//!
//! ```text
//! x      = [norm(s), a]                 (the observation normaliser, if given)
//! e(x)   = (1/K) sum_j (f_hat(x)_j - f(x)_j)^2          K = 100 outputs
//! l      = mean_{x in expert batch} e(x)                 (Adam)
//! r(x)   = exp(-scale * e(x) / sigma_e)
//! ```
//!
//! Wang et al. use `r = exp(-sigma e)` with a per-environment `sigma`; the paper (and its
//! reference `agents/red.py`) replaces `sigma` by the inverse of a running standard deviation
//! `sigma_e` of the prediction error, "inspired by [Burda et al. 2018]". Here `scale = 1` is
//! the paper's form; `sigma_e` is updated, as in the reference, with the errors of the expert
//! batches the predictor trains on (before each step), so it measures the spread of the
//! error on the expert data and the reward does not drift with the agent's own batches.
//!
//! Networks (the reference's): both `in -> 100 -> 100 -> 100`, LeakyReLU(0.1) after every
//! layer (the last included), orthogonal init with gain `sqrt(2 / (1 + 0.1^2))`, the target
//! never trained. The reference standardises states with the observation statistics and
//! clips to `[-5, 5]`, and does not use the gradient penalty with RED (nor is it needed: no
//! discriminator). State and running moments serialise ([`RunningMoments`] is serde; the
//! networks are [`ParamSet`]s).

use candle_core::{DType, Device, Tensor};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::forward_model::standardize_state;
use crate::nets::{Mlp, MlpConfig, ParamSet};
use crate::normalizer::RunningMeanStd;
use crate::ops::Activation;
use crate::optim::{Adam, AdamConfig};
use crate::purple::RunningMoments;
use crate::{Error, Result};

/// RED's options; `Default`-like constructor [`RedConfig::paper`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RedConfig {
    /// State size (with the absorbing flag, if any).
    pub state_dim: usize,
    /// Action size.
    pub action_dim: usize,
    /// Hidden sizes of both networks, `[100, 100]`.
    pub hidden: Vec<usize>,
    /// Embedding size `K`, 100.
    pub output: usize,
    /// LeakyReLU slope, 0.1.
    pub slope: f64,
    /// The predictor's Adam learning rate, 5e-4 (the reference's `red_lr`).
    pub lr: f64,
    /// `scale` in `exp(-scale e / sigma_e)`, 1.
    pub scale: f64,
}

impl RedConfig {
    /// The reference's sizes for states of `state_dim` and actions of `action_dim`.
    pub fn paper(state_dim: usize, action_dim: usize) -> Self {
        RedConfig {
            state_dim,
            action_dim,
            hidden: vec![100, 100],
            output: 100,
            slope: 0.1,
            lr: 5e-4,
            scale: 1.0,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.state_dim + self.action_dim == 0 || self.output == 0 || self.hidden.contains(&0) {
            return Err(config_err("red.sizes", "every layer needs a unit"));
        }
        if !(self.slope > 0.0 && self.slope < 1.0) {
            return Err(config_err("red.slope", "in (0, 1)"));
        }
        if !(self.lr > 0.0) {
            return Err(config_err("red.lr", "lr > 0"));
        }
        if !(self.scale > 0.0) {
            return Err(config_err("red.scale", "scale > 0"));
        }
        Ok(())
    }
}

/// Target, predictor and the running moments of the prediction error.
#[derive(Clone, Debug)]
pub struct Red {
    cfg: RedConfig,
    predictor: Mlp,
    target: Mlp,
    moments: RunningMoments,
}

impl Red {
    pub fn new<R: Rng + ?Sized>(
        cfg: RedConfig,
        dtype: DType,
        device: &Device,
        rng: &mut R,
    ) -> Result<Self> {
        cfg.validate()?;
        let gain = (2.0 / (1.0 + cfg.slope * cfg.slope)).sqrt();
        let mlp_cfg = MlpConfig {
            input: cfg.state_dim + cfg.action_dim,
            hidden: cfg.hidden.clone(),
            output: cfg.output,
            members: 1,
            activation: Activation::LeakyRelu(cfg.slope),
            layer_norm: false,
            hidden_gain: gain,
            output_gain: gain,
        };
        let target = Mlp::new(mlp_cfg.clone(), dtype, device, rng)?;
        let predictor = Mlp::new(mlp_cfg, dtype, device, rng)?;
        Ok(Red {
            cfg,
            predictor,
            target,
            moments: RunningMoments::new(),
        })
    }

    pub fn config(&self) -> &RedConfig {
        &self.cfg
    }
    /// The trained network's parameters.
    pub fn predictor_params(&self) -> &ParamSet {
        self.predictor.params()
    }
    /// The fixed random network's parameters (checkpoints).
    pub fn target_params(&self) -> &ParamSet {
        self.target.params()
    }
    /// The running moments behind `sigma_e`.
    pub fn moments(&self) -> &RunningMoments {
        &self.moments
    }
    /// Restores the running moments (checkpoints).
    pub fn set_moments(&mut self, m: RunningMoments) {
        self.moments = m;
    }

    fn input(&self, s: &Tensor, a: &Tensor, obs_norm: Option<&RunningMeanStd>) -> Result<Tensor> {
        let (bs, n) = s.dims2()?;
        let (ba, m) = a.dims2()?;
        if bs != ba || n != self.cfg.state_dim || m != self.cfg.action_dim {
            return Err(Error::Shape {
                context: "Red",
                expected: format!(
                    "[B, {}] and [B, {}]",
                    self.cfg.state_dim, self.cfg.action_dim
                ),
                got: format!("{:?} and {:?}", s.dims(), a.dims()),
            });
        }
        let s = match obs_norm {
            Some(norm) => standardize_state(s, norm)?.0,
            None => s.clone(),
        };
        Ok(Tensor::cat(&[&s, a], 1)?)
    }

    /// `e(x)` per pair, `[B]`, with its graph to the predictor.
    pub fn errors(
        &self,
        s: &Tensor,
        a: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<Tensor> {
        let x = self.input(s, a, obs_norm)?;
        let act = Activation::LeakyRelu(self.cfg.slope);
        let pred = act.apply(&self.predictor.forward(&x)?.squeeze(0)?)?;
        let targ = act
            .apply(&self.target.forward_frozen(&x)?.squeeze(0)?)?
            .detach();
        Ok((pred - targ)?.sqr()?.mean(1)?)
    }

    /// `r = exp(-scale e / sigma_e)` per pair (no update of `sigma_e`).
    pub fn rewards(
        &self,
        s: &Tensor,
        a: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<Vec<f32>> {
        let e = self
            .errors(s, a, obs_norm)?
            .detach()
            .to_dtype(DType::F64)?
            .to_vec1::<f64>()?;
        let k = self.cfg.scale / self.moments.std();
        Ok(e.iter().map(|e| (-k * e).exp() as f32).collect())
    }
}

/// What one predictor step reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RedMetrics {
    /// Mean prediction error on the expert batch, before the step.
    pub loss: f64,
    /// `sigma_e` after adding the batch.
    pub sigma: f64,
}

/// RED with the predictor's Adam.
pub struct RedLearner {
    pub red: Red,
    opt: Adam,
}

impl RedLearner {
    pub fn new(red: Red) -> Result<Self> {
        let opt = Adam::new(red.predictor.params(), AdamConfig::with_lr(red.cfg.lr))?;
        Ok(RedLearner { red, opt })
    }

    /// Adam steps taken.
    pub fn steps(&self) -> u64 {
        self.opt.steps()
    }

    /// One step on an expert batch: adds its errors to `sigma_e`'s moments, then descends
    /// their mean.
    pub fn update(
        &mut self,
        s: &Tensor,
        a: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<RedMetrics> {
        let e = self.red.errors(s, a, obs_norm)?;
        let values = e.detach().to_dtype(DType::F64)?.to_vec1::<f64>()?;
        if values.is_empty() {
            return Err(Error::NotEnoughData("an empty expert batch".into()));
        }
        self.red.moments.update(&values);
        let loss = e.mean_all()?;
        self.opt.step(&loss.backward()?)?;
        Ok(RedMetrics {
            loss: values.iter().sum::<f64>() / values.len() as f64,
            sigma: self.red.moments.std(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;

    #[test]
    fn predictor_learns_the_expert_support() {
        let (n, m) = (4, 2);
        let mut r = rng(7);
        let red = Red::new(
            RedConfig {
                lr: 2e-3,
                ..RedConfig::paper(n, m)
            },
            DType::F32,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let mut learner = RedLearner::new(red).unwrap();
        // Expert pairs: a tight cluster around (1, -1, 0.5, 2 | 0.3, -0.3).
        let centre_s = Tensor::new(&[[1.0f64, -1.0, 0.5, 2.0]], &Device::Cpu).unwrap();
        let centre_a = Tensor::new(&[[0.3f64, -0.3]], &Device::Cpu).unwrap();
        let expert = |r: &mut rand_chacha::ChaCha8Rng, b: usize| {
            let s = randn(&[b, n], 0.2, r).broadcast_add(&centre_s).unwrap();
            let a = randn(&[b, m], 0.1, r).broadcast_add(&centre_a).unwrap();
            (
                s.to_dtype(DType::F32).unwrap(),
                a.to_dtype(DType::F32).unwrap(),
            )
        };
        let (es, ea) = expert(&mut r, 256);
        let err = |l: &RedLearner, s: &Tensor, a: &Tensor| {
            to_vec(&l.red.errors(s, a, None).unwrap())
                .iter()
                .sum::<f64>()
                / s.dim(0).unwrap() as f64
        };
        let before = err(&learner, &es, &ea);
        let mut first_loss = None;
        for _ in 0..300 {
            let (s, a) = expert(&mut r, 64);
            let m = learner.update(&s, &a, None).unwrap();
            first_loss.get_or_insert(m.loss);
            assert!(m.sigma > 0.0);
        }
        let after = err(&learner, &es, &ea);
        assert!(after < 0.1 * before, "expert error {before} -> {after}");
        assert_eq!(learner.steps(), 300);
        // Random pairs far from the expert: larger error, lower reward.
        let rs = randn(&[256, n], 2.0, &mut r).to_dtype(DType::F32).unwrap();
        let ra = randn(&[256, m], 2.0, &mut r).to_dtype(DType::F32).unwrap();
        assert!(err(&learner, &rs, &ra) > 5.0 * after);
        let mean = |v: Vec<f32>| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        let r_exp = mean(learner.red.rewards(&es, &ea, None).unwrap());
        let r_rand = mean(learner.red.rewards(&rs, &ra, None).unwrap());
        assert!(
            r_exp > r_rand + 0.1,
            "reward on expert {r_exp} vs random {r_rand}"
        );
        // Every reward in [0, 1] (far pairs underflow to 0 in f32), expert ones above 0.
        for v in learner.red.rewards(&rs, &ra, None).unwrap() {
            assert!((0.0..=1.0).contains(&v));
        }
        assert!(learner
            .red
            .rewards(&es, &ea, None)
            .unwrap()
            .iter()
            .all(|&v| v > 0.0));
    }

    #[test]
    fn reward_is_the_scaled_exponential_of_the_error() {
        let mut r = rng(8);
        let mut red = Red::new(RedConfig::paper(3, 1), DType::F64, &Device::Cpu, &mut r).unwrap();
        let s = randn(&[5, 3], 1.0, &mut r);
        let a = randn(&[5, 1], 1.0, &mut r);
        let mut m = RunningMoments::new();
        m.update(&[0.5, 1.5, 3.0]);
        red.set_moments(m.clone());
        let e = to_vec(&red.errors(&s, &a, None).unwrap());
        assert!(
            e.iter().all(|&x| x > 0.0),
            "untrained predictor has zero error"
        );
        // By hand: the mean over K of the squared embedding difference.
        let act = Activation::LeakyRelu(0.1);
        let x = Tensor::cat(&[&s, &a], 1).unwrap();
        let p = to_vec(&act.apply(&red.predictor.forward(&x).unwrap()).unwrap());
        let t = to_vec(&act.apply(&red.target.forward(&x).unwrap()).unwrap());
        for b in 0..5 {
            let want: f64 = (0..100)
                .map(|j| (p[b * 100 + j] - t[b * 100 + j]).powi(2))
                .sum::<f64>()
                / 100.0;
            assert!((e[b] - want).abs() < 1e-12);
        }
        let rw = red.rewards(&s, &a, None).unwrap();
        for b in 0..5 {
            let want = (-e[b] / m.std()).exp();
            assert!((rw[b] as f64 - want).abs() < 1e-6, "{} vs {want}", rw[b]);
        }
        // The target never moves with the predictor's training.
        let before = red.target_params().to_flat().unwrap();
        let mut l = RedLearner::new(red).unwrap();
        l.update(&s, &a, None).unwrap();
        assert_eq!(l.red.target_params().to_flat().unwrap(), before);
    }
}
