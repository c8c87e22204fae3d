//! A trained policy on its own: the clean actor `mu_theta` with its observation normaliser,
//! loaded from a training checkpoint or from an exported policy file, and exported so that
//! other tools can run it (the shipped experts in `experts/`).
//!
//! # The exported format (`policy.safetensors`, format `liayn-policy` version 1)
//!
//! | tensor | dtype | shape | |
//! |---|---|---|---|
//! | `obs.mean`, `obs.var` | F64 | `[n]` | running mean and (biased) variance of the observations |
//! | `obs.count` | F64 | `[1]` | how many observations they were computed from |
//! | `action.low`, `action.high` | F64 | `[m]` | the action bounds |
//! | `actor.l{i}.weight` | F32 | `[out, in]` | layer `i` (0-based, input layer first) |
//! | `actor.l{i}.bias` | F32 | `[out]` | |
//! | `actor.l{i}.ln_gain`, `actor.l{i}.ln_shift` | F32 | `[out]` | hidden layers only |
//!
//! The metadata (string map of the safetensors header) holds `format`, `format_version`,
//! `env`, `obs_dim`, `act_dim`, `hidden` (e.g. `300,200`), `activation` (`relu`),
//! `layer_norm_eps`, `obs_clip`, `normalize_obs`, `absorbing_flag` and where the policy
//! came from (`source`, `env_steps`, `eval_return_mean`, `eval_return_std`).
//!
//! The forward pass, for an environment observation `s` (`n` values):
//!
//! ```text
//! x = clip((s - obs.mean) / sqrt(obs.var + 1e-8), -obs_clip, obs_clip)   # if normalize_obs
//! x = [x, 0]                                                             # if absorbing_flag
//! for each hidden layer i:
//!     h = W_i x + b_i
//!     h = ln_gain_i * (h - mean(h)) / sqrt(var(h) + layer_norm_eps) + ln_shift_i
//!     x = relu(h)                          # mean, var over the layer's units, biased var
//! z = W_L x + b_L                          # the last layer: no LayerNorm, no activation
//! a = (high + low) / 2 + (high - low) / 2 * tanh(z)
//! ```
//!
//! `tests/python/test_experts.py` runs the shipped experts with exactly this, in NumPy, in
//! Gymnasium's own environments. [`Policy::export_onnx`] writes the same forward pass as an
//! ONNX model ([`crate::onnx`], docs/deploy.md).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use liayn_core::nets::{ActionBounds, Actor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::SafeTensors;
use serde_json::json;

use crate::tensor_files::{self, Loaded, Tensors};
use crate::config::TrainConfig;
use crate::error::{ckpt_err, io_err, Result};
use crate::worker::{act_clean, ObsNormalizer};

/// The file name of an exported policy inside its directory.
pub const POLICY_FILE: &str = "policy.safetensors";
/// The file name of an ONNX export inside its directory.
pub const ONNX_FILE: &str = "policy.onnx";
/// `format` in the metadata.
pub const FORMAT: &str = "liayn-policy";
/// `format_version` in the metadata.
pub const FORMAT_VERSION: &str = "1";

/// Where an exported policy came from, written into its metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Provenance {
    /// The checkpoint (or run) it was taken from.
    pub source: String,
    pub env_steps: u64,
    /// The evaluation that made it worth keeping: mean and std of the return.
    pub eval_return: Option<(f64, f64)>,
}

/// A trained actor with its observation normaliser: the clean policy `mu_theta`.
pub struct Policy {
    pub env: String,
    pub actor: Actor,
    pub norm: ObsNormalizer,
    pub provenance: Provenance,
}

impl Policy {
    /// Loads a policy from `path`: an exported policy (its `policy.safetensors` or the
    /// directory holding one) or a training checkpoint (see [`crate::checkpoint::resolve`]).
    pub fn load(path: &Path) -> Result<Self> {
        if path.is_file() {
            return Self::load_exported(path);
        }
        if path.join(POLICY_FILE).is_file() {
            return Self::load_exported(&path.join(POLICY_FILE));
        }
        // A behaviour-cloning run directory: no checkpoints, its kept actor in best_policy/.
        let kept = path.join("best_policy").join(POLICY_FILE);
        if !path.join("checkpoints").exists() && !path.join("manifest.json").exists() && kept.is_file() {
            return Self::load_exported(&kept);
        }
        Self::load_checkpoint(path)
    }

