//! The discriminator's objective (docs/method.md "Losses"), expert = positive label:
//!
//! ```text
//! l_phi = E_expert[-log D] + E_replay[-log(1 - D)] - c_H * E[H(D)] + lambda * R(k)
//! ```
//!
//! Erratum: the paper (eq. `varphiloss`) prints the two log terms swapped relative to its own
//! labelling and reward; the consistent version is the one above: `D -> 1` on expert pairs,
//! and the reward `-log(1 - D)` is high where the agent looks like the expert. The test
//! `training_pushes_d_to_one_on_expert_and_rewards_expert_like_pairs` checks exactly that.
//!
//! Everything is written on the logits `f` (`D = sigmoid(f)`), numerically stable:
//! `-log D = softplus(-f)`, `-log(1 - D) = softplus(f)`, and the Bernoulli entropy
//! `H(D) = D softplus(-f) + (1 - D) softplus(f)`.
//!
//! Options:
//! - one-sided label smoothing: expert labels `y ~ U(0.7, 1.2)` per pair, BCE
//!   `y softplus(-f) + (1 - y) softplus(f)` (agent labels stay 0);
//! - entropy bonus `c_H = 0.001` on both batches (the paper's table);
//! - positive-unlabeled (Xu et al. 2019), expert positive, agent unlabeled, class prior
//!   `eta = 0.25`, non-negative risk:
//!   `eta E_E[softplus(-f)] + max(0, E_A[softplus(f)] - eta E_E[softplus(f)])`.
//!   With PU, label smoothing is not applied.

use candle_core::{DType, Tensor};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::config_err;
use crate::nets::Discriminator;
use crate::optim::{Adam, AdamConfig};
use crate::penalty::{penalty_from_gradient, penalty_points, row_norms, PenaltyConfig};
use crate::reward::{reward_from_logits, RewardForm};
pub use crate::logistic::{sigmoid, softplus};
use crate::Result;

/// Options of the discriminator loss; `Default` is the paper's configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiscriminatorLossConfig {
    /// One-sided uniform label smoothing of the expert labels (`LS` in the paper's
    /// ablations; off by default).
    pub label_smoothing: bool,
    /// Range of the smoothed expert labels, `(0.7, 1.2)`.
    pub smoothing_range: (f64, f64),
    /// Entropy bonus scale `c_H`, 0.001.
    pub entropy_coef: f64,
    /// Positive-unlabeled objective with class prior `eta` (0.25 in the paper's `PU` run).
    pub positive_unlabeled: Option<f64>,
}

impl Default for DiscriminatorLossConfig {
    fn default() -> Self {
        DiscriminatorLossConfig {
            label_smoothing: false,
            smoothing_range: (0.7, 1.2),
            entropy_coef: 0.001,
            positive_unlabeled: None,
        }
    }
}

impl DiscriminatorLossConfig {
    pub fn validate(&self) -> Result<()> {
        let (lo, hi) = self.smoothing_range;
        if !(lo <= hi) {
            return Err(config_err("discriminator.smoothing_range", "low <= high"));
        }
        if !(self.entropy_coef >= 0.0) {
            return Err(config_err("discriminator.entropy_coef", ">= 0"));
        }
        if let Some(eta) = self.positive_unlabeled {
            if !(eta > 0.0 && eta < 1.0) {
                return Err(config_err(
                    "discriminator.positive_unlabeled",
                    "eta in (0, 1)",
                ));
            }
        }
        Ok(())
    }
}

/// Scalars to log from one loss evaluation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiscriminatorMetrics {
    /// `E_expert[-log D]` (with the smoothed labels, if any).
    pub expert_loss: f64,
    /// `E_replay[-log(1 - D)]`.
    pub agent_loss: f64,
    /// Mean Bernoulli entropy of `D` over both batches.
    pub entropy: f64,
    /// Fraction of expert pairs with `D > 1/2`.
    pub expert_accuracy: f64,
    /// Fraction of agent pairs with `D < 1/2`.
    pub agent_accuracy: f64,
    /// The total classification loss (penalty excluded).
    pub loss: f64,
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(t.to_dtype(DType::F64)?.to_scalar::<f64>()?)
}

