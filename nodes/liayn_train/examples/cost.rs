//! The cost of the forward model and of PURPLE per iteration of Algorithm 1 at the paper's
//! sizes (Hopper, 16 workers x batch 64, n = 10, the shipped expert bag), measured, not
//! asserted (the numbers depend on the machine and its load):
//!
//! ```sh
//! cargo run --release -p liayn_train --example cost
//! ```
//!
//! An example, not a test: it asserts nothing, and `cargo test` only builds it (so it
//! keeps compiling).
//!
//! Configurations run in interleaved rounds (so a change of load hits all alike); each
//! reports the median seconds per iteration (2 env steps per worker, 2 D steps, 2 agent
//! steps) and the ratio to the run without a forward model.

use std::path::Path;
use std::time::Instant;

use liayn_core::diagnostics::JacobianNorm;
use liayn_core::purple::KappaMode;
use liayn_train::config::{DemoSourceKind, ForwardPreset, Mode, TrainConfig};
use liayn_train::Trainer;

// The allocator of the executables, so the costs are theirs.
liayn_ros::executable_allocator!();

fn main() {
    forward_model_and_purple_cost_per_iteration();
    println!();
    forward_model_pieces();
}

fn forward_model_and_purple_cost_per_iteration() {
    let bag = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/hopper_expert");
    let base = TrainConfig {
        env: "Hopper".into(),
        mode: Mode::Imitation,
        demo_source: DemoSourceKind::Bag,
        demo_path: bag.display().to_string(),
        replay_capacity: 10_000,
        wall_clock_hours: 0.0,
        checkpoint_every: 0,
        fm_enabled: false,
        ..TrainConfig::default()
    };
    let fm = |hidden: Vec<usize>| TrainConfig {
        fm_enabled: true,
        fm_hidden: hidden,
        ..base.clone()
    };
    let purple = |kappa, norm| TrainConfig {
        purple_enabled: true,
        purple_kappa: kappa,
        diag_jacobian: norm,
        ..fm(vec![100, 100])
    };
    let configs: Vec<(&str, TrainConfig)> = vec![
        ("SAM, no forward model", base.clone()),
        ("+ f_psi 100-100 ReLU", fm(vec![100, 100])),
        (
            "+ f_psi 100-100 LeakyReLU (reference)",
            TrainConfig {
                fm_preset: ForwardPreset::Reference,
                ..fm(vec![100, 100])
            },
        ),
        ("+ f_psi 256-256 ReLU", fm(vec![256, 256])),
        (
            "+ PURPLE per pair, Frobenius (paper)",
            purple(KappaMode::PerPair, JacobianNorm::Frobenius),
        ),
        (
            "+ PURPLE per batch, ||J^T 1|| (reference)",
            purple(KappaMode::BatchScalar, JacobianNorm::SumProxy),
        ),
        (
            "+ PURPLE per pair, Frobenius, f_psi 256-256",
            TrainConfig {
                fm_hidden: vec![256, 256],
                ..purple(KappaMode::PerPair, JacobianNorm::Frobenius)
            },
        ),
    ];
    let rounds: usize = std::env::var("COST_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let per_round = 4;
    let mut trainers: Vec<Trainer> = configs
        .iter()
        .map(|(_, c)| Trainer::from_config(c.clone()).unwrap())
        .collect();
    // Warm up: a replay with full n-step windows, the allocator and caches.
    for t in &mut trainers {
        for _ in 0..20 {
            t.run_iteration().unwrap();
        }
    }
    let mut times = vec![Vec::new(); trainers.len()];
    for _ in 0..rounds {
        for (t, v) in trainers.iter_mut().zip(&mut times) {
            let start = Instant::now();
            for _ in 0..per_round {
                t.run_iteration().unwrap();
            }
            v.push(start.elapsed().as_secs_f64() / per_round as f64);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let meds: Vec<f64> = times.iter_mut().map(median).collect();
    println!("| configuration | s / iteration (median of {rounds} x {per_round}) | vs SAM |");
    println!("|---|---|---|");
    for ((name, _), m) in configs.iter().zip(&meds) {
        println!("| {name} | {m:.4} | {:.3} |", m / meds[0]);
    }
}

/// The pieces alone: one forward-model step on the pooled agent batch (1024 rows), and `G`
/// on the rows of one agent step's n-step windows (16 x 64 x 10), Hopper sizes (n = 12 with
/// the absorbing flag, m = 3).
fn forward_model_pieces() {
    use candle_core::{DType, Device, Tensor};
    use liayn_core::diagnostics::forward_model_jacobian_norms;
    use liayn_core::forward_model::ForwardModel;
    use liayn_core::forward_model::ForwardModelLearner;
    use rand::{Rng, SeedableRng};
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut randn = |rows: usize, cols: usize| {
        let v: Vec<f32> = (0..rows * cols)
            .map(|_| r.random::<f32>() * 2.0 - 1.0)
            .collect();
        Tensor::from_vec(v, (rows, cols), &Device::Cpu).unwrap()
    };
    let (s, a, sn) = (randn(1024, 12), randn(1024, 3), randn(1024, 12));
    let (ws, wa) = (randn(10240, 12), randn(10240, 3));
    println!("| f_psi | regression step, 1024 rows | G Frobenius, 10240 rows | G ||J^T 1||, 10240 rows |");
    println!("|---|---|---|---|");
    for hidden in [vec![100, 100], vec![256, 256]] {
        let cfg = TrainConfig {
            fm_hidden: hidden.clone(),
            ..TrainConfig::default()
        };
        let fm = ForwardModel::new(
            cfg.forward_model_config(12, 3),
            DType::F32,
            &Device::Cpu,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let mut l = ForwardModelLearner::new(fm).unwrap();
        let time = |f: &mut dyn FnMut()| {
            f();
            let mut v: Vec<f64> = (0..7)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect();
            v.sort_by(f64::total_cmp);
            v[3] * 1e3
        };
        let step = time(&mut || {
            l.update(&s, &a, &sn, None).unwrap();
        });
        let frob = time(&mut || {
            forward_model_jacobian_norms(&l.model, &ws, &wa, None, JacobianNorm::Frobenius)
                .unwrap();
        });
        let proxy = time(&mut || {
            forward_model_jacobian_norms(&l.model, &ws, &wa, None, JacobianNorm::SumProxy).unwrap();
        });
        println!("| {hidden:?} | {step:.2} ms | {frob:.1} ms | {proxy:.1} ms |");
    }
}
