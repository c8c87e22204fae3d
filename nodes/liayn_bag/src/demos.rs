//! Expert demonstrations: bags of `liayn_msgs/msg/EnvStep` messages, written and loaded.
//!
//! One `EnvStep` is one transition (see `msgs/msg/EnvStep.msg`): the message with
//! `step == k > 0` carries `s_k`, `a_{k-1}` and `r_{k-1}`; `step == 0` starts an episode with
//! `s_0`; `terminated` or `truncated` ends it. So an episode of `T` transitions is `T + 1`
//! messages, and transition `k` (`0 <= k < T`) is
//!
//! ```text
//! (s, a, s', r, terminated, truncated) = (m_k.observation, m_{k+1}.action,
//!     m_{k+1}.observation, m_{k+1}.reward, m_{k+1}.terminated, m_{k+1}.truncated)
//! ```
//!
//! # Loading (docs/method.md "Observations and demonstrations")
//!
//! [`DemoSet::load`] reads the topic in log-time order, splits it into episodes, keeps the
//! first `N` complete ones in bag order (paper default 10) and applies temporal dropout with
//! `u` (paper default 20): episode `j` (0-based among the kept episodes) keeps transitions
//! `i0_j + k*u`, with `i0_j` drawn uniformly from `{0, .., u-1}` by [`subsample_offset`].
//! The expert return of an episode is the sum of all its task rewards, before subsampling.
//!
//! The whole topic is read and checked, so a problem anywhere in the bag is reported and the
//! number of complete episodes is known ([`DemoSet::episodes_in_bag`]); only the first `N`
//! episodes are held in memory.
//!
//! What is not a complete episode is dropped with a warning in [`DemoSet::warnings`], never
//! silently: messages before the first `step == 0` (recording started mid-episode), an episode
//! abandoned by a new `step == 0` (the simulator's `reset`), and the episode still open when
//! the bag ends (recording stopped, or a truncated bag read with [`ReadMode::Lenient`]).
//! Anything else that does not fit the sequence (a step skipped or repeated, an `episode`
//! number that changes mid-episode, a `step > 0` right after an episode ended) is an error:
//! it means lost or mixed messages, and dropping it would hide that. A message equal to the
//! one before it is the lock-step simulator's re-send of a step nobody answered in time; it
//! is skipped and counted ([`DemoSet::resent_messages`]).
//!
//! Absorbing states are not applied here (the learning core does that, `absorbing.rs`): each
//! transition keeps `terminated` and `truncated` as recorded, and each episode says how it
//! ended ([`DemoEpisode::terminated`]), since subsampling usually drops the final transition.
//!
//! # Writing
//!
//! [`DemoBagWriter`] writes episodes (or single steps) as `EnvStep` messages with the schema
//! from `liayn_msgs` and the QoS the simulator offers on `step`; [`env_step_topic`],
//! [`encode_env_step`] and [`decode_env_step`] are the pieces, for a recorder that writes other
//! topics too.

use std::fmt;
use std::path::{Path, PathBuf};

use byteorder::{BigEndian, LittleEndian};
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::EnvStep;
use liayn_msgs::std_msgs::Header;
use liayn_msgs::RosMessage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Error;
use crate::metadata::BagMetadata;
use crate::qos::QosProfile;
use crate::reader::{BagReader, ReadMode};
use crate::writer::{BagWriter, TopicId, TopicSpec, WriterOptions};

/// The topic the first worker's simulator publishes its steps on.
pub const DEFAULT_TOPIC: &str = "/w0/step";

/// The `metadata.yaml` `custom_data` key under which [`DemoBagWriter`] records the
/// environment's name, and which [`DemoSet::load`] checks against [`DemoOptions::env_name`].
pub const ENV_KEY: &str = "liayn_env";

/// Errors of the demonstration writer and loader.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The bag itself could not be read or written.
    #[error(transparent)]
    Bag(#[from] Error),

    /// A [`DemoOptions`] value that cannot work.
    #[error("demo option {option}: {reason}")]
    InvalidOption {
        option: &'static str,
        reason: String,
    },

    /// The topic asked for is not in the bag.
    #[error("{bag}: no topic {topic} in this bag (topics: {known})")]
    NoSuchTopic {
        bag: PathBuf,
        topic: String,
        /// `name (type)` of every topic present.
        known: String,
    },

    /// The topic is not of type `liayn_msgs/msg/EnvStep`.
    #[error("{bag}: topic {topic} is of type {found}, not liayn_msgs/msg/EnvStep")]
    WrongType {
        bag: PathBuf,
        topic: String,
        found: String,
    },

    /// The bag says it was recorded in another environment than the one asked for.
    #[error(
        "{bag}: recorded in env {recorded} (metadata custom_data {ENV_KEY}), \
         but demonstrations for {expected} were asked for"
    )]
    EnvMismatch {
        bag: PathBuf,
        recorded: String,
        expected: String,
    },

    /// A message's payload is not a CDR-encoded `EnvStep`.
    #[error(
        "{bag}: topic {topic}: message {index} (log time {}) does not decode as \
         liayn_msgs/msg/EnvStep: {detail}",
        fmt_time(*.log_time)
    )]
    Decode {
        bag: PathBuf,
        topic: String,
        /// 0-based index among the topic's messages, in log-time order.
        index: u64,
        log_time: u64,
        detail: String,
    },

    /// An observation or action of the wrong size (boxed: it is the largest variant).
    #[error(transparent)]
    Dimension(Box<DimensionMismatch>),

    /// The episode/step numbering does not form episodes.
    #[error(
        "{bag}: topic {topic}: message {index} (episode {episode}, step {step}, log time {}): \
         {detail}",
        fmt_time(*.log_time)
    )]
    Sequence {
        bag: PathBuf,
        topic: String,
        index: u64,
        log_time: u64,
        episode: u32,
        step: u32,
        detail: String,
    },

    /// Fewer complete episodes in the bag than asked for.
    #[error(
        "{bag}: topic {topic} holds {available} complete episode(s), but {requested} were asked \
         for (num_episodes){}",
        dropped_note(*.dropped)
    )]
    NotEnoughEpisodes {
        bag: PathBuf,
        topic: String,
        available: usize,
        requested: usize,
        /// Incomplete episodes dropped (see [`DemoSet::warnings`]).
        dropped: usize,
    },

    /// An episode handed to [`DemoBagWriter::write_episode`] is malformed, or a step does not
    /// encode.
    #[error("cannot write episode: {detail}")]
    BadEpisode { detail: String },
}

