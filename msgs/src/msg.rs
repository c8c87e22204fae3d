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

ros_message! {
    /// One named tensor of a [`Weights`] set: name, shape, dtype and row-major data.
    pub struct Tensor("liayn_msgs", "Tensor", include_str!("../msg/Tensor.msg")) {
        pub name: String,
        pub shape: Vec<u32>,
        pub dtype: String,
        pub data: Vec<f32>,
    }
}

ros_message! {
    /// The weights of one network, published as the latest value on `/weights/<name>`.
    /// See `msg/Weights.msg` for the checksum (FNV-1a 64) and what a receiver checks.
    pub struct Weights("liayn_msgs", "Weights", include_str!("../msg/Weights.msg")) {
        pub header: Header,
        pub name: String,
        pub version: u64,
        pub incarnation: u64,
        pub learner_step: u64,
        pub env_steps: u64,
        pub tensors: Vec<Tensor>,
        pub checksum: u64,
    }
}

ros_message! {
    /// Reward-less transitions of one rollout worker, flat row-major arrays (see
    /// `msg/TransitionBatch.msg` for the layout and the flags).
    pub struct TransitionBatch("liayn_msgs", "TransitionBatch", include_str!("../msg/TransitionBatch.msg")) {
        pub header: Header,
        pub worker: u32,
        pub incarnation: u64,
        pub sequence: u64,
        pub env_steps: u64,
        pub actor_version: u64,
        pub obs_dim: u32,
        pub act_dim: u32,
        pub obs: Vec<f32>,
        pub action: Vec<f32>,
        pub next_obs: Vec<f32>,
        pub terminated: Vec<bool>,
        pub truncated: Vec<bool>,
        pub absorbing: Vec<bool>,
        pub latency: Vec<f32>,
    }
}

impl TransitionBatch {
    /// The number of rows (the length of the flag arrays).
    pub fn rows(&self) -> usize {
        self.terminated.len()
    }
}

ros_message! {
    /// One evaluation of the clean actor over N episodes, published on `/eval`.
    pub struct Evaluation("liayn_msgs", "Evaluation", include_str!("../msg/Evaluation.msg")) {
        pub header: Header,
        pub env: String,
        pub env_steps: u64,
        pub iteration: u64,
        pub actor_version: u64,
        pub episodes: u32,
        pub return_mean: f64,
        pub return_std: f64,
        pub length_mean: f64,
        pub length_std: f64,
        pub returns: Vec<f64>,
        pub lengths: Vec<u32>,
    }
}

ros_message! {
    /// The Lipschitz diagnostics of one evaluation (see `msg/LipschitzDiagnostics.msg` for
    /// each field); NaN where a quantity was not measured.
    pub struct LipschitzDiagnostics("liayn_msgs", "LipschitzDiagnostics", include_str!("../msg/LipschitzDiagnostics.msg")) {
        pub header: Header,
        pub env_steps: u64,
        pub iteration: u64,
        pub pairs: u32,
        pub c_validity_mean: f64,
        pub c_validity_min: f64,
        pub grad_d_norm_mean: f64,
        pub grad_d_norm_max: f64,
        pub d_expert_mean: f64,
        pub d_agent_mean: f64,
        pub reward_lipschitz_max: f64,
        pub g_mean: f64,
        pub g_max: f64,
        pub actor_jacobian_mean: f64,
        pub actor_jacobian_max: f64,
        pub h_mean: f64,
        pub h_max: f64,
        pub kappa_mean: f64,
        pub kappa_min: f64,
        pub q_grad_norm_mean: f64,
        pub q_grad_norm_max: f64,
        pub gamma_sq_c: f64,
        pub q_lipschitz_bound: f64,
        pub premise_holds: bool,
        pub weight_staleness: u32,
    }
}