/// The classification part of `l_phi` from expert logits `[Be]` and agent logits `[Ba]`.
/// Returns the loss (a scalar with its graph) and its metrics. `rng` draws the smoothed
/// labels.
pub fn discriminator_loss<R: Rng + ?Sized>(
    expert_logits: &Tensor,
    agent_logits: &Tensor,
    cfg: &DiscriminatorLossConfig,
    rng: &mut R,
) -> Result<(Tensor, DiscriminatorMetrics)> {
    let sp_neg_e = softplus(&expert_logits.neg()?)?; // -log D(expert)
    let sp_pos_e = softplus(expert_logits)?; // -log(1 - D(expert))
    let sp_pos_a = softplus(agent_logits)?; // -log(1 - D(agent))
    let agent_term = sp_pos_a.mean_all()?;
    let (expert_term, mut loss) = match cfg.positive_unlabeled {
        Some(eta) => {
            let pos = (sp_neg_e.mean_all()? * eta)?;
            let unlabeled = (&agent_term - (sp_pos_e.mean_all()? * eta)?)?.relu()?;
            (sp_neg_e.mean_all()?, (pos + unlabeled)?)
        }
        None => {
            let expert_term = if cfg.label_smoothing {
                let (lo, hi) = cfg.smoothing_range;
                let n = expert_logits.elem_count();
                let y: Vec<f64> = (0..n)
                    .map(|_| lo + (hi - lo) * rng.random::<f64>())
                    .collect();
                let y = Tensor::from_vec(y, n, expert_logits.device())?
                    .to_dtype(expert_logits.dtype())?;
                // y * (-log D) + (1 - y) * (-log(1 - D))
                (y.mul(&sp_neg_e)? + (1.0 - &y)?.mul(&sp_pos_e)?)?.mean_all()?
            } else {
                sp_neg_e.mean_all()?
            };
            (expert_term.clone(), (expert_term + &agent_term)?)
        }
    };
    let all = Tensor::cat(&[expert_logits, agent_logits], 0)?;
    let entropy = bernoulli_entropy(&all)?.mean_all()?;
    if cfg.entropy_coef > 0.0 {
        loss = (loss - (&entropy * cfg.entropy_coef)?)?;
    }
    let frac = |t: &Tensor, positive: bool| -> Result<f64> {
        let m = if positive { t.gt(0.0)? } else { t.lt(0.0)? };
        scalar(&m.to_dtype(DType::F64)?.mean_all()?)
    };
    let metrics = DiscriminatorMetrics {
        expert_loss: scalar(&expert_term)?,
        agent_loss: scalar(&agent_term)?,
        entropy: scalar(&entropy)?,
        expert_accuracy: frac(expert_logits, true)?,
        agent_accuracy: frac(agent_logits, false)?,
        loss: scalar(&loss)?,
    };
    Ok((loss, metrics))
}

/// `H(sigmoid(f)) = D softplus(-f) + (1 - D) softplus(f)` per logit.
pub fn bernoulli_entropy(logits: &Tensor) -> Result<Tensor> {
    let d = sigmoid(logits)?;
    Ok((d.mul(&softplus(&logits.neg()?)?)? + (1.0 - &d)?.mul(&softplus(logits)?)?)?)
}

/// What one discriminator step reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiscriminatorStepMetrics {
    pub loss: DiscriminatorMetrics,
    /// `R(k)` (0 with NoGP).
    pub penalty: f64,
    /// Mean `||grad_x D||` at the penalty points (0 with NoGP).
    pub penalty_grad_norm: f64,
    /// Mean `D` on the expert and on the agent pairs of the step.
    pub d_expert: f64,
    pub d_agent: f64,
}

/// What the diagnostics read of D at a batch of `(s, a)` rows ([`DiscriminatorLearner::probe`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DiscriminatorProbe {
    /// `D(x)` per row.
    pub d: Vec<f64>,
    /// `||grad_x D||` per row (of the logit with `penalty.on_logit`: the penalty's norm).
    pub grad_norm: Vec<f64>,
    /// `||grad_x f||` per row, `f` the logit (`grad D = D (1 - D) grad f`).
    pub logit_grad_norm: Vec<f64>,
}

