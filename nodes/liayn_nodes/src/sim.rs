//! The simulator node on any transport, for the composed graph's in-process bus
//! (`liayn graph --in-process`). The same [`Simulation`] as `liayn sim` and the same
//! topics (`step`, `joint_states`, `/clock` out; `action`, `reset` in), in lock-step with a
//! policy node: publish a step, apply the first action that answers it, publish the next.
//! A stale answer or a bad action is logged and dropped; an unanswered step is published
//! again after `resend_period` seconds. On DDS, [`crate::sim_node::run`] stays the node,
//! with the QoS profiles that ROS 2 tools match.

use std::time::{Duration, Instant};

use liayn_msgs::msg::{Action, EnvStep, Reset};
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_msgs::sensor_msgs::JointState;
use liayn_ros::shutdown::Shutdown;
use crate::sim_node::{log_resend, Policy, SimConfig, SimOutputs, SimSummary, Simulation};
use liayn_transport::{PublishError, Publisher, QosKind, Transport};

/// How often the loop looks at `reset` and the shutdown flag while it waits for an action.
const POLL: Duration = Duration::from_millis(50);

struct TransportOutputs {
    joint_states: Publisher<JointState>,
    clock: Option<Publisher<Clock>>,
    step: Publisher<EnvStep>,
}

impl SimOutputs for TransportOutputs {
    fn clock(&mut self, msg: Clock) {
        if let Some(clock) = &self.clock {
            // Monitoring: an events topic never waits, and a full queue drops its oldest.
            let _ = clock.publish(msg);
        }
    }

    fn joint_state(&mut self, msg: JointState) {
        let _ = self.joint_states.publish(msg);
    }

    fn step(&mut self, msg: EnvStep) -> crate::sim_node::Result<()> {
        self.step.publish(msg).map_err(|e: PublishError<EnvStep>| {
            liayn_ros::Error::Publish {
                topic: self.step.topic().to_owned(),
                reason: e.to_string(),
            }
            .into()
        })
    }
}

