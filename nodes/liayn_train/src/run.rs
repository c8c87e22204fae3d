//! A run: Algorithm 1's iterations ([`Trainer::run_iteration`]) driven to the budget, with
//! what makes them a run rather than a loop: an evaluation every `eval.every` iterations
//! (a row of `metrics.csv`, the learning curve, the best policy so far), checkpoints every
//! `checkpoint.every_env_steps` and at the end, the progress bar and log lines, the live
//! settings an [`Observer`] may change, and a pause.
//!
//! The iteration itself, the evaluation and the state live in [`crate::trainer`]; the
//! checkpoint format in [`crate::checkpoint`]. This module is the only one that uses both.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::config::Mode;
use crate::error::{io_err, Result};
use crate::metrics::{plot_curve, read_curve, CsvLog};
use crate::trainer::{EvalResult, Trainer};

/// Begins a fresh run of a mode without checkpoints (behaviour cloning, on-policy GAIL) in
/// `run_dir`: refused where `marker` (its CSV) is there already, a run of `what`; else the
/// directory made, `params.yaml` written and the host recorded (as `liayn <mode>, fresh`).
pub(crate) fn begin_fresh_run(
    cfg: &crate::config::TrainConfig,
    run_dir: &Path,
    marker: &str,
    (mode, what): (&str, &str),
) -> Result<PathBuf> {
    let marker = run_dir.join(marker);
    if marker.exists() {
        return Err(crate::error::TrainError::Config {
            key: "--run-dir",
            problem: format!("{} already holds a {what} run; give another --run-dir", run_dir.display()),
        });
    }
    std::fs::create_dir_all(run_dir).map_err(io_err(run_dir))?;
    std::fs::write(run_dir.join("params.yaml"), cfg.to_yaml()).map_err(io_err(run_dir.join("params.yaml")))?;
    crate::provenance::record_start(run_dir, &format!("liayn {mode}, fresh"))?;
    Ok(marker)
}

/// Told about each evaluation of a run ([`Trainer::run_observed`]); an observer that
/// fails says so itself (logs) and the run goes on.
pub trait Observer {
    /// The run starts (or resumes) into `opts.run_dir`.
    fn started(&mut self, _trainer: &Trainer, _opts: &RunOptions) {}
    fn evaluated(&mut self, trainer: &Trainer, eval: &EvalResult);
    /// The run ended (its last checkpoint is written).
    fn finished(&mut self, _trainer: &Trainer) {}
    /// Asked before each iteration: stop now (a signal, say)? The run then ends as at its
    /// budget: last checkpoint, curve, summary.
    fn should_stop(&self) -> bool {
        false
    }
    /// Asked before each iteration (and every 50 ms while paused) with the settings in
    /// force: change them to change the run from this iteration on (a node's live
    /// parameters, set with `ros2 param set`).
    fn adjust(&mut self, _live: &mut LiveSettings) {}
}

/// The settings of a run that may change while it trains; the trainer applies a change
/// before the next iteration and logs it. A change is saved with the next checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveSettings {
    /// `eval.every`: iterations between evaluations (at least 1).
    pub eval_every: u64,
    /// `checkpoint.every_env_steps` (0: only at the end).
    pub checkpoint_every: u64,
    /// `paused`: no iteration runs (the wall-clock budget does not count the pause).
    pub paused: bool,
}

/// Observes nothing.
pub struct NoObserver;

impl Observer for NoObserver {
    fn evaluated(&mut self, _: &Trainer, _: &EvalResult) {}
}

/// The folder of a run that holds the policy of its best evaluation so far
/// ([`crate::policy`] format), rewritten at each new best.
pub const BEST_POLICY_DIR: &str = "best_policy";

/// How a run talks to a person and where it writes; not part of the algorithm.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The run directory: params.yaml, metrics.csv, learning_curve.png, checkpoints/.
    pub run_dir: PathBuf,
    /// Draw a progress bar (only shown on a terminal).
    pub progress: bool,
    /// Print one line per evaluation.
    pub log: bool,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct Summary {
    pub iterations: u64,
    pub env_steps: u64,
    pub wall_clock_s: f64,
    pub last_eval: Option<EvalResult>,
    pub best_eval_return: f64,
    pub run_dir: PathBuf,
}

