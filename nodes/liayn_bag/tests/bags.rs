//! Write → read round trips, and every kind of bad input the reader must refuse or recover.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use liayn_bag::cdr::{CdrReader, CdrWriter};
use liayn_bag::metadata::BagMetadata;
use liayn_bag::{
    ros2msg_schema, BagReader, BagWriter, ChunkCompression, Error, QosProfile, ReadMode, TopicSpec,
    WriterOptions,
};

const TIME_MSG: &str = "int32 sec\nuint32 nanosec\n";
const HEADER_MSG: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";

fn joint_state_topic() -> TopicSpec {
    TopicSpec {
        offered_qos_profiles: vec![QosProfile::sensor_data()],
        ..TopicSpec::new(
            "/joint_states",
            "sensor_msgs/msg/JointState",
            ros2msg_schema(
                "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
                &[("std_msgs/msg/Header", HEADER_MSG), ("builtin_interfaces/msg/Time", TIME_MSG)],
            ),
        )
    }
}

fn clock_topic() -> TopicSpec {
    TopicSpec::new(
        "/clock",
        "rosgraph_msgs/msg/Clock",
        ros2msg_schema(
            "builtin_interfaces/Time clock",
            &[("builtin_interfaces/Time", TIME_MSG)],
        ),
    )
}

fn string_topic(name: &str) -> TopicSpec {
    TopicSpec::new(
        name,
        "std_msgs/msg/String",
        ros2msg_schema("string data", &[]),
    )
}

fn joint_state(t: u64, k: usize) -> Vec<u8> {
    let q: Vec<f64> = (0..3).map(|j| (k * 3 + j) as f64 * 0.01).collect();
    let mut w = CdrWriter::new();
    w.header(t, "base")
        .strings(&["a", "b", "c"])
        .f64s(&q)
        .f64s(&q)
        .f64s(&[]);
    w.finish()
}

/// (topic, log time, payload) as written.
type Written = Vec<(String, u64, Vec<u8>)>;

const T0: u64 = 1_717_000_000_000_000_000;

/// Writes `steps` steps of /clock, /joint_states and (every 10th) /chatter at 100 Hz.
fn write_sample(dir: &Path, options: WriterOptions, steps: usize) -> (BagMetadata, Written) {
    let mut bag = BagWriter::create(dir, options).unwrap();
    let js = bag.add_topic(joint_state_topic()).unwrap();
    let clock = bag.add_topic(clock_topic()).unwrap();
    let chatter = bag.add_topic(string_topic("/chatter")).unwrap();
    let mut written = Written::new();
    for k in 0..steps {
        let t = T0 + k as u64 * 10_000_000;
        let c = CdrWriter::new().time(t).finish();
        bag.write(clock, t, &c).unwrap();
        written.push(("/clock".into(), t, c));
        let j = joint_state(t, k);
        bag.write(js, t + 1000, &j).unwrap();
        written.push(("/joint_states".into(), t + 1000, j));
        if k % 10 == 0 {
            let s = CdrWriter::new().string(&format!("step {k}")).finish();
            // same log time as the joint state: file order must break the tie
            bag.write(chatter, t + 1000, &s).unwrap();
            written.push(("/chatter".into(), t + 1000, s));
        }
    }
    (bag.finish().unwrap(), written)
}

fn small_chunks() -> WriterOptions {
    WriterOptions {
        chunk_size: 2048,
        ..WriterOptions::default()
    }
}

fn read_all(reader: &BagReader) -> Written {
    reader
        .messages()
        .map(|m| {
            let m = m.unwrap();
            (m.topic.name.clone(), m.log_time, m.data)
        })
        .collect()
}

fn mcap_file(dir: &Path) -> PathBuf {
    let name = format!("{}_0.mcap", dir.file_name().unwrap().to_str().unwrap());
    dir.join(name)
}

