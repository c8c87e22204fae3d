//! The evaluator node: runs the clean actor it hears on `/weights/actor` for
//! `eval.episodes` episodes with the task reward every `eval.every` learner iterations, and
//! publishes the result, so that evaluation need not stop a trainer.
//!
//! | topic | type | QoS kind | |
//! |---|---|---|---|
//! | `/weights/actor` | `liayn_msgs/Weights` | Latest | in (the learner's or the policy trainer's) |
//! | `/eval/evaluator` | `liayn_msgs/Evaluation` | Events | out, one per evaluation |
//!
//! Protocol, the trainer's own (`Trainer::evaluate`): the evaluation due at learner
//! iteration `e x eval.every` starts episode `j` after reseeding the evaluation env with
//! `mix_seed(mix_seed(seed + 1e6, e - 1), j)`, and acts with the clean actor on the
//! normalised observation (the statistics that travel with the weights). An evaluation is
//! made of the first actor version at or after its iteration (a keep-last-1 topic may skip
//! versions); the message names the iteration and version it evaluated. Its own topic, not
//! `/eval`, since the learner also evaluates (with the diagnostics, which need D and the
//! critic); `eval.csv` and `learning_curve.png` go into its run directory.

use std::time::Duration;

use anyhow::Context;

use liayn_env::Env;
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::{Evaluation, Weights};
use liayn_msgs::std_msgs::Header;
use liayn_ros::launch::NodeSetup;
use liayn_ros::shutdown::Shutdown;
use liayn_train::demos::mean_std;
use liayn_train::metrics::{CsvLog, Keep, EVALUATOR_COLUMNS};
use liayn_train::trainer::run_evaluation;
use liayn_train::TrainConfig;
use liayn_transport::{QosKind, Transport, WeightsDecoder, WeightsReceiver};

use crate::explorer::{ActionNoise, Explorer, ExplorerConfig, ACTOR_SET};

/// The node's name before remapping.
pub const NODE_NAME: &str = "evaluator";

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EvaluatorSummary {
    pub evaluations: u64,
    pub last_return: Option<f64>,
}

impl EvaluatorSummary {
    pub fn line(&self) -> String {
        format!(
            "summary: evaluations={} last_return={}",
            self.evaluations,
            self.last_return.map_or("nan".to_owned(), |r| format!("{r:.3}"))
        )
    }
}

/// Runs the node on DDS until a signal asks it to stop.
pub fn run(setup: NodeSetup, cfg: TrainConfig, run_dir: &std::path::Path) -> anyhow::Result<EvaluatorSummary> {
    let shutdown = setup.shutdown.clone();
    crate::feed::on_dds(&setup, NODE_NAME, &cfg.clone(), |t| serve(t, cfg, run_dir, &shutdown))
}

/// The node's loop on any transport.
pub fn serve<T: Transport>(t: &mut T, cfg: TrainConfig, run_dir: &std::path::Path, shutdown: &Shutdown) -> anyhow::Result<EvaluatorSummary> {
    anyhow::ensure!(cfg.eval_every > 0 && cfg.eval_episodes > 0, "eval.every and eval.episodes must be at least 1");
    let mut env = Env::new(&cfg.env, cfg.seed)?;
    let bounds = liayn_core::nets::ActionBounds {
        low: env.action_low().to_vec(),
        high: env.action_high().to_vec(),
    };
    let mut explorer = Explorer::new(ExplorerConfig {
        obs_dim: env.spec().obs_dim,
        bounds,
        hidden: cfg.actor_hidden.clone(),
        absorbing_flag: cfg.absorbing,
        action_noise: ActionNoise::None,
        action_noise_std: 0.0,
        relative_noise: false,
        param_noise: false,
        adapt_every: 1,
        seed: cfg.seed,
    });
    let mut weights = WeightsReceiver::new(
        t.subscription::<Weights>("/weights/actor", QosKind::Latest)?,
        WeightsDecoder::new(ACTOR_SET, explorer.layout()),
    );
    let out = t.publisher::<Evaluation>("/eval/evaluator", QosKind::Events)?;
    std::fs::create_dir_all(run_dir)
        .with_context(|| format!("{}: cannot create the run directory", run_dir.display()))?;
    let csv_path = run_dir.join("eval.csv");
    let mut csv = CsvLog::open_with(&csv_path, EVALUATOR_COLUMNS, EVALUATOR_COLUMNS.len(), Keep::Nothing)?;
    let mut curve = Vec::new();
    tracing::info!("evaluating {} every {} iterations, publishing {}", weights.subscription().topic(), cfg.eval_every, out.topic());
    let mut summary = EvaluatorSummary::default();
    let mut next = cfg.eval_every;
    while !shutdown.requested() {
        let Some(w) = weights.recv_timeout(Duration::from_millis(100))? else {
            continue;
        };
        let iteration = w.counters.learner_step;
        if iteration < next {
            continue;
        }
        explorer.load(&w)?;
        let index = iteration / cfg.eval_every - 1;
        let (returns, lengths) = run_evaluation(&mut env, cfg.seed, index, cfg.eval_episodes, |s, _| {
            explorer.act(s).map_err(|e| liayn_train::TrainError::Candle(candle_core::Error::Msg(format!("the actor: {e}"))))
        })?;
        let (mean, std) = mean_std(&returns);
        let length_mean = lengths.iter().map(|&l| f64::from(l)).sum::<f64>() / lengths.len() as f64;
        tracing::info!(
            "it {iteration:>7} | env steps {:>8} | eval return {mean:>9.2} +- {std:>7.2} (len {length_mean:>6.1}) | actor v{}",
            w.counters.env_steps,
            w.version
        );
        let msg = Evaluation {
            header: Header::stamped(Time::default()),
            env: cfg.env.clone(),
            env_steps: w.counters.env_steps,
            iteration,
            actor_version: w.version,
            episodes: returns.len() as u32,
            return_mean: mean,
            return_std: std,
            length_mean,
            length_std: mean_std(&lengths.iter().map(|&l| f64::from(l)).collect::<Vec<_>>()).1,
            returns,
            lengths,
        };
        if let Err(e) = out.publish(msg) {
            tracing::warn!("{}: {e}", out.topic());
        }
        csv.write(&[
            iteration as f64,
            w.counters.env_steps as f64,
            mean,
            std,
            length_mean,
            w.version as f64,
        ])?;
        curve.push((w.counters.env_steps as f64, mean, std));
        summary.evaluations += 1;
        summary.last_return = Some(mean);
        next = (iteration / cfg.eval_every + 1) * cfg.eval_every;
    }
    if !curve.is_empty() {
        let title = format!("{}: the evaluator's evaluations, seed {}", cfg.env, cfg.seed);
        liayn_train::metrics::plot_curve(&run_dir.join("learning_curve.png"), &title, &curve)?;
    }
    tracing::info!("{NODE_NAME}: {}", summary.line());
    Ok(summary)
}

