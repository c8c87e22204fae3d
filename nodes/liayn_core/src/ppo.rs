//! PPO (Schulman et al. 2017, clipped surrogate objective, GAE), the policy optimiser of
//! on-policy GAIL: the baseline the paper's figure "resplotsgail" runs, with and without the
//! gradient penalty on D. The paper gives no PPO settings ("our own parallel PPO
//! implementation"); the defaults are Schulman et al.'s MuJoCo ones (rollouts of 2048 env
//! steps, 10 epochs of minibatches of 64, Adam 3e-4, gamma 0.99, lambda 0.95, clip 0.2).
//!
//! The policy is a diagonal Gaussian whose mean is an [`Actor`] (tanh into the action
//! bounds, so that the clean policy is the deterministic actor every other part of liayn
//! deploys and evaluates) and whose log standard deviation is one learnt parameter per
//! action entry, independent of the state. Samples are not squashed: the env gets them
//! clipped to the bounds, and the log-likelihood is of the sample itself. The value function
//! is a separate network with its own Adam.

use candle_core::{DType, Device, Tensor, Var};
use rand::seq::SliceRandom;
use rand::Rng;

use crate::nets::{ActionBounds, Actor, Mlp, MlpConfig, ParamSet};
use crate::ops::Activation;
use crate::optim::{Adam, AdamConfig};
use crate::Result;

/// `0.5 ln(2 pi)`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// PPO's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct PpoConfig {
    pub gamma: f64,
    pub gae_lambda: f64,
    /// The clip range epsilon of the probability ratio.
    pub clip: f64,
    pub epochs: usize,
    pub minibatch: usize,
    pub lr: f64,
    /// Global gradient-norm clip of each network's step (0: none).
    pub max_grad_norm: f64,
    /// Weight of the policy's entropy in its loss.
    pub entropy_coef: f64,
    /// Initial log standard deviation of every action entry.
    pub log_std_init: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            epochs: 10,
            minibatch: 64,
            lr: 3e-4,
            max_grad_norm: 0.5,
            entropy_coef: 0.0,
            log_std_init: -0.5,
        }
    }
}

