//! `liayn demos --env ENV --episodes N`: expert demonstrations recorded as a ROS user would.
//!
//! Three nodes composed in this process, talking over DDS as separate processes would:
//! the simulator node (lock-step, `N` episodes), an agent node answering each step with the
//! expert's clean action, and the recorder node writing `step` and `joint_states` into a
//! rosbag2 MCAP bag (with `custom_data` `liayn_env: ENV`), stamped with the simulator's
//! `/clock` (`use_sim_time`), so the bag lasts the simulated time of its episodes. The simulator waits for both
//! the agent and the recorder before its first step. When it is done, the recorder is
//! stopped, the bag is read back with the learners' loader and checked against what the
//! simulator did (same episodes, same returns, bit for bit), and the returns are printed.
//!
//! All nodes live in namespace `/w0` unless the ROS arguments give another (`__ns:=`), so
//! the steps are on `/w0/step`, the trainer's default demonstration topic.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use liayn_ros::agent::{serve, AgentSpec};
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::{RemapRule, RosArgs};
use liayn_nodes::sim_node;

use crate::expert::{load_policy, short_name};

/// The agent node's name before remapping.
const AGENT_NODE: &str = "expert_agent";
/// How long the recorder may take to write the last published messages.
const RECORDER_CATCH_UP: Duration = Duration::from_secs(30);

#[derive(clap::Args)]
pub struct Args {
    /// Environment (see `liayn envs`).
    #[arg(long)]
    env: String,
    /// Episodes to record.
    #[arg(long, default_value_t = 16)]
    episodes: u64,
    /// The expert: a policy file or folder, a checkpoint or a run directory
    /// (default experts/<Env>).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// The bag folder to create (default bags/<env>_expert).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Seed of the simulator's reset noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(args: Args, mut ros: RosArgs) -> anyhow::Result<()> {
    let env = liayn_env::spec(&args.env)?.name.to_owned();
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    let policy_path = args
        .policy
        .unwrap_or_else(|| PathBuf::from("experts").join(&env));
    let policy = load_policy(&policy_path)?;
    if policy.env != env {
        bail!(
            "the policy {} was trained on {}, not {env}",
            policy_path.display(),
            policy.env
        );
    }
    let output = args
        .output
        .unwrap_or_else(|| PathBuf::from("bags").join(format!("{}_expert", short_name(&env))));
    // Before any node starts: the recorder would refuse it only once the episodes are in.
    liayn_bag::writer::check_new_bag_folder(&output).context("choose another --output, or remove it first")?;
    if !ros.remaps.iter().any(|r| r.from == "__ns") {
        ros.remaps.insert(
            0,
            RemapRule {
                node: None,
                from: "__ns".into(),
                to: "/w0".into(),
            },
        );
    }
    let seed = i64::try_from(args.seed).context("--seed is too large")?;
    let episodes = i64::try_from(args.episodes).context("--episodes is too large")?;
    let setups = node_setups(&env, &output, seed, episodes, ros)?;
    println!(
        "recording {} episodes of {env} by {} ({} env steps{}) into {}",
        args.episodes,
        policy_path.display(),
        policy.provenance.env_steps,
        match policy.provenance.eval_return {
            Some((m, s)) => format!(", evaluated {m:.1} +- {s:.1}"),
            None => String::new(),
        },
        output.display()
    );
    let (sim, record, interrupted) = record_episodes(setups, policy, &env)?;
    println!(
        "recorded {} messages on {} topics in {:.1} s",
        record.messages(),
        record.topics.len(),
        record.seconds
    );
    if interrupted {
        bail!(
            "interrupted after {} episodes; {} holds what was recorded",
            sim.episodes,
            output.display()
        );
    }
    read_back(&output, &record, &env, args.episodes as usize, &sim.returns)
}

/// The simulator, the recorder and the expert agent of `liayn demos`.
struct Setups {
    sim: NodeSetup,
    record: NodeSetup,
    agent: NodeSetup,
}

fn node_setups(env: &str, output: &std::path::Path, seed: i64, episodes: i64, ros: RosArgs) -> anyhow::Result<Setups> {
    let sim = NodeSetup::new(
        sim_node::NODE_NAME,
        sim_node::declarations(),
        ros.clone(),
        &[
            ("env", "--env", ParamValue::String(env.to_owned())),
            ("seed", "--seed", ParamValue::Integer(seed)),
            ("max_episodes", "--episodes", ParamValue::Integer(episodes)),
            // The agent and the recorder.
            ("wait_for_subscribers", "liayn demos", ParamValue::Integer(2)),
        ],
    )?;
    let record = NodeSetup::new(
        liayn_rosbag::record::NODE_NAME,
        liayn_rosbag::record::declarations(),
        ros.clone(),
        &[
            (
                "topics",
                "liayn demos",
                ParamValue::StringArray(vec!["step".into(), "joint_states".into()]),
            ),
            (
                "output",
                "--output",
                ParamValue::String(output.display().to_string()),
            ),
            (
                "custom_data",
                "liayn demos",
                ParamValue::StringArray(vec![format!("{}={env}", liayn_bag::demos::ENV_KEY)]),
            ),
            // Log times in simulated time: the bag plays at the robot's speed.
            ("use_sim_time", "liayn demos", ParamValue::Bool(true)),
        ],
    )?;
    let agent = NodeSetup::new(AGENT_NODE, liayn_ros::params::common_decls(), ros, &[])?;
    Ok(Setups { sim, record, agent })
}

