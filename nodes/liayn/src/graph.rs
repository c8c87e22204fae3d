//! `liayn graph`: the whole node suite composed in this process, like a ROS 2 component
//! container: the learner node and `W` rollout workers (a simulator node and a policy
//! node each, in `/w<rank>`), each node on its own thread with its own DDS participant,
//! talking over loopback DDS exactly as separate processes do (other processes on the
//! same `ROS_DOMAIN_ID` see the same graph). Demonstrations from a bag are played to the
//! learner by a bag player node on `/expert/step` (`--demos-from-file`: the learner reads
//! the bag itself). The learner ends the run (at
//! `total_env_steps`, or on Ctrl-C); the other nodes then stop. The exit status is 0 only
//! if every node ended well; a node that failed is named.
//!
//! `--in-process` composes the same nodes on an in-process bus instead (the
//! `liayn_transport::InProcess` transport: no serialisation, no discovery, no DDS
//! participant), as a ROS 2 component container with intra-process communication does,
//! except that the graph is then invisible to ROS 2 tools; the learner reads the
//! demonstration bag itself.

use std::path::PathBuf;
use std::thread;

use anyhow::Context;
use liayn_nodes::feed::TrainerNodeOptions;
use liayn_nodes::discriminator_node::DiscriminatorRole;
use liayn_nodes::policy_trainer_node::PolicyTrainerRole;
use liayn_nodes::trainer_node::{self, TrainerNodeSummary};
use liayn_nodes::{learner_node, policy_node};
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::ParamValue;
use liayn_ros::ros_args::{RemapRule, RosArgs};
use liayn_ros::shutdown::Shutdown;
use liayn_nodes::sim_node;
use liayn_train::config::{DemoSourceKind, Mode};
use liayn_train::TrainConfig;
use liayn_transport::{Bus, InProcess};

/// How fast the composed graph's bag player feeds the demonstrations to the learner, in
/// messages per second: the learner only needs them in order, and this is a pace it keeps
/// on a loaded machine (its subscription keeps a bounded history; faster, it loses steps).
const DEMO_MESSAGES_PER_S: f64 = 1500.0;

/// The playback rate that plays `topic` of `bag` at [`DEMO_MESSAGES_PER_S`] (bags recorded
/// in simulated time last as long as their episodes: Hopper's 16 x 1000 steps, 128 s), once
/// the bag is known to hold demonstrations there: a topic that is not
/// `liayn_msgs/msg/EnvStep` is refused before any node starts, naming the type found and
/// the one expected (the learner would otherwise hear only messages it cannot decode). A
/// bag that does not open, or lacks the topic, plays at rate 1 and is left to the bag
/// player, which says what is wrong with it.
fn demo_play_rate(bag: &str, topic: &str) -> anyhow::Result<f64> {
    use liayn_msgs::RosMessage;
    let Ok(reader) = liayn_bag::BagReader::open(bag, liayn_bag::ReadMode::Strict) else {
        return Ok(1.0);
    };
    let Some(t) = reader.topic(topic) else {
        return Ok(1.0);
    };
    let want = liayn_msgs::msg::EnvStep::TYPE_NAME;
    anyhow::ensure!(
        t.type_name == want,
        "{bag}: topic {topic} holds {}, not demonstrations: demos.topic must be a topic of type {want} \
         (`liayn bag info {bag}` lists each topic's type; `liayn bag convert` makes such a bag from joint \
         states and commands)",
        t.type_name
    );
    Ok(match reader.time_range() {
        Some((first, last)) if last > first && t.message_count > 0 => {
            let seconds = (last - first) as f64 * 1e-9;
            (seconds * DEMO_MESSAGES_PER_S / t.message_count as f64).max(1e-3)
        }
        _ => 1.0,
    })
}

/// Where the bag player of the composed graph publishes the demonstrations.
const EXPERT_TOPIC: &str = "/expert/step";

