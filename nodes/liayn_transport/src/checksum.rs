//! The checksum of a `liayn_msgs/Weights` message: FNV-1a 64 over the tensors' names,
//! shapes, dtypes and data (the byte stream is defined in `msgs/msg/Weights.msg`).
//!
//! FNV-1a was chosen over CRC-32C because a user can verify it in a few lines of plain
//! Python (the `.msg` has them) and it needs no dependency here; it guards against
//! corruption and producer bugs, not against an adversary.

use liayn_msgs::msg::Tensor;

const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a 64, fed incrementally.
#[derive(Clone, Copy, Debug)]
pub struct Fnv1a64(u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Fnv1a64(OFFSET_BASIS)
    }
}

impl Fnv1a64 {
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(PRIME);
        }
    }

    fn update_u32(&mut self, v: u32) {
        self.update(&v.to_le_bytes());
    }

    /// A length-prefixed byte string (`u32` LE length, then the bytes).
    fn update_prefixed(&mut self, bytes: &[u8]) {
        self.update_u32(bytes.len() as u32);
        self.update(bytes);
    }

    pub fn finish(self) -> u64 {
        self.0
    }
}

/// The checksum of `tensors`, in order, as `Weights.checksum` defines it.
pub fn weights_checksum(tensors: &[Tensor]) -> u64 {
    let mut h = Fnv1a64::default();
    for t in tensors {
        h.update_prefixed(t.name.as_bytes());
        h.update_u32(t.shape.len() as u32);
        for d in &t.shape {
            h.update_u32(*d);
        }
        h.update_prefixed(t.dtype.as_bytes());
        h.update_u32(t.data.len() as u32);
        for x in &t.data {
            h.update(&x.to_le_bytes());
        }
    }
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fnv(bytes: &[u8]) -> u64 {
        let mut h = Fnv1a64::default();
        h.update(bytes);
        h.finish()
    }

    #[test]
    fn fnv1a64_matches_the_published_test_vectors() {
        assert_eq!(fnv(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv(b"foobar"), 0x8594_4171_f739_67e8);
    }

    fn tensor(name: &str, shape: &[u32], data: &[f32]) -> Tensor {
        Tensor {
            name: name.into(),
            shape: shape.to_vec(),
            dtype: "float32".into(),
            data: data.to_vec(),
        }
    }

    #[test]
    fn known_answers_as_documented_in_the_msg() {
        // The example of msgs/msg/Weights.msg, also computed with its Python snippet.
        let one = [tensor("w", &[2], &[1.0, -2.5])];
        assert_eq!(weights_checksum(&one), 0x89bb_7288_c508_5863);
        assert!(include_str!("../../../msgs/msg/Weights.msg").contains("0x89bb7288c5085863"));
        let two = [one[0].clone(), tensor("l0.bias", &[], &[0.5])];
        assert_eq!(weights_checksum(&two), 0x9c34_2773_c1ec_4df3);
        assert_eq!(weights_checksum(&[]), OFFSET_BASIS);
    }

    #[test]
    fn every_part_counts() {
        let base = [tensor("ab", &[2], &[1.0, 2.0])];
        let c = weights_checksum(&base);
        for other in [
            [tensor("ba", &[2], &[1.0, 2.0])],
            [tensor("ab", &[1, 2], &[1.0, 2.0])],
            [tensor("ab", &[2], &[2.0, 1.0])],
            [tensor("ab", &[2], &[1.0, -2.0])],
        ] {
            assert_ne!(weights_checksum(&other), c);
        }
        let mut dtype = base.clone();
        dtype[0].dtype = "float64".into();
        assert_ne!(weights_checksum(&dtype), c);
        // Length prefixes: moving a byte from one name to the next changes the stream.
        let split = [tensor("a", &[], &[]), tensor("bc", &[], &[])];
        let moved = [tensor("ab", &[], &[]), tensor("c", &[], &[])];
        assert_ne!(weights_checksum(&split), weights_checksum(&moved));
    }
}
