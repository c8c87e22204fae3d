//! Timing of the G/H diagnostics at batch 256 with Hopper's sizes (11 state dims + the
//! absorbing flag, 3 action dims), f32, one thread:
//! `cargo test --release -p liayn_core --bench diagnostics -- --nocapture` (under `cargo bench`
//! libtest skips `#[test]`s).
//!
//! A libtest target (no `[[bench]]` entry needed): the timing is one `#[test]` that prints
//! median milliseconds; it asserts only that every value is finite.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use liayn_core::diagnostics::{
    actor_jacobian_norms, diagnose, forward_model_jacobian_norms, h_values, DiagnosticsConfig,
    JacobianNorm,
};
use liayn_core::forward_model::{ForwardModel, ForwardModelConfig};
use liayn_core::nets::{ActionBounds, Actor, Discriminator, DiscriminatorConfig};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

const BATCH: usize = 256;
const OBS: usize = 12;
const ACT: usize = 3;

fn randn(shape: &[usize], rng: &mut rand_chacha::ChaCha8Rng) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| Distribution::<f32>::sample(&StandardNormal, rng))
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[reps / 2]
}

#[test]
fn g_and_h_at_batch_256() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let dev = Device::Cpu;
    let actor = Actor::new(
        OBS,
        ActionBounds::symmetric(ACT, 1.0),
        vec![300, 200],
        DType::F32,
        &dev,
        &mut r,
    )
    .unwrap();
    let mut d = Discriminator::new(DiscriminatorConfig::paper(OBS + ACT), DType::F32, &dev, &mut r)
        .unwrap();
    let w = d.weights(false).unwrap();
    let s = randn(&[BATCH, OBS], &mut r);
    let a = randn(&[BATCH, ACT], &mut r);
    for (name, cfg) in [
        ("256-256 ReLU", ForwardModelConfig::paper(OBS, ACT)),
        ("100-100 LeakyReLU", ForwardModelConfig::reference(OBS, ACT)),
    ] {
        let fm = ForwardModel::new(cfg, DType::F32, &dev, &mut r).unwrap();
        for norm in [JacobianNorm::Frobenius, JacobianNorm::SumProxy] {
            let mut g = Vec::new();
            let ms = median_ms(21, || {
                g = forward_model_jacobian_norms(&fm, &s, &a, None, norm).unwrap();
            });
            assert!(g.iter().all(|v| v.is_finite()));
            println!("G {name} {norm:?}: {ms:.3} ms");
        }
        let ms = median_ms(11, || {
            let cfg = DiagnosticsConfig::default();
            let dg = diagnose(&cfg, &actor, &w, Some(&fm), &s, None).unwrap();
            assert!(dg.h.unwrap().max.is_finite());
        });
        println!("all diagnostics ({name} forward model): {ms:.3} ms");
    }
    for norm in [JacobianNorm::Frobenius, JacobianNorm::SumProxy] {
        let mut m = Vec::new();
        let ms = median_ms(21, || {
            m = actor_jacobian_norms(&actor, &s, None, norm).unwrap().0;
        });
        println!("||d mu/ds|| 300-200 LN {norm:?}: {ms:.3} ms");
        let h = h_values(0.99, &m, &m);
        assert!(h.iter().all(|v| v.is_finite()));
    }
}