impl Trainer {
    /// Takes the evaluation and checkpoint periods of `live` (logging each change); the
    /// next checkpoint is then the first multiple of the new period past this step.
    fn apply_live(&mut self, live: &LiveSettings, say: &dyn Fn(String)) {
        if live.eval_every != self.cfg.eval_every && live.eval_every > 0 {
            say(format!(
                "liayn_train: eval.every {} -> {} (from iteration {})",
                self.cfg.eval_every, live.eval_every, self.progress.iterations()
            ));
            self.cfg.eval_every = live.eval_every;
        }
        if live.checkpoint_every != self.cfg.checkpoint_every {
            say(format!(
                "liayn_train: checkpoint.every_env_steps {} -> {} (at env step {})",
                self.cfg.checkpoint_every, live.checkpoint_every, self.progress.env_steps()
            ));
            self.cfg.checkpoint_every = live.checkpoint_every;
            self.progress.reschedule_checkpoints(live.checkpoint_every);
        }
    }

    /// Runs until `total_env_steps` (or the wall-clock limit), writing the run directory.
    /// A fresh run creates the directory; a resumed one (see [`crate::checkpoint`]) appends.
    pub fn run(&mut self, opts: &RunOptions) -> Result<Summary> {
        self.run_observed(opts, &mut NoObserver)
    }

