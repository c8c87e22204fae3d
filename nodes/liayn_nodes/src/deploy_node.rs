//! The deploy node: a trained policy as a controller, at the task's control rate.
//!
//! | topic | type | |
//! |---|---|---|
//! | `joint_states` | `sensor_msgs/JointState` | in: the robot's (or `liayn sim`'s) joint states |
//! | `commands` | `std_msgs/Float64MultiArray` or `trajectory_msgs/JointTrajectory` | out, every tick |
//! | `/diagnostics` | `diagnostic_msgs/DiagnosticArray` | out: the loop's period, jitter, latency, watchdog |
//!
//! On a wall-clock timer at the task's control period it takes the newest joint state,
//! computes the task's observation from it (joints matched by name,
//! [`liayn_env::Env::observe_joint_state`]), runs the clean actor, and publishes the action
//! as the command of each actuator's joint, in `command_joints` order: what a ros2_control
//! forward command controller (`<controller>/commands`) or a joint trajectory controller
//! takes. Remap `commands` to the controller's topic.
//!
//! **Watchdog.** When no joint state is newer than `state_timeout`, the node publishes a
//! safe command instead (zeros for effort and velocity interfaces; for a position
//! interface, the last measured positions, or nothing before the first state) and raises a
//! WARN status on `/diagnostics` at once, and an OK one when states come back.
//!
//! **Diagnostics**, every `diagnostics_period` s and at each watchdog change: the tick
//! period (mean), its jitter (standard deviation and worst deviation from the control
//! period), the state-to-command latency (from the joint state's source timestamp, stamped
//! by its publisher, to the command's publication: the wait for the tick plus the compute)
//! and the age of the newest state.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use liayn_env::{CommandInterface, CommandLayout, Env, JointStateMap};
use liayn_msgs::builtin_interfaces::{Duration as RosDuration, Time};
use liayn_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use liayn_msgs::sensor_msgs::JointState;
use liayn_msgs::std_msgs::{Float64MultiArray, Header};
use liayn_msgs::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::qos;
use liayn_train::policy::Policy;

pub const NODE_NAME: &str = "deploy";

/// `DiagnosticStatus` levels.
const OK: u8 = 0;
const WARN: u8 = 1;

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend([
        ParamDecl::new(
            "env",
            ParamValue::String("Hopper".into()),
            "the task: a built-in env or a task file",
        ),
        ParamDecl::new(
            "policy",
            ParamValue::String(String::new()),
            "the policy: an exported policy (policy.safetensors or its folder) or a checkpoint",
        ),
        ParamDecl::new(
            "command_type",
            ParamValue::String("float64_multi_array".into()),
            "float64_multi_array (forward command controllers) or joint_trajectory",
        ),
        ParamDecl::new(
            "command_joints",
            ParamValue::StringArray(Vec::new()),
            "the joints of the command's entries, in order (the controller's `joints`); empty: the \
             joints of the task's actuators, in action order",
        ),
        ParamDecl::new(
            "control_rate",
            ParamValue::Double(0.0),
            "ticks per second; 0: the task's control rate (1 / (frame_skip x timestep))",
        ),
        ParamDecl::new(
            "state_timeout",
            ParamValue::Double(0.1),
            "seconds without a newer joint state before the watchdog holds the safe command",
        ),
        ParamDecl::new(
            "diagnostics_period",
            ParamValue::Double(1.0),
            "seconds between /diagnostics statuses",
        ),
        ParamDecl::new(
            "max_commands",
            ParamValue::Integer(0),
            "stop after this many ticks (0: no limit)",
        ),
    ]);
    d
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandType {
    Float64MultiArray,
    JointTrajectory,
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct DeployConfig {
    pub env: String,
    pub policy: String,
    pub command_type: CommandType,
    pub command_joints: Vec<String>,
    pub period: Duration,
    pub state_timeout: Duration,
    pub diagnostics_period: Duration,
    pub max_commands: u64,
}

impl DeployConfig {
    pub fn from_params(p: &Params) -> Result<DeployConfig, ParamError> {
        let spec = liayn_env::spec(p.get_str("env")).map_err(|e| p.invalid("env", e.to_string()))?;
        let positive = |key: &str| {
            let x = p.get_f64(key);
            if x.is_finite() && x > 0.0 {
                Ok(Duration::from_secs_f64(x))
            } else {
                Err(p.invalid(key, "must be a number of seconds > 0"))
            }
        };
        let rate = p.get_f64("control_rate");
        let period = match rate {
            0.0 => Duration::from_secs_f64(spec.dt()),
            r if r.is_finite() && r > 0.0 => Duration::from_secs_f64(1.0 / r),
            _ => return Err(p.invalid("control_rate", "must be > 0, or 0 for the task's rate")),
        };
        if p.get_str("policy").is_empty() {
            return Err(p.invalid("policy", "give the policy to deploy (`liayn export-policy` writes one)"));
        }
        Ok(DeployConfig {
            env: p.get_str("env").to_string(),
            policy: p.get_str("policy").to_string(),
            command_type: match p.get_str("command_type") {
                "float64_multi_array" => CommandType::Float64MultiArray,
                "joint_trajectory" => CommandType::JointTrajectory,
                _ => return Err(p.invalid("command_type", "must be float64_multi_array or joint_trajectory")),
            },
            command_joints: p.get_strings("command_joints").to_vec(),
            period,
            state_timeout: positive("state_timeout")?,
            diagnostics_period: positive("diagnostics_period")?,
            max_commands: p.get_u64("max_commands")?,
        })
    }
}

/// Running statistics of one quantity, in seconds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stat {
    n: u64,
    sum: f64,
    sum_sq: f64,
    max: f64,
}

