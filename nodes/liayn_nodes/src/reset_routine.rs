//! The reset routine of `liayn robot` (`reset: routine`): a joint-space move of the driven
//! joints to a home pose at a bounded speed. It is the reset of a robot that cannot reset
//! itself and has no reset service, such as an arm on a forward position controller.
//!
//! Pure: the measured positions and velocities of the driven joints in (action order), the
//! command of each out, as the task's actuators take it.
//! - **Position interfaces:** a setpoint starts at the measured positions and moves toward
//!   home by at most `speed x period` per tick in every joint. The command is the setpoint,
//!   so the servos never chase a jump.
//! - **Velocity interfaces:** the command is a velocity toward the same setpoint, with a
//!   time constant of [`VELOCITY_TIME_CONSTANT`], within `speed`.
//! - **Effort interfaces** are refused. A torque move would need the robot's dynamics.
//!
//! The robot is home when the setpoint is there and every joint is within `tolerance`
//! (rad or m) of home and slower than `tolerance` per second.

use std::time::Duration;

use liayn_env::CommandInterface;

/// Velocity interfaces: seconds for the velocity command to close the gap to the setpoint.
pub const VELOCITY_TIME_CONSTANT: f64 = 0.25;

/// What the routine asks at a tick.
#[derive(Debug, Clone, PartialEq)]
pub enum RoutineStep {
    /// Send this command (one entry per driven joint, action order).
    Move(Vec<f64>),
    /// The robot is home and at rest: the next episode may begin.
    Home,
}

/// A move home at a bounded speed, begun again at each reset.
#[derive(Debug, Clone)]
pub struct ResetRoutine {
    home: Vec<f64>,
    /// Per tick.
    max_step: f64,
    speed: f64,
    tolerance: f64,
    interface: CommandInterface,
    setpoint: Option<Vec<f64>>,
}

impl ResetRoutine {
    /// The routine to `home` at `speed` (per second) with control period `period`, or why
    /// it cannot move such joints.
    pub fn new(
        home: Vec<f64>,
        speed: f64,
        tolerance: f64,
        period: Duration,
        interface: CommandInterface,
    ) -> Result<ResetRoutine, String> {
        if interface == CommandInterface::Effort {
            return Err(
                "reset: routine moves joints by position or velocity commands; this task's actuators \
                 take effort (use reset: service or operator)"
                    .into(),
            );
        }
        if !(speed.is_finite() && speed > 0.0) {
            return Err(format!("reset_speed must be > 0 (got {speed})"));
        }
        if !(tolerance.is_finite() && tolerance > 0.0) {
            return Err(format!("reset_tolerance must be > 0 (got {tolerance})"));
        }
        if let Some(i) = home.iter().position(|h| !h.is_finite()) {
            return Err(format!("the home pose's entry {i} is {}", home[i]));
        }
        Ok(ResetRoutine {
            home,
            max_step: speed * period.as_secs_f64(),
            speed,
            tolerance,
            interface,
            setpoint: None,
        })
    }

    pub fn home(&self) -> &[f64] {
        &self.home
    }

    /// Begins a move: the next [`step`](ResetRoutine::step) starts from where the joints are.
    pub fn start(&mut self) {
        self.setpoint = None;
    }

    /// How long the move from `measured` takes at the routine's speed.
    pub fn duration_from(&self, measured: &[f64]) -> Duration {
        let far = measured.iter().zip(&self.home).map(|(q, h)| (h - q).abs()).fold(0.0, f64::max);
        Duration::from_secs_f64(far / self.speed)
    }