#[derive(clap::Args)]
pub struct Args {
    /// Rollout workers (overrides the params file's `workers`).
    #[arg(long)]
    workers: Option<usize>,
    /// Where the learner writes (default runs/graph_<env>_seed<seed>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Go on from the run directory's latest checkpoint (the learner's state; the
    /// workers start afresh).
    #[arg(long)]
    resume: bool,
    /// With --resume: train on to this many env steps (default: the run's own budget).
    #[arg(long, requires = "resume")]
    total_env_steps: Option<u64>,
    /// Let the learner read the demonstration bag itself instead of hearing it from a
    /// bag player node.
    #[arg(long)]
    demos_from_file: bool,
    /// Train the discriminator in its own node (`liayn discriminator`) and take its weights
    /// in the learner (both then read the demonstration bag themselves).
    #[arg(long)]
    remote_discriminator: bool,
    /// Train the actor in a policy trainer node (`liayn policy-trainer`); the learner is
    /// then the critic trainer.
    #[arg(long)]
    remote_actor: bool,
    /// Compose the nodes on an in-process bus instead of loopback DDS (faster; the graph
    /// is not visible to ROS 2 tools).
    #[arg(long)]
    in_process: bool,
}

/// Runs a node's `serve` on the composed graph's bus, or its DDS `run`.
macro_rules! on_wire {
    ($bus:expr, $setup:expr, |$t:ident, $shutdown:ident| $serve:expr, $dds:expr) => {
        match $bus {
            Some(bus) => {
                let mut $t = InProcess::for_setup(bus, &$setup);
                let $shutdown = $setup.shutdown.clone();
                $serve
            }
            None => $dds,
        }
    };
}

/// Runs a trainer node's thread on one kernel thread when the trainers are split
/// (`threads` is not used there). The split's three trainers already run side by side on
/// the cores the workers share, and a kernel helper spinning for each of their steps took
/// those cores from them: IDP, 1 worker, 2 cores, `weights.lag` 1, 2000 and 6000 env steps,
/// 156-157 env steps/s (two runs) on one thread each, 112-126 with `threads` 2
/// (docs/decisions/0010).
fn on_split_threads<R>(split: bool, node: impl FnOnce() -> R) -> R {
    if split {
        liayn_core::ops::with_num_threads(1, node)
    } else {
        node()
    }
}

/// `ros` with only names and logging (no parameters), in namespace `ns` if given.
fn node_args(ros: &RosArgs, ns: Option<String>) -> RosArgs {
    let mut r = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros.clone()
    };
    if let Some(ns) = ns {
        r.remaps.retain(|m| m.from != "__ns");
        r.remaps.insert(
            0,
            RemapRule {
                node: None,
                from: "__ns".into(),
                to: ns,
            },
        );
    }
    r
}

/// The configuration of a resumed run: the one its latest checkpoint saved, under the one
/// resume rule ([`TrainConfig::resumed`]: parameters given must agree with it, but for a
/// new budget and the threads).
fn resumed_config(run_dir: Option<&PathBuf>, ros: &RosArgs) -> anyhow::Result<TrainConfig> {
    let dir = run_dir.context("--resume goes on from a run: give its --run-dir")?;
    Ok(TrainConfig::resumed(saved_config(dir)?, ros)?)
}

/// The configuration saved in the latest checkpoint of the run in `dir`.
pub fn saved_config(dir: &std::path::Path) -> anyhow::Result<TrainConfig> {
    Ok(liayn_train::checkpoint::saved_config(dir)?.0)
}

/// A node of the graph on its thread, by its name.
type NodeThread = (String, thread::JoinHandle<anyhow::Result<()>>);