/// The fields of [`DemoError::Dimension`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{bag}: topic {topic}: {env} has {what} dimension {expected} ({expected_by}), but \
     message {index} (episode {episode}, step {step}, log time {}) has a {what} of \
     dimension {found}",
    fmt_time(*.log_time)
)]
pub struct DimensionMismatch {
    pub bag: PathBuf,
    pub topic: String,
    /// The env's name as given in [`DemoOptions::env_name`], or "the env" if none was.
    pub env: String,
    /// `observation` or `action`.
    pub what: &'static str,
    pub expected: usize,
    /// Where `expected` comes from (the option, or the first message).
    pub expected_by: String,
    pub found: usize,
    /// 0-based index among the topic's messages, in log-time order.
    pub index: u64,
    pub log_time: u64,
    pub episode: u32,
    pub step: u32,
}

fn dropped_note(dropped: usize) -> String {
    match dropped {
        0 => String::new(),
        n => format!("; {n} incomplete episode(s) were dropped"),
    }
}

/// Nanoseconds since the epoch as `<ns> ns (<s>.<fraction> s)`.
fn fmt_time(ns: u64) -> String {
    format!(
        "{ns} ns = {}.{:09} s",
        ns / 1_000_000_000,
        ns % 1_000_000_000
    )
}

/// This module's result type.
pub type DemoResult<T> = std::result::Result<T, DemoError>;

// ---------------------------------------------------------------------------------------------
// CDR

/// A payload that is not a CDR-encoded `EnvStep`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DecodeError(pub String);

/// Serialises a step as a ROS 2 CDR payload (little-endian encapsulation header, then the
/// fields in `.msg` order), what `rustdds` sends and rosbag2 stores.
pub fn encode_env_step(step: &EnvStep) -> DemoResult<Vec<u8>> {
    let body =
        cdr_encoding::to_vec::<EnvStep, LittleEndian>(step).map_err(|e| DemoError::BadEpisode {
            detail: format!("EnvStep does not serialise: {e}"),
        })?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&crate::cdr::CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Decodes a CDR payload (either byte order, plain CDR) as an `EnvStep`. At most 3 bytes may
/// follow the message (the alignment padding some DDS implementations append); more mean
/// the payload is of another type.
pub fn decode_env_step(cdr: &[u8]) -> Result<EnvStep, DecodeError> {
    decode_cdr(cdr)
}

/// Decodes a CDR payload (either byte order, plain CDR) as a message of type `T`, with the
/// same rule on trailing bytes as [`decode_env_step`].
pub fn decode_cdr<T: serde::de::DeserializeOwned>(cdr: &[u8]) -> Result<T, DecodeError> {
    let Some((header, body)) = cdr.split_at_checked(4) else {
        return Err(DecodeError(format!(
            "payload is {} bytes, shorter than the 4-byte encapsulation header",
            cdr.len()
        )));
    };
    let decoded = match [header[0], header[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, BigEndian>(body),
        _ => {
            return Err(DecodeError(format!(
                "encapsulation header {header:02x?} is not plain CDR (00 00 or 00 01)"
            )))
        }
    };
    let (step, used) = decoded.map_err(|e| DecodeError(e.to_string()))?;
    let left = body.len().saturating_sub(used);
    if left > 3 {
        return Err(DecodeError(format!(
            "{left} bytes left over after the message ({used} of {} read)",
            body.len()
        )));
    }
    Ok(step)
}

/// The QoS the simulator offers on `step` (liayn_ros `qos::control`): reliable, volatile,
/// keep last 64.
pub fn env_step_qos() -> QosProfile {
    QosProfile {
        depth: 64,
        ..QosProfile::default()
    }
}

/// The bag topic of `EnvStep` messages named `name`: type, `ros2msg` schema from `liayn_msgs`,
/// the simulator's QoS.
pub fn env_step_topic(name: impl Into<String>) -> TopicSpec {
    TopicSpec {
        offered_qos_profiles: vec![env_step_qos()],
        ..TopicSpec::new(name, EnvStep::TYPE_NAME, EnvStep::schema_text())
    }
}

// ---------------------------------------------------------------------------------------------
// Writing

/// How an episode handed to [`DemoBagWriter::write_episode`] ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeEnd {
    /// The last state is terminal under the task's rule.
    Terminated,
    /// The horizon was reached; the last state is not terminal.
    Truncated,
    /// Neither flag is set on the last step: the recording stops mid-episode.
    Unfinished,
}

/// One episode to write: `T + 1` observations, `T` actions and `T` rewards.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecord {
    /// `s_0 .. s_T`.
    pub observations: Vec<Vec<f64>>,
    /// `a_0 .. a_{T-1}`.
    pub actions: Vec<Vec<f64>>,
    /// `r_0 .. r_{T-1}`, the task rewards.
    pub rewards: Vec<f64>,
    pub end: EpisodeEnd,
}

