//! The weights codec: named tensors to a `liayn_msgs/Weights`
//! message and back, the way back validating everything a receiver must not trust.
//!
//! A producer keeps one [`WeightsEncoder`] per parameter set (it numbers the versions);
//! a consumer keeps one [`WeightsDecoder`] per set it loads (it knows the layout it
//! expects and the last version it accepted). The decoder refuses, with a
//! [`WeightsError`] naming the set, the version and the tensor:
//!
//! | refusal | when |
//! |---|---|
//! | [`WeightsError::WrongSet`] | `name` is not the set this decoder loads |
//! | [`WeightsError::Stale`] | `version` is not newer than the last accepted one |
//! | [`WeightsError::Tensors`] | the tensor names differ from the layout (count or order) |
//! | [`WeightsError::Dtype`] | a tensor is not `float32` |
//! | [`WeightsError::Shape`] | a tensor's shape is not the expected one |
//! | [`WeightsError::Length`] | a tensor's data is not `prod(shape)` long |
//! | [`WeightsError::Checksum`] | the checksum does not match the tensors |
//! | [`WeightsError::NonFinite`] | a value is NaN or infinite |
//!
//! The checks run in that order, so a message that is wrong in several ways is refused
//! for the first.

use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::{Tensor, Weights};
use liayn_msgs::std_msgs::Header;

use crate::checksum::weights_checksum;

/// The only element type of `Tensor.dtype` for now.
pub const DTYPE_F32: &str = "float32";

/// One named tensor in host memory: row-major `f32` values of `shape`.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl NamedTensor {
    pub fn new(name: impl Into<String>, shape: Vec<usize>, data: Vec<f32>) -> NamedTensor {
        NamedTensor {
            name: name.into(),
            shape,
            data,
        }
    }
}

/// The names and shapes a receiver expects, in order.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Layout {
    entries: Vec<(String, Vec<usize>)>,
}

impl Layout {
    pub fn new(entries: impl IntoIterator<Item = (String, Vec<usize>)>) -> Layout {
        Layout {
            entries: entries.into_iter().collect(),
        }
    }

    pub fn of_tensors(tensors: &[NamedTensor]) -> Layout {
        Layout::new(tensors.iter().map(|t| (t.name.clone(), t.shape.clone())))
    }

    pub fn entries(&self) -> &[(String, Vec<usize>)] {
        &self.entries
    }

    fn names(&self) -> Vec<String> {
        self.entries.iter().map(|(n, _)| n.clone()).collect()
    }
}

/// The producer's counters a `Weights` message carries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Update steps of the producer on this set.
    pub learner_step: u64,
    /// Env steps (all workers) the producer had consumed.
    pub env_steps: u64,
}

/// Weights a [`WeightsDecoder`] accepted.
#[derive(Clone, Debug, PartialEq)]
pub struct ReceivedWeights {
    pub name: String,
    pub version: u64,
    /// The producer's incarnation (see [`incarnation`]).
    pub incarnation: u64,
    pub counters: Counters,
    pub stamp: Time,
    /// In the order of the decoder's layout.
    pub tensors: Vec<NamedTensor>,
}

/// Why weights cannot be encoded or were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsError {
    #[error("weights `{got}` (version {version}) refused: this receiver loads `{expected}`")]
    WrongSet {
        expected: String,
        got: String,
        version: u64,
    },
    #[error("weights `{set}` version {version} refused: stale, {last} was already accepted")]
    Stale {
        set: String,
        version: u64,
        last: u64,
    },
    #[error("weights `{set}` version {version} refused: tensors {got:?}, expected {expected:?}")]
    Tensors {
        set: String,
        version: u64,
        expected: Vec<String>,
        got: Vec<String>,
    },
    #[error(
        "weights `{set}` version {version} refused: tensor `{tensor}` has dtype `{got}`, expected `float32`"
    )]
    Dtype {
        set: String,
        version: u64,
        tensor: String,
        got: String,
    },
    #[error(
        "weights `{set}` version {version} refused: tensor `{tensor}` has shape {got:?}, expected {expected:?}"
    )]
    Shape {
        set: String,
        version: u64,
        tensor: String,
        expected: Vec<usize>,
        got: Vec<usize>,
    },
    #[error(
        "weights `{set}` version {version}: tensor `{tensor}` of shape {shape:?} has {got} values, expected {expected}"
    )]
    Length {
        set: String,
        version: u64,
        tensor: String,
        shape: Vec<usize>,
        expected: usize,
        got: usize,
    },
    #[error(
        "weights `{set}` version {version} refused: checksum {got:#018x}, the tensors give {computed:#018x}"
    )]
    Checksum {
        set: String,
        version: u64,
        got: u64,
        computed: u64,
    },
    #[error("weights `{set}` version {version} refused: tensor `{tensor}`[{index}] is {value}")]
    NonFinite {
        set: String,
        version: u64,
        tensor: String,
        index: usize,
        value: f32,
    },
    #[error("weights `{set}`: tensor `{tensor}`: {reason}")]
    Tensor {
        set: String,
        tensor: String,
        reason: String,
    },
}

