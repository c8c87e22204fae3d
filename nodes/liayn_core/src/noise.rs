//! Exploration noise (docs/method.md "Exploration"): `a_t = mu_{theta + eps}(s_t) + eta_t`.
//!
//! - [`AdaptiveParamNoise`] (Plappert et al. 2018): `eps ~ N(0, sigma^2)` on the actor's
//!   weights and biases; every 50 iterations `sigma` is multiplied by `alpha = 1.01` if the
//!   action distance `d = sqrt(mean((mu_{theta+eps}(s) - mu_theta(s))^2))` is below the target
//!   0.2, divided by it otherwise. Initial `sigma` 0.2.
//! - [`OrnsteinUhlenbeck`] action noise, reset at episode end (the baselines' discretisation):
//!   `x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1)`, `theta = 0.15`, `dt = 0.01`,
//!   `sigma = 0.2`. Stationary variance `sigma^2 dt / (1 - (1 - theta dt)^2)`.
//! - [`GaussianActionNoise`]: `eta ~ N(0, sigma^2)`, `sigma = 0.2`.

use candle_core::{DType, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::Result;

/// Parameter-space noise scale with its adaptation rule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveParamNoise {
    /// Current `sigma` of the parameter perturbation.
    pub std: f64,
    /// Target action distance, 0.2.
    pub desired_distance: f64,
    /// `alpha`, 1.01.
    pub coefficient: f64,
}

impl Default for AdaptiveParamNoise {
    fn default() -> Self {
        AdaptiveParamNoise {
            std: 0.2,
            desired_distance: 0.2,
            coefficient: 1.01,
        }
    }
}

impl AdaptiveParamNoise {
    /// Adapts `sigma` to a measured action distance; returns the new `sigma`.
    pub fn adapt(&mut self, distance: f64) -> f64 {
        if distance > self.desired_distance {
            self.std /= self.coefficient;
        } else {
            self.std *= self.coefficient;
        }
        self.std
    }
}

/// `sqrt(mean((a - b)^2))` over all entries (the distance of [`AdaptiveParamNoise`]).
pub fn action_distance(a: &Tensor, b: &Tensor) -> Result<f64> {
    let d = (a.to_dtype(DType::F64)? - b.to_dtype(DType::F64)?)?;
    Ok(d.sqr()?.mean_all()?.to_scalar::<f64>()?.sqrt())
}

/// [`action_distance`] of rows of actions with each entry measured in its noise unit
/// ([`noise_units`]).
pub fn action_distance_in(a: &Tensor, b: &Tensor, units: &[f64]) -> Result<f64> {
    let units = Tensor::from_slice(units, (1, units.len()), a.device())?;
    let d = (a.to_dtype(DType::F64)? - b.to_dtype(DType::F64)?)?.broadcast_div(&units)?;
    Ok(d.sqr()?.mean_all()?.to_scalar::<f64>()?.sqrt())
}

/// The unit each action entry's noise is drawn in (`noise.relative`): its half-range
/// `(high - low) / 2`, as TD3's reference scales its noises by `max_action`, so one noise
/// setting explores a joint target of +-3 rad and a step of +-0.1 rad alike; or 1 for
/// every entry (noise in the action's own units, the card's runs: the Gym tasks' ranges are
/// +-1, Humanoid's +-0.4).
pub fn noise_units(bounds: &crate::nets::ActionBounds, relative: bool) -> Vec<f64> {
    bounds
        .low
        .iter()
        .zip(&bounds.high)
        .map(|(l, h)| if relative { (h - l) / 2.0 } else { 1.0 })
        .collect()
}

/// Ornstein-Uhlenbeck action noise, one process per action dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrnsteinUhlenbeck {
    pub mu: f64,
    pub sigma: f64,
    pub theta: f64,
    pub dt: f64,
    state: Vec<f64>,
}

impl OrnsteinUhlenbeck {
    /// The paper's noise (`sigma` 0.2) with the baselines' `theta = 0.15`, `dt = 0.01`.
    pub fn new(dim: usize, sigma: f64) -> Self {
        OrnsteinUhlenbeck {
            mu: 0.0,
            sigma,
            theta: 0.15,
            dt: 0.01,
            state: vec![0.0; dim],
        }
    }

    /// The next noise vector.
    pub fn sample<R: Rng + ?Sized>(&mut self, rng: &mut R) -> &[f64] {
        let (th, dt, sd) = (self.theta, self.dt, self.sigma * self.dt.sqrt());
        for x in &mut self.state {
            *x += th * (self.mu - *x) * dt + sd * rng.sample::<f64, _>(StandardNormal);
        }
        &self.state
    }

    /// Back to `mu` (episode end).
    pub fn reset(&mut self) {
        self.state.fill(self.mu);
    }

    /// The stationary variance of the discretised process.
    pub fn stationary_variance(&self) -> f64 {
        let a = 1.0 - self.theta * self.dt;
        self.sigma * self.sigma * self.dt / (1.0 - a * a)
    }
}

/// I.i.d. Gaussian action noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaussianActionNoise {
    pub sigma: f64,
    dim: usize,
}