/// Where and how [`DemoBagWriter`] writes.
#[derive(Debug, Clone)]
pub struct DemoWriterOptions {
    /// Default [`DEFAULT_TOPIC`].
    pub topic: String,
    /// Recorded as `custom_data` [`ENV_KEY`] in `metadata.yaml`, if given.
    pub env_name: Option<String>,
    /// Log time of the first message, ns since the epoch. Default 2024-05-29 16:26:40 UTC.
    pub start_time_ns: u64,
    /// Log time between consecutive messages, ns; the header stamp is the time since
    /// `start_time_ns`. Default 8 ms (Hopper's control period).
    pub step_period_ns: u64,
    /// The bag layout.
    pub bag: WriterOptions,
}

impl Default for DemoWriterOptions {
    fn default() -> Self {
        DemoWriterOptions {
            topic: DEFAULT_TOPIC.into(),
            env_name: None,
            start_time_ns: 1_717_000_000_000_000_000,
            step_period_ns: 8_000_000,
            bag: WriterOptions::default(),
        }
    }
}

/// Writes a demonstration bag: `EnvStep` messages on one topic, one per log-time tick.
#[derive(Debug)]
pub struct DemoBagWriter {
    bag: BagWriter,
    topic: TopicId,
    start_time_ns: u64,
    step_period_ns: u64,
    next_time_ns: u64,
    next_episode: u32,
    reward_term_names: Vec<String>,
}

impl DemoBagWriter {
    /// Creates the bag folder `dir` (see [`BagWriter::create`]) with the `EnvStep` topic.
    pub fn create(dir: impl AsRef<Path>, options: DemoWriterOptions) -> DemoResult<Self> {
        Self::create_in(dir, None, options)
    }

    /// [`create`](Self::create) with the `.mcap` file named `file_name` (a bag written into
    /// a scratch folder and moved into place once whole keeps its final folder's name).
    pub fn create_named(dir: impl AsRef<Path>, file_name: &str, options: DemoWriterOptions) -> DemoResult<Self> {
        Self::create_in(dir, Some(file_name), options)
    }

    fn create_in(dir: impl AsRef<Path>, file_name: Option<&str>, options: DemoWriterOptions) -> DemoResult<Self> {
        let DemoWriterOptions {
            topic,
            env_name,
            start_time_ns,
            step_period_ns,
            mut bag,
        } = options;
        if step_period_ns == 0 {
            return Err(DemoError::InvalidOption {
                option: "step_period_ns",
                reason: "must be positive, so log times increase".into(),
            });
        }
        if let Some(env) = env_name {
            bag.custom_data.insert(ENV_KEY.into(), env);
        }
        let mut writer = match file_name {
            Some(name) => BagWriter::create_named(dir, name, bag)?,
            None => BagWriter::create(dir, bag)?,
        };
        let topic = writer.add_topic(env_step_topic(topic))?;
        Ok(DemoBagWriter {
            bag: writer,
            topic,
            start_time_ns,
            step_period_ns,
            next_time_ns: start_time_ns,
            next_episode: 0,
            reward_term_names: Vec::new(),
        })
    }

    /// Sets the `reward_term_names` of the steps [`write_episode`](Self::write_episode) writes
    /// (their `reward_terms` are zeros). Default none.
    pub fn set_reward_term_names(&mut self, names: Vec<String>) {
        self.reward_term_names = names;
    }

    /// Writes one message at the next log time, as given (no check of its sequence).
    pub fn write_step(&mut self, step: &EnvStep) -> DemoResult<()> {
        let cdr = encode_env_step(step)?;
        self.write_raw(&cdr)
    }

    /// Writes one payload on the topic at the next log time, unchecked (it need not even be an
    /// `EnvStep`: tests of bad data use that).
    pub fn write_raw(&mut self, cdr: &[u8]) -> DemoResult<()> {
        self.write_raw_at(self.next_time_ns, cdr)
    }

    /// Writes one payload as received (the CDR bytes a DDS subscription delivered) at its
    /// receive time `log_time_ns`; later ticks continue one period after it.
    pub fn write_raw_at(&mut self, log_time_ns: u64, cdr: &[u8]) -> DemoResult<()> {
        self.bag.write(self.topic, log_time_ns, cdr)?;
        self.next_time_ns = log_time_ns.saturating_add(self.step_period_ns);
        Ok(())
    }

