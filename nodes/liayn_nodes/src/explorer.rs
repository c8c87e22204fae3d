//! Acting with exploration, away from the environment (docs/method.md "Exploration"): the policy
//! node's part of a rollout worker. `a = mu_{theta + eps}(s) + eta`, clipped to the bounds,
//! with `eps` the episode's parameter perturbation (adaptive: its scale follows the action
//! distance between the perturbed and the clean actor on recent states, Plappert et al.
//! 2018) and `eta` Ornstein-Uhlenbeck (or Gaussian) action noise, reset at episode end.
//!
//! Before the first actor weights arrive the explorer acts uniformly within the bounds
//! (the learner has nothing to say yet; TD3's warm-up does the same).
//!
//! The weights it loads are the set `actor` ([`actor_layout`]): the actor's parameters in
//! their `ParamSet` order, then `obs.mean` and `obs.var` of the observation normaliser
//! (running statistics of every observation the learners have seen), as f32.

use candle_core::{DType, Device, Tensor};
use liayn_core::nets::{ActionBounds, Actor};
use liayn_core::noise::{
    action_distance_in, add_action_noise, noise_units, AdaptiveParamNoise, GaussianActionNoise, OrnsteinUhlenbeck,
};
use liayn_core::normalizer::NORMALIZER_CLIP;
use liayn_transport::{Layout, NamedTensor, ReceivedWeights, WeightsError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The weight set the explorer loads.
pub const ACTOR_SET: &str = "actor";
const VAR_EPS: f64 = 1e-8;
/// Recent network inputs kept for the parameter-noise distance.
const RECENT: usize = 64;

/// Which action noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionNoise {
    Ou,
    Gaussian,
    None,
}

/// How the explorer explores.
#[derive(Clone, Debug, PartialEq)]
pub struct ExplorerConfig {
    pub obs_dim: usize,
    pub bounds: ActionBounds,
    pub hidden: Vec<usize>,
    /// The actor sees `[s, 0]` (absorbing-state wrapping on).
    pub absorbing_flag: bool,
    pub action_noise: ActionNoise,
    pub action_noise_std: f64,
    /// The noises in units of each action entry's half-range (the trainer's `noise.relative`).
    pub relative_noise: bool,
    pub param_noise: bool,
    /// Steps between adaptations of the parameter-noise scale.
    pub adapt_every: u64,
    pub seed: u64,
}

/// The layout of the `actor` weight set for an actor of `input` inputs (`obs_dim`, plus
/// one with the absorbing flag) and `obs_dim` normaliser columns.
pub fn actor_layout(actor: &Actor, obs_dim: usize) -> Layout {
    let mut entries = crate::network_weights::layout_of(actor.params()).entries().to_vec();
    entries.push(("obs.mean".into(), vec![obs_dim]));
    entries.push(("obs.var".into(), vec![obs_dim]));
    Layout::new(entries)
}

/// The tensors of the `actor` set (what a policy trainer publishes).
pub fn actor_tensors(
    actor: &Actor,
    obs_mean: &[f64],
    obs_var: &[f64],
) -> Result<Vec<NamedTensor>, WeightsError> {
    let mut t = crate::network_weights::tensors_of(actor.params(), ACTOR_SET)?;
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    t.push(NamedTensor::new(
        "obs.mean",
        vec![obs_mean.len()],
        f(obs_mean),
    ));
    t.push(NamedTensor::new("obs.var", vec![obs_var.len()], f(obs_var)));
    Ok(t)
}

/// Loads the actor's parameters of accepted `actor` weights (checked against
/// [`actor_layout`]) into `actor`; the normaliser statistics after them are not loaded.
pub fn load_actor(actor: &Actor, w: &ReceivedWeights) -> Result<(), WeightsError> {
    let n = actor.params().vars().len();
    let own = ReceivedWeights {
        tensors: w.tensors[..n.min(w.tensors.len())].to_vec(),
        ..w.clone()
    };
    crate::network_weights::load_into(&own, actor.params())
}

