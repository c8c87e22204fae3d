//! The diagnostics of a training run, live and recorded.
//!
//! After each evaluation:
//!
//! | topic | type | |
//! |---|---|---|
//! | `/diagnostics/lipschitz` | `liayn_msgs/LipschitzDiagnostics` | named float fields: C-validity, G, H, kappa, `||grad Q||` and its bound, the premise |
//! | `/diagnostics` | `diagnostic_msgs/DiagnosticArray` | one status: OK, or WARN when the mean C-validity indicator falls below `warn_below` |
//! | `/eval` | `liayn_msgs/Evaluation` | the evaluation's returns |
//!
//! all `Events` QoS (reliable, volatile, keep last 10: what `ros2 topic echo` and `ros2 bag
//! record` ask for), and the same messages into a rosbag2 MCAP bag in
//! `<run dir>/diagnostics/` (log time: the wall clock), so a run can be replayed in
//! Foxglove afterwards. A publication that fails is logged and the run goes on.

use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use byteorder::LittleEndian;
use liayn_bag::{BagWriter, TopicId, TopicSpec, WriterOptions};
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use liayn_msgs::msg::{Evaluation, LipschitzDiagnostics};
use liayn_msgs::std_msgs::Header;
use liayn_msgs::RosMessage;
use liayn_train::diagnostics::lipschitz_message;
use liayn_train::{EvalResult, Observer, RunOptions, Trainer};
use liayn_transport::{Publisher, QosKind, Transport};

/// The mean C-validity indicator below which the status is WARN (the paper: WGAN-GP at
/// lambda = 10 keeps it near 1, runs without a penalty near 0).
pub const DEFAULT_WARN_BELOW: f64 = 0.5;

fn now() -> (u64, Time) {
    let ns = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let time = Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    };
    (ns, time)
}

fn cdr<M: serde::Serialize>(msg: &M) -> Option<Vec<u8>> {
    let body = cdr_encoding::to_vec::<M, LittleEndian>(msg).ok()?;
    let mut out = liayn_bag::cdr::CDR_LE_HEADER.to_vec();
    out.extend_from_slice(&body);
    Some(out)
}

/// The status of one evaluation's diagnostics, every field also as a key-value pair.
pub fn status_of(m: &LipschitzDiagnostics, name: &str, warn_below: f64) -> DiagnosticStatus {
    let (level, message) = if m.c_validity_mean.is_nan() {
        (
            DiagnosticStatus::OK,
            "no discriminator: nothing to check".to_owned(),
        )
    } else if m.c_validity_mean < warn_below {
        (
            DiagnosticStatus::WARN,
            format!(
                "C-validity indicator {:.3} below {warn_below}: the reward is not kept Lipschitz \
                 (raise the gradient penalty's lambda?)",
                m.c_validity_mean
            ),
        )
    } else {
        (
            DiagnosticStatus::OK,
            format!("C-validity indicator {:.3}", m.c_validity_mean),
        )
    };
    let kv = |key: &str, value: String| KeyValue {
        key: key.to_owned(),
        value,
    };
    let f = |key: &str, v: f64| kv(key, format!("{v}"));
    DiagnosticStatus {
        level,
        name: format!("{name}: lipschitz"),
        message,
        hardware_id: String::new(),
        values: vec![
            kv("env_steps", m.env_steps.to_string()),
            kv("iteration", m.iteration.to_string()),
            f("c_validity_mean", m.c_validity_mean),
            f("c_validity_min", m.c_validity_min),
            f("grad_d_norm_mean", m.grad_d_norm_mean),
            f("d_expert_mean", m.d_expert_mean),
            f("d_agent_mean", m.d_agent_mean),
            f("g_mean", m.g_mean),
            f("h_mean", m.h_mean),
            f("kappa_mean", m.kappa_mean),
            f("q_grad_norm_mean", m.q_grad_norm_mean),
            f("q_lipschitz_bound", m.q_lipschitz_bound),
            kv("premise_holds", m.premise_holds.to_string()),
            kv("weight_staleness", m.weight_staleness.to_string()),
        ],
    }
}

/// Publishes (and records) the diagnostics of each evaluation.
pub struct DiagnosticsOut {
    lipschitz: Publisher<LipschitzDiagnostics>,
    array: Publisher<DiagnosticArray>,
    eval: Publisher<Evaluation>,
    bag: Option<(BagWriter, [TopicId; 3])>,
    node_name: String,
    warn_below: f64,
    /// Evaluations published.
    pub published: u64,
}

impl DiagnosticsOut {
    /// The publishers on `t`; `node_name` names the status (the node's name).
    pub fn new<T: Transport>(t: &mut T, node_name: &str, warn_below: f64) -> anyhow::Result<Self> {
        Ok(DiagnosticsOut {
            lipschitz: t.publisher("/diagnostics/lipschitz", QosKind::Events)?,
            array: t.publisher("/diagnostics", QosKind::Events)?,
            eval: t.publisher("/eval", QosKind::Events)?,
            bag: None,
            node_name: node_name.to_owned(),
            warn_below,
            published: 0,
        })
    }

