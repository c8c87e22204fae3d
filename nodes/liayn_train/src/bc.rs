//! Behaviour cloning (`mode: bc`), the baseline every imitation result is read against: the
//! same actor network (its hidden sizes, tanh into the action bounds), the same observation
//! normaliser and the same demonstrations as SAM (the first `demos.num`, subsampled with
//! `demos.subsample` and `demos.seed` as SAM's are), regressed by mean squared error on the
//! expert's actions, with no environment interaction.
//!
//! The last `bc.holdout` demonstrations are held out whole (every step, not subsampled);
//! every `bc.validate_every` gradient steps the held-out loss is measured and the clean
//! actor evaluated with the trainer's protocol (`eval.episodes` episodes, evaluation `k` of
//! seed `seed`: the same episodes as SAM's k-th evaluation). Training stops after
//! `bc.patience` validations without a lower held-out loss, or at `bc.max_steps`; the policy
//! kept is the one of the lowest held-out loss, and its evaluation is the result.
//!
//! A run directory gets `params.yaml`, `bc.csv` (a row per validation), `eval.csv` (the
//! card's columns: `env_steps` is 0, behaviour cloning takes none) and `best_policy/` (a
//! policy file for `liayn deploy`, `liayn evaluate`, `export-policy --format onnx`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use liayn_core::nets::{ActionBounds, Actor};
use liayn_core::optim::{Adam, AdamConfig};
use liayn_env::Env;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::TrainConfig;
use crate::demos::{configured_source, kept_steps, mean_std, DemoTrajectory};
use crate::metrics::{CsvLog, Keep};
use crate::error::Result;
use crate::policy::{Policy, Provenance};
use crate::trainer::run_evaluation;
use crate::worker::{act_clean, ObsNormalizer};

/// Pairs as network inputs (normalised, stored width) and target actions.
struct Pairs {
    inputs: Vec<f32>,
    actions: Vec<f32>,
    rows: usize,
}

/// What a behaviour-cloning run ended with.
#[derive(Debug, Clone, PartialEq)]
pub struct BcSummary {
    /// Gradient steps taken.
    pub steps: u64,
    /// The step whose actor is kept (the lowest held-out loss).
    pub best_step: u64,
    pub best_validation_loss: f64,
    /// The kept actor's evaluation: mean and std of the return.
    pub return_mean: f64,
    pub return_std: f64,
    pub policy: PathBuf,
}