/// The acting half of a rollout worker.
pub struct Explorer {
    cfg: ExplorerConfig,
    rng: ChaCha8Rng,
    /// The clean actor and its normaliser, once weights arrived.
    actor: Option<(Actor, Vec<f64>, Vec<f64>)>,
    /// The actor with this episode's parameter noise.
    perturbed: Option<Actor>,
    param_noise: AdaptiveParamNoise,
    ou: Option<OrnsteinUhlenbeck>,
    gaussian: Option<GaussianActionNoise>,
    recent: Vec<Vec<f32>>,
    /// Each action entry's noise unit.
    noise_units: Vec<f64>,
    steps: u64,
    /// The version of the weights acting now (0: none yet).
    pub version: u64,
}

impl Explorer {
    pub fn new(cfg: ExplorerConfig) -> Explorer {
        let m = cfg.bounds.dim();
        Explorer {
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            actor: None,
            perturbed: None,
            param_noise: AdaptiveParamNoise::default(),
            ou: (cfg.action_noise == ActionNoise::Ou)
                .then(|| OrnsteinUhlenbeck::new(m, cfg.action_noise_std)),
            gaussian: (cfg.action_noise == ActionNoise::Gaussian)
                .then(|| GaussianActionNoise::new(m, cfg.action_noise_std)),
            recent: Vec::new(),
            noise_units: noise_units(&cfg.bounds, cfg.relative_noise),
            steps: 0,
            version: 0,
            cfg,
        }
    }

    /// Sets sigma of the action noise (OU or Gaussian) from the next step on; the OU
    /// process keeps its state, so the change is smooth.
    pub fn set_action_noise_std(&mut self, std: f64) {
        self.cfg.action_noise_std = std;
        if let Some(ou) = &mut self.ou {
            ou.sigma = std;
        }
        if let Some(g) = &mut self.gaussian {
            g.sigma = std;
        }
    }