    /// Also records into a new bag folder `dir` (a resumed run adds a numbered one).
    pub fn record_to(&mut self, dir: &Path) -> anyhow::Result<()> {
        let mut path = dir.to_path_buf();
        let mut k = 1;
        while path.exists() {
            path = dir.with_file_name(format!(
                "{}_{k}",
                dir.file_name()
                    .and_then(|n| n.to_str())
                    .unwrap_or("diagnostics")
            ));
            k += 1;
        }
        let mut bag = BagWriter::create(&path, WriterOptions::default())
            .map_err(|e| anyhow::anyhow!("{}: cannot start the diagnostics bag: {e}", path.display()))?;
        let spec = |name: &str, ty: &str, schema: String| TopicSpec::new(name, ty, schema);
        let ids = [
            bag.add_topic(spec(
                self.lipschitz.topic(),
                LipschitzDiagnostics::TYPE_NAME,
                LipschitzDiagnostics::schema_text(),
            ))?,
            bag.add_topic(spec(
                self.array.topic(),
                DiagnosticArray::TYPE_NAME,
                DiagnosticArray::schema_text(),
            ))?,
            bag.add_topic(spec(
                self.eval.topic(),
                Evaluation::TYPE_NAME,
                Evaluation::schema_text(),
            ))?,
        ];
        tracing::info!("recording the diagnostics into {}", path.display());
        self.bag = Some((bag, ids));
        Ok(())
    }

    /// The messages of the evaluation `eval` that `trainer` just ran.
    pub fn publish(
        &mut self,
        trainer: &Trainer,
        eval: &EvalResult,
        actor_version: u64,
        staleness: u32,
    ) {
        let (ns, stamp) = now();
        let lipschitz = match &trainer.last_diagnostics() {
            Some(d) => lipschitz_message(d, trainer.env_steps(), trainer.iterations(), stamp, staleness),
            None => LipschitzDiagnostics {
                header: Header::stamped(stamp),
                env_steps: trainer.env_steps(),
                iteration: trainer.iterations(),
                c_validity_mean: f64::NAN,
                ..LipschitzDiagnostics::default()
            },
        };
        let array = DiagnosticArray {
            header: Header::stamped(stamp),
            status: vec![status_of(&lipschitz, &self.node_name, self.warn_below)],
        };
        let evaluation = Evaluation {
            header: Header::stamped(stamp),
            env: trainer.cfg().env.clone(),
            env_steps: trainer.env_steps(),
            iteration: trainer.iterations(),
            actor_version,
            episodes: trainer.cfg().eval_episodes as u32,
            return_mean: eval.return_mean,
            return_std: eval.return_std,
            length_mean: eval.length_mean,
            length_std: {
                let n = eval.lengths.len().max(1) as f64;
                let m = eval.lengths.iter().map(|&l| f64::from(l)).sum::<f64>() / n;
                (eval.lengths.iter().map(|&l| (f64::from(l) - m).powi(2)).sum::<f64>() / n).sqrt()
            },
            returns: eval.returns.clone(),
            lengths: eval.lengths.clone(),
        };
        if let Some((bag, ids)) = &mut self.bag {
            let payloads = [cdr(&lipschitz), cdr(&array), cdr(&evaluation)];
            for (id, payload) in ids.iter().zip(payloads) {
                if let Some(p) = payload {
                    if let Err(e) = bag.write(*id, ns, &p) {
                        tracing::error!("diagnostics bag: {e}; not recording any more");
                        self.bag = None;
                        break;
                    }
                }
            }
        }
        // Each evaluation's messages are safe in the file at once (a chunk of their own):
        // evaluations are seconds apart, and a learner killed with SIGKILL lost the ones
        // still in the open chunk (eval.csv had them, the bag did not).
        if let Some((bag, _)) = &mut self.bag {
            if let Err(e) = bag.flush() {
                tracing::error!("diagnostics bag: {e}; not recording any more");
                self.bag = None;
            }
        }
        if let Err(e) = self.lipschitz.publish(lipschitz) {
            tracing::warn!("{}: {e}", self.lipschitz.topic());
        }
        if let Err(e) = self.array.publish(array) {
            tracing::warn!("{}: {e}", self.array.topic());
        }
        if let Err(e) = self.eval.publish(evaluation) {
            tracing::warn!("{}: {e}", self.eval.topic());
        }
        self.published += 1;
    }

    /// Finishes the bag (metadata.yaml, summary).
    pub fn finish(&mut self) {
        if let Some((bag, _)) = self.bag.take() {
            if let Err(e) = bag.finish() {
                tracing::error!("diagnostics bag: {e}");
            }
        }
    }
}

impl Drop for DiagnosticsOut {
    fn drop(&mut self) {
        self.finish();
    }
}

impl Observer for DiagnosticsOut {
    fn started(&mut self, _trainer: &Trainer, opts: &RunOptions) {
        if self.bag.is_none() {
            if let Err(e) = self.record_to(&opts.run_dir.join("diagnostics")) {
                tracing::error!("cannot record the diagnostics: {e}");
            }
        }
    }
    fn evaluated(&mut self, trainer: &Trainer, eval: &EvalResult) {
        // The single-process trainer evaluates the actor it trains: version = iteration.
        self.publish(trainer, eval, trainer.iterations(), 0);
    }
    fn finished(&mut self, _trainer: &Trainer) {
        self.finish();
    }
}
