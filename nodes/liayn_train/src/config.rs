//! [`TrainConfig`]: every hyper-parameter of the paper's table (appendix "Hyper-parameters")
//! and every ablation switch of docs/method.md, in one flat struct. `Default` is the paper,
//! but for the choices of docs/decisions/0005 (below).
//!
//! Read from one ROS 2 parameter file, node `liayn_train`:
//!
//! ```yaml
//! liayn_train:
//!   ros__parameters:
//!     env: Hopper
//!     mode: imitation
//!     penalty: {kind: wgan_gp, lambda: 10.0}   # nested maps are dotted keys: penalty.lambda
//! ```
//!
//! The file is resolved by [`liayn_ros::params`] (the parser every node uses), so the rules
//! are ROS 2's: an unknown key or a value of the wrong type in the `liayn_train` block is an
//! error naming the key and the file; an integer is accepted for a double; `-p key:=value`
//! on the command line overrides the file. Choice-valued keys are strings (`mode:
//! task_reward`), checked with the same kind of error.
//!
//! Where the authors' reference implementation differs from the paper (docs/method.md "Where the
//! authors' reference implementation differs from the paper"), the paper is the default and the
//! reference an option where one exists here (`penalty.separate_u: true`, `gamma: 0.995` on
//! Hopper), except where the paper's text cannot be met as written: there the default is what
//! measured best, starting from the reference (docs/decisions/0005: the penalty on D's logit,
//! one-sided, spectral norm on the hidden layers, D's inputs clipped to [-5, 5]; DAC's zero
//! action at an absorbing bootstrap state), and the literal reading stays a switch.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use liayn_core::absorbing::AbsorbingMode;
use liayn_core::actor::ActorConfig;
use liayn_core::agent::AgentConfig;
use liayn_core::critic::CriticConfig;
use liayn_core::diagnostics::JacobianNorm;
use liayn_core::discriminator::DiscriminatorLossConfig;
use liayn_core::forward_model::{ForwardModelConfig, ForwardTarget};
use liayn_core::nets::SpectralNormScope;
use liayn_core::ops::Activation;
use liayn_core::penalty::{PenaltyConfig, PenaltyKind};
use liayn_core::purple::{KappaMode, PurpleConfig};
use liayn_core::reward::RewardForm;
use liayn_ros::params::{
    node_matches, read_params_file, ParamDecl, ParamError, ParamValue, Params,
};
use liayn_ros::ros_args::RosArgs;

use crate::error::{Result, TrainError};

/// The node name the parameter file addresses.
pub const NODE_NAME: &str = "liayn_train";

/// What the agent learns from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// SAM: the reward is `r_phi` from the discriminator, trained against demonstrations.
    Imitation,
    /// TD3 on the environment's reward, no discriminator (trains the experts).
    TaskReward,
    /// Behaviour cloning: the actor regressed on the demonstrations' actions, no
    /// environment interaction (the baseline; `bc.rs`).
    BehaviourCloning,
    /// On-policy GAIL: PPO on the discriminator's reward, the same D and penalty switch as
    /// SAM (the paper's on-policy baseline; `gail.rs`).
    Gail,
}

/// Action-space exploration noise `eta_t`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionNoiseKind {
    /// Ornstein-Uhlenbeck, reset at episode end (the paper).
    Ou,
    /// I.i.d. Gaussian (the exploration ablation's "Action").
    Gaussian,
    /// None (the ablation's "Param" alone, with `noise.param: true`).
    None,
}

/// Where the demonstrations come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DemoSourceKind {
    /// Roll out the clean actor of a `task_reward` checkpoint (`demos.path`) for N episodes.
    Expert,
    /// A rosbag2 bag of `EnvStep` messages (`demos.path`, topic `demos.topic`), liayn_bag's loader.
    Bag,
    /// Live `EnvStep` messages on `demos.topic`: a bag player replaying demonstrations
    /// (`liayn play BAG -m /w0/step:=/expert/step --wait-for-subscribers`). The learner node
    /// takes the first N complete episodes it hears; `liayn train` has no topics.
    Topic,
}

/// The forward model's activation and output-layer gain (its sizes are `forward_model.hidden`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForwardPreset {
    /// ReLU, output gain 1 (docs/method.md "Networks": ReLU, no normalisation; liayn_core's `paper`).
    Paper,
    /// LeakyReLU(0.1), output gain 0.01 (the authors' `agents/forward.py`).
    Reference,
}

/// A value of a [`TrainConfig`] field as a ROS 2 parameter, and back.
pub trait ParamField: Sized {
    fn to_param(&self) -> ParamValue;
    /// `value` has the declared type (the resolver checked it); domain errors name `key`.
    fn from_param(
        value: &ParamValue,
        key: &str,
        params: &Params,
    ) -> std::result::Result<Self, ParamError>;
}

impl ParamField for bool {
    fn to_param(&self) -> ParamValue {
        ParamValue::Bool(*self)
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        match v {
            ParamValue::Bool(b) => Ok(*b),
            _ => Err(p.invalid(key, "must be a bool")),
        }
    }
}

impl ParamField for f64 {
    fn to_param(&self) -> ParamValue {
        ParamValue::Double(*self)
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        match v {
            ParamValue::Double(x) if x.is_finite() => Ok(*x),
            ParamValue::Double(_) => Err(p.invalid(key, "must be finite")),
            _ => Err(p.invalid(key, "must be a double")),
        }
    }
}

/// The keys a resumed run takes from the parameters given beside `--resume`
/// ([`TrainConfig::resumed`]): its budget, and the threads of the machine it goes on on.
pub const RESUME_MAY_CHANGE: [&str; 3] = ["total_env_steps", "wall_clock_hours", "threads"];

/// Counts that must be at least 1 ([`TrainConfig::check`]).
const AT_LEAST_ONE: [&str; 7] = [
    "workers",
    "rollout_len",
    "train_steps",
    "batch_size",
    "n_step",
    "replay_capacity",
    "threads",
];

impl ParamField for u64 {
    fn to_param(&self) -> ParamValue {
        ParamValue::Integer(i64::try_from(*self).unwrap_or(i64::MAX))
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        match v {
            ParamValue::Integer(i) => u64::try_from(*i).map_err(|_| {
                // the bound the later check holds this key to, so the message is the same
                let bound = if AT_LEAST_ONE.contains(&key) { "must be >= 1" } else { "must be >= 0" };
                p.invalid(key, bound)
            }),
            _ => Err(p.invalid(key, "must be an integer")),
        }
    }
}

impl ParamField for usize {
    fn to_param(&self) -> ParamValue {
        ParamValue::Integer(i64::try_from(*self).unwrap_or(i64::MAX))
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        let u = u64::from_param(v, key, p)?;
        usize::try_from(u).map_err(|_| p.invalid(key, "too large"))
    }
}

impl ParamField for String {
    fn to_param(&self) -> ParamValue {
        ParamValue::String(self.clone())
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        match v {
            ParamValue::String(s) => Ok(s.clone()),
            _ => Err(p.invalid(key, "must be a string")),
        }
    }
}

impl ParamField for Vec<usize> {
    fn to_param(&self) -> ParamValue {
        ParamValue::IntegerArray(self.iter().map(|&x| x as i64).collect())
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        match v {
            ParamValue::IntegerArray(xs) => xs
                .iter()
                .map(|&x| usize::try_from(x).map_err(|_| p.invalid(key, "sizes must be >= 0")))
                .collect(),
            _ => Err(p.invalid(key, "must be an integer array")),
        }
    }
}

impl ParamField for (f64, f64) {
    fn to_param(&self) -> ParamValue {
        ParamValue::DoubleArray(vec![self.0, self.1])
    }
    fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
        match v {
            ParamValue::DoubleArray(xs) if xs.len() == 2 => Ok((xs[0], xs[1])),
            _ => Err(p.invalid(key, "must be a list of two doubles [low, high]")),
        }
    }
}

/// Choice-valued fields: spelled as strings in the file.
macro_rules! choice {
    ($ty:ty { $($name:literal => $variant:expr),+ $(,)? }) => {
        impl ParamField for $ty {
            fn to_param(&self) -> ParamValue {
                $(if *self == $variant { return ParamValue::String($name.to_owned()); })+
                unreachable!("every variant has a name")
            }
            fn from_param(v: &ParamValue, key: &str, p: &Params) -> std::result::Result<Self, ParamError> {
                let ParamValue::String(s) = v else {
                    return Err(p.invalid(key, "must be a string"));
                };
                $(if s == $name { return Ok($variant); })+
                Err(p.invalid(key, format!("must be one of: {}", [$($name),+].join(", "))))
            }
        }
    };
}