    /// The log time the next message gets.
    pub fn next_log_time(&self) -> u64 {
        self.next_time_ns
    }

    /// Writes an episode as `T + 1` messages (step 0 to T) under the next episode number,
    /// which it returns. `episode_return` is the running sum of the rewards.
    pub fn write_episode(&mut self, episode: &EpisodeRecord) -> DemoResult<u32> {
        let t = episode.actions.len();
        if episode.observations.len() != t + 1 || episode.rewards.len() != t {
            return Err(DemoError::BadEpisode {
                detail: format!(
                    "{} observations, {} actions and {} rewards; an episode of T transitions \
                     has T + 1 observations, T actions and T rewards",
                    episode.observations.len(),
                    t,
                    episode.rewards.len()
                ),
            });
        }
        if t == 0 && episode.end != EpisodeEnd::Unfinished {
            return Err(DemoError::BadEpisode {
                detail: "an episode that ends has at least one transition".into(),
            });
        }
        let index = self.next_episode;
        let mut episode_return = 0.0;
        for k in 0..=t {
            let last = k == t;
            let (action, reward) = match k {
                0 => (Vec::new(), 0.0),
                _ => (episode.actions[k - 1].clone(), episode.rewards[k - 1]),
            };
            episode_return += reward;
            let stamp = self.next_time_ns.saturating_sub(self.start_time_ns);
            let msg = EnvStep {
                header: Header::stamped(Time::from_nanos(stamp.min(i64::MAX as u64) as i64)),
                episode: index,
                step: k as u32,
                observation: episode.observations[k].clone(),
                action,
                reward,
                episode_return,
                terminated: last && episode.end == EpisodeEnd::Terminated,
                truncated: last && episode.end == EpisodeEnd::Truncated,
                reward_term_names: self.reward_term_names.clone(),
                reward_terms: vec![0.0; self.reward_term_names.len()],
            };
            self.write_step(&msg)?;
        }
        self.next_episode += 1;
        Ok(index)
    }

    /// The underlying bag, to add other topics.
    pub fn bag_mut(&mut self) -> &mut BagWriter {
        &mut self.bag
    }

    /// Finishes the bag (see [`BagWriter::finish`]).
    pub fn finish(self) -> DemoResult<BagMetadata> {
        Ok(self.bag.finish()?)
    }
}

// ---------------------------------------------------------------------------------------------
// Loading

/// What [`DemoSet::load`] reads and keeps. `Default` is the paper's setting on
/// [`DEFAULT_TOPIC`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DemoOptions {
    /// The `EnvStep` topic. Default [`DEFAULT_TOPIC`].
    pub topic: String,
    /// N, the complete episodes to keep, the first in bag order. Paper: 10.
    pub num_episodes: usize,
    /// u, temporal dropout: keep every u-th transition from a random offset. Paper: 20;
    /// 1 keeps all.
    pub subsample_every: usize,
    /// Seeds the offsets (see [`subsample_offset`]).
    pub seed: u64,
    /// The env's observation size; `None`: take the first message's and require it of all.
    pub expect_obs_dim: Option<usize>,
    /// The env's action size; `None`: take the first action's and require it of all.
    pub expect_act_dim: Option<usize>,
    /// The env, for error messages and checked against the bag's `custom_data`
    /// [`ENV_KEY`] where it has one.
    pub env_name: Option<String>,
    /// Strict by default; [`ReadMode::Lenient`] recovers a truncated bag.
    pub read_mode: ReadMode,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions {
            topic: DEFAULT_TOPIC.into(),
            num_episodes: 10,
            subsample_every: 20,
            seed: 0,
            expect_obs_dim: None,
            expect_act_dim: None,
            env_name: None,
            read_mode: ReadMode::Strict,
        }
    }
}

/// One kept transition `(s, a, s', r, terminated, truncated)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoTransition {
    /// k: this is the episode's k-th transition (from `s_k`), before subsampling.
    pub index: usize,
    pub obs: Vec<f64>,
    pub action: Vec<f64>,
    pub next_obs: Vec<f64>,
    /// The task reward r_k.
    pub reward: f64,
    /// `s'` is terminal (a failure, not a time-out).
    pub terminated: bool,
    /// The episode hit its horizon at `s'`.
    pub truncated: bool,
}

/// One kept episode, subsampled.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoEpisode {
    /// The `episode` field of its messages.
    pub episode: u32,
    /// Log time of its step-0 message.
    pub start_log_time: u64,
    /// T, its transitions before subsampling.
    pub len: usize,
    /// i0, the subsampling offset: the kept transitions are i0, i0 + u, ... below `len`.
    pub offset: usize,
    /// Sum of all T task rewards (not subsampled).
    pub expert_return: f64,
    /// It ended in a failure termination (else on the horizon).
    pub terminated: bool,
    pub truncated: bool,
    /// The kept transitions, in order.
    pub transitions: Vec<DemoTransition>,
}

