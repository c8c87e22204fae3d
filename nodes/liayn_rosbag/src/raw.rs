//! Serialized messages passed through DDS untouched: rustdds readers and writers whose
//! (de)serializer adapters copy bytes instead of decoding a type, and the names ROS 2 gives
//! topics and types on the wire.
//!
//! A bag stores each message as CDR *with* its 4-byte encapsulation header (representation
//! id, then two option bytes); RTPS carries the representation id in the `SerializedPayload`
//! and the body after it. So a message read from DDS is stored as `id ++ [0, 0] ++ body`, and
//! a stored message is sent as `body` under its own `id`. The option bytes are written as 0
//! (rustdds sets them so for every writer, and RTPS 2.3 §10.5 has receivers ignore them).
//!
//! RTPS pads every DATA submessage to a multiple of 4 bytes. XTypes 1.3 lets a sender say
//! how many of the last bytes are padding (in the low bits of the option bytes); rustdds
//! neither says it nor hands the option bytes to a reader. So a message whose CDR body
//! length is not a multiple of 4 is recorded with up to 3 zero bytes after it, which CDR
//! decoders ignore; every other byte is as sent.
//!
//! rustdds fixes a writer's representation id by its adapter type, so [`RawWriter`] keeps one
//! DDS writer per representation a topic uses: in practice only little-endian XCDR1, which
//! every ROS 2 middleware sends.

use std::cell::{Cell, RefCell};
use std::collections::BTreeSet;
use std::marker::PhantomData;
use std::time::Duration;

use rustdds::bytes::Bytes;
use rustdds::no_key::{self, Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::{
    DataWriterStatus, RepresentationIdentifier as Rep, StatusEvented, Timestamp, TopicDescription,
    GUID,
};

/// The representations a raw reader accepts and a raw writer can send: the plain CDR
/// family, which is what ROS 2 types use (parameter-list CDR is for discovery data and
/// mutable types, which ROS 2 does not have).
pub const SUPPORTED: [Rep; 6] = [
    Rep::CDR_LE,
    Rep::CDR_BE,
    Rep::XCDR2_LE,
    Rep::XCDR2_BE,
    Rep::D_CDR2_LE,
    Rep::D_CDR2_BE,
];

/// A message as RTPS carries it: the representation id and the serialized body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawMessage {
    pub representation: Rep,
    pub body: Bytes,
}

/// Bytes that are not a CDR message with a supported encapsulation header.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RawError {
    #[error("{len} bytes, shorter than the 4-byte CDR encapsulation header")]
    TooShort { len: usize },
    #[error(
        "encapsulation {found:02x?} is not one of the CDR representations \
         (XCDR1, XCDR2, delimited XCDR2, either byte order)"
    )]
    Unsupported { found: [u8; 2] },
    #[error("a writer for representation {writer:02x?} was given a message in {message:02x?}")]
    WrongWriter { writer: [u8; 2], message: [u8; 2] },
}

impl RawMessage {
    /// From the bytes a bag stores (encapsulation header included).
    pub fn from_cdr(data: &[u8]) -> Result<RawMessage, RawError> {
        if data.len() < 4 {
            return Err(RawError::TooShort { len: data.len() });
        }
        let id = [data[0], data[1]];
        let representation = SUPPORTED
            .into_iter()
            .find(|r| r.to_bytes() == id)
            .ok_or(RawError::Unsupported { found: id })?;
        Ok(RawMessage {
            representation,
            body: Bytes::copy_from_slice(&data[4..]),
        })
    }

    /// The bytes a bag stores: the encapsulation header (option bytes 0), then the body.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(4 + self.body.len());
        out.extend_from_slice(&self.representation.to_bytes());
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&self.body);
        out
    }
}

// --- reading ------------------------------------------------------------------------------

/// The deserializer adapter of raw readers: every supported representation, bytes copied.
pub struct RawAdapter;

/// The decoder of [`RawAdapter`]; it cannot fail.
#[derive(Debug, Clone, Copy)]
pub struct RawDecoder;

impl DeserializerAdapter<RawMessage> for RawAdapter {
    type Error = RawError;
    type Decoded = RawMessage;

    fn supported_encodings() -> &'static [Rep] {
        &SUPPORTED
    }

    fn transform_decoded(decoded: RawMessage) -> RawMessage {
        decoded
    }
}

impl<'de> Decode<'de, RawMessage> for RawDecoder {
    type Error = RawError;