impl Stat {
    pub fn add(&mut self, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_sq += x * x;
        self.max = self.max.max(x);
    }
    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n as f64
        }
    }
    pub fn std(&self) -> f64 {
        if self.n < 2 {
            return f64::NAN;
        }
        let m = self.mean();
        (self.sum_sq / self.n as f64 - m * m).max(0.0).sqrt()
    }
    pub fn max(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.max
        }
    }
    pub fn count(&self) -> u64 {
        self.n
    }
}

/// The loop's timing, over the whole run and over the current diagnostics window.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    pub interval: Stat,
    /// |interval - period|.
    pub deviation: Stat,
    pub latency: Stat,
    pub compute: Stat,
    pub stale_ticks: u64,
    pub commands: u64,
}

impl LoopStats {
    fn ms(x: f64) -> String {
        format!("{:.3}", x * 1e3)
    }

    /// The status line of `/diagnostics`.
    pub fn status(&self, name: &str, period: Duration, stale: Option<f64>) -> DiagnosticStatus {
        let (level, message) = match stale {
            Some(age) => (
                WARN,
                format!("joint states stale ({:.0} ms old): holding the safe command", age * 1e3),
            ),
            None => (OK, format!("controlling at {:.1} Hz", 1.0 / period.as_secs_f64())),
        };
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        DiagnosticStatus {
            level,
            name: name.to_string(),
            message,
            hardware_id: String::new(),
            values: vec![
                kv("period_target_ms", Self::ms(period.as_secs_f64())),
                kv("period_mean_ms", Self::ms(self.interval.mean())),
                kv("jitter_std_ms", Self::ms(self.interval.std())),
                kv("jitter_max_ms", Self::ms(self.deviation.max())),
                kv("latency_mean_ms", Self::ms(self.latency.mean())),
                kv("latency_max_ms", Self::ms(self.latency.max())),
                kv("compute_mean_ms", Self::ms(self.compute.mean())),
                kv("commands", self.commands.to_string()),
                kv("stale_ticks", self.stale_ticks.to_string()),
            ],
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Default)]
pub struct DeploySummary {
    pub stats: LoopStats,
    pub seconds: f64,
}

impl DeploySummary {
    pub fn line(&self) -> String {
        let s = &self.stats;
        format!(
            "summary: commands={} stale_ticks={} seconds={:.3} period_mean_ms={:.3} jitter_std_ms={:.3} \
             jitter_max_ms={:.3} latency_mean_ms={:.3} latency_max_ms={:.3} compute_mean_ms={:.3}",
            s.commands,
            s.stale_ticks,
            self.seconds,
            s.interval.mean() * 1e3,
            s.interval.std() * 1e3,
            s.deviation.max() * 1e3,
            s.latency.mean() * 1e3,
            s.latency.max() * 1e3,
            s.compute.mean() * 1e3
        )
    }
}

fn wall_nanos() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// The newest joint state and when its publisher stamped it (wall-clock ns).
struct Latest {
    msg: JointState,
    stamped_ns: i64,
}

pub fn run(setup: NodeSetup) -> anyhow::Result<DeploySummary> {
    let config = DeployConfig::from_params(&setup.params)?;
    let mut env = Env::new(&config.env, 0)?;
    let policy = Policy::load(std::path::Path::new(&config.policy))?;
    let spec = *env.spec();
    let policy_spec = liayn_env::spec(&policy.env)?;
    if (policy_spec.obs_dim, policy_spec.act_dim) != (spec.obs_dim, spec.act_dim) {
        anyhow::bail!(
            "the policy {} is for {} ({} observations, {} actions), the task {} has {} and {}",
            config.policy,
            policy_spec.name,
            policy_spec.obs_dim,
            policy_spec.act_dim,
            spec.name,
            spec.obs_dim,
            spec.act_dim
        );
    }
    let layout = CommandLayout::new(&env, &config.command_joints)
        .and_then(|l| match l.undriven().as_slice() {
            [] => Ok(l),
            undriven => Err(format!("no actuator of the task drives {}", undriven.join(", "))),
        })
        .map_err(|problem| setup.params.invalid("command_joints", problem))?;
    let interface = liayn_env::task_file_info(&config.env)?.map_or(CommandInterface::Effort, |i| i.command_interface);

    let (context, mut node) = setup.create_node()?;
    let (states, states_topic) = node.subscription::<JointState>("joint_states", qos::state_stream())?;
    let (f64_out, traj_out, commands_topic) = match config.command_type {
        CommandType::Float64MultiArray => {
            let (p, t) = node.publisher::<Float64MultiArray>("commands", qos::state_stream())?;
            (Some(p), None, t)
        }
        CommandType::JointTrajectory => {
            let (p, t) = node.publisher::<JointTrajectory>("commands", qos::state_stream())?;
            (None, Some(p), t)
        }
    };
    let (diagnostics, _) =
        node.publisher::<DiagnosticArray>("/diagnostics", liayn_transport::qos::QosKind::Events.profile())?;
    let status_name = format!("{}: control loop", node.fully_qualified_name());
    tracing::info!(
        "{} on {} (domain {}): {} policy {} at {:.1} Hz, {} -> {} ({}, {}: {})",
        NODE_NAME,
        node.fully_qualified_name(),
        context.domain_id(),
        spec.name,
        config.policy,
        1.0 / config.period.as_secs_f64(),
        states_topic,
        commands_topic,
        match config.command_type {
            CommandType::Float64MultiArray => "std_msgs/Float64MultiArray",
            CommandType::JointTrajectory => "trajectory_msgs/JointTrajectory",
        },
        interface.as_str(),
        layout.joints.join(", ")
    );
    let spinning = node.start_spinner()?;
    let shutdown = setup.shutdown.clone();
    let started = Instant::now();
    let mut stats = LoopStats::default();
    let result: anyhow::Result<()> = spinning.run(async {
        let mut ticker = tokio::time::interval(config.period);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut latest: Option<Latest> = None;
        let mut map: Option<(Vec<String>, JointStateMap)> = None;
        let mut last_tick: Option<Instant> = None;
        let mut last_positions: Option<Vec<f64>> = None;
        let mut was_stale: Option<bool> = None;
        let mut last_diagnostics = Instant::now();
        let mut window = LoopStats::default();
        while !shutdown.requested() && (config.max_commands == 0 || stats.commands < config.max_commands) {
            ticker.tick().await;
            let tick = Instant::now();
            if let Some(prev) = last_tick {
                let dt = tick.duration_since(prev).as_secs_f64();
                for s in [&mut stats, &mut window] {
                    s.interval.add(dt);
                    s.deviation.add((dt - config.period.as_secs_f64()).abs());
                }
            }
            last_tick = Some(tick);
            while let Ok(Some((msg, info))) = states.take() {
                let stamped_ns = info.source_timestamp().map_or_else(wall_nanos, |t| t.to_nanos());
                latest = Some(Latest { msg, stamped_ns });
            }
            let age = latest.as_ref().map(|l| (wall_nanos() - l.stamped_ns) as f64 * 1e-9);
            let stale = match age {
                Some(a) if a <= config.state_timeout.as_secs_f64() => None,
                Some(a) => Some(a),
                None => Some(f64::INFINITY),
            };
            let command: Option<Vec<f64>> = match (&stale, &latest) {
                (None, Some(l)) => {
                    if map.as_ref().is_none_or(|(names, _)| *names != l.msg.name) {
                        let m = env.joint_state_map(&l.msg.name, l.msg.velocity.len() == l.msg.name.len())?;
                        map = Some((l.msg.name.clone(), m));
                    }
                    let (_, m) = map.as_ref().expect("set above");
                    let obs = env.observe_joint_state(m, &l.msg.position, &l.msg.velocity)?;
                    let action = policy.act(&obs)?;
                    last_positions = Some(
                        layout
                            .joints
                            .iter()
                            .map(|j| {
                                l.msg
                                    .name
                                    .iter()
                                    .position(|n| n == j)
                                    .map_or(0.0, |i| l.msg.position[i])
                            })
                            .collect(),
                    );
                    Some(layout.command_of(&action))
                }
                _ => {
                    stats.stale_ticks += 1;
                    window.stale_ticks += 1;
                    match interface {
                        CommandInterface::Position => last_positions.clone(),
                        _ => Some(vec![0.0; layout.joints.len()]),
                    }
                }
            };
            if let Some(values) = command {
                if let Some(p) = &f64_out {
                    let _ = p.publish(Float64MultiArray {
                        data: values,
                        ..Default::default()
                    });
                } else if let Some(p) = &traj_out {
                    let point = JointTrajectoryPoint {
                        time_from_start: RosDuration::from_nanos(config.period.as_nanos() as i64),
                        ..point_of(interface, values)
                    };
                    let _ = p.publish(JointTrajectory {
                        header: Header::stamped(Time::from_nanos(wall_nanos())),
                        joint_names: layout.joints.clone(),
                        points: vec![point],
                    });
                }
                for s in [&mut stats, &mut window] {
                    s.commands += 1;
                    s.compute.add(tick.elapsed().as_secs_f64());
                    if let (None, Some(l)) = (&stale, &latest) {
                        s.latency.add((wall_nanos() - l.stamped_ns) as f64 * 1e-9);
                    }
                }
            }
            let changed = was_stale != Some(stale.is_some());
            if changed {
                match stale {
                    Some(a) if a.is_finite() => tracing::warn!(
                        "no joint state on {states_topic} for {:.0} ms: holding the safe command",
                        a * 1e3
                    ),
                    Some(_) => tracing::info!("waiting for joint states on {states_topic}"),
                    None => tracing::info!("joint states on {states_topic}: controlling"),
                }
            }
            if changed || last_diagnostics.elapsed() >= config.diagnostics_period {
                let status = window.status(&status_name, config.period, stale);
                let _ = diagnostics.publish(DiagnosticArray {
                    header: Header::stamped(Time::from_nanos(wall_nanos())),
                    status: vec![status],
                });
                window = LoopStats::default();
                last_diagnostics = Instant::now();
            }
            was_stale = Some(stale.is_some());
        }
        Ok(())
    });
    let summary = DeploySummary {
        stats,
        seconds: started.elapsed().as_secs_f64(),
    };
    drop((states, f64_out, traj_out, diagnostics));
    spinning.finish(node);
    drop(context);
    result.map(|()| summary)
}

fn point_of(interface: CommandInterface, values: Vec<f64>) -> JointTrajectoryPoint {
    match interface {
        CommandInterface::Position => JointTrajectoryPoint {
            positions: values,
            ..Default::default()
        },
        CommandInterface::Velocity => JointTrajectoryPoint {
            velocities: values,
            ..Default::default()
        },
        CommandInterface::Effort => JointTrajectoryPoint {
            effort: values,
            ..Default::default()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_statistics_and_the_watchdog_status() {
        let mut s = LoopStats::default();
        for dt in [0.010, 0.012, 0.008] {
            s.interval.add(dt);
            s.deviation.add((dt - 0.010f64).abs());
        }
        assert!((s.interval.mean() - 0.010).abs() < 1e-12);
        assert!((s.deviation.max() - 0.002).abs() < 1e-12);
        assert!((s.interval.std() - (8e-6f64 / 3.0).sqrt()).abs() < 1e-9);
        let ok = s.status("loop", Duration::from_millis(10), None);
        assert_eq!(ok.level, OK);
        assert!(ok.message.contains("100.0 Hz"));
        let warn = s.status("loop", Duration::from_millis(10), Some(0.25));
        assert_eq!(warn.level, WARN);
        assert!(warn.message.contains("250 ms"), "{}", warn.message);
        assert!(warn
            .values
            .iter()
            .any(|kv| kv.key == "jitter_max_ms" && kv.value == "2.000"));
    }
}
