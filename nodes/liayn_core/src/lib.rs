//! The learning core of liayn: SAM with the Lipschitz reward (see ../shared/SPEC.md).
