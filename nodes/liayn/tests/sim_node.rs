//! `liayn sim` as a separate process, observed and driven over DDS by a ros2-client node
//! in the test.

mod common;

use std::time::Duration;

use common::*;
use liayn_msgs::msg::{Action, EnvStep};
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_msgs::sensor_msgs::JointState;
use liayn_ros::qos;

const LONG: Duration = Duration::from_secs(30);

#[test]
fn joint_states_carry_the_model_joints() {
    let domain = domain_for(0);
    let ns = namespace_for("joints");
    let ns_rule = format!("__ns:={ns}");
    let mut sim = spawn_liayn(
        "joints",
        domain,
        &[
            "sim",
            "--env",
            "Walker2d",
            "--policy",
            "random",
            "--rate",
            "1",
            "--ros-args",
            "-r",
            &ns_rule,
        ],
    );
    let (_context, mut node) = test_node(domain, "joints_probe");
    let joints = subscribe::<JointState>(
        &mut node,
        &format!("{ns}/joint_states"),
        qos::state_stream(),
    );
    let clock = subscribe::<Clock>(&mut node, "/clock", qos::clock());

    let first = recv_where(&joints, LONG, |_| true).unwrap_or_else(|| {
        panic!(
            "no joint_states from the node; its log:\n{}",
            sim.stderr_text()
        )
    });
    let env = liayn_env::Env::new("Walker2d", 0).unwrap();
    assert_eq!(first.name, env.joint_names());
    assert!(!first.name.is_empty());
    for values in [&first.position, &first.velocity, &first.effort] {
        assert_eq!(values.len(), first.name.len());
        assert!(values.iter().all(|v| v.is_finite()), "{values:?}");
    }
    // Simulated time moves on, at about real time (rate 1).
    let t0 = first.header.stamp.as_secs_f64();
    let later = recv_where(&joints, LONG, |m| m.header.stamp.as_secs_f64() > t0 + 0.1).unwrap();
    assert!(later.header.stamp > first.header.stamp);
    let c = recv_where(&clock, LONG, |_| true).expect("no /clock");
    assert!(c.clock.as_secs_f64() > 0.0);
    assert!(sim.is_running());
}

#[test]
fn bad_actions_are_logged_and_the_node_keeps_serving() {
    let domain = domain_for(1);
    let ns = namespace_for("bad");
    let ns_rule = format!("__ns:={ns}");
    let mut sim = spawn_liayn(
        "bad",
        domain,
        &[
            "sim",
            "--env",
            "Hopper",
            "--steps",
            "2",
            "--ros-args",
            "-r",
            &ns_rule,
        ],
    );
    let (_context, mut node) = test_node(domain, "bad_probe");
    let steps = subscribe::<EnvStep>(&mut node, &format!("{ns}/step"), qos::control());
    let actions = publisher::<Action>(&mut node, &format!("{ns}/action"), qos::control());
    let action_topic = format!("{ns}/action");

    let s0 = recv_where(&steps, LONG, |s| s.step == 0)
        .unwrap_or_else(|| panic!("no first step; node log:\n{}", sim.stderr_text()));
    assert_eq!((s0.episode, s0.step, s0.observation.len()), (0, 0, 11));
    assert!(s0.action.is_empty());
    let answer = |data: Vec<f64>| Action {
        episode: 0,
        step: 0,
        data,
        ..Default::default()
    };

    actions.publish(answer(vec![0.1, 0.2])).unwrap();
    let wrong_dim =
        format!("rejected action on {action_topic} (episode 0, step 0): expected 3 values, got 2");
    assert!(
        wait_for_text(LONG, &wrong_dim, || sim.stderr_text()),
        "no log of the short action; node log:\n{}",
        sim.stderr_text()
    );
    actions.publish(answer(vec![0.1, f64::NAN, 0.3])).unwrap();
    assert!(
        wait_for_text(LONG, "data[1] is NaN", || sim.stderr_text()),
        "no log of the NaN; node log:\n{}",
        sim.stderr_text()
    );
    assert!(sim.is_running(), "the node stopped: {}", sim.stderr_text());
    // Neither was applied: no step 1 yet.
    assert!(recv_where(&steps, Duration::from_millis(300), |s| s.step == 1).is_none());

    // An answer to a step not yet published (another simulator's) is refused too; the
    // right one is applied and echoed.
    actions
        .publish(Action {
            step: 5,
            ..answer(vec![0.0; 3])
        })
        .unwrap();
    let good = vec![0.5, -0.25, 1.0];
    actions.publish(answer(good.clone())).unwrap();
    let s1 = recv_where(&steps, LONG, |s| s.step == 1)
        .unwrap_or_else(|| panic!("no step 1; node log:\n{}", sim.stderr_text()));
    assert_eq!(s1.action, good);
    assert_ne!(s1.observation, s0.observation);
    assert!(s1.header.stamp > s0.header.stamp);
    assert_eq!(s1.reward_term_names.len(), s1.reward_terms.len());
    assert!((s1.reward - s1.episode_return).abs() < 1e-12);

    // The second step is the last of the run (--steps 2): the node exits by itself.
    actions
        .publish(Action {
            step: 1,
            ..answer(vec![0.0; 3])
        })
        .unwrap();
    let status = sim
        .wait_exit(LONG)
        .expect("the node did not stop after --steps 2");
    assert!(status.success(), "{status}: {}", sim.stderr_text());
    let out = sim.stdout_text();
    assert!(out.contains("summary: steps=2 "), "{out}");
    assert!(out.contains("rejected_actions=2 stale_actions=0 foreign_actions=1"), "{out}");
}

