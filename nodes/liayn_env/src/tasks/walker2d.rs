//! Walker2d (Gym v3 semantics): walk forward on two legs in the sagittal plane.
//!
//! - **Observation (17):** `qpos[1..]` (height, pitch, six joint angles) then all nine
//!   velocities clipped to ±10.
//! - **Action (6):** right thigh, leg, foot, then left thigh, leg, foot, in [-1, 1] (gear 100).
//! - **Reward:** `forward + healthy - control`: `forward = Δx / dt` of the root slide,
//!   `healthy = 1` on every step, `control = 1e-3 · Σ a²`.
//! - **Terminated** unless the height is strictly inside (0.8, 2.0) m and the pitch
//!   strictly inside (-1, 1) rad.
//! - **Reset:** `qpos0 + U(-5e-3, 5e-3)`, `qvel = U(-5e-3, 5e-3)`.
//! - **Time:** 2 ms RK4 steps, frame skip 4 (8 ms), horizon 1000.

use crate::sim::{extend_clipped, sum_of_squares, uniform_around, uniform_zero_mean, Data, EnvRng, Outcome, Task};
use crate::{EnvSpec, RewardTerms};

pub(crate) const SPEC: EnvSpec = EnvSpec {
    name: "Walker2d",
    obs_dim: 17,
    act_dim: 6,
    horizon: 1000,
    frame_skip: 4,
    timestep: 0.002,
};

const XML: &str = include_str!("../../assets/walker2d.xml");

const FORWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 1e-3;
const HEALTHY_REWARD: f64 = 1.0;
/// Open interval for the torso height (m).
const HEALTHY_Z: (f64, f64) = (0.8, 2.0);
/// Open interval for the torso pitch (rad).
const HEALTHY_ANGLE: (f64, f64) = (-1.0, 1.0);
const RESET_NOISE: f64 = 5e-3;
const VEL_CLIP: f64 = 10.0;

pub(crate) struct Walker2d;

fn inside(value: f64, (lo, hi): (f64, f64)) -> bool {
    lo < value && value < hi
}

impl Task for Walker2d {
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
        let qpos = data.qpos();
        let forward = FORWARD_WEIGHT * ((qpos[0] - before[0]) / dt);
        let control_cost = CTRL_COST_WEIGHT * sum_of_squares(action);
        let healthy = inside(qpos[1], HEALTHY_Z) && inside(qpos[2], HEALTHY_ANGLE);
        Outcome {
            reward: (forward + HEALTHY_REWARD) - control_cost,
            terms: RewardTerms {
                forward,
                healthy: HEALTHY_REWARD,
                control_cost,
                ..RewardTerms::default()
            },
            terminated: !healthy,
        }
    }
}