/// Demonstrations loaded from a bag; see the [module docs](self).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSet {
    pub bag: PathBuf,
    pub topic: String,
    pub env_name: Option<String>,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// u.
    pub subsample_every: usize,
    pub seed: u64,
    /// The first N complete episodes, in bag order.
    pub episodes: Vec<DemoEpisode>,
    /// Complete episodes on the topic, N of them kept.
    pub episodes_in_bag: usize,
    /// Incomplete episodes dropped (each has a warning).
    pub dropped_episodes: usize,
    /// Messages skipped as the simulator's re-sends of the message before them (a
    /// lock-step step nobody answered in time is published again, unchanged).
    pub resent_messages: u64,
    /// Mean of the kept episodes' expert returns.
    pub return_mean: f64,
    /// Their standard deviation (population, ddof 0, as `numpy.std`).
    pub return_std: f64,
    /// What was dropped or recovered, and the reader's own warnings.
    pub warnings: Vec<String>,
}

/// The subsampling offset `i0` of kept episode `j` (0-based, bag order) for `seed` and
/// `u = subsample_every`:
///
/// ```text
/// rng = ChaCha8Rng::seed_from_u64(seed); rng.set_stream(j);  i0 = rng.random_range(0..u as u32)
/// ```
///
/// (rand 0.9, rand_chacha 0.9). Each episode has its own stream, so its offset depends on
/// (seed, j, u) only, not on N or on the other episodes. `u <= 1` gives 0.
pub fn subsample_offset(seed: u64, episode: usize, subsample_every: usize) -> usize {
    if subsample_every <= 1 {
        return 0;
    }
    let u = u32::try_from(subsample_every).unwrap_or(u32::MAX);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(episode as u64);
    rng.random_range(0..u) as usize
}

/// The episode being assembled.
struct OpenEpisode {
    /// index and log time of its step-0 message
    first_index: u64,
    first_log_time: u64,
    episode: u32,
    last_step: u32,
    /// its messages so far, if it is one of the first N (else empty)
    steps: Vec<EnvStep>,
    /// its latest message, to recognise the simulator's re-send of it
    last: EnvStep,
}

/// Where one message sits, for errors.
struct At {
    index: u64,
    log_time: u64,
    episode: u32,
    step: u32,
}

/// The loader's context, for errors and dimension checks.
struct Loader<'a> {
    bag: &'a Path,
    topic: &'a str,
    env: String,
    obs_dim: Option<(usize, String)>,
    act_dim: Option<(usize, String)>,
}

impl Loader<'_> {
    fn sequence(&self, at: &At, detail: String) -> DemoError {
        DemoError::Sequence {
            bag: self.bag.to_path_buf(),
            topic: self.topic.to_string(),
            index: at.index,
            log_time: at.log_time,
            episode: at.episode,
            step: at.step,
            detail,
        }
    }

    /// Checks a size against the expected one, or makes it the expected one.
    fn check_dim(&mut self, at: &At, what: &'static str, found: usize) -> DemoResult<()> {
        let slot = match what {
            "observation" => &mut self.obs_dim,
            _ => &mut self.act_dim,
        };
        match slot {
            None => {
                *slot = Some((
                    found,
                    format!("from the first {what} in the bag, message {}", at.index),
                ));
                Ok(())
            }
            Some((expected, _)) if *expected == found => Ok(()),
            Some((expected, expected_by)) => {
                Err(DemoError::Dimension(Box::new(DimensionMismatch {
                    bag: self.bag.to_path_buf(),
                    topic: self.topic.to_string(),
                    env: self.env.clone(),
                    what,
                    expected: *expected,
                    expected_by: expected_by.clone(),
                    found,
                    index: at.index,
                    log_time: at.log_time,
                    episode: at.episode,
                    step: at.step,
                })))
            }
        }
    }
}

fn check_options(options: &DemoOptions) -> DemoResult<()> {
    if options.num_episodes == 0 {
        return Err(DemoError::InvalidOption {
            option: "num_episodes",
            reason: "must be at least 1".into(),
        });
    }
    if options.subsample_every == 0 {
        return Err(DemoError::InvalidOption {
            option: "subsample_every",
            reason: "must be at least 1 (1 keeps every transition)".into(),
        });
    }
    Ok(())
}

/// The demonstration topic is in the bag, of type `EnvStep`, and the bag was recorded on
/// the expected env (when both are known).
fn check_topic(reader: &BagReader, bag_path: &Path, options: &DemoOptions) -> DemoResult<()> {
    let topic = &options.topic;
    let Some(found) = reader.topic(topic) else {
        return Err(DemoError::NoSuchTopic {
            bag: bag_path.to_path_buf(),
            topic: topic.clone(),
            known: match reader.topics() {
                [] => "none".into(),
                all => all
                    .iter()
                    .map(|t| format!("{} ({})", t.name, t.type_name))
                    .collect::<Vec<_>>()
                    .join(", "),
            },
        });
    };
    if found.type_name != EnvStep::TYPE_NAME {
        return Err(DemoError::WrongType {
            bag: bag_path.to_path_buf(),
            topic: topic.clone(),
            found: found.type_name.clone(),
        });
    }
    if let (Some(expected), Some(recorded)) = (&options.env_name, recorded_env(reader)) {
        if *expected != recorded {
            return Err(DemoError::EnvMismatch {
                bag: bag_path.to_path_buf(),
                recorded,
                expected: expected.clone(),
            });
        }
    }
    Ok(())
}

