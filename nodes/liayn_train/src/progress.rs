//! Where a run stands: its iterations, env steps and evaluations, the warm-up, the next
//! periodic checkpoint, and the training time of the processes before this one.

use serde_json::json;

use crate::config::TrainConfig;
use crate::error::Result;
use crate::state::{Checkpointed, StateIn, StateOut};

/// A run's counters. Every trainer counts the same way, whoever drives it (the single
/// process, or a trainer node counting the env steps it received).
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    iteration: u64,
    env_steps: u64,
    evaluations: u64,
    /// Wall-clock seconds of training before this process (resumes).
    elapsed_before_s: f64,
    /// Env steps at which the next checkpoint is due.
    next_checkpoint: u64,
    /// The iterations of the warm-up (actions at random, no learning): those that start
    /// with fewer than `warmup_steps` env steps per worker behind them. Fixed at the start,
    /// so that trainer nodes, which count the steps they received, agree on it.
    warmup_iterations: u64,
}

impl Progress {
    pub(crate) fn new(cfg: &TrainConfig) -> Self {
        Progress {
            iteration: 0,
            env_steps: 0,
            evaluations: 0,
            elapsed_before_s: 0.0,
            next_checkpoint: cfg.checkpoint_every,
            warmup_iterations: cfg.warmup_steps.div_ceil(cfg.rollout_len.max(1) as u64),
        }
    }

    /// Iterations done.
    pub fn iterations(&self) -> u64 {
        self.iteration
    }

    /// Env steps done, all workers.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// Evaluations done.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// Wall-clock seconds of training before this process (a resumed run's).
    pub fn elapsed_before_s(&self) -> f64 {
        self.elapsed_before_s
    }

    /// The iterations of the warm-up, fixed at the start.
    pub fn warmup_iterations(&self) -> u64 {
        self.warmup_iterations
    }

    /// Counts the next iteration; true if it is one of the warm-up's (iteration `k` starts
    /// with `(k - 1) x rollout_len` env steps per worker).
    pub(crate) fn begin_iteration(&mut self) -> bool {
        self.iteration += 1;
        self.iteration <= self.warmup_iterations
    }

    pub(crate) fn add_env_steps(&mut self, steps: u64) {
        self.env_steps += steps;
    }

    /// Counts the next evaluation; returns its index (0-based).
    pub(crate) fn begin_evaluation(&mut self) -> u64 {
        self.evaluations += 1;
        self.evaluations - 1
    }

    /// A new checkpoint period (a live change): the next checkpoint is the first multiple
    /// of `every` past this step (0: none until the period changes again).
    pub(crate) fn reschedule_checkpoints(&mut self, every: u64) {
        if every > 0 {
            self.next_checkpoint = (self.env_steps / every + 1) * every;
        }
    }

    /// Whether a periodic checkpoint is due (every `every` env steps; 0: never); if so,
    /// the next one is scheduled past the current step.
    pub(crate) fn checkpoint_due(&mut self, every: u64) -> bool {
        if every == 0 || self.env_steps < self.next_checkpoint {
            return false;
        }
        self.next_checkpoint += every * ((self.env_steps - self.next_checkpoint) / every + 1);
        true
    }
}

/// The counters. `elapsed_s` (the training time up to the checkpoint) is the driver's to
/// write, which knows this process's time; it is read back as the time before the next.
impl Checkpointed for Progress {
    fn save_state(&self, out: &mut StateOut) -> Result<()> {
        out.set("iteration", json!(self.iteration));
        out.set("env_steps", json!(self.env_steps));
        out.set("evaluations", json!(self.evaluations));
        out.set("next_checkpoint", json!(self.next_checkpoint));
        Ok(())
    }

    fn load_state(&mut self, from: &StateIn) -> Result<()> {
        self.iteration = from.u64("iteration")?;
        self.env_steps = from.u64("env_steps")?;
        self.evaluations = from.u64("evaluations")?;
        self.elapsed_before_s = from.f64("elapsed_s")?;
        self.next_checkpoint = from.u64("next_checkpoint")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_is_due_once_per_period_even_after_a_jump() {
        let mut cfg = TrainConfig::default();
        cfg.checkpoint_every = 100;
        let mut p = Progress::new(&cfg);
        p.add_env_steps(99);
        assert!(!p.checkpoint_due(100));
        p.add_env_steps(1);
        assert!(p.checkpoint_due(100));
        assert!(!p.checkpoint_due(100));
        // A node that received 250 steps at once: one checkpoint, the next at 400.
        p.add_env_steps(250);
        assert!(p.checkpoint_due(100));
        p.add_env_steps(49);
        assert!(!p.checkpoint_due(100));
        p.add_env_steps(1);
        assert!(p.checkpoint_due(100));
        assert!(!p.checkpoint_due(0));
    }

    #[test]
    fn the_warm_up_is_counted_in_iterations() {
        let mut cfg = TrainConfig::default();
        cfg.warmup_steps = 5;
        cfg.rollout_len = 2;
        let mut p = Progress::new(&cfg);
        assert_eq!(p.warmup_iterations(), 3);
        assert!(p.begin_iteration() && p.begin_iteration() && p.begin_iteration());
        assert!(!p.begin_iteration());
        assert_eq!(p.iterations(), 4);
        assert_eq!((p.begin_evaluation(), p.begin_evaluation(), p.evaluations()), (0, 1, 2));
    }
}
