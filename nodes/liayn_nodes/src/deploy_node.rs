//! The deploy node: a trained policy as a controller, at the task's control rate, on the
//! real-time loop of [`crate::control_loop`] (its topics, its fail-safe behaviour, its
//! diagnostics and its safety layer are described there).
//!
//! The brain is the clean actor of the policy: no noise, nothing learnt. The policy is an
//! exported policy (`liayn export-policy`) or a checkpoint, refused unless it was made for
//! the task (sizes that disagree always; another task of the same sizes unless `force`).

use liayn_ros::launch::NodeSetup;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_train::policy::Policy;

use crate::control_loop::{self, Brain, ControlConfig, ControlSummary, Held, Observed};

pub const NODE_NAME: &str = "deploy";

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend(control_loop::declarations());
    d.extend([
        ParamDecl::new(
            "policy",
            ParamValue::String(String::new()),
            "the policy: an exported policy (policy.safetensors or its folder) or a checkpoint",
        ),
        ParamDecl::new(
            "force",
            ParamValue::Bool(false),
            "run a policy trained for another task of the same sizes (with a WARN)",
        ),
    ]);
    d
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct DeployConfig {
    pub control: ControlConfig,
    pub policy: String,
    pub force: bool,
}

impl DeployConfig {
    pub fn from_params(p: &Params) -> Result<DeployConfig, ParamError> {
        let control = ControlConfig::from_params(p)?;
        if p.get_str("policy").is_empty() {
            return Err(p.invalid("policy", "give the policy to deploy (`liayn export-policy` writes one)"));
        }
        Ok(DeployConfig {
            control,
            policy: p.get_str("policy").to_string(),
            force: p.get_bool("force"),
        })
    }
}

/// The policy, as the loop's brain.
struct PolicyBrain {
    policy: Policy,
    path: String,
}

impl Brain for PolicyBrain {
    fn describe(&self) -> String {
        format!("policy {}", self.path)
    }

    fn act(&mut self, state: &Observed<'_>) -> anyhow::Result<Result<Vec<f64>, Held>> {
        match self.policy.act(state.obs) {
            Ok(action) => Ok(Ok(action)),
            // A NaN in the observation reaches here as an error of the policy: refuse the
            // state (the loop holds the safe command), do not stop.
            Err(e) => Ok(Err(Held::warn(format!("the policy failed: {e}")))),
        }
    }
}

pub fn run(setup: NodeSetup) -> anyhow::Result<ControlSummary> {
    let config = DeployConfig::from_params(&setup.params)?;
    let policy = Policy::load(std::path::Path::new(&config.policy))?;
    if let Some(what) = policy
        .mismatch_with(&config.policy, config.control.task.spec())
        .map_err(anyhow::Error::msg)?
    {
        anyhow::ensure!(config.force, "{what}; refused (`-p force:=true` or --force runs it anyway)");
        tracing::warn!("{what}; running it because of force");
    }
    let mut brain = PolicyBrain {
        policy,
        path: config.policy.clone(),
    };
    let what = format!("{} policy {}", config.control.task.name(), config.policy);
    crate::on_dds(&setup, NODE_NAME, &what, |t| {
        control_loop::serve(t, &config.control, &mut brain, &setup.shutdown)
    })
}
