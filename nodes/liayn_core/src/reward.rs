//! The surrogate reward from the discriminator (docs/method.md "Losses"), computed at sampling time with
//! the latest `D`, never stored. From the logits `f`, `D = sigmoid(f)`, `eps = 1e-8`:
//!
//! ```text
//! minimax (default)   r = -log(1 - D + eps)     >= 0, high where D -> 1 (expert-like)
//! non-saturating      r =  log(D + eps)         <= 0
//! sum                 r = -log(1 - D + eps) + log(D + eps)
//! ```
//!
//! The result keeps its graph, so `grad_a r` (the composite actor gradient) is available.

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::logistic::sigmoid;
use crate::Result;

/// The `eps` inside the logarithms.
pub const REWARD_EPS: f64 = 1e-8;

/// Which function of `D` is the reward.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum RewardForm {
    Minimax,
    NonSaturating,
    Sum,
}

/// The reward of each logit, same shape.
pub fn reward_from_logits(logits: &Tensor, form: RewardForm) -> Result<Tensor> {
    let d = sigmoid(logits)?;
    let minimax = || -> Result<Tensor> { Ok(((1.0 - &d)? + REWARD_EPS)?.log()?.neg()?) };
    let non_sat = || -> Result<Tensor> { Ok((&d + REWARD_EPS)?.log()?) };
    Ok(match form {
        RewardForm::Minimax => minimax()?,
        RewardForm::NonSaturating => non_sat()?,
        RewardForm::Sum => (minimax()? + non_sat()?)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;
    use candle_core::Device;

    #[test]
    fn forms_match_their_formulas() {
        let f: [f64; 5] = [-3.0, -0.5, 0.0, 2.0, 30.0];
        let logits = Tensor::new(&f, &Device::Cpu).unwrap();
        let mm = to_vec(&reward_from_logits(&logits, RewardForm::Minimax).unwrap());
        let ns = to_vec(&reward_from_logits(&logits, RewardForm::NonSaturating).unwrap());
        let sum = to_vec(&reward_from_logits(&logits, RewardForm::Sum).unwrap());
        for (i, &x) in f.iter().enumerate() {
            let d = 1.0 / (1.0 + (-x).exp());
            assert!((mm[i] + (1.0 - d + REWARD_EPS).ln()).abs() < 1e-9);
            assert!((ns[i] - (d + REWARD_EPS).ln()).abs() < 1e-9);
            assert!((sum[i] - mm[i] - ns[i]).abs() < 1e-12);
            // >= 0 and <= 0 up to the eps shift.
            assert!(mm[i] >= -REWARD_EPS && ns[i] <= REWARD_EPS);
        }
        // Monotone in D: the more expert-like, the higher, for every form.
        for v in [&mm, &ns, &sum] {
            assert!(v.windows(2).all(|w| w[1] > w[0]), "{v:?}");
        }
        // eps bounds the minimax reward where D saturates to 1.
        assert!(mm[4] <= -(REWARD_EPS.ln()) + 1e-6 && mm[4] > 15.0);
    }
}