pub fn run(args: Args, ros: RosArgs) -> anyhow::Result<()> {
    let mut cfg = graph_config(&args, &ros)?;
    let run_dir = args
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("graph_{}_seed{}", cfg.env, cfg.seed)));
    // A finished or interrupted run is never overwritten unasked.
    if !args.resume {
        for held in ["checkpoints/latest", "eval.csv"] {
            anyhow::ensure!(
                !run_dir.join(held).exists(),
                "{} already holds a run ({held}); use --resume --run-dir {0} to go on, or another --run-dir",
                run_dir.display()
            );
        }
    }
    let mut nodes: Vec<NodeThread> = Vec::new();
    // Demonstrations from a bag reach the learner through a bag player node, as from
    // `ros2 bag play` (the learner takes the first demos.num episodes it hears).
    let bus = args.in_process.then(Bus::new);
    let play_demos = cfg.mode == Mode::Imitation
        && cfg.demo_source == DemoSourceKind::Bag
        && !args.resume
        && !args.demos_from_file
        && !args.remote_discriminator
        && !args.remote_actor
        && bus.is_none();
    if play_demos {
        nodes.push(spawn_player(&mut cfg, &ros)?);
    }
    // The learner shows the run's configuration as its parameters (`ros2 param get
    // /learner gamma`); `eval.every` and `paused` can be set while it trains.
    let run_values = cfg.node_values();
    let learner_setup = NodeSetup::new(
        learner_node::NODE_NAME,
        liayn_train::config::node_declarations(false),
        node_args(&ros, None),
        &run_values,
    )?;
    let shutdown = learner_setup.shutdown.clone();
    let split = SplitRun {
        cfg: &cfg,
        ros: &ros,
        run_values: &run_values,
        run_dir: &run_dir,
        resume: args.resume,
        bus: &bus,
    };
    if args.remote_actor {
        nodes.push(split.spawn(POLICY_TRAINER)?);
    }
    if args.remote_discriminator {
        nodes.push(split.spawn(DISCRIMINATOR)?);
    }
    let trainers = 1 + usize::from(args.remote_discriminator) + usize::from(args.remote_actor);
    let opts = learner_node::LearnerOptions {
        run_dir: run_dir.clone(),
        resume: args.resume,
        remote_discriminator: args.remote_discriminator,
        remote_actor: args.remote_actor,
    };
    let (env, seed, workers, relative_noise) = (cfg.env.clone(), cfg.seed, cfg.workers, cfg.noise_relative);
    let learner_bus = bus.clone();
    let learner = thread::Builder::new().name("learner".into()).spawn(move || -> anyhow::Result<()> {
        let summary = on_split_threads(trainers > 1, || {
            on_wire!(
                learner_bus,
                learner_setup,
                |t, shutdown| learner_node::serve(&mut t, cfg, &opts, &shutdown),
                learner_node::run(learner_setup, cfg, &opts)
            )
        })?;
        println!("{}", summary.line());
        Ok(())
    })?;
    for rank in 0..workers {
        nodes.extend(spawn_worker(rank, (&env, seed, trainers, relative_noise), &ros, &bus)?);
    }
    supervise(learner, nodes, &shutdown)?;
    if run_dir.exists() {
        println!("every node ended well; results in {}", run_dir.display());
    } else {
        println!("every node ended well; stopped before training, so no run was written");
    }
    Ok(())
}

/// The run's configuration: the one saved in a resumed run (with `--total-env-steps`),
/// else the parameters; `--workers` over either.
fn graph_config(args: &Args, ros: &RosArgs) -> anyhow::Result<TrainConfig> {
    let mut cfg = if args.resume {
        let mut cfg = resumed_config(args.run_dir.as_ref(), ros)?;
        if let Some(total) = args.total_env_steps {
            cfg.total_env_steps = total;
        }
        cfg
    } else {
        TrainConfig::from_ros_args(ros)?
    };
    if let Some(w) = args.workers {
        anyhow::ensure!(w > 0, "--workers must be at least 1");
        cfg.workers = w;
    }
    Ok(cfg)
}