/// Generalised advantage estimates and the value targets (`advantage + value`) of one
/// rollout, in time order. `next_values[t]` is `V(s_{t+1})`; a `terminal` step does not
/// bootstrap from it, and an `episode_end` (terminal or truncated) stops the estimate from
/// running into the next episode. A truncated step (a time limit, or the rollout's end)
/// bootstraps from `V(s_{t+1})`.
pub fn gae(
    rewards: &[f64],
    values: &[f64],
    next_values: &[f64],
    terminal: &[bool],
    episode_end: &[bool],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len();
    let mut advantages = vec![0.0; n];
    let mut running = 0.0;
    for t in (0..n).rev() {
        let bootstrap = if terminal[t] { 0.0 } else { gamma * next_values[t] };
        let delta = rewards[t] + bootstrap - values[t];
        let carry = if episode_end[t] { 0.0 } else { gamma * lambda * running };
        running = delta + carry;
        advantages[t] = running;
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

/// The clipped surrogate objective's loss, `-mean(min(r A, clip(r, 1-eps, 1+eps) A))` with
/// `r = exp(logp - old_logp)`, and the share of rows whose ratio was clipped.
pub fn clipped_surrogate_loss(logp: &Tensor, old_logp: &Tensor, advantages: &Tensor, clip: f64) -> Result<(Tensor, f64)> {
    let ratio = (logp - old_logp)?.exp()?;
    let unclipped = (&ratio * advantages)?;
    let clipped = (ratio.clamp(1.0 - clip, 1.0 + clip)? * advantages)?;
    let surrogate = unclipped.minimum(&clipped)?;
    let outside = ((&ratio - 1.0)?.abs()?.gt(clip)?.to_dtype(DType::F64)?.mean_all()?).to_scalar::<f64>()?;
    Ok((surrogate.mean_all()?.neg()?, outside))
}

/// The diagonal Gaussian policy: the actor's mean and a learnt log standard deviation.
pub struct GaussianPolicy {
    pub mean: Actor,
    pub log_std: Var,
}

impl GaussianPolicy {
    pub fn new<R: Rng + ?Sized>(state_dim: usize, bounds: ActionBounds, hidden: Vec<usize>, log_std_init: f64, rng: &mut R) -> Result<Self> {
        let m = bounds.dim();
        let mean = Actor::new(state_dim, bounds, hidden, DType::F32, &Device::Cpu, rng)?;
        let log_std = Var::from_tensor(&Tensor::full(log_std_init as f32, (1, m), &Device::Cpu)?)?;
        Ok(GaussianPolicy { mean, log_std })
    }

    /// `log pi(a | s)` of each row, `[B]`, with the graph to the mean's parameters and the
    /// log standard deviation.
    pub fn log_prob(&self, s: &Tensor, a: &Tensor) -> Result<Tensor> {
        let mean = self.mean.forward(s)?;
        let log_std = self.log_std.as_tensor();
        let z = (a - &mean)?.broadcast_div(&log_std.exp()?)?;
        let m = a.dim(1)? as f64;
        let per_row = ((z.sqr()? * -0.5)?.sum(1)? - log_std.sum_all()?.broadcast_as(a.dim(0)?)?)?;
        Ok((per_row - m * HALF_LN_2PI)?)
    }

    /// The policy's entropy (state-independent): `sum(log_std) + m (0.5 + 0.5 ln 2 pi)`.
    pub fn entropy(&self) -> Result<Tensor> {
        let m = self.log_std.dim(1)? as f64;
        Ok((self.log_std.as_tensor().sum_all()? + m * (0.5 + HALF_LN_2PI))?)
    }

    /// The standard deviations, per action entry.
    pub fn std(&self) -> Result<Vec<f64>> {
        Ok(self.log_std.as_tensor().exp()?.flatten_all()?.to_dtype(DType::F64)?.to_vec1()?)
    }

    /// The mean's parameters and the log standard deviation, as one set for one optimiser.
    pub fn params(&self) -> ParamSet {
        let mut own = ParamSet::new();
        own.push_var("log_std".into(), self.log_std.clone());
        self.mean.params().joined(&own)
    }
}

/// `V(s)`: an MLP of the normalised state.
pub struct ValueFunction {
    pub mlp: Mlp,
}

impl ValueFunction {
    pub fn new<R: Rng + ?Sized>(state_dim: usize, hidden: Vec<usize>, rng: &mut R) -> Result<Self> {
        let cfg = MlpConfig {
            input: state_dim,
            hidden,
            output: 1,
            members: 1,
            activation: Activation::Relu,
            layer_norm: false,
            hidden_gain: 2f64.sqrt(),
            output_gain: 1.0,
        };
        Ok(ValueFunction { mlp: Mlp::new(cfg, DType::F32, &Device::Cpu, rng)? })
    }

    /// `[B, n]` -> `[B]`.
    pub fn forward(&self, s: &Tensor) -> Result<Tensor> {
        Ok(self.mlp.forward(s)?.squeeze(0)?.squeeze(1)?)
    }
}

/// One rollout, ready for PPO's epochs: normalised states, the sampled actions, their
/// log-likelihoods when sampled, the advantages and the value targets.
pub struct PpoBatch {
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub old_logp: Vec<f32>,
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
    pub state_dim: usize,
    pub action_dim: usize,
}

impl PpoBatch {
    pub fn rows(&self) -> usize {
        self.old_logp.len()
    }
}

/// What an update did, averaged over its minibatches.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PpoMetrics {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    /// Share of rows whose probability ratio was outside the clip range.
    pub clip_fraction: f64,
    /// `mean(old_logp - logp)` after the update: how far the policy moved.
    pub approx_kl: f64,
}

/// The policy, the value function and their optimisers.
pub struct PpoLearner {
    pub policy: GaussianPolicy,
    pub value: ValueFunction,
    pub cfg: PpoConfig,
    policy_opt: Adam,
    value_opt: Adam,
}

impl PpoLearner {
    pub fn new(policy: GaussianPolicy, value: ValueFunction, cfg: PpoConfig) -> Result<Self> {
        let policy_opt = Adam::new(&policy.params(), AdamConfig::with_lr(cfg.lr))?;
        let value_opt = Adam::new(value.mlp.params(), AdamConfig::with_lr(cfg.lr))?;
        Ok(PpoLearner { policy, value, cfg, policy_opt, value_opt })
    }

    /// `epochs` passes over `batch` in shuffled minibatches: a clipped-surrogate step of the
    /// policy (advantages standardised per minibatch) and a squared-error step of the value
    /// function on each.
    pub fn update<R: Rng + ?Sized>(&mut self, batch: &PpoBatch, rng: &mut R) -> Result<PpoMetrics> {
        let (n, w, m) = (batch.rows(), batch.state_dim, batch.action_dim);
        let mut order: Vec<usize> = (0..n).collect();
        let mut sums = PpoMetrics::default();
        let mut count = 0.0;
        let dev = Device::Cpu;
        for _ in 0..self.cfg.epochs {
            order.shuffle(rng);
            for rows in order.chunks(self.cfg.minibatch.max(1)) {
                let b = rows.len();
                let pick = |v: &[f32], width: usize| -> Vec<f32> {
                    rows.iter().flat_map(|&i| v[i * width..(i + 1) * width].iter().copied()).collect()
                };
                let s = Tensor::from_vec(pick(&batch.states, w), (b, w), &dev)?;
                let a = Tensor::from_vec(pick(&batch.actions, m), (b, m), &dev)?;
                let old = Tensor::from_vec(pick(&batch.old_logp, 1), b, &dev)?;
                let mut adv = pick(&batch.advantages, 1);
                standardise(&mut adv);
                let adv = Tensor::from_vec(adv, b, &dev)?;
                let ret = Tensor::from_vec(pick(&batch.returns, 1), b, &dev)?;

                let logp = self.policy.log_prob(&s, &a)?;
                let (surrogate, clipped) = clipped_surrogate_loss(&logp, &old, &adv, self.cfg.clip)?;
                let entropy = self.policy.entropy()?;
                let loss = (&surrogate - (&entropy * self.cfg.entropy_coef)?)?;
                let grads = loss.backward()?;
                self.step(true, &grads)?;
                let value_loss = (self.value.forward(&s)? - &ret)?.sqr()?.mean_all()?;
                let grads = value_loss.backward()?;
                self.step(false, &grads)?;

                let kl = (&old - &logp.detach())?.mean_all()?.to_scalar::<f32>()? as f64;
                sums.policy_loss += surrogate.to_scalar::<f32>()? as f64;
                sums.value_loss += value_loss.to_scalar::<f32>()? as f64;
                sums.entropy += entropy.to_scalar::<f32>()? as f64;
                sums.clip_fraction += clipped;
                sums.approx_kl += kl;
                count += 1.0;
            }
        }
        let c = f64::max(count, 1.0);
        Ok(PpoMetrics {
            policy_loss: sums.policy_loss / c,
            value_loss: sums.value_loss / c,
            entropy: sums.entropy / c,
            clip_fraction: sums.clip_fraction / c,
            approx_kl: sums.approx_kl / c,
        })
    }

    fn step(&mut self, policy: bool, grads: &candle_core::backprop::GradStore) -> Result<()> {
        let opt = if policy { &mut self.policy_opt } else { &mut self.value_opt };
        if self.cfg.max_grad_norm > 0.0 {
            opt.step_clipped(grads, self.cfg.max_grad_norm)?;
        } else {
            opt.step(grads)?;
        }
        Ok(())
    }
}

/// Zero mean and unit standard deviation (a single row, or rows all equal: centred only).
fn standardise(x: &mut [f32]) {
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
    let scale = if var > 1e-12 { 1.0 / (var.sqrt() + 1e-8) } else { 1.0 };
    for v in x.iter_mut() {
        *v = ((f64::from(*v) - mean) * scale) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gae_bootstraps_truncations_and_not_terminations() {
        // One step each: r + gamma V(s') - V(s) unless terminal.
        let (adv, ret) = gae(&[1.0, 1.0], &[0.5, 0.5], &[2.0, 2.0], &[true, false], &[true, true], 0.9, 0.95);
        assert!((adv[0] - 0.5).abs() < 1e-12 && (adv[1] - (1.0 + 1.8 - 0.5)).abs() < 1e-12, "{adv:?}");
        assert!((ret[0] - 1.0).abs() < 1e-12);
        // Within an episode the deltas add up with gamma lambda; lambda 1 gives the
        // discounted return minus V.
        let r = [1.0, 2.0, 3.0];
        let (adv, ret) = gae(&r, &[0.0; 3], &[0.0; 3], &[false, false, true], &[false, false, true], 0.5, 1.0);
        assert!((adv[0] - (1.0 + 0.5 * 2.0 + 0.25 * 3.0)).abs() < 1e-12, "{adv:?}");
        assert_eq!(adv, ret);
        // An episode's end stops the estimate: the next episode's rewards do not leak back.
        let (adv, _) = gae(&[1.0, 100.0], &[0.0; 2], &[0.0; 2], &[false, false], &[true, false], 0.9, 0.95);
        assert_eq!(adv[0], 1.0);
    }

    #[test]
    fn the_clipped_objective_stops_pushing_past_the_clip_range() {
        let dev = Device::Cpu;
        let old = Tensor::new(&[0.0f32, 0.0, 0.0], &dev).unwrap();
        let adv = Tensor::new(&[1.0f32, 1.0, -1.0], &dev).unwrap();
        // Ratios 1.1 (inside), 1.5 (above, positive advantage: clipped, no gradient) and 1.5
        // with a negative advantage (the unclipped term is the minimum: gradient kept).
        let logp = Var::new(&[1.1f32.ln(), 1.5f32.ln(), 1.5f32.ln()], &dev).unwrap();
        let (loss, outside) = clipped_surrogate_loss(logp.as_tensor(), &old, &adv, 0.2).unwrap();
        assert!((outside - 2.0 / 3.0).abs() < 1e-6);
        let expected = -(1.1 + 1.2 - 1.5) / 3.0;
        assert!((loss.to_scalar::<f32>().unwrap() as f64 - expected).abs() < 1e-5);
        let g = loss.backward().unwrap();
        let g: Vec<f32> = g.get(logp.as_tensor()).unwrap().to_vec1().unwrap();
        // d/dlogp of -r A / 3 = -r A / 3.
        assert!((g[0] + 1.1 / 3.0).abs() < 1e-5 && g[1] == 0.0 && (g[2] - 1.5 / 3.0).abs() < 1e-5, "{g:?}");
    }

    #[test]
    fn the_log_likelihoods_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let bounds = ActionBounds { low: vec![-1.0, -2.0], high: vec![1.0, 2.0] };
        let policy = GaussianPolicy::new(3, bounds, vec![8], -0.3, &mut rng).unwrap();
        let dev = Device::Cpu;
        let s = Tensor::new(&[[0.3f32, -0.2, 0.5], [1.0, 0.1, -0.7]], &dev).unwrap();
        let a = Tensor::new(&[[0.2f32, -1.0], [-0.5, 0.4]], &dev).unwrap();
        let total = |p: &GaussianPolicy| p.log_prob(&s, &a).unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() as f64;
        // Against the closed form at one row.
        let mean: Vec<Vec<f32>> = policy.mean.forward(&s).unwrap().to_vec2().unwrap();
        let lp: Vec<f32> = policy.log_prob(&s, &a).unwrap().to_vec1().unwrap();
        let sd = (-0.3f64).exp();
        let by_hand: f64 = [0.2, -1.0]
            .iter()
            .zip(&mean[0])
            .map(|(x, &mu)| -0.5 * ((x - mu as f64) / sd).powi(2) - sd.ln() - HALF_LN_2PI)
            .sum();
        assert!((lp[0] as f64 - by_hand).abs() < 1e-5, "{} vs {by_hand}", lp[0]);
        let grads = policy.log_prob(&s, &a).unwrap().sum_all().unwrap().backward().unwrap();
        let params = policy.params();
        for (v, name) in params.vars().iter().zip(params.names()) {
            let g: Vec<f32> = grads.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let flat: Vec<f32> = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            // A few entries of each parameter, by central differences.
            for k in [0, flat.len() / 2, flat.len() - 1] {
                let h = 1e-2f32;
                let at = |x: f32| {
                    let mut f = flat.clone();
                    f[k] = x;
                    v.set(&Tensor::from_vec(f, v.shape(), &dev).unwrap()).unwrap();
                    total(&policy)
                };
                let fd = (at(flat[k] + h) - at(flat[k] - h)) / (2.0 * h as f64);
                at(flat[k]);
                assert!((fd - g[k] as f64).abs() < 2e-2 * (1.0 + fd.abs()), "{name}[{k}]: {fd} vs {}", g[k]);
            }
        }
    }

    #[test]
    fn ppo_moves_the_mean_toward_actions_with_positive_advantage() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let bounds = ActionBounds { low: vec![-1.0], high: vec![1.0] };
        let policy = GaussianPolicy::new(1, bounds, vec![16], -0.5, &mut rng).unwrap();
        let value = ValueFunction::new(1, vec![16], &mut rng).unwrap();
        let cfg = PpoConfig { epochs: 20, minibatch: 32, lr: 1e-3, ..PpoConfig::default() };
        let mut learner = PpoLearner::new(policy, value, cfg).unwrap();
        // One state; actions above 0.5 were good, below bad.
        let n = 256;
        let actions: Vec<f32> = (0..n).map(|i| -1.0 + 2.0 * i as f32 / n as f32).collect();
        let s = Tensor::zeros((n, 1), DType::F32, &Device::Cpu).unwrap();
        let a = Tensor::from_vec(actions.clone(), (n, 1), &Device::Cpu).unwrap();
        let old: Vec<f32> = learner.policy.log_prob(&s, &a).unwrap().to_vec1().unwrap();
        let batch = PpoBatch {
            states: vec![0.0; n],
            actions: actions.clone(),
            old_logp: old,
            advantages: actions.iter().map(|&x| if x > 0.5 { 1.0 } else { -1.0 }).collect(),
            returns: vec![3.0; n],
            state_dim: 1,
            action_dim: 1,
        };
        let v_before: f32 = learner.value.forward(&s.narrow(0, 0, 1).unwrap()).unwrap().to_vec1::<f32>().unwrap()[0];
        let before: f32 = learner.policy.mean.forward(&s.narrow(0, 0, 1).unwrap()).unwrap().to_vec2::<f32>().unwrap()[0][0];
        let metrics = learner.update(&batch, &mut rng).unwrap();
        let after: f32 = learner.policy.mean.forward(&s.narrow(0, 0, 1).unwrap()).unwrap().to_vec2::<f32>().unwrap()[0][0];
        assert!(after > before + 0.05, "{before} -> {after}");
        assert!(metrics.clip_fraction > 0.0, "{metrics:?}");
        let v: Vec<f32> = learner.value.forward(&s.narrow(0, 0, 1).unwrap()).unwrap().to_vec1().unwrap();
        assert!(v[0] > v_before + 0.1, "the value function moves toward its target 3: {v_before} -> {v:?}");
    }
}
