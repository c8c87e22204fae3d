//! The two learners of Algorithm 1, composed from liayn_core's losses, with every piece of
//! their state readable and writable, so that a checkpoint resumes bit for bit:
//!
//! - [`Adam`]: liayn_core's own (`optim.rs`), whose moments and step count a checkpoint
//!   reads and restores ([`AdamState`]);
//! - [`Td3Learner`]: the TD3 agent step of `liayn_core::agent::Td3Agent::update` (critic
//!   step, actor every `update_delay`-th, Polyak targets), on core's `td_target`,
//!   `critic_loss` and `actor_gradients`;
//! - [`DiscriminatorLearner`]: the D step of `liayn_core::discriminator::DiscriminatorLearner`
//!   on core's `penalty_points`, `discriminator_loss` and `penalty_from_gradient`, with the
//!   spectral-norm power-iteration vectors `u, v` held here ([`SnState`]);
//! - [`ForwardModelLearner`]: the regression step of `liayn_core::forward_model::
//!   ForwardModelLearner` (core's `ForwardModel::loss`, one Adam step).
//!
//! Why not core's `Td3Agent` and `DiscriminatorLearner` themselves: their optimisers, step
//! counters and SN vectors are private, so a checkpoint could not restore them. This module
//! is the stop-gap until liayn_core exposes that state too (its Adam does now; see
//! docs/decisions/0002-trainer.md); the tests below pin it to core's own learners bit for
//! bit, so the two cannot drift apart silently.

use candle_core::{DType, Tensor};
use liayn_core::actor::{actor_gradients, ActorMetrics, RewardOfActions};
use liayn_core::agent::{AgentConfig, AgentMetrics};
use liayn_core::critic::{critic_loss, td_target, CriticMetrics, NStepBatch};
use liayn_core::discriminator::{
    discriminator_loss, DiscriminatorLossConfig, DiscriminatorMetrics,
};
use liayn_core::forward_model::{batch_tensors, ForwardModel, ForwardModelMetrics};
use liayn_core::nets::{
    orthogonal, Actor, Discriminator, DiscriminatorConfig, SpectralNormScope, TwinCritic,
};
use liayn_core::normalizer::RunningMeanStd;
use liayn_core::ops::{activation_mask, dense, Activation};
use liayn_core::optim::{clip_scale, global_norm, polyak_update, AdamConfig};
pub use liayn_core::optim::{Adam, AdamState};
use liayn_core::penalty::{penalty_from_gradient, penalty_points, row_norms, PenaltyConfig};
use liayn_core::replay::TransitionBatch;
use liayn_core::reward::{reward_from_logits, RewardForm};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::error::Result;

/// Actor, twin critics, their targets and optimisers: the TD3 learner.
pub struct Td3Learner {
    pub cfg: AgentConfig,
    pub actor: Actor,
    pub actor_target: Actor,
    pub critic: TwinCritic,
    pub critic_target: TwinCritic,
    pub actor_opt: Adam,
    pub critic_opt: Adam,
    /// Critic steps taken so far (the actor steps on every `update_delay`-th).
    pub critic_steps: u64,
}

impl Td3Learner {
    /// Targets start as copies of the online networks.
    pub fn new(
        actor: Actor,
        critic: TwinCritic,
        cfg: AgentConfig,
        critic_weight_decay: f64,
    ) -> Result<Self> {
        cfg.validate()?;
        Ok(Td3Learner {
            actor_target: actor.deep_copy()?,
            critic_target: critic.deep_copy()?,
            actor_opt: Adam::new(actor.params(), AdamConfig::with_lr(cfg.actor.lr))?,
            critic_opt: Adam::new(
                critic.params(),
                AdamConfig {
                    weight_decay: critic_weight_decay,
                    ..AdamConfig::with_lr(cfg.critic.lr)
                },
            )?,
            actor,
            critic,
            cfg,
            critic_steps: 0,
        })
    }