/// The bag player of the demonstrations, playing them on [`EXPERT_TOPIC`]; `cfg` then has
/// the learner hear them there.
fn spawn_player(cfg: &mut TrainConfig, ros: &RosArgs) -> anyhow::Result<NodeThread> {
    let rate = demo_play_rate(&cfg.demo_path, &cfg.demo_topic)?;
    let mut player_ros = node_args(ros, None);
    player_ros.remaps.push(RemapRule {
        node: None,
        from: cfg.demo_topic.clone(),
        to: EXPERT_TOPIC.into(),
    });
    let player_setup = NodeSetup::new(
        liayn_rosbag::play::NODE_NAME,
        liayn_rosbag::play::declarations(),
        player_ros,
        &[
            ("bag", "liayn graph", ParamValue::String(cfg.demo_path.clone())),
            ("topics", "liayn graph", ParamValue::StringArray(vec![cfg.demo_topic.clone()])),
            ("wait_for_subscribers", "liayn graph", ParamValue::Bool(true)),
            ("rate", "liayn graph", ParamValue::Double(rate)),
        ],
    )?;
    cfg.demo_source = DemoSourceKind::Topic;
    cfg.demo_topic = EXPERT_TOPIC.into();
    Ok((
        "/player".into(),
        thread::Builder::new()
            .name("player".into())
            .spawn(move || liayn_rosbag::play::run_node(player_setup).map(|_| ()).map_err(Into::into))?,
    ))
}

/// A trainer node split off the learner: its names, its loop on the bus, its DDS run.
struct SplitTrainer<S> {
    /// The node's name, its thread's, and its run directory's under the run's.
    name: &'static str,
    /// How its summary line starts.
    label: &'static str,
    serve: fn(&mut InProcess, TrainConfig, &TrainerNodeOptions, &Shutdown) -> anyhow::Result<S>,
    run: fn(NodeSetup, TrainConfig, &TrainerNodeOptions) -> anyhow::Result<S>,
    line: fn(&S) -> String,
}

const POLICY_TRAINER: SplitTrainer<TrainerNodeSummary> = SplitTrainer {
    name: liayn_nodes::policy_trainer_node::NODE_NAME,
    label: "policy trainer",
    serve: trainer_node::serve::<PolicyTrainerRole, InProcess>,
    run: trainer_node::run::<PolicyTrainerRole>,
    line: TrainerNodeSummary::line,
};

const DISCRIMINATOR: SplitTrainer<TrainerNodeSummary> = SplitTrainer {
    name: liayn_nodes::discriminator_node::NODE_NAME,
    label: "discriminator",
    serve: trainer_node::serve::<DiscriminatorRole, InProcess>,
    run: trainer_node::run::<DiscriminatorRole>,
    line: TrainerNodeSummary::line,
};

/// What every split trainer node of the run is started with.
struct SplitRun<'a> {
    cfg: &'a TrainConfig,
    ros: &'a RosArgs,
    run_values: &'a [(&'static str, &'static str, ParamValue)],
    run_dir: &'a std::path::Path,
    resume: bool,
    bus: &'a Option<Bus>,
}

impl SplitRun<'_> {
    fn spawn<S: 'static>(&self, trainer: SplitTrainer<S>) -> anyhow::Result<NodeThread> {
        let setup = NodeSetup::new(trainer.name, liayn_train::config::shown_declarations(), node_args(self.ros, None), self.run_values)?;
        let cfg = self.cfg.clone();
        let opts = TrainerNodeOptions {
            run_dir: self.run_dir.join(trainer.name),
            resume: self.resume,
        };
        let bus = self.bus.clone();
        let thread = thread::Builder::new().name(trainer.name.into()).spawn(move || -> anyhow::Result<()> {
            let summary = on_split_threads(true, || {
                on_wire!(
                    bus,
                    setup,
                    |t, shutdown| (trainer.serve)(&mut t, cfg, &opts, &shutdown),
                    (trainer.run)(setup, cfg, &opts)
                )
            })?;
            println!("{} {}", trainer.label, (trainer.line)(&summary));
            Ok(())
        })?;
        Ok((format!("/{}", trainer.name), thread))
    }
}

