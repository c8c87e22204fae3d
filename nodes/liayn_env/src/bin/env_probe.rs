//! `liayn-env-probe`: drive the environments over JSON lines, for cross-checks from other
//! languages (the Python tests compare it against Gymnasium).
//!
//! ```text
//! liayn-env-probe                 # requests on stdin, one JSON object per line
//! liayn-env-probe --dump-xml Ant  # print the MJCF that Ant is compiled from
//! liayn-env-probe --list          # print the six specs as one JSON array
//! ```
//!
//! Requests (the `op` field defaults to `"step"`):
//!
//! - `{"env": "Hopper", "qpos": [..], "qvel": [..], "action": [..]}`: starts a fresh episode
//!   (so MuJoCo's solver warm start and contact forces carry nothing over from earlier
//!   requests), sets the state, records the observation, then steps once unless `action`
//!   is absent. Answer: `obs_before`, and after the step `obs`, `reward`, `terms`,
//!   `terminated`, `truncated`, `qpos`, `qvel`.
//! - `{"op": "rollout", "env": "Hopper", "qpos": [..], "qvel": [..], "actions": [[..], ..]}`:
//!   like `step`, but applies the actions one after the other in one episode. Answer:
//!   `obs_before`, then `steps`, one `{obs, reward, terms, terminated, truncated}` per action.
//! - `{"op": "reset", "env": "Hopper", "seed": 3}`: a new env seeded with `seed`, reset once.
//!   Answer: `obs`, `qpos`, `qvel`.
//! - `{"op": "spec", "env": "Hopper"}`: `spec`, `joint_names`, `action_low`, `action_high`.
//!
//! A request that fails (unknown env, bad action, malformed JSON) gets `{"error": ".."}` and
//! the probe goes on with the next line. Non-finite numbers are written as `null`.

use std::collections::HashMap;
use std::io::{BufRead, BufWriter, Write};

use anyhow::{bail, Context};
use liayn_env::{all_specs, Env, TaskHandle};
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Deserialize)]
struct Request {
    #[serde(default = "default_op")]
    op: String,
    env: String,
    #[serde(default)]
    seed: u64,
    qpos: Option<Vec<f64>>,
    qvel: Option<Vec<f64>>,
    action: Option<Vec<f64>>,
    actions: Option<Vec<Vec<f64>>>,
}

fn default_op() -> String {
    "step".to_string()
}

/// One env per name, reused across requests (every step request resets it first).
#[derive(Default)]
struct Envs(HashMap<String, Env>);

impl Envs {
    fn get(&mut self, name: &str) -> anyhow::Result<&mut Env> {
        if !self.0.contains_key(name) {
            self.0.insert(name.to_string(), Env::new(name, 0)?);
        }
        self.0.get_mut(name).context("env cache")
    }
}

fn answer(envs: &mut Envs, line: &str) -> anyhow::Result<Value> {
    let request: Request = serde_json::from_str(line).context("malformed request")?;
    match request.op.as_str() {
        "step" => {
            let env = envs.get(&request.env)?;
            env.reset();
            let (Some(qpos), Some(qvel)) = (&request.qpos, &request.qvel) else {
                bail!("a step request needs qpos and qvel");
            };
            env.set_state(qpos, qvel)?;
            let mut reply = json!({ "env": env.spec().name, "obs_before": env.observation() });
            if let Some(action) = &request.action {
                let step = env.step(action)?;
                reply["obs"] = json!(step.obs);
                reply["reward"] = json!(step.reward);
                reply["terms"] = serde_json::to_value(step.terms)?;
                reply["terminated"] = json!(step.terminated);
                reply["truncated"] = json!(step.truncated);
                reply["qpos"] = json!(env.qpos());
                reply["qvel"] = json!(env.qvel());
            }
            Ok(reply)
        }
        "rollout" => {
            let env = envs.get(&request.env)?;
            env.reset();
            let (Some(qpos), Some(qvel), Some(actions)) =
                (&request.qpos, &request.qvel, &request.actions)
            else {
                bail!("a rollout request needs qpos, qvel and actions");
            };
            env.set_state(qpos, qvel)?;
            let obs_before = env.observation();
            let steps = actions
                .iter()
                .map(|a| env.step(a))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(json!({ "env": env.spec().name, "obs_before": obs_before, "steps": steps }))
        }
        "reset" => {
            let mut env = Env::new(&request.env, request.seed)?;
            let obs = env.reset();
            Ok(
                json!({ "env": env.spec().name, "obs": obs, "qpos": env.qpos(), "qvel": env.qvel() }),
            )
        }
        "spec" => {
            let env = envs.get(&request.env)?;
            Ok(json!({
                "spec": env.spec(),
                "joint_names": env.joint_names(),
                "action_low": env.action_low(),
                "action_high": env.action_high(),
            }))
        }
        other => bail!("unknown op {other:?} (expected step, rollout, reset or spec)"),
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    match args
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        ["--dump-xml", name] => {
            out.write_all(TaskHandle::open(name)?.model_xml().as_bytes())?;
        }
        ["--list"] => {
            writeln!(out, "{}", serde_json::to_string(all_specs())?)?;
        }
        [] => {
            let mut envs = Envs::default();
            for line in std::io::stdin().lock().lines() {
                let line = line.context("reading stdin")?;
                if line.trim().is_empty() {
                    continue;
                }
                let reply = answer(&mut envs, &line)
                    .unwrap_or_else(|e| json!({ "error": format!("{e:#}") }));
                writeln!(out, "{reply}")?;
                // Answer each line as it comes, so a caller can converse line by line.
                out.flush()?;
            }
        }
        _ => bail!("usage: liayn-env-probe [--dump-xml NAME | --list]"),
    }
    out.flush()?;
    Ok(())
}
