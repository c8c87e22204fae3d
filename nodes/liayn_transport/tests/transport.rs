//! The same test bodies on both transports: [`InProcess`] on one bus, and [`Dds`] with one
//! participant per node (as separate processes would have), on loopback, each test on a
//! DDS domain and in a namespace of its own.

use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::{TransitionBatch, Weights};
use liayn_ros::context::{DdsConfig, MAX_SAFE_DOMAIN_ID};
use liayn_ros::node::RosNode;
use liayn_ros::params::Params;
use liayn_ros::ros_args::{split_ros_args, RosArgs};
use liayn_transport::qos::STREAM_DEPTH;
use liayn_transport::{
    Bus, Counters, Dds, InProcess, Layout, NamedTensor, PublishError, QosKind, RecvError,
    Transport, WeightsDecoder, WeightsEncoder, WeightsError, WeightsReceiver,
};
use ros2_client::{Context, NodeName};

const LONG: Duration = Duration::from_secs(15);

/// Makes the nodes of one test, all on one graph.
trait Graph {
    type T: Transport;
    const NAME: &'static str;
    /// Node `name` in the test's namespace, with `--ros-args` `args` (remaps).
    fn node(&mut self, name: &str, args: &str) -> Self::T;
}

fn ros_args(args: &str) -> RosArgs {
    let line = format!("--ros-args --disable-rosout-logs {args}");
    split_ros_args(line.split_whitespace()).unwrap().1
}

struct InProcessGraph {
    bus: Bus,
    ns: String,
}

impl Graph for InProcessGraph {
    type T = InProcess;
    const NAME: &'static str = "in-process";
    fn node(&mut self, name: &str, args: &str) -> InProcess {
        let node = NodeName::new(&self.ns, name).unwrap();
        InProcess::new(self.bus.clone(), node, name, ros_args(args).remaps)
    }
}

struct DdsGraph {
    domain: u16,
    ns: String,
    /// Outlive the nodes (dropped after them: fields drop in order, tests drop nodes first).
    contexts: Vec<Context>,
}

impl Graph for DdsGraph {
    type T = Dds;
    const NAME: &'static str = "DDS";
    fn node(&mut self, name: &str, args: &str) -> Dds {
        let context = DdsConfig::localhost(self.domain).create_context().unwrap();
        let ros = ros_args(args);
        let node_name = NodeName::new(&self.ns, name).unwrap();
        let params =
            Params::resolve(&node_name.fully_qualified_name(), name, vec![], &ros, &[]).unwrap();
        let node = RosNode::new(&context, node_name, name, &ros, &params).unwrap();
        self.contexts.push(context);
        Dds::new(node).unwrap()
    }
}

/// A domain of its own for test `index` (the tests of this binary run in parallel
/// threads); the pid spreads concurrent runs over 1..=101, apart from the other test
/// binaries' offsets.
fn domain_for(index: u16) -> u16 {
    let span = MAX_SAFE_DOMAIN_ID as u32;
    (1 + (std::process::id() * 13 + 30 + index as u32) % span) as u16
}

fn namespace_for(tag: &str) -> String {
    format!("/tp{}_{tag}", std::process::id())
}

fn in_process(tag: &str) -> InProcessGraph {
    InProcessGraph {
        bus: Bus::new(),
        ns: namespace_for(tag),
    }
}

fn dds(index: u16, tag: &str) -> DdsGraph {
    DdsGraph {
        domain: domain_for(index),
        ns: namespace_for(tag),
        contexts: Vec::new(),
    }
}

fn tensors(scale: f32) -> Vec<NamedTensor> {
    vec![
        NamedTensor::new(
            "l0.weight",
            vec![3, 2],
            (0..6).map(|i| i as f32 * scale).collect(),
        ),
        NamedTensor::new("l0.bias", vec![3], vec![scale, -scale, 0.5]),
    ]
}

fn batch(sequence: u64) -> TransitionBatch {
    TransitionBatch {
        worker: 1,
        sequence,
        env_steps: 10 * (sequence + 1),
        obs_dim: 2,
        act_dim: 1,
        obs: vec![1.0, 2.0],
        action: vec![0.5],
        next_obs: vec![3.0, sequence as f32],
        terminated: vec![false],
        truncated: vec![true],
        absorbing: vec![false],
        ..TransitionBatch::default()
    }
}

