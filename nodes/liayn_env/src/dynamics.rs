//! Domain randomisation: a task's physics and sensing changed per episode, within ranges a
//! task file's `randomize:` section gives, and drawn from the env's own seeded generator.
//! The same [`Dynamics`] can be set by hand (`Env::fix_dynamics`), to evaluate a policy
//! under a chosen model error.
//!
//! ```yaml
//! randomize:
//!   mass: [0.8, 1.2]          # scale on each body's mass and inertia
//!   mass_per_body: true       # default: each body its own draw; false: one for all
//!   friction: [0.7, 1.3]      # scale on every geom's sliding friction
//!   damping: [0.5, 1.5]       # scale on every joint's damping
//!   armature: [0.5, 1.5]      # scale on every joint's armature (rotor inertia)
//!   actuator_gain: [0.9, 1.1] # scale on each driven actuator's gain (a servo's kp and kv too)
//!   latency_steps: [0, 2]     # the action applied k control steps late, k drawn per episode
//!   observation_noise: 0.01   # Gaussian, this standard deviation on every observation entry
//!   push: {body: base, every_steps: 100, force: 30}   # a horizontal push of 30 N for one
//!                             # control step every 100, in a direction drawn each time
//! ```
//!
//! Scales are drawn uniformly in `[lo, hi]`, latencies uniformly among the whole numbers of
//! the range. Every draw is made at `reset`, before the initial state's noise, so an
//! episode's dynamics and start follow from the seed alone. A task without `randomize:`
//! draws nothing: its episodes are those of the nominal model, bit for bit.

use mujoco_rs::prelude::{MjData, MjModel};
use rand::Rng;
use serde::{Deserialize, Serialize};


/// The `randomize:` section, as written.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Randomization {
    pub mass: Option<[f64; 2]>,
    #[serde(default = "yes")]
    pub mass_per_body: bool,
    pub friction: Option<[f64; 2]>,
    pub damping: Option<[f64; 2]>,
    pub armature: Option<[f64; 2]>,
    pub actuator_gain: Option<[f64; 2]>,
    pub latency_steps: Option<[usize; 2]>,
    #[serde(default)]
    pub observation_noise: f64,
    pub push: Option<PushText>,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PushText {
    pub body: String,
    pub every_steps: usize,
    pub force: f64,
}

/// Periodic pushes on one body (resolved against the model).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Push {
    pub body: usize,
    pub every_steps: usize,
    /// Newtons, horizontal.
    pub force: f64,
}

/// One episode's physics and sensing, relative to the nominal model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dynamics {
    /// Scale on each body's mass and inertia (`nbody` entries, the world's included).
    pub mass: Vec<f64>,
    pub friction: f64,
    pub damping: f64,
    pub armature: f64,
    /// Scale on each driven actuator's gain, in action order.
    pub actuator_gain: Vec<f64>,
    pub latency_steps: usize,
    pub observation_noise: f64,
    pub push: Option<Push>,
}

impl Dynamics {
    /// The nominal model: every scale 1, no latency, noise or push.
    pub fn nominal(nbody: usize, nact: usize) -> Dynamics {
        Dynamics {
            mass: vec![1.0; nbody],
            friction: 1.0,
            damping: 1.0,
            armature: 1.0,
            actuator_gain: vec![1.0; nact],
            latency_steps: 0,
            observation_noise: 0.0,
            push: None,
        }
    }

    /// Whether the model itself differs from the nominal one (latency, noise and pushes
    /// leave it alone).
    pub fn changes_model(&self) -> bool {
        self.mass.iter().chain(&self.actuator_gain).chain([&self.friction, &self.damping, &self.armature]).any(|&s| s != 1.0)
    }

    /// One line for a log: `mass x0.91-1.13 friction x1.08 ... latency 1`.
    pub fn summary(&self) -> String {
        let range = |v: &[f64]| {
            let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
            if v.is_empty() || lo == hi {
                format!("x{:.3}", v.first().copied().unwrap_or(1.0))
            } else {
                format!("x{lo:.3}-{hi:.3}")
            }
        };
        let mut text = format!(
            "mass {} friction x{:.3} damping x{:.3} armature x{:.3} gain {} latency {} step(s)",
            range(&self.mass[1.min(self.mass.len())..]),
            self.friction,
            self.damping,
            self.armature,
            range(&self.actuator_gain),
            self.latency_steps
        );
        if self.observation_noise > 0.0 {
            text.push_str(&format!(" obs noise {}", self.observation_noise));
        }
        if let Some(p) = self.push {
            text.push_str(&format!(" push {} N every {} steps", p.force, p.every_steps));
        }
        text
    }
}

