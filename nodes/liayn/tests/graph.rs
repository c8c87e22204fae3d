//! The node suite as a ROS 2 graph of separate processes on loopback DDS: a learner, two
//! simulator nodes and two policy nodes (one worker namespace each), SAM with WGAN-GP on
//! InvertedDoublePendulum from the shipped bag.
//!
//! Shown: the graph comes up and trains (evaluations arrive on `/eval`, the actor version
//! grows); killing one policy node leaves training going; a policy node started late gets
//! the current actor at once; a bad weight message (a NaN) is refused by the policy nodes,
//! which go on; Ctrl-C ends the learner cleanly with its CSV and learning curve written.

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::*;
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::{Evaluation, Tensor, Weights};
use liayn_transport::QosKind;

const ENV: &str = "InvertedDoublePendulum";

fn repo_root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().parent().unwrap()
}

fn spawn_worker(tag: &str, domain: u16, rank: u32) -> (ChildGuard, ChildGuard) {
    let ns = format!("__ns:=/w{rank}");
    let clock = format!("publish_clock:={}", rank == 0);
    let sim = spawn_liayn(
        &format!("{tag}_sim{rank}"),
        domain,
        &["sim", "--env", ENV, "--seed", &rank.to_string(), "--ros-args", "-r", &ns, "-p", &clock],
    );
    let policy = spawn_liayn(
        &format!("{tag}_policy{rank}"),
        domain,
        &["policy", "--env", ENV, "--rank", &rank.to_string(), "--ros-args", "-r", &ns],
    );
    (sim, policy)
}

/// Evaluations until `n` more arrived.
fn evaluations(sub: &ros2_client::Subscription<Evaluation>, n: usize, timeout: Duration) -> Vec<Evaluation> {
    let deadline = Instant::now() + timeout;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < deadline {
        if let Some(e) = recv_where(sub, Duration::from_millis(200), |_| true) {
            got.push(e);
        }
    }
    got
}