choice!(Mode { "imitation" => Mode::Imitation, "task_reward" => Mode::TaskReward, "bc" => Mode::BehaviourCloning, "gail" => Mode::Gail });
choice!(ActionNoiseKind {
    "ou" => ActionNoiseKind::Ou,
    "gaussian" => ActionNoiseKind::Gaussian,
    "none" => ActionNoiseKind::None,
});
choice!(DemoSourceKind {
    "expert" => DemoSourceKind::Expert,
    "bag" => DemoSourceKind::Bag,
    "topic" => DemoSourceKind::Topic,
});
choice!(SpectralNormScope {
    "all" => SpectralNormScope::AllLayers,
    "hidden" => SpectralNormScope::HiddenOnly,
    "off" => SpectralNormScope::Off,
});
choice!(PenaltyKind {
    "wgan_gp" => PenaltyKind::WganGp,
    "dragan" => PenaltyKind::Dragan,
    "nagard" => PenaltyKind::Nagard,
    "none" => PenaltyKind::NoGp,
});
choice!(ForwardPreset {
    "paper" => ForwardPreset::Paper,
    "reference" => ForwardPreset::Reference,
});
choice!(ForwardTarget {
    "next_state" => ForwardTarget::NextState,
    "delta" => ForwardTarget::Delta,
});
choice!(JacobianNorm {
    "frobenius" => JacobianNorm::Frobenius,
    "sum_proxy" => JacobianNorm::SumProxy,
});
choice!(KappaMode {
    "per_pair" => KappaMode::PerPair,
    "per_batch" => KappaMode::BatchScalar,
});
choice!(RewardForm {
    "minimax" => RewardForm::Minimax,
    "non_saturating" => RewardForm::NonSaturating,
    "sum" => RewardForm::Sum,
});

