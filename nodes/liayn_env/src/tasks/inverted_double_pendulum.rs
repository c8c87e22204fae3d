//! InvertedDoublePendulum (Gym v2 semantics): keep a two-link pole upright on a cart.
//!
//! - **Observation (11):** cart position `x`; `sin` then `cos` of the two hinge angles;
//!   the three velocities clipped to ±10; the three generalised constraint forces
//!   (`qfrc_constraint`, in practice the rail limit) clipped to ±10.
//! - **Action (1):** cart force command in [-1, 1] (gear 500 N).
//! - **Reward:** `10 - (0.01 x_tip² + (z_tip - 2)²) - (1e-3 ω₁² + 5e-3 ω₂²)` with the tip site
//!   position (world frame) and the two hinge rates after the step. Reported as
//!   `healthy = 10` and `balance_cost` = both penalties; there is no control cost.
//! - **Terminated:** the tip is at or below 1 m (`z_tip <= 1`).
//! - **Reset:** `qpos0 + U(-0.1, 0.1)` per coordinate, `qvel = 0.1 · N(0, 1)`.
//! - **Time:** 10 ms RK4 steps, frame skip 5, horizon 1000.

use crate::sim::{extend_clipped, scaled_normal, uniform_around, Data, EnvRng, Outcome, Task};
use crate::{EnvSpec, RewardTerms};

pub(crate) const SPEC: EnvSpec = EnvSpec {
    name: "InvertedDoublePendulum",
    obs_dim: 11,
    act_dim: 1,
    horizon: 1000,
    frame_skip: 5,
    timestep: 0.01,
};

const XML: &str = include_str!("../../assets/inverted_double_pendulum.xml");

const ALIVE_BONUS: f64 = 10.0;
const QPOS_NOISE: f64 = 0.1;
const QVEL_NOISE: f64 = 0.1;
/// Velocities and constraint forces are clipped to this magnitude in the observation.
const OBS_CLIP: f64 = 10.0;
/// The episode fails once the tip's height is at most this (metres).
const MIN_TIP_HEIGHT: f64 = 1.0;

pub(crate) struct InvertedDoublePendulum;

impl Task for InvertedDoublePendulum {
    fn spec(&self) -> &'static EnvSpec {
        &SPEC
    }

    fn xml(&self) -> &str {
        XML
    }

    fn initial_state(&self, qpos0: &[f64], nv: usize, rng: &mut EnvRng) -> (Vec<f64>, Vec<f64>) {
        let qpos = uniform_around(qpos0, QPOS_NOISE, rng);
        let qvel = scaled_normal(nv, QVEL_NOISE, rng);
        (qpos, qvel)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        let qpos = data.qpos();
        obs.push(qpos[0]);
        obs.extend(qpos[1..].iter().map(|a| a.sin()));
        obs.extend(qpos[1..].iter().map(|a| a.cos()));
        extend_clipped(obs, data.qvel(), -OBS_CLIP, OBS_CLIP);
        extend_clipped(obs, data.qfrc_constraint(), -OBS_CLIP, OBS_CLIP);
    }

    fn before_step(&self, _data: &Data) -> [f64; 2] {
        [0.0, 0.0]
    }

    fn outcome(&self, data: &Data, _before: [f64; 2], _action: &[f64], _dt: f64) -> Outcome {
        // The only site is the tip of the second pole.
        let [x, _, z] = data.site_xpos()[0];
        let distance_penalty = 0.01 * x * x + (z - 2.0) * (z - 2.0);
        let (w1, w2) = (data.qvel()[1], data.qvel()[2]);
        let velocity_penalty = 1e-3 * w1 * w1 + 5e-3 * w2 * w2;
        Outcome {
            reward: ALIVE_BONUS - distance_penalty - velocity_penalty,
            terms: RewardTerms {
                healthy: ALIVE_BONUS,
                balance_cost: distance_penalty + velocity_penalty,
                ..RewardTerms::default()
            },
            terminated: z <= MIN_TIP_HEIGHT,
        }
    }
}
