//! Checkpoints that resume exactly: `run_dir/checkpoints/step_<env steps>/` holds
//!
//! - `state.safetensors`: every network's parameters (online and target), every Adam's
//!   moments, the discriminator's spectral-norm `u, v`, the forward model `f_psi` (if any),
//!   the demonstration pairs, and per
//!   worker its replay (obs, action, next obs, terminal, episode end, task reward), its
//!   perturbed actor and the actions of its current episode;
//! - `manifest.json`: counters, Adam step counts, the normaliser, PURPLE's running moments
//!   (if any), the parameter-noise scale,
//!   the OU states, every random generator's state (ChaCha8 seed, stream, word position),
//!   each worker's episode index and current observation;
//! - `params.yaml`: the configuration (the run's own file format).
//!
//! Each part of the trainer writes and reads its own share (`state::Checkpointed`:
//! the agent, D, the forward model, the normaliser, each worker, the progress counters,
//! the evaluation record); this module composes them, adds what belongs to the run as a
//! whole (the demonstrations, PURPLE, the parameter noise, the learner's generator, the
//! metrics accumulator), and owns the directory, its atomic rename and the pruning.
//!
//! `run_dir/checkpoints/latest` names the newest. Resuming rebuilds a trainer from the
//! configuration and overwrites every piece of state; each worker's current episode is
//! replayed from its reset with its saved actions and must land on the saved observation
//! bit for bit (see [`crate::worker`]). A checkpoint is written to a temporary folder and
//! renamed, so a crash leaves the previous one intact.

use std::path::{Path, PathBuf};

use liayn_core::noise::AdaptiveParamNoise;
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use serde_json::{json, Value};

use crate::config::TrainConfig;
use crate::demos::ExpertData;
use crate::error::{ckpt_err, io_err, Result, TrainError};
pub use crate::policy::Policy;
pub use crate::tensor_files::{resolve, FORMAT_VERSION, MAX_WEIGHT_MAGNITUDE};
use crate::state::{from_json, get_f64, get_u64, json_f64, rng_from_json, rng_json, StateIn, StateOut};
use crate::tensor_files::{read_manifest, Loaded};
use crate::trainer::Trainer;

/// Writes a checkpoint of `t` under `run_dir/checkpoints/`; returns its directory.
pub fn save(t: &Trainer, run_dir: &Path, elapsed_s: f64, csv_rows: u64) -> Result<PathBuf> {
    save_with(t, run_dir, elapsed_s, csv_rows, Value::Null)
}