impl Randomization {
    /// Checks the ranges; `body_id` resolves the push's body name.
    pub fn check(&self, body_id: impl Fn(&str) -> Option<usize>) -> Result<Option<Push>, String> {
        let scales = [
            ("mass", self.mass),
            ("friction", self.friction),
            ("damping", self.damping),
            ("armature", self.armature),
            ("actuator_gain", self.actuator_gain),
        ];
        for (key, range) in scales {
            if let Some([lo, hi]) = range {
                if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                    return Err(format!("randomize.{key}: [{lo}, {hi}] is not a range of positive scales, low first"));
                }
            }
        }
        if let Some([lo, hi]) = self.latency_steps {
            if lo > hi {
                return Err(format!("randomize.latency_steps: [{lo}, {hi}]: low first"));
            }
        }
        if !(self.observation_noise.is_finite() && self.observation_noise >= 0.0) {
            return Err(format!("randomize.observation_noise: {} must be a finite number >= 0", self.observation_noise));
        }
        self.push
            .as_ref()
            .map(|p| {
                let body = body_id(&p.body).ok_or_else(|| format!("randomize.push.body: {:?} is not a body of the model", p.body))?;
                if p.every_steps == 0 || !(p.force.is_finite() && p.force >= 0.0) {
                    return Err("randomize.push: every_steps must be at least 1 and force a finite number >= 0".to_string());
                }
                Ok(Push {
                    body,
                    every_steps: p.every_steps,
                    force: p.force,
                })
            })
            .transpose()
    }

    /// This episode's dynamics, drawn from `rng`.
    pub fn draw<R: Rng + ?Sized>(&self, push: Option<Push>, nbody: usize, nact: usize, rng: &mut R) -> Dynamics {
        let mut scale = |range: Option<[f64; 2]>| match range {
            Some([lo, hi]) if lo < hi => lo + (hi - lo) * rng.random::<f64>(),
            Some([lo, _]) => lo,
            None => 1.0,
        };
        let mass = if self.mass_per_body {
            (0..nbody).map(|b| if b == 0 { 1.0 } else { scale(self.mass) }).collect()
        } else {
            let s = scale(self.mass);
            (0..nbody).map(|b| if b == 0 { 1.0 } else { s }).collect()
        };
        let friction = scale(self.friction);
        let damping = scale(self.damping);
        let armature = scale(self.armature);
        let actuator_gain = (0..nact).map(|_| scale(self.actuator_gain)).collect();
        let latency_steps = match self.latency_steps {
            Some([lo, hi]) => rng.random_range(lo..=hi),
            None => 0,
        };
        Dynamics {
            mass,
            friction,
            damping,
            armature,
            actuator_gain,
            latency_steps,
            observation_noise: self.observation_noise,
            push,
        }
    }
}

/// The nominal model with `dynamics` applied, its derived constants recomputed (`mj_setConst`).
pub(crate) fn perturbed_model(nominal: &MjModel, dynamics: &Dynamics, actuators: &[usize]) -> MjModel {
    let mut model = nominal.clone();
    for (b, &s) in dynamics.mass.iter().enumerate() {
        model.body_mass_mut()[b] *= s;
        for i in model.body_inertia_mut()[b].iter_mut() {
            *i *= s;
        }
    }
    for f in model.geom_friction_mut() {
        f[0] *= dynamics.friction;
    }
    for d in model.dof_damping_mut() {
        *d *= dynamics.damping;
    }
    for a in model.dof_armature_mut() {
        *a *= dynamics.armature;
    }
    for (&a, &s) in actuators.iter().zip(&dynamics.actuator_gain) {
        // SAFETY: a gain is a number MuJoCo reads at each step; changing it between episodes
        // is one of its documented runtime model changes (no size or address moves).
        let gains = unsafe { model.actuator_gainprm_mut() };
        gains[a][0] *= s;
        let bias = &mut model.actuator_biasprm_mut()[a];
        bias[1] *= s;
        bias[2] *= s;
    }
    // Subtree masses, the inverse weights behind constraint softness, and the like.
    let mut data = MjData::new(&mut model);
    data.set_const();
    drop(data);
    model
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODEL: &str = r#"<mujoco>
      <worldbody><body name="a"><joint name="j" type="hinge" damping="0.5" armature="0.1"/>
        <geom type="box" size="0.1 0.1 0.1" mass="2" friction="0.8 0.01 0.001"/>
        <body name="b" pos="0 0 0.3"><joint name="k" type="hinge"/><geom type="sphere" size="0.05" mass="1"/></body>
      </body></worldbody>
      <actuator><motor joint="j" ctrlrange="-1 1"/><position joint="k" kp="10" kv="2" ctrlrange="-1 1"/></actuator>
    </mujoco>"#;

    #[test]
    fn a_perturbed_model_scales_each_quantity_and_recomputes_what_follows_from_it() {
        let nominal = MjModel::from_xml_string(MODEL).unwrap();
        let mut d = Dynamics::nominal(3, 2);
        d.mass = vec![1.0, 2.0, 3.0];
        (d.friction, d.damping, d.armature) = (0.5, 4.0, 2.0);
        d.actuator_gain = vec![1.5, 0.5];
        let m = perturbed_model(&nominal, &d, &[0, 1]);
        assert_eq!(m.body_mass()[1..], [4.0, 3.0]);
        for b in 1..3 {
            for (p, n) in m.body_inertia()[b].iter().zip(nominal.body_inertia()[b]) {
                assert!((p - n * d.mass[b]).abs() < 1e-15);
            }
        }
        assert_eq!(m.body_subtreemass()[1], 7.0, "mj_setConst ran: the subtree's mass follows");
        assert_eq!(m.geom_friction()[0], [0.4, 0.01, 0.001], "sliding friction only");
        assert_eq!((m.dof_damping()[0], m.dof_armature()[0]), (2.0, 0.2));
        assert_eq!(m.actuator_gainprm()[0][0], 1.5);
        assert_eq!((m.actuator_gainprm()[1][0], m.actuator_biasprm()[1][1], m.actuator_biasprm()[1][2]), (5.0, -5.0, -1.0));
        assert!(d.changes_model() && !Dynamics::nominal(3, 2).changes_model());
        assert!(d.summary().starts_with("mass x2.000-3.000 friction x0.500"), "{}", d.summary());
    }
}
