//! PURPLE, the model-based reward preconditioner (docs/method.md "PURPLE"; paper section "Towards
//! fulfilling the premise", eqs. `precondrewf1`, `precondrewf2`):
//!
//! ```text
//! r~(s, a)  = kappa(s, a) r(s, a)
//! e(s, a)   = max(0, G(s, a) - tau)^2,          G = ||d f_psi(s, a) / d(s, a)||_F
//! kappa     = max(kappa_min, exp(-alpha e / sigma_on))
//! ```
//!
//! `sigma_on` is a running standard deviation of `e` over every pair seen so far
//! ([`RunningMoments`], `sqrt(var + 1e-8)`), updated with the batch before its `kappa` is
//! computed. Defaults: `kappa_min = 0.7`, `alpha = 1`, `tau = 6` (the paper ran 6 and 7).
//!
//! [`KappaMode::BatchScalar`] is the authors' reference (`get_syn_rew`, `gail_mod_f`): one
//! `kappa` per batch from the batch mean `e_bar = mean_b e_b`, `G` as `||J^T 1||`
//! ([`JacobianNorm::SumProxy`], set separately), and `sigma_on` the running std of the
//! batch means, where each call pushes `e_bar` into a window of the last 10 and then adds
//! *the whole window* to the running moments (so a batch mean is counted up to 10 times;
//! reproduced as is).
//!
//! The paper notes `kappa` depends on `(s_t, a_t)` through `G`, so its guarantees do not
//! strictly apply to this relaxation. Checkpoints: [`Purple`] (configuration, running
//! moments, window) is `Serialize + Deserialize`, so the running statistics resume exactly.

use std::collections::VecDeque;

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::diagnostics::{forward_model_jacobian_norms, JacobianNorm};
use crate::error::config_err;
use crate::forward_model::ForwardModel;
use crate::normalizer::RunningMeanStd;
use crate::{Error, Result};

/// The variance epsilon of the running std (as the observation normaliser's).
pub const MOMENTS_VAR_EPS: f64 = 1e-8;

/// Running mean and population variance of a scalar (Chan et al.'s merge of batches),
/// `std = sqrt(var + 1e-8)`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunningMoments {
    count: f64,
    mean: f64,
    m2: f64,
}

impl RunningMoments {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn count(&self) -> f64 {
        self.count
    }
    pub fn mean(&self) -> f64 {
        self.mean
    }
    /// Population variance (0 before any data).
    pub fn var(&self) -> f64 {
        if self.count > 0.0 {
            self.m2 / self.count
        } else {
            0.0
        }
    }
    /// `sqrt(var + 1e-8)`.
    pub fn std(&self) -> f64 {
        (self.var() + MOMENTS_VAR_EPS).sqrt()
    }

    /// Adds a batch of values.
    pub fn update(&mut self, values: &[f64]) {
        if values.is_empty() {
            return;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let m2 = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>();
        self.merge(&RunningMoments { count: n, mean, m2 });
    }

    /// Folds in the moments of another worker.
    pub fn merge(&mut self, other: &RunningMoments) {
        if other.count == 0.0 {
            return;
        }
        let n = self.count + other.count;
        let delta = other.mean - self.mean;
        self.mean += delta * other.count / n;
        self.m2 += other.m2 + delta * delta * self.count * other.count / n;
        self.count = n;
    }
}

/// One `kappa` per pair (the paper) or per batch (the reference).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum KappaMode {
    #[default]
    PerPair,
    BatchScalar,
}

/// PURPLE's options; `Default` is the paper's (tau 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PurpleConfig {
    /// `kappa_min`, 0.7.
    pub kappa_min: f64,
    /// `alpha`, 1.
    pub alpha: f64,
    /// `tau`, the Lipschitz constant asked of `f_psi`: 6 or 7.
    pub tau: f64,
    /// Per pair (paper) or per batch (reference).
    pub mode: KappaMode,
    /// How `G` is measured: Frobenius (paper) or `||J^T 1||` (reference).
    pub norm: JacobianNorm,
    /// Batch-scalar mode: the window of recent batch means, 10 (reference).
    pub window: usize,
}

impl Default for PurpleConfig {
    fn default() -> Self {
        PurpleConfig {
            kappa_min: 0.7,
            alpha: 1.0,
            tau: 6.0,
            mode: KappaMode::PerPair,
            norm: JacobianNorm::Frobenius,
            window: 10,
        }
    }
}

impl PurpleConfig {
    /// The authors' reference: per-batch kappa, `||J^T 1||`, window 10.
    pub fn reference() -> Self {
        PurpleConfig {
            mode: KappaMode::BatchScalar,
            norm: JacobianNorm::SumProxy,
            ..Default::default()
        }
    }

    pub fn validate(&self) -> Result<()> {
        if !(self.kappa_min > 0.0 && self.kappa_min <= 1.0) {
            return Err(config_err("purple.kappa_min", "in (0, 1]"));
        }
        if !(self.alpha >= 0.0) {
            return Err(config_err("purple.alpha", "alpha >= 0"));
        }
        if !(self.tau >= 0.0) {
            return Err(config_err("purple.tau", "tau >= 0"));
        }
        if self.window == 0 {
            return Err(config_err("purple.window", "at least 1"));
        }
        Ok(())
    }
}

