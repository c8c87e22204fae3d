//! The evaluation protocol (the paper's: the clean actor, the task reward) and the record
//! of a run's evaluations: the last one, its Lipschitz diagnostics and value probe, and
//! the best return so far.

use liayn_env::Env;
use serde_json::json;

use crate::diagnostics::EvalDiagnostics;
use crate::error::Result;
use crate::state::{json_f64, Checkpointed, StateIn, StateOut};
use crate::worker::mix_seed;

/// The result of one evaluation of the clean actor.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalResult {
    pub return_mean: f64,
    pub return_std: f64,
    pub length_mean: f64,
    /// Mean soft C-validity indicator at `(s, mu(s))` (imitation), NaN otherwise.
    pub c_validity: f64,
    /// Per episode (empty for an evaluation restored from a checkpoint).
    pub returns: Vec<f64>,
    pub lengths: Vec<u32>,
}

/// The reward and critic values of one evaluation (the trainer's value probe); NaN where
/// they do not apply (no discriminator, no absorbing states, no pairs).
#[derive(Clone, Debug, PartialEq)]
pub struct ValueProbe {
    /// Mean `r_phi` and mean `Q_1` at the evaluation pairs `(s, mu(s))`.
    pub eval_reward_mean: f64,
    pub eval_q1_mean: f64,
    /// `D(s_abs, 0)` and `r_phi(s_abs, 0)`.
    pub d_absorbing: f64,
    pub reward_absorbing: f64,
    /// `Q_1(s_abs, 0)`, `Q_2(s_abs, 0)`: what the critics fit at the absorbing pair.
    pub q1_absorbing: f64,
    pub q2_absorbing: f64,
    /// `min_i Q'_i(s_abs, 0)`: the bootstrap value at `s_abs` with `absorbing_zero_action`.
    pub q_target_absorbing_zero: f64,
    /// `min_i Q'_i(s_abs, mu'(s_abs))`: the bootstrap value without it.
    pub q_target_absorbing_policy: f64,
    /// Share of the stored transitions (all workers) whose state is `s_abs`.
    pub replay_absorbing_fraction: f64,
}

impl Default for ValueProbe {
    fn default() -> Self {
        let nan = f64::NAN;
        ValueProbe {
            eval_reward_mean: nan,
            eval_q1_mean: nan,
            d_absorbing: nan,
            reward_absorbing: nan,
            q1_absorbing: nan,
            q2_absorbing: nan,
            q_target_absorbing_zero: nan,
            q_target_absorbing_policy: nan,
            replay_absorbing_fraction: nan,
        }
    }
}

/// The evaluation env's base seed: `seed + 1e6` (the reference's).
pub(crate) fn eval_seed(seed: u64) -> u64 {
    seed.wrapping_add(1_000_000)
}

/// The evaluation protocol (the paper's: the clean actor, the task reward): evaluation
/// `index` (0-based) of a run of `seed` plays `episodes` episodes on `env`, episode `j`
/// starting after `reseed(mix_seed(mix_seed(seed + 1e6, index), j))`; `act(s, t)` gives the
/// action at step `t` of the episode. Returns the episodes' returns and lengths.
pub fn run_evaluation(
    env: &mut Env,
    seed: u64,
    index: u64,
    episodes: usize,
    mut act: impl FnMut(&[f64], usize) -> Result<Vec<f64>>,
) -> Result<(Vec<f64>, Vec<u32>)> {
    let base = mix_seed(eval_seed(seed), index);
    let (mut returns, mut lengths) = (Vec::new(), Vec::new());
    for j in 0..episodes {
        env.reseed(mix_seed(base, j as u64));
        let mut s = env.reset();
        let (mut ret, mut len) = (0.0, 0usize);
        loop {
            let a = act(&s, len)?;
            let step = env.step(&a)?;
            ret += step.reward;
            len += 1;
            s = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        returns.push(ret);
        lengths.push(len as u32);
    }
    Ok((returns, lengths))
}

/// What a run keeps of its evaluations.
#[derive(Clone, Debug)]
pub struct EvalRecord {
    last: Option<EvalResult>,
    best_return: f64,
    /// The Lipschitz diagnostics of the last evaluation (imitation), for the metrics row and
    /// a diagnostics topic ([`crate::diagnostics::lipschitz_message`]).
    diagnostics: Option<EvalDiagnostics>,
    /// The reward and critic values of the last evaluation.
    values: ValueProbe,
}

impl Default for EvalRecord {
    fn default() -> Self {
        EvalRecord {
            last: None,
            best_return: f64::NEG_INFINITY,
            diagnostics: None,
            values: ValueProbe::default(),
        }
    }
}

impl EvalRecord {
    /// The last evaluation (without its episodes when restored from a checkpoint).
    pub fn last(&self) -> Option<&EvalResult> {
        self.last.as_ref()
    }

    /// The best mean return so far (minus infinity before the first evaluation).
    pub fn best_return(&self) -> f64 {
        self.best_return
    }

    pub fn diagnostics(&self) -> Option<&EvalDiagnostics> {
        self.diagnostics.as_ref()
    }

    pub fn values(&self) -> &ValueProbe {
        &self.values
    }

    pub(crate) fn record(&mut self, eval: EvalResult, diagnostics: Option<EvalDiagnostics>, values: ValueProbe) {
        if eval.return_mean > self.best_return {
            self.best_return = eval.return_mean;
        }
        self.last = Some(eval);
        self.diagnostics = diagnostics;
        self.values = values;
    }
}

/// The last evaluation's numbers and the best return. The diagnostics and the value probe
/// are not kept: the next evaluation measures them again.
impl Checkpointed for EvalRecord {
    fn save_state(&self, out: &mut StateOut) -> Result<()> {
        out.set("best_eval_return", json_f64(self.best_return));
        out.set(
            "last_eval",
            json!(self.last.as_ref().map(|e| json!([
                json_f64(e.return_mean),
                json_f64(e.return_std),
                json_f64(e.length_mean),
                json_f64(e.c_validity)
            ]))),
        );
        Ok(())
    }

    fn load_state(&mut self, from: &StateIn) -> Result<()> {
        self.best_return = match from.f64("best_eval_return")? {
            x if x.is_nan() => f64::NEG_INFINITY,
            x => x,
        };
        self.last = from.manifest["last_eval"].as_array().map(|v| {
            let f = |i: usize| v.get(i).and_then(serde_json::Value::as_f64).unwrap_or(f64::NAN);
            EvalResult {
                return_mean: f(0),
                return_std: f(1),
                length_mean: f(2),
                c_validity: f(3),
                returns: Vec::new(),
                lengths: Vec::new(),
            }
        });
        Ok(())
    }
}
