//! The learning core of liayn: SAM with the Lipschitz reward (see ../shared/SPEC.md).
//!
//! Pure library: no ROS, no MuJoCo. One file per concept:
//!
//! | module | what |
//! |---|---|
//! | [`ops`] | fused CPU kernels as candle custom ops (dense + LayerNorm + activation, Polyak) |
//! | [`nets`] | MLP, actor, twin critics, spectrally normalised discriminator, parameter sets |
//! | [`penalty`] | gradient penalties (WGAN-GP, DRAGAN, NAGARD, NoGP), soft C-validity |
//! | [`discriminator`] | the discriminator's loss: BCE, label smoothing, entropy, PU |
//! | [`reward`] | the surrogate reward from D: minimax, non-saturating, sum |
//! | [`optim`] | in-place Adam, gradient clipping, Polyak averaging |
//!
//! Numerics: every network works in f32 (training) or f64 (the finite-difference tests).
//! The fused kernels run gemm single-threaded by default ([`ops::set_num_threads`]); candle's
//! own matmul (used by the discriminator) follows `RAYON_NUM_THREADS`.

pub mod discriminator;
pub mod error;
pub mod nets;
pub mod ops;
pub mod optim;
pub mod penalty;
pub mod reward;
#[cfg(test)]
pub(crate) mod testutil;

pub use error::{Error, Result};
