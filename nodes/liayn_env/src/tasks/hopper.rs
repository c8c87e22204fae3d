//! Hopper (Gym v3 semantics): hop forward on one leg without falling.
//!
//! - **Observation (11):** `qpos[1..]` (height, pitch, three joint angles; the x position
//!   is left out) then all six velocities clipped to ±10.
//! - **Action (3):** thigh, leg and foot torque commands in [-1, 1] (gear 200).
//! - **Reward:** `forward + healthy - control`, with `forward = Δx / dt` of the root
//!   slide over the step, `healthy = 1` on every step (v3 pays it on the failing step
//!   too, because the episode ends there), `control = 1e-3 · Σ a²`.
//! - **Terminated** when unhealthy, that is unless all of: every entry of
//!   `(qpos, qvel)[2..]` lies strictly inside (-100, 100); height `> 0.7`;
//!   pitch strictly inside (-0.2, 0.2) rad.
//! - **Reset:** `qpos0 + U(-5e-3, 5e-3)`, `qvel = U(-5e-3, 5e-3)`.
//! - **Time:** 2 ms RK4 steps, frame skip 4 (8 ms per env step), horizon 1000.

use crate::sim::{extend_clipped, sum_of_squares, uniform_around, uniform_zero_mean, Data, EnvRng, Outcome, Task};
use crate::{EnvSpec, RewardTerms};

pub(crate) const SPEC: EnvSpec = EnvSpec {
    name: "Hopper",
    obs_dim: 11,
    act_dim: 3,
    horizon: 1000,
    frame_skip: 4,
    timestep: 0.002,
};

const XML: &str = include_str!("../../assets/hopper.xml");

const FORWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 1e-3;
const HEALTHY_REWARD: f64 = 1.0;
/// Open interval every state entry after the first two must stay in.
const HEALTHY_STATE: (f64, f64) = (-100.0, 100.0);
/// Open interval for the torso height (m); no upper bound.
const HEALTHY_Z: (f64, f64) = (0.7, f64::INFINITY);
/// Open interval for the torso pitch (rad).
const HEALTHY_ANGLE: (f64, f64) = (-0.2, 0.2);
const RESET_NOISE: f64 = 5e-3;
const VEL_CLIP: f64 = 10.0;

pub(crate) struct Hopper;

fn inside(value: f64, (lo, hi): (f64, f64)) -> bool {
    lo < value && value < hi
}

fn is_healthy(data: &Data) -> bool {
    let (qpos, qvel) = (data.qpos(), data.qvel());
    let state_ok = qpos[2..].iter().chain(qvel).all(|&s| inside(s, HEALTHY_STATE));
    state_ok && inside(qpos[1], HEALTHY_Z) && inside(qpos[2], HEALTHY_ANGLE)
}

impl Task for Hopper {
    fn spec(&self) -> &'static EnvSpec {
        &SPEC
    }

    fn xml(&self) -> &str {
        XML
    }

    fn initial_state(&self, qpos0: &[f64], nv: usize, rng: &mut EnvRng) -> (Vec<f64>, Vec<f64>) {
        let qpos = uniform_around(qpos0, RESET_NOISE, rng);
        let qvel = uniform_zero_mean(nv, RESET_NOISE, rng);
        (qpos, qvel)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        obs.extend_from_slice(&data.qpos()[1..]);
        extend_clipped(obs, data.qvel(), -VEL_CLIP, VEL_CLIP);
    }

    fn before_step(&self, data: &Data) -> [f64; 2] {
        [data.qpos()[0], 0.0]
    }

    fn outcome(&self, data: &Data, before: [f64; 2], action: &[f64], dt: f64) -> Outcome {
        let forward = FORWARD_WEIGHT * ((data.qpos()[0] - before[0]) / dt);
        let control_cost = CTRL_COST_WEIGHT * sum_of_squares(action);
        Outcome {
            reward: (forward + HEALTHY_REWARD) - control_cost,
            terms: RewardTerms {
                forward,
                healthy: HEALTHY_REWARD,
                control_cost,
                ..RewardTerms::default()
            },
            terminated: !is_healthy(data),
        }
    }
}