/// Trains behaviour cloning as `cfg` says into `run_dir` (which must not hold a BC run);
/// `log` prints a line per validation to stderr.
pub fn run(cfg: &TrainConfig, run_dir: &Path, log: bool) -> Result<BcSummary> {
    crate::run::begin_fresh_run(cfg, run_dir, "bc.csv", ("bc", "behaviour-cloning"))?;
    let mut source = configured_source(cfg)?;
    let trajectories = source.trajectories(cfg.demo_count)?;
    let (train, held_out) = trajectories.split_at(cfg.demo_count - cfg.bc_holdout);
    let mut eval_env = Env::new(&cfg.env, cfg.seed)?;
    let spec = *eval_env.spec();
    let mut norm = ObsNormalizer::new(spec.obs_dim, cfg.normalize_obs, cfg.absorbing);
    let subsampled = subsample(train, cfg);
    let states: Vec<f32> = subsampled.iter().flat_map(|(s, _)| s.iter().map(|&x| x as f32)).collect();
    norm.update(&states)?;
    let training = pairs_of(&subsampled, &norm);
    let all_held_out: Vec<(&[f64], &[f64])> = held_out
        .iter()
        .flat_map(|t| t.obs.iter().zip(&t.actions).map(|(s, a)| (s.as_slice(), a.as_slice())))
        .collect();
    let validation = pairs_of(&all_held_out, &norm);
    let say = |line: String| {
        if log {
            eprintln!("{line}");
        }
    };
    say(format!(
        "liayn_train: behaviour cloning on {} from {} ({} training pairs of {} demonstrations, {} held-out steps), seed {}, run dir {}",
        cfg.env,
        source.describe(),
        training.rows,
        train.len(),
        validation.rows,
        cfg.seed,
        run_dir.display()
    ));

    let mut init_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let bounds = ActionBounds {
        low: eval_env.action_low().to_vec(),
        high: eval_env.action_high().to_vec(),
    };
    let actor = Actor::new(norm.width(), bounds, cfg.actor_hidden.clone(), DType::F32, &Device::Cpu, &mut init_rng)?;
    let mut opt = Adam::new(actor.params(), AdamConfig::with_lr(cfg.bc_lr))?;
    let best = actor.mlp().deep_copy()?;
    let mut batch_rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(7));
    let mut log = BcLog::create(run_dir)?;
    let started = Instant::now();
    let (mut best_loss, mut best_step, mut since_best, mut best_eval) = (f64::INFINITY, 0, 0, (f64::NAN, f64::NAN));
    let mut step = 0;
    let mut validations = 0u64;
    while step < cfg.bc_max_steps && since_best < cfg.bc_patience {
        let mut train_loss = 0.0;
        for _ in 0..cfg.bc_validate_every.min(cfg.bc_max_steps - step) {
            train_loss = gradient_step(&actor, &mut opt, &training, cfg.bc_batch_size, &mut batch_rng)?;
            step += 1;
        }
        let validation_loss = mse(&actor, &validation)?;
        let (returns, lengths) =
            run_evaluation(&mut eval_env, cfg.seed, validations, cfg.eval_episodes, |s, _| act_clean(&actor, norm.input(s)))?;
        validations += 1;
        let (return_mean, return_std) = mean_std(&returns);
        let length_mean = lengths.iter().map(|&l| f64::from(l)).sum::<f64>() / lengths.len() as f64;
        if validation_loss < best_loss {
            (best_loss, best_step, since_best, best_eval) = (validation_loss, step, 0, (return_mean, return_std));
            best.params().copy_from(actor.params())?;
        } else {
            since_best += 1;
        }
        let wall = started.elapsed().as_secs_f64();
        log.row(step, wall, train_loss, validation_loss, return_mean, return_std, length_mean)?;
        say(format!(
            "bc step {step:>6} | train loss {train_loss:.5} | held-out loss {validation_loss:.5} | eval return {return_mean:>9.2} +- {return_std:>7.2} (len {length_mean:.1}) | {wall:.0} s"
        ));
    }
    actor.params().copy_from(best.params())?;
    let policy = Policy {
        env: cfg.env.clone(),
        actor,
        norm,
        provenance: Provenance {
            source: format!("behaviour cloning, {} step {best_step}", run_dir.display()),
            env_steps: 0,
            eval_return: Some(best_eval),
        },
    };
    let policy_file = policy.export(&run_dir.join("best_policy"))?;
    let summary = BcSummary {
        steps: step,
        best_step,
        best_validation_loss: best_loss,
        return_mean: best_eval.0,
        return_std: best_eval.1,
        policy: policy_file,
    };
    say(format!(
        "liayn_train: behaviour cloning done: {step} steps; kept step {best_step} (held-out loss {best_loss:.5}), eval return {:.2} +- {:.2}; policy {}",
        summary.return_mean,
        summary.return_std,
        summary.policy.display()
    ));
    Ok(summary)
}

/// The training trajectories' steps as SAM's demonstrations keep them (temporal dropout).
fn subsample<'t>(trajectories: &'t [DemoTrajectory], cfg: &TrainConfig) -> Vec<(&'t [f64], &'t [f64])> {
    trajectories
        .iter()
        .enumerate()
        .flat_map(|(j, t)| {
            kept_steps(cfg.demo_seed, j, t.obs.len(), cfg.demo_subsample)
                .map(move |i| (t.obs[i].as_slice(), t.actions[i].as_slice()))
        })
        .collect()
}