fn round_trip<G: Graph>(mut g: G) {
    let (mut trainer, mut policy) = (g.node("trainer", ""), g.node("policy", ""));
    let weights_out = trainer
        .publisher::<Weights>("weights/actor", QosKind::Latest)
        .unwrap();
    let batches_in = trainer.subscription::<TransitionBatch>("transitions", QosKind::Stream);
    let mut batches_in = batches_in.unwrap();
    let mut weights_in = policy
        .subscription::<Weights>("weights/actor", QosKind::Latest)
        .unwrap();
    let batches_out = policy
        .publisher::<TransitionBatch>("transitions", QosKind::Stream)
        .unwrap();
    assert_eq!(
        weights_in.topic(),
        format!("{}/weights/actor", namespace_for("rt"))
    );
    assert!(
        batches_out.wait_for_subscribers(1, LONG),
        "{}: no subscriber",
        G::NAME
    );
    assert!(
        weights_out.wait_for_subscribers(1, LONG),
        "{}: no subscriber",
        G::NAME
    );
    assert!(
        batches_in.wait_for_publishers(1, LONG),
        "{}: no publisher",
        G::NAME
    );

    let msg = WeightsEncoder::new("actor")
        .encode(
            tensors(0.25),
            Counters {
                learner_step: 3,
                env_steps: 77,
            },
            Time::from_nanos(9),
        )
        .unwrap();
    weights_out.publish(msg.clone()).unwrap();
    let got = weights_in.recv_timeout(LONG).unwrap();
    assert_eq!(got.as_ref(), Some(&msg), "{}", G::NAME);
    let mut dec = WeightsDecoder::new("actor", Layout::of_tensors(&tensors(1.0)));
    assert_eq!(dec.decode(got.unwrap()).unwrap().tensors, tensors(0.25));

    for s in 0..5 {
        batches_out.publish(batch(s)).unwrap();
    }
    for s in 0..5 {
        let got = batches_in.recv_timeout(LONG).unwrap();
        assert_eq!(got, Some(batch(s)), "{}", G::NAME);
    }
    assert_eq!(
        batches_in.recv_timeout(Duration::from_millis(200)).unwrap(),
        None
    );
}

fn late_subscriber_gets_the_latest_weights<G: Graph>(mut g: G) {
    let mut trainer = g.node("trainer", "");
    let out = trainer
        .publisher::<Weights>("weights/actor", QosKind::Latest)
        .unwrap();
    let mut enc = WeightsEncoder::new("actor");
    for v in 1..=3 {
        let msg = enc
            .encode(tensors(v as f32), Counters::default(), Time::default())
            .unwrap();
        out.publish(msg).unwrap();
    }
    // Joins after the three versions, remapped: it reads `policy_weights`.
    let mut policy = g.node("policy", "-r policy_weights:=weights/actor");
    let sub = policy
        .subscription::<Weights>("policy_weights", QosKind::Latest)
        .unwrap();
    let dec = WeightsDecoder::new("actor", Layout::of_tensors(&tensors(1.0)));
    let mut rx = WeightsReceiver::new(sub, dec);
    // In-process the late joiner gets version 3 and nothing else. rustdds (0.15) first
    // hands a transient-local reader of a keep-last-1 writer the writer's first sample
    // as well (seen: versions [1, 3]); the decoder's version order keeps that harmless:
    // the receiver ends on the newest and never goes back.
    let mut versions = Vec::new();
    let mut newest = None;
    while versions.last() != Some(&3) {
        let w = rx.recv_timeout(LONG).unwrap().expect("the latest weights");
        versions.push(w.version);
        newest = Some(w);
    }
    assert!(versions.windows(2).all(|v| v[0] < v[1]), "{versions:?}");
    if G::NAME == "in-process" {
        assert_eq!(versions, [3]);
    }
    eprintln!("{}: the late joiner got versions {versions:?}", G::NAME);
    assert_eq!(newest.unwrap().tensors, tensors(3.0), "{}", G::NAME);
    assert_eq!(rx.recv_timeout(Duration::from_millis(300)).unwrap(), None);
    // A fourth version reaches it as well.
    let msg = enc
        .encode(tensors(4.0), Counters::default(), Time::default())
        .unwrap();
    out.publish(msg).unwrap();
    assert_eq!(rx.recv_timeout(LONG).unwrap().map(|w| w.version), Some(4));
}

