//! The learning core of liayn: SAM with the Lipschitz reward (see docs/method.md).
//!
//! Pure library: no ROS, no MuJoCo. One file per concept:
//!
//! | module | what |
//! |---|---|
//! | [`ops`] | fused CPU kernels as candle custom ops (dense + LayerNorm + activation, Polyak) |
//! | [`nets`] | MLP, actor, twin critics, spectrally normalised discriminator, parameter sets |
//! | [`penalty`] | gradient penalties (WGAN-GP, DRAGAN, NAGARD, NoGP), soft C-validity |
//! | [`logistic`] | sigmoid and softplus, finite with finite gradients at any logit |
//! | [`discriminator`] | the discriminator's loss: BCE, label smoothing, entropy, PU |
//! | [`reward`] | the surrogate reward from D: minimax, non-saturating, sum |
//! | [`pool`] | the kernels' second thread, handed work at spin-lock latency |
//! | [`optim`] | in-place Adam, gradient clipping, Polyak averaging |
//! | [`critic`] | n-step TD3 target (clipped double Q, target smoothing), Huber critic loss |
//! | [`actor`] | deterministic policy gradient, clipping, composite gradient |
//! | [`agent`] | the TD3 learner: critic step, delayed actor step, Polyak targets |
//! | [`replay`] | FIFO replay, n-step lookahead, rewards recomputed at sampling time |
//! | [`absorbing`] | absorbing-state wrapping of transitions and trajectories |
//! | [`noise`] | adaptive parameter noise, Ornstein-Uhlenbeck, Gaussian |
//! | [`normalizer`] | running mean/std, mergeable, clipped standardisation |
//! | [`forward_model`] | the forward model `f_psi` of PURPLE, regression on replay transitions |
//! | [`diagnostics`] | exact per-sample Jacobians: `G`, `\|d mu/ds\|`, `H`; soft C-validity |
//! | [`ppo`] | PPO (clipped surrogate, GAE) with a Gaussian policy around an actor: on-policy GAIL's optimiser |
//! | [`purple`] | the model-based reward preconditioner `kappa`, running `sigma_on` |
//! | [`bound`] | the paper's bound on `\|grad Q\|` (Theorem 2, Corollary 1) and a corrected one |
//! | [`red`] | the RED baseline: random target, predictor on expert pairs, reward |
//!
//! Numerics: every network works in f32 (training) or f64 (the finite-difference tests).
//!
//! Threads: the fused kernels run single-threaded by default ([`ops::set_num_threads`]);
//! with 2, a helper thread ([`pool`]) takes half of each layer (one critic, or half of the
//! rows), with the same results bit for bit. The critic and actor steps skip candle's
//! autograd (the tape-free passes of [`ops`]); candle's autograd remains the reference they
//! are tested against, and the path off the CPU. candle's own matmul (the discriminator's
//! input-gradient chain) follows `RAYON_NUM_THREADS`. Binaries should use mimalloc as the
//! global allocator (the bench does; every executable gets it from
//! `liayn_ros::executable_allocator!`).
//!
//! Performance: `cargo bench -p liayn_core --bench iteration` times one iteration (batch 256,
//! Hopper sizes) at 1 and 2 threads against PyTorch in the same run (docs/benchmarks.md); see
//! the bench's `LIAYN_BREAKDOWN=1` for the pieces.

// Validation writes `!(x > 0.0)` on purpose: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod absorbing;
pub mod actor;
pub mod agent;
pub mod bound;
pub mod critic;
pub mod diagnostics;
pub mod discriminator;
pub mod error;
pub mod forward_model;
pub mod logistic;
pub mod nets;
pub mod noise;
pub mod normalizer;
pub mod ops;
pub mod optim;
pub mod penalty;
pub mod pool;
pub mod ppo;
pub mod purple;
pub mod red;
pub mod replay;
pub mod reward;
#[cfg(test)]
pub(crate) mod testutil;

pub use error::{Error, Result};