#[test]
fn sigint_stops_the_node_cleanly() {
    let domain = domain_for(2);
    let ns_rule = format!("__ns:={}", namespace_for("sigint"));
    let mut sim = spawn_liayn("sigint", domain, &["sim", "--ros-args", "-r", &ns_rule]);
    assert!(
        wait_for_text(LONG, "lock-step: waiting", || sim.stderr_text()),
        "the node did not start: {}",
        sim.stderr_text()
    );
    sim.interrupt();
    let status = sim
        .wait_exit(Duration::from_secs(10))
        .expect("SIGINT did not stop the node");
    assert!(status.success(), "{status}: {}", sim.stderr_text());
    assert!(
        sim.stdout_text().contains("summary: steps=0 "),
        "{}",
        sim.stdout_text()
    );
}

#[test]
fn the_random_agent_closes_the_loop() {
    let domain = domain_for(3);
    let ns_rule = format!("__ns:={}", namespace_for("loop"));
    let mut sim = spawn_liayn(
        "loop_sim",
        domain,
        &[
            "sim",
            "--env",
            "Hopper",
            "--steps",
            "300",
            "--ros-args",
            "-r",
            &ns_rule,
        ],
    );
    let mut agent = spawn_liayn(
        "loop_agent",
        domain,
        &[
            "random-agent",
            "--env",
            "Hopper",
            "--ros-args",
            "-r",
            &ns_rule,
        ],
    );
    let status = sim
        .wait_exit(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("the loop did not finish 300 steps: {}", sim.stderr_text()));
    assert!(status.success());
    let out = sim.stdout_text();
    assert!(out.contains("summary: steps=300 "), "{out}");
    assert!(out.contains("rejected_actions=0"), "{out}");

    // SIGTERM stops the agent as cleanly as SIGINT: it reports what it sent.
    // SAFETY: kill(2) on the pid of our own child.
    unsafe {
        libc::kill(agent.child.id() as libc::pid_t, libc::SIGTERM);
    }
    let status = agent
        .wait_exit(Duration::from_secs(10))
        .expect("SIGTERM did not stop the agent");
    assert!(status.success(), "{status}: {}", agent.stderr_text());
    let sent: u64 = agent
        .stdout_text()
        .trim()
        .strip_prefix("summary: actions=")
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no summary: {}", agent.stdout_text()));
    assert!(sent >= 300, "{sent} actions for 300 steps");
}

#[test]
fn unknown_env_is_a_clear_error() {
    let mut sim = spawn_liayn("unknown", domain_for(4), &["sim", "--env", "Hopperr"]);
    let status = sim.wait_exit(LONG).expect("did not exit");
    assert!(!status.success());
    let err = sim.stderr_text();
    assert!(err.contains("unknown environment \"Hopperr\""), "{err}");
    assert!(err.contains("Hopper, Walker2d"), "{err}");
}
