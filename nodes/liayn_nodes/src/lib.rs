//! The liayn node suite: nodes thin over liayn_core, written once against
//! [`liayn_transport::Transport`] so that they run as separate processes on DDS or
//! composed in one process.
//!
//! | module | what |
//! |---|---|
//! | [`batch`] | `TransitionBatch` to and from the replay's rows |
//! | [`control_loop`] | the real-time loop on a robot's joint states: the watchdog, the safety layer, timing diagnostics; its brain a policy or a learner |
//! | [`network_weights`] | a network's parameters as a weights message's tensors, and back |
//! | [`diagnostics`] | `/diagnostics/lipschitz`, `/diagnostics`, `/eval` after each evaluation, and a bag of them |
//! | [`discriminator_node`] | the discriminator trainer: D steps on its replays and the demonstrations, D weights out |
//! | [`evaluator_node`] | the evaluator: the clean actor of `/weights/actor`, the trainer's protocol, `/eval/evaluator` out |
//! | [`explorer`] | acting with parameter + OU noise, away from the env (pure) |
//! | [`feed`] | transitions into a trainer's replays, and Algorithm 1's schedule over the workers |
//! | [`learner_node`] | SAM's learners fed by the policy nodes' transitions, actor weights out |
//! | [`trainer_node`] | the loop every trainer node shares (learner, discriminator, policy trainer), generic over its role |
//! | [`policy_trainer_node`] | the policy trainer: actor steps against the critic trainer's critic, actor and actor target out |
//! | [`deploy_node`] | a trained policy as a controller on the control loop |
//! | [`robot_node`] | a learning rollout worker on the control loop: SAM on the robot, in real time |
//! | [`reset_routine`] | the robot worker's move home at a bounded speed (`reset: routine`), pure |
//! | [`policy_node`] | the policy node: lock-step with a simulator, transitions out, actor in |
//! | [`sim_node`] | the MuJoCo simulator node, lock-step or free-running, on any transport |
//! | [`random_agent`] | a node answering each step with a uniform random action |

pub mod batch;
pub mod control_loop;
pub mod diagnostics;
pub mod discriminator_node;
pub mod evaluator_node;
pub mod explorer;
pub mod feed;
pub mod learner_node;
pub mod network_weights;
pub mod deploy_node;
pub mod policy_node;
pub mod policy_trainer_node;
pub mod random_agent;
pub mod reset_routine;
pub mod robot_node;
pub mod sim_node;
pub mod trainer_node;

/// Runs a node's loop `serve` (written against [`liayn_transport::Transport`]) on a DDS
/// participant of `setup`: the start-up line `<node> on <name> (domain <id>): <what>`, the
/// loop, then the node leaves the graph (its endpoints dropped by `serve`, then the node,
/// then the participant).
pub fn on_dds<R>(
    setup: &liayn_ros::launch::NodeSetup,
    node: &str,
    what: &str,
    serve: impl FnOnce(&mut liayn_transport::Dds) -> anyhow::Result<R>,
) -> anyhow::Result<R> {
    let (context, participant) = setup.create_node()?;
    let mut transport = liayn_transport::Dds::new(participant)?;
    tracing::info!(
        "{node} on {} (domain {}): {what}",
        transport.fully_qualified_name(),
        context.domain_id()
    );
    let result = serve(&mut transport);
    transport.finish();
    drop(context);
    result
}
