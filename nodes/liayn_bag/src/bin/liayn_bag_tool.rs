//! `liayn-bag-tool`: writes a sample bag and inspects bags, for tests and for looking at a bag
//! by hand. `liayn bag info` will be the user-facing form of `info`.
//!
//! ```text
//! liayn-bag-tool write-sample DIR [--seconds S] [--chunk-size BYTES] [--abort-after N]
//! liayn-bag-tool info PATH [--recover]
//! liayn-bag-tool dump PATH [--recover] [--topic NAME]... [--no-data]
//! ```
//!
//! Errors go to stderr with a non-zero exit status.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use liayn_bag::cdr::CdrWriter;
use liayn_bag::qos::{QosProfile, Reliability};
use liayn_bag::{
    ros2msg_schema, BagReader, BagWriter, ChunkCompression, ReadMode, TopicSpec, WriterOptions,
};

#[derive(Parser)]
#[command(
    name = "liayn-bag-tool",
    about = "Write a sample rosbag2 MCAP bag, or inspect one"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Compression {
    None,
    Zstd,
    Lz4,
}

#[derive(Subcommand)]
enum Command {
    /// Write a bag with /joint_states, /clock and /chatter (JointState, Clock, String).
    WriteSample {
        /// The bag folder to create.
        dir: PathBuf,
        /// Recording length in seconds.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Target uncompressed chunk size; small, so the sample has several chunks.
        #[arg(long, default_value_t = 16_384)]
        chunk_size: u64,
        #[arg(long, value_enum, default_value_t = Compression::Zstd)]
        compression: Compression,
        /// Log time of the first message, ns since the epoch.
        #[arg(long, default_value_t = 1_717_171_717_000_000_000)]
        start_ns: u64,
        /// Abort the process (no cleanup, like a kill) after this many messages.
        #[arg(long)]
        abort_after: Option<u64>,
    },
    /// Print what `ros2 bag info` prints.
    Info {
        /// A bag folder, its metadata.yaml, or an .mcap file.
        path: PathBuf,
        /// Read what is complete from a truncated bag instead of refusing it.
        #[arg(long)]
        recover: bool,
    },
    /// Print every message as a JSON line, in log-time order.
    Dump {
        path: PathBuf,
        #[arg(long)]
        recover: bool,
        /// Only these topics (repeatable).
        #[arg(long = "topic")]
        topics: Vec<String>,
        /// Print the payload size only, not its hex.
        #[arg(long)]
        no_data: bool,
    },
}

const HEADER_MSG: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const TIME_MSG: &str = "int32 sec\nuint32 nanosec\n";
const JOINT_STATE_MSG: &str =
    "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n";

/// HalfCheetah's actuated joints.
const JOINTS: [&str; 6] = ["bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"];

fn topics() -> [TopicSpec; 3] {
    let joint_states = TopicSpec {
        offered_qos_profiles: vec![QosProfile::sensor_data()],
        // RIHS01 hashes of the Jazzy type descriptions.
        type_description_hash:
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e".into(),
        ..TopicSpec::new(
            "/joint_states",
            "sensor_msgs/msg/JointState",
            ros2msg_schema(
                JOINT_STATE_MSG,
                &[
                    ("std_msgs/msg/Header", HEADER_MSG),
                    ("builtin_interfaces/msg/Time", TIME_MSG),
                ],
            ),
        )
    };
    let clock = TopicSpec {
        // rclcpp::ClockQoS: keep last 1, best effort
        offered_qos_profiles: vec![QosProfile {
            depth: 1,
            reliability: Reliability::BestEffort,
            ..QosProfile::default()
        }],
        type_description_hash:
            "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564".into(),
        ..TopicSpec::new(
            "/clock",
            "rosgraph_msgs/msg/Clock",
            ros2msg_schema(
                "builtin_interfaces/Time clock\n",
                &[("builtin_interfaces/msg/Time", TIME_MSG)],
            ),
        )
    };
    let chatter = TopicSpec {
        type_description_hash:
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18".into(),
        ..TopicSpec::new(
            "/chatter",
            "std_msgs/msg/String",
            ros2msg_schema("string data\n", &[]),
        )
    };
    [joint_states, clock, chatter]
}