/// Same names and shapes, in the same order.
pub fn check_layout(set: &str, version: u64, want: &Layout, got: &Layout) -> Result<(), WeightsError> {
    check_names(set, version, want, got)?;
    check_shapes(set, version, want, got)
}

fn check_names(set: &str, version: u64, want: &Layout, got: &Layout) -> Result<(), WeightsError> {
    let names_match = want.entries.len() == got.entries.len()
        && want
            .entries
            .iter()
            .zip(&got.entries)
            .all(|((a, _), (b, _))| a == b);
    if !names_match {
        return Err(WeightsError::Tensors {
            set: set.to_owned(),
            version,
            expected: want.names(),
            got: got.names(),
        });
    }
    Ok(())
}

/// Same shapes, for layouts whose names already match.
fn check_shapes(set: &str, version: u64, want: &Layout, got: &Layout) -> Result<(), WeightsError> {
    for ((name, expected), (_, shape)) in want.entries.iter().zip(&got.entries) {
        if expected != shape {
            return Err(WeightsError::Shape {
                set: set.to_owned(),
                version,
                tensor: name.clone(),
                expected: expected.clone(),
                got: shape.clone(),
            });
        }
    }
    Ok(())
}

/// The first non-finite value of `t`, as an error.
fn check_finite(set: &str, version: u64, name: &str, data: &[f32]) -> Result<(), WeightsError> {
    match data.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(WeightsError::NonFinite {
            set: set.to_owned(),
            version,
            tensor: name.to_owned(),
            index,
            value: data[index],
        }),
    }
}

fn check_length(
    set: &str,
    version: u64,
    name: &str,
    shape: &[usize],
    got: usize,
) -> Result<(), WeightsError> {
    let expected = shape.iter().product::<usize>();
    if expected == got {
        Ok(())
    } else {
        Err(WeightsError::Length {
            set: set.to_owned(),
            version,
            tensor: name.to_owned(),
            shape: shape.to_vec(),
            expected,
            got,
        })
    }
}

/// A value that differs between two starts of a producer or worker (even under the same
/// seed): messages carry it so that a receiver tells a restarted peer, whose counters began
/// again, from an old one. Not seeded on purpose: it only reaches bookkeeping, never the
/// learning.
pub fn incarnation() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    if let Ok(t) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        h.write_u128(t.as_nanos());
    }
    h.finish()
}

/// Numbers and encodes the publications of one parameter set.
#[derive(Clone, Debug)]
pub struct WeightsEncoder {
    name: String,
    last_version: u64,
    incarnation: u64,
}

impl WeightsEncoder {
    /// For set `name`; its first message will be version 1.
    pub fn new(name: impl Into<String>) -> WeightsEncoder {
        WeightsEncoder::resuming(name, 0)
    }