/// The simulator and policy nodes of worker `rank`, in `/w<rank>`.
fn spawn_worker(
    rank: usize,
    (env, seed, trainers, relative_noise): (&str, u64, usize, bool),
    ros: &RosArgs,
    bus: &Option<Bus>,
) -> anyhow::Result<[NodeThread; 2]> {
    let int = |v: u64| ParamValue::Integer(v as i64);
    let ns = Some(format!("/w{rank}"));
    let sim_setup = NodeSetup::new(
        sim_node::NODE_NAME,
        sim_node::declarations(),
        node_args(ros, ns.clone()),
        &[
            ("env", "liayn graph", ParamValue::String(env.to_owned())),
            ("seed", "liayn graph", int(seed + rank as u64)),
            ("publish_clock", "liayn graph", ParamValue::Bool(rank == 0)),
            ("progress_period", "liayn graph", ParamValue::Double(0.0)),
        ],
    )?;
    let policy_setup = NodeSetup::new(
        policy_node::NODE_NAME,
        policy_node::declarations(),
        node_args(ros, ns),
        &[
            ("env", "liayn graph", ParamValue::String(env.to_owned())),
            ("seed", "liayn graph", int(seed)),
            ("rank", "liayn graph", int(rank as u64)),
            ("trainers", "liayn graph", int(trainers as u64)),
            // The trainer's noise.relative: the workers explore in the same units.
            ("relative_noise", "liayn graph", ParamValue::Bool(relative_noise)),
        ],
    )?;
    let (sim_bus, policy_bus) = (bus.clone(), bus.clone());
    let sim = thread::Builder::new().name(format!("sim{rank}")).spawn(move || -> anyhow::Result<()> {
        on_wire!(
            sim_bus,
            sim_setup,
            |t, shutdown| {
                let config = sim_node::SimConfig::from_params(&sim_setup.params)?;
                sim_node::serve(&mut t, config, &shutdown)
            },
            sim_node::run(sim_setup)
        )
        .map(|_| ())
    })?;
    let policy = thread::Builder::new().name(format!("policy{rank}")).spawn(move || -> anyhow::Result<()> {
        on_wire!(
            policy_bus,
            policy_setup,
            |t, shutdown| {
                let config = policy_node::PolicyConfig::from_params(&policy_setup.params)?;
                policy_node::serve(&mut t, &config, &shutdown)
            },
            policy_node::run(policy_setup)
        )
        .map(|_| ())
    })?;
    Ok([(format!("/w{rank}/sim"), sim), (format!("/w{rank}/policy"), policy)])
}

/// Waits for the learner, then stops and joins every other node. A node that fails while
/// the learner runs (the bag player on a bad bag, say) ends the run at once with its
/// error: the learner would otherwise wait for what cannot come.
fn supervise(
    learner: thread::JoinHandle<anyhow::Result<()>>,
    mut nodes: Vec<NodeThread>,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let mut early_failure = None;
    while !learner.is_finished() && early_failure.is_none() {
        if let Some(i) = nodes.iter().position(|(_, h)| h.is_finished()) {
            let (name, handle) = nodes.remove(i);
            match handle.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => early_failure = Some(format!("node {name} failed: {e:#}")),
                Err(_) => early_failure = Some(format!("node {name} panicked")),
            }
            if let Some(why) = &early_failure {
                eprintln!("liayn graph: {why}; stopping every node");
                shutdown.request();
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let learner_result = learner
        .join()
        .map_err(|_| anyhow::anyhow!("the learner node panicked"))?;
    // The learner is done: stop the workers as Ctrl-C would.
    shutdown.request();
    let mut failed = Vec::new();
    for (name, handle) in nodes {
        match handle.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                eprintln!("liayn graph: node {name} failed: {e:#}");
                failed.push(name);
            }
            Err(_) => {
                eprintln!("liayn graph: node {name} panicked");
                failed.push(name);
            }
        }
    }
    if let Some(why) = early_failure {
        anyhow::bail!("{why}");
    }
    learner_result.context("the learner node failed")?;
    anyhow::ensure!(failed.is_empty(), "nodes that did not end well: {}", failed.join(", "));
    Ok(())
}
