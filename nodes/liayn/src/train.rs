//! `liayn train`: the single-process trainer ([`liayn_train`]) as a node on the ROS 2
//! graph: it publishes its evaluations and Lipschitz diagnostics
//! ([`liayn_nodes::diagnostics`]: `/diagnostics/lipschitz`, `/diagnostics`, `/eval`) and
//! records them into `<run dir>/diagnostics/`; Ctrl-C stops it after the iteration in
//! progress with a checkpoint written (a second Ctrl-C exits at once).

use liayn_nodes::diagnostics::{DiagnosticsOut, DEFAULT_WARN_BELOW};
use liayn_ros::launch::NodeSetup;
use liayn_ros::ros_args::RosArgs;
use liayn_ros::shutdown::Shutdown;
use liayn_train::cli::TrainArgs;
use liayn_train::{EvalResult, Observer, RunOptions, Trainer};
use liayn_transport::Dds;

/// The diagnostics out, and the signal asking to stop.
struct NodeObserver {
    diagnostics: DiagnosticsOut,
    shutdown: Shutdown,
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
    let setup = NodeSetup::new(
        liayn_train::config::NODE_NAME,
        liayn_ros::params::common_decls(),
        node_ros,
        &[],
    )?;
    let (context, node) = setup.create_node()?;
    let mut transport = Dds::new(node)?;
    let mut observer = NodeObserver {
        diagnostics: DiagnosticsOut::new(&mut transport, liayn_train::config::NODE_NAME, DEFAULT_WARN_BELOW)?,
        shutdown: setup.shutdown.clone(),
    };
    let result = liayn_train::cli::run_observed(args, &ros, &mut observer);
    drop(observer);
    transport.finish();
    drop(context);
    Ok(result?)
}