    fn decode_bytes(self, input_bytes: &'de [u8], encoding: Rep) -> Result<RawMessage, RawError> {
        Ok(RawMessage {
            representation: encoding,
            body: Bytes::copy_from_slice(input_bytes),
        })
    }
}

impl DefaultDecoder<RawMessage> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

/// A DDS reader of raw messages.
pub type RawReader = no_key::SimpleDataReader<RawMessage, RawAdapter>;

/// Nanoseconds since the epoch of an RTPS timestamp (seconds and 2^-32 fractions).
pub fn timestamp_ns(t: Timestamp) -> u64 {
    let ticks = t.to_ticks();
    let (seconds, fraction) = (ticks >> 32, ticks & 0xFFFF_FFFF);
    seconds * 1_000_000_000 + ((fraction * 1_000_000_000) >> 32)
}

// --- writing ------------------------------------------------------------------------------

/// A representation id as a type, for the serializer adapter that a writer is created with.
pub trait Representation: 'static {
    const ID: Rep;
}

macro_rules! representations {
    ($($name:ident = $id:expr;)+) => {
        $(
            #[doc = concat!("`", stringify!($id), "`.")]
            pub struct $name;
            impl Representation for $name {
                const ID: Rep = $id;
            }
        )+
    };
}

representations! {
    CdrLe = Rep::CDR_LE;
    CdrBe = Rep::CDR_BE;
    Xcdr2Le = Rep::XCDR2_LE;
    Xcdr2Be = Rep::XCDR2_BE;
    DCdr2Le = Rep::D_CDR2_LE;
    DCdr2Be = Rep::D_CDR2_BE;
}

/// The serializer adapter of a raw writer sending representation `E`.
pub struct RawSerializer<E>(PhantomData<E>);

impl<E: Representation> SerializerAdapter<RawMessage> for RawSerializer<E> {
    type Error = RawError;

    fn output_encoding() -> Rep {
        E::ID
    }

    fn to_bytes(value: &RawMessage) -> Result<Bytes, RawError> {
        if value.representation != E::ID {
            return Err(RawError::WrongWriter {
                writer: E::ID.to_bytes(),
                message: value.representation.to_bytes(),
            });
        }
        Ok(value.body.clone())
    }
}

/// What a raw writer of any representation can do.
trait RawWrite {
    fn write(&self, msg: RawMessage, source_timestamp: Timestamp) -> Result<(), WriteFailure>;
    fn wait_for_acknowledgments(&self, max_wait: Duration) -> bool;
    fn matched_subscriptions(&self) -> usize;
}

/// Why a raw write did not go out.
#[derive(Debug)]
pub enum WriteFailure {
    /// A reliable writer's window stayed full for its blocking time; the message comes back.
    WouldBlock(RawMessage),
    /// Anything else, described.
    Failed(String),
}

/// A rustdds writer of representation `E`, with what its status events said.
struct TypedWriter<E: Representation> {
    writer: no_key::DataWriter<RawMessage, RawSerializer<E>>,
    matched: Cell<usize>,
    incompatible: RefCell<BTreeSet<GUID>>,
}

impl<E: Representation> TypedWriter<E> {
    /// Takes the writer's status events: matched subscriptions, and a warning for each
    /// reader whose requested QoS this writer cannot serve.
    fn drain_status(&self) {
        while let Some(status) = self.writer.try_recv_status() {
            match status {
                DataWriterStatus::PublicationMatched { current, .. } => {
                    self.matched.set(current.count().max(0) as usize)
                }
                DataWriterStatus::OfferedIncompatibleQos {
                    reader,
                    last_policy_id,
                    ..
                } if self.incompatible.borrow_mut().insert(reader) => {
                    tracing::warn!(
                        "{}: a subscriber requested QoS this topic is not offered with \
                         ({last_policy_id:?}); it gets nothing",
                        self.writer.topic().name()
                    );
                }
                _ => {}
            }
        }
    }
}

impl<E: Representation> RawWrite for TypedWriter<E> {
    fn write(&self, msg: RawMessage, source_timestamp: Timestamp) -> Result<(), WriteFailure> {
        self.drain_status();
        self.writer
            .write(msg, Some(source_timestamp))
            .map_err(|e| match e {
                rustdds::dds::WriteError::WouldBlock { data } => WriteFailure::WouldBlock(data),
                other => WriteFailure::Failed(other.to_string()),
            })
    }