/// The discriminator, its Adam (learning rate 5e-4) and its loss options: the reward learner.
///
/// Its Adam is reachable ([`DiscriminatorLearner::opt`]) and so are D's power-iteration
/// vectors (`d.sn_vectors()`), so that a checkpoint restores the learner bit for bit.
pub struct DiscriminatorLearner {
    pub d: Discriminator,
    pub loss_cfg: DiscriminatorLossConfig,
    pub penalty_cfg: PenaltyConfig,
    /// Columns of D's input that are the state (the rest is the action).
    pub state_dim: usize,
    /// Clamp of every input entry to `[-c, c]` before D sees it (0: none). The reference
    /// clamps D's raw state inputs at 5 (a clamp named for standardised inputs; its D
    /// standardises only with `d_batch_norm`, off by default).
    pub input_clip: f64,
    opt: Adam,
}

impl DiscriminatorLearner {
    pub fn new(
        d: Discriminator,
        lr: f64,
        loss_cfg: DiscriminatorLossConfig,
        penalty_cfg: PenaltyConfig,
        state_dim: usize,
    ) -> Result<Self> {
        loss_cfg.validate()?;
        penalty_cfg.validate()?;
        if state_dim > d.config().input {
            return Err(config_err(
                "discriminator.state_dim",
                "larger than the input",
            ));
        }
        Ok(DiscriminatorLearner {
            opt: Adam::new(d.params(), AdamConfig::with_lr(lr))?,
            d,
            loss_cfg,
            penalty_cfg,
            state_dim,
            input_clip: 0.0,
        })
    }

    /// The same learner with its inputs clamped to `[-clip, clip]` (0: none).
    pub fn with_input_clip(mut self, clip: f64) -> Result<Self> {
        if !(clip >= 0.0) {
            return Err(config_err("discriminator.input_clip", ">= 0"));
        }
        self.input_clip = clip;
        Ok(self)
    }

    pub fn opt(&self) -> &Adam {
        &self.opt
    }
    pub fn opt_mut(&mut self) -> &mut Adam {
        &mut self.opt
    }

    /// `x` as D sees it (clamped with `input_clip`).
    pub fn clip_inputs(&self, x: &Tensor) -> Result<Tensor> {
        Ok(if self.input_clip > 0.0 {
            x.clamp(-self.input_clip, self.input_clip)?
        } else {
            x.clone()
        })
    }

    /// Where the penalty is taken, clipped like every input of D: WGAN-GP's interpolations of
    /// clipped rows lie in the box already, but DRAGAN's and NAGARD's noise (std sqrt 10)
    /// would put most points outside it, where neither the reward nor the diagnostics ever
    /// evaluate D (the reference clamps inside D's forward).
    pub fn penalty_points<R: Rng + ?Sized>(&self, agent: &Tensor, expert: &Tensor, rng: &mut R) -> Result<Option<Tensor>> {
        penalty_points(&self.penalty_cfg, agent, expert, self.state_dim, rng)?
            .map(|p| self.clip_inputs(&p))
            .transpose()
    }