/// Episodes assembled from the messages in log-time order: the first `keep` complete ones
/// (log time of step 0, messages) kept; later ones only checked and counted.
struct Assembly {
    keep: usize,
    kept: Vec<(u64, Vec<EnvStep>)>,
    complete: usize,
    open: Option<OpenEpisode>,
    /// A step 0 was seen.
    started: bool,
    /// Messages before the first step 0.
    leading_skipped: u64,
    dropped: usize,
    resends: u64,
}

impl Assembly {
    /// Takes message `index` (log time `log_time`, CDR `data`).
    fn take(
        &mut self,
        loader: &mut Loader,
        index: u64,
        log_time: u64,
        data: &[u8],
        warnings: &mut Vec<String>,
    ) -> DemoResult<()> {
        let step = decode_env_step(data).map_err(|e| DemoError::Decode {
            bag: loader.bag.to_path_buf(),
            topic: loader.topic.to_string(),
            index,
            log_time,
            detail: e.0,
        })?;
        let at = At {
            index,
            log_time,
            episode: step.episode,
            step: step.step,
        };
        loader.check_dim(&at, "observation", step.observation.len())?;
        if step.step > 0 {
            loader.check_dim(&at, "action", step.action.len())?;
        }
        // The lock-step simulator re-publishes a step nobody answered: the same message
        // again. It is one step, not a repeated one.
        if self.open.as_ref().is_some_and(|ep| step == ep.last) {
            self.resends += 1;
            return Ok(());
        }
        if step.step == 0 {
            return self.start(loader, &at, step, warnings);
        }
        let Some(ep) = self.open.as_mut() else {
            if self.started {
                return Err(loader.sequence(
                    &at,
                    "follows the end of an episode; the next message should be step 0".into(),
                ));
            }
            self.leading_skipped += 1;
            return Ok(());
        };
        if step.episode != ep.episode {
            return Err(loader.sequence(
                &at,
                format!(
                    "episode number changed from {} to {} without a step 0 \
                     (episode {} started at message {})",
                    ep.episode, step.episode, ep.episode, ep.first_index
                ),
            ));
        }
        if Some(step.step) != ep.last_step.checked_add(1) {
            return Err(loader.sequence(
                &at,
                format!(
                    "expected step {} after step {} (episode started at message {}): \
                     messages lost, repeated or mixed",
                    u64::from(ep.last_step) + 1,
                    ep.last_step,
                    ep.first_index
                ),
            ));
        }
        ep.last_step = step.step;
        ep.last = step.clone();
        let last = step.is_last();
        if !ep.steps.is_empty() {
            ep.steps.push(step);
        }
        if last {
            self.complete += 1;
            if let Some(ep) = self.open.take() {
                if !ep.steps.is_empty() {
                    self.kept.push((ep.first_log_time, ep.steps));
                }
            }
        }
        Ok(())
    }

    /// A step 0: a new episode opens; an open one was abandoned (a reset) and is dropped.
    fn start(&mut self, loader: &Loader, at: &At, step: EnvStep, warnings: &mut Vec<String>) -> DemoResult<()> {
        if step.is_last() {
            return Err(loader.sequence(
                at,
                "step 0 is marked terminated or truncated; an episode starts at step 0 \
                 and ends after at least one transition"
                    .into(),
            ));
        }
        if let Some(ep) = self.open.take() {
            self.dropped += 1;
            warnings.push(format!(
                "{}: topic {}: episode {} (from message {}, log time {}) was \
                 abandoned after {} step(s) when step 0 of episode {} began at message \
                 {} (a reset); dropped",
                loader.bag.display(),
                loader.topic,
                ep.episode,
                ep.first_index,
                fmt_time(ep.first_log_time),
                ep.last_step,
                step.episode,
                at.index,
            ));
        }
        self.started = true;
        let keep = self.kept.len() < self.keep;
        self.open = Some(OpenEpisode {
            first_index: at.index,
            first_log_time: at.log_time,
            episode: step.episode,
            last_step: 0,
            last: step.clone(),
            steps: if keep { vec![step] } else { Vec::new() },
        });
        Ok(())
    }

    /// The end of the bag: what came before the first episode and an episode left open
    /// are dropped, with a warning each.
    fn finish(mut self, bag_path: &Path, topic: &str, warnings: &mut Vec<String>) -> Self {
        if self.leading_skipped > 0 {
            self.dropped += 1;
            warnings.push(format!(
                "{}: topic {topic}: {} message(s) before the first step 0 \
                 (recording started mid-episode); dropped",
                bag_path.display(),
                self.leading_skipped
            ));
        }
        if let Some(ep) = self.open.take() {
            self.dropped += 1;
            warnings.push(format!(
                "{}: topic {topic}: the bag ends in the middle of episode {} (from message {}, \
                 log time {}, {} step(s) so far); this incomplete episode was dropped",
                bag_path.display(),
                ep.episode,
                ep.first_index,
                fmt_time(ep.first_log_time),
                ep.last_step,
            ));
        }
        self
    }
}