/// Defines [`TrainConfig`] once: field, type, default, parameter key and the one-line doc
/// (the doc is also the parameter's description).
macro_rules! train_config {
    ($( #[doc = $doc:literal] $field:ident : $ty:ty = $default:expr => $key:literal, )*) => {
        /// Every hyper-parameter and switch of a training run; `Default` is the paper's.
        /// Each field's doc gives the paper's symbol and default, then the parameter key.
        #[derive(Clone, Debug, PartialEq)]
        pub struct TrainConfig {
            $( #[doc = $doc] #[doc = concat!("\n\nParameter `", $key, "`.")] pub $field: $ty, )*
        }

        impl Default for TrainConfig {
            fn default() -> Self {
                TrainConfig { $( $field: $default, )* }
            }
        }

        impl TrainConfig {
    /// What a budget of `total_env_steps: 0` means, said at the start of a run (`None` for
    /// a run with an env-step budget).
    /// `wall_clock`: whether this trainer ends at `wall_clock_hours` (the single process
    /// does; the node suite's learner trains until stopped).
    pub fn unlimited_budget_note(&self, wall_clock: bool) -> Option<String> {
        (self.total_env_steps == 0).then(|| match wall_clock {
            true if self.wall_clock_hours > 0.0 => format!(
                "total_env_steps is 0: no env-step limit; the run ends after wall_clock_hours ({} h) of training, or on Ctrl-C",
                self.wall_clock_hours
            ),
            _ => "total_env_steps is 0: no env-step limit; this node trains until it is stopped (Ctrl-C, SIGTERM)".to_owned(),
        })
    }
}

impl TrainConfig {
            /// Every parameter key, in declaration order.
            pub const KEYS: &'static [&'static str] = &[$($key),*];

            /// The parameter declarations (key, the paper's default, doc).
            pub fn declarations() -> Vec<ParamDecl> {
                let d = TrainConfig::default();
                vec![$( ParamDecl::new($key, ParamField::to_param(&d.$field), $doc.trim()), )*]
            }

            fn from_resolved(p: &Params) -> std::result::Result<Self, ParamError> {
                let values: BTreeMap<&str, &ParamValue> = p.iter().collect();
                Ok(TrainConfig {
                    $( $field: ParamField::from_param(values[$key], $key, p)?, )*
                })
            }

            /// Every `(key, value)` of this configuration, in declaration order.
            pub fn to_params(&self) -> Vec<(&'static str, ParamValue)> {
                vec![$( ($key, ParamField::to_param(&self.$field)), )*]
            }
        }
    };
}

train_config! {
    /// Environment (see `liayn envs`); the paper runs all six.
    env: String = "Hopper".to_owned() => "env",
    /// `imitation` (SAM: reward `r_phi` from D, D never sees the task reward), `task_reward` (TD3 on the env reward, no D) `bc` (behaviour cloning from the same demonstrations, the baseline) or `gail` (on-policy GAIL: PPO on the same D's reward, the paper's on-policy baseline); default imitation.
    mode: Mode = Mode::Imitation => "mode",
    /// Base random seed; worker r uses `seed + 1e6 (r + 1)` (reference formula); the paper: seeds 0-4.
    seed: u64 = 0 => "seed",
    /// Rollout workers `n`, each with its own env, noise and replay; gradients averaged over them; 16.
    workers: usize = 16 => "workers",
    /// Stop after this many env steps summed over the workers; 0: no limit (the paper ran for a fixed wall-clock instead).
    total_env_steps: u64 = 10_000_000 => "total_env_steps",
    /// Stop after this many hours of training, summed over resumes; the paper: 12 (48 for some runs); 0: no limit.
    wall_clock_hours: f64 = 12.0 => "wall_clock_hours",
    /// Rollout length: env steps per worker per iteration, 2.
    rollout_len: usize = 2 => "rollout_len",
    /// Training steps per iteration, 2.
    train_steps: usize = 2 => "train_steps",
    /// Reward (discriminator) training steps per training step, 1.
    d_steps: usize = 1 => "d_steps",
    /// Agent training steps (critic, delayed actor, targets) per training step, 1.
    agent_steps: usize = 1 => "agent_steps",
    /// Mini-batch size per worker; the effective batch is `workers x batch_size`, 64 (1024 in all).
    batch_size: usize = 64 => "batch_size",
    /// Env steps per worker with uniform random actions before any training; the paper: 0 (TD3: 25000).
    warmup_steps: u64 = 0 => "warmup_steps",
    /// Discount factor `gamma`, 0.99 (the reference's Hopper configs: 0.995).
    gamma: f64 = 0.99 => "gamma",
    /// Multi-step lookahead `n` of the TD target, 10.
    n_step: usize = 10 => "n_step",
    /// Replay buffer size per worker (FIFO), 100000.
    replay_capacity: usize = 100_000 => "replay_capacity",
    /// Absorbing-state wrapping of failure terminations, agent and expert (DAC); on.
    absorbing: bool = true => "absorbing",
    /// With absorbing states: the TD target's action at an absorbing bootstrap state is 0 (the only action stored there) and absorbing rows are left out of the actor loss, as in DAC's code; off: `mu'(s_abs)` + noise and every row (docs/decisions/0005); on.
    absorbing_zero_action: bool = true => "absorbing_zero_action",
    /// With absorbing states: the self-loop `(s_abs, 0, s_abs)` bootstraps (DAC); off: it is terminal, the paper's "gamma = 0 once the absorbing state is reached"; on.
    absorbing_bootstrap: bool = true => "absorbing_bootstrap",
    /// Online observation normalisation of actor and critic inputs (running mean/std, clip 5); on.
    normalize_obs: bool = true => "normalize_obs",
    /// Actor `mu_theta` hidden sizes, 300-200.
    actor_hidden: Vec<usize> = vec![300, 200] => "actor.hidden",
    /// Actor learning rate, 2.5e-4.
    actor_lr: f64 = 2.5e-4 => "actor.lr",
    /// Actor gradient clip norm, 40.
    actor_clip_norm: f64 = 40.0 => "actor.clip_norm",
    /// Actor update delay (TD3): one actor step every this many critic steps, 2.
    actor_update_delay: u64 = 2 => "actor.update_delay",
    /// Composite gradient `g_c = g_m + max(0, cos(g_m, g_a)) g_a` (imitation only); off.
    composite_gradient: bool = false => "actor.composite_gradient",
    /// A warm start: a policy file or run directory (`liayn deploy`'s, e.g. a `mode: bc` run's) whose actor and observation normaliser a fresh run's actor, actor target and normaliser start from, the normaliser then kept as it is; its actor must have `actor.hidden` and this run's observation; empty: a fresh actor.
    actor_init: String = String::new() => "actor.init",
    /// Weight `beta` of a behaviour-cloning term in the actor's loss (TD3+BC, docs/method.md): `-Q_1 / E|Q_1| + beta * mean(((mu(s_e) - a_e) / half-range)^2)` on demonstration pairs, for demonstrations whose actions the reward does not lead back to (a legged robot's gait); TD3+BC's alpha 2.5 is 0.4; 0: none (the paper).
    actor_bc_weight: f64 = 0.0 => "actor.bc_weight",
    /// Env steps (summed over the workers) during which only the critic and D learn and the actor stays as it started: the critic learns a warm-started actor's value before the actor follows it; 0.
    actor_warmup_env_steps: u64 = 0 => "actor.warmup_env_steps",
    /// Twin critics `Q_omega1/2` hidden sizes, 400-300.
    critic_hidden: Vec<usize> = vec![400, 300] => "critic.hidden",
    /// Critic learning rate, 2.5e-4.
    critic_lr: f64 = 2.5e-4 => "critic.lr",
    /// Critic weight decay scale (L2 in the gradient, as PyTorch's Adam), 0.
    critic_weight_decay: f64 = 0.0 => "critic.weight_decay",
    /// Huber loss for the critic (off: `0.5 (Q - y)^2`); on.
    huber: bool = true => "critic.huber",
    /// Huber threshold `delta`, 1.
    huber_delta: f64 = 1.0 => "critic.huber_delta",
    /// Critic gradient clip norm; 0: none (the paper).
    critic_clip_norm: f64 = 0.0 => "critic.clip_norm",
    /// Clipped double Q (CD): min of the twin targets; on.
    clipped_double_q: bool = true => "critic.clipped_double_q",
    /// Target policy smoothing (TS); on.
    target_smoothing: bool = true => "critic.target_smoothing",
    /// Target smoothing noise `sigma`, 0.2.
    target_noise: f64 = 0.2 => "critic.target_noise",
    /// Target smoothing noise clip `c`, 0.5.
    target_noise_clip: f64 = 0.5 => "critic.target_noise_clip",
    /// Polyak scale `tau` of the actor and critic targets, 0.005.
    tau: f64 = 0.005 => "tau",
    /// Polyak steps of both targets after every critic step (Algorithm 1; the reference after every critic step) instead of with each delayed actor step (TD3's code); off.
    targets_every_step: bool = false => "targets_every_step",
    /// Discriminator `D_phi` hidden sizes, 100-100.
    d_hidden: Vec<usize> = vec![100, 100] => "discriminator.hidden",
    /// Discriminator learning rate, 5e-4.
    d_lr: f64 = 5e-4 => "discriminator.lr",
    /// LeakyReLU slope of D, 0.1.
    d_leaky_slope: f64 = 0.1 => "discriminator.leaky_slope",
    /// Spectral norm of D: `hidden` layers only (the authors' reference, default: docs/decisions/0005), `all` layers (the paper's text), `off` (NoGP / GP baselines).
    spectral_norm: SpectralNormScope = SpectralNormScope::HiddenOnly => "discriminator.spectral_norm",
    /// One-sided label smoothing of the expert labels (LS); off.
    label_smoothing: bool = false => "discriminator.label_smoothing",
    /// Range of the smoothed expert labels, U(0.7, 1.2).
    smoothing_range: (f64, f64) = (0.7, 1.2) => "discriminator.smoothing_range",
    /// Entropy bonus scale on D's Bernoulli entropy, 0.001.
    entropy_coef: f64 = 0.001 => "discriminator.entropy_coef",
    /// Positive-unlabeled objective (PU, Xu et al. 2019); off.
    positive_unlabeled: bool = false => "discriminator.positive_unlabeled",
    /// PU class prior `eta`, 0.25.
    pu_eta: f64 = 0.25 => "discriminator.pu_eta",
    /// Online batch-norm of D's state input (ablation); off. Not in liayn_core yet: true is refused.
    d_input_batch_norm: bool = false => "discriminator.input_batch_norm",
    /// Clamp D's raw inputs to [-c, c]; 5 (the reference, default: docs/decisions/0005); 0: off (the paper's text).
    d_input_clip: f64 = 5.0 => "discriminator.input_clip",
    /// Reward from D: `minimax` `-log(1 - D + eps)` (default), `non_saturating` `log(D + eps)`, or `sum`.
    reward_form: RewardForm = RewardForm::Minimax => "reward.form",
    /// Gradient penalty points `zeta`: `wgan_gp` (default), `dragan`, `nagard`, `none` (NoGP).
    penalty_kind: PenaltyKind = PenaltyKind::WganGp => "penalty.kind",
    /// Penalty target norm `k`, 1.
    penalty_k: f64 = 1.0 => "penalty.k",
    /// Penalty scale `lambda`, 10.
    penalty_lambda: f64 = 10.0 => "penalty.lambda",
    /// One-sided penalty `max(0, ||grad|| - k)^2`; on (the reference, docs/decisions/0005); off: two-sided (the paper's text).
    penalty_one_sided: bool = true => "penalty.one_sided",
    /// WGAN-GP: separate `u` for the state and action parts (reference); off.
    penalty_separate_u: bool = false => "penalty.separate_u",
    /// DRAGAN / NAGARD perturbation variance, 10.
    penalty_noise_variance: f64 = 10.0 => "penalty.noise_variance",
    /// Penalise the gradient of D's logit; on (the reference and DAC, docs/decisions/0005: the paper's text penalises D in [0, 1], whose gradient is at most 1/4 under spectral norm on every layer, so k = 1 cannot be met); off: D's gradient.
    penalty_on_logit: bool = true => "penalty.on_logit",
    /// Adaptive parameter noise on the actor (Plappert et al. 2018); on.
    param_noise: bool = true => "noise.param",
    /// Initial parameter-noise std `sigma_a`, 0.2.
    param_noise_std: f64 = 0.2 => "noise.param_std",
    /// Target action distance of the parameter noise, 0.2.
    param_noise_distance: f64 = 0.2 => "noise.param_target_distance",
    /// Adaptation factor `alpha` of the parameter noise, 1.01.
    param_noise_coefficient: f64 = 1.01 => "noise.param_coefficient",
    /// Parameter-noise adaptation every this many iterations, 50.
    param_noise_every: u64 = 50 => "noise.param_adapt_every",
    /// Action noise `eta_t`: `ou` (default), `gaussian`, `none`.
    action_noise: ActionNoiseKind = ActionNoiseKind::Ou => "noise.action",
    /// Action noise std `sigma_b`, 0.2.
    action_noise_std: f64 = 0.2 => "noise.action_std",
    /// The noises (`noise.action_std`, `noise.param_target_distance`, `critic.target_noise` and its clip) in units of each action entry's half-range `(high - low) / 2`, as TD3's reference scales them by `max_action`: for robots whose ranges are not +-1 (joint targets, steps); off: in action units (the card's runs).
    noise_relative: bool = false => "noise.relative",
    /// OU mean reversion `theta` (the baselines' 0.15).
    ou_theta: f64 = 0.15 => "noise.ou_theta",
    /// OU time step `dt` (the baselines' 0.01).
    ou_dt: f64 = 0.01 => "noise.ou_dt",
    /// Demonstrations from `expert` (roll out a task_reward checkpoint) or `bag`.
    demo_source: DemoSourceKind = DemoSourceKind::Expert => "demos.source",
    /// The expert checkpoint (run dir or checkpoint dir) or the bag directory.
    demo_path: String = String::new() => "demos.path",
    /// Bag source: the `liayn_msgs/EnvStep` topic, `/w0/step`.
    demo_topic: String = "/w0/step".to_owned() => "demos.topic",
    /// Number of demonstrations N (the first N of the pool), 10.
    demo_count: usize = 10 => "demos.num",
    /// Temporal dropout `u`: keep transitions `i0 + k u`, `i0 ~ U{0..u-1}`, 20.
    demo_subsample: usize = 20 => "demos.subsample",
    /// Seed of the subsampling offsets (and of the expert rollouts), 0.
    demo_seed: u64 = 0 => "demos.seed",
    /// `demos.source: topic`: how long to wait for the first demonstration message, in seconds, before failing with what was heard; once messages came, a silence of 10 s (or this, if shorter) ends the wait; 300.
    demo_timeout_s: f64 = 300.0 => "demos.timeout_s",
    // The `bc.` keys, together: `to_yaml` nests consecutive keys of one prefix as one map.
    /// Behaviour cloning: Adam's learning rate, 1e-3.
    bc_lr: f64 = 1e-3 => "bc.lr",
    /// Behaviour cloning: pairs per gradient step, 256.
    bc_batch_size: usize = 256 => "bc.batch_size",
    /// Behaviour cloning: gradient steps at most, 20000.
    bc_max_steps: u64 = 20_000 => "bc.max_steps",
    /// Behaviour cloning: gradient steps between two validations (held-out loss and an evaluation), 500.
    bc_validate_every: u64 = 500 => "bc.validate_every",
    /// Behaviour cloning: stop after this many validations without a lower held-out loss, 5.
    bc_patience: u64 = 5 => "bc.patience",
    /// Behaviour cloning: demonstrations held out for early stopping (the last of the N), 1.
    bc_holdout: usize = 1 => "bc.holdout",
    // The `ppo.` and `gail.` keys of on-policy GAIL (`mode: gail`), together. The paper gives no PPO settings: Schulman et al. (2017)'s MuJoCo ones.
    /// On-policy GAIL: env steps per PPO rollout (one policy update each), 2048.
    ppo_rollout: usize = 2048 => "ppo.rollout",
    /// On-policy GAIL: passes over each rollout, 10.
    ppo_epochs: usize = 10 => "ppo.epochs",
    /// On-policy GAIL: rows per PPO minibatch, 64.
    ppo_minibatch: usize = 64 => "ppo.minibatch",
    /// On-policy GAIL: Adam's learning rate of the policy and of the value function, 3e-4.
    ppo_lr: f64 = 3e-4 => "ppo.lr",
    /// On-policy GAIL: the clip range of PPO's probability ratio, 0.2.
    ppo_clip: f64 = 0.2 => "ppo.clip",
    /// On-policy GAIL: GAE's lambda, 0.95 (the discount is `gamma`).
    ppo_gae_lambda: f64 = 0.95 => "ppo.gae_lambda",
    /// On-policy GAIL: hidden sizes of the policy's mean (an actor: ReLU, LayerNorm, tanh into the bounds) and of the value function (ReLU), [64, 64].
    ppo_hidden: Vec<usize> = vec![64, 64] => "ppo.hidden",
    /// On-policy GAIL: the policy's initial log standard deviation per action entry, -0.5.
    ppo_log_std_init: f64 = -0.5 => "ppo.log_std_init",
    /// On-policy GAIL: weight of the policy's entropy in its loss, 0.
    ppo_entropy_coef: f64 = 0.0 => "ppo.entropy_coef",
    /// On-policy GAIL: global gradient-norm clip of each PPO step, 0.5 (0: none).
    ppo_max_grad_norm: f64 = 0.5 => "ppo.max_grad_norm",
    /// On-policy GAIL: discriminator steps per rollout, each on `gail.d_batch` of its pairs and as many demonstration pairs, 8.
    gail_d_steps: usize = 8 => "gail.d_steps",
    /// On-policy GAIL: pairs per discriminator step (agent and expert each), 256.
    gail_d_batch: usize = 256 => "gail.d_batch",
    /// Evaluate the clean actor every this many iterations (rank 0, own env; on-policy GAIL: PPO rollouts), 10.
    eval_every: u64 = 10 => "eval.every",
    /// Evaluation episodes, with the task reward, 10.
    eval_episodes: usize = 10 => "eval.episodes",
    // The forward model's size and default, measured (`cargo run --release -p liayn_train
    // --example cost`; Hopper, 16 workers x batch 64, n = 10, the
    // 2-core machine at load average 5-7, so +-5% noise): one SAM iteration 0.311 s without
    // f_psi; with f_psi 100-100 ReLU 0.306 s, 100-100 LeakyReLU 0.294 s, 256-256 ReLU 0.310 s
    // (within the noise; alone, one regression step on 1024 rows takes 3.6 ms at 100-100 and
    // 9.2 ms at 256-256, i.e. ~2% and ~6% of an iteration's two agent steps). Hence on by
    // default in imitation mode. PURPLE is the expensive part: per pair it needs the full
    // Jacobian G at every (s, a) of every n-step window (10240 rows per agent step): 208 ms
    // per agent step at 100-100 and 713 ms at 256-256 (`||J^T 1||`: 43 / 176 ms); an
    // iteration with PURPLE per pair takes 0.857 s (2.8x SAM) at 100-100 and 1.608 s (5.2x)
    // at 256-256; the reference's per-batch kappa with `||J^T 1||` 0.356 s (1.15x). The paper
    // gives no size; 100-100 (the reference's) is the choice, at a third of 256-256's cost.
    /// Train the forward model `f_psi: (s, a) -> s'` (G and H diagnostics, PURPLE): one Adam step of MSE regression per agent step on the agent's replay batch (the reference's schedule); imitation mode only (task_reward runs never train it); on (~2% of an iteration).
    fm_enabled: bool = true => "forward_model.enabled",
    /// Forward model activation and output gain: `paper` (ReLU, gain 1; docs/method.md "Networks") or `reference` (LeakyReLU 0.1, gain 0.01).
    fm_preset: ForwardPreset = ForwardPreset::Paper => "forward_model.preset",
    /// Forward model hidden sizes; the paper gives none: 100-100, the reference's (this project's choice, measured above).
    fm_hidden: Vec<usize> = vec![100, 100] => "forward_model.hidden",
    /// Forward model learning rate: the actor's, 2.5e-4 (reference).
    fm_lr: f64 = 2.5e-4 => "forward_model.lr",
    /// Standardise `f_psi`'s state input with the agent's observation statistics (the reference); off: raw `(s, a)` (G in raw coordinates then carries `1 / std` of each state dimension: 1e4 on a constant one, e.g. two of IDP's three constraint forces, and G, H and kappa saturate).
    fm_normalize_input: bool = false => "forward_model.normalize_input",
    /// What `f_psi` regresses: `next_state` `s'` (the paper's `f_psi`, reference) or `delta` (`f = s + MLP`; G is still of `s'`).
    fm_target: ForwardTarget = ForwardTarget::NextState => "forward_model.target",
    /// Norm of the Jacobians in G, M = `||d mu/ds||` and PURPLE's G: `frobenius` (the paper) or `sum_proxy` `||J^T 1||` (the reference).
    diag_jacobian: JacobianNorm = JacobianNorm::Frobenius => "diagnostics.jacobian",
    /// Diagnostics only: leave the state dimensions that never varied (running variance 0: IDP's constraint forces, where the normaliser's `1 / std` is 1e4) out of the Jacobians of `M`, `||grad Q||` and `G`; false (the full Jacobians, as defined).
    diag_skip_constant_dims: bool = false => "diagnostics.skip_constant_dims",
    /// PURPLE: critic rewards `r~ = kappa r`, `kappa = max(kappa_min, exp(-alpha max(0, G - tau)^2 / sigma_on))`; needs `forward_model.enabled`; off.
    purple_enabled: bool = false => "purple.enabled",
    /// PURPLE's `tau`, the Lipschitz constant asked of `f_psi`; the paper: 6 or 7.
    purple_tau: f64 = 6.0 => "purple.tau",
    /// PURPLE's `alpha`, 1.
    purple_alpha: f64 = 1.0 => "purple.alpha",
    /// PURPLE's `kappa_min`, 0.7.
    purple_kappa_min: f64 = 0.7 => "purple.kappa_min",
    /// `per_pair` kappa (the paper) or one `per_batch` scalar from the batch-mean excess (the reference).
    purple_kappa: KappaMode = KappaMode::PerPair => "purple.kappa",
    /// `per_batch`: the window of recent batch means behind `sigma_on`, 10 (reference).
    purple_window: usize = 10 => "purple.window",
    /// Checkpoint every this many env steps (summed over workers); 0: only at the end.
    checkpoint_every: u64 = 100_000 => "checkpoint.every_env_steps",
    /// Checkpoints kept on disk (the oldest are removed), 2.
    checkpoint_keep: usize = 2 => "checkpoint.keep",
    /// Threads of the learning step, 2 (a helper takes one critic or half the rows; it spins during updates); the same bits as 1, which suits a shared machine. Not a hyper-parameter.
    threads: usize = 2 => "threads",
    /// Node suite: the learner publishes the actor every this many iterations (and its last at the end), so a policy node's copy is at most this many iterations behind, on top of its pacing lead (docs/decisions/0008); 10. One process: unused.
    weights_every: u64 = 10 => "weights.every",
    /// Split trainers: how many iterations late a trainer node may take its peer's weights. 0: lock-step, the single process's order (the critic trainer's iteration k waits for D of k and the actor target of k - 1, the policy trainer's k for the critic of k), repeatable; 1: each may be one iteration behind, so the critic and policy trainers run side by side (docs/decisions/0010: 0.54x of the single process against 0.41x, learning within the single process's band); 1. One process and the composed graph: unused.
    weights_lag: u64 = 1 => "weights.lag",
}

/// The parameters a learner node declares to ROS (`liayn train`'s node, the learner of
/// `liayn graph`): the node's common ones, every key of [`TrainConfig`], with `eval.every`
/// (and, with `live_checkpoints`, `checkpoint.every_env_steps`) settable while it trains,
/// and the live switch `paused`. Give them the run's values with [`TrainConfig::to_params`].
pub fn node_declarations(live_checkpoints: bool) -> Vec<ParamDecl> {
    use liayn_ros::params::live;
    let mut d = liayn_ros::params::common_decls();
    d.extend(TrainConfig::declarations().into_iter().map(|decl| match decl.name {
        "eval.every" => decl.live(live::at_least_one),
        "checkpoint.every_env_steps" if live_checkpoints => decl.live(live::non_negative_integer),
        _ => decl,
    }));
    d.push(
        ParamDecl::new(
            "paused",
            ParamValue::Bool(false),
            "live: true holds training before its next iteration (the workers wait), false goes on",
        )
        .live(live::any),
    );
    d
}

/// A trainer node's parameters that are not live (the discriminator and policy trainers):
/// the run's configuration, shown (`ros2 param get`), set only at start.
pub fn shown_declarations() -> Vec<ParamDecl> {
    let mut d = liayn_ros::params::common_decls();
    d.extend(TrainConfig::declarations());
    d
}

/// A change of a learner node's live parameters (from [`liayn_ros::node::LiveParams`])
/// applied to `live`; false for a parameter that is not live there.
pub fn apply_live_parameter(live: &mut crate::LiveSettings, name: &str, value: &ParamValue) -> bool {
    match (name, value) {
        ("eval.every", ParamValue::Integer(n)) if *n >= 1 => live.eval_every = *n as u64,
        ("checkpoint.every_env_steps", ParamValue::Integer(n)) if *n >= 0 => live.checkpoint_every = *n as u64,
        ("paused", ParamValue::Bool(b)) => live.paused = *b,
        _ => return false,
    }
    true
}

/// A domain check's verdict: the key at fault and the problem.
type Check = std::result::Result<(), (&'static str, String)>;

impl TrainConfig {
    /// Reads `path` (ROS 2 parameter file, node `liayn_train`), defaults for what it leaves out.
    pub fn from_file(path: &Path) -> Result<Self> {
        Self::from_ros_args(&RosArgs {
            params_files: vec![path.to_owned()],
            ..RosArgs::default()
        })
    }

    /// Resolves the `--ros-args` block of a command line: its `--params-file`s in order, then
    /// its `-p`s. Each file must address `liayn_train` (exactly or through a wildcard).
    pub fn from_ros_args(ros: &RosArgs) -> Result<Self> {
        let (cfg, params) = Self::resolve(ros)?;
        cfg.check()
            .map_err(|(key, problem)| params.invalid(key, problem))?;
        Ok(cfg)
    }

    /// The configuration as a node's parameter values, each from "the run's configuration":
    /// every trainer-side node shows the run it trains as its parameters.
    pub fn node_values(&self) -> Vec<(&'static str, &'static str, ParamValue)> {
        self.to_params()
            .into_iter()
            .map(|(key, value)| (key, "the run's configuration", value))
            .collect()
    }

    /// The one resume rule of every command (`liayn train --resume`, `liayn graph --resume`,
    /// the trainer nodes' `--resume`): a run goes on with the configuration its checkpoint
    /// saved. A parameter given beside the resume (in a params file or by `-p`) must agree
    /// with it, but for [`RESUME_MAY_CHANGE`] (a new budget, the threads of this machine),
    /// which it sets; one that differs is refused, named with both values and where it came
    /// from, so that nothing given is silently ignored. A launcher may pass the run's own
    /// params file again.
    pub fn resumed(saved: TrainConfig, ros: &RosArgs) -> Result<TrainConfig> {
        if ros.params_files.is_empty() && ros.params.is_empty() {
            return Ok(saved);
        }
        let (given, params) = Self::resolve(ros)?;
        let ours: std::collections::BTreeMap<&str, ParamValue> = saved.to_params().into_iter().collect();
        let differ: Vec<String> = params
            .given()
            .filter(|(key, value, _)| !RESUME_MAY_CHANGE.contains(key) && ours.get(key).is_some_and(|v| v != *value))
            .map(|(key, value, source)| format!("{key}: {value} from {source}, {} saved", ours[key]))
            .collect();
        if !differ.is_empty() {
            return Err(TrainError::Config {
                key: "--resume",
                problem: format!(
                    "a resumed run goes on with the configuration its checkpoint saved, and {} of the \
                     parameters given differ from it ({}); give only {} beside --resume, or start a new \
                     run in another directory",
                    differ.len(),
                    differ.join("; "),
                    RESUME_MAY_CHANGE.join(", ")
                ),
            });
        }
        let set = |key: &str| params.given().any(|(k, _, _)| k == key);
        let cfg = TrainConfig {
            total_env_steps: if set("total_env_steps") { given.total_env_steps } else { saved.total_env_steps },
            wall_clock_hours: if set("wall_clock_hours") { given.wall_clock_hours } else { saved.wall_clock_hours },
            threads: if set("threads") { given.threads } else { saved.threads },
            ..saved
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// [`TrainConfig::from_ros_args`] without the domain checks (types and keys are still
    /// checked): `--print-params` shows an incomplete configuration too.
    pub fn from_ros_args_unchecked(ros: &RosArgs) -> Result<Self> {
        Ok(Self::resolve(ros)?.0)
    }

    fn resolve(ros: &RosArgs) -> Result<(Self, Params)> {
        let fqn = format!("/{NODE_NAME}");
        for file in &ros.params_files {
            let entries = read_params_file(file)?;
            if !entries.iter().any(|e| node_matches(&e.node_pattern, &fqn)) {
                return Err(ParamError::File {
                    file: file.clone(),
                    problem: format!(
                        "no `{NODE_NAME}: ros__parameters:` block (nodes in it: {})",
                        entries
                            .iter()
                            .map(|e| e.node_pattern.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                }
                .into());
            }
        }
        let params = Params::resolve(&fqn, NODE_NAME, Self::declarations(), ros, &[])?;
        Ok((Self::from_resolved(&params)?, params))
    }

    /// Opens the run's task (a built-in env, or the task file read and checked), once per
    /// trainer: every env of the run is built from the handle.
    pub fn open_task(&self) -> Result<liayn_env::TaskHandle> {
        Ok(liayn_env::TaskHandle::open(&self.env)?)
    }

    /// Checks every domain; the error names the key.
    pub fn validate(&self) -> Result<()> {
        self.check()
            .map_err(|(key, problem)| TrainError::Config { key, problem })
    }

    fn check(&self) -> Check {
        self.check_basics()?;
        self.check_actor_critic()?;
        self.check_discriminator()?;
        self.check_exploration()?;
        self.check_budget_and_demos()?;
        self.check_forward_model_and_purple()?;
        self.check_schedules()?;
        Ok(())
    }

    /// The domains of the env, the sizes, the discount and the learning rates.
    fn check_basics(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        // The env error says which names exist. A task file is read and checked where the
        // run opens its task (`TrainConfig::open_task`), once; here only that it is there.
        if liayn_env::looks_like_task_file(&self.env) {
            if !std::path::Path::new(&self.env).is_file() {
                return Err(("env", format!("task file {}: cannot read it: no such file", self.env)));
            }
        } else if let Err(e) = liayn_env::spec(&self.env) {
            return Err(("env", e.to_string()));
        }
        for (key, v) in AT_LEAST_ONE.into_iter().zip([
            self.workers,
            self.rollout_len,
            self.train_steps,
            self.batch_size,
            self.n_step,
            self.replay_capacity,
            self.threads,
        ]) {
            if v == 0 {
                return err(key, "must be >= 1");
            }
        }
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return err("gamma", "must be in (0, 1)");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return err("tau", "must be in (0, 1]");
        }
        for (key, lr) in [
            ("actor.lr", self.actor_lr),
            ("critic.lr", self.critic_lr),
            ("discriminator.lr", self.d_lr),
        ] {
            if !(lr > 0.0) {
                return err(key, "must be > 0");
            }
        }
        for (key, h) in [
            ("actor.hidden", &self.actor_hidden),
            ("critic.hidden", &self.critic_hidden),
            ("discriminator.hidden", &self.d_hidden),
        ] {
            if h.contains(&0) {
                return err(key, "every layer needs at least one unit");
            }
        }
        Ok(())
    }

    /// The domains of the actor's and the critics' steps.
    fn check_actor_critic(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        if self.actor_update_delay == 0 {
            return err("actor.update_delay", "must be >= 1");
        }
        if !(self.actor_clip_norm > 0.0) {
            return err("actor.clip_norm", "must be > 0");
        }
        if !(self.critic_clip_norm >= 0.0) {
            return err("critic.clip_norm", "must be >= 0 (0: none)");
        }
        if !(self.critic_weight_decay >= 0.0) {
            return err("critic.weight_decay", "must be >= 0");
        }
        if !(self.huber_delta > 0.0) {
            return err("critic.huber_delta", "must be > 0");
        }
        if !(self.target_noise >= 0.0 && self.target_noise_clip >= 0.0) {
            return err("critic.target_noise", "noise and clip must be >= 0");
        }
        Ok(())
    }

    /// The domains of D, its loss and its gradient penalty.
    fn check_discriminator(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        if !(self.d_leaky_slope > 0.0 && self.d_leaky_slope < 1.0) {
            return err("discriminator.leaky_slope", "must be in (0, 1)");
        }
        if self.smoothing_range.0 > self.smoothing_range.1 {
            return err("discriminator.smoothing_range", "low must be <= high");
        }
        if !(self.entropy_coef >= 0.0) {
            return err("discriminator.entropy_coef", "must be >= 0");
        }
        if !(self.pu_eta > 0.0 && self.pu_eta < 1.0) {
            return err("discriminator.pu_eta", "must be in (0, 1)");
        }
        if self.d_input_batch_norm {
            return err(
                "discriminator.input_batch_norm",
                "not available: liayn_core's discriminator has no input batch-norm with the \
                 input-gradient ops the penalty needs (docs/decisions/0001)",
            );
        }
        if !(self.d_input_clip >= 0.0) {
            return err("discriminator.input_clip", "must be >= 0 (0: off)");
        }
        if !(self.penalty_k >= 0.0) {
            return err("penalty.k", "must be >= 0");
        }
        if !(self.penalty_lambda >= 0.0) {
            return err("penalty.lambda", "must be >= 0");
        }
        if !(self.penalty_noise_variance >= 0.0) {
            return err("penalty.noise_variance", "must be >= 0");
        }
        Ok(())
    }

    /// The domains of the parameter, action and OU noise.
    fn check_exploration(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        if !(self.param_noise_std > 0.0) {
            return err("noise.param_std", "must be > 0");
        }
        if !(self.param_noise_distance > 0.0) {
            return err("noise.param_target_distance", "must be > 0");
        }
        if !(self.param_noise_coefficient > 1.0) {
            return err("noise.param_coefficient", "must be > 1");
        }
        if self.param_noise && self.param_noise_every == 0 {
            return err("noise.param_adapt_every", "must be >= 1");
        }
        if !(self.action_noise_std >= 0.0) {
            return err("noise.action_std", "must be >= 0");
        }
        if !(self.ou_theta >= 0.0 && self.ou_dt > 0.0) {
            return err("noise.ou_theta", "theta >= 0 and dt > 0");
        }
        Ok(())
    }

    /// The domains of the budget, and what imitation needs.
    fn check_budget_and_demos(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        if self.total_env_steps == 0 && self.wall_clock_hours == 0.0 {
            return err(
                "total_env_steps",
                "is 0 (no limit) and so is wall_clock_hours: the run would never end; set one \
                 of them (Ctrl-C still stops a run with a checkpoint)",
            );
        }
        if !(self.wall_clock_hours >= 0.0) {
            return err("wall_clock_hours", "must be >= 0 (0: no limit)");
        }
        if self.mode == Mode::BehaviourCloning {
            if self.demo_path.is_empty() {
                return err("demos.path", "bc needs demonstrations: an expert checkpoint or a bag");
            }
            if self.bc_holdout >= self.demo_count {
                return err("bc.holdout", "must leave at least one of the demos.num demonstrations to train on");
            }
            if !(self.bc_lr > 0.0) || self.bc_batch_size == 0 || self.bc_validate_every == 0 || self.bc_patience == 0 {
                return err("bc", "bc.lr must be > 0, and bc.batch_size, bc.validate_every and bc.patience at least 1");
            }
        }
        if self.mode == Mode::Gail {
            if self.demo_path.is_empty() {
                return err("demos.path", "gail needs demonstrations: an expert checkpoint or a bag");
            }
            if self.ppo_rollout == 0 || self.ppo_epochs == 0 || self.ppo_minibatch == 0 || self.gail_d_batch == 0 {
                return err("ppo", "ppo.rollout, ppo.epochs, ppo.minibatch and gail.d_batch must be at least 1");
            }
            if !(self.ppo_lr > 0.0 && self.ppo_clip > 0.0 && (0.0..=1.0).contains(&self.ppo_gae_lambda)) {
                return err("ppo", "ppo.lr and ppo.clip must be > 0, ppo.gae_lambda in [0, 1]");
            }
            if self.ppo_hidden.is_empty() || self.ppo_hidden.contains(&0) {
                return err("ppo.hidden", "needs at least one layer, each of at least one unit");
            }
        }
        if self.mode == Mode::Imitation {
            if self.d_steps == 0 {
                return err("d_steps", "imitation needs at least one discriminator step");
            }
            if self.demo_path.is_empty() && self.demo_source != DemoSourceKind::Topic {
                return err(
                    "demos.path",
                    "imitation needs demonstrations: an expert checkpoint or a bag",
                );
            }
            if !(self.demo_timeout_s > 0.0 && self.demo_timeout_s.is_finite()) {
                return err("demos.timeout_s", "must be a number of seconds > 0");
            }
            if self.demo_count == 0 {
                return err("demos.num", "must be >= 1");
            }
            if self.demo_subsample == 0 {
                return err("demos.subsample", "must be >= 1 (1 keeps every transition)");
            }
        }
        if self.composite_gradient && self.mode == Mode::TaskReward {
            return err(
                "actor.composite_gradient",
                "needs a learned reward (mode: imitation)",
            );
        }
        if !(self.actor_bc_weight >= 0.0) {
            return err("actor.bc_weight", "must be >= 0");
        }
        if self.actor_bc_weight > 0.0 && self.mode != Mode::Imitation {
            return err("actor.bc_weight", "needs demonstrations (mode: imitation)");
        }
        Ok(())
    }

    /// The domains of the forward model and PURPLE.
    fn check_forward_model_and_purple(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        if !(self.fm_lr > 0.0) {
            return err("forward_model.lr", "must be > 0");
        }
        if self.fm_hidden.contains(&0) {
            return err(
                "forward_model.hidden",
                "every layer needs at least one unit",
            );
        }
        if self.purple_enabled {
            if self.mode != Mode::Imitation {
                return err(
                    "purple.enabled",
                    "PURPLE preconditions the learned reward: needs mode: imitation",
                );
            }
            if !self.fm_enabled {
                return err(
                    "purple.enabled",
                    "PURPLE's kappa is computed from G of the forward model: purple.enabled: \
                     true needs forward_model.enabled: true",
                );
            }
        }
        if !(self.purple_tau >= 0.0) {
            return err("purple.tau", "must be >= 0");
        }
        if !(self.purple_alpha >= 0.0) {
            return err("purple.alpha", "must be >= 0");
        }
        if !(self.purple_kappa_min > 0.0 && self.purple_kappa_min <= 1.0) {
            return err("purple.kappa_min", "must be in (0, 1]");
        }
        if self.purple_window == 0 {
            return err("purple.window", "must be >= 1");
        }
        Ok(())
    }

    /// The domains of the evaluation, weights and checkpoint schedules.
    fn check_schedules(&self) -> Check {
        let err = |key: &'static str, p: &str| Err((key, p.to_owned()));
        if self.eval_every == 0 {
            return err("eval.every", "must be >= 1");
        }
        if self.weights_every == 0 {
            return err("weights.every", "must be >= 1");
        }
        if self.checkpoint_keep == 0 {
            return err("checkpoint.keep", "must be >= 1");
        }
        Ok(())
    }

    /// The configuration as a ROS 2 parameter file (what [`TrainConfig::from_file`] reads
    /// back to an equal value); dotted keys are written as nested maps.
    pub fn to_yaml(&self) -> String {
        let mut out = format!("{NODE_NAME}:\n  ros__parameters:\n");
        let mut group: Option<&str> = None;
        for (key, value) in self.to_params() {
            let (prefix, name) = match key.split_once('.') {
                Some((p, n)) => (Some(p), n),
                None => (None, key),
            };
            if prefix != group {
                if let Some(p) = prefix {
                    let _ = writeln!(out, "    {p}:");
                }
                group = prefix;
            }
            let indent = if prefix.is_some() { "      " } else { "    " };
            let _ = writeln!(out, "{indent}{name}: {}", yaml_value(&value));
        }
        out
    }

    /// The stored state size: the env's state plus the absorbing flag, if any.
    pub fn obs_dim(&self, env_obs_dim: usize) -> usize {
        self.absorbing_mode().obs_dim(env_obs_dim)
    }

    pub fn absorbing_mode(&self) -> AbsorbingMode {
        if self.absorbing {
            AbsorbingMode::On
        } else {
            AbsorbingMode::Off
        }
    }

    /// liayn_core's agent options.
    pub fn agent_config(&self) -> AgentConfig {
        AgentConfig {
            actor: ActorConfig {
                lr: self.actor_lr,
                clip_norm: self.actor_clip_norm,
                update_delay: self.actor_update_delay,
                composite_gradient: self.composite_gradient,
                bc_weight: self.actor_bc_weight,
            },
            critic: CriticConfig {
                lr: self.critic_lr,
                clipped_double_q: self.clipped_double_q,
                target_smoothing: self.target_smoothing,
                target_noise: self.target_noise,
                target_noise_clip: self.target_noise_clip,
                relative_noise: self.noise_relative,
                // Huber with an infinite threshold is exactly 0.5 d^2.
                huber_delta: if self.huber {
                    self.huber_delta
                } else {
                    f64::INFINITY
                },
                clip_norm: (self.critic_clip_norm > 0.0).then_some(self.critic_clip_norm),
                weight_decay: self.critic_weight_decay,
            },
            tau: self.tau,
            targets_every_step: self.targets_every_step,
        }
    }

    /// liayn_core's discriminator-loss options.
    pub fn d_loss_config(&self) -> DiscriminatorLossConfig {
        DiscriminatorLossConfig {
            label_smoothing: self.label_smoothing,
            smoothing_range: self.smoothing_range,
            entropy_coef: self.entropy_coef,
            positive_unlabeled: self.positive_unlabeled.then_some(self.pu_eta),
        }
    }

    /// liayn_core's penalty options.
    pub fn penalty_config(&self) -> PenaltyConfig {
        PenaltyConfig {
            kind: self.penalty_kind,
            k: self.penalty_k,
            lambda: self.penalty_lambda,
            one_sided: self.penalty_one_sided,
            separate_u: self.penalty_separate_u,
            noise_variance: self.penalty_noise_variance,
            on_logit: self.penalty_on_logit,
        }
    }

    /// Whether this run trains a forward model (imitation mode and `forward_model.enabled`).
    pub fn uses_forward_model(&self) -> bool {
        self.mode == Mode::Imitation && self.fm_enabled
    }

    /// Whether this run preconditions its rewards with PURPLE.
    pub fn uses_purple(&self) -> bool {
        self.uses_forward_model() && self.purple_enabled
    }

    /// liayn_core's forward-model options for states of `state_dim` (flag included) and
    /// actions of `action_dim`.
    pub fn forward_model_config(&self, state_dim: usize, action_dim: usize) -> ForwardModelConfig {
        let (activation, output_gain) = match self.fm_preset {
            ForwardPreset::Paper => (Activation::Relu, 1.0),
            ForwardPreset::Reference => (Activation::LeakyRelu(0.1), 0.01),
        };
        ForwardModelConfig {
            state_dim,
            action_dim,
            hidden: self.fm_hidden.clone(),
            activation,
            target: self.fm_target,
            lr: self.fm_lr,
            output_gain,
        }
    }

    /// liayn_core's PURPLE options; G is measured with `diagnostics.jacobian`.
    pub fn purple_config(&self) -> PurpleConfig {
        PurpleConfig {
            kappa_min: self.purple_kappa_min,
            alpha: self.purple_alpha,
            tau: self.purple_tau,
            mode: self.purple_kappa,
            norm: self.diag_jacobian,
            window: self.purple_window,
        }
    }

    /// Env steps of one iteration, all workers together.
    pub fn env_steps_per_iteration(&self) -> u64 {
        (self.workers * self.rollout_len) as u64
    }
}

/// A parameter value in YAML flow syntax. Doubles use Rust's shortest round-trip form with a
/// decimal point or exponent, so they read back as doubles with the same bits.
fn yaml_value(v: &ParamValue) -> String {
    fn double(x: f64) -> String {
        let s = format!("{x:?}");
        if s.contains(['.', 'e', 'E']) || s.contains("inf") || s.contains("NaN") {
            s
        } else {
            format!("{s}.0")
        }
    }
    fn string(s: &str) -> String {
        serde_json::to_string(s).unwrap_or_else(|_| format!("{s:?}"))
    }
    match v {
        ParamValue::Bool(b) => b.to_string(),
        ParamValue::Integer(i) => i.to_string(),
        ParamValue::Double(x) => double(*x),
        ParamValue::String(s) => string(s),
        ParamValue::BoolArray(xs) => format!(
            "[{}]",
            xs.iter()
                .map(|b| b.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        ParamValue::IntegerArray(xs) => format!(
            "[{}]",
            xs.iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        ParamValue::DoubleArray(xs) => format!(
            "[{}]",
            xs.iter().map(|&x| double(x)).collect::<Vec<_>>().join(", ")
        ),
        ParamValue::StringArray(xs) => format!(
            "[{}]",
            xs.iter().map(|s| string(s)).collect::<Vec<_>>().join(", ")
        ),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_run_without_an_env_step_budget_says_what_ends_it() {
        let cfg = super::TrainConfig { total_env_steps: 0, wall_clock_hours: 12.0, ..Default::default() };
        assert!(cfg.unlimited_budget_note(true).unwrap().contains("wall_clock_hours (12 h)"));
        assert!(cfg.unlimited_budget_note(false).unwrap().contains("until it is stopped"));
        let cfg = super::TrainConfig { total_env_steps: 10, ..cfg };
        assert!(cfg.unlimited_budget_note(true).is_none());
    }

    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("liayn_train_cfg_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn a_resume_keeps_the_saved_configuration_and_refuses_a_parameter_that_differs() {
        let ros = |args: &[&str]| {
            let mut all = vec!["--ros-args"];
            all.extend_from_slice(args);
            liayn_ros::ros_args::split_ros_args(all).unwrap().1
        };
        let file = write("resume.yaml", "liayn_train:\n  ros__parameters:\n    env: Hopper\n    mode: task_reward\n    seed: 2\n    batch_size: 32\n");
        let saved = TrainConfig::from_ros_args(&ros(&["--params-file", file.to_str().unwrap()])).unwrap();
        // Nothing given: the saved configuration. The same file again (a launcher): the same.
        assert_eq!(TrainConfig::resumed(saved.clone(), &ros(&[])).unwrap(), saved);
        assert_eq!(TrainConfig::resumed(saved.clone(), &ros(&["--params-file", file.to_str().unwrap()])).unwrap(), saved);
        // A new budget and the threads apply; every other key stays the saved one.
        let more = TrainConfig::resumed(saved.clone(), &ros(&["-p", "total_env_steps:=5000", "-p", "threads:=1"])).unwrap();
        assert_eq!((more.total_env_steps, more.threads, more.batch_size, more.seed), (5000, 1, 32, 2));
        // Any other key that differs is refused, named with both values and its source.
        let e = TrainConfig::resumed(saved.clone(), &ros(&["-p", "seed:=3", "-p", "batch_size:=32"])).unwrap_err().to_string();
        assert!(e.contains("seed: 3 from command line -p, 2 saved") && !e.contains("batch_size"), "{e}");
        assert!(e.contains("total_env_steps, wall_clock_hours, threads"), "{e}");
        // A default given explicitly that the run did not use is a difference too.
        let e = TrainConfig::resumed(saved, &ros(&["-p", "batch_size:=64"])).unwrap_err().to_string();
        assert!(e.contains("batch_size: 64 from command line -p, 32 saved"), "{e}");
    }

    #[test]
    fn defaults_are_the_papers_table() {
        let c = TrainConfig::default();
        // Appendix "Hyper-parameters", table hptable, and docs/method.md.
        assert_eq!(c.workers, 16);
        assert_eq!(c.batch_size, 64);
        assert_eq!(c.workers * c.batch_size, 1024, "effective batch");
        assert_eq!(
            (c.rollout_len, c.train_steps, c.d_steps, c.agent_steps),
            (2, 2, 1, 1)
        );
        assert_eq!((c.eval_every, c.eval_episodes), (10, 10));
        assert_eq!((c.actor_lr, c.critic_lr, c.d_lr), (2.5e-4, 2.5e-4, 5e-4));
        assert_eq!((c.actor_clip_norm, c.critic_weight_decay), (40.0, 0.0));
        assert_eq!((c.gamma, c.n_step, c.tau), (0.99, 10, 0.005));
        assert_eq!(c.replay_capacity, 100_000);
        assert_eq!(
            (c.param_noise_std, c.action_noise_std, c.param_noise_every),
            (0.2, 0.2, 50)
        );
        assert_eq!(
            (c.target_noise, c.target_noise_clip, c.actor_update_delay),
            (0.2, 0.5, 2)
        );
        assert_eq!(
            (c.entropy_coef, c.smoothing_range, c.pu_eta),
            (0.001, (0.7, 1.2), 0.25)
        );
        assert_eq!(
            (c.penalty_kind, c.penalty_k, c.penalty_lambda),
            (PenaltyKind::WganGp, 1.0, 10.0)
        );
        assert_eq!(
            (
                c.actor_hidden.as_slice(),
                c.critic_hidden.as_slice(),
                c.d_hidden.as_slice()
            ),
            (&[300, 200][..], &[400, 300][..], &[100, 100][..])
        );
        assert_eq!((c.demo_count, c.demo_subsample), (10, 20));
        // Where the paper's text cannot be met as written, the reference's combination
        // (docs/decisions/0005): the logit's gradient, one-sided, spectral norm on the hidden
        // layers, D's inputs clipped to [-5, 5]; and DAC's action at s_abs.
        assert_eq!(c.spectral_norm, SpectralNormScope::HiddenOnly);
        assert!(c.penalty_on_logit && c.penalty_one_sided && c.d_input_clip == 5.0);
        assert!(c.absorbing_zero_action && c.absorbing_bootstrap);
        assert_eq!(c.reward_form, RewardForm::Minimax);
        assert_eq!(c.action_noise, ActionNoiseKind::Ou);
        assert!(
            c.param_noise && c.absorbing && c.huber && c.clipped_double_q && c.target_smoothing
        );
        assert!(
            !c.label_smoothing && !c.positive_unlabeled && !c.composite_gradient
        );
        assert_eq!(c.actor_bc_weight, 0.0);
        // PURPLE (section "Towards fulfilling the premise"): off, tau 6, alpha 1, kappa_min
        // 0.7, per pair, Frobenius G; the forward model on (imitation) at the actor's lr.
        assert_eq!(
            (
                c.purple_enabled,
                c.purple_tau,
                c.purple_alpha,
                c.purple_kappa_min
            ),
            (false, 6.0, 1.0, 0.7)
        );
        assert_eq!(c.purple_config(), PurpleConfig::default());
        assert_eq!(c.diag_jacobian, JacobianNorm::Frobenius);
        assert!(c.uses_forward_model() && !c.uses_purple());
        assert_eq!(c.fm_lr, c.actor_lr);
        let fm = c.forward_model_config(12, 3);
        assert_eq!(
            (fm.activation, fm.target, fm.output_gain),
            (Activation::Relu, ForwardTarget::NextState, 1.0)
        );
        let r = TrainConfig {
            fm_preset: ForwardPreset::Reference,
            ..TrainConfig::default()
        };
        assert_eq!(
            r.forward_model_config(12, 3),
            ForwardModelConfig::reference(12, 3)
        );
        // The core's own defaults agree with ours where both have one.
        assert_eq!(c.agent_config(), AgentConfig::default());
        assert_eq!(c.d_loss_config(), DiscriminatorLossConfig::default());
        // The core's penalty default is the paper's text; the trainer's is decision 0005's.
        assert_eq!(
            c.penalty_config(),
            PenaltyConfig {
                on_logit: true,
                one_sided: true,
                ..PenaltyConfig::default()
            }
        );
        // Every key is declared once.
        let mut keys = TrainConfig::KEYS.to_vec();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), TrainConfig::KEYS.len());
    }

    #[test]
    fn yaml_round_trip_is_exact() {
        let c = TrainConfig {
            env: "InvertedDoublePendulum".into(),
            mode: Mode::TaskReward,
            actor_lr: 1.0 / 3.0,
            gamma: 0.995,
            smoothing_range: (1e-9, 0.1),
            penalty_kind: PenaltyKind::Nagard,
            demo_path: "runs/x y/\"q\"".into(),
            actor_hidden: vec![7],
            ..TrainConfig::default()
        };
        let p = write("round.yaml", &c.to_yaml());
        let back = TrainConfig::from_file(&p).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.actor_lr.to_bits(), c.actor_lr.to_bits());
    }

    #[test]
    fn unknown_key_names_key_and_file() {
        let p = write(
            "unknown.yaml",
            "liayn_train:\n  ros__parameters:\n    env: Hopper\n    actor:\n      lrr: 0.1\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("actor.lrr") && e.contains("unknown.yaml"), "{e}");
    }

    #[test]
    fn wrong_type_names_key_and_file() {
        let p = write(
            "type.yaml",
            "liayn_train:\n  ros__parameters:\n    batch_size: 6.5\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            e.contains("batch_size") && e.contains("type.yaml") && e.contains("integer"),
            "{e}"
        );
        let p = write(
            "type2.yaml",
            "liayn_train:\n  ros__parameters:\n    gamma: fast\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("gamma") && e.contains("type2.yaml"), "{e}");
        // An integer for a double is accepted, as in ROS 2.
        let p = write(
            "int.yaml",
            "liayn_train:\n  ros__parameters:\n    mode: task_reward\n    penalty: {lambda: 3}\n",
        );
        assert_eq!(TrainConfig::from_file(&p).unwrap().penalty_lambda, 3.0);
    }

    #[test]
    fn bad_choice_and_domain_name_key_and_file() {
        let p = write(
            "choice.yaml",
            "liayn_train:\n  ros__parameters:\n    penalty: {kind: wgan}\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            e.contains("penalty.kind") && e.contains("choice.yaml") && e.contains("dragan"),
            "{e}"
        );
        let p = write(
            "dom.yaml",
            "liayn_train:\n  ros__parameters:\n    gamma: 1.5\n    mode: task_reward\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("gamma") && e.contains("dom.yaml"), "{e}");
        let p = write(
            "neg.yaml",
            "liayn_train:\n  ros__parameters:\n    seed: -1\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("seed") && e.contains("neg.yaml"), "{e}");
        // A count below 1 gets the bound the check holds it to, negative or zero.
        for v in ["-64", "0"] {
            let p = write("batch.yaml", &format!("liayn_train:\n  ros__parameters:\n    batch_size: {v}\n"));
            let e = TrainConfig::from_file(&p).unwrap_err().to_string();
            assert!(e.contains("batch_size") && e.contains("must be >= 1"), "{e}");
        }
        // No env-step budget and no wall clock: a run that never ends is refused.
        let p = write(
            "forever.yaml",
            "liayn_train:\n  ros__parameters:\n    total_env_steps: 0\n    wall_clock_hours: 0.0\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("total_env_steps") && e.contains("never end"), "{e}");
        // The behaviour-cloning term: a weight >= 0, and demonstrations to clone.
        for (v, mode, says) in [("-0.5", "imitation", "must be >= 0"), ("0.4", "task_reward", "mode: imitation")] {
            let p = write("bcw.yaml", &format!("liayn_train:\n  ros__parameters:\n    mode: {mode}\n    demos: {{path: bags/idp_expert}}\n    actor: {{bc_weight: {v}}}\n"));
            let e = TrainConfig::from_file(&p).unwrap_err().to_string();
            assert!(e.contains("actor.bc_weight") && e.contains(says), "{e}");
        }
        let p = write("other.yaml", "sim:\n  ros__parameters:\n    seed: 1\n");
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("liayn_train") && e.contains("other.yaml"), "{e}");
    }

    #[test]
    fn purple_needs_the_forward_model_and_names_both_keys() {
        let p = write(
            "purple.yaml",
            "liayn_train:\n  ros__parameters:\n    demos: {path: x}\n    purple: {enabled: true}\n    forward_model: {enabled: false}\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            e.contains("purple.enabled")
                && e.contains("forward_model.enabled")
                && e.contains("purple.yaml"),
            "{e}"
        );
        let p = write(
            "purple_td3.yaml",
            "liayn_train:\n  ros__parameters:\n    mode: task_reward\n    purple: {enabled: true}\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(
            e.contains("purple.enabled") && e.contains("imitation"),
            "{e}"
        );
        let p = write(
            "purple_ok.yaml",
            "liayn_train:\n  ros__parameters:\n    demos: {path: x}\n    purple: {enabled: true, tau: 7.0, kappa: per_batch}\n    diagnostics: {jacobian: sum_proxy}\n",
        );
        let c = TrainConfig::from_file(&p).unwrap();
        assert!(c.uses_purple());
        assert_eq!(
            c.purple_config(),
            PurpleConfig {
                tau: 7.0,
                ..PurpleConfig::reference()
            }
        );
        let p = write(
            "kappa.yaml",
            "liayn_train:\n  ros__parameters:\n    purple: {kappa: batch}\n",
        );
        let e = TrainConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("purple.kappa") && e.contains("per_pair"), "{e}");
        // Task-reward runs never train the forward model, whatever the switch says.
        assert!(!TrainConfig {
            mode: Mode::TaskReward,
            ..TrainConfig::default()
        }
        .uses_forward_model());
    }

    #[test]
    fn params_files_of_the_repo_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../params");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            if !(name.starts_with("sam_")
                || name.starts_with("td3_")
                || name.starts_with("purple_"))
            {
                continue;
            }
            // A robot's task file (tasks/robots/..., its URDF from example-robot-data) resolves
            // from the repository root, where the scripts run: it must be there, and the
            // rest of the file is checked against a built-in env (tests/python/test_robots.py
            // compiles the task itself).
            let text = std::fs::read_to_string(&path).unwrap();
            let task = text.lines().find_map(|l| l.trim().strip_prefix("env: ")).filter(|e| e.ends_with(".yaml"));
            let c = match task {
                Some(task) => {
                    assert!(dir.join("..").join(task).is_file(), "{name}: env {task} is not in the repository");
                    TrainConfig::from_ros_args(&RosArgs {
                        params_files: vec![path.clone()],
                        params: vec![liayn_ros::ros_args::ParamArg {
                            node: None,
                            name: "env".into(),
                            value: liayn_ros::params::ParamValue::String("Hopper".into()),
                        }],
                        ..RosArgs::default()
                    })
                }
                None => TrainConfig::from_file(&path),
            }
            .unwrap_or_else(|e| panic!("{name}: {e}"));
            if name.starts_with("td3_") {
                assert_eq!(c.mode, Mode::TaskReward, "{name}");
            } else {
                assert_eq!(c.mode, Mode::Imitation, "{name}");
            }
            assert_eq!(c.uses_purple(), name.starts_with("purple_"), "{name}");
            n += 1;
        }
        assert!(n >= 4, "only {n} training params files");
    }
}
