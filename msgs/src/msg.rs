//! `liayn_msgs`: the messages of this package, read from `msg/*.msg`.

use crate::ros_message;
use crate::std_msgs::Header;

ros_message! {
    /// One environment step (a transition), published by the simulator node on `step`.
    /// See `msg/EnvStep.msg` for the meaning of each field.
    pub struct EnvStep("liayn_msgs", "EnvStep", include_str!("../msg/EnvStep.msg")) {
        pub header: Header,
        pub episode: u32,
        pub step: u32,
        pub observation: Vec<f64>,
        pub action: Vec<f64>,
        pub reward: f64,
        pub episode_return: f64,
        pub terminated: bool,
        pub truncated: bool,
        pub reward_term_names: Vec<String>,
        pub reward_terms: Vec<f64>,
    }
}

impl EnvStep {
    /// Whether the episode ends with this step (and it gets no answer).
    pub fn is_last(&self) -> bool {
        self.terminated || self.truncated
    }
}

ros_message! {
    /// An action answering the `EnvStep` (`episode`, `step`), published on `action`.
    pub struct Action("liayn_msgs", "Action", include_str!("../msg/Action.msg")) {
        pub header: Header,
        pub episode: u32,
        pub step: u32,
        pub data: Vec<f64>,
    }
}

ros_message! {
    /// A request to start a new episode, optionally reseeding, published on `reset`.
    pub struct Reset("liayn_msgs", "Reset", include_str!("../msg/Reset.msg")) {
        pub header: Header,
        pub reseed: bool,
        pub seed: u64,
    }
}