#[test]
fn round_trip_counts_order_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("demo");
    let (meta, written) = write_sample(&dir, small_chunks(), 200);
    assert_eq!(meta.message_count, 420);

    for path in [dir.clone(), mcap_file(&dir)] {
        let bag = BagReader::open(&path, ReadMode::Strict).unwrap();
        assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
        assert!(bag.truncations().is_empty());
        assert_eq!(bag.message_count(), 420);
        let counts: BTreeMap<_, _> = bag
            .topics()
            .iter()
            .map(|t| (t.name.as_str(), t.message_count))
            .collect();
        assert_eq!(
            counts,
            BTreeMap::from([("/chatter", 20), ("/clock", 200), ("/joint_states", 200)])
        );
        assert!(bag.files()[0].chunk_count > 5, "small chunks give several");
        // written in log-time order already, so reading gives exactly what was written
        assert_eq!(read_all(&bag), written);
        assert_eq!(bag.time_range(), Some((T0, T0 + 199 * 10_000_000 + 1000)));

        let js = bag.topic("/joint_states").unwrap();
        assert_eq!(js.type_name, "sensor_msgs/msg/JointState");
        assert_eq!(js.schema.encoding, "ros2msg");
        assert!(js.schema.text.contains("\nMSG: std_msgs/Header\n"));
        assert_eq!(js.offered_qos_profiles, vec![QosProfile::sensor_data()]);
    }

    // topic filter, and the payloads decode
    let bag = BagReader::open(&dir, ReadMode::Strict).unwrap();
    let clocks: Vec<_> = bag
        .messages_on(&["/clock"])
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(clocks.len(), 200);
    for (k, m) in clocks.iter().enumerate() {
        let t = CdrReader::new(&m.data).unwrap().time().unwrap();
        assert_eq!(t as u64, T0 + k as u64 * 10_000_000);
        assert_eq!(m.type_name(), "rosgraph_msgs/msg/Clock");
    }
    let err = bag.messages_on(&["/nope"]).unwrap_err().to_string();
    assert!(
        err.contains("no topic /nope") && err.contains("/clock"),
        "{err}"
    );
}

#[test]
fn every_compression_round_trips() {
    for compression in [
        ChunkCompression::None,
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("c");
        let opts = WriterOptions {
            compression,
            ..small_chunks()
        };
        let (_, written) = write_sample(&dir, opts, 50);
        let bag = BagReader::open(&dir, ReadMode::Strict).unwrap();
        assert_eq!(read_all(&bag), written, "{compression:?}");
    }
}

#[test]
fn messages_come_out_in_log_time_order_across_overlapping_chunks() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("shuffled");
    let mut bag = BagWriter::create(
        &dir,
        WriterOptions {
            chunk_size: 300, // a few messages per chunk
            max_chunk_duration_ns: None,
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let a = bag.add_topic(string_topic("/a")).unwrap();
    let b = bag.add_topic(string_topic("/b")).unwrap();
    // a deterministic permutation of 0..500 (7 is coprime to 500), plus ties
    let mut written = Written::new();
    for i in 0..500u64 {
        let t = T0 + (i * 7 % 500) * 1000;
        let (id, name) = if i % 3 == 0 { (b, "/b") } else { (a, "/a") };
        let payload = CdrWriter::new().string(&format!("m{i}")).finish();
        bag.write(id, t, &payload).unwrap();
        written.push((name.to_string(), t, payload));
    }
    bag.finish().unwrap();
    // a stable sort keeps file order among equal times: what the reader must do
    written.sort_by_key(|w| w.1);
    let reader = BagReader::open(&dir, ReadMode::Strict).unwrap();
    assert!(reader.files()[0].chunk_count > 20);
    assert_eq!(read_all(&reader), written);
    let only_b: Vec<_> = reader
        .messages_on(&["/b"])
        .unwrap()
        .map(|m| m.unwrap().log_time)
        .collect();
    let expected: Vec<_> = written
        .iter()
        .filter(|w| w.0 == "/b")
        .map(|w| w.1)
        .collect();
    assert_eq!(only_b, expected);
}

#[test]
fn metadata_yaml_is_what_rosbag2_expects() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("meta");
    let (meta, _) = write_sample(&dir, WriterOptions::default(), 30);
    let parsed = BagMetadata::read(&dir.join("metadata.yaml")).unwrap();
    assert_eq!(parsed, meta);
    assert_eq!(parsed.version, 9);
    assert_eq!(parsed.storage_identifier, "mcap");
    assert_eq!(parsed.relative_file_paths, vec!["meta_0.mcap".to_string()]);
    assert_eq!(parsed.files[0].path, "meta_0.mcap");
    assert_eq!(parsed.files[0].message_count, 63);
    assert_eq!(parsed.message_count, 63);
    assert_eq!(parsed.starting_time.nanoseconds_since_epoch, T0);
    assert_eq!(parsed.duration.nanoseconds, 29 * 10_000_000 + 1000);
    assert_eq!(parsed.compression_mode, "");
    assert_eq!(parsed.ros_distro, "jazzy");
    let topics: Vec<_> = parsed
        .topics_with_message_count
        .iter()
        .map(|t| {
            (
                t.topic_metadata.name.as_str(),
                t.topic_metadata.type_name.as_str(),
                t.message_count,
            )
        })
        .collect();
    assert_eq!(
        topics,
        [
            ("/joint_states", "sensor_msgs/msg/JointState", 30),
            ("/clock", "rosgraph_msgs/msg/Clock", 30),
            ("/chatter", "std_msgs/msg/String", 3)
        ]
    );
    assert!(parsed
        .topics_with_message_count
        .iter()
        .all(|t| t.topic_metadata.serialization_format == "cdr"));
    // the MCAP carries the same information in its rosbag2 metadata record
    let bag = BagReader::open(mcap_file(&dir), ReadMode::Strict).unwrap();
    assert_eq!(bag.embedded_metadata(), Some(meta.to_inner_yaml().as_str()));
}

