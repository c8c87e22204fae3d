//! `liayn-record` and `liayn-play` as processes, with ros2-client publishers and
//! subscribers of the test on the other side, bags checked with liayn_bag's reader.
//!
//! Every test has a DDS domain and a namespace of its own, and only loopback traffic.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use byteorder::LittleEndian;
use liayn_bag::qos::QosProfile as BagQos;
use liayn_bag::{BagReader, BagWriter, ReadMode, TopicSpec, WriterOptions};
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_msgs::sensor_msgs::JointState;
use liayn_msgs::std_msgs::Header;
use liayn_msgs::RosMessage;
use liayn_ros::context::{DdsConfig, MAX_SAFE_DOMAIN_ID};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};

const LONG: Duration = Duration::from_secs(30);

/// A domain of its own for test `index` (the tests of this binary run in parallel
/// threads); the pid spreads concurrent runs over 1..=101.
fn domain_for(index: u16) -> u16 {
    let span = MAX_SAFE_DOMAIN_ID as u32;
    (1 + (std::process::id() * 11 + 50 + index as u32) % span) as u16
}

fn namespace_for(tag: &str) -> String {
    format!("/rb{}_{tag}", std::process::id())
}

/// A child process, killed (by its pid) and reaped when dropped.
struct ChildGuard {
    child: Child,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl ChildGuard {
    fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
    fn stdout_text(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }
    fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
    fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) on the pid of our own child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, signal);
        }
    }
    fn wait_for_stderr(&mut self, needle: &str) -> bool {
        let deadline = Instant::now() + LONG;
        while Instant::now() < deadline {
            if self.stderr_text().contains(needle) {
                return true;
            }
            if self.child.try_wait().expect("try_wait").is_some() {
                return self.stderr_text().contains(needle);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn work_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("liayn_rosbag_test_{}_{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn spawn(bin: &str, dir: &Path, tag: &str, domain: u16, args: &[&str]) -> ChildGuard {
    let (stdout, stderr) = (
        dir.join(format!("{tag}.stdout")),
        dir.join(format!("{tag}.stderr")),
    );
    let child = Command::new(bin)
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(File::create(&stdout).unwrap())
        .stderr(File::create(&stderr).unwrap())
        .spawn()
        .expect("start the node");
    ChildGuard {
        child,
        stdout,
        stderr,
    }
}

const RECORD: &str = env!("CARGO_BIN_EXE_liayn-record");
const PLAY: &str = env!("CARGO_BIN_EXE_liayn-play");

fn test_node(domain: u16, name: &str) -> (Context, Node) {
    let context = DdsConfig::localhost(domain)
        .create_context()
        .expect("DDS participant");
    let node = context
        .new_node(
            NodeName::new("/", name).unwrap(),
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .expect("node");
    (context, node)
}

fn topic<M: RosMessage>(node: &Node, name: &str, qos: &QosProfile) -> rustdds::Topic {
    node.create_topic(
        &Name::parse(name).unwrap(),
        MessageTypeName::new(M::PACKAGE, M::NAME),
        qos,
    )
    .unwrap()
}

fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(500)))
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

fn cdr<M: serde::Serialize>(msg: &M) -> Vec<u8> {
    let mut out = vec![0, 1, 0, 0];
    out.extend(cdr_encoding::to_vec::<M, LittleEndian>(msg).unwrap());
    out
}

fn decode<M: serde::de::DeserializeOwned>(data: &[u8]) -> M {
    assert_eq!(&data[..2], &[0, 1], "little-endian CDR");
    cdr_encoding::from_bytes::<M, LittleEndian>(&data[4..])
        .unwrap()
        .0
}

fn joints(k: u32) -> JointState {
    JointState {
        header: Header {
            stamp: Time {
                sec: 100 + k as i32,
                nanosec: k * 1000,
            },
            frame_id: "base".into(),
        },
        name: vec!["hip".into(), "knee".into()],
        position: vec![k as f64 * 0.5, -(k as f64)],
        velocity: vec![1.0, 2.0],
        effort: vec![],
    }
}

/// The `key=value` of `key` on the line starting with `prefix`.
fn field(text: &str, prefix: &str, key: &str) -> Option<String> {
    let line = text.lines().find(|l| l.starts_with(prefix))?;
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(&format!("{key}=")))
        .map(str::to_owned)
}

#[test]
fn records_publishers_and_finishes_the_bag_on_sigint() {
    let domain = domain_for(0);
    let ns = namespace_for("rec");
    let dir = work_dir("rec");
    let bag_dir = dir.join("bag");
    let (js_topic, clock_topic) = (format!("{ns}/joint_states"), format!("{ns}/clock"));
    let mut recorder = spawn(
        RECORD,
        &dir,
        "recorder",
        domain,
        &["-o", bag_dir.to_str().unwrap(), &js_topic, &clock_topic],
    );
    let (_context, mut node) = test_node(domain, "rec_publisher");
    let js_qos = reliable(50);
    let js = node
        .create_publisher::<JointState>(
            &topic::<JointState>(&node, &js_topic, &js_qos),
            Some(js_qos.clone()),
        )
        .unwrap();
    let clock_qos = QosProfile::publisher_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 1 });
    let clock = node
        .create_publisher::<Clock>(
            &topic::<Clock>(&node, &clock_topic, &clock_qos),
            Some(clock_qos.clone()),
        )
        .unwrap();
    for t in [&js_topic, &clock_topic] {
        assert!(
            recorder.wait_for_stderr(&format!("recording {t} (")),
            "the recorder did not subscribe to {t}:\n{}",
            recorder.stderr_text()
        );
    }
    // Let our writers match the recorder's readers (volatile: earlier messages are lost).
    std::thread::sleep(Duration::from_secs(1));
    const N: u32 = 150;
    let started = Instant::now();
    for k in 0..N {
        js.publish(joints(k)).unwrap();
        let _ = clock.publish(Clock {
            clock: Time {
                sec: k as i32,
                nanosec: 0,
            },
        });
        std::thread::sleep(Duration::from_millis(10));
    }
    let publishing = started.elapsed();
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        recorder.child.try_wait().unwrap().is_none(),
        "{}",
        recorder.stderr_text()
    );
    recorder.signal(libc::SIGINT);
    let status = recorder
        .wait_exit(LONG)
        .expect("SIGINT did not stop the recorder");
    assert!(status.success(), "{status}:\n{}", recorder.stderr_text());
    let out = recorder.stdout_text();
    assert_eq!(
        field(&out, "summary:", "topics").as_deref(),
        Some("2"),
        "{out}"
    );
    assert_eq!(
        field(&out, &format!("topic: {js_topic} "), "messages").as_deref(),
        Some(N.to_string().as_str()),
        "{out}"
    );

    // A finished bag: the strict reader takes it.
    let bag = BagReader::open(&bag_dir, ReadMode::Strict).unwrap();
    let t = bag.topic(&js_topic).expect("joint_states in the bag");
    assert_eq!(t.type_name, "sensor_msgs/msg/JointState");
    assert_eq!(t.schema.text, JointState::schema_text());
    assert_eq!(t.message_count, N as u64, "reliable: every message");
    // The publisher's QoS as discovered: reliable, volatile, history not discoverable.
    let offered = &t.offered_qos_profiles;
    assert_eq!(offered.len(), 1, "{offered:?}");
    assert_eq!(
        offered[0].reliability,
        liayn_bag::qos::Reliability::Reliable
    );
    assert_eq!(offered[0].durability, liayn_bag::qos::Durability::Volatile);
    assert_eq!(offered[0].history, liayn_bag::qos::History::Unknown);
    let c = bag.topic(&clock_topic).expect("clock in the bag");
    assert_eq!(c.type_name, "rosgraph_msgs/msg/Clock");
    assert_eq!(
        c.offered_qos_profiles[0].reliability,
        liayn_bag::qos::Reliability::BestEffort
    );
    assert!(c.message_count > N as u64 / 2, "{}", c.message_count);

    let msgs: Vec<_> = bag
        .messages_on(&[js_topic.as_str()])
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    for (k, m) in msgs.iter().enumerate() {
        assert_eq!(
            decode::<JointState>(&m.data),
            joints(k as u32),
            "message {k}"
        );
        assert!(
            m.publish_time <= m.log_time + 5_000_000,
            "sent before received"
        );
    }
    // Log times are receive times: they span the publishing, 10 ms apart on average.
    let span = Duration::from_nanos(msgs[msgs.len() - 1].log_time - msgs[0].log_time);
    assert!(
        span > publishing.mul_f64(0.7) && span < publishing.mul_f64(1.3),
        "{span:?} vs {publishing:?}"
    );
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    assert!(
        now - msgs[0].log_time < 60_000_000_000,
        "log times are wall-clock times"
    );
}