/// What a flood of three depths into a subscriber that takes nothing until the end gave.
struct Flood {
    accepted: u64,
    refused: u64,
    received: u64,
    lost: u64,
}

/// Nothing is dropped silently: every message a publish accepted is received or its
/// loss reported; a refused publish gives the message back.
fn stream_backpressure<G: Graph>(mut g: G) -> Flood {
    let (mut worker, mut learner) = (g.node("worker", ""), g.node("learner", ""));
    let mut sub = learner
        .subscription::<TransitionBatch>("/transitions_bp", QosKind::Stream)
        .unwrap();
    let out = worker
        .publisher::<TransitionBatch>("/transitions_bp", QosKind::Stream)
        .unwrap();
    assert!(out.wait_for_subscribers(1, LONG));
    // The subscriber takes the first message before the flood: from then on it knows
    // where this publisher's stream is, so every loss is reported (see the README).
    out.publish(batch(0)).unwrap();
    assert_eq!(sub.recv_timeout(LONG).unwrap().map(|b| b.sequence), Some(0));
    let (mut accepted, mut refused) = (0u64, 0u64);
    let mut given_back = None;
    let mut s = 1;
    while s < 3 * STREAM_DEPTH as u64 && refused < 2 {
        match out.publish(batch(s)) {
            Ok(()) => {
                accepted += 1;
                s += 1;
            }
            Err(e) => {
                assert!(e.to_string().contains("back-pressure"), "{e}");
                refused += 1;
                let back = e.into_message().expect("the message comes back");
                assert_eq!(back.sequence, s);
                given_back = Some(back);
            }
        }
    }
    let mut tally = Tally::default();
    tally.drain(&mut sub);
    assert_eq!(
        tally.received + tally.lost,
        accepted,
        "{}: a message vanished",
        G::NAME
    );
    if let Some(back) = given_back {
        // Room again: the message given back goes through.
        out.publish(back).unwrap();
        tally.drain(&mut sub);
        assert_eq!(tally.received + tally.lost, accepted + 1);
    }
    let Tally { received, lost, .. } = tally;
    eprintln!(
        "{}: accepted {accepted}, refused {refused}, received {received}, lost {lost}",
        G::NAME
    );
    Flood {
        accepted: accepted + u64::from(refused > 0),
        refused,
        received,
        lost,
    }
}

/// What a subscriber to a stream got.
#[derive(Default)]
struct Tally {
    received: u64,
    lost: u64,
    last: Option<u64>,
}

impl Tally {
    /// Takes everything until the stream is quiet for 1.5 s.
    fn drain(&mut self, sub: &mut liayn_transport::Subscription<TransitionBatch>) {
        loop {
            match sub.recv_timeout(Duration::from_millis(1500)) {
                Ok(Some(b)) => {
                    assert!(
                        self.last < Some(b.sequence),
                        "out of order: {:?} then {}",
                        self.last,
                        b.sequence
                    );
                    self.last = Some(b.sequence);
                    self.received += 1;
                }
                Ok(None) => return,
                Err(RecvError::Lost { missed, .. }) => self.lost += missed,
                Err(e) => panic!("{e}"),
            }
        }
    }
}

/// A tracing subscriber for this thread whose output the test reads.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Captured {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

