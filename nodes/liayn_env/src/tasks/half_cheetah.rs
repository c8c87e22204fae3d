//! HalfCheetah (Gym v3 semantics): run forward as fast as possible; it never fails.
//!
//! - **Observation (17):** `qpos[1..]` (height, pitch, six joint angles) then all nine
//!   velocities, unclipped.
//! - **Action (6):** back thigh, shin, foot, front thigh, shin, foot in [-1, 1]
//!   (gears 120, 90, 60, 120, 60, 30).
//! - **Reward:** `forward - control`: `forward = Δx / dt` of the root slide,
//!   `control = 0.1 · Σ a²`. No healthy bonus.
//! - **Terminated:** never; every episode ends by the time limit.
//! - **Reset:** `qpos0 + U(-0.1, 0.1)`, `qvel = 0.1 · N(0, 1)`.
//! - **Time:** 10 ms Euler steps, frame skip 5 (50 ms), horizon 1000.

use crate::sim::{scaled_normal, sum_of_squares, uniform_around, Data, EnvRng, Outcome, Task};
use crate::{EnvSpec, RewardTerms};

pub(crate) const SPEC: EnvSpec = EnvSpec {
    name: "HalfCheetah",
    obs_dim: 17,
    act_dim: 6,
    horizon: 1000,
    frame_skip: 5,
    timestep: 0.01,
};

const XML: &str = include_str!("../../assets/half_cheetah.xml");

const FORWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 0.1;
const RESET_NOISE: f64 = 0.1;

pub(crate) struct HalfCheetah;

impl Task for HalfCheetah {
    fn spec(&self) -> &'static EnvSpec {
        &SPEC
    }

    fn xml(&self) -> &str {
        XML
    }

    fn initial_state(&self, qpos0: &[f64], nv: usize, rng: &mut EnvRng) -> (Vec<f64>, Vec<f64>) {
        let qpos = uniform_around(qpos0, RESET_NOISE, rng);
        let qvel = scaled_normal(nv, RESET_NOISE, rng);
        (qpos, qvel)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        obs.extend_from_slice(&data.qpos()[1..]);
        obs.extend_from_slice(data.qvel());
    }

    fn before_step(&self, data: &Data) -> [f64; 2] {
        [data.qpos()[0], 0.0]
    }

    fn outcome(&self, data: &Data, before: [f64; 2], action: &[f64], dt: f64) -> Outcome {
        let forward = FORWARD_WEIGHT * ((data.qpos()[0] - before[0]) / dt);
        let control_cost = CTRL_COST_WEIGHT * sum_of_squares(action);
        Outcome {
            reward: forward - control_cost,
            terms: RewardTerms {
                forward,
                control_cost,
                ..RewardTerms::default()
            },
            terminated: false,
        }
    }
}