    /// One agent step on `batch` (as `liayn_core::agent::Td3Agent::update`): the critic
    /// step, then on every `update_delay`-th the actor step and both Polyak updates. `reward`
    /// is used by the composite actor gradient only.
    pub fn update<R: Rng + ?Sized>(
        &mut self,
        batch: &NStepBatch,
        reward: Option<RewardOfActions<'_>>,
        rng: &mut R,
    ) -> Result<AgentMetrics> {
        let critic = self.critic_update(batch, rng)?;
        let actor = if self.actor_due() {
            let m = self.actor_update(&batch.obs, reward)?;
            self.polyak_targets()?;
            Some(m)
        } else {
            None
        };
        Ok(AgentMetrics { critic, actor })
    }

    /// The critic's half of an agent step: the TD3 target from the target networks, one
    /// Adam step on the twin critics.
    pub fn critic_update<R: Rng + ?Sized>(&mut self, batch: &NStepBatch, rng: &mut R) -> Result<CriticMetrics> {
        let y = td_target(
            batch,
            &self.actor_target,
            &self.critic_target,
            &self.cfg.critic,
            rng,
        )?;
        let (loss, mut critic) = critic_loss(&self.critic, batch, &y, &self.cfg.critic)?;
        let grads = loss.backward()?;
        let g = self.critic_opt.gradients(&grads);
        critic.grad_norm = global_norm(&g)?;
        let scale = self
            .cfg
            .critic
            .clip_norm
            .map_or(1.0, |c| clip_scale(critic.grad_norm, c));
        self.critic_opt.step_with(&g, scale)?;
        drop((grads, g, loss));
        self.critic_steps += 1;
        Ok(critic)
    }

    /// Whether the critic step just taken is one the actor follows (every `update_delay`-th).
    pub fn actor_due(&self) -> bool {
        self.critic_steps.is_multiple_of(self.cfg.actor.update_delay)
    }

    /// The actor's half: one Adam step on `-Q_1(s, mu(s))` over the normalised states `obs`.
    pub fn actor_update(&mut self, obs: &Tensor, reward: Option<RewardOfActions<'_>>) -> Result<ActorMetrics> {
        let (g, loss, composite_cos) = actor_gradients(&self.actor, &self.critic, obs, reward, &self.cfg.actor)?;
        let grad_norm = global_norm(&g)?;
        self.actor_opt
            .step_with(&g, clip_scale(grad_norm, self.cfg.actor.clip_norm))?;
        Ok(ActorMetrics {
            loss,
            grad_norm,
            composite_cos,
        })
    }

    /// The actor target towards the actor (after an actor step).
    pub fn polyak_actor_target(&mut self) -> Result<()> {
        Ok(polyak_update(self.actor_target.params(), self.actor.params(), self.cfg.tau)?)
    }

    /// The critic target towards the critic (after an actor step).
    pub fn polyak_critic_target(&mut self) -> Result<()> {
        Ok(polyak_update(self.critic_target.params(), self.critic.params(), self.cfg.tau)?)
    }

    fn polyak_targets(&mut self) -> Result<()> {
        self.polyak_actor_target()?;
        self.polyak_critic_target()
    }
}

/// The spectral-norm power-iteration vectors `(u [out], v [in])` of each layer of a
/// [`Discriminator`] (`None`: a layer without spectral norm), f32, no graph.
#[derive(Clone, Debug)]
pub struct SnState {
    pub uv: Vec<Option<(Tensor, Tensor)>>,
}

/// Power-iteration steps at construction (liayn_core's `SN_INIT_ITERATIONS`).
const SN_INIT_ITERATIONS: usize = 15;
const SN_EPS: f64 = 1e-12;

fn normalize_vec(v: &Tensor) -> Result<Tensor> {
    let n = v.sqr()?.sum_all()?.sqrt()?;
    Ok(v.broadcast_div(&(n + SN_EPS)?)?)
}

/// One power iteration on `w` (`[out, in]`) from `u`, both results detached.
fn power_iteration(w: &Tensor, u: &Tensor) -> Result<(Tensor, Tensor)> {
    let (w, u) = (w.detach(), u.detach());
    let v = normalize_vec(&w.t()?.matmul(&u.unsqueeze(1)?)?.squeeze(1)?)?;
    let u = normalize_vec(&w.matmul(&v.unsqueeze(1)?)?.squeeze(1)?)?;
    Ok((u.detach(), v.detach()))
}

