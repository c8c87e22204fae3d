//! The paper's six MuJoCo environments.