/// [`save`], with `node` (the state of whoever drives the trainer, e.g. the learner node's
/// weight versions) kept in the manifest under `"node"`; [`node_state`] reads it back.
pub fn save_with(t: &Trainer, run_dir: &Path, elapsed_s: f64, csv_rows: u64, node: Value) -> Result<PathBuf> {
    let root = run_dir.join("checkpoints");
    std::fs::create_dir_all(&root).map_err(io_err(&root))?;
    let name = format!("step_{:012}", t.env_steps());
    let dir = root.join(&name);
    let tmp = root.join(format!(".tmp_{name}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    let mut out = StateOut::new(&tmp);
    t.save_parts(&mut out)?;
    let (sums, counts): (Vec<f64>, Vec<f64>) =
        t.acc.state().iter().map(|&(s, n)| (s, n as f64)).unzip();
    out.tensors.f64("metrics.sums", &sums);
    out.tensors.f64("metrics.counts", &counts);
    if let Some(e) = &t.expert {
        out.tensors.f32("expert.pairs", vec![e.rows, e.width], &e.pairs);
    }
    out.tensors.write(&tmp.join("state.safetensors"))?;
    let purple = t.purple.as_ref().map(|p| out.json(p)).transpose()?;
    let param_noise = out.json(&t.param_noise)?;
    for (key, value) in [
        ("format_version", json!(FORMAT_VERSION)),
        ("env", json!(t.cfg.env)),
        ("csv_rows", json!(csv_rows)),
        ("elapsed_s", json!(elapsed_s)),
        ("purple", json!(purple)),
        ("param_noise", param_noise),
        ("last_distance", json_f64(t.last_distance)),
        (
            "expert",
            json!(t.expert.as_ref().map(|e| json!({"return_mean": e.return_mean, "return_std": e.return_std, "trajectories": e.trajectories}))),
        ),
        ("learner_rng", rng_json(&t.learner_rng)),
        ("node", node),
    ] {
        out.set(key, value);
    }
    let manifest = Value::Object(out.manifest);
    let text =
        serde_json::to_string_pretty(&manifest).map_err(|e| ckpt_err(&tmp, e.to_string()))?;
    std::fs::write(tmp.join("manifest.json"), text).map_err(io_err(tmp.join("manifest.json")))?;
    std::fs::write(tmp.join("params.yaml"), t.cfg.to_yaml())
        .map_err(io_err(tmp.join("params.yaml")))?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
    }
    std::fs::rename(&tmp, &dir).map_err(io_err(&dir))?;
    // `latest` is replaced whole (a rename), never left half written.
    let (latest, latest_tmp) = (root.join("latest"), root.join(".latest.tmp"));
    std::fs::write(&latest_tmp, format!("{name}\n")).map_err(io_err(&latest_tmp))?;
    std::fs::rename(&latest_tmp, &latest).map_err(io_err(&latest))?;
    prune(&root, t.cfg.checkpoint_keep)?;
    Ok(dir)
}

/// Keeps the newest `keep` checkpoints.
fn prune(root: &Path, keep: usize) -> Result<()> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(io_err(root))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("step_"))
        })
        .collect();
    dirs.sort();
    let n = dirs.len().saturating_sub(keep);
    for d in &dirs[..n] {
        std::fs::remove_dir_all(d).map_err(io_err(d))?;
    }
    Ok(())
}

/// What [`save_with`] kept under `"node"` in checkpoint `path` (see [`resolve`]);
/// `Value::Null` for a checkpoint written by [`save`].
pub fn node_state(path: &Path) -> Result<Value> {
    let dir = resolve(path)?;
    Ok(read_manifest(&dir)?.get("node").cloned().unwrap_or(Value::Null))
}

/// The run directory a checkpoint directory belongs to (`run/checkpoints/step_x` -> `run`).
pub fn run_dir_of(ckpt: &Path) -> Option<PathBuf> {
    Some(ckpt.parent()?.parent()?.to_owned())
}

/// [`load`] of the newest checkpoint of a run that loads: the one `latest` names, else
/// (it is damaged: truncated, NaN weights, ...) the previous ones, newest first, each
/// failure logged with its reason and the one used named. `path` naming one checkpoint
/// itself loads that one only. Returns the trainer and the checkpoint it came from.
pub fn load_newest_intact(path: &Path, adjust: impl Fn(&mut TrainConfig)) -> Result<(Trainer, PathBuf)> {
    if path.join("manifest.json").is_file() {
        return Ok((load(path, adjust)?, path.to_owned()));
    }
    let (named, candidates) = resume_candidates(path);
    if let (Err(e), Some(first)) = (&named, candidates.first()) {
        eprintln!(
            "liayn_train: {e}; resuming from the newest checkpoint folder instead, {}",
            first.display()
        );
    }
    let mut first_err = None;
    for (k, dir) in candidates.iter().enumerate() {
        match load(dir, &adjust) {
            Ok(t) => {
                if k > 0 {
                    eprintln!(
                        "liayn_train: resuming from {}, the newest checkpoint that loads (the newer ones are damaged)",
                        dir.display()
                    );
                }
                return Ok((t, dir.clone()));
            }
            Err(e) => {
                eprintln!("liayn_train: checkpoint {} cannot be resumed: {e}", dir.display());
                first_err.get_or_insert(e);
            }
        }
    }
    Err(match (named, first_err) {
        (Err(e), None) => e,
        (_, Some(e)) => e,
        (Ok(_), None) => ckpt_err(path, "no checkpoint to resume"),
    })
}