    /// Going on after `last_version` (a resumed producer: receivers refuse anything not
    /// newer than what they already have).
    pub fn resuming(name: impl Into<String>, last_version: u64) -> WeightsEncoder {
        WeightsEncoder {
            name: name.into(),
            last_version,
            incarnation: incarnation(),
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The version of the last message encoded (0 before the first).
    pub fn last_version(&self) -> u64 {
        self.last_version
    }

    /// The message of the next version. Refuses (and does not use up a version) a tensor
    /// whose data is not `prod(shape)` long or holds a NaN or an infinity: a producer
    /// must not publish what every receiver will refuse.
    pub fn encode(
        &mut self,
        tensors: Vec<NamedTensor>,
        counters: Counters,
        stamp: Time,
    ) -> Result<Weights, WeightsError> {
        let version = self.last_version + 1;
        let mut out = Vec::with_capacity(tensors.len());
        for t in tensors {
            check_length(&self.name, version, &t.name, &t.shape, t.data.len())?;
            check_finite(&self.name, version, &t.name, &t.data)?;
            let shape = t
                .shape
                .iter()
                .map(|&d| u32::try_from(d))
                .collect::<Result<Vec<u32>, _>>()
                .map_err(|_| WeightsError::Tensor {
                    set: self.name.clone(),
                    tensor: t.name.clone(),
                    reason: format!("a dimension of {:?} does not fit in uint32", t.shape),
                })?;
            out.push(Tensor {
                name: t.name,
                shape,
                dtype: DTYPE_F32.to_owned(),
                data: t.data,
            });
        }
        self.last_version = version;
        Ok(Weights {
            header: Header::stamped(stamp),
            name: self.name.clone(),
            version,
            incarnation: self.incarnation,
            learner_step: counters.learner_step,
            env_steps: counters.env_steps,
            checksum: weights_checksum(&out),
            tensors: out,
        })
    }
}

/// Validates the messages of one parameter set against the layout the receiver expects
/// and remembers the last version it accepted.
#[derive(Clone, Debug)]
pub struct WeightsDecoder {
    name: String,
    layout: Layout,
    last_version: Option<u64>,
}

impl WeightsDecoder {
    pub fn new(name: impl Into<String>, layout: Layout) -> WeightsDecoder {
        WeightsDecoder {
            name: name.into(),
            layout,
            last_version: None,
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The version of the last accepted message.
    pub fn last_version(&self) -> Option<u64> {
        self.last_version
    }

    /// Checks `msg` without accepting it (see the module docs for what is checked).
    pub fn check(&self, msg: &Weights) -> Result<(), WeightsError> {
        let (set, version) = (msg.name.as_str(), msg.version);
        if set != self.name {
            return Err(WeightsError::WrongSet {
                expected: self.name.clone(),
                got: set.to_owned(),
                version,
            });
        }
        if let Some(last) = self.last_version.filter(|last| version <= *last) {
            return Err(WeightsError::Stale {
                set: set.to_owned(),
                version,
                last,
            });
        }
        let got = Layout::new(msg.tensors.iter().map(|t| {
            let shape = t.shape.iter().map(|&d| d as usize).collect();
            (t.name.clone(), shape)
        }));
        check_names(set, version, &self.layout, &got)?;
        if let Some(t) = msg.tensors.iter().find(|t| t.dtype != DTYPE_F32) {
            return Err(WeightsError::Dtype {
                set: set.to_owned(),
                version,
                tensor: t.name.clone(),
                got: t.dtype.clone(),
            });
        }
        check_shapes(set, version, &self.layout, &got)?;
        for (t, (_, shape)) in msg.tensors.iter().zip(&got.entries) {
            check_length(set, version, &t.name, shape, t.data.len())?;
        }
        let computed = weights_checksum(&msg.tensors);
        if computed != msg.checksum {
            return Err(WeightsError::Checksum {
                set: set.to_owned(),
                version,
                got: msg.checksum,
                computed,
            });
        }
        for t in &msg.tensors {
            check_finite(set, version, &t.name, &t.data)?;
        }
        Ok(())
    }

    /// Checks `msg` and, if it passes, accepts it: its version becomes the last one.
    pub fn decode(&mut self, msg: Weights) -> Result<ReceivedWeights, WeightsError> {
        self.check(&msg)?;
        self.last_version = Some(msg.version);
        Ok(ReceivedWeights {
            name: msg.name,
            version: msg.version,
            incarnation: msg.incarnation,
            counters: Counters {
                learner_step: msg.learner_step,
                env_steps: msg.env_steps,
            },
            stamp: msg.header.stamp,
            tensors: msg
                .tensors
                .into_iter()
                .map(|t| {
                    let shape = t.shape.iter().map(|&d| d as usize).collect();
                    NamedTensor::new(t.name, shape, t.data)
                })
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensors() -> Vec<NamedTensor> {
        vec![
            NamedTensor::new(
                "l0.weight",
                vec![2, 3],
                vec![0.0, 1.0, -2.0, 3.5, 4.0, -0.25],
            ),
            NamedTensor::new("l0.bias", vec![2], vec![0.5, -0.5]),
        ]
    }

    const COUNTERS: Counters = Counters {
        learner_step: 40,
        env_steps: 1000,
    };

    fn good(version_offset: u64) -> Weights {
        let mut enc = WeightsEncoder::resuming("actor", version_offset);
        enc.encode(tensors(), COUNTERS, Time::from_nanos(5))
            .unwrap()
    }

    fn decoder() -> WeightsDecoder {
        WeightsDecoder::new("actor", Layout::of_tensors(&tensors()))
    }

    /// `msg` is refused with an error whose text names `needles`.
    fn refused(dec: &mut WeightsDecoder, msg: Weights, needles: &[&str]) -> WeightsError {
        let before = dec.last_version();
        let err = dec.decode(msg).unwrap_err();
        let text = err.to_string();
        for n in needles {
            assert!(text.contains(n), "`{n}` not in: {text}");
        }
        assert_eq!(
            dec.last_version(),
            before,
            "a refusal must not move the version"
        );
        err
    }

    #[test]
    fn tensors_round_trip_with_version_counters_and_checksum() {
        let mut enc = WeightsEncoder::new("actor");
        let msg = enc
            .encode(tensors(), COUNTERS, Time::from_nanos(5))
            .unwrap();
        assert_eq!((msg.name.as_str(), msg.version), ("actor", 1));
        assert_eq!((msg.learner_step, msg.env_steps), (40, 1000));
        assert_eq!(msg.tensors[0].shape, [2, 3]);
        assert_eq!(msg.tensors[0].dtype, "float32");
        assert_eq!(msg.checksum, weights_checksum(&msg.tensors));
        let mut dec = decoder();
        let w = dec.decode(msg).unwrap();
        assert_eq!(w.tensors, tensors());
        assert_eq!(
            (w.version, w.counters, w.stamp),
            (1, COUNTERS, Time::from_nanos(5))
        );
        assert_eq!(dec.last_version(), Some(1));
        let next = enc.encode(tensors(), COUNTERS, Time::default()).unwrap();
        assert_eq!(next.version, 2);
        assert_eq!(
            next.checksum,
            w_checksum_of(&tensors()),
            "stable across encodes"
        );
        dec.decode(next).unwrap();
    }

    fn w_checksum_of(t: &[NamedTensor]) -> u64 {
        WeightsEncoder::new("x")
            .encode(t.to_vec(), Counters::default(), Time::default())
            .unwrap()
            .checksum
    }

    #[test]
    fn every_refusal_names_the_set_the_tensor_and_the_problem() {
        let mut dec = decoder();
        dec.decode(good(4)).unwrap(); // version 5 accepted

        // Stale: the same version, and an older one.
        refused(
            &mut dec,
            good(4),
            &["`actor`", "version 5", "stale", "5 was already accepted"],
        );
        refused(&mut dec, good(1), &["version 2", "stale"]);

        let mut wrong_set = good(10);
        wrong_set.name = "critic".into();
        refused(&mut dec, wrong_set, &["`critic`", "loads `actor`"]);

        let mut missing = good(10);
        missing.tensors.pop();
        refused(
            &mut dec,
            missing,
            &[
                "`actor`",
                "tensors [\"l0.weight\"]",
                "expected [\"l0.weight\", \"l0.bias\"]",
            ],
        );

        let mut reordered = good(10);
        reordered.tensors.swap(0, 1);
        assert!(matches!(
            dec.decode(reordered).unwrap_err(),
            WeightsError::Tensors { .. }
        ));

        let mut dtype = good(10);
        dtype.tensors[1].dtype = "float64".into();
        refused(
            &mut dec,
            dtype,
            &["`actor`", "`l0.bias`", "dtype `float64`"],
        );

        let mut shape = good(10);
        shape.tensors[0].shape = vec![3, 2];
        refused(
            &mut dec,
            shape,
            &["`actor`", "`l0.weight`", "shape [3, 2], expected [2, 3]"],
        );

        let mut length = good(10);
        length.tensors[1].data.push(1.0);
        length.checksum = weights_checksum(&length.tensors);
        refused(
            &mut dec,
            length,
            &["`actor`", "`l0.bias`", "has 3 values, expected 2"],
        );

        let mut corrupt = good(10);
        corrupt.tensors[0].data[4] = 4.5;
        refused(&mut dec, corrupt, &["`actor`", "version 11", "checksum"]);
        let mut bad_sum = good(10);
        bad_sum.checksum ^= 1;
        assert!(matches!(
            dec.decode(bad_sum).unwrap_err(),
            WeightsError::Checksum { .. }
        ));

        for value in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut non_finite = good(10);
            non_finite.tensors[0].data[3] = value;
            // A producer bug, not corruption: the checksum covers the bad value.
            non_finite.checksum = weights_checksum(&non_finite.tensors);
            let err = refused(&mut dec, non_finite, &["`actor`", "`l0.weight`[3] is"]);
            assert!(
                matches!(err, WeightsError::NonFinite { index: 3, .. }),
                "{err}"
            );
        }

        // After all that, the next good version is accepted.
        dec.decode(good(10)).unwrap();
        assert_eq!(dec.last_version(), Some(11));
    }

    #[test]
    fn the_encoder_refuses_what_receivers_would_refuse() {
        let mut enc = WeightsEncoder::new("actor");
        let mut nan = tensors();
        nan[1].data[0] = f32::NAN;
        let err = enc.encode(nan, COUNTERS, Time::default()).unwrap_err();
        assert!(
            matches!(err, WeightsError::NonFinite { ref tensor, index: 0, .. } if tensor == "l0.bias"),
            "{err}"
        );
        let mut short = tensors();
        short[0].data.pop();
        let err = enc.encode(short, COUNTERS, Time::default()).unwrap_err();
        assert!(
            err.to_string().contains("has 5 values, expected 6"),
            "{err}"
        );
        assert_eq!(enc.last_version(), 0);
        assert_eq!(
            enc.encode(tensors(), COUNTERS, Time::default())
                .unwrap()
                .version,
            1
        );
    }
}