#[test]
fn metadata_yaml_is_written_at_start_and_as_chunks_complete() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("live");
    let mut bag = BagWriter::create(&dir, small_chunks()).unwrap();
    let read = || BagMetadata::read(&dir.join("metadata.yaml")).unwrap();
    assert_eq!(read().message_count, 0);
    assert_eq!(read().relative_file_paths, vec!["live_0.mcap".to_string()]);
    let c = bag.add_topic(clock_topic()).unwrap();
    assert_eq!(read().topics_with_message_count.len(), 1);
    for k in 0..500u64 {
        bag.write(c, T0 + k, &CdrWriter::new().time(T0 + k).finish())
            .unwrap();
    }
    // only messages in closed chunks are counted while recording
    let live = read();
    assert!(
        live.message_count > 0 && live.message_count < 500,
        "{}",
        live.message_count
    );
    assert_eq!(live.message_count, bag.metadata().message_count);
    assert_eq!(bag.finish().unwrap().message_count, 500);
    assert_eq!(read().message_count, 500);
}

#[test]
fn killed_writer_leaves_its_complete_chunks_readable() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let mut bag = BagWriter::create(&dir, small_chunks()).unwrap();
    let c = bag.add_topic(clock_topic()).unwrap();
    let mut written = Written::new();
    for k in 0..700u64 {
        let p = CdrWriter::new().time(T0 + k * 1000).finish();
        bag.write(c, T0 + k * 1000, &p).unwrap();
        written.push(("/clock".into(), T0 + k * 1000, p));
    }
    // No finish, no Drop, no flush of the BufWriter: what SIGKILL leaves behind.
    std::mem::forget(bag);

    let err = BagReader::open(&dir, ReadMode::Strict).unwrap_err();
    assert!(matches!(err, Error::Truncated { .. }), "{err}");
    assert!(err.to_string().contains("killed_0.mcap"), "{err}");

    let bag = BagReader::open(&dir, ReadMode::Lenient).unwrap();
    let got = read_all(&bag);
    assert!(got.len() > 500 && got.len() < 700, "{}", got.len());
    assert_eq!(got[..], written[..got.len()]);
    // metadata.yaml was rewritten after each chunk, so it agrees with what survived
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    assert_eq!(bag.metadata().unwrap().message_count, got.len() as u64);
    let t = &bag.truncations()[0];
    assert!(
        t.detail.contains("never closed") || t.detail.contains("declares"),
        "{}",
        t.detail
    );
    assert_eq!(t.complete_chunks, bag.files()[0].chunk_count);
}