    /// The actor of checkpoint `path`.
    pub fn load_checkpoint(path: &Path) -> Result<Self> {
        let dir = tensor_files::resolve(path)?;
        let m = tensor_files::read_manifest(&dir)?;
        let cfg = TrainConfig::from_file(&dir.join("params.yaml"))?;
        let task = cfg.open_task()?;
        let actor = new_actor(&task, cfg.obs_dim(task.spec().obs_dim), cfg.actor_hidden.clone())?;
        let st_path = dir.join("state.safetensors");
        let bytes = std::fs::read(&st_path).map_err(io_err(&st_path))?;
        let st = Loaded {
            st: SafeTensors::deserialize(&bytes).map_err(|e| ckpt_err(&st_path, e.to_string()))?,
            path: &st_path,
        };
        st.params("actor", actor.params())?;
        let mut norm = ObsNormalizer::new(task.spec().obs_dim, cfg.normalize_obs, cfg.absorbing);
        norm.rms = serde_json::from_value(m["normalizer"].clone())
            .map_err(|e| ckpt_err(&dir, format!("manifest: normalizer: {e}")))?;
        let eval = &m["last_eval"];
        Ok(Policy {
            env: cfg.env,
            actor,
            norm,
            provenance: Provenance {
                source: dir.display().to_string(),
                env_steps: m["env_steps"].as_u64().unwrap_or(0),
                eval_return: eval[0].as_f64().zip(eval[1].as_f64()),
            },
        })
    }

