//! The learning state in parts, as a checkpoint holds it. Each part of a [`crate::Trainer`]
//! (the agent, D, the forward model, the normaliser, each worker with its replay, the
//! run's progress, the evaluation record) says what it saves and restores
//! ([`Checkpointed`]); [`crate::checkpoint`] composes them into one `state.safetensors`
//! and one `manifest.json`, and back. The file format is the parts' union
//! ([`crate::checkpoint`]'s table); a part never writes another's names.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use liayn_core::agent::Td3Agent;
use liayn_core::discriminator::DiscriminatorLearner;
use liayn_core::forward_model::ForwardModelLearner;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Map, Value};

use crate::error::{ckpt_err, Result};
use crate::tensor_files::{Loaded, Tensors};
use crate::worker::ObsNormalizer;

/// What is being written: the tensors and the manifest's entries so far.
pub(crate) struct StateOut {
    pub(crate) tensors: Tensors,
    pub(crate) manifest: Map<String, Value>,
    /// Where it goes (for errors).
    pub(crate) dir: PathBuf,
}

impl StateOut {
    pub(crate) fn new(dir: &Path) -> Self {
        StateOut {
            tensors: Tensors::default(),
            manifest: Map::new(),
            dir: dir.to_owned(),
        }
    }

    /// Sets a manifest entry.
    pub(crate) fn set(&mut self, key: &str, value: Value) {
        self.manifest.insert(key.to_owned(), value);
    }

    /// An Adam's step count, under `adam_t.<name>` (`None`: the part has no such optimiser).
    pub(crate) fn adam_steps(&mut self, name: &str, steps: Option<u64>) {
        let entry = self.manifest.entry("adam_t").or_insert_with(|| json!({}));
        entry[name] = json!(steps);
    }

    /// Appends an entry to a manifest array (`workers`).
    pub(crate) fn push(&mut self, key: &str, value: Value) {
        match self.manifest.entry(key).or_insert_with(|| json!([])) {
            Value::Array(v) => v.push(value),
            _ => unreachable!("{key} is an array"),
        }
    }

    /// A value as JSON, or the error naming the checkpoint.
    pub(crate) fn json<T: serde::Serialize>(&self, value: &T) -> Result<Value> {
        serde_json::to_value(value).map_err(|e| ckpt_err(&self.dir, e.to_string()))
    }
}

/// What is being read: the tensors and the manifest of one checkpoint.
pub(crate) struct StateIn<'a> {
    pub(crate) tensors: &'a Loaded<'a>,
    pub(crate) manifest: &'a Value,
    pub(crate) dir: &'a Path,
}

impl StateIn<'_> {
    pub(crate) fn u64(&self, key: &str) -> Result<u64> {
        get_u64(self.manifest, key, self.dir)
    }

    /// A number; `null` reads as NaN (how non-finite values are saved).
    pub(crate) fn f64(&self, key: &str) -> Result<f64> {
        get_f64(self.manifest, key, self.dir)
    }

    pub(crate) fn adam_steps(&self, name: &str) -> Result<u64> {
        get_u64(&self.manifest["adam_t"], name, self.dir)
    }

    pub(crate) fn parse<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T> {
        from_json(&self.manifest[key], key, self.dir)
    }
}

/// A part of the learning state that a checkpoint holds.
pub(crate) trait Checkpointed {
    /// Adds the part's tensors and manifest entries.
    fn save_state(&self, out: &mut StateOut) -> Result<()>;
    /// Restores the part from what [`Checkpointed::save_state`] wrote, into a part built
    /// fresh from the same configuration.
    fn load_state(&mut self, from: &StateIn) -> Result<()>;
}

pub(crate) fn rng_json(r: &ChaCha8Rng) -> Value {
    let seed: String = r.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    json!({"seed": seed, "stream": r.get_stream(), "word_pos": r.get_word_pos().to_string()})
}

pub(crate) fn rng_from_json(v: &Value, path: &Path) -> Result<ChaCha8Rng> {
    let bad = || ckpt_err(path, format!("bad generator state {v}"));
    let hex = v["seed"].as_str().ok_or_else(bad)?;
    if hex.len() != 64 {
        return Err(bad());
    }
    let mut seed = [0u8; 32];
    for (i, b) in seed.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    let mut r = ChaCha8Rng::from_seed(seed);
    r.set_stream(v["stream"].as_u64().ok_or_else(bad)?);
    r.set_word_pos(
        v["word_pos"]
            .as_str()
            .and_then(|s| s.parse::<u128>().ok())
            .ok_or_else(bad)?,
    );
    Ok(r)
}

pub(crate) fn get_u64(m: &Value, key: &str, path: &Path) -> Result<u64> {
    m[key]
        .as_u64()
        .ok_or_else(|| ckpt_err(path, format!("manifest: `{key}` missing")))
}