    /// The progress bar of a run to `total_env_steps` (hidden without one, or when not asked).
    fn progress_bar(&self, shown: bool) -> ProgressBar {
        let total = self.cfg.total_env_steps;
        if !shown || total == 0 {
            return ProgressBar::hidden();
        }
        let pb = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr_with_hz(4));
        pb.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:32}] {human_pos}/{human_len} env steps | {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        pb.set_position(self.progress.env_steps());
        pb
    }

    /// The lines a run starts with: what it trains, where, and on which demonstrations.
    fn announce(&self, resumed: bool, dir: &Path, say: &dyn Fn(String)) {
        say(format!(
            "liayn_train: {} {} on {} with {} workers, seed {}, run dir {}{}",
            if resumed { "resuming" } else { "starting" },
            match self.cfg.mode {
                Mode::Imitation => "SAM imitation",
                Mode::TaskReward => "TD3 (task reward)",
                Mode::BehaviourCloning => "behaviour cloning",
                Mode::Gail => "on-policy GAIL",
            },
            self.cfg.env,
            self.cfg.workers,
            self.cfg.seed,
            dir.display(),
            if resumed {
                format!(" at iteration {}", self.progress.iterations())
            } else {
                String::new()
            },
        ));
        if let Some(limit) = self.cfg.unlimited_budget_note(true) {
            say(format!("liayn_train: {limit}"));
        }
        if let Some(e) = &self.expert {
            say(format!(
                "demonstrations: {} trajectories, {} pairs, expert return {:.1} ({:.1})",
                e.trajectories, e.rows, e.return_mean, e.return_std
            ));
        }
    }

    /// Holds the run while the live `paused` is set (or until asked to stop); how long.
    fn pause(&mut self, live: &mut LiveSettings, observer: &mut dyn Observer, say: &dyn Fn(String)) -> Duration {
        let paused_at = Instant::now();
        say(format!("liayn_train: paused at iteration {} (parameter paused)", self.progress.iterations()));
        while live.paused && !observer.should_stop() {
            std::thread::sleep(Duration::from_millis(50));
            observer.adjust(live);
            self.apply_live(live, say);
        }
        say(format!(
            "liayn_train: resumed at iteration {} after {:.1} s paused",
            self.progress.iterations(),
            paused_at.elapsed().as_secs_f64()
        ));
        paused_at.elapsed()
    }

    /// The log line of an evaluation, from its metrics row.
    fn eval_line(&self, eval: &EvalResult, row: &[f64], sps: f64, its: f64, wall: f64) -> String {
        let get = |name: &str| {
            row[crate::metrics::COLUMNS
                .iter()
                .position(|c| *c == name)
                .unwrap_or(0)]
        };
        let mut line = format!(
            "it {:>8} | env steps {:>9} | eval return {:>9.2} +- {:>7.2} (len {:>6.1}) | critic {:.4} q1 {:.2}",
            self.progress.iterations(), self.progress.env_steps(), eval.return_mean, eval.return_std, eval.length_mean, get("critic_loss"), get("q1_mean"),
        );
        if self.disc.is_some() {
            line += &format!(
                " | D(e) {:.3} D(a) {:.3} pen {:.4} C {:.3} |gD| {:.3} M {:.2} |gQ| {:.1}",
                get("d_expert"),
                get("d_agent"),
                get("penalty"),
                eval.c_validity,
                get("eval_grad_d_norm_mean"),
                get("eval_actor_jacobian_mean"),
                get("eval_q_grad_norm_mean"),
            );
        }
        if self.forward_model.is_some() {
            line += &format!(
                " | G {:.2} (max {:.2}) H {:.1} (max {:.1}) premise {}",
                get("eval_g_mean"),
                get("eval_g_max"),
                get("eval_h_mean"),
                get("eval_h_max"),
                if get("eval_premise_holds") == 1.0 {
                    "yes"
                } else {
                    "no"
                },
            );
        }
        if self.purple.is_some() {
            line += &format!(
                " | kappa {:.3} (min {:.3})",
                get("kappa_mean"),
                get("kappa_min")
            );
        }
        line += &format!(" | {sps:.0} steps/s, {its:.1} it/s, {:.0} s", wall);
        line
    }

    /// [`Trainer::run`], telling `observer` about each evaluation (a node publishing the
    /// diagnostics, say).
    pub fn run_observed(&mut self, opts: &RunOptions, observer: &mut dyn Observer) -> Result<Summary> {
        observer.started(self, opts);
        let dir = &opts.run_dir;
        std::fs::create_dir_all(dir.join("checkpoints")).map_err(io_err(dir))?;
        let params = dir.join("params.yaml");
        std::fs::write(&params, self.cfg.to_yaml()).map_err(io_err(&params))?;
        let csv_path = dir.join("metrics.csv");
        let resumed = self.progress.iterations() > 0;
        let start = if resumed { format!("resumed at iteration {}", self.progress.iterations()) } else { "fresh".to_owned() };
        crate::provenance::record_start(dir, &format!("liayn train, {start}"))?;
        let mut csv = CsvLog::open(&csv_path, resumed.then_some(self.progress.evaluations()))?;
        let total = self.cfg.total_env_steps;
        let limit_s = self.cfg.wall_clock_hours * 3600.0;
        let pb = self.progress_bar(opts.progress);
        let say = |line: String| {
            if opts.log {
                if pb.is_hidden() {
                    println!("{line}");
                } else {
                    pb.println(line);
                }
            }
        };
        if opts.log {
            self.announce(resumed, dir, &say);
        }
        let mut start = Instant::now();
        let (start_steps, start_iter) = (self.progress.env_steps(), self.progress.iterations());
        let mut window = (Instant::now(), self.progress.env_steps(), self.progress.iterations());
        loop {
            let elapsed = self.progress.elapsed_before_s() + start.elapsed().as_secs_f64();
            if (total > 0 && self.progress.env_steps() >= total) || (limit_s > 0.0 && elapsed >= limit_s) {
                break;
            }
            let mut live = LiveSettings {
                eval_every: self.cfg.eval_every,
                checkpoint_every: self.cfg.checkpoint_every,
                paused: false,
            };
            observer.adjust(&mut live);
            self.apply_live(&live, &say);
            if live.paused {
                // The budget and the rates count training time, not the pause.
                let paused = self.pause(&mut live, observer, &say);
                start += paused;
                window.0 += paused;
            }
            if observer.should_stop() {
                say(format!(
                    "liayn_train: stopping at iteration {} as asked; writing the checkpoint",
                    self.progress.iterations()
                ));
                break;
            }
            self.run_iteration()?;
            pb.set_position(self.progress.env_steps());
            if self.progress.iterations().is_multiple_of(self.cfg.eval_every) {
                let best_before = self.record.best_return();
                let eval = self.evaluate()?;
                observer.evaluated(self, &eval);
                if self.record.best_return() > best_before {
                    let source = format!("run {}, best evaluation so far", dir.display());
                    self.export_policy(&dir.join(BEST_POLICY_DIR), source, Some(&eval))?;
                }
                let dt = window.0.elapsed().as_secs_f64().max(1e-9);
                let sps = (self.progress.env_steps() - window.1) as f64 / dt;
                let its = (self.progress.iterations() - window.2) as f64 / dt;
                window = (Instant::now(), self.progress.env_steps(), self.progress.iterations());
                let wall = self.progress.elapsed_before_s() + start.elapsed().as_secs_f64();
                let row = self.metrics_row(&eval, wall, sps);
                csv.write(&row)?;
                say(self.eval_line(&eval, &row, sps, its, wall));
                pb.set_message(format!(
                    "{sps:.0} steps/s, {its:.1} it/s | last eval {:.1}",
                    eval.return_mean
                ));
            }
            if self.checkpoint_due() {
                self.save_checkpoint(
                    dir,
                    self.progress.elapsed_before_s() + start.elapsed().as_secs_f64(),
                    csv.rows,
                )?;
                plot_curve(
                    &dir.join("learning_curve.png"),
                    &self.plot_title(),
                    &read_curve(&csv_path)?,
                )?;
            }
        }
        let wall = self.progress.elapsed_before_s() + start.elapsed().as_secs_f64();
        if self.progress.iterations() > start_iter || !resumed {
            self.save_checkpoint(dir, wall, csv.rows)?;
        }
        plot_curve(
            &dir.join("learning_curve.png"),
            &self.plot_title(),
            &read_curve(&csv_path)?,
        )?;
        pb.finish_and_clear();
        observer.finished(self);
        let dt = start.elapsed().as_secs_f64().max(1e-9);
        say(format!(
            "liayn_train: done: {} iterations, {} env steps ({:.0} steps/s this session), {:.0} s in all, best eval return {:.2}",
            self.progress.iterations(),
            self.progress.env_steps(),
            (self.progress.env_steps() - start_steps) as f64 / dt,
            wall,
            self.record.best_return()
        ));
        Ok(Summary {
            iterations: self.progress.iterations(),
            env_steps: self.progress.env_steps(),
            wall_clock_s: wall,
            last_eval: self.record.last().cloned(),
            best_eval_return: self.record.best_return(),
            run_dir: dir.clone(),
        })
    }

    fn plot_title(&self) -> String {
        let what = match self.cfg.mode {
            Mode::Imitation => {
                // The choice's name, not its YAML form (which quotes it).
                let kind = match crate::config::ParamField::to_param(&self.cfg.penalty_kind) {
                    liayn_ros::params::ParamValue::String(name) => name,
                    other => other.to_string(),
                };
                let purple = if self.cfg.uses_purple() {
                    format!(" + PURPLE (tau {})", self.cfg.purple_tau)
                } else {
                    String::new()
                };
                format!(
                    "SAM ({kind}, k {}, lambda {}){purple}",
                    self.cfg.penalty_k, self.cfg.penalty_lambda
                )
            }
            Mode::TaskReward => "TD3, task reward".to_owned(),
            Mode::BehaviourCloning => "behaviour cloning".to_owned(),
            Mode::Gail => "on-policy GAIL".to_owned(),
        };
        format!(
            "{}: {what}, {} workers, seed {}",
            self.cfg.env, self.cfg.workers, self.cfg.seed
        )
    }

    /// Writes a checkpoint of the whole state into `run_dir/checkpoints/` (see
    /// [`crate::checkpoint`]).
    pub fn save_checkpoint(
        &self,
        run_dir: &Path,
        elapsed_s: f64,
        csv_rows: u64,
    ) -> Result<PathBuf> {
        crate::checkpoint::save(self, run_dir, elapsed_s, csv_rows)
    }
}