    fn wait_for_acknowledgments(&self, max_wait: Duration) -> bool {
        self.writer
            .wait_for_acknowledgments(max_wait)
            .unwrap_or(false)
    }

    fn matched_subscriptions(&self) -> usize {
        self.drain_status();
        self.matched.get()
    }
}

/// The DDS writers of one topic, one per representation used, created on first use.
pub struct RawWriter {
    publisher: rustdds::Publisher,
    topic: rustdds::Topic,
    qos: rustdds::QosPolicies,
    writers: Vec<(Rep, Box<dyn RawWrite>)>,
}

impl RawWriter {
    /// A writer on `topic` with `qos`; the little-endian XCDR1 writer is created at once, so
    /// that subscribers can match it before the first message.
    pub fn new(
        publisher: rustdds::Publisher,
        topic: rustdds::Topic,
        qos: rustdds::QosPolicies,
    ) -> Result<RawWriter, ros2_client::CreateError> {
        let mut w = RawWriter {
            publisher,
            topic,
            qos,
            writers: Vec::new(),
        };
        w.writer_for(Rep::CDR_LE)?;
        Ok(w)
    }

    fn writer_for(&mut self, rep: Rep) -> Result<&dyn RawWrite, ros2_client::CreateError> {
        if let Some(i) = self.writers.iter().position(|(r, _)| *r == rep) {
            return Ok(self.writers[i].1.as_ref());
        }
        fn make<E: Representation>(
            w: &RawWriter,
        ) -> Result<Box<dyn RawWrite>, ros2_client::CreateError> {
            let writer = w
                .publisher
                .create_datawriter_no_key::<RawMessage, RawSerializer<E>>(
                    &w.topic,
                    Some(w.qos.clone()),
                )?;
            Ok(Box::new(TypedWriter {
                writer,
                matched: Cell::new(0),
                incompatible: RefCell::new(BTreeSet::new()),
            }))
        }
        let writer = match rep {
            r if r == Rep::CDR_LE => make::<CdrLe>(self)?,
            r if r == Rep::CDR_BE => make::<CdrBe>(self)?,
            r if r == Rep::XCDR2_LE => make::<Xcdr2Le>(self)?,
            r if r == Rep::XCDR2_BE => make::<Xcdr2Be>(self)?,
            r if r == Rep::D_CDR2_LE => make::<DCdr2Le>(self)?,
            _ => make::<DCdr2Be>(self)?,
        };
        if !self.writers.is_empty() {
            tracing::info!(
                "{}: a message in representation {:02x?}; a DDS writer for it joins the topic",
                self.topic.name(),
                rep.to_bytes()
            );
        }
        self.writers.push((rep, writer));
        Ok(self.writers[self.writers.len() - 1].1.as_ref())
    }

    /// Sends `msg` with `source_timestamp`.
    pub fn write(
        &mut self,
        msg: RawMessage,
        source_timestamp: Timestamp,
    ) -> Result<(), WriteFailure> {
        let writer = self
            .writer_for(msg.representation)
            .map_err(|e| WriteFailure::Failed(format!("cannot create the DDS writer: {e}")))?;
        writer.write(msg, source_timestamp)
    }

    /// Subscriptions matched by the first (little-endian) writer, as its status events
    /// have told.
    pub fn matched_subscriptions(&self) -> usize {
        self.writers
            .first()
            .map_or(0, |(_, w)| w.matched_subscriptions())
    }

    /// Waits until every matched reliable reader acknowledged everything, up to `max_wait`
    /// per writer; whether all did.
    pub fn wait_for_acknowledgments(&self, max_wait: Duration) -> bool {
        self.writers
            .iter()
            .all(|(_, w)| w.wait_for_acknowledgments(max_wait))
    }
}

// --- names --------------------------------------------------------------------------------

/// The ROS topic of a DDS topic name: `rt/ns/name` is `/ns/name`; other prefixes (services
/// `rq/`, `rr/`, DDS-only topics) are not ROS topics.
pub fn ros_topic_of(dds_topic: &str) -> Option<String> {
    dds_topic
        .strip_prefix("rt/")
        .filter(|rest| !rest.is_empty())
        .map(|rest| format!("/{rest}"))
}

