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
//! `run_dir/checkpoints/latest` names the newest. Resuming rebuilds a trainer from the
//! configuration and overwrites every piece of state; each worker's current episode is
//! replayed from its reset with its saved actions and must land on the saved observation
//! bit for bit (see [`crate::worker`]). A checkpoint is written to a temporary folder and
//! renamed, so a crash leaves the previous one intact.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use liayn_core::noise::{AdaptiveParamNoise, OrnsteinUhlenbeck};
use liayn_core::normalizer::RunningMeanStd;
use liayn_core::replay::Transition;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use serde_json::{json, Value};

use crate::config::TrainConfig;
use crate::demos::ExpertData;
use crate::error::{ckpt_err, io_err, Result, TrainError};
pub use crate::policy::Policy;
pub use crate::tensor_files::{resolve, FORMAT_VERSION, MAX_WEIGHT_MAGNITUDE};
use crate::tensor_files::{read_manifest, Loaded, Tensors};
use crate::trainer::Trainer;

fn rng_json(r: &ChaCha8Rng) -> Value {
    let seed: String = r.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    json!({"seed": seed, "stream": r.get_stream(), "word_pos": r.get_word_pos().to_string()})
}

fn rng_from_json(v: &Value, path: &Path) -> Result<ChaCha8Rng> {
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

fn get_u64(m: &Value, key: &str, path: &Path) -> Result<u64> {
    m[key]
        .as_u64()
        .ok_or_else(|| ckpt_err(path, format!("manifest: `{key}` missing")))
}

fn get_f64(m: &Value, key: &str, path: &Path) -> Result<f64> {
    match &m[key] {
        Value::Null => Ok(f64::NAN),
        v => v
            .as_f64()
            .ok_or_else(|| ckpt_err(path, format!("manifest: `{key}` is not a number"))),
    }
}

fn from_json<T: serde::de::DeserializeOwned>(v: &Value, what: &str, path: &Path) -> Result<T> {
    serde_json::from_value(v.clone()).map_err(|e| ckpt_err(path, format!("manifest: {what}: {e}")))
}

fn json_f64(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// Writes a checkpoint of `t` under `run_dir/checkpoints/`; returns its directory.
pub fn save(t: &Trainer, run_dir: &Path, elapsed_s: f64, csv_rows: u64) -> Result<PathBuf> {
    save_with(t, run_dir, elapsed_s, csv_rows, Value::Null)
}

/// [`save`], with `node` (the state of whoever drives the trainer, e.g. the learner node's
/// weight versions) kept in the manifest under `"node"`; [`node_state`] reads it back.
pub fn save_with(t: &Trainer, run_dir: &Path, elapsed_s: f64, csv_rows: u64, node: Value) -> Result<PathBuf> {
    let root = run_dir.join("checkpoints");
    std::fs::create_dir_all(&root).map_err(io_err(&root))?;
    let name = format!("step_{:012}", t.env_steps);
    let dir = root.join(&name);
    let tmp = root.join(format!(".tmp_{name}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    let mut ts = Tensors::default();
    ts.params("actor", t.agent.actor.params())?;
    ts.params("actor_target", t.agent.actor_target.params())?;
    ts.params("critic", t.agent.critic.params())?;
    ts.params("critic_target", t.agent.critic_target.params())?;
    ts.adam("opt.actor", t.agent.actor_opt())?;
    ts.adam("opt.critic", t.agent.critic_opt())?;
    if let Some(d) = &t.disc {
        ts.params("discriminator", d.d.params())?;
        ts.adam("opt.discriminator", d.opt())?;
        for (l, uv) in d.d.sn_vectors().into_iter().enumerate() {
            if let Some((u, v)) = uv {
                ts.f32(format!("sn.{l}.u"), u.dims().to_vec(), &u.to_vec1::<f32>()?);
                ts.f32(format!("sn.{l}.v"), v.dims().to_vec(), &v.to_vec1::<f32>()?);
            }
        }
    }
    if let Some(fm) = &t.forward_model {
        ts.params("forward_model", fm.model.params())?;
        ts.adam("opt.forward_model", fm.opt())?;
    }
    if let Some(e) = &t.expert {
        ts.f32("expert.pairs", vec![e.rows, e.width], &e.pairs);
    }
    let mut workers = Vec::new();
    for w in &t.workers {
        let p = format!("w{}", w.rank);
        let (len, o, a) = (w.replay.len(), w.replay.obs_dim(), w.replay.act_dim());
        let (mut obs, mut act, mut next) = (
            Vec::with_capacity(len * o),
            Vec::with_capacity(len * a),
            Vec::with_capacity(len * o),
        );
        let (mut term, mut end) = (Vec::with_capacity(len), Vec::with_capacity(len));
        for k in 0..len {
            let tr = w
                .replay
                .get(k)
                .ok_or_else(|| ckpt_err(&tmp, "replay shorter than its length"))?;
            obs.extend(tr.obs);
            act.extend(tr.action);
            next.extend(tr.next_obs);
            term.push(tr.terminal as u8);
            end.push(tr.episode_end as u8);
        }
        ts.f32(format!("{p}.replay.obs"), vec![len, o], &obs);
        ts.f32(format!("{p}.replay.action"), vec![len, a], &act);
        ts.f32(format!("{p}.replay.next_obs"), vec![len, o], &next);
        ts.u8(format!("{p}.replay.terminal"), term);
        ts.u8(format!("{p}.replay.episode_end"), end);
        if let Some(r) = &w.task_rewards {
            let r: Vec<f32> = r.iter().copied().collect();
            ts.f32(format!("{p}.replay.task_reward"), vec![r.len()], &r);
        }
        if let Some(pa) = &w.perturbed {
            ts.params(&format!("{p}.perturbed"), pa.params())?;
        }
        ts.f64(format!("{p}.episode_actions"), &w.episode_actions);
        ts.f64(format!("{p}.obs"), &w.obs);
        workers.push(json!({
            "rank": w.rank,
            "episode": w.episode,
            "env_steps": w.env_steps,
            "episode_return": w.episode_return,
            "rng": rng_json(&w.rng),
            "ou": w.ou.as_ref().map(serde_json::to_value).transpose().map_err(|e| ckpt_err(&tmp, e.to_string()))?,
            "finished": w.finished.iter().map(|(r, l)| json!([r, l])).collect::<Vec<_>>(),
        }));
    }
    let (sums, counts): (Vec<f64>, Vec<f64>) =
        t.acc.state().iter().map(|&(s, n)| (s, n as f64)).unzip();
    ts.f64("metrics.sums", &sums);
    ts.f64("metrics.counts", &counts);
    ts.write(&tmp.join("state.safetensors"))?;
    let manifest = json!({
        "format_version": FORMAT_VERSION,
        "env": t.cfg.env,
        "iteration": t.iteration,
        "env_steps": t.env_steps,
        "evaluations": t.evaluations,
        "csv_rows": csv_rows,
        "elapsed_s": elapsed_s,
        "next_checkpoint": t.next_checkpoint,
        "critic_steps": t.agent.critic_steps(),
        "adam_t": {
            "actor": t.agent.actor_opt().steps(),
            "critic": t.agent.critic_opt().steps(),
            "discriminator": t.disc.as_ref().map(|d| d.opt().steps()),
            "forward_model": t.forward_model.as_ref().map(|f| f.opt().steps()),
        },
        "purple": t.purple.as_ref().map(serde_json::to_value).transpose().map_err(|e| ckpt_err(&tmp, e.to_string()))?,
        "normalizer": serde_json::to_value(&t.norm.rms).map_err(|e| ckpt_err(&tmp, e.to_string()))?,
        "param_noise": serde_json::to_value(&t.param_noise).map_err(|e| ckpt_err(&tmp, e.to_string()))?,
        "last_distance": json_f64(t.last_distance),
        "best_eval_return": json_f64(t.best_eval_return),
        "last_eval": t.last_eval.as_ref().map(|e| json!([json_f64(e.return_mean), json_f64(e.return_std), json_f64(e.length_mean), json_f64(e.c_validity)])),
        "expert": t.expert.as_ref().map(|e| json!({"return_mean": e.return_mean, "return_std": e.return_std, "trajectories": e.trajectories})),
        "learner_rng": rng_json(&t.learner_rng),
        "workers": workers,
        "node": node,
    });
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
    load_networks(&mut t, &st, &m, &dir)?;
    let (sums, counts) = (st.f64("metrics.sums")?, st.f64("metrics.counts")?);
    t.acc = crate::metrics::Accumulator::from_state(
        sums.into_iter()
            .zip(counts)
            .map(|(s, n)| (s, n as u64))
            .collect(),
    )
    .ok_or_else(|| ckpt_err(&st_path, "metrics accumulator of another width"))?;
    t.norm.rms = from_json::<RunningMeanStd>(&m["normalizer"], "normalizer", &dir)?;
    t.param_noise = from_json::<AdaptiveParamNoise>(&m["param_noise"], "param_noise", &dir)?;
    t.learner_rng = rng_from_json(&m["learner_rng"], &dir)?;
    t.iteration = get_u64(&m, "iteration", &dir)?;
    t.env_steps = get_u64(&m, "env_steps", &dir)?;
    t.evaluations = get_u64(&m, "evaluations", &dir)?;
    t.elapsed_before_s = get_f64(&m, "elapsed_s", &dir)?;
    t.next_checkpoint = get_u64(&m, "next_checkpoint", &dir)?;
    t.last_distance = get_f64(&m, "last_distance", &dir)?;
    t.best_eval_return = match get_f64(&m, "best_eval_return", &dir)? {
        x if x.is_nan() => f64::NEG_INFINITY,
        x => x,
    };
    t.last_eval = m["last_eval"].as_array().map(|v| {
        let f = |i: usize| v.get(i).and_then(Value::as_f64).unwrap_or(f64::NAN);
        crate::trainer::EvalResult {
            return_mean: f(0),
            return_std: f(1),
            length_mean: f(2),
            c_validity: f(3),
            returns: Vec::new(),
            lengths: Vec::new(),
        }
    });
    let ws = m["workers"]
        .as_array()
        .ok_or_else(|| ckpt_err(&dir, "manifest: no workers"))?;
    if ws.len() != t.workers.len() {
        return Err(ckpt_err(
            &dir,
            format!(
                "{} workers saved, the configuration has {}",
                ws.len(),
                t.workers.len()
            ),
        ));
    }
    for (w, wm) in t.workers.iter_mut().zip(ws) {
        load_worker(w, wm, &st, &dir)?;
    }
    Ok(t)
}

/// The demonstration pairs D trains on, as saved (imitation).
fn load_expert(cfg: &TrainConfig, st: &Loaded, m: &Value, dir: &Path) -> Result<Option<ExpertData>> {
    Ok(match cfg.mode {
        crate::config::Mode::TaskReward | crate::config::Mode::BehaviourCloning => None,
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

/// The networks and their optimisers' states: the agent's, D's (with its spectral-norm
/// vectors), the forward model's, and PURPLE's moments.
fn load_networks(t: &mut Trainer, st: &Loaded, m: &Value, dir: &Path) -> Result<()> {
    st.params("actor", t.agent.actor.params())?;
    st.params("actor_target", t.agent.actor_target.params())?;
    st.params("critic", t.agent.critic.params())?;
    st.params("critic_target", t.agent.critic_target.params())?;
    let at = &m["adam_t"];
    st.adam(
        "opt.actor",
        t.agent.actor_opt_mut(),
        get_u64(at, "actor", dir)?,
    )?;
    st.adam(
        "opt.critic",
        t.agent.critic_opt_mut(),
        get_u64(at, "critic", dir)?,
    )?;
    t.agent.set_critic_steps(get_u64(&m, "critic_steps", dir)?);
    if let Some(d) = t.disc.as_mut() {
        st.params("discriminator", d.d.params())?;
        st.adam(
            "opt.discriminator",
            d.opt_mut(),
            get_u64(at, "discriminator", dir)?,
        )?;
        let mut uv = Vec::new();
        for (l, shapes) in d.d.sn_shapes().into_iter().enumerate() {
            uv.push(match shapes {
                Some((su, sv)) => Some((
                    Tensor::from_vec(st.f32(&format!("sn.{l}.u"))?, su, &Device::Cpu)?,
                    Tensor::from_vec(st.f32(&format!("sn.{l}.v"))?, sv, &Device::Cpu)?,
                )),
                None => None,
            });
        }
        d.d.set_sn_vectors(uv)?;
    }
    if let Some(fm) = t.forward_model.as_mut() {
        st.params("forward_model", fm.model.params())?;
        st.adam(
            "opt.forward_model",
            fm.opt_mut(),
            get_u64(at, "forward_model", dir)?,
        )?;
    }
    if let Some(p) = t.purple.as_mut() {
        *p = from_json::<liayn_core::purple::Purple>(&m["purple"], "purple", dir)?;
        if p.config() != &t.cfg.purple_config() {
            return Err(ckpt_err(
                dir,
                "PURPLE's saved options differ from params.yaml",
            ));
        }
    }
    Ok(())
}

/// One worker as saved: its replay, perturbed actor, counters, generator, OU state and
/// the episode in progress (replayed to the saved observation).
fn load_worker(w: &mut crate::worker::Worker, wm: &Value, st: &Loaded, dir: &Path) -> Result<()> {
    let p = format!("w{}", w.rank);
    let (o, a) = (w.replay.obs_dim(), w.replay.act_dim());
    let (obs, act, next) = (
        st.f32(&format!("{p}.replay.obs"))?,
        st.f32(&format!("{p}.replay.action"))?,
        st.f32(&format!("{p}.replay.next_obs"))?,
    );
    let (term, end) = (
        st.u8(&format!("{p}.replay.terminal"))?,
        st.u8(&format!("{p}.replay.episode_end"))?,
    );
    let rewards = match w.task_rewards {
        Some(_) => Some(st.f32(&format!("{p}.replay.task_reward"))?),
        None => None,
    };
    let len = term.len();
    if obs.len() != len * o || act.len() != len * a || next.len() != len * o || end.len() != len
    {
        return Err(ckpt_err(
            st.path,
            format!("{p}: replay arrays of inconsistent sizes"),
        ));
    }
    for k in 0..len {
        let tr = Transition {
            obs: obs[k * o..(k + 1) * o].to_vec(),
            action: act[k * a..(k + 1) * a].to_vec(),
            next_obs: next[k * o..(k + 1) * o].to_vec(),
            terminal: term[k] != 0,
            episode_end: end[k] != 0,
        };
        w.push(&tr, rewards.as_ref().map_or(0.0, |r| r[k]))?;
    }
    if let Some(pa) = &w.perturbed {
        st.params(&format!("{p}.perturbed"), pa.params())?;
    }
    w.episode = get_u64(wm, "episode", dir)?;
    w.env_steps = get_u64(wm, "env_steps", dir)?;
    w.episode_return = get_f64(wm, "episode_return", dir)?;
    w.rng = rng_from_json(&wm["rng"], dir)?;
    if let Some(ou) = w.ou.as_mut() {
        *ou = from_json::<OrnsteinUhlenbeck>(&wm["ou"], "ou", dir)?;
    }
    w.finished = wm["finished"]
        .as_array()
        .map(|v| {
            v.iter()
                .filter_map(|x| Some((x[0].as_f64()?, x[1].as_u64()? as usize)))
                .collect()
        })
        .unwrap_or_default();
    let expect = st.f64(&format!("{p}.obs"))?;
    w.replay_episode(st.f64(&format!("{p}.episode_actions"))?, &expect)
        .map_err(|e| ckpt_err(dir, e.to_string()))?;
    Ok(())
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