/// Runs the simulator in lock-step on `t` until its step or episode budget is spent or
/// `shutdown` is requested.
pub fn serve<T: Transport>(t: &mut T, config: SimConfig, shutdown: &Shutdown) -> anyhow::Result<SimSummary> {
    anyhow::ensure!(
        config.policy == Policy::None,
        "the simulator on a transport runs in lock-step (policy: none); `liayn sim --policy random` is the free-running node"
    );
    let mut sim = Simulation::new(config)?;
    let mut out = TransportOutputs {
        joint_states: t.publisher::<JointState>("joint_states", QosKind::Events)?,
        clock: if sim.config().publish_clock {
            Some(t.publisher::<Clock>("/clock", QosKind::Events)?)
        } else {
            None
        },
        step: t.publisher::<EnvStep>("step", QosKind::Events)?,
    };
    let mut actions = t.subscription::<Action>("action", QosKind::Events)?;
    let mut resets = t.subscription::<Reset>("reset", QosKind::Events)?;
    let action_topic = actions.topic().to_owned();
    tracing::info!(
        "{}: env {}, seed {}, lock-step: publishing {}, waiting for an agent on {action_topic}",
        crate::sim_node::NODE_NAME,
        sim.config().env,
        sim.config().seed,
        out.step.topic()
    );
    let wanted = sim.config().wait_for_subscribers.max(1);
    while out.step.subscription_count() < wanted {
        if shutdown.requested() {
            return Ok(sim.finish());
        }
        t.idle(Duration::from_millis(20));
    }
    let resend_period = Duration::from_secs_f64(sim.config().resend_period);
    sim.start_episode(&mut out)?;
    let mut answered = false;
    'run: while !sim.done() {
        let mut since = Instant::now();
        let mut published = since;
        let mut reported = false;
        let action = loop {
            if shutdown.requested() {
                break 'run;
            }
            loop {
                match resets.try_recv() {
                    Ok(Some(request)) => {
                        sim.reset(&mut out, &request)?;
                        since = Instant::now();
                        (published, reported) = (since, false);
                    }
                    Ok(None) => break,
                    Err(e) => tracing::error!("{}: {e}", resets.topic()),
                }
            }
            let msg = match actions.recv_timeout(POLL) {
                Ok(Some(msg)) => msg,
                Ok(None) => {
                    if !resend_period.is_zero() && since.elapsed() >= resend_period {
                        let p = sim.pending();
                        log_resend(answered, &action_topic, resend_period.as_secs_f64(),
                            published.elapsed().as_secs_f64(), (p.episode, p.step), &mut reported);
                        sim.resend(&mut out)?;
                        since = Instant::now();
                    }
                    continue;
                }
                Err(e) => {
                    tracing::error!("{action_topic}: {e}");
                    continue;
                }
            };
            match sim.answer(&msg) {
                Ok(()) => {
                    answered = true;
                    break msg.data;
                }
                Err(r) => sim.log_rejection(&r, &action_topic),
            }
        };
        if let Some(due) = sim.due() {
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        sim.apply(&mut out, action)?;
    }
    sim.report_progress(true);
    Ok(sim.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_ros::launch::NodeSetup;
    use liayn_ros::params::ParamValue;
    use liayn_ros::ros_args::RosArgs;
    use liayn_transport::{Bus, InProcess};

    fn sim_config(extra: &[(&'static str, ParamValue)]) -> (NodeSetup, SimConfig) {
        let mut flags = vec![("env", "test", ParamValue::String("InvertedDoublePendulum".into()))];
        flags.extend(extra.iter().map(|(k, v)| (*k, "test", v.clone())));
        let setup = NodeSetup::new(
            crate::sim_node::NODE_NAME,
            crate::sim_node::declarations(),
            RosArgs::default(),
            &flags,
        )
        .unwrap();
        let config = SimConfig::from_params(&setup.params).unwrap();
        (setup, config)
    }

    #[test]
    fn lock_step_on_the_bus_answers_each_step_drops_stale_and_bad_actions_and_resends() {
        let bus = Bus::new();
        let (setup, config) = sim_config(&[
            ("max_episodes", ParamValue::Integer(1)),
            ("resend_period", ParamValue::Double(0.2)),
        ]);
        let mut t = InProcess::for_setup(bus.clone(), &setup);
        let shutdown = setup.shutdown.clone();
        let sim = std::thread::spawn(move || serve(&mut t, config, &shutdown));

        let (agent_setup, _) = sim_config(&[]);
        let mut agent = InProcess::for_setup(bus, &agent_setup);
        let mut steps = agent.subscription::<EnvStep>("step", QosKind::Events).unwrap();
        let actions = agent.publisher::<Action>("action", QosKind::Events).unwrap();
        let next = |steps: &mut liayn_transport::Subscription<EnvStep>| loop {
            if let Some(s) = steps.recv_timeout(Duration::from_secs(5)).unwrap() {
                break s;
            }
            panic!("no step within 5 s");
        };
        let first = next(&mut steps);
        assert_eq!((first.episode, first.step), (0, 0));
        // Unanswered: the same step comes again.
        let again = next(&mut steps);
        assert_eq!(again, first);
        let answer = |step: &EnvStep, data: Vec<f64>| Action {
            episode: step.episode,
            step: step.step,
            data,
            ..Action::default()
        };
        actions.publish(answer(&EnvStep { step: 7, ..first.clone() }, vec![0.0])).unwrap();
        actions.publish(answer(&first, vec![f64::NAN])).unwrap();
        actions.publish(answer(&first, vec![0.0, 0.0])).unwrap();
        let mut step = first;
        let mut seen = 1;
        loop {
            actions.publish(answer(&step, vec![1.0])).unwrap();
            // Re-sends of the step just answered are skipped, not answered twice.
            let next_step = loop {
                let s = next(&mut steps);
                if s != step {
                    break s;
                }
            };
            assert_eq!(next_step.step, step.step + 1);
            step = next_step;
            seen += 1;
            if step.is_last() {
                break;
            }
        }
        let summary = sim.join().unwrap().unwrap();
        assert_eq!(summary.episodes, 1);
        assert_eq!(summary.steps + 1, seen);
        assert_eq!((summary.foreign_actions, summary.stale_actions), (1, 0));
        assert_eq!(summary.rejected_actions, 2);
        assert!(summary.published >= seen + 1, "{summary:?}");
    }
}