/// Builds a discriminator with `rng` and the `u, v` liayn_core's constructor computed
/// inside it: `rng` is replayed from a copy, draw for draw, in `Discriminator::new`'s order
/// (per layer: the orthogonal weight, then `u0 ~ N(0, I)`, then 15 power iterations).
pub fn new_discriminator<R: Rng + Clone>(
    cfg: DiscriminatorConfig,
    rng: &mut R,
) -> Result<(Discriminator, SnState)> {
    let mut replay = rng.clone();
    let d = Discriminator::new(cfg.clone(), DType::F32, &candle_core::Device::Cpu, rng)?;
    let mut sizes = vec![cfg.input];
    sizes.extend(&cfg.hidden);
    sizes.push(1);
    let n = sizes.len() - 1;
    let gain = (2.0 / (1.0 + cfg.slope * cfg.slope)).sqrt();
    let vars = d.params().vars();
    let mut uv = Vec::with_capacity(n);
    for l in 0..n {
        let (inp, out) = (sizes[l], sizes[l + 1]);
        let hidden = l + 1 < n;
        let _w = orthogonal(out, inp, if hidden { gain } else { 1.0 }, &mut replay);
        let with_sn = match cfg.spectral_norm {
            SpectralNormScope::Off => false,
            SpectralNormScope::AllLayers => true,
            SpectralNormScope::HiddenOnly => hidden,
        };
        if !with_sn {
            uv.push(None);
            continue;
        }
        let u0: Vec<f64> = (0..out).map(|_| replay.sample(StandardNormal)).collect();
        let w = vars[2 * l].as_tensor();
        let mut u =
            normalize_vec(&Tensor::from_slice(&u0, out, w.device())?.to_dtype(DType::F32)?)?;
        let mut v = Tensor::zeros(inp, DType::F32, w.device())?;
        for _ in 0..SN_INIT_ITERATIONS {
            (u, v) = power_iteration(w, &u)?;
        }
        uv.push(Some((u, v)));
    }
    Ok((d, SnState { uv }))
}

/// The discriminator's effective weights for one step, `(W_eff [out, in], b [out])` per
/// layer, each keeping its graph to `phi` (as liayn_core's `DiscriminatorWeights`).
pub struct DWeights {
    layers: Vec<(Tensor, Tensor)>,
    slope: f64,
}

impl DWeights {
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

    /// The logits `f(x)`, `[B]`.
    pub fn logits(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_layers(x)?.1)
    }

    /// The logits of all rows and `grad_x f` of the rows `grad_from..`, as explicit
    /// differentiable ops (docs/decisions/0001).
    pub fn evaluate(&self, x: &Tensor, grad_from: usize) -> Result<(Tensor, Tensor)> {
        let (hidden, logits) = self.forward_layers(x)?;
        let rows = x.dim(0)? - grad_from.min(x.dim(0)?);
        let n = self.layers.len();
        let mut g = self.layers[n - 1].0.clone();
        for l in (0..n - 1).rev() {
            let mask = activation_mask(
                &hidden[l].narrow(0, grad_from, rows)?,
                Activation::LeakyRelu(self.slope),
            )?;
            g = mask.broadcast_mul(&g)?.matmul(&self.layers[l].0)?;
        }
        let g = if n == 1 {
            g.broadcast_as((rows, x.dim(1)?))?.contiguous()?
        } else {
            g
        };
        Ok((logits, g))
    }
}

/// What one discriminator step reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DStepMetrics {
    pub loss: DiscriminatorMetrics,
    /// `R(k)` (0 with NoGP).
    pub penalty: f64,
    /// Mean `||grad_x D||` at the penalty points.
    pub penalty_grad_norm: f64,
    /// Mean `D` on the expert and on the agent pairs.
    pub d_expert: f64,
    pub d_agent: f64,
}

/// The discriminator, its `u, v`, its Adam and its loss options: the reward learner.
pub struct DiscriminatorLearner {
    pub d: Discriminator,
    pub sn: SnState,
    pub opt: Adam,
    pub loss_cfg: DiscriminatorLossConfig,
    pub penalty_cfg: PenaltyConfig,
    /// Columns of D's input that are the state.
    pub state_dim: usize,
    /// Clamp of the raw inputs (0: none).
    pub input_clip: f64,
}