/// Runs the three nodes until the simulator has played its episodes (or a signal): what
/// the simulator and the recorder report, and whether it was interrupted.
fn record_episodes(
    setups: Setups,
    policy: liayn_train::policy::Policy,
    env: &str,
) -> anyhow::Result<(sim_node::SimSummary, liayn_rosbag::record::RecordSummary, bool)> {
    let Setups { sim, record, agent } = setups;
    let shutdown = sim.shutdown.clone();
    let written = Arc::new(AtomicU64::new(0));
    let recorder = {
        let written = written.clone();
        thread::Builder::new()
            .name("recorder".into())
            .spawn(move || liayn_rosbag::record::run_node_counting(record, written))?
    };
    let obs_dim = liayn_env::spec(env)?.obs_dim;
    let agent_env = env.to_owned();
    let agent = thread::Builder::new()
        .name("expert_agent".into())
        .spawn(move || {
            let spec = AgentSpec {
                node_name: AGENT_NODE,
                env: &agent_env,
                obs_dim,
            };
            serve(agent, spec, |step| {
                policy.act(&step.observation).map_err(|e| e.to_string())
            })
        })?;
    let sim = sim_node::run(sim);
    // The recorder subscribes reliably: wait until it has written every step and joint
    // state the simulator published (a loaded machine delays the last ones by seconds),
    // or give up after a while and let the read-back name what is missing.
    if let Ok(summary) = &sim {
        let expected = 2 * summary.published;
        let deadline = Instant::now() + RECORDER_CATCH_UP;
        while written.load(Ordering::Relaxed) < expected && Instant::now() < deadline && !shutdown.requested() {
            thread::sleep(Duration::from_millis(20));
        }
        let got = written.load(Ordering::Relaxed);
        if got < expected {
            tracing::warn!("the recorder holds {got} of the {expected} messages published after {RECORDER_CATCH_UP:?}");
        }
    }
    let interrupted = shutdown.requested();
    shutdown.request();
    let agent = agent.join().map_err(|_| anyhow::anyhow!("the agent node panicked"))?;
    let recorder = recorder
        .join()
        .map_err(|_| anyhow::anyhow!("the recorder node panicked"))?;
    let sim = sim.context("the simulator node failed")?;
    agent.context("the agent node failed")?;
    let record = recorder.context("the recorder node failed")?;
    Ok((sim, record, interrupted))
}

/// Reads the bag back as the learners will, and holds it to what the simulator did: the
/// same returns, episode by episode.
fn read_back(
    output: &std::path::Path,
    record: &liayn_rosbag::record::RecordSummary,
    env: &str,
    episodes: usize,
    sim_returns: &[f64],
) -> anyhow::Result<()> {
    let topic = format!("{}/step", namespace_of(output, record)?);
    let spec = liayn_env::spec(env)?;
    let options = liayn_bag::DemoOptions {
        topic: topic.clone(),
        num_episodes: episodes,
        subsample_every: 1,
        seed: 0,
        expect_obs_dim: Some(spec.obs_dim),
        expect_act_dim: Some(spec.act_dim),
        env_name: Some(env.to_owned()),
        read_mode: liayn_bag::ReadMode::Strict,
    };
    let set = liayn_bag::DemoSet::load(output, &options)
        .with_context(|| format!("reading back {}", output.display()))?;
    for w in &set.warnings {
        eprintln!("liayn demos: warning: {w}");
    }
    let returns: Vec<f64> = set.episodes.iter().map(|e| e.expert_return).collect();
    if returns != sim_returns {
        bail!(
            "{}: the bag's episode returns {returns:?} differ from the simulator's {sim_returns:?}: \
             messages were lost between the nodes",
            output.display(),
        );
    }
    for (j, e) in set.episodes.iter().enumerate() {
        println!(
            "episode {j:>3}: return {:>10.3}, {:>4} steps, {}",
            e.expert_return,
            e.len,
            if e.terminated { "terminated" } else { "time-out" }
        );
    }
    let first = &returns[..returns.len().min(10)];
    let (mean, std) = liayn_train::demos::mean_std(first);
    println!(
        "summary: env={env} episodes={} topic={topic} first{}_return_mean={mean:.3} first{}_return_std={std:.3} bag={}",
        returns.len(),
        first.len(),
        first.len(),
        output.display()
    );
    Ok(())
}

/// The namespace the nodes ran in, read from the recorded `.../step` topic.
fn namespace_of(
    bag: &std::path::Path,
    record: &liayn_rosbag::record::RecordSummary,
) -> anyhow::Result<String> {
    record
        .topics
        .iter()
        .find_map(|t| t.name.strip_suffix("/step").map(str::to_owned))
        .with_context(|| format!("{}: no step topic was recorded", bag.display()))
}