    /// One step on an expert batch and an agent (replay) batch, both `[B, d]` raw `(s, a)`:
    /// one power iteration, `l_phi` with the penalty, one Adam step.
    pub fn update<R: Rng + ?Sized>(
        &mut self,
        expert: &Tensor,
        agent: &Tensor,
        rng: &mut R,
    ) -> Result<DiscriminatorStepMetrics> {
        let (expert, agent) = (self.clip_inputs(expert)?, self.clip_inputs(agent)?);
        let w = self.d.weights(true)?;
        let (be, ba) = (expert.dim(0)?, agent.dim(0)?);
        let points = self.penalty_points(&agent, &expert, rng)?;
        // One forward for the expert, agent and penalty rows; input gradients of the last.
        let x = match &points {
            Some(p) => Tensor::cat(&[&expert, &agent, p], 0)?,
            None => Tensor::cat(&[&expert, &agent], 0)?,
        };
        let (logits, grad_f) = w.evaluate(&x, be + ba)?;
        let (fe, fa) = (logits.narrow(0, 0, be)?, logits.narrow(0, be, ba)?);
        let (mut loss, metrics) = discriminator_loss(&fe, &fa, &self.loss_cfg, rng)?;
        let mean_d = |f: &Tensor| scalar(&sigmoid(&f.detach())?.mean_all()?);
        let mut out = DiscriminatorStepMetrics {
            loss: metrics,
            d_expert: mean_d(&fe)?,
            d_agent: mean_d(&fa)?,
            ..Default::default()
        };
        if let Some(p) = &points {
            let fp = logits.narrow(0, be + ba, p.dim(0)?)?;
            let pen = penalty_from_gradient(&fp, &grad_f, &self.penalty_cfg)?;
            out.penalty = pen.value;
            out.penalty_grad_norm = pen.grad_norm_mean;
            loss = (loss + pen.loss)?;
        }
        self.opt.step(&loss.backward()?)?;
        Ok(out)
    }

    /// Logits of raw `(s, a)` rows with the current D (stored `u`, no iteration), with their
    /// graph to the inputs and to `phi`.
    pub fn logits(&mut self, x: &Tensor) -> Result<Tensor> {
        let x = self.clip_inputs(x)?;
        self.d.weights(false)?.logits(&x)
    }

    /// Rewards of raw `(s, a)` rows, `[B]`, with the current `D` (stored `u`, no iteration),
    /// without a graph.
    pub fn reward(&mut self, x: &Tensor, form: RewardForm) -> Result<Tensor> {
        let x = self.clip_inputs(&x.detach())?;
        let w = self.d.weights(false)?.detached();
        reward_from_logits(&w.logits(&x)?, form)
    }