    /// The command at this tick, from the driven joints' measured positions and velocities.
    pub fn step(&mut self, position: &[f64], velocity: &[f64]) -> RoutineStep {
        let setpoint = self.setpoint.get_or_insert_with(|| position.to_vec());
        for (s, &h) in setpoint.iter_mut().zip(&self.home) {
            *s += (h - *s).clamp(-self.max_step, self.max_step);
        }
        let arrived = *setpoint == self.home;
        let near = position.iter().zip(&self.home).all(|(q, h)| (q - h).abs() <= self.tolerance);
        let still = velocity.iter().all(|v| v.abs() <= self.tolerance);
        if arrived && near && still {
            return RoutineStep::Home;
        }
        RoutineStep::Move(match self.interface {
            CommandInterface::Velocity => setpoint
                .iter()
                .zip(position)
                .map(|(s, q)| ((s - q) / VELOCITY_TIME_CONSTANT).clamp(-self.speed, self.speed))
                .collect(),
            _ => setpoint.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_millis(20);

    /// Joints that follow their command with a first-order lag (a stiff position servo), or
    /// integrate a velocity command; the routine run until home. The commands it sent.
    fn run(routine: &mut ResetRoutine, start: &[f64], velocity_interface: bool) -> Vec<Vec<f64>> {
        let dt = PERIOD.as_secs_f64();
        let (mut q, mut v) = (start.to_vec(), vec![0.0; start.len()]);
        let mut sent = Vec::new();
        routine.start();
        for _ in 0..2000 {
            match routine.step(&q, &v) {
                RoutineStep::Home => return sent,
                RoutineStep::Move(c) => {
                    for i in 0..q.len() {
                        let next = if velocity_interface { q[i] + c[i] * dt } else { q[i] + 0.5 * (c[i] - q[i]) };
                        v[i] = (next - q[i]) / dt;
                        q[i] = next;
                    }
                    sent.push(c);
                }
            }
        }
        panic!("never home: at {q:?}");
    }

    #[test]
    fn a_position_move_goes_home_without_a_step_faster_than_its_speed() {
        let home = vec![0.0, -0.785, 1.571];
        let start = [1.0, 0.5, 1.571];
        let mut r = ResetRoutine::new(home.clone(), 0.5, 0.01, PERIOD, CommandInterface::Position).unwrap();
        assert!((r.duration_from(&start).as_secs_f64() - 1.285 / 0.5).abs() < 1e-6);
        let sent = run(&mut r, &start, false);
        // The farthest joint, 1.285 rad at 0.01 rad per tick: 129 ticks, and a few to settle.
        assert!((129..160).contains(&sent.len()), "{}", sent.len());
        // The first command is one step from where the joints were: no jump for the servos.
        assert!((sent[0][1] - (0.5 - 0.01)).abs() < 1e-12, "{:?}", sent[0]);
        let mut previous = start.to_vec();
        for c in &sent {
            for (a, b) in c.iter().zip(&previous) {
                assert!((a - b).abs() <= 0.01 + 1e-12, "{c:?} after {previous:?}");
            }
            previous = c.clone();
        }
        assert_eq!(sent.last().unwrap(), &home);
        // Begun again, from home: home at once.
        r.start();
        assert_eq!(r.step(&home, &[0.0; 3]), RoutineStep::Home);
    }

    #[test]
    fn a_joint_still_moving_is_not_home() {
        let mut r = ResetRoutine::new(vec![0.0], 1.0, 0.05, PERIOD, CommandInterface::Position).unwrap();
        r.start();
        assert_eq!(r.step(&[0.0], &[0.2]), RoutineStep::Move(vec![0.0]));
        assert_eq!(r.step(&[0.04], &[0.0]), RoutineStep::Home);
        // Outside the tolerance at rest (a servo that sags under gravity): it waits.
        r.start();
        match r.step(&[0.06], &[0.0]) {
            RoutineStep::Move(c) => assert!((c[0] - 0.04).abs() < 1e-12, "{c:?}"),
            RoutineStep::Home => panic!("home while 0.06 away"),
        }
    }

    #[test]
    fn a_velocity_move_goes_home_within_its_speed() {
        let home = vec![0.3, -0.2];
        let mut r = ResetRoutine::new(home.clone(), 0.4, 0.01, PERIOD, CommandInterface::Velocity).unwrap();
        let sent = run(&mut r, &[-0.5, 0.6], true);
        assert!(sent.iter().flatten().all(|v| v.abs() <= 0.4), "{sent:?}");
        assert!(sent.len() > (0.8 / 0.4 / PERIOD.as_secs_f64()) as usize, "{}", sent.len());
    }

    #[test]
    fn what_it_cannot_move_is_refused() {
        let e = ResetRoutine::new(vec![0.0], 0.5, 0.05, PERIOD, CommandInterface::Effort).unwrap_err();
        assert!(e.contains("take effort"), "{e}");
        assert!(ResetRoutine::new(vec![0.0], 0.0, 0.05, PERIOD, CommandInterface::Position)
            .unwrap_err()
            .contains("reset_speed"));
        assert!(ResetRoutine::new(vec![f64::NAN], 0.5, 0.05, PERIOD, CommandInterface::Position)
            .unwrap_err()
            .contains("entry 0"));
    }
}