/// A bag written by liayn_bag: `n` JointStates on `topic` every `period`, offered `qos`.
fn write_bag(dir: &Path, topic: &str, qos: BagQos, n: u32, period: Duration) -> Vec<Vec<u8>> {
    let mut bag = BagWriter::create(dir, WriterOptions::default()).unwrap();
    let id = bag
        .add_topic(TopicSpec {
            offered_qos_profiles: vec![qos],
            ..TopicSpec::new(topic, JointState::TYPE_NAME, JointState::schema_text())
        })
        .unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    let mut written = Vec::new();
    for k in 0..n {
        let data = cdr(&joints(k));
        bag.write(id, t0 + k as u64 * period.as_nanos() as u64, &data)
            .unwrap();
        written.push(data);
    }
    bag.finish().unwrap();
    written
}

/// Receives from `sub` until `n` messages came or `timeout` passed, with arrival times.
fn receive<M: RosMessage>(
    sub: &ros2_client::Subscription<M>,
    n: usize,
    timeout: Duration,
) -> Vec<(Instant, M)> {
    let deadline = Instant::now() + timeout;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < deadline {
        match sub.take() {
            Ok(Some((m, _))) => got.push((Instant::now(), m)),
            Ok(None) => std::thread::sleep(Duration::from_micros(500)),
            Err(e) => panic!("reading failed: {e:?}"),
        }
    }
    got
}