    /// `D`, `||grad D||` and `||grad f||` at raw `(s, a)` rows with the current D (stored
    /// `u`, no iteration, inputs clipped as in training), no graph.
    pub fn probe(&mut self, x: &Tensor) -> Result<DiscriminatorProbe> {
        let x = self.clip_inputs(&x.detach())?;
        let (logits, g) = self.d.weights(false)?.detached().evaluate(&x, 0)?;
        let p = sigmoid(&logits)?;
        let to_vec = |t: &Tensor| -> Result<Vec<f64>> { Ok(t.to_dtype(DType::F64)?.to_vec1::<f64>()?) };
        let logit_grad_norm = to_vec(&row_norms(&g)?)?;
        let grad_norm = if self.penalty_cfg.on_logit {
            logit_grad_norm.clone()
        } else {
            // grad D = D (1 - D) grad f
            to_vec(&row_norms(&g.broadcast_mul(&(&p * (1.0 - &p)?)?.unsqueeze(1)?)?)?)?
        };
        Ok(DiscriminatorProbe {
            d: to_vec(&p)?,
            grad_norm,
            logit_grad_norm,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{Discriminator, DiscriminatorConfig};
    use crate::reward::{reward_from_logits, RewardForm};
    use crate::testutil::*;
    use candle_core::Device;

    fn t(v: &[f64]) -> Tensor {
        Tensor::new(v, &Device::Cpu).unwrap()
    }

    fn sp(x: f64) -> f64 {
        (1.0 + x.exp()).ln()
    }

    #[test]
    fn bce_matches_hand_computation_with_expert_as_positive() {
        let (e, a) = ([2.0, -1.0], [0.5, -3.0]);
        let cfg = DiscriminatorLossConfig {
            entropy_coef: 0.0,
            ..Default::default()
        };
        let (loss, m) = discriminator_loss(&t(&e), &t(&a), &cfg, &mut rng(0)).unwrap();
        let want_e = (sp(-2.0) + sp(1.0)) / 2.0; // -log sigmoid(f)
        let want_a = (sp(0.5) + sp(-3.0)) / 2.0; // -log(1 - sigmoid(f))
        assert!((m.expert_loss - want_e).abs() < 1e-12 && (m.agent_loss - want_a).abs() < 1e-12);
        assert!((loss.to_scalar::<f64>().unwrap() - want_e - want_a).abs() < 1e-12);
        assert_eq!((m.expert_accuracy, m.agent_accuracy), (0.5, 0.5));
    }

    #[test]
    fn softplus_is_stable_for_large_logits() {
        let v = to_vec(&softplus(&t(&[-800.0, 0.0, 800.0])).unwrap());
        assert!(v[0] >= 0.0 && v[0] < 1e-300 && (v[1] - 2f64.ln()).abs() < 1e-15 && v[2] == 800.0);
    }

    #[test]
    fn sigmoid_and_entropy_have_finite_gradients_at_saturated_logits() {
        use candle_core::{Device, Var};
        for dt in [DType::F32, DType::F64] {
            let f = Var::from_tensor(&Tensor::new(&[-800.0f64, -90.0, 0.0, 90.0, 800.0], &Device::Cpu).unwrap().to_dtype(dt).unwrap()).unwrap();
            let d = sigmoid(f.as_tensor()).unwrap();
            let v = to_vec(&d);
            assert!(v[0] == 0.0 && v[1] < 1e-30 && v[2] == 0.5 && v[3] == 1.0 && v[4] == 1.0, "{dt:?} {v:?}");
            for loss in [d.sum_all().unwrap(), bernoulli_entropy(f.as_tensor()).unwrap().sum_all().unwrap()] {
                let g = loss.backward().unwrap();
                let g = to_vec(g.get(f.as_tensor()).unwrap());
                assert!(g.iter().all(|x| x.is_finite()), "{dt:?} {g:?}");
            }
        }
    }

    #[test]
    fn entropy_bonus_lowers_the_loss_by_its_scaled_entropy() {
        let (e, a) = (t(&[0.3, -0.2]), t(&[1.5]));
        let off = DiscriminatorLossConfig {
            entropy_coef: 0.0,
            ..Default::default()
        };
        let on = DiscriminatorLossConfig::default();
        let (l0, _) = discriminator_loss(&e, &a, &off, &mut rng(0)).unwrap();
        let (l1, m1) = discriminator_loss(&e, &a, &on, &mut rng(0)).unwrap();
        let h = |f: f64| {
            let p = 1.0 / (1.0 + (-f).exp());
            -p * p.ln() - (1.0 - p) * (1.0 - p).ln()
        };
        let want_h = (h(0.3) + h(-0.2) + h(1.5)) / 3.0;
        assert!((m1.entropy - want_h).abs() < 1e-12);
        let diff = l0.to_scalar::<f64>().unwrap() - l1.to_scalar::<f64>().unwrap();
        assert!((diff - 0.001 * want_h).abs() < 1e-12);
    }

    #[test]
    fn label_smoothing_draws_expert_labels_in_range() {
        // With f = 0 both softplus terms are log 2 whatever y; use f != 0 and invert the loss
        // to recover the mean label: y sp(-f) + (1 - y) sp(f) = sp(f) - y f.
        let f = 1.3;
        let n = 20_000;
        let e = Tensor::full(f, n, &Device::Cpu).unwrap();
        let a = t(&[0.0]);
        let cfg = DiscriminatorLossConfig {
            label_smoothing: true,
            entropy_coef: 0.0,
            ..Default::default()
        };
        let (_, m) = discriminator_loss(&e, &a, &cfg, &mut rng(3)).unwrap();
        let mean_y = (sp(f) - m.expert_loss) / f;
        assert!((mean_y - 0.95).abs() < 0.005, "mean label {mean_y}");
        // Individual labels: with one expert pair the loss pins y, which must lie in range,
        // and the draws must spread over the range.
        let mut ys = Vec::new();
        let mut r = rng(4);
        for _ in 0..500 {
            let (_, m) = discriminator_loss(&t(&[f]), &a, &cfg, &mut r).unwrap();
            ys.push((sp(f) - m.expert_loss) / f);
        }
        assert!(ys.iter().all(|y| (0.7 - 1e-9..=1.2 + 1e-9).contains(y)));
        let (lo, hi) = ys
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &y| (l.min(y), h.max(y)));
        assert!(lo < 0.72 && hi > 1.18, "labels span [{lo}, {hi}]");
    }

    #[test]
    fn positive_unlabeled_risk_matches_hand_computation_and_clamps() {
        let eta = 0.25;
        let cfg = DiscriminatorLossConfig {
            positive_unlabeled: Some(eta),
            entropy_coef: 0.0,
            ..Default::default()
        };
        // Active branch: the unlabeled risk exceeds eta * the positives' negative risk.
        let (e, a) = ([1.0, 2.0], [0.5, 1.0]);
        let (loss, _) = discriminator_loss(&t(&e), &t(&a), &cfg, &mut rng(0)).unwrap();
        let pos = eta * (sp(-1.0) + sp(-2.0)) / 2.0;
        let unl = (sp(0.5) + sp(1.0)) / 2.0 - eta * (sp(1.0) + sp(2.0)) / 2.0;
        assert!(unl > 0.0);
        assert!((loss.to_scalar::<f64>().unwrap() - (pos + unl)).abs() < 1e-12);
        // Clamped branch: agent pairs already scored as negatives, expert pairs as negatives
        // too (large positive-class negative risk): the unlabeled part is clamped at 0.
        let (e, a) = ([6.0, 5.0], [-6.0, -5.0]);
        let (loss, _) = discriminator_loss(&t(&e), &t(&a), &cfg, &mut rng(0)).unwrap();
        let unl = (sp(-6.0) + sp(-5.0)) / 2.0 - eta * (sp(6.0) + sp(5.0)) / 2.0;
        assert!(unl < 0.0);
        let pos = eta * (sp(-6.0) + sp(-5.0)) / 2.0;
        assert!((loss.to_scalar::<f64>().unwrap() - pos).abs() < 1e-12);
    }

    /// The erratum (docs/method.md "Losses"): minimising l_phi must drive D to 1 on expert pairs and to
    /// 0 on agent pairs, and the minimax reward -log(1 - D) must then be higher on expert-like
    /// pairs. With the paper's printed (swapped) loss both assertions fail.
    #[test]
    fn training_pushes_d_to_one_on_expert_and_rewards_expert_like_pairs() {
        let mut r = rng(5);
        let mut d = Discriminator::new(
            DiscriminatorConfig::paper(3),
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let expert = (randn(&[64, 3], 0.3, &mut r) + 1.0).unwrap();
        let agent = (randn(&[64, 3], 0.3, &mut r) - 1.0).unwrap();
        let cfg = DiscriminatorLossConfig::default();
        for _ in 0..200 {
            let w = d.weights(true).unwrap();
            let (loss, _) = discriminator_loss(
                &w.logits(&expert).unwrap(),
                &w.logits(&agent).unwrap(),
                &cfg,
                &mut r,
            )
            .unwrap();
            let g = loss.backward().unwrap();
            for v in d.params().vars() {
                let step = (g.get(v.as_tensor()).unwrap() * 0.5).unwrap();
                v.set(&(v.as_tensor() - step).unwrap()).unwrap();
            }
        }
        let w = d.weights(false).unwrap();
        let (fe, fa) = (w.logits(&expert).unwrap(), w.logits(&agent).unwrap());
        let de = to_vec(&sigmoid(&fe).unwrap());
        let da = to_vec(&sigmoid(&fa).unwrap());
        assert!(
            de.iter().all(|&p| p > 0.5) && da.iter().all(|&p| p < 0.5),
            "D(expert) {:?}",
            &de[..4]
        );
        let re = to_vec(&reward_from_logits(&fe, RewardForm::Minimax).unwrap());
        let ra = to_vec(&reward_from_logits(&fa, RewardForm::Minimax).unwrap());
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!(
            mean(&re) > mean(&ra) + 0.1,
            "reward expert {} agent {}",
            mean(&re),
            mean(&ra)
        );
    }

    #[test]
    fn learner_step_with_penalty_separates_expert_from_agent() {
        let mut r = rng(9);
        let d = Discriminator::new(
            DiscriminatorConfig::paper(4),
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let mut l =
            DiscriminatorLearner::new(d, 5e-3, Default::default(), Default::default(), 3).unwrap();
        let expert = (randn(&[64, 4], 0.3, &mut r) + 1.0).unwrap();
        let agent = (randn(&[64, 4], 0.3, &mut r) - 1.0).unwrap();
        let first = l.update(&expert, &agent, &mut r).unwrap();
        assert!(first.penalty > 0.0 && first.penalty_grad_norm > 0.0);
        for _ in 0..150 {
            l.update(&expert, &agent, &mut r).unwrap();
        }
        let last = l.update(&expert, &agent, &mut r).unwrap();
        assert!(last.loss.loss < first.loss.loss);
        assert!(
            last.loss.expert_accuracy > 0.95 && last.loss.agent_accuracy > 0.95,
            "{last:?}"
        );
        let re = to_vec(&l.reward(&expert, RewardForm::Minimax).unwrap());
        let ra = to_vec(&l.reward(&agent, RewardForm::Minimax).unwrap());
        assert!(re.iter().sum::<f64>() > ra.iter().sum::<f64>());
    }

    #[test]
    fn learner_without_penalty_and_with_pu_runs() {
        use crate::penalty::PenaltyKind;
        let mut r = rng(10);
        let d = Discriminator::new(
            DiscriminatorConfig::paper(4),
            DType::F32,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        let pen = PenaltyConfig {
            kind: PenaltyKind::NoGp,
            ..Default::default()
        };
        let loss = DiscriminatorLossConfig {
            positive_unlabeled: Some(0.25),
            ..Default::default()
        };
        let mut l = DiscriminatorLearner::new(d, 5e-4, loss, pen, 3).unwrap();
        let x = randn(&[8, 4], 1.0, &mut r).to_dtype(DType::F32).unwrap();
        let m = l.update(&x, &(&x + 1.0).unwrap(), &mut r).unwrap();
        assert_eq!((m.penalty, m.penalty_grad_norm), (0.0, 0.0));
        assert!(m.loss.loss.is_finite());
        for kind in [PenaltyKind::Dragan, PenaltyKind::Nagard] {
            l.penalty_cfg.kind = kind;
            assert!(l.update(&x, &(&x + 1.0).unwrap(), &mut r).unwrap().penalty > 0.0);
        }
    }

    fn f32_learner(seed: u64, scope: crate::nets::SpectralNormScope) -> DiscriminatorLearner {
        let cfg = DiscriminatorConfig {
            spectral_norm: scope,
            ..DiscriminatorConfig::paper(4)
        };
        let d = Discriminator::new(cfg, DType::F32, &Device::Cpu, &mut rng(seed)).unwrap();
        DiscriminatorLearner::new(d, 5e-3, Default::default(), Default::default(), 3).unwrap()
    }

    fn f32_randn(shape: &[usize], shift: f64, r: &mut rand_chacha::ChaCha8Rng) -> Tensor {
        (randn(shape, 1.0, r) + shift).unwrap().to_dtype(DType::F32).unwrap()
    }

    #[test]
    fn probe_agrees_with_the_logits_and_the_penalty_norm() {
        let mut l = f32_learner(11, crate::nets::SpectralNormScope::AllLayers);
        let mut r = rng(12);
        let x = f32_randn(&[7, 4], 0.0, &mut r);
        l.update(&(&x + 1.0).unwrap(), &x, &mut r).unwrap();
        let p = l.probe(&x).unwrap();
        let f = l.logits(&x).unwrap();
        assert_eq!(p.d, to_vec(&sigmoid(&f).unwrap().to_dtype(DType::F64).unwrap()));
        // grad D = D (1 - D) grad f < grad f, and on_logit makes them one.
        assert!(p.logit_grad_norm.iter().zip(&p.grad_norm).all(|(f, g)| f > g && *g > 0.0));
        l.penalty_cfg.on_logit = true;
        let q = l.probe(&x).unwrap();
        assert_eq!(q.grad_norm, q.logit_grad_norm);
        assert_eq!(q.logit_grad_norm, p.logit_grad_norm);
    }

    #[test]
    fn input_clip_clamps_what_d_sees_in_training_rewards_and_probes() {
        let mut r = rng(13);
        let x = f32_randn(&[6, 4], 0.0, &mut r);
        let far = (&x * 100.0).unwrap();
        let mut l = f32_learner(14, crate::nets::SpectralNormScope::AllLayers)
            .with_input_clip(0.5)
            .unwrap();
        let clamped = far.clamp(-0.5, 0.5).unwrap();
        let form = RewardForm::Minimax;
        assert_eq!(
            to_vec(&l.reward(&far, form).unwrap().to_dtype(DType::F64).unwrap()),
            to_vec(&l.reward(&clamped, form).unwrap().to_dtype(DType::F64).unwrap())
        );
        assert_eq!(l.probe(&far).unwrap(), l.probe(&clamped).unwrap());
        // A step on far inputs is the step on clamped ones.
        let mut twin = f32_learner(14, crate::nets::SpectralNormScope::AllLayers);
        let (mut r1, mut r2) = (rng(15), rng(15));
        let m1 = l.update(&(&far + 50.0).unwrap(), &far, &mut r1).unwrap();
        let m2 = twin
            .update(&(&far + 50.0).unwrap().clamp(-0.5, 0.5).unwrap(), &clamped, &mut r2)
            .unwrap();
        assert_eq!(m1, m2);
        assert_eq!(l.d.params().to_flat().unwrap(), twin.d.params().to_flat().unwrap());
        assert!(f32_learner(1, crate::nets::SpectralNormScope::Off).with_input_clip(-1.0).is_err());
    }

    #[test]
    fn dragan_and_nagard_points_are_clipped_into_the_box_d_is_used_in() {
        use crate::penalty::PenaltyKind;
        let mut r = rng(21);
        let x = f32_randn(&[64, 4], 0.0, &mut r);
        for kind in [PenaltyKind::Dragan, PenaltyKind::Nagard, PenaltyKind::WganGp] {
            let mut l = f32_learner(22, crate::nets::SpectralNormScope::AllLayers).with_input_clip(0.5).unwrap();
            l.penalty_cfg.kind = kind;
            let (e, a) = (l.clip_inputs(&(&x + 0.2).unwrap()).unwrap(), l.clip_inputs(&x).unwrap());
            let points = l.penalty_points(&a, &e, &mut r).unwrap().unwrap();
            let worst = points.abs().unwrap().max_all().unwrap().to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap();
            assert!(worst <= 0.5, "{kind:?}: a penalty point at {worst}");
        }
    }

    /// What a checkpoint does: D's weights, its power-iteration vectors and its Adam copied
    /// into a learner built from another seed, which then steps as the original, bit for bit.
    #[test]
    fn a_learner_restored_from_its_state_goes_on_bit_for_bit() {
        use crate::nets::SpectralNormScope;
        for scope in [SpectralNormScope::AllLayers, SpectralNormScope::HiddenOnly, SpectralNormScope::Off] {
            let mut a = f32_learner(16, scope);
            let mut r = rng(17);
            for _ in 0..3 {
                let x = f32_randn(&[16, 4], 0.0, &mut r);
                a.update(&(&x + 1.0).unwrap(), &x, &mut r).unwrap();
            }
            let mut b = f32_learner(18, scope);
            b.d.params().copy_from(a.d.params()).unwrap();
            let uv = a.d.sn_vectors().into_iter().map(|x| x.map(|(u, v)| (u.clone(), v.clone()))).collect();
            b.d.set_sn_vectors(uv).unwrap();
            b.opt_mut().set_state(a.opt().state().unwrap()).unwrap();
            let mut r2 = r.clone();
            for step in 0..3 {
                let x = f32_randn(&[16, 4], 0.0, &mut r);
                let _ = f32_randn(&[16, 4], 0.0, &mut r2);
                let e = (&x + 1.0).unwrap();
                assert_eq!(a.update(&e, &x, &mut r).unwrap(), b.update(&e, &x, &mut r2).unwrap(), "{scope:?} {step}");
                assert_eq!(a.d.params().to_flat().unwrap(), b.d.params().to_flat().unwrap());
            }
            assert_eq!(a.d.sigmas().unwrap(), b.d.sigmas().unwrap());
        }
    }
}