impl DiscriminatorLearner {
    pub fn new(
        (d, sn): (Discriminator, SnState),
        lr: f64,
        loss_cfg: DiscriminatorLossConfig,
        penalty_cfg: PenaltyConfig,
        state_dim: usize,
        input_clip: f64,
    ) -> Result<Self> {
        loss_cfg.validate()?;
        penalty_cfg.validate()?;
        Ok(DiscriminatorLearner {
            opt: Adam::new(d.params(), AdamConfig::with_lr(lr))?,
            d,
            sn,
            loss_cfg,
            penalty_cfg,
            state_dim,
            input_clip,
        })
    }

    /// The effective weights; with `train`, one power iteration first updates `u, v`.
    pub fn weights(&mut self, train: bool) -> Result<DWeights> {
        let vars = self.d.params().vars();
        let mut layers = Vec::with_capacity(self.sn.uv.len());
        for (l, uv) in self.sn.uv.iter_mut().enumerate() {
            let (w, b) = (vars[2 * l].as_tensor(), vars[2 * l + 1].as_tensor());
            let w_eff = match uv.as_mut() {
                Some((u, v)) => {
                    if train {
                        (*u, *v) = power_iteration(w, u)?;
                    }
                    let sigma = u.unsqueeze(0)?.matmul(w)?.matmul(&v.unsqueeze(1)?)?;
                    w.broadcast_div(&sigma)?
                }
                None => w.clone(),
            };
            layers.push((w_eff, b.clone()));
        }
        Ok(DWeights {
            layers,
            slope: self.d.config().slope,
        })
    }

    fn clip(&self, x: &Tensor) -> Result<Tensor> {
        Ok(if self.input_clip > 0.0 {
            x.clamp(-self.input_clip, self.input_clip)?
        } else {
            x.clone()
        })
    }