/// The checkpoints a resume of run directory `path` tries, newest first: the one
/// `checkpoints/latest` names (if it names one), then every `step_*` folder with a
/// manifest. Also what `latest` resolved to (its error: missing, empty, dangling).
fn resume_candidates(path: &Path) -> (Result<PathBuf>, Vec<PathBuf>) {
    let named = resolve(path);
    let root = [path.join("checkpoints"), path.to_owned()]
        .into_iter()
        .find(|r| r.join("latest").is_file())
        .unwrap_or_else(|| path.join("checkpoints"));
    let mut candidates: Vec<PathBuf> = named.iter().cloned().collect();
    let mut older: Vec<PathBuf> = std::fs::read_dir(&root)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("step_")))
                .filter(|p| p.join("manifest.json").is_file())
                .collect()
        })
        .unwrap_or_default();
    older.sort(); // step_<zero-padded env steps>: name order is age order
    candidates.extend(older.into_iter().rev().filter(|p| named.as_ref().map_or(true, |n| n != p)));
    (named, candidates)
}

/// Refuses a resume whose run directory has less room than checkpoint `ckpt` takes (a
/// resume on a full disk once trained 400 iterations before its first checkpoint failed).
pub fn check_room_for_a_checkpoint(run_dir: &Path, ckpt: &Path) -> Result<()> {
    let size: u64 = std::fs::read_dir(ckpt)
        .map_err(io_err(ckpt))?
        .filter_map(|e| e.ok()?.metadata().ok())
        .filter(|m| m.is_file())
        .map(|m| m.len())
        .sum();
    let Some(free) = free_bytes(run_dir) else {
        return Ok(()); // a file system that does not say: the first checkpoint will
    };
    room_for(run_dir, ckpt, size, free)
}

/// The rule of [`check_room_for_a_checkpoint`]: the checkpoint's size and a tenth more.
fn room_for(run_dir: &Path, ckpt: &Path, size: u64, free: u64) -> Result<()> {
    if free < size + size / 10 {
        return Err(ckpt_err(
            run_dir,
            format!(
                "{:.1} MB free on its file system, and a checkpoint takes {:.1} MB ({}): free some space before resuming",
                free as f64 / 1e6,
                size as f64 / 1e6,
                ckpt.display()
            ),
        ));
    }
    Ok(())
}

