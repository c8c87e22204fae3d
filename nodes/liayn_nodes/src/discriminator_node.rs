//! The discriminator trainer node: trains D (the chosen gradient penalty, spectral norm,
//! label smoothing, PU, as configured) on replay batches and expert batches, and publishes
//! D's weights for the learner node, which computes the rewards and the diagnostics with
//! them (`liayn learner --remote-discriminator`).
//!
//! | topic | type | QoS kind | |
//! |---|---|---|---|
//! | `/transitions` | `liayn_msgs/TransitionBatch` | Stream | in, from every policy node (its own copy of each replay) |
//! | `demos.topic` | `liayn_msgs/EnvStep` | Stream | in, with `demos.source: topic` (a bag player) |
//! | `/weights/discriminator` | `liayn_msgs/Weights` | Latest | out, after every iteration |
//!
//! It holds the trainer's state that D needs (per-worker replays, the demonstrations, D and
//! its Adam) and runs the D steps of Algorithm 1 on the same schedule as the learner
//! ([`crate::feed`]): `train_steps x d_steps` D steps per iteration, none in the warm-up.
//! The weights carry D's iteration as `learner_step`; the learner runs its iteration `k`
//! once it holds D after iteration `k`, so that its agent steps see the D of the
//! single-process order (D steps first, then agent steps). The weights are D's parameters
//! followed by each spectral-normalised layer's power-iteration vectors `sn.<l>.u`,
//! `sn.<l>.v`, so that the receiver computes exactly D's effective weights.
//!
//! Checkpoints (`<run dir>/checkpoints/`, periodic and at the end) hold its trainer's state
//! and its last weights version; `--resume` goes on from the latest.
//!
//! Policy nodes should wait for both trainers before acting (`-p trainers:=2`), so that
//! neither misses the first batches.

use candle_core::{Device, Tensor as CandleTensor};
use liayn_msgs::msg::Weights;
use liayn_train::config::Mode;
use liayn_core::discriminator::DiscriminatorLearner;
use liayn_train::{TrainConfig, Trainer};
use liayn_transport::weights::{Layout, NamedTensor, ReceivedWeights, WeightsError};
use liayn_transport::{Counters, QosKind, Transport, WeightsEncoder};

use crate::feed::{NodeState, TrainerNodeOptions, LAST_WEIGHTS_WAIT};
use crate::network_weights::tensors_of;
use crate::trainer_node::{Role, TrainerNodeSummary};

/// The node's name before remapping.
pub const NODE_NAME: &str = "discriminator";

/// The weights' set name (`Weights.name`) and topic suffix.
pub const DISCRIMINATOR_SET: &str = "discriminator";

/// D's parameters, then the `u, v` of each spectral-normalised layer.
pub fn discriminator_tensors(disc: &DiscriminatorLearner) -> Result<Vec<NamedTensor>, WeightsError> {
    let mut t = tensors_of(disc.d.params(), DISCRIMINATOR_SET)?;
    for (l, uv) in disc.d.sn_vectors().into_iter().enumerate() {
        if let Some((u, v)) = uv {
            for (name, x) in [(format!("sn.{l}.u"), u), (format!("sn.{l}.v"), v)] {
                let data = x.to_vec1::<f32>().map_err(|e| WeightsError::Tensor {
                    set: DISCRIMINATOR_SET.into(),
                    tensor: name.clone(),
                    reason: e.to_string(),
                })?;
                t.push(NamedTensor::new(name, x.dims().to_vec(), data));
            }
        }
    }
    Ok(t)
}

/// The layout of [`discriminator_tensors`] for a receiver holding `disc`.
pub fn discriminator_layout(disc: &DiscriminatorLearner) -> Layout {
    let mut entries = crate::network_weights::layout_of(disc.d.params()).entries().to_vec();
    for (l, shapes) in disc.d.sn_shapes().into_iter().enumerate() {
        if let Some((u, v)) = shapes {
            entries.push((format!("sn.{l}.u"), u));
            entries.push((format!("sn.{l}.v"), v));
        }
    }
    Layout::new(entries)
}

/// Writes accepted weights (checked against [`discriminator_layout`]) into `disc`.
pub fn load_discriminator(disc: &mut DiscriminatorLearner, w: &ReceivedWeights) -> Result<(), WeightsError> {
    let n = disc.d.params().vars().len();
    let (params, sn) = w.tensors.split_at(n.min(w.tensors.len()));
    let own = ReceivedWeights {
        tensors: params.to_vec(),
        ..w.clone()
    };
    crate::network_weights::load_into(&own, disc.d.params())?;
    let mut sn = sn.iter();
    let mut next = || -> Result<CandleTensor, WeightsError> {
        let t = sn.next().ok_or_else(|| WeightsError::Tensor {
            set: w.name.clone(),
            tensor: "sn".into(),
            reason: "fewer power-iteration vectors than layers with spectral norm".into(),
        })?;
        CandleTensor::from_slice(&t.data, t.shape.as_slice(), &Device::Cpu).map_err(|e| WeightsError::Tensor {
            set: w.name.clone(),
            tensor: t.name.clone(),
            reason: e.to_string(),
        })
    };
    let mut uv = Vec::new();
    for layer in disc.d.sn_shapes() {
        uv.push(match layer {
            Some(_) => Some((next()?, next()?)),
            None => None,
        });
    }
    disc.d.set_sn_vectors(uv).map_err(|e| WeightsError::Tensor {
        set: w.name.clone(),
        tensor: "sn".into(),
        reason: e.to_string(),
    })
}