    /// One step on an expert batch and an agent batch, both `[B, d]` raw `(s, a)` (as
    /// `liayn_core::discriminator::DiscriminatorLearner::update`).
    pub fn update<R: Rng + ?Sized>(
        &mut self,
        expert: &Tensor,
        agent: &Tensor,
        rng: &mut R,
    ) -> Result<DStepMetrics> {
        let (expert, agent) = (self.clip(expert)?, self.clip(agent)?);
        let w = self.weights(true)?;
        let (be, ba) = (expert.dim(0)?, agent.dim(0)?);
        let points = penalty_points(&self.penalty_cfg, &agent, &expert, self.state_dim, rng)?;
        let x = match &points {
            Some(p) => Tensor::cat(&[&expert, &agent, p], 0)?,
            None => Tensor::cat(&[&expert, &agent], 0)?,
        };
        let (logits, grad_f) = w.evaluate(&x, be + ba)?;
        let (fe, fa) = (logits.narrow(0, 0, be)?, logits.narrow(0, be, ba)?);
        let (mut loss, metrics) = discriminator_loss(&fe, &fa, &self.loss_cfg, rng)?;
        let mean_d = |f: &Tensor| -> Result<f64> {
            Ok(candle_core::Tensor::to_scalar::<f64>(
                &candle_nn_sigmoid(&f.detach())?
                    .mean_all()?
                    .to_dtype(DType::F64)?,
            )?)
        };
        let mut out = DStepMetrics {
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
    /// graph to the inputs (the composite gradient differentiates through them).
    pub fn logits(&mut self, x: &Tensor) -> Result<Tensor> {
        let x = self.clip(x)?;
        self.weights(false)?.logits(&x)
    }

    /// Rewards of raw `(s, a)` rows, `[B]`, without a graph.
    pub fn reward(&mut self, x: &Tensor, form: RewardForm) -> Result<Tensor> {
        let f = self.logits(&x.detach())?;
        Ok(reward_from_logits(&f, form)?.detach())
    }

    /// `||grad_{s,a} D(x)||` of each row (the penalty's norm, with its `on_logit` choice).
    pub fn input_grad_norms(&mut self, x: &Tensor) -> Result<Vec<f64>> {
        let x = self.clip(&x.detach())?;
        let (logits, g) = self.weights(false)?.evaluate(&x, 0)?;
        let g = if self.penalty_cfg.on_logit {
            g
        } else {
            let p = candle_nn_sigmoid(&logits)?;
            g.broadcast_mul(&(&p * (1.0 - &p)?)?.unsqueeze(1)?)?
        };
        Ok(row_norms(&g)?.to_dtype(DType::F64)?.to_vec1::<f64>()?)
    }
}

/// What the diagnostics read of D at a batch of raw `(s, a)` rows (see
/// [`DiscriminatorLearner::probe`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DProbe {
    /// `D(x)` per row.
    pub d: Vec<f64>,
    /// `||grad_x D||` per row (of the logit with `penalty.on_logit`: the penalty's norm).
    pub grad_norm: Vec<f64>,
    /// `||grad_x f||` per row, `f` the logit (`grad D = D (1 - D) grad f`).
    pub logit_grad_norm: Vec<f64>,
}

impl DiscriminatorLearner {
    /// `D`, `||grad D||` and `||grad f||` at raw `(s, a)` rows with the current D (stored
    /// `u`, no iteration, inputs clipped as in training), no graph.
    pub fn probe(&mut self, x: &Tensor) -> Result<DProbe> {
        let x = self.clip(&x.detach())?;
        let (logits, g) = self.weights(false)?.evaluate(&x, 0)?;
        let (logits, g) = (logits.detach(), g.detach());
        let p = candle_nn_sigmoid(&logits)?;
        let to_vec =
            |t: &Tensor| -> Result<Vec<f64>> { Ok(t.to_dtype(DType::F64)?.to_vec1::<f64>()?) };
        let logit_grad_norm = to_vec(&row_norms(&g)?)?;
        // As `input_grad_norms`, in the same f32 ops (the C-validity column is unchanged).
        let grad_norm = if self.penalty_cfg.on_logit {
            logit_grad_norm.clone()
        } else {
            to_vec(&row_norms(
                &g.broadcast_mul(&(&p * (1.0 - &p)?)?.unsqueeze(1)?)?,
            )?)?
        };
        let d = to_vec(&p)?;
        Ok(DProbe {
            d,
            grad_norm,
            logit_grad_norm,
        })
    }
}

/// The forward model `f_psi` and its Adam: one regression step per agent step (as
/// `liayn_core::forward_model::ForwardModelLearner`, whose Adam moments are private; pinned to
/// it bit for bit in the tests).
pub struct ForwardModelLearner {
    pub model: ForwardModel,
    pub opt: Adam,
}

impl ForwardModelLearner {
    pub fn new(model: ForwardModel) -> Result<Self> {
        let opt = Adam::new(model.params(), AdamConfig::with_lr(model.config().lr))?;
        Ok(ForwardModelLearner { model, opt })
    }

    /// One Adam step on the MSE of `(s, a, s')` (raw stored states; `obs_norm` standardises
    /// the state input inside `f`).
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

