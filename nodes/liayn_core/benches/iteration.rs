//! One training iteration of SAM at batch 256 with Hopper's sizes (11 state dims, 3 action
//! dims), timed: 1 discriminator step (expert + replay batches, WGAN-GP), 1 critic step
//! (n-step TD3 target), and the actor step with Polyak targets every 2nd iteration. Also
//! times the sampling-time reward of a full n-step batch (256 x 10 rows through D).
//!
//! `cargo bench -p liayn_core --bench iteration` (release). Threads: the fused kernels use
//! `LIAYN_THREADS` (default 1) and candle's own matmul `RAYON_NUM_THREADS` (set to 1 here
//! unless given).

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use liayn_core::agent::{AgentConfig, Td3Agent};
use liayn_core::critic::NStepBatch;
use liayn_core::discriminator::DiscriminatorLearner;
use liayn_core::nets::{ActionBounds, Actor, Discriminator, DiscriminatorConfig, TwinCritic};
use liayn_core::reward::RewardForm;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

const BATCH: usize = 256;
const OBS: usize = 11;
const ACT: usize = 3;

fn randn(shape: &[usize], rng: &mut rand_chacha::ChaCha8Rng) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| Distribution::<f32>::sample(&StandardNormal, rng)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (mean, v[v.len() / 2], v[v.len() * 9 / 10])
}

fn main() -> liayn_core::Result<()> {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let threads = std::env::var("LIAYN_THREADS").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    liayn_core::ops::set_num_threads(threads);
    let iters: usize = std::env::var("LIAYN_BENCH_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(300);

    let dev = Device::Cpu;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let actor = Actor::new(OBS, ActionBounds::symmetric(ACT, 1.0), vec![300, 200], DType::F32, &dev, &mut rng)?;
    let critic = TwinCritic::new(OBS, ACT, vec![400, 300], DType::F32, &dev, &mut rng)?;
    let mut agent = Td3Agent::new(actor, critic, AgentConfig::default())?;
    let d = Discriminator::new(DiscriminatorConfig::paper(OBS + ACT), DType::F32, &dev, &mut rng)?;
    let mut disc = DiscriminatorLearner::new(d, 5e-4, Default::default(), Default::default(), OBS)?;

    let expert = randn(&[BATCH, OBS + ACT], &mut rng);
    let agent_x = randn(&[BATCH, OBS + ACT], &mut rng);
    let batch = NStepBatch {
        obs: randn(&[BATCH, OBS], &mut rng),
        action: randn(&[BATCH, ACT], &mut rng).clamp(-1.0, 1.0)?,
        returns: randn(&[BATCH], &mut rng),
        bootstrap_obs: randn(&[BATCH, OBS], &mut rng),
        discount: Tensor::full(0.99f32.powi(10), BATCH, &dev)?,
    };
    let window = randn(&[BATCH * 10, OBS + ACT], &mut rng);

    let (mut t_d, mut t_agent, mut t_total, mut t_reward) = (vec![], vec![], vec![], vec![]);
    for i in 0..iters + 30 {
        let t0 = Instant::now();
        disc.update(&expert, &agent_x, &mut rng)?;
        let t1 = Instant::now();
        agent.update(&batch, None, &mut rng)?;
        let t2 = Instant::now();
        let r = disc.reward(&window, RewardForm::Minimax)?;
        std::hint::black_box(r);
        let t3 = Instant::now();
        if i >= 30 {
            t_d.push((t1 - t0).as_secs_f64() * 1e3);
            t_agent.push((t2 - t1).as_secs_f64() * 1e3);
            t_total.push((t2 - t0).as_secs_f64() * 1e3);
            t_reward.push((t3 - t2).as_secs_f64() * 1e3);
        }
    }
    println!("liayn_core iteration bench: batch {BATCH}, obs {OBS}, act {ACT}, {iters} iterations, fused-kernel threads {threads}");
    for (name, v) in [
        ("D step (WGAN-GP)", t_d),
        ("agent step (critic + actor/2)", t_agent),
        ("iteration (D + agent)", t_total),
        ("reward of 2560 rows", t_reward),
    ] {
        let (mean, med, p90) = stats(v);
        println!("{name:32} mean {mean:7.3} ms   median {med:7.3} ms   p90 {p90:7.3} ms");
    }
    Ok(())
}