/// The discriminator trainer's part of the trainer-node loop ([`crate::trainer_node`]):
/// an iteration is D's steps, and D's weights go out after each.
pub struct DiscriminatorRole {
    out: liayn_transport::Publisher<Weights>,
    encoder: WeightsEncoder,
    version: u64,
}

impl DiscriminatorRole {
    fn publish(&mut self, trainer: &Trainer) -> anyhow::Result<()> {
        let disc = trainer.discriminator().expect("imitation has a discriminator");
        let counters = Counters {
            learner_step: trainer.iterations(),
            env_steps: trainer.env_steps(),
        };
        let msg = self.encoder.encode(discriminator_tensors(disc)?, counters, Default::default())?;
        if let Err(e) = self.out.publish(msg) {
            tracing::debug!("{}: {e}", self.out.topic());
        }
        self.version = self.encoder.last_version();
        Ok(())
    }
}

impl Role for DiscriminatorRole {
    const NAME: &'static str = NODE_NAME;
    type Options = TrainerNodeOptions;
    type Summary = TrainerNodeSummary;

    fn check(cfg: &TrainConfig) -> anyhow::Result<()> {
        anyhow::ensure!(cfg.mode == Mode::Imitation, "the discriminator trainer runs imitation (mode: imitation)");
        Ok(())
    }

    fn open<T: Transport>(
        t: &mut T,
        trainer: &mut Trainer,
        resumed: Option<NodeState>,
        _opts: &TrainerNodeOptions,
    ) -> anyhow::Result<Self> {
        let mut role = DiscriminatorRole {
            out: t.publisher::<Weights>("/weights/discriminator", QosKind::Latest)?,
            encoder: match resumed {
                Some(state) => WeightsEncoder::resuming(DISCRIMINATOR_SET, state.next_version_after()),
                None => WeightsEncoder::new(DISCRIMINATOR_SET),
            },
            version: 0,
        };
        role.publish(trainer)?;
        Ok(role)
    }

    fn topics(&self) -> String {
        format!(", publishing {}", self.out.topic())
    }

    fn iterate(&mut self, trainer: &mut Trainer) -> anyhow::Result<()> {
        trainer.discriminator_iteration()?;
        self.publish(trainer)
    }

    fn saved_version(&self) -> u64 {
        self.encoder.last_version()
    }

    fn version(&self) -> u64 {
        self.version
    }

    fn status(&self) -> Option<String> {
        Some(format!("D version {}", self.version))
    }

    fn close(self, _trainer: &Trainer, _run_dir: &std::path::Path, shared: TrainerNodeSummary) -> anyhow::Result<TrainerNodeSummary> {
        // The critic trainer's last iteration waits for our last D.
        self.out.flush(LAST_WEIGHTS_WAIT);
        Ok(shared)
    }

    fn summary_line(summary: &TrainerNodeSummary) -> String {
        summary.line()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_core::discriminator::DiscriminatorLossConfig;
    use liayn_core::nets::{Discriminator, DiscriminatorConfig, SpectralNormScope};
    use liayn_core::penalty::PenaltyConfig;
    use liayn_transport::WeightsDecoder;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn learner(seed: u64, scope: SpectralNormScope) -> DiscriminatorLearner {
        let cfg = DiscriminatorConfig {
            spectral_norm: scope,
            ..DiscriminatorConfig::paper(5)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        DiscriminatorLearner::new(
            Discriminator::new(cfg, candle_core::DType::F32, &Device::Cpu, &mut rng).unwrap(),
            1e-3,
            DiscriminatorLossConfig::default(),
            PenaltyConfig::default(),
            3,
        )
        .unwrap()
    }

    /// What a receiver loads gives the sender's D bit for bit, the spectral-norm vectors
    /// included (without them the effective weights W / sigma(W) would differ).
    #[test]
    fn a_received_discriminator_is_the_sent_one() {
        for scope in [SpectralNormScope::AllLayers, SpectralNormScope::HiddenOnly, SpectralNormScope::Off] {
            let mut sent = learner(1, scope);
            // Move u, v away from their initial values, as training does.
            for _ in 0..3 {
                sent.d.weights(true).unwrap();
            }
            let mut got = learner(2, scope);
            let msg = WeightsEncoder::new(DISCRIMINATOR_SET)
                .encode(discriminator_tensors(&sent).unwrap(), Counters::default(), Default::default())
                .unwrap();
            let w = WeightsDecoder::new(DISCRIMINATOR_SET, discriminator_layout(&got)).decode(msg).unwrap();
            let x = CandleTensor::from_vec((0..20).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<f32>>(), (4, 5), &Device::Cpu).unwrap();
            let before = got.logits(&x).unwrap().to_vec1::<f32>().unwrap();
            load_discriminator(&mut got, &w).unwrap();
            let want = sent.logits(&x).unwrap().to_vec1::<f32>().unwrap();
            assert_ne!(before, want, "{scope:?}: the two D differ before");
            assert_eq!(got.logits(&x).unwrap().to_vec1::<f32>().unwrap(), want, "{scope:?}");
        }
    }
}
