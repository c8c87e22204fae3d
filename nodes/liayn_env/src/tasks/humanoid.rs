//! Humanoid (Gym v3 semantics): walk forward (+x) without falling.
//!
//! - **Observation (376):** `qpos[2..]` (22), `qvel` (23), then for all 14 bodies, world
//!   body included: `cinert` (14 × 10 = 140, body inertia in the centre-of-mass frame),
//!   `cvel` (14 × 6 = 84, body velocity in that frame), then `qfrc_actuator` (23) and
//!   `cfrc_ext` (14 × 6 = 84, external contact wrenches). Nothing is clipped.
//! - **Action (17):** joint torque commands in [-0.4, 0.4] (gears 25..300), ordered
//!   abdomen y, z, x, right leg, left leg, right arm, left arm.
//! - **Reward:** `(forward + healthy) - (control + contact)`: `forward = 1.25 · Δx / dt`
//!   of the whole-body centre of mass (mass-weighted `xipos`), `healthy = 5` on every step,
//!   `control = 0.1 · Σ ctrl²` (v3 reads `data.ctrl`, which holds the action as given),
//!   `contact = min(5e-7 · Σ cfrc_ext², 10)`.
//! - **Terminated** unless the torso height is strictly inside (1.0, 2.0) m.
//! - **Reset:** `qpos0 + U(-0.01, 0.01)` (quaternion entries too), `qvel = U(-0.01, 0.01)`.
//! - **Time:** 3 ms RK4 steps (PGS solver), frame skip 5 (15 ms), horizon 1000.
//!
//! As for the Ant, v3 under mujoco-py ≥ 2.0 saw `cfrc_ext = 0` (no `mj_rnePostConstraint`),
//! so its contact cost was always 0; we compute the forces, as the v3 code intended.
//! Gymnasium's Humanoid-v4 drops the contact cost; its v5 restores it but removes the
//! world body's (always-zero) rows from the observation (348 entries). We keep v3's 376.
//! `HumanoidZeroContacts` is the paper-era variant: the same 376 entries, the 84 of
//! `cfrc_ext` and the contact cost zero, the dynamics unchanged.

use crate::sim::{sum_of_squares, uniform_around, uniform_zero_mean, ContactForces, Data, EnvRng, Outcome, Task};
use crate::{EnvSpec, RewardTerms};

pub(crate) const SPEC: EnvSpec = EnvSpec {
    name: "Humanoid",
    obs_dim: 376,
    act_dim: 17,
    horizon: 1000,
    frame_skip: 5,
    timestep: 0.003,
};

/// The paper-era Humanoid: contact forces read zero (see the module docs).
pub(crate) const ZERO_CONTACTS_SPEC: EnvSpec = EnvSpec {
    name: "HumanoidZeroContacts",
    ..SPEC
};

const XML: &str = include_str!("../../assets/humanoid.xml");

const FORWARD_WEIGHT: f64 = 1.25;
const CTRL_COST_WEIGHT: f64 = 0.1;
const CONTACT_COST_WEIGHT: f64 = 5e-7;
/// The contact cost is capped at this value (its lower bound is -inf, so none).
const CONTACT_COST_MAX: f64 = 10.0;
const HEALTHY_REWARD: f64 = 5.0;
/// Open interval for the torso height (m).
const HEALTHY_Z: (f64, f64) = (1.0, 2.0);
const RESET_NOISE: f64 = 1e-2;

pub(crate) struct Humanoid {
    pub(crate) contact_forces: ContactForces,
}

impl Humanoid {
    fn contact_forces(&self, data: &Data) -> Vec<f64> {
        self.contact_forces.entries(data, None)
    }
}

/// Horizontal position of the whole-body centre of mass.
fn mass_center(data: &Data) -> [f64; 2] {
    let masses = data.model().body_mass();
    let mut weighted = [0.0; 3];
    for (m, p) in masses.iter().zip(data.xipos()) {
        for k in 0..3 {
            weighted[k] += m * p[k];
        }
    }
    let total: f64 = masses.iter().sum();
    [weighted[0] / total, weighted[1] / total]
}

impl Task for Humanoid {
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
        let qvel = uniform_zero_mean(nv, RESET_NOISE, rng);
        (qpos, qvel)
    }

    fn observe(&self, data: &Data, obs: &mut Vec<f64>) {
        obs.extend_from_slice(&data.qpos()[2..]);
        obs.extend_from_slice(data.qvel());
        obs.extend_from_slice(data.cinert().as_flattened());
        obs.extend_from_slice(data.cvel().as_flattened());
        obs.extend_from_slice(data.qfrc_actuator());
        obs.extend(self.contact_forces(data));
    }

    fn before_step(&self, data: &Data) -> [f64; 2] {
        mass_center(data)
    }

    fn outcome(&self, data: &Data, before: [f64; 2], _action: &[f64], dt: f64) -> Outcome {
        let forward = FORWARD_WEIGHT * ((mass_center(data)[0] - before[0]) / dt);
        let control_cost = CTRL_COST_WEIGHT * sum_of_squares(data.ctrl());
        let contact_cost = (CONTACT_COST_WEIGHT * sum_of_squares(&self.contact_forces(data))).min(CONTACT_COST_MAX);
        let z = data.qpos()[2];
        let healthy = HEALTHY_Z.0 < z && z < HEALTHY_Z.1;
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
