//! liayn_train: the single-process trainer of liayn, Algorithm 1 of the paper (SAM) with
//! `W` rollout workers in one process, and TD3 on the task reward (the experts).
//!
//! | module | what |
//! |---|---|
//! | [`config`] | [`TrainConfig`]: every hyper-parameter and ablation switch, paper defaults, ROS 2 params YAML |
//! | [`worker`] | a rollout worker: env, seeds, exploration noise, replay |
//! | [`demos`] | demonstration sources, temporal dropout, absorbing wrapping of expert pairs |
//! | [`trainer`] | the state of a run, composed of its parts, and one iteration of Algorithm 1 (D steps, agent steps) |
//! | [`progress`] | where a run stands: iterations, env steps, evaluations, the warm-up, the next checkpoint |
//! | [`evaluation`] | the evaluation protocol and the record of a run's evaluations |
//! | [`run`] | a run: the iterations to the budget, evaluations, checkpoints, progress, live settings |
//! | [`bc`] | behaviour cloning (`mode: bc`), the baseline: the same actor, normaliser and demonstrations |
//! | [`gail`] | on-policy GAIL (`mode: gail`), the paper's on-policy baseline: PPO on the same discriminator's reward |
//! | [`checkpoint`] | exact checkpoints of a run's whole state, composed of what each part saves (`state`), resume |
//! | [`tensor_files`] | safetensors files read back checked, the checkpoint directory and its manifest |
//! | [`policy`] | trained policies: the actor and normaliser, exported and loaded |
//! | [`onnx`] | a policy as an ONNX model |
//! | [`robustness`] | a policy's return under model error: one quantity perturbed at a time |
//! | [`provenance`] | `hosts.log`: what ran each start of a run (CPU, SIMD, MuJoCo, threads) |
//! | [`metrics`] | the metrics CSV, the learning-curve PNG |
//! | [`diagnostics`] | the Lipschitz diagnostics of an evaluation (C-validity, G, M, H, the bound), the `LipschitzDiagnostics` message |
//! | [`cli`] | `liayn train`'s command line |
//! | [`error`] | the crate's error type |
//!
//! ```no_run
//! # fn main() -> liayn_train::Result<()> {
//! use liayn_train::{train, RunOptions, TrainConfig};
//! let cfg = TrainConfig::from_file("params/td3_expert_idp.yaml".as_ref())?;
//! let summary = train(cfg, &RunOptions { run_dir: "runs/td3_idp".into(), progress: true, log: true })?;
//! println!("best return {}", summary.best_eval_return);
//! # Ok(())
//! # }
//! ```

// `!(x > 0.0)` rejects NaN too, on purpose; ParamError is large but met once, at start-up.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::result_large_err)]

pub mod bc;
pub mod gail;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod demos;
pub mod diagnostics;
pub mod error;
pub mod evaluation;
pub mod metrics;
pub mod onnx;
pub mod policy;
pub mod progress;
pub mod provenance;
pub mod robustness;
pub mod run;
mod state;
pub mod tensor_files;
pub mod trainer;
pub mod worker;

pub use config::TrainConfig;
pub use error::{Result, TrainError};
pub use run::{LiveSettings, NoObserver, Observer, RunOptions, Summary};
pub use trainer::{EvalResult, Trainer};

/// Trains a fresh run with `cfg` into `opts.run_dir` (Algorithm 1, or TD3 with
/// `mode: task_reward`).
pub fn train(cfg: TrainConfig, opts: &RunOptions) -> Result<Summary> {
    Trainer::from_config(cfg)?.run(opts)
}

/// Resumes the run of checkpoint `path` (a checkpoint dir, or a run dir: its latest
/// checkpoint) into its own run directory, optionally with a new `total_env_steps`.
pub fn resume(
    path: &std::path::Path,
    total_env_steps: Option<u64>,
    progress: bool,
    log: bool,
) -> Result<Summary> {
    resume_observed(path, total_env_steps, progress, log, &mut NoObserver)
}

/// [`resume`] with an [`Observer`] of the evaluations.
pub fn resume_observed(
    path: &std::path::Path,
    total_env_steps: Option<u64>,
    progress: bool,
    log: bool,
    observer: &mut dyn Observer,
) -> Result<Summary> {
    let adjust = |c: &mut TrainConfig| {
        if let Some(n) = total_env_steps {
            c.total_env_steps = n;
        }
    };
    resume_with(path, adjust, progress, log, observer)
}

/// [`resume_observed`] with the saved configuration changed by `adjust` before the run goes
/// on (the keys [`config::RESUME_MAY_CHANGE`] names, as [`TrainConfig::resumed`] gives them).
pub fn resume_with(
    path: &std::path::Path,
    adjust: impl Fn(&mut TrainConfig),
    progress: bool,
    log: bool,
    observer: &mut dyn Observer,
) -> Result<Summary> {
    let (mut trainer, ckpt) = checkpoint::load_newest_intact(path, adjust)?;
    let run_dir = checkpoint::run_dir_of(&ckpt).ok_or_else(|| TrainError::Checkpoint {
        path: ckpt.clone(),
        problem: "not inside a run directory (run/checkpoints/step_x)".into(),
    })?;
    checkpoint::check_room_for_a_checkpoint(&run_dir, &ckpt)?;
    // A node-suite run (`liayn graph`) keeps eval.csv, not metrics.csv: its learner resumes it.
    if !run_dir.join("metrics.csv").exists() && run_dir.join("eval.csv").exists() {
        return Err(TrainError::Checkpoint {
            path: run_dir.clone(),
            problem: format!(
                "a node-suite run (eval.csv, no metrics.csv); resume it with \
                 `liayn graph --resume --run-dir {}`",
                run_dir.display()
            ),
        });
    }
    trainer.run_observed(
        &RunOptions {
            run_dir,
            progress,
            log,
        },
        observer,
    )
}