#[test]
fn truncated_at_many_offsets_never_panics_and_recovers_complete_chunks() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("full");
    let (_, written) = write_sample(&dir, small_chunks(), 120);
    let full = std::fs::read(mcap_file(&dir)).unwrap();
    let cut_path = tmp.path().join("cut.mcap");
    let mut offsets: Vec<usize> = (0..full.len()).step_by(37).collect();
    offsets.extend(0..20);
    offsets.extend(full.len() - 120..full.len());
    let mut last_count = 0;
    offsets.sort();
    offsets.dedup();
    for &cut in &offsets {
        std::fs::write(&cut_path, &full[..cut]).unwrap();
        let strict = BagReader::open(&cut_path, ReadMode::Strict);
        let e = strict.expect_err("a cut file must not open strictly");
        let msg = e.to_string();
        assert!(msg.contains("cut.mcap"), "{msg}");
        match cut {
            0 => assert!(matches!(e, Error::EmptyFile { .. }), "{msg}"),
            _ => assert!(matches!(e, Error::Truncated { .. }), "cut at {cut}: {msg}"),
        }
        match BagReader::open(&cut_path, ReadMode::Lenient) {
            Ok(bag) => {
                let got = read_all(&bag);
                assert_eq!(got.len() as u64, bag.message_count());
                // complete chunks are a prefix of what was written
                assert_eq!(got[..], written[..got.len()], "cut at {cut}");
                assert!(
                    got.len() >= last_count,
                    "more bytes never give fewer messages"
                );
                last_count = got.len();
                assert_eq!(bag.truncations().len(), 1);
            }
            // too short to hold even the header
            Err(e) => assert!(cut < 40, "cut at {cut}: {e}"),
        }
    }
    // the last cuts are inside the summary: all data is there
    assert_eq!(last_count, written.len());
}

#[test]
fn truncated_bag_folder_strict_errors_lenient_warns() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("cutbag");
    write_sample(&dir, small_chunks(), 100);
    let file = mcap_file(&dir);
    let full = std::fs::read(&file).unwrap();
    std::fs::write(&file, &full[..full.len() / 2]).unwrap();
    let e = BagReader::open(&dir, ReadMode::Strict)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("truncated at byte") && e.contains("lenient"),
        "{e}"
    );
    let bag = BagReader::open(&dir, ReadMode::Lenient).unwrap();
    assert!(bag.message_count() > 0 && bag.message_count() < 210);
    // the finished metadata.yaml counts 210: the difference is a warning, the data wins
    assert!(
        bag.warnings().iter().any(|w| w.contains("210")),
        "{:?}",
        bag.warnings()
    );
    let info = bag.info().to_string();
    assert!(
        info.contains("Truncated:") && info.contains("Warning:"),
        "{info}"
    );
}

#[test]
fn corrupt_bytes_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("src");
    write_sample(&dir, small_chunks(), 60);
    let full = std::fs::read(mcap_file(&dir)).unwrap();
    let path = tmp.path().join("flipped.mcap");
    let mut errors = 0;
    for at in (0..full.len()).step_by(13) {
        let mut bytes = full.clone();
        bytes[at] ^= 0x5a;
        std::fs::write(&path, &bytes).unwrap();
        for mode in [ReadMode::Strict, ReadMode::Lenient] {
            match BagReader::open(&path, mode) {
                Ok(bag) => {
                    for m in bag.messages() {
                        if m.is_err() {
                            errors += 1;
                        }
                    }
                }
                Err(e) => {
                    assert!(e.to_string().contains("flipped.mcap"), "{e}");
                    errors += 1;
                }
            }
        }
    }
    assert!(errors > 0);
}

#[test]
fn corrupt_chunk_is_reported_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("crc");
    write_sample(
        &dir,
        WriterOptions {
            compression: ChunkCompression::None,
            ..small_chunks()
        },
        60,
    );
    let file = mcap_file(&dir);
    let mut bytes = std::fs::read(&file).unwrap();
    // flip a byte inside the first uncompressed chunk's payloads (a /clock message's bytes)
    let at = bytes.windows(4).position(|w| w == [0, 1, 0, 0]).unwrap() + 5;
    bytes[at] ^= 0xff;
    std::fs::write(&file, &bytes).unwrap();
    let bag = BagReader::open(&dir, ReadMode::Strict).unwrap();
    let err = bag
        .messages()
        .find_map(|m| m.err())
        .expect("the CRC must catch it");
    let msg = err.to_string();
    assert!(msg.contains("crc_0.mcap") && msg.contains("CRC"), "{msg}");
}