    /// [`ForwardModelLearner::update`] on the one-step transitions of a replay batch.
    pub fn update_on_batch(
        &mut self,
        batch: &TransitionBatch,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<ForwardModelMetrics> {
        let (s, a, s_next) = batch_tensors(batch, &candle_core::Device::Cpu, DType::F32)?;
        self.update(&s, &a, &s_next, obs_norm)
    }
}

fn candle_nn_sigmoid(x: &Tensor) -> Result<Tensor> {
    Ok(liayn_core::discriminator::sigmoid(x)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use liayn_core::agent::Td3Agent;
    use liayn_core::nets::{ActionBounds, ParamSet};
    use liayn_core::penalty::PenaltyKind;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn randn(shape: &[usize], rng: &mut ChaCha8Rng) -> Tensor {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n)
            .map(|_| rng.sample::<f32, _>(StandardNormal))
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    /// Panics with the number of differing entries and the largest difference.
    fn same(a: &ParamSet, b: &ParamSet, what: &str) {
        let (x, y) = (a.to_flat().unwrap(), b.to_flat().unwrap());
        let diff: Vec<f64> = x
            .iter()
            .zip(&y)
            .filter(|(p, q)| p.to_bits() != q.to_bits())
            .map(|(p, q)| (p - q).abs())
            .collect();
        assert!(
            diff.is_empty(),
            "{what}: {} of {} entries differ, max {:e}",
            diff.len(),
            x.len(),
            diff.iter().fold(0.0f64, |m, d| m.max(*d))
        );
    }

    /// Our TD3 step (and our Adam) against liayn_core's `Td3Agent::update`, bit for bit,
    /// over steps with and without the actor, with critic clipping active.
    #[test]
    fn td3_step_is_bit_identical_to_core() {
        let make = || {
            let mut r = ChaCha8Rng::seed_from_u64(7);
            let a = Actor::new(
                5,
                ActionBounds::symmetric(2, 1.0),
                vec![16, 8],
                DType::F32,
                &Device::Cpu,
                &mut r,
            )
            .unwrap();
            let c = TwinCritic::new(5, 2, vec![16, 12], DType::F32, &Device::Cpu, &mut r).unwrap();
            (a, c)
        };
        let mut cfg = AgentConfig::default();
        cfg.critic.clip_norm = Some(0.05);
        cfg.critic.lr = 1e-3;
        cfg.actor.lr = 1e-3;
        let (a, c) = make();
        let mut core = Td3Agent::new(a, c, cfg.clone()).unwrap();
        let (a, c) = make();
        let mut ours = Td3Learner::new(a, c, cfg, 0.0).unwrap();
        let mut data = ChaCha8Rng::seed_from_u64(8);
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        for step in 0..6 {
            let b = 32;
            let batch = NStepBatch {
                obs: randn(&[b, 5], &mut data),
                action: randn(&[b, 2], &mut data).clamp(-1.0, 1.0).unwrap(),
                returns: randn(&[b], &mut data),
                bootstrap_obs: randn(&[b, 5], &mut data),
                discount: Tensor::full(0.9f32, b, &Device::Cpu).unwrap(),
            };
            let m1 = core.update(&batch, None, &mut r1).unwrap();
            let m2 = ours.update(&batch, None, &mut r2).unwrap();
            assert_eq!(m1, m2, "metrics at step {step}");
            assert!(m1.critic.grad_norm > 0.05, "clipping inactive");
            same(
                core.actor.params(),
                ours.actor.params(),
                &format!("actor at {step}"),
            );
            same(
                core.critic.params(),
                ours.critic.params(),
                &format!("critic at {step}"),
            );
            same(
                core.critic_target.params(),
                ours.critic_target.params(),
                "critic target",
            );
            same(
                core.actor_target.params(),
                ours.actor_target.params(),
                "actor target",
            );
        }
        assert_eq!(ours.critic_steps, 6);
        assert_eq!(ours.actor_opt.steps(), 3);
    }

    /// Our D step (power iteration, penalty, loss, Adam) against liayn_core's
    /// `DiscriminatorLearner::update`, bit for bit, for each spectral-norm scope; then the
    /// rewards of both agree.
    #[test]
    fn discriminator_step_is_bit_identical_to_core() {
        use liayn_core::discriminator::DiscriminatorLossConfig as L;
        let smoothing = L {
            label_smoothing: true,
            ..L::default()
        };
        let pu = L {
            positive_unlabeled: Some(0.25),
            ..L::default()
        };
        let cases = [
            (
                SpectralNormScope::AllLayers,
                PenaltyKind::WganGp,
                L::default(),
            ),
            (
                SpectralNormScope::HiddenOnly,
                PenaltyKind::WganGp,
                L::default(),
            ),
            (SpectralNormScope::Off, PenaltyKind::WganGp, L::default()),
            (SpectralNormScope::AllLayers, PenaltyKind::Dragan, smoothing),
            (SpectralNormScope::AllLayers, PenaltyKind::Nagard, pu),
            (
                SpectralNormScope::AllLayers,
                PenaltyKind::NoGp,
                L::default(),
            ),
        ];
        for (scope, kind, loss_cfg) in cases {
            let cfg = DiscriminatorConfig {
                spectral_norm: scope,
                ..DiscriminatorConfig::paper(6)
            };
            let mut r = ChaCha8Rng::seed_from_u64(3);
            let core_d = Discriminator::new(cfg.clone(), DType::F32, &Device::Cpu, &mut r).unwrap();
            let pen = PenaltyConfig {
                kind,
                ..Default::default()
            };
            let mut core = liayn_core::discriminator::DiscriminatorLearner::new(
                core_d,
                5e-3,
                loss_cfg.clone(),
                pen.clone(),
                4,
            )
            .unwrap();
            let mut r = ChaCha8Rng::seed_from_u64(3);
            let ours_d = new_discriminator(cfg, &mut r).unwrap();
            let mut ours = DiscriminatorLearner::new(ours_d, 5e-3, loss_cfg, pen, 4, 0.0).unwrap();
            same(core.d.params(), ours.d.params(), "init");
            let mut data = ChaCha8Rng::seed_from_u64(4);
            let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
            for step in 0..5 {
                let e = (randn(&[16, 6], &mut data) + 1.0).unwrap();
                let a = randn(&[16, 6], &mut data);
                let m1 = core.update(&e, &a, &mut r1).unwrap();
                let m2 = ours.update(&e, &a, &mut r2).unwrap();
                assert_eq!(m1.loss, m2.loss, "{scope:?} step {step}");
                assert_eq!(
                    (m1.penalty, m1.penalty_grad_norm),
                    (m2.penalty, m2.penalty_grad_norm)
                );
                assert_eq!(m2.penalty > 0.0, kind != PenaltyKind::NoGp);
                same(
                    core.d.params(),
                    ours.d.params(),
                    &format!("{scope:?} step {step}"),
                );
            }
            let x = randn(&[8, 6], &mut data);
            let (a, b) = (
                core.reward(&x, RewardForm::Minimax)
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
                ours.reward(&x, RewardForm::Minimax)
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
            );
            assert_eq!(a, b, "{scope:?} rewards");
            assert!(ours
                .input_grad_norms(&x)
                .unwrap()
                .iter()
                .all(|g| g.is_finite() && *g > 0.0));
        }
    }

    /// Two identical core agents stay identical (the core is deterministic).
    #[test]
    fn core_agent_is_deterministic() {
        let make = || {
            let mut r = ChaCha8Rng::seed_from_u64(7);
            let a = Actor::new(
                5,
                ActionBounds::symmetric(2, 1.0),
                vec![16, 8],
                DType::F32,
                &Device::Cpu,
                &mut r,
            )
            .unwrap();
            let c = TwinCritic::new(5, 2, vec![16, 12], DType::F32, &Device::Cpu, &mut r).unwrap();
            Td3Agent::new(a, c, AgentConfig::default()).unwrap()
        };
        let (mut x, mut y) = (make(), make());
        let mut data = ChaCha8Rng::seed_from_u64(8);
        let b = 32;
        let batch = NStepBatch {
            obs: randn(&[b, 5], &mut data),
            action: randn(&[b, 2], &mut data).clamp(-1.0, 1.0).unwrap(),
            returns: randn(&[b], &mut data),
            bootstrap_obs: randn(&[b, 5], &mut data),
            discount: Tensor::full(0.9f32, b, &Device::Cpu).unwrap(),
        };
        let y0 = td_target(
            &batch,
            &x.actor_target,
            &x.critic_target,
            &x.cfg.critic,
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let y1 = td_target(
            &batch,
            &y.actor_target,
            &y.critic_target,
            &y.cfg.critic,
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        assert_eq!(
            y0.to_vec1::<f32>().unwrap(),
            y1.to_vec1::<f32>().unwrap(),
            "td target"
        );
        let q0 = x
            .critic
            .forward(&batch.obs, &batch.action)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let q1 = y
            .critic
            .forward(&batch.obs, &batch.action)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(q0, q1, "critic forward");
        let (l0, _) = critic_loss(&x.critic, &batch, &y0, &x.cfg.critic).unwrap();
        let (l1, _) = critic_loss(&y.critic, &batch, &y1, &y.cfg.critic).unwrap();
        let (g0, g1) = (l0.backward().unwrap(), l1.backward().unwrap());
        for (i, (v0, v1)) in x
            .critic
            .params()
            .vars()
            .iter()
            .zip(y.critic.params().vars())
            .enumerate()
        {
            let a = g0
                .get(v0.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let b = g1
                .get(v1.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let n = a
                .iter()
                .zip(&b)
                .filter(|(p, q)| p.to_bits() != q.to_bits())
                .count();
            assert_eq!(n, 0, "critic gradient {i}: {n} of {} differ", a.len());
        }
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        for step in 0..4 {
            x.update(&batch, None, &mut r1).unwrap();
            y.update(&batch, None, &mut r2).unwrap();
            same(
                x.critic.params(),
                y.critic.params(),
                &format!("core critic at {step}"),
            );
        }
    }

    /// Our forward-model step (and our Adam) against liayn_core's `ForwardModelLearner`, bit
    /// for bit, with the observation normaliser inside `f` and both targets.
    #[test]
    fn forward_model_step_is_bit_identical_to_core() {
        use liayn_core::forward_model::{ForwardModelConfig, ForwardTarget};
        for target in [ForwardTarget::NextState, ForwardTarget::Delta] {
            let cfg = ForwardModelConfig {
                hidden: vec![16, 12],
                target,
                lr: 1e-3,
                ..ForwardModelConfig::reference(5, 2)
            };
            let make = || {
                ForwardModel::new(
                    cfg.clone(),
                    DType::F32,
                    &Device::Cpu,
                    &mut ChaCha8Rng::seed_from_u64(11),
                )
                .unwrap()
            };
            let mut core = liayn_core::forward_model::ForwardModelLearner::new(make()).unwrap();
            let mut ours = ForwardModelLearner::new(make()).unwrap();
            let mut norm = RunningMeanStd::new(4); // the 5th state column is a flag
            let mut data = ChaCha8Rng::seed_from_u64(12);
            for step in 0..5 {
                let rows: Vec<f32> = (0..40)
                    .map(|_| 2.0 * data.sample::<f32, _>(StandardNormal) + 1.0)
                    .collect();
                norm.update(&rows).unwrap();
                let tb = TransitionBatch {
                    rows: 8,
                    obs: randn(&[8, 5], &mut data)
                        .flatten_all()
                        .unwrap()
                        .to_vec1()
                        .unwrap(),
                    action: randn(&[8, 2], &mut data)
                        .flatten_all()
                        .unwrap()
                        .to_vec1()
                        .unwrap(),
                    next_obs: randn(&[8, 5], &mut data)
                        .flatten_all()
                        .unwrap()
                        .to_vec1()
                        .unwrap(),
                };
                let m1 = core.update_on_batch(&tb, Some(&norm)).unwrap();
                let m2 = ours.update_on_batch(&tb, Some(&norm)).unwrap();
                assert_eq!(m1, m2, "{target:?} loss at step {step}");
                same(
                    core.model.params(),
                    ours.model.params(),
                    &format!("{target:?} step {step}"),
                );
            }
            assert_eq!(ours.opt.steps(), 5);
        }
    }

    #[test]
    fn probe_agrees_with_the_penalty_norms_and_d() {
        let cfg = DiscriminatorConfig::paper(6);
        let mut r = ChaCha8Rng::seed_from_u64(3);
        let mut d = DiscriminatorLearner::new(
            new_discriminator(cfg, &mut r).unwrap(),
            5e-3,
            DiscriminatorLossConfig::default(),
            PenaltyConfig::default(),
            4,
            0.0,
        )
        .unwrap();
        let x = randn(&[7, 6], &mut r);
        let p = d.probe(&x).unwrap();
        assert_eq!(p.grad_norm, d.input_grad_norms(&x).unwrap());
        let want: Vec<f64> = candle_nn_sigmoid(&d.logits(&x).unwrap())
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(p.d, want);
        assert!(p
            .logit_grad_norm
            .iter()
            .zip(&p.grad_norm)
            .all(|(f, g)| f > g));
    }
}
