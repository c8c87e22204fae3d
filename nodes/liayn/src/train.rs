//! `liayn train`: the single-process trainer ([`liayn_train`]) as a node on the ROS 2
//! graph: it publishes its evaluations and Lipschitz diagnostics
//! ([`liayn_nodes::diagnostics`]: `/diagnostics/lipschitz`, `/diagnostics`, `/eval`) and
//! records them into `<run dir>/diagnostics/`; Ctrl-C stops it after the iteration in
//! progress with a checkpoint written (a second Ctrl-C exits at once). The node declares the
//! run's configuration as its parameters (`ros2 param get /liayn_train gamma`); `eval.every`,
//! `checkpoint.every_env_steps` and `paused` can be set while it trains and apply from the
//! next iteration.

use liayn_nodes::diagnostics::{DiagnosticsOut, DEFAULT_WARN_BELOW};
use liayn_ros::launch::NodeSetup;
use liayn_ros::node::LiveParams;
use liayn_ros::ros_args::RosArgs;
use liayn_ros::shutdown::Shutdown;
use liayn_train::cli::TrainArgs;
use liayn_train::config::TrainConfig;
use liayn_train::{EvalResult, LiveSettings, Observer, RunOptions, Trainer};
use liayn_transport::Dds;

/// The diagnostics out, the signal asking to stop, and the live parameters.
struct NodeObserver {
    diagnostics: DiagnosticsOut,
    shutdown: Shutdown,
    live: LiveParams,
}

impl Observer for NodeObserver {
    fn started(&mut self, trainer: &Trainer, opts: &RunOptions) {
        self.diagnostics.started(trainer, opts);
    }
    fn evaluated(&mut self, trainer: &Trainer, eval: &EvalResult) {
        self.diagnostics.evaluated(trainer, eval);
    }
    fn finished(&mut self, trainer: &Trainer) {
        self.diagnostics.finished(trainer);
    }
    fn should_stop(&self) -> bool {
        self.shutdown.requested()
    }
    fn adjust(&mut self, live: &mut LiveSettings) {
        self.live
            .apply(|name, value| liayn_train::config::apply_live_parameter(live, name, value));
    }
}

pub fn run(args: TrainArgs, ros: RosArgs) -> anyhow::Result<()> {
    if args.print_params {
        return Ok(liayn_train::cli::run(args, &ros)?);
    }
    // The `liayn_train:` blocks of the params files configure the training; the node takes
    // only names, remaps and logging from the ROS arguments.
    let node_ros = RosArgs {
        params: Vec::new(),
        params_files: Vec::new(),
        ..ros.clone()
    };
    // The node shows the run's configuration as its parameters: the saved one when
    // resuming, else the files' and -p's (checked for real by the trainer, which says
    // what is wrong).
    let shown = match &args.resume {
        Some(dir) => crate::graph::saved_config(dir).ok(),
        None => TrainConfig::from_ros_args_unchecked(&ros).ok(),
    }
    .unwrap_or_default();
    let values = shown.node_values();
    let setup = NodeSetup::new(
        liayn_train::config::NODE_NAME,
        liayn_train::config::node_declarations(true),
        node_ros,
        &values,
    )?;
    let (context, node) = setup.create_node()?;
    let live = node.live_parameters();
    let mut transport = Dds::new(node)?;
    let mut observer = NodeObserver {
        diagnostics: DiagnosticsOut::new(&mut transport, liayn_train::config::NODE_NAME, DEFAULT_WARN_BELOW)?,
        shutdown: setup.shutdown.clone(),
        live,
    };
    let result = liayn_train::cli::run_observed(args, &ros, &mut observer);
    drop(observer);
    transport.finish();
    drop(context);
    Ok(result?)
}