#[test]
fn empty_bags_and_empty_files() {
    let tmp = tempfile::tempdir().unwrap();
    // a finished bag with a topic and no messages is valid
    let dir = tmp.path().join("empty");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    w.add_topic(string_topic("/chatter")).unwrap();
    w.finish().unwrap();
    let bag = BagReader::open(&dir, ReadMode::Strict).unwrap();
    assert_eq!(bag.message_count(), 0);
    assert_eq!(bag.topics().len(), 1);
    assert_eq!(bag.messages().count(), 0);
    assert!(bag.info().to_string().contains("Messages:          0"));
    // and with no topics at all
    let dir = tmp.path().join("nothing");
    BagWriter::create(&dir, WriterOptions::default())
        .unwrap()
        .finish()
        .unwrap();
    assert_eq!(
        BagReader::open(&dir, ReadMode::Strict)
            .unwrap()
            .topics()
            .len(),
        0
    );

    // a 0-byte .mcap, alone or in a folder
    let zero = tmp.path().join("zero.mcap");
    std::fs::write(&zero, b"").unwrap();
    for mode in [ReadMode::Strict, ReadMode::Lenient] {
        let e = BagReader::open(&zero, mode).unwrap_err();
        assert!(matches!(e, Error::EmptyFile { .. }), "{e}");
        assert!(e.to_string().contains("zero.mcap") && e.to_string().contains("empty"));
    }
    // an empty folder
    let empty_dir = tmp.path().join("void");
    std::fs::create_dir(&empty_dir).unwrap();
    for mode in [ReadMode::Strict, ReadMode::Lenient] {
        let e = BagReader::open(&empty_dir, mode).unwrap_err();
        assert!(matches!(e, Error::MissingMetadata { .. }), "{e}");
    }
}

/// Writes an MCAP with the mcap crate directly, as a foreign tool would.
fn foreign_mcap(path: &Path, profile: &str, schema_encoding: &str, message_encoding: &str) {
    let mut out = Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new()
        .profile(profile)
        .create(&mut out)
        .unwrap();
    let schema = if schema_encoding.is_empty() {
        0
    } else {
        w.add_schema("std_msgs/msg/String", schema_encoding, b"string data")
            .unwrap()
    };
    let ch = w
        .add_channel(schema, "/chatter", message_encoding, &BTreeMap::new())
        .unwrap();
    let header = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: T0,
        publish_time: T0,
    };
    w.write_to_known_channel(&header, &CdrWriter::new().string("x").finish())
        .unwrap();
    w.finish().unwrap();
    drop(w);
    std::fs::write(path, out.into_inner()).unwrap();
}

#[test]
fn foreign_encodings_and_profiles_are_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("foreign.mcap");
    let cases: [(&str, &str, &str, &str); 5] = [
        ("ros2", "protobuf", "cdr", "encoding \"protobuf\""),
        ("ros2", "jsonschema", "cdr", "only ros2msg and ros2idl"),
        ("ros2", "ros2msg", "json", "message encoding \"json\""),
        ("ros1", "ros1msg", "ros1", "profile is \"ros1\""),
        ("ros2", "", "cdr", "schema \"(none)\""),
    ];
    for (profile, schema, encoding, expect) in cases {
        foreign_mcap(&p, profile, schema, encoding);
        for mode in [ReadMode::Strict, ReadMode::Lenient] {
            let e = BagReader::open(&p, mode).unwrap_err().to_string();
            assert!(e.contains(expect) && e.contains("foreign.mcap"), "{e}");
        }
    }
    // ros2idl is a rosbag2 encoding too
    foreign_mcap(&p, "ros2", "ros2idl", "cdr");
    assert_eq!(
        BagReader::open(&p, ReadMode::Strict)
            .unwrap()
            .message_count(),
        1
    );
    // an empty profile is tolerated only when recovering
    foreign_mcap(&p, "", "ros2msg", "cdr");
    assert!(matches!(
        BagReader::open(&p, ReadMode::Strict),
        Err(Error::UnsupportedProfile { .. })
    ));
    let bag = BagReader::open(&p, ReadMode::Lenient).unwrap();
    assert_eq!(bag.message_count(), 1);
    assert!(!bag.warnings().is_empty());
}

