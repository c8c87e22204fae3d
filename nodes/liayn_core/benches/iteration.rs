//! One training iteration of SAM at batch 256 with Hopper's sizes (11 state dims, 3 action
//! dims), timed: 1 discriminator step (expert + replay batches, WGAN-GP), 1 critic step
//! (n-step TD3 target), and the actor step with Polyak targets every 2nd iteration. Also
//! times the sampling-time reward of a full n-step batch (256 x 10 rows through D).
//!
//! `cargo bench -p liayn_core --bench iteration` (release). Threads: everything is timed
//! with 1 and with 2 kernel threads (`LIAYN_THREADS=N`: N only); candle's own matmul follows
//! `RAYON_NUM_THREADS` (set to 1 here unless given).
//!
//! In the same run it then times the same networks in PyTorch (`iteration_torch.py`, 1 and 2
//! threads) when a Python with torch is found (`LIAYN_TORCH_PYTHON`, else
//! `.venv-bench/bin/python` made by `launch_scripts/bench_setup.sh`), and prints each side's
//! best against the other's, with the ratios.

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
    let v: Vec<f32> = (0..n)
        .map(|_| Distribution::<f32>::sample(&StandardNormal, rng))
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

/// On-CPU time of this thread in ms (Linux: /proc/thread-self/schedstat), so that the
/// figures hold on a machine shared with other work; wall time where unavailable.
struct Clock {
    wall: Instant,
    cpu_ns: Option<u64>,
}

fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

