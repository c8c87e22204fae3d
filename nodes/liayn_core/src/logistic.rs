//! The logistic function and softplus in forms that stay finite, with finite gradients,
//! at any logit: the discriminator's `D = sigmoid(logit)`, its loss, the reward, the
//! penalty's points and the bound all go through them.

use candle_core::Tensor;

use crate::Result;

/// `softplus(x) = log(1 + e^x) = max(x, 0) + log(1 + e^{-|x|})`, differentiable.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    Ok((x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?)
}

/// `sigmoid(x) = exp(-softplus(-x))`, from differentiable primitives. Not as
/// `1 / (1 + e^-x)`: where `e^-x` overflows (x < -88 in f32, a confident unconstrained D)
/// that form's gradient is `0 x inf = NaN`, which reached the weights through the entropy
/// bonus and the penalty and made NoGP-SN runs stop with NaN actions. (`(1 + tanh(x/2)) / 2`
/// is stable too but loses the tail's relative precision that `log D` needs.)
pub fn sigmoid(x: &Tensor) -> Result<Tensor> {
    Ok(softplus(&x.neg()?)?.neg()?.exp()?)
}