#[test]
fn unchunked_and_summaryless_files_are_read() {
    let tmp = tempfile::tempdir().unwrap();
    for (chunks, summary) in [(false, true), (false, false), (true, false)] {
        let mut out = Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .use_chunks(chunks)
            .emit_summary_records(summary)
            .emit_summary_offsets(summary)
            .create(&mut out)
            .unwrap();
        let s = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
            .unwrap();
        let ch = w
            .add_channel(s, "/chatter", "cdr", &BTreeMap::new())
            .unwrap();
        // out of order on purpose: the reader sorts
        for (i, t) in [5u64, 1, 3, 2, 4].iter().enumerate() {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: T0 + t,
                publish_time: T0 + t,
            };
            w.write_to_known_channel(&h, &CdrWriter::new().string(&t.to_string()).finish())
                .unwrap();
        }
        w.finish().unwrap();
        drop(w);
        let p = tmp.path().join(format!("raw_{chunks}_{summary}.mcap"));
        std::fs::write(&p, out.into_inner()).unwrap();
        let bag = BagReader::open(&p, ReadMode::Strict).unwrap();
        let times: Vec<u64> = bag.messages().map(|m| m.unwrap().log_time - T0).collect();
        assert_eq!(times, [1, 2, 3, 4, 5], "chunks {chunks} summary {summary}");
        assert_eq!(bag.topic("/chatter").unwrap().message_count, 5);
    }
}

#[test]
fn missing_and_disagreeing_metadata() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("m");
    write_sample(&dir, small_chunks(), 20);
    let meta_path = dir.join("metadata.yaml");
    let good = std::fs::read_to_string(&meta_path).unwrap();

    // no metadata.yaml
    std::fs::remove_file(&meta_path).unwrap();
    let e = BagReader::open(&dir, ReadMode::Strict).unwrap_err();
    assert!(matches!(e, Error::MissingMetadata { .. }), "{e}");
    assert!(e.to_string().contains("no metadata.yaml"));
    let bag = BagReader::open(&dir, ReadMode::Lenient).unwrap();
    assert_eq!(bag.message_count(), 42);
    assert!(bag.warnings()[0].contains("no metadata.yaml"));

    // counts that disagree with the file
    std::fs::write(
        &meta_path,
        good.replace("message_count: 20\n", "message_count: 25\n"),
    )
    .unwrap();
    let e = BagReader::open(&dir, ReadMode::Strict).unwrap_err();
    assert!(matches!(e, Error::MetadataMismatch { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("/clock has 25 messages in metadata.yaml, 20 in the data"),
        "{e}"
    );
    let bag = BagReader::open(&dir, ReadMode::Lenient).unwrap();
    assert_eq!(bag.topic("/clock").unwrap().message_count, 20);
    assert!(bag.warnings().iter().any(|w| w.contains("/clock")));

    // a type that disagrees
    std::fs::write(
        &meta_path,
        good.replace("rosgraph_msgs/msg/Clock", "std_msgs/msg/Int32"),
    )
    .unwrap();
    let e = BagReader::open(&dir, ReadMode::Strict)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("std_msgs/msg/Int32 in metadata.yaml but rosgraph_msgs/msg/Clock"),
        "{e}"
    );

    // a listed file that is not there
    std::fs::write(&meta_path, good.replace("- m_0.mcap", "- m_1.mcap")).unwrap();
    let e = BagReader::open(&dir, ReadMode::Lenient).unwrap_err();
    assert!(matches!(e, Error::MissingBagFile { .. }), "{e}");
    assert!(e.to_string().contains("m_1.mcap"));

    // other storage, rosbag2 compression, garbage, future version
    for (text, expect) in [
        (
            good.replace("storage_identifier: mcap", "storage_identifier: sqlite3"),
            "storage \"sqlite3\"",
        ),
        (
            good.replace("compression_mode: ''", "compression_mode: file"),
            "rosbag2 compression",
        ),
        ("{{{ not yaml".to_string(), "invalid rosbag2 metadata"),
        (
            good.replace("version: 9", "version: 10"),
            "version 10 is not supported",
        ),
    ] {
        std::fs::write(&meta_path, text).unwrap();
        let e = BagReader::open(&dir, ReadMode::Lenient)
            .unwrap_err()
            .to_string();
        assert!(e.contains(expect) && e.contains("metadata.yaml"), "{e}");
    }

    // opening metadata.yaml itself is opening the folder
    std::fs::write(&meta_path, &good).unwrap();
    assert_eq!(
        BagReader::open(&meta_path, ReadMode::Strict)
            .unwrap()
            .message_count(),
        42
    );
}