impl GaussianActionNoise {
    pub fn new(dim: usize, sigma: f64) -> Self {
        GaussianActionNoise { sigma, dim }
    }
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        (0..self.dim)
            .map(|_| self.sigma * rng.sample::<f64, _>(StandardNormal))
            .collect()
    }
}

/// Adds the action noises (either, both or neither) to a policy's action, each entry scaled
/// by its noise unit ([`noise_units`]), and clamps the result to `bounds`: the one
/// exploration step of the in-process worker and the policy node alike.
pub fn add_action_noise<R: Rng + ?Sized>(
    action: &mut [f64],
    ou: Option<&mut OrnsteinUhlenbeck>,
    gaussian: Option<&GaussianActionNoise>,
    units: &[f64],
    bounds: &crate::nets::ActionBounds,
    rng: &mut R,
) {
    if let Some(ou) = ou {
        for ((x, n), u) in action.iter_mut().zip(ou.sample(rng)).zip(units) {
            *x += n * u;
        }
    }
    if let Some(g) = gaussian {
        for ((x, n), u) in action.iter_mut().zip(g.sample(rng)).zip(units) {
            *x += n * u;
        }
    }
    for (i, x) in action.iter_mut().enumerate() {
        *x = x.clamp(bounds.low[i], bounds.high[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::{ActionBounds, Actor};
    use crate::testutil::*;
    use candle_core::Device;

    #[test]
    fn ou_matches_its_stationary_statistics_and_resets() {
        let mut ou = OrnsteinUhlenbeck::new(4, 0.2);
        let mut r = rng(1);
        // Burn in several correlation times (1 / (theta dt) ~ 667 steps).
        for _ in 0..10_000 {
            ou.sample(&mut r);
        }
        let n = 400_000;
        let lag = 667;
        let mut xs = Vec::with_capacity(n);
        for _ in 0..n {
            xs.push(ou.sample(&mut r).to_vec());
        }
        let want_var = ou.stationary_variance();
        assert!((want_var - 0.1334).abs() < 1e-3);
        for d in 0..4 {
            let v: Vec<f64> = xs.iter().map(|x| x[d]).collect();
            let mean = v.iter().sum::<f64>() / n as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
            assert!(mean.abs() < 0.05, "dim {d}: mean {mean}");
            assert!(
                (var / want_var - 1.0).abs() < 0.12,
                "dim {d}: var {var} vs {want_var}"
            );
            let cov = (0..n - lag)
                .map(|i| (v[i] - mean) * (v[i + lag] - mean))
                .sum::<f64>()
                / (n - lag) as f64;
            let want_rho = (1.0 - 0.15 * 0.01f64).powi(lag as i32);
            assert!(
                (cov / var - want_rho).abs() < 0.08,
                "dim {d}: rho {} vs {want_rho}",
                cov / var
            );
        }
        ou.reset();
        assert!(ou.sample(&mut r).iter().all(|x| x.abs() < 0.1));
    }

    #[test]
    fn gaussian_noise_has_its_sigma() {
        let g = GaussianActionNoise::new(2, 0.2);
        let mut r = rng(2);
        let xs: Vec<f64> = (0..50_000).flat_map(|_| g.sample(&mut r)).collect();
        let var = xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64;
        assert!((var.sqrt() - 0.2).abs() < 0.005);
    }

    #[test]
    fn param_noise_shrinks_when_too_far_and_grows_when_too_close() {
        let mut p = AdaptiveParamNoise::default();
        assert!((p.adapt(0.5) - 0.2 / 1.01).abs() < 1e-15);
        let mut p = AdaptiveParamNoise::default();
        assert!((p.adapt(0.05) - 0.2 * 1.01).abs() < 1e-15);
    }

    #[test]
    fn param_noise_adaptation_drives_the_action_distance_to_its_target() {
        let mut r = rng(3);
        let actor = Actor::new(
            5,
            ActionBounds::symmetric(3, 1.0),
            vec![32, 32],
            DType::F64,
            &Device::Cpu,
            &mut r,
        )
        .unwrap();
        // A last layer large enough for the actions to react to the noise.
        let last = &actor.params().vars()[4];
        last.set(&(last.as_tensor() * 50.0).unwrap()).unwrap();
        let s = randn(&[128, 5], 1.0, &mut r);
        let clean = actor.forward(&s).unwrap();
        let mut noise = AdaptiveParamNoise {
            std: 3.0,
            ..Default::default()
        };
        let dist = |std: f64, r: &mut rand_chacha::ChaCha8Rng| {
            action_distance(
                &actor.perturbed(std, r).unwrap().forward(&s).unwrap(),
                &clean,
            )
            .unwrap()
        };
        assert!(dist(3.0, &mut r) > 0.2, "start too far");
        for _ in 0..400 {
            let d = dist(noise.std, &mut r);
            noise.adapt(d);
        }
        let mean_d: f64 = (0..20).map(|_| dist(noise.std, &mut r)).sum::<f64>() / 20.0;
        assert!(
            noise.std < 3.0 && (mean_d - 0.2).abs() < 0.05,
            "std {} distance {mean_d}",
            noise.std
        );
    }
}