    /// A policy exported by [`Policy::export`].
    pub fn load_exported(file: &Path) -> Result<Self> {
        let bytes = std::fs::read(file).map_err(io_err(file))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| {
            if file.extension().is_some_and(|x| x.eq_ignore_ascii_case("onnx")) {
                ckpt_err(
                    file,
                    "an ONNX model (for onnxruntime and the like), not liayn's policy file: give the \
                     policy.safetensors that `liayn export-policy` writes (without --format onnx), or a checkpoint",
                )
            } else {
                ckpt_err(file, format!("not a safetensors file: {e}"))
            }
        })?;
        let meta: HashMap<String, String> = header.metadata().clone().unwrap_or_default();
        let get = |key: &str| {
            meta.get(key)
                .map(String::as_str)
                .ok_or_else(|| ckpt_err(file, format!("metadata `{key}` missing")))
        };
        if get("format")? != FORMAT || get("format_version")? != FORMAT_VERSION {
            return Err(ckpt_err(
                file,
                format!(
                    "format {} version {}, expected {FORMAT} version {FORMAT_VERSION}",
                    get("format")?,
                    get("format_version")?
                ),
            ));
        }
        let parse_bool = |key: &str| -> Result<bool> {
            get(key)?
                .parse()
                .map_err(|_| ckpt_err(file, format!("metadata `{key}` is not true/false")))
        };
        let env = get("env")?.to_owned();
        let task = liayn_env::TaskHandle::open(&env)?;
        let spec = task.spec();
        let hidden = get("hidden")?
            .split(',')
            .filter(|s| !s.is_empty())
            .map(|s| s.trim().parse::<usize>())
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|_| ckpt_err(file, "metadata `hidden` is not a list of sizes"))?;
        if get("activation")? != "relu" {
            return Err(ckpt_err(file, "only relu actors are supported"));
        }
        let (normalize, absorbing) = (parse_bool("normalize_obs")?, parse_bool("absorbing_flag")?);
        let actor = new_actor(&task, spec.obs_dim + absorbing as usize, hidden)?;
        let st = Loaded {
            st: SafeTensors::deserialize(&bytes).map_err(|e| ckpt_err(file, e.to_string()))?,
            path: file,
        };
        let bounds = actor.bounds().clone();
        for (name, want) in [("action.low", &bounds.low), ("action.high", &bounds.high)] {
            if &st.f64(name)? != want {
                return Err(ckpt_err(
                    file,
                    format!("{name} differs from {env}'s action bounds {want:?}"),
                ));
            }
        }
        // Our layers keep [members, out, in] weights and [members, rows, out] affine rows:
        // bias, then LayerNorm gain and shift.
        let vars = actor.params().vars();
        for (i, pair) in vars.chunks_exact(2).enumerate() {
            let (w, p) = (&pair[0], &pair[1]);
            let weight = st.f32(&format!("actor.l{i}.weight"))?;
            let mut affine = st.f32(&format!("actor.l{i}.bias"))?;
            if p.dims()[1] == 3 {
                affine.extend(st.f32(&format!("actor.l{i}.ln_gain"))?);
                affine.extend(st.f32(&format!("actor.l{i}.ln_shift"))?);
            }
            for (what, v, data) in [("weight", w, weight), ("affine", p, affine)] {
                if data.len() != v.elem_count() {
                    return Err(ckpt_err(
                        file,
                        format!(
                            "layer {i} {what}: {} values, the actor of {env} with hidden {:?} needs {}",
                            data.len(),
                            get("hidden")?,
                            v.elem_count()
                        ),
                    ));
                }
                crate::tensor_files::check_weights(file, &format!("actor.l{i}.{what}"), &data)?;
                v.set(&Tensor::from_vec(data, v.shape(), &Device::Cpu)?)?;
            }
        }
        let mut norm = ObsNormalizer::new(spec.obs_dim, normalize, absorbing);
        let (mean, var, count) = (st.f64("obs.mean")?, st.f64("obs.var")?, st.f64("obs.count")?);
        for (name, values) in [("obs.mean", &mean), ("obs.var", &var), ("obs.count", &count)] {
            if let Some(j) = values
                .iter()
                .position(|x| !x.is_finite() || (name != "obs.mean" && *x < 0.0))
            {
                return Err(ckpt_err(file, format!("tensor {name}: value {j} is {}", values[j])));
            }
        }
        if mean.len() != spec.obs_dim || var.len() != spec.obs_dim || count.len() != 1 {
            return Err(ckpt_err(
                file,
                format!("obs.mean/obs.var must have {} values ({env})", spec.obs_dim),
            ));
        }
        let m2: Vec<f64> = var.iter().map(|v| v * count[0]).collect();
        norm.rms = serde_json::from_value(json!({"mean": mean, "m2": m2, "count": count[0]}))
            .map_err(|e| ckpt_err(file, format!("observation statistics: {e}")))?;
        let num = |key: &str| meta.get(key).and_then(|v| v.parse::<f64>().ok());
        Ok(Policy {
            env,
            actor,
            norm,
            provenance: Provenance {
                source: meta.get("source").cloned().unwrap_or_default(),
                env_steps: num("env_steps").unwrap_or(0.0) as u64,
                eval_return: num("eval_return_mean").zip(num("eval_return_std")),
            },
        })
    }

    /// Writes `dir/policy.safetensors` (see the module documentation); returns its path.
    pub fn export(&self, dir: &Path) -> Result<PathBuf> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let file = dir.join(POLICY_FILE);
        let mut t = Tensors::default();
        let rms = &self.norm.rms;
        t.f64("obs.mean", rms.mean());
        t.f64("obs.var", &rms.var());
        t.f64("obs.count", &[rms.count()]);
        let b = self.actor.bounds();
        t.f64("action.low", &b.low);
        t.f64("action.high", &b.high);
        for (i, l) in self.actor_layers()?.into_iter().enumerate() {
            t.f32(format!("actor.l{i}.weight"), vec![l.out, l.inp], &l.weight);
            t.f32(format!("actor.l{i}.bias"), vec![l.out], &l.bias);
            if let Some((gain, shift)) = l.layer_norm {
                t.f32(format!("actor.l{i}.ln_gain"), vec![l.out], &gain);
                t.f32(format!("actor.l{i}.ln_shift"), vec![l.out], &shift);
            }
        }
        let meta = self.metadata();
        // Whole or not at all: a reader never sees a half-written file.
        let tmp = dir.join(format!(".{POLICY_FILE}.tmp"));
        // A folder we cannot write into is reported as the policy file we were asked for,
        // before the serializer's own temporary file gets in the message.
        std::fs::File::create(&tmp).map_err(io_err(&file))?;
        t.write_with(&tmp, Some(meta))?;
        // safetensors creates files readable by their owner only; this one is to be shared.
        let shared = std::os::unix::fs::PermissionsExt::from_mode(0o644);
        std::fs::set_permissions(&tmp, shared).map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, &file).map_err(io_err(&file))?;
        Ok(file)
    }

    /// The metadata of the exported formats (see the module documentation).
    fn metadata(&self) -> HashMap<String, String> {
        let cfg = self.actor.mlp().config();
        let b = self.actor.bounds();
        let hidden: Vec<String> = cfg.hidden.iter().map(|h| h.to_string()).collect();
        let mut meta: HashMap<String, String> = [
            ("format", FORMAT.to_owned()),
            ("format_version", FORMAT_VERSION.to_owned()),
            ("env", self.env.clone()),
            ("obs_dim", self.norm.rms.dim().to_string()),
            ("act_dim", b.dim().to_string()),
            ("hidden", hidden.join(",")),
            ("activation", "relu".to_owned()),
            ("layer_norm_eps", liayn_core::ops::LAYER_NORM_EPS.to_string()),
            ("obs_clip", liayn_core::normalizer::NORMALIZER_CLIP.to_string()),
            ("normalize_obs", self.norm.enabled.to_string()),
            ("absorbing_flag", self.norm.absorbing.to_string()),
            ("source", self.provenance.source.clone()),
            ("env_steps", self.provenance.env_steps.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
        if let Some((mean, std)) = self.provenance.eval_return {
            meta.insert("eval_return_mean".into(), mean.to_string());
            meta.insert("eval_return_std".into(), std.to_string());
        }
        meta
    }

    /// The actor's layers as its parameters hold them, input layer first: per layer a
    /// weight `[out, inp]` and a row block of bias, then LayerNorm gain and shift on the
    /// hidden layers. The one walk of the parameters that both export formats read.
    fn actor_layers(&self) -> Result<Vec<crate::onnx::Layer<f32>>> {
        let mut layers = Vec::new();
        for pair in self.actor.params().vars().chunks_exact(2) {
            let (w, p) = (pair[0].as_tensor(), pair[1].as_tensor());
            let (out, inp) = (w.dims()[1], w.dims()[2]);
            let rows: Vec<f32> = p.flatten_all()?.to_vec1()?;
            layers.push(crate::onnx::Layer {
                weight: w.flatten_all()?.to_vec1()?,
                out,
                inp,
                bias: rows[..out].to_vec(),
                layer_norm: (p.dims()[1] == 3).then(|| (rows[out..2 * out].to_vec(), rows[2 * out..].to_vec())),
            });
        }
        Ok(layers)
    }

    /// The actor's layers in float64 (the weights are float32 and convert exactly).
    fn layers(&self) -> Result<Vec<crate::onnx::Layer>> {
        Ok(self.actor_layers()?.into_iter().map(crate::onnx::Layer::widened).collect())
    }

    /// Writes `dir/policy.onnx` (see [`crate::onnx`]); returns its path.
    pub fn export_onnx(&self, dir: &Path, dtype: crate::onnx::OnnxDtype) -> Result<PathBuf> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let file = dir.join(ONNX_FILE);
        let rms = &self.norm.rms;
        let normalizer = self.norm.enabled.then(|| {
            let std = rms.var().iter().map(|v| (v + 1e-8).sqrt()).collect();
            (rms.mean().to_vec(), std, liayn_core::normalizer::NORMALIZER_CLIP)
        });
        let b = self.actor.bounds();
        let graph = crate::onnx::PolicyGraph {
            obs_dim: rms.dim(),
            normalizer,
            layers: self.layers()?,
            layer_norm_eps: liayn_core::ops::LAYER_NORM_EPS,
            low: b.low.clone(),
            high: b.high.clone(),
            metadata: self.metadata().into_iter().collect(),
        };
        let bytes = crate::onnx::model_bytes(&graph, dtype);
        let tmp = dir.join(format!(".{ONNX_FILE}.tmp"));
        std::fs::write(&tmp, bytes).map_err(io_err(&file))?;
        std::fs::rename(&tmp, &file).map_err(io_err(&file))?;
        Ok(file)
    }

    /// `mu_theta(s)` for one env observation.
    pub fn act(&self, obs: &[f64]) -> Result<Vec<f64>> {
        act_clean(&self.actor, self.norm.input(obs))
    }

    /// Whether this policy (from `source`, for messages) can run on `task`. Sizes that
    /// differ are an error. Sizes that agree say nothing of what the numbers mean
    /// (HalfCheetah's and Walker2d's are both 17 and 6), so another task than the policy's
    /// own is `Ok(Some(why))`, for the caller to refuse unless forced; its own is `Ok(None)`.
    pub fn mismatch_with(&self, source: &str, task: &liayn_env::EnvSpec) -> std::result::Result<Option<String>, String> {
        let theirs = liayn_env::spec(&self.env).map_err(|e| e.to_string())?;
        if (theirs.obs_dim, theirs.act_dim) != (task.obs_dim, task.act_dim) {
            return Err(format!(
                "the policy {source} is for {} ({} observations, {} actions), the task {} has {} and {}",
                theirs.name, theirs.obs_dim, theirs.act_dim, task.name, task.obs_dim, task.act_dim
            ));
        }
        Ok((theirs.name != task.name).then(|| {
            format!(
                "the policy {source} was trained on {}, not on the task {} (the sizes agree: {} observations, {} actions)",
                theirs.name, task.name, task.obs_dim, task.act_dim
            )
        }))
    }
}

/// An actor of `env`'s action bounds, initialised (its weights are overwritten next).
fn new_actor(task: &liayn_env::TaskHandle, input: usize, hidden: Vec<usize>) -> Result<Actor> {
    let e = liayn_env::Env::with_task(task, 0)?;
    let bounds = ActionBounds {
        low: e.action_low().to_vec(),
        high: e.action_high().to_vec(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    Ok(Actor::new(input, bounds, hidden, DType::F32, &Device::Cpu, &mut rng)?)
}