#[test]
fn plays_every_message_with_its_spacing_at_rates_1_and_2() {
    let domain = domain_for(1);
    let ns = namespace_for("play");
    let dir = work_dir("play");
    const N: u32 = 25;
    let period = Duration::from_millis(40);
    // Recorded under another name, published under ours: remapping is exercised.
    write_bag(
        &dir.join("bag"),
        "/recorded/joint_states",
        BagQos::default(),
        N,
        period,
    );
    let target = format!("{ns}/joint_states");
    let (_context, mut node) = test_node(domain, "play_probe");
    let qos = reliable(100);
    let sub = node
        .create_subscription::<JointState>(
            &topic::<JointState>(&node, &target, &qos),
            Some(qos.clone()),
        )
        .unwrap();
    let mut spans = Vec::new();
    for (i, rate) in ["1", "2"].into_iter().enumerate() {
        let remap = format!("/recorded/joint_states:={target}");
        let mut player = spawn(
            PLAY,
            &dir,
            &format!("player{i}"),
            domain,
            &[
                dir.join("bag").to_str().unwrap(),
                "--rate",
                rate,
                "--remap",
                &remap,
                "--wait-for-subscribers",
                "--delay",
                "0.5",
            ],
        );
        let got = receive(&sub, N as usize, LONG);
        assert_eq!(
            got.len(),
            N as usize,
            "rate {rate}: {} of {N} (positions {:?}):\n{}",
            got.len(),
            got.iter().map(|(_, m)| m.position[0]).collect::<Vec<_>>(),
            player.stderr_text()
        );
        for (k, (_, m)) in got.iter().enumerate() {
            assert_eq!(*m, joints(k as u32), "rate {rate}, message {k}");
        }
        let status = player
            .wait_exit(LONG)
            .expect("the player did not stop at the end");
        assert!(status.success(), "{status}:\n{}", player.stderr_text());
        let out = player.stdout_text();
        assert_eq!(
            field(&out, "summary:", "messages").as_deref(),
            Some("25"),
            "{out}"
        );
        assert_eq!(
            field(&out, "topic: /recorded/joint_states", "published_as"),
            Some(target.clone())
        );
        assert!(!player.stderr_text().contains("panicked"));
        let span = got[got.len() - 1].0 - got[0].0;
        let expected = (period * (N - 1)).div_f64(rate.parse().unwrap());
        assert!(
            span > expected.mul_f64(0.75) && span < expected.mul_f64(1.35),
            "rate {rate}: {span:?} for {expected:?}"
        );
        spans.push(span);
    }
    let ratio = spans[0].as_secs_f64() / spans[1].as_secs_f64();
    assert!(
        (1.6..2.5).contains(&ratio),
        "rate 1 / rate 2 spans: {ratio}"
    );
}