#[test]
fn garbage_and_missing_files() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("garbage.mcap");
    std::fs::write(&p, b"this is not an mcap file at all\n").unwrap();
    let e = BagReader::open(&p, ReadMode::Lenient).unwrap_err();
    assert!(matches!(e, Error::NotMcap { .. }), "{e}");
    assert!(e.to_string().contains("\"this is \""), "{e}");
    std::fs::write(&p, [0u8, 1, 2, 0xff]).unwrap();
    assert!(BagReader::open(&p, ReadMode::Strict)
        .unwrap_err()
        .to_string()
        .contains("bytes 00 01 02 ff"));
    let missing = tmp.path().join("nope");
    let e = BagReader::open(&missing, ReadMode::Strict).unwrap_err();
    assert!(
        matches!(e, Error::NotFound { .. }) && e.to_string().contains("nope"),
        "{e}"
    );
}

#[test]
fn writer_refuses_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("w");
    let mut w = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    assert!(matches!(
        BagWriter::create(&dir, WriterOptions::default()),
        Err(Error::BagExists { .. })
    ));
    let bad_type = TopicSpec::new("/x", "std_msgs/String", "string data");
    assert!(w
        .add_topic(bad_type)
        .unwrap_err()
        .to_string()
        .contains("pkg/msg/Type"));
    assert!(w
        .add_topic(TopicSpec::new("", "std_msgs/msg/String", ""))
        .is_err());
    let id = w.add_topic(string_topic("/x")).unwrap();
    assert_eq!(
        w.add_topic(string_topic("/x")).unwrap(),
        id,
        "same spec, same topic"
    );
    let e = w.add_topic(clock_topic_named("/x")).unwrap_err();
    assert!(matches!(e, Error::TopicConflict { .. }), "{e}");
    // write_message adds topics as they come
    w.write_message(
        &string_topic("/y"),
        T0,
        &CdrWriter::new().string("y").finish(),
    )
    .unwrap();
    w.write(id, T0 + 1, &CdrWriter::new().string("x").finish())
        .unwrap();
    let meta = w.finish().unwrap();
    assert_eq!(meta.message_count, 2);
    assert_eq!(meta.topics_with_message_count.len(), 2);
}

fn clock_topic_named(name: &str) -> TopicSpec {
    TopicSpec {
        name: name.into(),
        ..clock_topic()
    }
}

#[test]
fn topic_filter_works_without_message_indexes() {
    let tmp = tempfile::tempdir().unwrap();
    for indexes in [true, false] {
        let mut out = Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .emit_message_indexes(indexes)
            .chunk_size(Some(200))
            .create(&mut out)
            .unwrap();
        let s = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
            .unwrap();
        let a = w.add_channel(s, "/a", "cdr", &BTreeMap::new()).unwrap();
        let b = w.add_channel(s, "/b", "cdr", &BTreeMap::new()).unwrap();
        for i in 0..100u64 {
            // /b only in the second half, so with indexes whole chunks are skipped
            let channel_id = if i >= 50 && i % 2 == 0 { b } else { a };
            let h = mcap::records::MessageHeader {
                channel_id,
                sequence: 0,
                log_time: T0 + i,
                publish_time: T0 + i,
            };
            w.write_to_known_channel(&h, &CdrWriter::new().string("m").finish())
                .unwrap();
        }
        w.finish().unwrap();
        drop(w);
        let p = tmp.path().join(format!("idx_{indexes}.mcap"));
        std::fs::write(&p, out.into_inner()).unwrap();
        let bag = BagReader::open(&p, ReadMode::Strict).unwrap();
        let b_times: Vec<u64> = bag
            .messages_on(&["/b"])
            .unwrap()
            .map(|m| m.unwrap().log_time - T0)
            .collect();
        assert_eq!(
            b_times,
            (50..100).step_by(2).collect::<Vec<u64>>(),
            "indexes {indexes}"
        );
        assert_eq!(bag.messages_on(&["/a"]).unwrap().count(), 75);
    }
}