    /// An actor of the configured shape (its weights are loaded next).
    fn blank_actor(&self) -> candle_core::Result<Actor> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        Actor::new(
            self.cfg.obs_dim + self.cfg.absorbing_flag as usize,
            self.cfg.bounds.clone(),
            self.cfg.hidden.clone(),
            DType::F32,
            &Device::Cpu,
            &mut rng,
        )
        .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }

    /// The layout the explorer accepts.
    pub fn layout(&self) -> Layout {
        let actor = self
            .blank_actor()
            .expect("an actor of a checked configuration");
        actor_layout(&actor, self.cfg.obs_dim)
    }

    /// Loads accepted weights (see [`actor_layout`]); the current episode goes on with its
    /// perturbation of the old actor, the next one perturbs the new.
    pub fn load(&mut self, w: &ReceivedWeights) -> Result<(), WeightsError> {
        // The actor is built once (its initialisation is not free) and then overwritten.
        let (actor, old_stats) = match self.actor.take() {
            Some((actor, mean, var)) => (actor, Some((mean, var))),
            None => (
                self.blank_actor().map_err(|e| WeightsError::Tensor {
                    set: w.name.clone(),
                    tensor: String::new(),
                    reason: e.to_string(),
                })?,
                None,
            ),
        };
        let n_params = actor.params().vars().len();
        let (params, stats) = w.tensors.split_at(n_params.min(w.tensors.len()));
        let sub = ReceivedWeights {
            tensors: params.to_vec(),
            ..w.clone()
        };
        let had = self.version > 0;
        if let Err(e) = crate::network_weights::load_into(&sub, actor.params()) {
            // Validated before, so unexpected; act on with what there was.
            self.actor = old_stats.map(|(mean, var)| (actor, mean, var));
            return Err(e);
        }
        let stat = |i: usize| {
            stats[i]
                .data
                .iter()
                .map(|&x| x as f64)
                .collect::<Vec<f64>>()
        };
        self.actor = Some((actor, stat(0), stat(1)));
        self.version = w.version;
        if !had {
            self.begin_episode();
        }
        Ok(())
    }

    /// The network input of an env observation.
    fn input(&self, obs: &[f64]) -> Vec<f32> {
        let Some((_, mean, var)) = &self.actor else {
            return Vec::new();
        };
        let mut x: Vec<f32> = obs
            .iter()
            .zip(mean.iter().zip(var))
            .map(|(&s, (&m, &v))| {
                ((s - m) / (v + VAR_EPS).sqrt()).clamp(-NORMALIZER_CLIP, NORMALIZER_CLIP) as f32
            })
            .collect();
        if self.cfg.absorbing_flag {
            x.push(0.0);
        }
        x
    }

    /// A new episode: reset the OU process, draw a new parameter perturbation.
    pub fn begin_episode(&mut self) {
        if let Some(ou) = &mut self.ou {
            ou.reset();
        }
        self.perturbed = match (&self.actor, self.cfg.param_noise) {
            (Some((actor, _, _)), true) => {
                actor.perturbed(self.param_noise.std, &mut self.rng).ok()
            }
            _ => None,
        };
    }

    /// The exploratory action for env observation `obs`.
    pub fn act(&mut self, obs: &[f64]) -> anyhow::Result<Vec<f64>> {
        let b = &self.cfg.bounds;
        let Some((actor, _, _)) = &self.actor else {
            return Ok((0..b.dim())
                .map(|i| self.rng.random_range(b.low[i]..=b.high[i]))
                .collect());
        };
        let x = self.input(obs);
        let policy = self.perturbed.as_ref().unwrap_or(actor);
        let n = x.len();
        let input = Tensor::from_vec(x.clone(), (1, n), &Device::Cpu)?;
        let mut a = policy
            .forward_frozen(&input)?
            .flatten_all()?
            .to_dtype(DType::F64)?
            .to_vec1::<f64>()?;
        add_action_noise(&mut a, self.ou.as_mut(), self.gaussian.as_ref(), &self.noise_units, b, &mut self.rng);
        if self.recent.len() == RECENT {
            self.recent.remove(0);
        }
        self.recent.push(x);
        self.steps += 1;
        if self.cfg.param_noise && self.steps.is_multiple_of(self.cfg.adapt_every) {
            self.adapt()?;
        }
        Ok(a)
    }

    /// The exploratory action for `obs`, each entry within `bound` of the clean actor's
    /// (`None`: no bound; before the first weights there is no clean actor to bound by),
    /// and whether the bound cut it.
    pub fn act_within(&mut self, obs: &[f64], bound: Option<f64>) -> anyhow::Result<(Vec<f64>, bool)> {
        let mut a = self.act(obs)?;
        let (Some(bound), Some((actor, _, _))) = (bound, &self.actor) else {
            return Ok((a, false));
        };
        let x = self.input(obs);
        let n = x.len();
        let clean = actor
            .forward_frozen(&Tensor::from_vec(x, (1, n), &Device::Cpu)?)?
            .flatten_all()?
            .to_dtype(DType::F64)?
            .to_vec1::<f64>()?;
        let mut cut = false;
        for (v, c) in a.iter_mut().zip(clean) {
            let bounded = v.clamp(c - bound, c + bound);
            cut |= bounded != *v;
            *v = bounded;
        }
        Ok((a, cut))
    }

    /// Adapts the parameter-noise scale on the recent inputs.
    fn adapt(&mut self) -> anyhow::Result<()> {
        let (Some((actor, _, _)), Some(perturbed)) = (&self.actor, &self.perturbed) else {
            return Ok(());
        };
        let rows = self.recent.len();
        let width = self.recent[0].len();
        let x = Tensor::from_vec(self.recent.concat(), (rows, width), &Device::Cpu)?;
        let d = action_distance_in(&actor.forward(&x)?, &perturbed.forward(&x)?, &self.noise_units)?;
        self.param_noise.adapt(d);
        Ok(())
    }

    /// The current parameter-noise scale.
    pub fn param_noise_std(&self) -> f64 {
        self.param_noise.std
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_msgs::builtin_interfaces::Time;
    use liayn_transport::{Counters, WeightsDecoder, WeightsEncoder};

    fn config(param_noise: bool, noise: ActionNoise) -> ExplorerConfig {
        ExplorerConfig {
            obs_dim: 3,
            bounds: ActionBounds::symmetric(2, 1.0),
            hidden: vec![8, 8],
            absorbing_flag: true,
            action_noise: noise,
            action_noise_std: 0.2,
            relative_noise: false,
            param_noise,
            adapt_every: 5,
            seed: 3,
        }
    }

    fn weights_for(e: &Explorer, seed: u64, version_bump: usize) -> ReceivedWeights {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = Actor::new(
            4,
            ActionBounds::symmetric(2, 1.0),
            vec![8, 8],
            DType::F32,
            &Device::Cpu,
            &mut rng,
        )
        .unwrap();
        let mut enc = WeightsEncoder::new(ACTOR_SET);
        let mut msg = None;
        for _ in 0..=version_bump {
            msg = Some(
                enc.encode(
                    actor_tensors(&actor, &[1.0, 2.0, 3.0], &[4.0, 1.0, 0.25]).unwrap(),
                    Counters::default(),
                    Time::default(),
                )
                .unwrap(),
            );
        }
        let mut dec = WeightsDecoder::new(ACTOR_SET, e.layout());
        dec.decode(msg.unwrap()).unwrap()
    }

    #[test]
    fn acts_uniformly_before_weights_and_with_the_actor_after() {
        let mut e = Explorer::new(config(false, ActionNoise::None));
        let a = e.act(&[0.0, 0.0, 0.0]).unwrap();
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)) && e.version == 0);
        let w = weights_for(&e, 7, 1);
        e.load(&w).unwrap();
        assert_eq!(e.version, 2);
        // Clean, no noise: the actor's own output on the normalised input [s, 0].
        let s = [3.0, 0.0, 3.5];
        let got = e.act(&s).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let actor = Actor::new(
            4,
            ActionBounds::symmetric(2, 1.0),
            vec![8, 8],
            DType::F32,
            &Device::Cpu,
            &mut rng,
        )
        .unwrap();
        let x = Tensor::from_vec(vec![1.0f32, -2.0, 1.0, 0.0], (1, 4), &Device::Cpu).unwrap();
        let want: Vec<f32> = actor
            .forward(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - *w as f64).abs() < 1e-6, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn noise_stays_in_bounds_and_param_noise_adapts() {
        let mut e = Explorer::new(config(true, ActionNoise::Ou));
        e.load(&weights_for(&e, 1, 0)).unwrap();
        let before = e.param_noise_std();
        for k in 0..20 {
            let a = e.act(&[k as f64 * 0.1, 1.0, -1.0]).unwrap();
            assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)), "{a:?}");
        }
        assert_ne!(e.param_noise_std(), before, "adapted every 5 steps");
    }

    #[test]
    fn a_live_noise_std_of_zero_acts_with_the_clean_actor() {
        for noise in [ActionNoise::Ou, ActionNoise::Gaussian] {
            let mut clean = Explorer::new(config(false, ActionNoise::None));
            let mut noisy = Explorer::new(config(false, noise));
            let w = weights_for(&clean, 3, 0);
            clean.load(&w).unwrap();
            noisy.load(&w).unwrap();
            let s = [0.5, -0.2, 1.0];
            assert_ne!(noisy.act(&s).unwrap(), clean.act(&s).unwrap(), "{noise:?}");
            noisy.set_action_noise_std(0.0);
            // OU: its state decays from what it was; after the reset of an episode it is 0.
            if let Some(ou) = &mut noisy.ou {
                ou.reset();
            }
            assert_eq!(noisy.act(&s).unwrap(), clean.act(&s).unwrap(), "{noise:?}");
        }
    }

    #[test]
    fn same_seed_same_actions() {
        let run = || {
            let mut e = Explorer::new(config(true, ActionNoise::Ou));
            e.load(&weights_for(&e, 1, 0)).unwrap();
            (0..10)
                .map(|k| e.act(&[k as f64, 0.5, 0.0]).unwrap())
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }
}