#[test]
fn clock_and_loop_until_sigint() {
    let domain = domain_for(2);
    let ns = namespace_for("clock");
    let dir = work_dir("clock");
    let t0 = 1_700_000_000_000_000_000u64;
    write_bag(
        &dir.join("bag"),
        &format!("{ns}/joint_states"),
        BagQos::default(),
        10,
        Duration::from_millis(50),
    );
    let (_context, mut node) = test_node(domain, "clock_probe");
    let cq = liayn_ros::qos::clock();
    let clock = node
        .create_subscription::<Clock>(&topic::<Clock>(&node, "/clock", &cq), Some(cq.clone()))
        .unwrap();
    let mut player = spawn(
        PLAY,
        &dir,
        "player",
        domain,
        &[
            dir.join("bag").to_str().unwrap(),
            "--clock",
            "50",
            "--loop",
            "--rate",
            "2",
        ],
    );
    // 10 messages 50 ms apart at rate 2: a pass is 225 ms; 1.5 s of ticks is several passes.
    let first = receive(&clock, 1, LONG);
    assert_eq!(first.len(), 1, "no /clock:\n{}", player.stderr_text());
    let ticks = receive(&clock, 10_000, Duration::from_millis(1500));
    assert!(
        player.child.try_wait().unwrap().is_none(),
        "--loop ended:\n{}",
        player.stderr_text()
    );
    player.signal(libc::SIGINT);
    let status = player
        .wait_exit(LONG)
        .expect("SIGINT did not stop the player");
    assert!(status.success(), "{status}:\n{}", player.stderr_text());
    let out = player.stdout_text();
    assert_eq!(
        field(&out, "summary:", "interrupted").as_deref(),
        Some("true"),
        "{out}"
    );
    let loops: u64 = field(&out, "summary:", "loops").unwrap().parse().unwrap();
    assert!(loops >= 3, "{out}");
    // 50 Hz for 1.5 s, loosely (a shared machine).
    assert!((40..=90).contains(&ticks.len()), "{} ticks", ticks.len());
    let end = t0 + 450_000_000;
    let mut backwards = 0;
    for w in ticks.windows(2) {
        let (a, b) = (
            w[0].1.clock.to_nanos() as u64,
            w[1].1.clock.to_nanos() as u64,
        );
        assert!((t0..=end).contains(&b), "{b} outside the bag's time");
        backwards += usize::from(b < a);
        if b >= a {
            // Within a pass the bag time runs at twice the wall clock.
            let wall = (w[1].0 - w[0].0).as_nanos() as f64;
            if wall > 15e6 && b < end {
                let slope = (b - a) as f64 / wall;
                assert!((1.0..3.5).contains(&slope), "slope {slope}");
            }
        }
    }
    assert!(
        backwards >= 2,
        "each new pass starts the clock again: {backwards}"
    );
}