fn bad_weights_are_refused_and_later_good_ones_accepted<G: Graph>(mut g: G) {
    let log = Captured::default();
    let writer = log.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || writer.clone())
        .with_ansi(false)
        .with_max_level(tracing::Level::ERROR)
        .finish();
    let _guard = tracing::subscriber::set_default(subscriber);

    let (mut trainer, mut policy) = (g.node("trainer", ""), g.node("policy", ""));
    let out = trainer
        .publisher::<Weights>("/weights/actor", QosKind::Latest)
        .unwrap();
    let sub = policy
        .subscription::<Weights>("/weights/actor", QosKind::Latest)
        .unwrap();
    let mut rx = WeightsReceiver::new(
        sub,
        WeightsDecoder::new("actor", Layout::of_tensors(&tensors(1.0))),
    );
    assert!(out.wait_for_subscribers(1, LONG));
    let mut enc = WeightsEncoder::new("actor");
    let good = |enc: &mut WeightsEncoder, x| {
        enc.encode(tensors(x), Counters::default(), Time::default())
            .unwrap()
    };

    out.publish(good(&mut enc, 1.0)).unwrap();
    assert_eq!(rx.recv_timeout(LONG).unwrap().map(|w| w.version), Some(1));

    let mut nan = good(&mut enc, 2.0);
    nan.tensors[1].data[2] = f32::NAN;
    nan.checksum = liayn_transport::checksum::weights_checksum(&nan.tensors);
    out.publish(nan).unwrap();
    assert_eq!(rx.recv_timeout(Duration::from_secs(3)).unwrap(), None);
    assert_eq!(rx.refused(), 1, "{}", G::NAME);
    assert!(
        matches!(rx.last_refusal(), Some(WeightsError::NonFinite { tensor, .. }) if tensor == "l0.bias")
    );

    let mut wrong_shape = good(&mut enc, 3.0);
    wrong_shape.tensors[0].shape = vec![2, 3];
    out.publish(wrong_shape).unwrap();
    assert_eq!(rx.recv_timeout(Duration::from_secs(3)).unwrap(), None);
    assert_eq!(rx.refused(), 2);

    out.publish(good(&mut enc, 4.0)).unwrap();
    let w = rx
        .recv_timeout(LONG)
        .unwrap()
        .expect("the good version after the bad ones");
    assert_eq!((w.version, w.tensors), (4, tensors(4.0)));
    let text = log.text();
    assert!(
        text.contains("ERROR")
            && text.contains("/weights/actor")
            && text.contains("`actor` version 2")
            && text.contains("`l0.bias`[2] is NaN")
            && text.contains("shape [2, 3], expected [3, 2]"),
        "{}: the refusals were not logged:\n{text}",
        G::NAME
    );
}

#[test]
fn in_process_round_trip() {
    round_trip(in_process("rt"));
}

#[test]
fn dds_round_trip() {
    round_trip(dds(0, "rt"));
}

#[test]
fn in_process_late_subscriber() {
    late_subscriber_gets_the_latest_weights(in_process("late"));
}

#[test]
fn dds_late_subscriber() {
    late_subscriber_gets_the_latest_weights(dds(1, "late"));
}

#[test]
fn in_process_stream_backpressure() {
    let f = stream_backpressure(in_process("bp"));
    // In-process the publisher is held back: the subscriber's queue is full, nothing lost.
    assert_eq!((f.refused, f.lost), (2, 0));
    assert_eq!(f.received, f.accepted);
}

#[test]
fn dds_stream_backpressure() {
    // Over DDS the reader's cache acknowledges, so a slow application shows as
    // reported losses at the subscriber (or, with a stalled reader, back-pressure); how
    // much of the flood the reader's cache holds is RustDDS's (all of it in some runs
    // here). What DDS promises: every accepted message received or its loss reported
    // (checked message by message above), and at least a keep-last depth received.
    let f = stream_backpressure(dds(2, "bp"));
    assert_eq!(f.received + f.lost, f.accepted, "a message vanished");
    assert!(
        f.received >= f.accepted.min(STREAM_DEPTH as u64),
        "received {} of {}: less than the reader's depth {STREAM_DEPTH}",
        f.received,
        f.accepted
    );
}

#[test]
fn in_process_bad_weights() {
    bad_weights_are_refused_and_later_good_ones_accepted(in_process("bad"));
}

#[test]
fn dds_bad_weights() {
    bad_weights_are_refused_and_later_good_ones_accepted(dds(3, "bad"));
}

#[test]
fn in_process_endpoints_must_agree_on_type_and_kind() {
    let mut g = in_process("agree");
    let mut n = g.node("n", "");
    let _w = n.publisher::<Weights>("x", QosKind::Latest).unwrap();
    let err = n
        .subscription::<TransitionBatch>("x", QosKind::Latest)
        .err()
        .unwrap();
    assert!(err.to_string().contains("liayn_msgs/msg/Weights"), "{err}");
    let err = n
        .subscription::<Weights>("x", QosKind::Stream)
        .err()
        .unwrap();
    assert!(err.to_string().contains("Latest"), "{err}");
    let _ = PublishError::<Weights>::Failed {
        topic: String::new(),
        reason: String::new(),
    }
    .into_message();
}