#[test]
fn split_bag_files_are_merged_in_time_order() {
    // rosbag2 splits long recordings into NAME_0.mcap, NAME_1.mcap, ... under one metadata.yaml.
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let write = |dir: &Path, times: &[u64]| {
        let mut w = BagWriter::create(dir, small_chunks()).unwrap();
        let c = w.add_topic(clock_topic()).unwrap();
        for &t in times {
            w.write(c, T0 + t, &CdrWriter::new().time(T0 + t).finish())
                .unwrap();
        }
        w.finish().unwrap()
    };
    let first: Vec<u64> = (0..300).map(|k| k * 2).collect();
    let second: Vec<u64> = (0..300).map(|k| 400 + k * 2 + 1).collect(); // overlaps the first
    let meta_a = write(&a, &first);
    write(&b, &second);
    let split = tmp.path().join("split");
    std::fs::create_dir(&split).unwrap();
    std::fs::copy(mcap_file(&a), split.join("split_0.mcap")).unwrap();
    std::fs::copy(mcap_file(&b), split.join("split_1.mcap")).unwrap();
    let mut meta = meta_a;
    meta.relative_file_paths = vec!["split_0.mcap".into(), "split_1.mcap".into()];
    meta.message_count = 600;
    meta.topics_with_message_count[0].message_count = 600;
    meta.write_atomically(&split).unwrap();

    let bag = BagReader::open(&split, ReadMode::Strict).unwrap();
    assert_eq!(bag.files().len(), 2);
    assert_eq!(bag.topics().len(), 1, "one topic across both files");
    assert_eq!(bag.topic("/clock").unwrap().message_count, 600);
    let times: Vec<u64> = bag.messages().map(|m| m.unwrap().log_time - T0).collect();
    let mut expected: Vec<u64> = first.iter().chain(&second).copied().collect();
    expected.sort();
    assert_eq!(times, expected);
}

/// `-b` and `-d`: a bag split by size, or by duration, lists its files in order in
/// `metadata.yaml`, each with its own count and times, and reads back whole.
#[test]
fn split_bags_list_every_file_and_read_back_whole() {
    let tmp = tempfile::tempdir().unwrap();
    for (name, options) in [
        ("by_size", WriterOptions { max_file_size: Some(8 * 1024), ..small_chunks() }),
        ("by_duration", WriterOptions { max_file_duration_ns: Some(500_000_000), ..small_chunks() }),
    ] {
        let dir = tmp.path().join(name);
        let (meta, written) = write_sample(&dir, options, 200);
        assert_eq!(meta.message_count, 420, "{name}");
        assert!(meta.files.len() >= 3, "{name}: {} files", meta.files.len());
        let names: Vec<String> = (0..meta.files.len()).map(|i| format!("{name}_{i}.mcap")).collect();
        assert_eq!(meta.relative_file_paths, names, "{name}");
        assert_eq!(meta.files.iter().map(|f| f.message_count).sum::<u64>(), 420, "{name}");
        for pair in meta.files.windows(2) {
            let end = pair[0].starting_time.nanoseconds_since_epoch + pair[0].duration.nanoseconds;
            assert!(end < pair[1].starting_time.nanoseconds_since_epoch, "{name}: files in time order");
        }
        if name == "by_duration" {
            assert!(meta.files.iter().all(|f| f.duration.nanoseconds < 600_000_000), "{name}");
        }
        let bag = BagReader::open(&dir, ReadMode::Strict).unwrap();
        assert!(bag.warnings().is_empty(), "{name}: {:?}", bag.warnings());
        assert_eq!(read_all(&bag), written, "{name}");
        // Each file is a bag of its own, with every topic's channel.
        let first = BagReader::open(dir.join(&names[0]), ReadMode::Strict).unwrap();
        assert_eq!(first.topics().len(), 3, "{name}");
    }
}
