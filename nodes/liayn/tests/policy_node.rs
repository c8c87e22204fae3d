//! The policy node as a separate process on DDS, with its simulator node in another: the
//! test plays the learners (it takes `/transitions` and publishes `/weights/actor`).
//!
//! Shown: transitions flow, numbered without gaps, each row's `s'` the next row's `s`
//! within an episode; actor weights published before the node started reach it (a late
//! joiner gets the current value); the worker waits when it is `max_lead_steps` ahead of
//! the learner's iteration; a NaN weight message is refused with a logged error and
//! the node goes on, then loads the next good version (its summary says 3); Ctrl-C ends it
//! cleanly.

mod common;

use std::time::{Duration, Instant};

use candle_core::{DType, Device};
use common::*;
use liayn_core::nets::{ActionBounds, Actor};
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_nodes::explorer::{actor_tensors, ACTOR_SET};
use liayn_transport::{Counters, QosKind, WeightsEncoder};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const ENV: &str = "InvertedDoublePendulum";
const OBS: usize = 11;

fn actor_message(encoder: &mut WeightsEncoder, learner_step: u64, poison: bool) -> Weights {
    let env = liayn_env::Env::new(ENV, 0).unwrap();
    let bounds = ActionBounds {
        low: env.action_low().to_vec(),
        high: env.action_high().to_vec(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let actor = Actor::new(OBS + 1, bounds, vec![300, 200], DType::F32, &Device::Cpu, &mut rng).unwrap();
    let mut tensors = actor_tensors(&actor, &[0.0; OBS], &[1.0; OBS]).unwrap();
    let mut msg = encoder
        .encode(std::mem::take(&mut tensors), Counters { learner_step, env_steps: 0 }, Time::default())
        .unwrap();
    if poison {
        // What a broken learner (or a corrupted sample) would send; the checksum is
        // recomputed so that only the NaN itself is wrong.
        msg.tensors[0].data[3] = f32::NAN;
        msg.checksum = liayn_transport::checksum::weights_checksum(&msg.tensors);
    }
    msg
}

/// Takes batches until `n` more have arrived; checks each against the previous.
fn take_batches(
    sub: &ros2_client::Subscription<TransitionBatch>,
    got: &mut Vec<TransitionBatch>,
    n: usize,
    timeout: Duration,
) {
    let want = got.len() + n;
    let deadline = Instant::now() + timeout;
    while got.len() < want && Instant::now() < deadline {
        if let Some(b) = recv_where(sub, Duration::from_millis(200), |_| true) {
            got.push(b);
        }
    }
    assert!(got.len() >= want, "only {} batches", got.len());
}

#[test]
fn policy_node_streams_transitions_and_takes_only_good_weights() {
    let domain = domain_for(1);
    let ns = namespace_for("policy");
    let (_context, mut node) = test_node(domain, "learners");
    let transitions = subscribe::<TransitionBatch>(&mut node, "/transitions", QosKind::Stream.profile());
    let weights = publisher::<Weights>(&mut node, "/weights/actor", QosKind::Latest.profile());
    let mut encoder = WeightsEncoder::new(ACTOR_SET);
    // Published before the policy node exists: it must still get it (transient local).
    // The learner is at iteration 25 when the worker first hears it: pacing counts from
    // there, so the worker may run 100 (max_lead_steps) env steps, then it waits for the
    // learner's next iterations.
    weights.publish(actor_message(&mut encoder, 25, false)).unwrap();

    let remap = format!("__ns:={ns}");
    let _sim = spawn_liayn("policy_sim", domain, &["sim", "--env", ENV, "--ros-args", "-r", &remap]);
    let mut policy = spawn_liayn("policy_node", domain, &["policy", "--env", ENV, "--ros-args", "-r", &remap]);

    let mut got = Vec::new();
    take_batches(&transitions, &mut got, 50, Duration::from_secs(60));
    assert!(
        wait_for_text(Duration::from_secs(20), "loaded actor version 1", || policy.stderr_text()),
        "{}",
        policy.stderr_text()
    );
    // Paced: it stops at the lead the learner allows.
    while let Some(b) = recv_where(&transitions, Duration::from_millis(1500), |_| true) {
        got.push(b);
    }
    let held = got.last().unwrap().env_steps;
    assert!((100..=102).contains(&held), "stopped at {held} env steps");

    weights.publish(actor_message(&mut encoder, 25, true)).unwrap();
    assert!(
        wait_for_text(Duration::from_secs(20), "refused", || policy.stderr_text()),
        "{}",
        policy.stderr_text()
    );
    assert!(policy.is_running(), "a bad weight message does not stop the node");
    // The learner moves on: so does the worker, with version 3.
    weights.publish(actor_message(&mut encoder, 1_000_000, false)).unwrap();
    take_batches(&transitions, &mut got, 20, Duration::from_secs(30));

    // One worker, numbered from 0 without gaps; rows chain within an episode.
    let width = OBS + 1;
    for (i, b) in got.iter().enumerate() {
        assert_eq!((b.worker, b.obs_dim as usize, b.act_dim), (0, width, 1));
        assert_eq!(b.sequence, got[0].sequence + i as u64, "no batch lost");
        let rows = b.terminated.len();
        assert!(rows >= 1 && b.obs.len() == rows * width && b.next_obs.len() == rows * width);
        for r in 1..rows {
            let ended = b.terminated[r - 1] || b.truncated[r - 1];
            if !ended {
                assert_eq!(&b.next_obs[(r - 1) * width..r * width], &b.obs[r * width..(r + 1) * width]);
            }
        }
        assert!(b.obs.iter().chain(&b.action).all(|x| x.is_finite()));
    }
    assert_eq!(got[0].sequence, 0, "the stream starts at the first batch");

    policy.interrupt();
    let status = policy.wait_exit(Duration::from_secs(20)).expect("the node stops on SIGINT");
    assert!(status.success(), "{}", policy.stderr_text());
    let out = policy.stdout_text();
    assert!(out.contains("actor_version=3") && out.contains("refused_weights=1"), "{out}");
}