impl DemoSet {
    /// Loads demonstrations from the bag at `bag_path` (a bag folder, its `metadata.yaml`, or
    /// a bare `.mcap`); see the [module docs](self).
    pub fn load(bag_path: impl AsRef<Path>, options: &DemoOptions) -> DemoResult<DemoSet> {
        let bag_path = bag_path.as_ref();
        check_options(options)?;
        let reader = BagReader::open(bag_path, options.read_mode)?;
        let mut warnings: Vec<String> = reader.warnings().to_vec();
        for t in reader.truncations() {
            warnings.push(format!(
                "{}: truncated at byte {} of {} ({}); read the {} complete chunk(s) before it",
                t.file.display(),
                t.offset,
                t.file_size,
                t.detail,
                t.complete_chunks
            ));
        }
        check_topic(&reader, bag_path, options)?;
        let topic = &options.topic;
        let mut loader = Loader {
            bag: bag_path,
            topic,
            obs_dim: options
                .expect_obs_dim
                .map(|d| (d, "expect_obs_dim".to_string())),
            act_dim: options
                .expect_act_dim
                .map(|d| (d, "expect_act_dim".to_string())),
            env: options.env_name.clone().unwrap_or_else(|| "the env".into()),
        };
        let mut assembly = Assembly {
            keep: options.num_episodes,
            kept: Vec::new(),
            complete: 0,
            open: None,
            started: false,
            leading_skipped: 0,
            dropped: 0,
            resends: 0,
        };
        for (index, msg) in reader.messages_on(&[topic.as_str()])?.enumerate() {
            let msg = msg?;
            assembly.take(&mut loader, index as u64, msg.log_time, &msg.data, &mut warnings)?;
        }
        let Assembly {
            kept,
            complete,
            dropped,
            resends,
            ..
        } = assembly.finish(bag_path, topic, &mut warnings);
        if complete < options.num_episodes {
            return Err(DemoError::NotEnoughEpisodes {
                bag: bag_path.to_path_buf(),
                topic: topic.clone(),
                available: complete,
                requested: options.num_episodes,
                dropped,
            });
        }

        let u = options.subsample_every;
        let mut episodes = Vec::with_capacity(kept.len());
        for (j, (start_log_time, steps)) in kept.into_iter().enumerate() {
            let offset = subsample_offset(options.seed, j, u);
            let (episode, recorded_return) = build_episode(steps, start_log_time, offset, u);
            if episode.transitions.is_empty() {
                warnings.push(format!(
                    "{}: topic {topic}: episode {} has {} transition(s), none at offset {offset} \
                     with stride {u}; it contributes its return but no transitions",
                    bag_path.display(),
                    episode.episode,
                    episode.len
                ));
            }
            if let Some(w) = return_check(bag_path, topic, &episode, recorded_return) {
                warnings.push(w);
            }
            episodes.push(episode);
        }

        let n = episodes.len() as f64;
        let return_mean = episodes.iter().map(|e| e.expert_return).sum::<f64>() / n;
        let return_std = (episodes
            .iter()
            .map(|e| (e.expert_return - return_mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        // Both are set from the first message when not given; there is at least one episode.
        let obs_dim = loader.obs_dim.map_or(0, |(d, _)| d);
        let act_dim = loader.act_dim.map_or(0, |(d, _)| d);
        Ok(DemoSet {
            bag: bag_path.to_path_buf(),
            topic: topic.clone(),
            env_name: options.env_name.clone(),
            obs_dim,
            act_dim,
            subsample_every: u,
            seed: options.seed,
            episodes,
            episodes_in_bag: complete,
            dropped_episodes: dropped,
            resent_messages: resends,
            return_mean,
            return_std,
            warnings,
        })
    }

    /// All kept transitions, episode after episode.
    pub fn transitions(&self) -> impl Iterator<Item = &DemoTransition> {
        self.episodes.iter().flat_map(|e| e.transitions.iter())
    }

    /// The number of kept transitions.
    pub fn num_transitions(&self) -> usize {
        self.episodes.iter().map(|e| e.transitions.len()).sum()
    }

    /// The kept episodes' expert returns, in order.
    pub fn returns(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.expert_return).collect()
    }
}

impl fmt::Display for DemoSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}: {} of {} episode(s){}, obs {} act {}, {} transitions kept (u = {}, seed {}), \
             expert return {:.3} ({:.2})",
            self.bag.display(),
            self.topic,
            self.episodes.len(),
            self.episodes_in_bag,
            self.env_name
                .as_deref()
                .map(|e| format!(" of {e}"))
                .unwrap_or_default(),
            self.obs_dim,
            self.act_dim,
            self.num_transitions(),
            self.subsample_every,
            self.seed,
            self.return_mean,
            self.return_std
        )
    }
}

/// The env name the bag's metadata records, if any: `metadata.yaml`, else the bag information
/// stored in the MCAP file itself.
fn recorded_env(reader: &BagReader) -> Option<String> {
    if let Some(meta) = reader.metadata() {
        return meta.custom_data.get(ENV_KEY).cloned();
    }
    let inner: BagMetadata = serde_yaml_ng::from_str(reader.embedded_metadata()?).ok()?;
    inner.custom_data.get(ENV_KEY).cloned()
}