pub(crate) fn get_f64(m: &Value, key: &str, path: &Path) -> Result<f64> {
    match &m[key] {
        Value::Null => Ok(f64::NAN),
        v => v
            .as_f64()
            .ok_or_else(|| ckpt_err(path, format!("manifest: `{key}` is not a number"))),
    }
}

pub(crate) fn from_json<T: serde::de::DeserializeOwned>(v: &Value, what: &str, path: &Path) -> Result<T> {
    serde_json::from_value(v.clone()).map_err(|e| ckpt_err(path, format!("manifest: {what}: {e}")))
}

/// A number for the manifest; non-finite values as `null` (JSON has none).
pub(crate) fn json_f64(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// The actor, the twin critic, their targets and optimisers, and the critic-step count
/// that schedules the delayed actor updates.
impl Checkpointed for Td3Agent {
    fn save_state(&self, out: &mut StateOut) -> Result<()> {
        let ts = &mut out.tensors;
        ts.params("actor", self.actor.params())?;
        ts.params("actor_target", self.actor_target.params())?;
        ts.params("critic", self.critic.params())?;
        ts.params("critic_target", self.critic_target.params())?;
        ts.adam("opt.actor", self.actor_opt())?;
        ts.adam("opt.critic", self.critic_opt())?;
        out.adam_steps("actor", Some(self.actor_opt().steps()));
        out.adam_steps("critic", Some(self.critic_opt().steps()));
        out.set("critic_steps", json!(self.critic_steps()));
        Ok(())
    }

    fn load_state(&mut self, from: &StateIn) -> Result<()> {
        let st = from.tensors;
        st.params("actor", self.actor.params())?;
        st.params("actor_target", self.actor_target.params())?;
        st.params("critic", self.critic.params())?;
        st.params("critic_target", self.critic_target.params())?;
        st.adam("opt.actor", self.actor_opt_mut(), from.adam_steps("actor")?)?;
        st.adam("opt.critic", self.critic_opt_mut(), from.adam_steps("critic")?)?;
        self.set_critic_steps(from.u64("critic_steps")?);
        Ok(())
    }
}

/// D's parameters, its optimiser and its spectral-norm power-iteration vectors `u, v`.
impl Checkpointed for DiscriminatorLearner {
    fn save_state(&self, out: &mut StateOut) -> Result<()> {
        let ts = &mut out.tensors;
        ts.params("discriminator", self.d.params())?;
        ts.adam("opt.discriminator", self.opt())?;
        for (l, uv) in self.d.sn_vectors().into_iter().enumerate() {
            if let Some((u, v)) = uv {
                ts.f32(format!("sn.{l}.u"), u.dims().to_vec(), &u.to_vec1::<f32>()?);
                ts.f32(format!("sn.{l}.v"), v.dims().to_vec(), &v.to_vec1::<f32>()?);
            }
        }
        out.adam_steps("discriminator", Some(self.opt().steps()));
        Ok(())
    }

    fn load_state(&mut self, from: &StateIn) -> Result<()> {
        let st = from.tensors;
        st.params("discriminator", self.d.params())?;
        st.adam("opt.discriminator", self.opt_mut(), from.adam_steps("discriminator")?)?;
        let mut uv = Vec::new();
        for (l, shapes) in self.d.sn_shapes().into_iter().enumerate() {
            uv.push(match shapes {
                Some((su, sv)) => Some((
                    Tensor::from_vec(st.f32(&format!("sn.{l}.u"))?, su, &Device::Cpu)?,
                    Tensor::from_vec(st.f32(&format!("sn.{l}.v"))?, sv, &Device::Cpu)?,
                )),
                None => None,
            });
        }
        self.d.set_sn_vectors(uv)?;
        Ok(())
    }
}

/// The forward model `f_psi` and its optimiser.
impl Checkpointed for ForwardModelLearner {
    fn save_state(&self, out: &mut StateOut) -> Result<()> {
        out.tensors.params("forward_model", self.model.params())?;
        out.tensors.adam("opt.forward_model", self.opt())?;
        out.adam_steps("forward_model", Some(self.opt().steps()));
        Ok(())
    }

    fn load_state(&mut self, from: &StateIn) -> Result<()> {
        from.tensors.params("forward_model", self.model.params())?;
        from.tensors
            .adam("opt.forward_model", self.opt_mut(), from.adam_steps("forward_model")?)
    }
}

/// The running mean and variance of the observations.
impl Checkpointed for ObsNormalizer {
    fn save_state(&self, out: &mut StateOut) -> Result<()> {
        let rms = out.json(&self.rms)?;
        out.set("normalizer", rms);
        Ok(())
    }

    fn load_state(&mut self, from: &StateIn) -> Result<()> {
        self.rms = from.parse("normalizer")?;
        Ok(())
    }
}