#[test]
fn the_graph_trains_survives_a_dead_worker_and_refuses_bad_weights() {
    let domain = domain_for(2);
    let run_dir = std::env::temp_dir().join(format!("liayn_graph_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run_dir);
    let params = repo_root().join("params/sam_wgangp_idp.yaml");
    let bag = repo_root().join("bags/idp_expert");
    let demos = format!("demos.path:={}", bag.display());
    let mut learner = spawn_liayn(
        "graph_learner",
        domain,
        &[
            "learner", "--run-dir", run_dir.to_str().unwrap(), "--ros-args",
            "--params-file", params.to_str().unwrap(),
            "-p", "workers:=2", "-p", "eval.every:=20", "-p", "eval.episodes:=2",
            "-p", &demos, "-p", "checkpoint.every_env_steps:=400",
        ],
    );
    let (_context, mut node) = test_node(domain, "observer");
    let evals = subscribe::<Evaluation>(&mut node, "/eval", QosKind::Events.profile());
    let bad = publisher::<Weights>(&mut node, "/weights/actor", QosKind::Latest.profile());
    let (_sim0, policy0) = spawn_worker("graph", domain, 0);
    let (_sim1, policy1) = spawn_worker("graph", domain, 1);

    let first = evaluations(&evals, 2, Duration::from_secs(120));
    assert_eq!(first.len(), 2, "learner: {}", learner.stderr_text());
    assert!(first[1].iteration > first[0].iteration && first[1].actor_version > first[0].actor_version);
    assert!(first.iter().all(|e| e.env == ENV && e.episodes == 2 && e.return_mean.is_finite()));

    // One worker dies (SIGKILL, no goodbye): training goes on with the other.
    drop(policy1);
    assert!(
        wait_for_text(Duration::from_secs(30), "training goes on without it", || learner.stderr_text()),
        "{}",
        learner.stderr_text()
    );
    let later = evaluations(&evals, 2, Duration::from_secs(90));
    assert_eq!(later.len(), 2, "learner: {}", learner.stderr_text());
    assert!(later[0].iteration > first[1].iteration);

    // Worker 1 started again (on the UDP ports of the SIGKILLed one, whose participant the
    // learner still holds): it gets the current actor at once, not version 1, and the
    // learner takes its batches as a new incarnation within seconds (before the RustDDS
    // patch of docs/decisions/0003-node-suite.md, in 3 of 6 runs never, for the dead
    // participant's 50 s lease).
    let restarted = std::time::Instant::now();
    let late = spawn_liayn(
        "graph_late",
        domain,
        &["policy", "--env", ENV, "--rank", "1", "--ros-args", "-r", "__ns:=/w1"],
    );
    assert!(
        wait_for_text(Duration::from_secs(30), "loaded actor version", || late.stderr_text()),
        "{}",
        late.stderr_text()
    );
    assert!(!late.stderr_text().contains("loaded actor version 1 "), "{}", late.stderr_text());
    assert!(
        wait_for_text(Duration::from_secs(15), "worker 1 restarted", || learner.stderr_text()),
        "the learner never took the restarted worker's batches: {}",
        learner.stderr_text()
    );
    eprintln!("the restarted worker's batches reached the learner {:.1} s after its start", restarted.elapsed().as_secs_f64());

    // A broken producer publishes a NaN: every policy node refuses it and goes on.
    let nan = Weights {
        name: "actor".into(),
        version: 1 << 40,
        tensors: vec![Tensor {
            name: "l0.weight".into(),
            shape: vec![1],
            dtype: "float32".into(),
            data: vec![f32::NAN],
        }],
        header: liayn_msgs::std_msgs::Header::stamped(Time::default()),
        ..Weights::default()
    };
    bad.publish(nan).unwrap();
    assert!(
        wait_for_text(Duration::from_secs(30), "refused", || policy0.stderr_text()),
        "{}",
        policy0.stderr_text()
    );
    let after = evaluations(&evals, 1, Duration::from_secs(90));
    assert_eq!(after.len(), 1, "training goes on: {}", learner.stderr_text());

    learner.interrupt();
    let status = learner.wait_exit(Duration::from_secs(60)).expect("the learner stops on SIGINT");
    assert!(status.success(), "{}", learner.stderr_text());
    let out = learner.stdout_text();
    assert!(out.contains("summary: iterations=") && out.contains(" max_staleness="), "{out}");
    let csv = std::fs::read_to_string(run_dir.join("eval.csv")).unwrap();
    assert!(csv.lines().count() >= 5, "{csv}");
    assert!(run_dir.join("learning_curve.png").is_file());
    assert!(learner.stderr_text().contains("checkpoint "), "periodic checkpoints: {}", learner.stderr_text());
    let stopped_at: u64 = out
        .split("iterations=")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("the summary names the iterations");
    // What the first learner published and the test has not read yet stays readable after
    // it left (RustDDS keeps a lost Writer's delivered samples): read it off first, so that
    // what comes next is the resumed learner's.
    while recv_where(&evals, Duration::from_millis(500), |_| true).is_some() {}

    // The learner's state was saved at Ctrl-C. A learner resumed from it goes on with the
    // policy nodes that kept running: they take its newer versions and feed it again.
    let mut resumed = spawn_liayn(
        "graph_resumed",
        domain,
        &[
            "learner", "--run-dir", run_dir.to_str().unwrap(), "--resume", "--ros-args",
            "--params-file", params.to_str().unwrap(), "-p", "workers:=2", "-p", &demos,
        ],
    );
    assert!(
        wait_for_text(Duration::from_secs(60), "resuming from", || resumed.stderr_text()),
        "{}",
        resumed.stderr_text()
    );
    let went_on = evaluations(&evals, 1, Duration::from_secs(90));
    assert_eq!(went_on.len(), 1, "the resumed learner trains: {}", resumed.stderr_text());
    assert!(went_on[0].iteration > stopped_at, "{} after {stopped_at}", went_on[0].iteration);
    assert!(went_on[0].actor_version > after[0].actor_version);
    resumed.interrupt();
    assert!(resumed.wait_exit(Duration::from_secs(60)).is_some_and(|s| s.success()), "{}", resumed.stderr_text());
    // One CSV across both: the rows before the stop, then the resumed run's.
    let csv = std::fs::read_to_string(run_dir.join("eval.csv")).unwrap();
    let iterations: Vec<u64> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert!(iterations.windows(2).all(|w| w[0] < w[1]), "{csv}");
    assert!(iterations.contains(&went_on[0].iteration), "{csv}");
}

/// What one `liayn graph` run of [`composed_run`] left.
struct ComposedRun {
    graph: ChildGuard,
    /// The evaluations an observer on the domain heard while the graph ran.
    heard: Vec<Evaluation>,
    run_dir: PathBuf,
}

/// `liayn graph` with `extra` flags (2 workers, IDP from the shipped bag, 1200 env steps, an
/// evaluation every 50 iterations), run to its end beside an observer of `/eval`; it must end
/// well, with every node, and its evaluations in its run dir: 1200 env steps of 2 workers x 2
/// per iteration are about 300 iterations, 6 evaluations.
fn composed_run(index: u16, tag: &str, extra: &[&str]) -> ComposedRun {
    let domain = domain_for(index);
    let run_dir = std::env::temp_dir().join(format!("liayn_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run_dir);
    let params = repo_root().join("params/sam_wgangp_idp.yaml");
    let demos = format!("demos.path:={}", repo_root().join("bags/idp_expert").display());
    let (_context, mut node) = test_node(domain, "observer");
    let evals = subscribe::<Evaluation>(&mut node, "/eval", QosKind::Events.profile());
    let mut args = vec!["graph", "--workers", "2", "--run-dir", run_dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    args.extend_from_slice(&[
        "--ros-args", "--params-file", params.to_str().unwrap(), "-p", &demos,
        "-p", "total_env_steps:=1200", "-p", "eval.every:=50", "-p", "eval.episodes:=2",
    ]);
    let mut graph = spawn_liayn(tag, domain, &args);
    let deadline = Instant::now() + Duration::from_secs(180);
    let mut heard = Vec::new();
    while graph.is_running() {
        assert!(Instant::now() < deadline, "the graph did not end at its budget: {}", graph.stderr_text());
        if let Some(e) = recv_where(&evals, Duration::from_millis(200), |_| true) {
            heard.push(e);
        }
    }
    heard.extend(evaluations(&evals, 10, Duration::from_millis(500)));
    let status = graph.wait_exit(Duration::from_secs(5)).unwrap();
    assert!(status.success(), "{}", graph.stderr_text());
    assert!(graph.stdout_text().contains("every node ended well"), "{}", graph.stdout_text());
    let csv = std::fs::read_to_string(run_dir.join("eval.csv")).unwrap();
    assert!(csv.lines().count() >= 6, "{csv}");
    assert!(run_dir.join("checkpoints").join("latest").exists());
    ComposedRun { graph, heard, run_dir }
}

#[test]
fn the_composed_graph_runs_to_its_budget_and_every_node_ends_well() {
    let run = composed_run(3, "composed", &[]);
    // Seen from another process: the composed graph is an ordinary ROS 2 graph.
    assert!(!run.heard.is_empty(), "{}", run.graph.stderr_text());
    // Its bag player node played the demonstrations to the learner.
    let log = run.graph.stderr_text();
    assert!(log.contains("heard 10 demonstration episodes on /expert/step"), "{log}");
    assert!(run.run_dir.join("diagnostics").join("metadata.yaml").is_file());
    // A healthy start reports no error: not ros2-client's count of 0 before discovery.
    assert!(!log.contains("not known to node"), "{log}");
    let errors: Vec<&str> = log.lines().filter(|l| l.contains("ERROR")).collect();
    assert!(errors.is_empty(), "{errors:#?}");
}

/// The same nodes composed on the in-process bus (`--in-process`): they train to the
/// budget and end well with no DDS in between: the observer on the domain hears nothing.
#[test]
fn the_graph_composed_on_the_in_process_bus_runs_to_its_budget_without_dds() {
    let run = composed_run(9, "bus", &["--in-process"]);
    assert!(run.heard.is_empty(), "{:?}", run.heard.len());
    let log = run.graph.stderr_text() + &run.graph.stdout_text();
    assert!(log.contains("policy: summary: env_steps="), "{log}");
    // The finished run is not overwritten unasked: its dir is refused without --resume ...
    let dir = run.run_dir.to_str().unwrap();
    let csv_before = std::fs::read_to_string(run.run_dir.join("eval.csv")).unwrap();
    let params = repo_root().join("params/sam_wgangp_idp.yaml");
    let mut again = spawn_liayn(
        "bus_again",
        domain_for(9),
        &["graph", "--in-process", "--run-dir", dir, "--ros-args", "--params-file", params.to_str().unwrap()],
    );
    let status = again.wait_exit(Duration::from_secs(30)).unwrap();
    assert!(!status.success() && again.stderr_text().contains("already holds a run"), "{}", again.stderr_text());
    assert_eq!(std::fs::read_to_string(run.run_dir.join("eval.csv")).unwrap(), csv_before);
    // ... parameters beside --resume are refused with the reason ...
    let mut with_p = spawn_liayn("bus_resume_p", domain_for(9), &["graph", "--in-process", "--resume", "--run-dir", dir, "--ros-args", "-p", "seed:=3"]);
    assert!(!with_p.wait_exit(Duration::from_secs(30)).unwrap().success());
    assert!(
        with_p.stderr_text().contains("seed: 3 from command line -p, 0 saved"),
        "{}",
        with_p.stderr_text()
    );
    // ... and --resume --run-dir alone goes on with the saved configuration, to a new budget
    // only where one is given in the saved params (here the same: it ends at once, well).
    let mut resumed = spawn_liayn("bus_resume", domain_for(9), &["graph", "--in-process", "--resume", "--run-dir", dir]);
    let status = resumed.wait_exit(Duration::from_secs(120)).unwrap();
    assert!(status.success(), "{}", resumed.stderr_text());
    assert!(resumed.stdout_text().contains("every node ended well"), "{}", resumed.stdout_text());
}

/// The demonstrations reach the learner as a bag player's messages (`demos.source: topic`),
/// not from a file it opens: it takes the first 10 complete episodes it hears, the same ones
/// (same returns) as the bag loader reads, then trains to its budget.
#[test]
fn the_learner_takes_its_demonstrations_from_a_bag_player() {
    let domain = domain_for(4);
    let run_dir = std::env::temp_dir().join(format!("liayn_played_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run_dir);
    let params = repo_root().join("params/sam_wgangp_idp.yaml");
    let bag = repo_root().join("bags/idp_expert");
    let mut learner = spawn_liayn(
        "played_learner",
        domain,
        &[
            "learner", "--run-dir", run_dir.to_str().unwrap(), "--ros-args",
            "--params-file", params.to_str().unwrap(),
            "-p", "workers:=1", "-p", "total_env_steps:=200", "-p", "eval.every:=50", "-p", "eval.episodes:=1",
            "-p", "demos.source:=topic", "-p", "demos.topic:=/expert/step",
        ],
    );
    let mut player = spawn_liayn(
        "played_player",
        domain,
        // The bag is in simulated time (800 s): 50 times as fast, ~1000 messages/s.
        &["play", bag.to_str().unwrap(), "--topics", "/w0/step", "-m", "/w0/step:=/expert/step", "--wait-for-subscribers", "--rate", "50"],
    );
    assert!(
        wait_for_text(Duration::from_secs(60), "heard 10 demonstration episodes on /expert/step", || learner.stderr_text()),
        "learner: {}\nplayer: {}",
        learner.stderr_text(),
        player.stderr_text()
    );
    assert!(player.wait_exit(Duration::from_secs(60)).is_some_and(|s| s.success()), "{}", player.stderr_text());
    let (_sim, _policy) = spawn_worker("played", domain, 0);
    let status = learner.wait_exit(Duration::from_secs(120)).expect("the learner ends at its budget");
    assert!(status.success(), "{}", learner.stderr_text());
    // The same episodes as the bag loader's first 10: their mean return is the README's
    // (checked against the bag by tests/python/test_experts.py).
    let ckpt = run_dir.join("checkpoints");
    let latest = std::fs::read_to_string(ckpt.join("latest")).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ckpt.join(latest.trim()).join("manifest.json")).unwrap()).unwrap();
    let expert = &manifest["expert"];
    assert_eq!(expert["trajectories"], 10, "{expert}");
    let mean = expert["return_mean"].as_f64().unwrap();
    assert!((mean - 9327.5).abs() < 0.05, "{expert}");
}

/// A learner node with `learner_flag` and a second trainer node (`liayn <second>`, run dir
/// `<run dir>/<second>`) on one worker (a simulator and a policy node that waits for both
/// trainers), IDP at 400 env steps; both trainers have ended well when it returns.
struct SplitTrainers {
    run_dir: PathBuf,
    second_dir: PathBuf,
    learner: ChildGuard,
    second: ChildGuard,
    policy: ChildGuard,
    _sim: ChildGuard,
}

fn run_split_trainers(tag: &str, domain: u16, learner_flag: &str, second: &str, extra: &[&str]) -> SplitTrainers {
    let run_dir = std::env::temp_dir().join(format!("liayn_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run_dir);
    let params = repo_root().join("params/sam_wgangp_idp.yaml");
    let demos = format!("demos.path:={}", repo_root().join("bags/idp_expert").display());
    let common = [
        "--params-file", params.to_str().unwrap(), "-p", &demos, "-p", "workers:=1",
        "-p", "total_env_steps:=400", "-p", "warmup_steps:=100", "-p", "eval.every:=50", "-p", "eval.episodes:=1",
    ];
    let common: Vec<&str> = common.into_iter().chain(extra.iter().copied()).collect();
    let learner_args: Vec<&str> = ["learner", "--run-dir", run_dir.to_str().unwrap(), learner_flag, "--ros-args"]
        .into_iter()
        .chain(common.iter().copied())
        .collect();
    let mut learner = spawn_liayn(&format!("{tag}_learner"), domain, &learner_args);
    let second_dir = run_dir.join(second);
    let second_args: Vec<&str> =
        [second, "--run-dir", second_dir.to_str().unwrap(), "--ros-args"].into_iter().chain(common.iter().copied()).collect();
    let mut second_node = spawn_liayn(&format!("{tag}_{second}"), domain, &second_args);
    let sim = spawn_liayn(&format!("{tag}_sim"), domain, &["sim", "--env", ENV, "--ros-args", "-r", "__ns:=/w0"]);
    let policy = spawn_liayn(
        &format!("{tag}_policy"),
        domain,
        &["policy", "--env", ENV, "--rank", "0", "--ros-args", "-r", "__ns:=/w0", "-p", "trainers:=2"],
    );
    let status = learner.wait_exit(Duration::from_secs(150)).expect("the learner ends at its budget");
    assert!(status.success(), "{}", learner.stderr_text());
    let status = second_node.wait_exit(Duration::from_secs(60)).unwrap_or_else(|| panic!("{second} ends at its budget"));
    assert!(status.success(), "{}", second_node.stderr_text());
    let csv = std::fs::read_to_string(run_dir.join("eval.csv")).unwrap();
    assert!(csv.lines().count() >= 4, "the learner evaluated as usual: {csv}");
    assert!(run_dir.join("checkpoints/latest").is_file());
    assert!(second_dir.join("checkpoints/latest").is_file());
    SplitTrainers { run_dir, second_dir, learner, second: second_node, policy, _sim: sim }
}

/// The number after `key=` in a node's summary line.
fn summary_field(out: &str, key: &str) -> u64 {
    out.split(&format!("{key}=")).nth(1).and_then(|s| s.split_whitespace().next()).and_then(|n| n.parse().ok()).unwrap()
}

/// The discriminator trained in its own node: the learner (`--remote-discriminator`) takes
/// its weights for the rewards and waits for the D of each iteration; both run to the
/// budget on the same schedule, and training goes through evaluations as usual.
#[test]
fn a_discriminator_trainer_node_trains_d_for_the_learner() {
    let run = run_split_trainers("remote_d", domain_for(5), "--remote-discriminator", "discriminator", &[]);
    let log = run.learner.stderr_text();
    assert!(log.contains("/weights/discriminator: loaded version"), "{log}");
    let (li, di) = (summary_field(&run.learner.stdout_text(), "iterations"), summary_field(&run.second.stdout_text(), "iterations"));
    // The learner's iteration k ran with the D of D's iteration k - 1 (`weights.lag` 1) or
    // later, to the last one: D's last weights reached the learner although D left right
    // after sending them.
    assert!(li >= 150 && di == li, "learner {li} iterations, discriminator {di}");
    assert!(!log.contains("for a peer trainer: stopping"), "the learner's last iteration waited for D: {log}");
    // The discriminator's last checkpoint names its last weights version.
    let ckpt = run.second_dir.join("checkpoints");
    let latest = std::fs::read_to_string(ckpt.join("latest")).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ckpt.join(latest.trim()).join("manifest.json")).unwrap()).unwrap();
    let version: u64 = run.second.stdout_text().split("version=").nth(1).and_then(|s| s.trim().parse().ok()).unwrap();
    assert_eq!(manifest["node"]["weights_version"], version, "{}", manifest["node"]);
    let _ = std::fs::remove_dir_all(&run.run_dir);
}

/// The critic and the actor trained in two nodes: the learner as critic trainer
/// (`--remote-actor`) and the policy trainer, in lock-step on each other's weights; the
/// policy node acts with the policy trainer's actor, the learner evaluates it.
#[test]
fn critic_and_policy_trainer_nodes_train_in_lock_step() {
    split_actor_and_critic("remote_actor", domain_for(6), &["-p", "weights.lag:=0"]);
}

/// With `weights.lag` 1 (the default) the two trainers may each be an iteration behind the
/// other's weights (they run side by side), and still both train every iteration to the last.
#[test]
fn critic_and_policy_trainer_nodes_train_side_by_side_with_a_lag() {
    split_actor_and_critic("remote_actor_lag", domain_for(8), &[]);
}

fn split_actor_and_critic(tag: &str, domain: u16, extra: &[&str]) {
    let run = run_split_trainers(tag, domain, "--remote-actor", "policy-trainer", extra);
    let trainer_out = run.second.stdout_text();
    let (li, pi) = (summary_field(&run.learner.stdout_text(), "iterations"), summary_field(&trainer_out, "iterations"));
    let actor_steps = summary_field(&trainer_out, "actor_steps");
    // Each iteration's peer weights come from `weights.lag` iterations earlier or later;
    // both reach the last iteration without waiting out a peer that left.
    assert!(li >= 150 && pi == li, "critic trainer {li} iterations, policy trainer {pi}");
    for (name, log) in [("critic trainer", run.learner.stderr_text()), ("policy trainer", run.second.stderr_text())] {
        assert!(!log.contains("for a peer trainer: stopping"), "the {name}'s last iteration waited for its peer: {log}");
    }
    // Warm-up 100 env steps = 50 iterations without learning, then one actor step each.
    assert!(actor_steps + 51 >= pi && actor_steps > 0, "{actor_steps} actor steps in {pi} iterations");
    // The policy node acted with the policy trainer's actor.
    assert!(run.policy.stderr_text().contains("loaded actor version"), "{}", run.policy.stderr_text());
    let _ = std::fs::remove_dir_all(&run.run_dir);
}

/// The evaluator node evaluates the actor it hears with the trainer's own protocol: where it
/// evaluates the same actor version as the learner did, the episodes are the same.
#[test]
fn the_evaluator_node_evaluates_as_the_learner_does() {
    let domain = domain_for(7);
    let run_dir = std::env::temp_dir().join(format!("liayn_evaluator_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&run_dir);
    let params = repo_root().join("params/sam_wgangp_idp.yaml");
    let demos = format!("demos.path:={}", repo_root().join("bags/idp_expert").display());
    let common = [
        "--params-file", params.to_str().unwrap(), "-p", &demos, "-p", "workers:=1",
        "-p", "total_env_steps:=600", "-p", "warmup_steps:=100", "-p", "eval.every:=40", "-p", "eval.episodes:=2",
    ];
    let (_context, mut node) = test_node(domain, "observer");
    let learner_evals = subscribe::<Evaluation>(&mut node, "/eval", QosKind::Events.profile());
    let evaluator_evals = subscribe::<Evaluation>(&mut node, "/eval/evaluator", QosKind::Events.profile());
    let eval_dir = run_dir.join("evaluator");
    let ev_args: Vec<&str> = ["evaluator", "--run-dir", eval_dir.to_str().unwrap(), "--ros-args"].into_iter().chain(common).collect();
    let mut evaluator = spawn_liayn("evaluator_node", domain, &ev_args);
    assert!(wait_for_text(Duration::from_secs(30), "evaluating /weights/actor", || evaluator.stderr_text()), "{}", evaluator.stderr_text());
    let learner_args: Vec<&str> = ["learner", "--run-dir", run_dir.to_str().unwrap(), "--ros-args"].into_iter().chain(common).collect();
    let mut learner = spawn_liayn("evaluator_learner", domain, &learner_args);
    let _sim = spawn_liayn("evaluator_sim", domain, &["sim", "--env", ENV, "--ros-args", "-r", "__ns:=/w0"]);
    let _policy = spawn_liayn("evaluator_policy", domain, &["policy", "--env", ENV, "--rank", "0", "--ros-args", "-r", "__ns:=/w0"]);
    // Taken while the nodes run (a reader may lose what a writer that left had sent).
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + Duration::from_secs(150);
    while learner.is_running() && Instant::now() < deadline {
        ours.extend(recv_where(&learner_evals, Duration::from_millis(50), |_| true));
        theirs.extend(recv_where(&evaluator_evals, Duration::from_millis(50), |_| true));
    }
    let status = learner.wait_exit(Duration::from_secs(10)).expect("the learner ends at its budget");
    assert!(status.success(), "{}", learner.stderr_text());
    theirs.extend(evaluations(&evaluator_evals, 1, Duration::from_secs(5)));
    evaluator.interrupt();
    assert!(evaluator.wait_exit(Duration::from_secs(20)).is_some_and(|s| s.success()), "{}", evaluator.stderr_text());
    assert!(!theirs.is_empty(), "evaluator: {}", evaluator.stderr_text());
    let same: Vec<(&Evaluation, &Evaluation)> = theirs
        .iter()
        .filter_map(|e| ours.iter().find(|o| o.actor_version == e.actor_version).map(|o| (o, e)))
        .collect();
    assert!(!same.is_empty(), "no evaluation of the same actor: learner {:?}, evaluator {:?}",
        ours.iter().map(|e| (e.iteration, e.actor_version)).collect::<Vec<_>>(),
        theirs.iter().map(|e| (e.iteration, e.actor_version)).collect::<Vec<_>>());
    // The same episodes; the returns agree to float rounding (the evaluator normalises the
    // observation in f64 from the statistics in the message, the learner in f32).
    for (o, e) in same {
        assert_eq!((o.iteration, o.episodes, o.length_mean), (e.iteration, e.episodes, e.length_mean), "{o:?}\n{e:?}");
        assert!((o.return_mean - e.return_mean).abs() <= 1e-6 * o.return_mean.abs().max(1.0), "{o:?}\n{e:?}");
        assert_eq!((&o.lengths, o.returns.len()), (&e.lengths, e.episodes as usize), "{o:?}\n{e:?}");
    }
    assert!(eval_dir.join("eval.csv").is_file());
}