fn pairs_of(steps: &[(&[f64], &[f64])], norm: &ObsNormalizer) -> Pairs {
    let mut inputs = Vec::new();
    let mut actions = Vec::new();
    for (s, a) in steps {
        inputs.extend(norm.input(s));
        actions.extend(a.iter().map(|&x| x as f32));
    }
    Pairs {
        inputs,
        actions,
        rows: steps.len(),
    }
}

fn tensors(pairs: &Pairs, rows: &[usize]) -> Result<(Tensor, Tensor)> {
    let (w, m) = (pairs.inputs.len() / pairs.rows.max(1), pairs.actions.len() / pairs.rows.max(1));
    let x: Vec<f32> = rows.iter().flat_map(|&i| pairs.inputs[i * w..(i + 1) * w].iter().copied()).collect();
    let y: Vec<f32> = rows.iter().flat_map(|&i| pairs.actions[i * m..(i + 1) * m].iter().copied()).collect();
    Ok((Tensor::from_vec(x, (rows.len(), w), &Device::Cpu)?, Tensor::from_vec(y, (rows.len(), m), &Device::Cpu)?))
}

/// `mean ||mu(s) - a||^2 / m`, the loss BC minimises.
fn loss(actor: &Actor, x: &Tensor, y: &Tensor) -> Result<Tensor> {
    Ok((actor.forward(x)? - y)?.sqr()?.mean_all()?)
}

/// One Adam step on a minibatch drawn with replacement; returns its loss.
fn gradient_step(actor: &Actor, opt: &mut Adam, pairs: &Pairs, batch: usize, rng: &mut ChaCha8Rng) -> Result<f64> {
    let rows: Vec<usize> = (0..batch).map(|_| rng.random_range(0..pairs.rows)).collect();
    let (x, y) = tensors(pairs, &rows)?;
    let l = loss(actor, &x, &y)?;
    opt.step(&l.backward()?)?;
    Ok(l.to_dtype(DType::F64)?.to_scalar::<f64>()?)
}

/// The loss over every pair (no gradient).
fn mse(actor: &Actor, pairs: &Pairs) -> Result<f64> {
    if pairs.rows == 0 {
        return Ok(f64::NAN);
    }
    let all: Vec<usize> = (0..pairs.rows).collect();
    let (x, y) = tensors(pairs, &all)?;
    let pred = actor.forward_frozen(&x)?;
    Ok((pred - y)?.sqr()?.mean_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?)
}

/// The columns of `bc.csv`, a row per validation.
const BC_COLUMNS: &[&str] = &[
    "step",
    "wall_clock_s",
    "train_loss",
    "validation_loss",
    "eval_return_mean",
    "eval_return_std",
    "eval_length_mean",
];

/// The columns of a BC run's `eval.csv`, the card's format (env steps are 0: BC takes none).
const BC_EVAL_COLUMNS: &[&str] = &[
    "env_steps",
    "wall_clock_s",
    "eval_return_mean",
    "eval_return_std",
    "eval_length_mean",
];

/// `bc.csv` and the card-format `eval.csv`, a row per validation.
struct BcLog {
    bc: CsvLog,
    eval: CsvLog,
}

impl BcLog {
    fn create(dir: &Path) -> Result<Self> {
        let open = |name: &str, columns: &[&str]| CsvLog::open_with(&dir.join(name), columns, columns.len(), Keep::Nothing);
        Ok(BcLog {
            bc: open("bc.csv", BC_COLUMNS)?,
            eval: open("eval.csv", BC_EVAL_COLUMNS)?,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn row(&mut self, step: u64, wall: f64, train: f64, held_out: f64, ret: f64, std: f64, len: f64) -> Result<()> {
        self.bc.write(&[step as f64, wall, train, held_out, ret, std, len])?;
        self.eval.write(&[0.0, wall, ret, std, len])
    }
}