/// The ROS message type of a DDS type name: `pkg::msg::dds_::Type_` is `pkg/msg/Type`.
pub fn ros_type_of(dds_type: &str) -> Option<String> {
    let parts: Vec<&str> = dds_type.split("::").collect();
    match parts.as_slice() {
        [pkg, "msg", "dds_", ty] if !pkg.is_empty() => ty
            .strip_suffix('_')
            .filter(|t| !t.is_empty())
            .map(|t| format!("{pkg}/msg/{t}")),
        _ => None,
    }
}

/// `pkg/msg/Type` split into the package and the type, as ros2-client names types.
pub fn split_ros_type(type_name: &str) -> Option<(&str, &str)> {
    let mut parts = type_name.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(pkg), Some("msg"), Some(ty), None) if !pkg.is_empty() && !ty.is_empty() => {
            Some((pkg, ty))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stored_bytes_round_trip_through_the_rtps_split() {
        let stored = [0u8, 1, 0, 0, 5, 0, 0, 0, b'h', b'e', b'l', b'l', b'o', 0];
        let msg = RawMessage::from_cdr(&stored).unwrap();
        assert_eq!(msg.representation, Rep::CDR_LE);
        assert_eq!(&msg.body[..], &stored[4..]);
        assert_eq!(msg.to_cdr(), stored);
        // What the reader's decoder makes of the body under its id is the same message.
        let decoded = RawDecoder.decode_bytes(&stored[4..], Rep::CDR_LE).unwrap();
        assert_eq!(decoded, msg);
        assert_eq!(
            <RawSerializer<CdrLe> as SerializerAdapter<RawMessage>>::to_bytes(&msg).unwrap(),
            msg.body
        );
        assert!(matches!(
            <RawSerializer<CdrBe> as SerializerAdapter<RawMessage>>::to_bytes(&msg),
            Err(RawError::WrongWriter { .. })
        ));
        let be = RawMessage::from_cdr(&[0, 0, 0, 0]).unwrap();
        assert_eq!(be.representation, Rep::CDR_BE);
        assert!(be.body.is_empty());
    }

    #[test]
    fn bad_headers_are_refused() {
        assert_eq!(
            RawMessage::from_cdr(&[0, 1, 0]),
            Err(RawError::TooShort { len: 3 })
        );
        // parameter-list CDR (discovery data) is not a ROS message encoding
        let err = RawMessage::from_cdr(&[0, 3, 0, 0]).unwrap_err();
        assert_eq!(err, RawError::Unsupported { found: [0, 3] });
        assert!(err.to_string().contains("[00, 03]"), "{err}");
    }

    #[test]
    fn rtps_timestamps_become_nanoseconds() {
        assert_eq!(timestamp_ns(Timestamp::from_ticks(0)), 0);
        assert_eq!(timestamp_ns(Timestamp::from_ticks(7 << 32)), 7_000_000_000);
        // half a second is 2^31 fractions
        assert_eq!(
            timestamp_ns(Timestamp::from_ticks((3 << 32) | (1 << 31))),
            3_500_000_000
        );
        let now = timestamp_ns(Timestamp::now());
        let sys = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        assert!(sys.abs_diff(now) < 1_000_000_000, "{now} vs {sys}");
    }

    #[test]
    fn ros_names_on_the_wire() {
        assert_eq!(ros_topic_of("rt/chatter").as_deref(), Some("/chatter"));
        assert_eq!(
            ros_topic_of("rt/w0/sim/step").as_deref(),
            Some("/w0/sim/step")
        );
        assert_eq!(ros_topic_of("rq/add_two_intsRequest"), None);
        assert_eq!(ros_topic_of("ros_discovery_info"), None);
        assert_eq!(ros_topic_of("rt/"), None);
        assert_eq!(
            ros_type_of("sensor_msgs::msg::dds_::JointState_").as_deref(),
            Some("sensor_msgs/msg/JointState")
        );
        assert_eq!(ros_type_of("example::srv::dds_::Add_Request_"), None);
        assert_eq!(
            ros_type_of("rmw_dds_common::msg::ParticipantEntitiesInfo"),
            None
        );
        assert_eq!(ros_type_of("std_msgs::msg::dds_::_"), None);
        assert_eq!(
            split_ros_type("std_msgs/msg/String"),
            Some(("std_msgs", "String"))
        );
        for bad in [
            "std_msgs/String",
            "a/srv/B",
            "/msg/B",
            "a/msg/",
            "a/msg/B/c",
        ] {
            assert_eq!(split_ros_type(bad), None, "{bad}");
        }
    }
}