/// `e = max(0, g - tau)^2`.
pub fn excess_energy(g: f64, tau: f64) -> f64 {
    let e = (g - tau).max(0.0);
    e * e
}

/// `kappa = max(kappa_min, exp(-alpha e / sigma))`.
pub fn kappa_of(e: f64, alpha: f64, sigma: f64, kappa_min: f64) -> f64 {
    (-alpha * e / sigma).exp().max(kappa_min)
}

/// The preconditioner's state: configuration and running statistics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Purple {
    cfg: PurpleConfig,
    moments: RunningMoments,
    recent: VecDeque<f64>,
}

impl Purple {
    pub fn new(cfg: PurpleConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Purple {
            cfg,
            moments: RunningMoments::new(),
            recent: VecDeque::new(),
        })
    }

    pub fn config(&self) -> &PurpleConfig {
        &self.cfg
    }

    /// The running moments behind `sigma_on`.
    pub fn moments(&self) -> &RunningMoments {
        &self.moments
    }

    /// `sigma_on` now.
    pub fn sigma(&self) -> f64 {
        self.moments.std()
    }

    /// Updates `sigma_on` with the batch's `G` values, then returns one `kappa` per value
    /// (the batch's scalar repeated, in [`KappaMode::BatchScalar`]).
    pub fn kappa(&mut self, g: &[f64]) -> Vec<f64> {
        let e: Vec<f64> = g.iter().map(|&g| excess_energy(g, self.cfg.tau)).collect();
        match self.cfg.mode {
            KappaMode::PerPair => self.moments.update(&e),
            KappaMode::BatchScalar => {
                if !e.is_empty() {
                    self.recent
                        .push_back(e.iter().sum::<f64>() / e.len() as f64);
                    while self.recent.len() > self.cfg.window {
                        self.recent.pop_front();
                    }
                    let window: Vec<f64> = self.recent.iter().copied().collect();
                    self.moments.update(&window);
                }
            }
        }
        self.kappa_frozen(g)
    }

    /// `kappa` with the running statistics as they are (evaluation, logging).
    pub fn kappa_frozen(&self, g: &[f64]) -> Vec<f64> {
        let c = &self.cfg;
        let sigma = self.sigma();
        let e: Vec<f64> = g.iter().map(|&g| excess_energy(g, c.tau)).collect();
        match c.mode {
            KappaMode::PerPair => e
                .iter()
                .map(|&e| kappa_of(e, c.alpha, sigma, c.kappa_min))
                .collect(),
            KappaMode::BatchScalar => {
                if e.is_empty() {
                    return Vec::new();
                }
                let mean = e.iter().sum::<f64>() / e.len() as f64;
                vec![kappa_of(mean, c.alpha, sigma, c.kappa_min); e.len()]
            }
        }
    }

    /// `G` at `(s, a)` with this configuration's norm, then [`Purple::kappa`].
    pub fn kappa_at(
        &mut self,
        fm: &ForwardModel,
        s: &Tensor,
        a: &Tensor,
        obs_norm: Option<&RunningMeanStd>,
    ) -> Result<Vec<f64>> {
        let g = forward_model_jacobian_norms(fm, s, a, obs_norm, self.cfg.norm)?;
        Ok(self.kappa(&g))
    }

    /// `r~ = kappa r`, element-wise.
    pub fn precondition(rewards: &[f32], kappa: &[f64]) -> Result<Vec<f32>> {
        if rewards.len() != kappa.len() {
            return Err(Error::Shape {
                context: "Purple::precondition",
                expected: rewards.len().to_string(),
                got: kappa.len().to_string(),
            });
        }
        Ok(rewards
            .iter()
            .zip(kappa)
            .map(|(&r, &k)| (r as f64 * k) as f32)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_moments_equal_the_whole_batch_and_merge() {
        let v = [0.5, 2.0, -1.0, 4.0, 3.5, 0.0, 7.0];
        let mut m = RunningMoments::new();
        m.update(&v[..3]);
        m.update(&v[3..]);
        let mean = v.iter().sum::<f64>() / 7.0;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 7.0;
        assert!((m.mean() - mean).abs() < 1e-12 && (m.var() - var).abs() < 1e-12);
        assert!((m.std() - (var + 1e-8).sqrt()).abs() < 1e-12);
        let (mut a, mut b) = (RunningMoments::new(), RunningMoments::new());
        a.update(&v[..5]);
        b.update(&v[5..]);
        a.merge(&b);
        assert!((a.var() - var).abs() < 1e-12 && a.count() == 7.0);
        assert_eq!(RunningMoments::new().std(), 1e-4);
    }

    #[test]
    fn kappa_by_hand() {
        let mut p = Purple::new(PurpleConfig::default()).unwrap();
        // Below tau: e = 0, kappa = 1 whatever sigma.
        assert_eq!(p.kappa(&[0.0, 3.0, 6.0]), vec![1.0, 1.0, 1.0]);
        // e = (0, 1, 4, 100) with the first batch's three zeros: 7 values seen.
        let k = p.kappa(&[5.0, 7.0, 8.0, 16.0]);
        let e = [0.0, 0.0, 0.0, 0.0, 1.0, 4.0, 100.0];
        let mean = e.iter().sum::<f64>() / 7.0;
        let sigma = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 7.0 + 1e-8).sqrt();
        assert!((p.sigma() - sigma).abs() < 1e-12);
        let want = [1.0, (-1.0 / sigma).exp(), (-4.0 / sigma).exp(), 0.7];
        for (a, b) in k.iter().zip(&want) {
            assert!((a - b).abs() < 1e-12, "{k:?} vs {want:?}");
        }
        // Far above tau: kappa_min; monotone non-increasing in G.
        let gs: Vec<f64> = (0..200).map(|i| i as f64 * 0.1).collect();
        let ks = p.kappa_frozen(&gs);
        assert!(ks.windows(2).all(|w| w[1] <= w[0]));
        assert!(ks[..60].iter().all(|&k| k == 1.0));
        assert!(ks.last() == Some(&0.7) && ks[62] < 1.0 && ks[62] > 0.7);
        // Alpha sharpens.
        let mut sharp = Purple::new(PurpleConfig {
            alpha: 3.0,
            ..Default::default()
        })
        .unwrap();
        sharp.kappa(&e.map(|x| 6.0 + x.sqrt()));
        let k1 = sharp.kappa_frozen(&[7.0])[0];
        assert!((k1 - (-3.0 / sigma).exp()).abs() < 1e-12);
    }

    #[test]
    fn sigma_tracks_the_running_std_of_the_excess() {
        let mut p = Purple::new(PurpleConfig {
            tau: 1.0,
            ..Default::default()
        })
        .unwrap();
        let mut all = Vec::new();
        for batch in 0..20 {
            let g: Vec<f64> = (0..16)
                .map(|i| 1.0 + ((i * 7 + batch * 3) % 11) as f64 * 0.3)
                .collect();
            all.extend(g.iter().map(|&g| excess_energy(g, 1.0)));
            p.kappa(&g);
        }
        let mean = all.iter().sum::<f64>() / all.len() as f64;
        let var = all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / all.len() as f64;
        assert!((p.sigma() - (var + 1e-8).sqrt()).abs() < 1e-10);
        assert_eq!(p.moments().count(), 320.0);
    }

    #[test]
    fn batch_scalar_follows_the_reference_window() {
        let mut p = Purple::new(PurpleConfig {
            window: 2,
            ..PurpleConfig::reference()
        })
        .unwrap();
        // Batch means of e: 1, then 9, then 4 (window 2).
        let k1 = p.kappa(&[7.0, 7.0]);
        let mut m = RunningMoments::new();
        m.update(&[1.0]);
        assert_eq!(k1, vec![kappa_of(1.0, 1.0, m.std(), 0.7); 2]);
        p.kappa(&[9.0, 9.0]);
        m.update(&[1.0, 9.0]);
        let k3 = p.kappa(&[8.0, 6.0, 8.0, 6.0]); // e = 4, 0, 4, 0 -> mean 2
        m.update(&[9.0, 2.0]);
        assert!((p.sigma() - m.std()).abs() < 1e-12);
        let want = kappa_of(2.0, 1.0, m.std(), 0.7);
        assert!(k3.iter().all(|&k| (k - want).abs() < 1e-12), "{k3:?}");
        assert_eq!(p.moments().count(), 5.0);
    }

    /// Checkpoints: the state is serde-serialisable (a compile-time check; the trainer's
    /// checkpoint writes it), and the running statistics are all of it beside the config.
    #[test]
    fn state_is_serde_and_clones_carry_the_statistics() {
        fn is_serde<T: Serialize + for<'de> Deserialize<'de>>() {}
        is_serde::<Purple>();
        is_serde::<RunningMoments>();
        let mut p = Purple::new(PurpleConfig::reference()).unwrap();
        p.kappa(&[7.5, 8.0]);
        p.kappa(&[9.5, 6.5]);
        let saved = p.clone();
        // Continuing from the saved state gives the same kappa as continuing the original.
        let (mut a, mut b) = (p, saved);
        assert_eq!(a.kappa(&[8.0, 9.0]), b.kappa(&[8.0, 9.0]));
        assert!(a.kappa_frozen(&[8.0])[0] < 1.0);
    }

    #[test]
    fn preconditioning_scales_and_checks_lengths() {
        let r = Purple::precondition(&[2.0, -1.0], &[0.5, 0.8]).unwrap();
        assert_eq!(r, vec![1.0, -0.8]);
        assert!(Purple::precondition(&[1.0], &[]).is_err());
        assert!(Purple::new(PurpleConfig {
            kappa_min: 0.0,
            ..Default::default()
        })
        .is_err());
    }
}