/// Bytes an unprivileged writer may still use on `dir`'s file system.
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `st` a statvfs the call fills.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// The run's own saved configuration, as a resume of `path` will take it: the
/// `params.yaml` of the newest checkpoint a resume tries that has one that reads (the
/// settings are the run's whichever checkpoint the resume falls back to), and that
/// checkpoint.
pub fn saved_config(path: &Path) -> Result<(TrainConfig, PathBuf)> {
    let candidates = if path.join("manifest.json").is_file() {
        vec![path.to_owned()]
    } else {
        resume_candidates(path).1
    };
    let mut first_err = None;
    for dir in candidates {
        match TrainConfig::from_file(&dir.join("params.yaml")) {
            Ok(cfg) => return Ok((cfg, dir)),
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    Err(match first_err {
        Some(e) => e.into(),
        None => ckpt_err(path, "no checkpoint to resume (no checkpoints/step_* folder with a manifest)"),
    })
}

/// Rebuilds the trainer of checkpoint `path` (see [`resolve`]). `adjust` may change the
/// configuration's non-algorithmic fields first (e.g. extend `total_env_steps`).
pub fn load(path: &Path, adjust: impl FnOnce(&mut TrainConfig)) -> Result<Trainer> {
    let dir = resolve(path)?;
    let m = read_manifest(&dir)?;
    let mut cfg = TrainConfig::from_file(&dir.join("params.yaml"))?;
    adjust(&mut cfg);
    // A checkpoint of a trainer without the forward model (its params.yaml predates the
    // `forward_model.*` keys, whose default is on) resumes without one, as it ran.
    if cfg.uses_forward_model() && m["adam_t"]["forward_model"].is_null() {
        if cfg.uses_purple() {
            return Err(ckpt_err(
                &dir,
                "purple.enabled but the checkpoint holds no forward model",
            ));
        }
        cfg.fm_enabled = false;
    }
    let st_path = dir.join("state.safetensors");
    let bytes = std::fs::read(&st_path).map_err(io_err(&st_path))?;
    let st = Loaded {
        st: SafeTensors::deserialize(&bytes).map_err(|e| ckpt_err(&st_path, e.to_string()))?,
        path: &st_path,
    };
    let expert = load_expert(&cfg, &st, &m, &dir)?;
    let mut t = Trainer::new(cfg, expert)?;
    let saved_workers = m["workers"].as_array().map_or(0, Vec::len);
    if saved_workers != t.workers.len() {
        return Err(ckpt_err(
            &dir,
            format!("{saved_workers} workers saved, the configuration has {}", t.workers.len()),
        ));
    }
    let from = StateIn {
        tensors: &st,
        manifest: &m,
        dir: &dir,
    };
    t.load_parts(&from)?;
    if let Some(p) = t.purple.as_mut() {
        *p = from_json::<liayn_core::purple::Purple>(&m["purple"], "purple", &dir)?;
        if p.config() != &t.cfg.purple_config() {
            return Err(ckpt_err(&dir, "PURPLE's saved options differ from params.yaml"));
        }
    }
    let (sums, counts) = (st.f64("metrics.sums")?, st.f64("metrics.counts")?);
    t.acc = crate::metrics::Accumulator::from_state(
        sums.into_iter()
            .zip(counts)
            .map(|(s, n)| (s, n as u64))
            .collect(),
    )
    .ok_or_else(|| ckpt_err(&st_path, "metrics accumulator of another width"))?;
    t.param_noise = from_json::<AdaptiveParamNoise>(&m["param_noise"], "param_noise", &dir)?;
    t.learner_rng = rng_from_json(&m["learner_rng"], &dir)?;
    t.last_distance = get_f64(&m, "last_distance", &dir)?;
    Ok(t)
}

/// The demonstration pairs D trains on, as saved (imitation).
fn load_expert(cfg: &TrainConfig, st: &Loaded, m: &Value, dir: &Path) -> Result<Option<ExpertData>> {
    Ok(match cfg.mode {
        crate::config::Mode::TaskReward | crate::config::Mode::BehaviourCloning | crate::config::Mode::Gail => None,
        crate::config::Mode::Imitation => {
            let pairs = st.f32("expert.pairs")?;
            let shape = st.view("expert.pairs", Dtype::F32)?.shape().to_vec();
            let e = &m["expert"];
            Some(ExpertData {
                rows: shape[0],
                width: shape[1],
                pairs,
                return_mean: get_f64(e, "return_mean", dir)?,
                return_std: get_f64(e, "return_std", dir)?,
                trajectories: get_u64(e, "trajectories", dir)? as usize,
            })
        }
    })
}

impl From<safetensors::SafeTensorError> for TrainError {
    fn from(e: safetensors::SafeTensorError) -> Self {
        ckpt_err(PathBuf::new(), e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resume_needs_room_for_a_checkpoint() {
        let (run, ckpt) = (Path::new("/r"), Path::new("/r/checkpoints/step_1"));
        let e = room_for(run, ckpt, 10_000_000, 9_000_000).unwrap_err().to_string();
        assert!(e.contains("/r") && e.contains("9.0 MB free") && e.contains("takes 10.0 MB"), "{e}");
        assert!(room_for(run, ckpt, 10_000_000, 12_000_000).is_ok());
        // The file system says how much room it has.
        assert!(free_bytes(&std::env::temp_dir()).is_some_and(|b| b > 0));
    }
}
