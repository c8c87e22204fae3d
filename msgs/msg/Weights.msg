# The weights of one network (a named parameter set), published as the latest value on
# `/weights/<name>` (reliable, transient local, keep last 1: a late joiner gets them).
#
# A receiver accepts a message only if `name` is the set it expects, `version` is newer
# than the last one it accepted, the tensors have exactly the names and shapes it expects
# (same order), each `data` has prod(shape) finite values, and `checksum` matches.
#
# checksum: FNV-1a 64 (offset basis 0xcbf29ce484222325, prime 0x100000001b3, one byte at
# a time: h ^= byte; h *= prime, mod 2^64) over this byte stream, for each tensor in order:
#   u32 LE  byte length of `name`, then its UTF-8 bytes
#   u32 LE  len(shape), then each dimension as u32 LE
#   u32 LE  byte length of `dtype`, then its bytes
#   u32 LE  len(data), then each value as its IEEE 754 binary32 bits, little endian
# In Python:
#   def fnv1a64(b, h=0xcbf29ce484222325):
#       for x in b: h = ((h ^ x) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
#       return h
#   p = lambda n: struct.pack("<I", n)
#   s = b"".join(p(len(t.name.encode())) + t.name.encode() + p(len(t.shape))
#                + b"".join(p(d) for d in t.shape) + p(len(t.dtype)) + t.dtype.encode()
#                + p(len(t.data)) + struct.pack(f"<{len(t.data)}f", *t.data)
#                for t in msg.tensors)
#   assert fnv1a64(s) == msg.checksum
# Known answer: one tensor name "w", shape [2], dtype "float32", data [1.0, -2.5]
# has checksum 0x89bb7288c5085863.

std_msgs/Header header      # stamp: when the producer took these weights
string name                 # the parameter set: "actor", "critic", "discriminator", ...
uint64 version              # increases with each publication of this set (1 is the first)
uint64 incarnation          # drawn at random when the producer starts: a new value means a
                            # new (e.g. resumed) producer, whose learner_step may have gone back
uint64 learner_step         # the producer's update steps on this set when it was taken
uint64 env_steps            # env steps (all workers) the producer had consumed by then
liayn_msgs/Tensor[] tensors # the parameters, in the set's fixed order
uint64 checksum             # FNV-1a 64 of the tensors, as defined above