/// 40 participants on one host and domain, as `liayn graph` composes for the paper's 16
/// workers: every publisher is matched with its subscriber and delivers. Participant ids
/// 12 and above once never met each other (RustDDS probed ids 0..12 only, and `lo` has no
/// multicast); a match event lost to a full status channel left ros2-client's count at 0.
#[test]
fn forty_participants_on_one_host_all_discover_each_other() {
    const PAIRS: usize = 20;
    let mut g = dds(20, "forty");
    let mut ends = Vec::new();
    for i in 0..PAIRS {
        let mut a = g.node(&format!("a{i}"), "");
        let mut b = g.node(&format!("b{i}"), "");
        let out = a.publisher::<TransitionBatch>(&format!("pair{i}"), QosKind::Stream).unwrap();
        let sub = b.subscription::<TransitionBatch>(&format!("pair{i}"), QosKind::Stream).unwrap();
        ends.push((a, b, out, sub));
    }
    let deadline = std::time::Instant::now() + Duration::from_secs(40);
    let unmatched = |ends: &[(Dds, Dds, liayn_transport::Publisher<TransitionBatch>, _)]| -> Vec<usize> {
        (0..ends.len()).filter(|&i| ends[i].2.subscription_count() == 0).collect()
    };
    while !unmatched(&ends).is_empty() && std::time::Instant::now() < deadline {
        ends[0].0.idle(Duration::from_millis(200));
    }
    assert!(unmatched(&ends).is_empty(), "pairs never matched: {:?}", unmatched(&ends));
    for (i, (_, _, out, sub)) in ends.iter_mut().enumerate() {
        out.publish(batch(i as u64)).unwrap();
        let got = sub.recv_timeout(LONG).unwrap().map(|b| b.sequence);
        assert_eq!(got, Some(i as u64), "pair {i}");
    }
}

/// A stream subscription for several publishers keeps each one's burst while the
/// application takes nothing (a learner evaluating): with one keep-last history of
/// `STREAM_DEPTH` for all of them, 4 publishers of 200 lost hundreds.
#[test]
fn a_stream_subscription_for_many_publishers_loses_nothing_of_their_bursts() {
    const PUBLISHERS: usize = 4;
    const EACH: u64 = 200;
    let mut g = dds(21, "many");
    let mut learner = g.node("learner", "");
    let mut sub = learner.stream_subscription::<TransitionBatch>("/transitions_many", PUBLISHERS).unwrap();
    let mut workers: Vec<_> = (0..PUBLISHERS).map(|i| g.node(&format!("w{i}"), "")).collect();
    let outs: Vec<_> = workers
        .iter_mut()
        .map(|w| w.publisher::<TransitionBatch>("/transitions_many", QosKind::Stream).unwrap())
        .collect();
    assert!(outs.iter().all(|o| o.wait_for_subscribers(1, LONG)));
    assert!(sub.wait_for_publishers(PUBLISHERS, LONG));
    // Each writer's first sample is taken before the flood: from then on every loss is
    // reported (a reader learns where each writer's stream starts from its first sample).
    for o in &outs {
        o.publish(batch(0)).unwrap();
    }
    let mut first = 0;
    while first < PUBLISHERS {
        if sub.recv_timeout(LONG).unwrap().is_some() {
            first += 1;
        }
    }
    for s in 1..=EACH {
        for o in &outs {
            o.publish(batch(s)).unwrap();
        }
    }
    for o in &outs {
        assert!(o.flush(LONG), "every sample reached the reader's cache");
    }
    let (mut received, mut lost) = (0u64, 0u64);
    loop {
        match sub.recv_timeout(Duration::from_millis(1500)) {
            Ok(Some(_)) => received += 1,
            Ok(None) => break,
            Err(RecvError::Lost { missed, .. }) => lost += missed,
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!((received, lost), (PUBLISHERS as u64 * EACH, 0));
}