impl Clock {
    fn now() -> Self {
        Clock {
            wall: Instant::now(),
            cpu_ns: thread_cpu_ns(),
        }
    }
    /// `(cpu ms, wall ms)` since `self`.
    fn elapsed(&self) -> (f64, f64) {
        let wall = self.wall.elapsed().as_secs_f64() * 1e3;
        let cpu = match (self.cpu_ns, thread_cpu_ns()) {
            (Some(a), Some(b)) => (b - a) as f64 / 1e6,
            _ => wall,
        };
        (cpu, wall)
    }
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
    // LIAYN_THREADS=N times N kernel threads only; by default both 1 and 2 are timed.
    let thread_counts: Vec<usize> = match std::env::var("LIAYN_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        Some(n) => vec![n],
        None => vec![1, 2],
    };
    liayn_core::ops::set_num_threads(thread_counts[0]);
    let iters: usize = std::env::var("LIAYN_BENCH_ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);

    let dev = Device::Cpu;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let actor = Actor::new(
        OBS,
        ActionBounds::symmetric(ACT, 1.0),
        vec![300, 200],
        DType::F32,
        &dev,
        &mut rng,
    )?;
    let critic = TwinCritic::new(OBS, ACT, vec![400, 300], DType::F32, &dev, &mut rng)?;
    let mut agent = Td3Agent::new(actor, critic, AgentConfig::default())?;
    let d = Discriminator::new(
        DiscriminatorConfig::paper(OBS + ACT),
        DType::F32,
        &dev,
        &mut rng,
    )?;
    let mut disc = DiscriminatorLearner::new(d, 5e-4, Default::default(), Default::default(), OBS)?;

    let expert = randn(&[BATCH, OBS + ACT], &mut rng);
    let agent_x = randn(&[BATCH, OBS + ACT], &mut rng);
    let batch = NStepBatch {
        obs: randn(&[BATCH, OBS], &mut rng),
        action: randn(&[BATCH, ACT], &mut rng).clamp(-1.0, 1.0)?,
        returns: randn(&[BATCH], &mut rng),
        bootstrap_obs: randn(&[BATCH, OBS], &mut rng),
        discount: Tensor::full(0.99f32.powi(10), BATCH, &dev)?,
        bootstrap_absorbing: None,
        actor_rows: None,
    };
    let window = randn(&[BATCH * 10, OBS + ACT], &mut rng);

    if std::env::var_os("LIAYN_D_ONLY").is_some() {
        for _ in 0..iters {
            disc.update(&expert, &agent_x, &mut rng)?;
        }
        return Ok(());
    }
    if std::env::var_os("LIAYN_BREAKDOWN").is_some() {
        breakdown(&mut agent, &batch, &mut rng)?;
        return Ok(());
    }
    // Rounds interleave both sides and both thread counts, and each side keeps its best
    // (lowest) mean per part: on a shared VM the machine's speed drifts by tens of percent
    // within a minute, and interleaving lets neither side draw only the slow minutes.
    let rounds: usize = std::env::var("LIAYN_BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let torch = TorchReference::find();
    let mut ours = Best::default();
    let mut theirs = Best::default();
    for round in 1..=rounds {
        for &threads in &thread_counts {
            let parts = liayn_core::ops::with_num_threads(threads, || {
                time_parts(
                    &mut disc, &mut agent, &expert, &agent_x, &batch, &window, iters, &mut rng,
                )
            })?;
            println!("round {round}/{rounds}: liayn_core, batch {BATCH}, obs {OBS}, act {ACT}, {iters} iterations, kernel threads {threads}");
            println!(
                "(cpu = on-CPU time of the calling thread, in scheduler ticks; wall = elapsed)"
            );
            for (name, cpu, wall, wall_med) in parts {
                let (k, unit) = unit_of(&name);
                println!(
                    "{name:32} cpu mean {:8.3} {unit}   wall mean {:8.3} median {:8.3} {unit}",
                    cpu * k,
                    wall * k,
                    wall_med * k
                );
                ours.offer(&name, wall, threads);
            }
            println!();
        }
        if let Some(torch) = &torch {
            for threads in [1usize, 2] {
                match torch.run(threads, iters) {
                    Ok(text) => {
                        println!("round {round}/{rounds}: {text}");
                        for (name, wall) in parse_torch(&text) {
                            theirs.offer(&name, wall, threads);
                        }
                    }
                    Err(e) => println!("PyTorch reference failed: {e}"),
                }
            }
        }
    }
    if torch.is_none() {
        println!("no PyTorch reference found: run launch_scripts/bench_setup.sh (or set LIAYN_TORCH_PYTHON)");
    }
    println!("best of {rounds} rounds, wall; each side's best thread count:");
    for (name, wall, threads) in &ours.0 {
        let (k, unit) = unit_of(name);
        match theirs.get(name) {
            Some((torch, torch_threads)) => println!(
                "{name:32} liayn {:8.3} {unit} ({threads} thr)   pytorch {:8.3} {unit} ({torch_threads} thr)   speed-up {:5.2}x",
                wall * k,
                torch * k,
                torch / wall
            ),
            None => println!("{name:32} liayn {:8.3} {unit} ({threads} thr)", wall * k),
        }
    }
    Ok(())
}

/// Scale and unit a part is printed in (its times are kept in ms).
fn unit_of(name: &str) -> (f64, &'static str) {
    if name.contains("inference") {
        (1e3, "us")
    } else {
        (1.0, "ms")
    }
}

/// Per part, the lowest wall time seen (ms) and the thread count that gave it.
#[derive(Default)]
struct Best(Vec<(String, f64, usize)>);

impl Best {
    fn offer(&mut self, name: &str, wall: f64, threads: usize) {
        match self.0.iter_mut().find(|(n, ..)| n == name) {
            Some(best) if best.1 <= wall => {}
            Some(best) => *best = (name.to_string(), wall, threads),
            None => self.0.push((name.to_string(), wall, threads)),
        }
    }
    fn get(&self, name: &str) -> Option<(f64, usize)> {
        self.0
            .iter()
            .find(|(n, ..)| n == name)
            .map(|&(_, w, t)| (w, t))
    }
}

/// The PyTorch twin of this bench (`iteration_torch.py`) and the Python that runs it.
struct TorchReference {
    python: String,
}

impl TorchReference {
    fn find() -> Option<Self> {
        let python = std::env::var("LIAYN_TORCH_PYTHON").unwrap_or_else(|_| {
            concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-bench/bin/python").to_string()
        });
        std::path::Path::new(&python)
            .exists()
            .then_some(TorchReference { python })
    }

    /// The script's report at `threads` threads.
    fn run(&self, threads: usize, iters: usize) -> Result<String, String> {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/iteration_torch.py");
        let out = std::process::Command::new(&self.python)
            .args([
                script,
                "--threads",
                &threads.to_string(),
                "--iters",
                &iters.to_string(),
            ])
            .output()
            .map_err(|e| format!("{}: {e}", self.python))?;
        if !out.status.success() {
            return Err(format!(
                "{}: {}",
                self.python,
                String::from_utf8_lossy(&out.stderr)
            ));
        }
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    }
}

/// `(part, wall mean in ms)` from the PyTorch script's lines
/// `"<name>  cpu mean X ms   wall mean Y ms"` (or `us`).
fn parse_torch(text: &str) -> Vec<(String, f64)> {
    text.lines()
        .filter_map(|line| {
            let (name, rest) = line.split_once(" cpu mean ")?;
            let (_, wall) = rest.split_once("wall mean ")?;
            let mut it = wall.split_whitespace();
            let val: f64 = it.next()?.parse().ok()?;
            let scale = if it.next()? == "us" { 1e-3 } else { 1.0 };
            Some((name.trim().to_string(), val * scale))
        })
        .collect()
}

/// One part's timing: name, mean of the on-CPU time, mean and median of the wall time, in
/// ms.
type PartTiming = (String, f64, f64, f64);

/// Times `iters` iterations (after 30 of warm-up) and batch-1 actor inference on the
/// calling thread's kernel-thread setting.
#[allow(clippy::too_many_arguments)]
fn time_parts(
    disc: &mut DiscriminatorLearner,
    agent: &mut Td3Agent,
    expert: &Tensor,
    agent_x: &Tensor,
    batch: &NStepBatch,
    window: &Tensor,
    iters: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> liayn_core::Result<Vec<PartTiming>> {
    let mut t: [Vec<(f64, f64)>; 5] = Default::default();
    for i in 0..iters + 30 {
        let c0 = Clock::now();
        disc.update(expert, agent_x, rng)?;
        let d = c0.elapsed();
        let c1 = Clock::now();
        agent.update(batch, None, rng)?;
        let a = c1.elapsed();
        let c2 = Clock::now();
        let r = disc.reward(window, RewardForm::Minimax)?;
        std::hint::black_box(r);
        let rw = c2.elapsed();
        if i >= 30 {
            t[0].push(d);
            t[1].push(a);
            t[2].push((d.0 + a.0, d.1 + a.1));
            t[3].push(rw);
        }
    }
    // Batch-1 actor inference, the acting path of a rollout worker.
    let s1 = randn(&[1, OBS], rng);
    for i in 0..3000 {
        let c = Clock::now();
        std::hint::black_box(agent.actor.forward_frozen(&s1)?);
        if i >= 500 {
            t[4].push(c.elapsed());
        }
    }
    let names = [
        "D step (WGAN-GP)",
        "agent step (critic + actor/2)",
        "iteration (D + agent)",
        "reward of 2560 rows",
        "actor inference (batch 1)",
    ];
    Ok(names
        .iter()
        .zip(t)
        .map(|(name, v)| {
            let (cpu, _, _) = stats(v.iter().map(|x| x.0).collect());
            let (wall, wall_med, _) = stats(v.iter().map(|x| x.1).collect());
            (name.to_string(), cpu, wall, wall_med)
        })
        .collect())
}

/// Times the pieces of the agent step, one at a time (`LIAYN_BREAKDOWN=1`).
fn breakdown(
    agent: &mut Td3Agent,
    batch: &NStepBatch,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> liayn_core::Result<()> {
    use liayn_core::critic::{critic_loss, td_target, CriticConfig};
    let cfg = CriticConfig::default();
    let n = std::env::var("LIAYN_BENCH_ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let only = std::env::var("LIAYN_BREAKDOWN").unwrap_or_default();
    let time =
        |name: &str, f: &mut dyn FnMut() -> liayn_core::Result<()>| -> liayn_core::Result<()> {
            if only.len() > 1 && !name.starts_with(only.as_str()) {
                return Ok(());
            }
            for _ in 0..20 {
                f()?;
            }
            let mut v = Vec::new();
            for _ in 0..n {
                let c = Clock::now();
                f()?;
                v.push(c.elapsed());
            }
            let (cpu, cpu_med, _) = stats(v.iter().map(|x| x.0).collect());
            let (wall, _, _) = stats(v.iter().map(|x| x.1).collect());
            let _ = cpu_med; // schedstat ticks are coarse: only the mean is meaningful
            println!("{name:36} cpu mean {cpu:7.3} ms   wall mean {wall:7.3} ms");
            Ok(())
        };
    let a = randn(&[256, 400], rng);
    let w = randn(&[400, 300], rng);
    let wt = randn(&[300, 400], rng).t()?;
    time("raw matmul 256x400x300 (61 MFLOP)", &mut || {
        a.matmul(&w).map(drop).map_err(Into::into)
    })?;
    time("raw matmul, transposed rhs", &mut || {
        a.matmul(&wt).map(drop).map_err(Into::into)
    })?;
    let dh = randn(&[256, 300], rng);
    let dht = randn(&[300, 256], rng);
    let xin = randn(&[256, 400], rng);
    time("raw dW: dh^T (strided) x", &mut || {
        dh.t()?.matmul(&xin).map(drop).map_err(Into::into)
    })?;
    time("raw dW: dh^T (contiguous) x", &mut || {
        dht.matmul(&xin).map(drop).map_err(Into::into)
    })?;
    let w300 = randn(&[300, 400], rng);
    time("raw dx: dh W", &mut || {
        dh.matmul(&w300).map(drop).map_err(Into::into)
    })?;
    let a14 = randn(&[256, 14], rng);
    let w14 = randn(&[400, 14], rng).t()?;
    time("raw matmul 256x14x400 (2.9 MFLOP)", &mut || {
        a14.matmul(&w14).map(drop).map_err(Into::into)
    })?;
    let a300 = randn(&[256, 300], rng);
    let w1 = randn(&[1, 300], rng).t()?;
    time("raw matmul 256x300x1", &mut || {
        a300.matmul(&w1).map(drop).map_err(Into::into)
    })?;
    let y = td_target(batch, &agent.actor_target, &agent.critic_target, &cfg, rng)?;
    time("td target", &mut || {
        td_target(
            batch,
            &agent.actor_target,
            &agent.critic_target,
            &cfg,
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .map(drop)
    })?;
    time("target actor forward", &mut || {
        agent.actor_target.forward_frozen(&batch.bootstrap_obs).map(drop)
    })?;
    time("target critic forward", &mut || {
        agent
            .critic_target
            .forward_frozen(&batch.bootstrap_obs, &batch.action)
            .map(drop)
    })?;
    time("critic forward (2 members)", &mut || {
        agent.critic.forward(&batch.obs, &batch.action).map(drop)
    })?;
    time("critic loss fwd+bwd (autograd)", &mut || {
        critic_loss(&agent.critic, batch, &y, &cfg)?
            .0
            .backward()
            .map(drop)
            .map_err(Into::into)
    })?;
    let g = critic_loss(&agent.critic, batch, &y, &cfg)?.0.backward()?;
    let mut opt = liayn_core::optim::Adam::new(
        agent.critic.params(),
        liayn_core::optim::AdamConfig::with_lr(1e-9),
    )?;
    time("adam step on the critic", &mut || opt.step(&g))?;
    let (t, o) = (
        agent.critic_target.params().clone(),
        agent.critic.params().clone(),
    );
    time("polyak on the critic", &mut || {
        liayn_core::optim::polyak_update(&t, &o, 1e-9)
    })?;
    time("actor loss fwd+bwd (autograd)", &mut || {
        liayn_core::actor::actor_loss(&agent.actor, &agent.critic, &batch.obs)?
            .backward()
            .map(drop)
            .map_err(Into::into)
    })?;
    time("critic gradients (tape-free)", &mut || {
        liayn_core::critic::critic_gradients(&agent.critic, batch, &y, &cfg).map(drop)
    })?;
    time("policy gradients (tape-free)", &mut || {
        liayn_core::actor::policy_gradients(&agent.actor, &agent.critic, &batch.obs).map(drop)
    })?;
    let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    time("agent update (alone)", &mut || {
        agent.update(batch, None, &mut r2).map(drop)
    })?;
    Ok(())
}