/// Turns the messages `m_0 .. m_T` of a complete episode into its transitions, keeping
/// `offset + k*u`; also returns the `episode_return` its last message recorded.
fn build_episode(
    steps: Vec<EnvStep>,
    start_log_time: u64,
    offset: usize,
    u: usize,
) -> (DemoEpisode, f64) {
    let len = steps.len() - 1;
    let expert_return = steps[1..].iter().map(|m| m.reward).sum();
    let last = &steps[len];
    let transitions = (offset..len)
        .step_by(u)
        .map(|k| {
            let (m, next) = (&steps[k], &steps[k + 1]);
            DemoTransition {
                index: k,
                obs: m.observation.clone(),
                action: next.action.clone(),
                next_obs: next.observation.clone(),
                reward: next.reward,
                terminated: next.terminated,
                truncated: next.truncated,
            }
        })
        .collect();
    (
        DemoEpisode {
            episode: steps[0].episode,
            start_log_time,
            len,
            offset,
            expert_return,
            terminated: last.terminated,
            truncated: last.truncated && !last.terminated,
            transitions,
        },
        last.episode_return,
    )
}

/// A warning when the summed rewards disagree with the recorded `episode_return`.
fn return_check(bag: &Path, topic: &str, episode: &DemoEpisode, recorded: f64) -> Option<String> {
    let tolerance = 1e-9 * episode.expert_return.abs().max(1.0) * (episode.len as f64).max(1.0);
    if (episode.expert_return - recorded).abs() <= tolerance {
        return None;
    }
    Some(format!(
        "{}: topic {topic}: episode {}: the rewards sum to {}, but its last message records \
         episode_return {recorded}; using the sum",
        bag.display(),
        episode.episode,
        episode.expert_return
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_are_in_range_and_depend_on_seed_episode_and_u_only() {
        for u in [1usize, 2, 7, 20] {
            for j in 0..50 {
                let i0 = subsample_offset(3, j, u);
                assert!(i0 < u, "offset {i0} for u {u}");
                assert_eq!(i0, subsample_offset(3, j, u));
            }
        }
        let a: Vec<usize> = (0..10).map(|j| subsample_offset(1, j, 20)).collect();
        let b: Vec<usize> = (0..10).map(|j| subsample_offset(2, j, 20)).collect();
        assert_ne!(a, b);
        // all 20 values turn up over many episodes: uniform over {0..u-1}, not a subset
        let mut seen = [false; 20];
        for j in 0..2000 {
            seen[subsample_offset(9, j, 20)] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }

    fn sample_step() -> EnvStep {
        EnvStep {
            header: Header::stamped(Time::from_nanos(1_500_000_000)),
            episode: 4,
            step: 7,
            observation: vec![0.5, -1.25, 3.0],
            action: vec![0.1, 0.2],
            reward: 1.5,
            episode_return: 9.0,
            terminated: false,
            truncated: true,
            reward_term_names: vec!["forward".into(), "ctrl".into()],
            reward_terms: vec![2.0, -0.5],
        }
    }

    #[test]
    fn cdr_round_trip_both_byte_orders() {
        let step = sample_step();
        let le = encode_env_step(&step).unwrap();
        assert_eq!(&le[..4], &[0, 1, 0, 0]);
        assert_eq!(decode_env_step(&le).unwrap(), step);
        // the header the bag crate's hand encoder writes, then the same fields
        let mut w = crate::cdr::CdrWriter::new();
        w.header(1_500_000_000, "").u32(4).u32(7);
        w.f64s(&step.observation)
            .f64s(&step.action)
            .f64(1.5)
            .f64(9.0);
        w.bool(false)
            .bool(true)
            .strings(&["forward", "ctrl"])
            .f64s(&[2.0, -0.5]);
        assert_eq!(w.finish(), le);

        let mut be = vec![0, 0, 0, 0];
        be.extend(cdr_encoding::to_vec::<EnvStep, BigEndian>(&step).unwrap());
        assert_eq!(decode_env_step(&be).unwrap(), step);
    }

    #[test]
    fn bad_payloads_are_errors() {
        let good = encode_env_step(&sample_step()).unwrap();
        assert!(decode_env_step(&good[..2]).is_err());
        assert!(decode_env_step(&good[..good.len() - 5]).is_err());
        let mut pl = good.clone();
        pl[1] = 0x03;
        assert!(decode_env_step(&pl)
            .unwrap_err()
            .0
            .contains("not plain CDR"));
        let mut long = good.clone();
        long.extend([0u8; 8]);
        assert!(decode_env_step(&long).unwrap_err().0.contains("left over"));
        let mut padded = good;
        padded.extend([0u8; 3]);
        assert!(decode_env_step(&padded).is_ok());
    }

    #[test]
    fn topic_spec_carries_the_liayn_msgs_schema_and_control_qos() {
        let spec = env_step_topic("/w3/step");
        assert_eq!(spec.type_name, "liayn_msgs/msg/EnvStep");
        assert_eq!(spec.schema, EnvStep::schema_text());
        assert!(spec.schema.contains("MSG: std_msgs/Header"));
        assert!(spec.schema.contains("MSG: builtin_interfaces/Time"));
        assert_eq!(spec.offered_qos_profiles[0].depth, 64);
    }
}
