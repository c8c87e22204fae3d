//! Ant (Gym v3 semantics): walk forward (+x) on four legs.
//!
//! - **Observation (111):** `qpos[2..]` (13: torso height, orientation quaternion, eight
//!   joint angles; x and y left out), `qvel` (14), then the external contact wrench of each
//!   of the 14 bodies, world body included (`cfrc_ext`, 14 × 6 = 84), clipped to [-1, 1].
//! - **Action (8):** hip and ankle torque commands in [-1, 1] (gear 150), ordered leg 4, 1, 2, 3.
//! - **Reward:** `(forward + healthy) - (control + contact)`: `forward = Δx / dt` of the
//!   torso body frame, `healthy = 1` on every step, `control = 0.5 · Σ a²`,
//!   `contact = 5e-4 · Σ clip(cfrc_ext, -1, 1)²`.
//! - **Terminated** unless the whole state `(qpos, qvel)` is finite and the torso height
//!   lies in [0.2, 1.0] m (closed interval).
//! - **Reset:** `qpos0 + U(-0.1, 0.1)` (quaternion entries too), `qvel = 0.1 · N(0, 1)`.
//! - **Time:** 10 ms RK4 steps, frame skip 5 (50 ms), horizon 1000.
//!
//! Gym v3 with mujoco-py ≥ 2.0 never ran `mj_rnePostConstraint`, so its `cfrc_ext` (and the
//! 84 observation entries and the contact cost built on it) were all zero. Like Gymnasium
//! we compute the contact forces after each step, which is what the v3 code meant.
//! `AntZeroContacts` is the paper-era variant: the same 111 entries, the 84 of the contact
//! forces and the contact cost zero, the dynamics unchanged.

use crate::sim::{
    scaled_normal, sum_of_squares, uniform_around, ContactForces, Data, EnvRng, Outcome, Task,
};
use crate::{EnvSpec, RewardTerms};

pub(crate) const SPEC: EnvSpec = EnvSpec {
    name: "Ant",
    obs_dim: 111,
    act_dim: 8,
    horizon: 1000,
    frame_skip: 5,
    timestep: 0.01,
};

/// The paper-era Ant: contact forces read zero (see the module docs).
pub(crate) const ZERO_CONTACTS_SPEC: EnvSpec = EnvSpec {
    name: "AntZeroContacts",
    ..SPEC
};

const XML: &str = include_str!("../../assets/ant.xml");

const CTRL_COST_WEIGHT: f64 = 0.5;
const CONTACT_COST_WEIGHT: f64 = 5e-4;
const HEALTHY_REWARD: f64 = 1.0;
/// Closed interval for the torso height (m).
const HEALTHY_Z: (f64, f64) = (0.2, 1.0);
/// Contact wrenches are clipped to this range, in the observation and in the cost.
const CONTACT_FORCE_RANGE: (f64, f64) = (-1.0, 1.0);
const RESET_NOISE: f64 = 0.1;
/// Body 1 is the torso (body 0 is the world).
const TORSO: usize = 1;

pub(crate) struct Ant {
    pub(crate) contact_forces: ContactForces,
}

impl Ant {
    fn clipped_contact_forces(&self, data: &Data) -> Vec<f64> {
        self.contact_forces.entries(data, Some(CONTACT_FORCE_RANGE))
    }
}

impl Task for Ant {
    fn spec(&self) -> &'static EnvSpec {
        match self.contact_forces {
            ContactForces::Computed => &SPEC,
            ContactForces::Zero => &ZERO_CONTACTS_SPEC,
        }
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
        obs.extend_from_slice(&data.qpos()[2..]);
        obs.extend_from_slice(data.qvel());
        obs.extend(self.clipped_contact_forces(data));
    }

    fn before_step(&self, data: &Data) -> [f64; 2] {
        let [x, y, _] = data.xpos()[TORSO];
        [x, y]
    }

    fn outcome(&self, data: &Data, before: [f64; 2], action: &[f64], dt: f64) -> Outcome {
        let forward = (data.xpos()[TORSO][0] - before[0]) / dt;
        let control_cost = CTRL_COST_WEIGHT * sum_of_squares(action);
        let contact_cost = CONTACT_COST_WEIGHT * sum_of_squares(&self.clipped_contact_forces(data));
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let finite = qpos.iter().chain(qvel).all(|v| v.is_finite());
        let (lo, hi) = HEALTHY_Z;
        let healthy = finite && lo <= qpos[2] && qpos[2] <= hi;
        Outcome {
            reward: (forward + HEALTHY_REWARD) - (control_cost + contact_cost),
            terms: RewardTerms {
                forward,
                healthy: HEALTHY_REWARD,
                control_cost,
                contact_cost,
                ..RewardTerms::default()
            },
            terminated: !healthy,
        }
    }
}