#[test]
fn a_played_bag_records_back_byte_for_byte() {
    let domain = domain_for(3);
    let ns = namespace_for("round");
    let dir = work_dir("round");
    // std_msgs/String is not in liayn_msgs: recorded with an empty schema, bytes kept.
    let (js_topic, chatter) = (format!("{ns}/joint_states"), format!("{ns}/chatter"));
    let mut bag = BagWriter::create(dir.join("in"), WriterOptions::default()).unwrap();
    let js = bag
        .add_topic(TopicSpec::new(
            &js_topic,
            JointState::TYPE_NAME,
            JointState::schema_text(),
        ))
        .unwrap();
    let ch = bag
        .add_topic(TopicSpec {
            offered_qos_profiles: vec![BagQos::sensor_data()],
            ..TopicSpec::new(&chatter, "std_msgs/msg/String", "string data\n")
        })
        .unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    let mut expected: Vec<(String, Vec<u8>)> = Vec::new();
    for k in 0..30u32 {
        let d = cdr(&joints(k));
        bag.write(js, t0 + k as u64 * 20_000_000, &d).unwrap();
        expected.push((js_topic.clone(), d));
        if k % 3 == 0 {
            // an odd length, so the CDR body ends unaligned
            let d = liayn_bag::cdr::CdrWriter::new()
                .string(&format!("hello {k}"))
                .finish();
            bag.write(ch, t0 + k as u64 * 20_000_000 + 1, &d).unwrap();
            expected.push((chatter.clone(), d));
        }
    }
    bag.finish().unwrap();

    let out_dir = dir.join("out");
    let mut recorder = spawn(
        RECORD,
        &dir,
        "recorder",
        domain,
        &[
            "-o",
            out_dir.to_str().unwrap(),
            "--unknown-types",
            "empty_schema",
            &js_topic,
            &chatter,
        ],
    );
    let mut player = spawn(
        PLAY,
        &dir,
        "player",
        domain,
        &[
            dir.join("in").to_str().unwrap(),
            "--wait-for-subscribers",
            "--delay",
            "1",
        ],
    );
    let status = player.wait_exit(LONG).expect("the player did not finish");
    assert!(status.success(), "{status}:\n{}", player.stderr_text());
    std::thread::sleep(Duration::from_millis(500));
    recorder.signal(libc::SIGTERM);
    let status = recorder
        .wait_exit(LONG)
        .expect("SIGTERM did not stop the recorder");
    assert!(status.success(), "{status}:\n{}", recorder.stderr_text());

    let recorded = BagReader::open(&out_dir, ReadMode::Strict).unwrap();
    let got: Vec<(String, Vec<u8>)> = recorded
        .messages()
        .map(|m| m.unwrap())
        .map(|m| (m.topic.name.clone(), m.data))
        .collect();
    for topic in [&js_topic, &chatter] {
        // RTPS pads each DATA submessage to 4 bytes, and rustdds does not mark the padding
        // in the encapsulation options: a body that ends unaligned arrives with up to 3
        // zero bytes after it (which CDR decoders ignore). Everything else is the same.
        let want: Vec<Vec<u8>> = expected
            .iter()
            .filter(|(t, _)| t == topic)
            .map(|(_, d)| {
                let mut padded = d.clone();
                padded.resize(d.len().div_ceil(4) * 4, 0);
                padded
            })
            .collect();
        let have: Vec<&Vec<u8>> = got
            .iter()
            .filter(|(t, _)| t == topic)
            .map(|(_, d)| d)
            .collect();
        assert_eq!(have.len(), want.len(), "{topic}");
        for (k, (h, w)) in have.iter().zip(&want).enumerate() {
            assert_eq!(*h, w, "{topic} message {k}");
        }
    }
    assert!(
        expected.iter().any(|(_, d)| d.len() % 4 != 0),
        "the test has unaligned bodies"
    );
    let c = recorded.topic(&chatter).unwrap();
    assert_eq!(c.type_name, "std_msgs/msg/String");
    assert_eq!(c.schema.text, "");
    // The player offered what the bag said; the recorder saw and kept it.
    assert_eq!(
        c.offered_qos_profiles[0].reliability,
        liayn_bag::qos::Reliability::BestEffort
    );
    assert!(recorder.stderr_text().contains("empty schema"));
}