fn write_sample(
    dir: PathBuf,
    seconds: f64,
    chunk_size: u64,
    compression: Compression,
    start_ns: u64,
    abort_after: Option<u64>,
) -> Result<()> {
    let options = WriterOptions {
        chunk_size,
        compression: match compression {
            Compression::None => ChunkCompression::None,
            Compression::Zstd => ChunkCompression::Zstd,
            Compression::Lz4 => ChunkCompression::Lz4,
        },
        ..WriterOptions::default()
    };
    let mut bag = BagWriter::create(&dir, options)?;
    let [js, clock, chatter] = topics().map(|t| bag.add_topic(t));
    let (js, clock, chatter) = (js?, clock?, chatter?);

    // 100 Hz simulation steps; each publishes /clock then /joint_states (received 0.3 ms after
    // its stamp); /chatter at 2 Hz.
    let steps = (seconds * 100.0).round() as u64;
    let mut written = 0u64;
    let mut count = || {
        written += 1;
        if abort_after.is_some_and(|n| written >= n) {
            // What a kill leaves: no finish, no destructors, no flush of buffers.
            std::process::abort();
        }
    };
    for step in 0..steps {
        let t = start_ns + step * 10_000_000;
        bag.write(clock, t + 50_000, &CdrWriter::new().time(t).finish())?;
        count();

        let phase = step as f64 * 0.01 * 2.0 * std::f64::consts::PI;
        let position: Vec<f64> = (0..6).map(|j| 0.4 * (phase + j as f64).sin()).collect();
        let velocity: Vec<f64> = (0..6)
            .map(|j| 0.4 * 2.0 * std::f64::consts::PI * (phase + j as f64).cos())
            .collect();
        let effort: Vec<f64> = (0..6)
            .map(|j| 10.0 * (phase + 0.5 * j as f64).sin())
            .collect();
        let mut w = CdrWriter::new();
        w.header(t, "base_link")
            .strings(&JOINTS)
            .f64s(&position)
            .f64s(&velocity)
            .f64s(&effort);
        bag.write(js, t + 300_000, &w.finish())?;
        count();

        if step % 50 == 0 {
            let text = format!("episode 0 step {step}");
            bag.write(
                chatter,
                t + 400_000,
                &CdrWriter::new().string(&text).finish(),
            )?;
            count();
        }
    }
    let meta = bag.finish()?;
    println!(
        "wrote {} messages to {}",
        meta.message_count,
        dir.join(&meta.relative_file_paths[0]).display()
    );
    Ok(())
}

fn open(path: &PathBuf, recover: bool) -> Result<BagReader> {
    let mode = if recover {
        ReadMode::Lenient
    } else {
        ReadMode::Strict
    };
    Ok(BagReader::open(path, mode)?)
}

fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

fn dump(path: PathBuf, recover: bool, topics: Vec<String>, no_data: bool) -> Result<()> {
    let bag = open(&path, recover)?;
    let names: Vec<&str> = topics.iter().map(String::as_str).collect();
    let messages = if names.is_empty() {
        bag.messages()
    } else {
        bag.messages_on(&names)?
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for m in messages {
        let m = m?;
        let mut line = serde_json::json!({
            "topic": m.topic_name(),
            "type": m.type_name(),
            "log_time": m.log_time,
            "publish_time": m.publish_time,
            "size": m.data.len(),
        });
        if !no_data {
            line["data"] = serde_json::Value::String(hex(&m.data));
        }
        writeln!(out, "{line}").context("writing to stdout")?;
    }
    out.flush().context("writing to stdout")?;
    for t in bag.truncations() {
        eprintln!(
            "warning: {} is truncated at byte {}: {}",
            t.file.display(),
            t.offset,
            t.detail
        );
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::WriteSample {
            dir,
            seconds,
            chunk_size,
            compression,
            start_ns,
            abort_after,
        } => write_sample(dir, seconds, chunk_size, compression, start_ns, abort_after),
        Command::Info { path, recover } => {
            print!("{}", open(&path, recover)?.info());
            Ok(())
        }
        Command::Dump {
            path,
            recover,
            topics,
            no_data,
        } => dump(path, recover, topics, no_data),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