#[test]
fn bad_bags_fail_with_a_clear_message() {
    let dir = work_dir("bad");
    let good = dir.join("good");
    write_bag(
        &good,
        "/x",
        BagQos::default(),
        200,
        Duration::from_millis(10),
    );
    let mcap = good.join("good_0.mcap");
    let bytes = std::fs::read(&mcap).unwrap();
    let truncated = dir.join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let garbage = dir.join("garbage.mcap");
    std::fs::write(
        &garbage,
        (0..4096u32)
            .map(|i| (i * 7919 % 251) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let empty_dir = dir.join("empty_dir");
    std::fs::create_dir_all(&empty_dir).unwrap();
    let missing = dir.join("missing");
    let cases: [(&Path, &[&str], &str); 6] = [
        (&truncated, &[], "truncated"),
        (&empty, &[], "empty"),
        (&garbage, &[], "not an MCAP file"),
        (&empty_dir, &[], "no metadata.yaml"),
        (&missing, &[], "no such file"),
        (&good, &["--topics", "/nope"], "no topic /nope"),
    ];
    for (i, (path, extra, needle)) in cases.into_iter().enumerate() {
        let mut args = vec![path.to_str().unwrap()];
        args.extend_from_slice(extra);
        let mut p = spawn(
            PLAY,
            &dir,
            &format!("bad{i}"),
            domain_for(10 + i as u16),
            &args,
        );
        let status = p.wait_exit(LONG).expect("the player did not exit");
        let err = p.stderr_text();
        assert_eq!(status.code(), Some(1), "{path:?}: {status}\n{err}");
        assert!(
            err.contains("liayn-play: error: ") && err.contains(needle),
            "{path:?}:\n{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    // The truncated file plays its complete chunks with --recover.
    let mut p = spawn(
        PLAY,
        &dir,
        "recover",
        domain_for(20),
        &[truncated.to_str().unwrap(), "--recover", "--rate", "20"],
    );
    let status = p.wait_exit(LONG).expect("the player did not exit");
    assert!(status.success(), "{status}:\n{}", p.stderr_text());
    let played: u64 = field(&p.stdout_text(), "summary:", "messages")
        .unwrap()
        .parse()
        .unwrap();
    assert!(0 < played && played < 200, "{played}");
}

#[test]
fn a_killed_recorder_leaves_its_complete_chunks() {
    let domain = domain_for(4);
    let ns = namespace_for("kill");
    let dir = work_dir("kill");
    let bag_dir = dir.join("bag");
    let js_topic = format!("{ns}/joint_states");
    let mut recorder = spawn(
        RECORD,
        &dir,
        "recorder",
        domain,
        &["-o", bag_dir.to_str().unwrap(), &js_topic],
    );
    let (_context, mut node) = test_node(domain, "kill_publisher");
    let qos = reliable(50);
    let js = node
        .create_publisher::<JointState>(
            &topic::<JointState>(&node, &js_topic, &qos),
            Some(qos.clone()),
        )
        .unwrap();
    assert!(
        recorder.wait_for_stderr(&format!("recording {js_topic} (")),
        "{}",
        recorder.stderr_text()
    );
    std::thread::sleep(Duration::from_millis(500));
    // 3.5 s at 100 Hz: chunks close every second of log time, and the last half second
    // is in the open chunk when the recorder is killed.
    for k in 0..350 {
        js.publish(joints(k)).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    recorder.signal(libc::SIGKILL);
    let status = recorder.wait_exit(LONG).unwrap();
    assert!(!status.success());
    let err = BagReader::open(&bag_dir, ReadMode::Strict)
        .unwrap_err()
        .to_string();
    assert!(err.contains("truncated"), "{err}");
    let bag = BagReader::open(&bag_dir, ReadMode::Lenient).unwrap();
    let n = bag.message_count();
    assert!(
        (100..350).contains(&n),
        "{n} messages in the complete chunks"
    );
    for (k, m) in bag.messages().enumerate() {
        assert_eq!(decode::<JointState>(&m.unwrap().data), joints(k as u32));
    }
}
