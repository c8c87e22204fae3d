//! How much of its return a policy keeps under model error: the trainer's evaluation
//! protocol (the clean actor, the task reward, the same seeded episodes) repeated with one
//! physical or sensing quantity moved away from the nominal model at a time.
//!
//! A perturbation is written `NAME=VALUES`: `mass=0.8:1.2:5` (5 values from 0.8 to 1.2),
//! `friction=0.7,1.0,1.3` (a list), `latency=0:2` (0, 1, 2). The names:
//!
//! | name | what changes | nominal |
//! |---|---|---|
//! | `mass` | every body's mass and inertia, scaled | 1 |
//! | `friction` | every geom's sliding friction, scaled | 1 |
//! | `damping` | every joint's damping, scaled | 1 |
//! | `armature` | every joint's armature, scaled | 1 |
//! | `gain` | every driven actuator's gain, scaled | 1 |
//! | `latency` | control steps between an action and its effect | 0 |
//! | `obs_noise` | std of Gaussian noise on every observation entry | 0 |
//!
//! Every value of every perturbation plays the same episodes (the evaluation's seeds), so
//! the returns differ by the model alone.

use liayn_env::dynamics::Dynamics;
use liayn_env::Env;

use crate::error::{Result, TrainError};
use crate::policy::Policy;
use crate::trainer::run_evaluation;

/// One quantity a perturbation moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Mass,
    Friction,
    Damping,
    Armature,
    Gain,
    Latency,
    ObsNoise,
}

impl Quantity {
    pub const ALL: [Quantity; 7] = [
        Quantity::Mass,
        Quantity::Friction,
        Quantity::Damping,
        Quantity::Armature,
        Quantity::Gain,
        Quantity::Latency,
        Quantity::ObsNoise,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Quantity::Mass => "mass",
            Quantity::Friction => "friction",
            Quantity::Damping => "damping",
            Quantity::Armature => "armature",
            Quantity::Gain => "gain",
            Quantity::Latency => "latency",
            Quantity::ObsNoise => "obs_noise",
        }
    }

    /// The nominal model's value.
    pub fn nominal(self) -> f64 {
        match self {
            Quantity::Latency | Quantity::ObsNoise => 0.0,
            _ => 1.0,
        }
    }

    /// `nominal` with this quantity set to `value`.
    pub fn apply(self, nominal: &Dynamics, value: f64) -> Dynamics {
        let mut d = nominal.clone();
        match self {
            // The world body (0) is not a link: it keeps its scale of 1.
            Quantity::Mass => d.mass.iter_mut().skip(1).for_each(|m| *m = value),
            Quantity::Friction => d.friction = value,
            Quantity::Damping => d.damping = value,
            Quantity::Armature => d.armature = value,
            Quantity::Gain => d.actuator_gain.iter_mut().for_each(|g| *g = value),
            Quantity::Latency => d.latency_steps = value as usize,
            Quantity::ObsNoise => d.observation_noise = value,
        }
        d
    }
}

/// A quantity and the values it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Perturbation {
    pub quantity: Quantity,
    pub values: Vec<f64>,
}

impl std::str::FromStr for Perturbation {
    type Err = String;

    /// `NAME=LO:HI:N`, `NAME=LO:HI` (whole steps, for latency), or `NAME=V1,V2,...`.
    fn from_str(text: &str) -> std::result::Result<Self, String> {
        let names = || Quantity::ALL.map(Quantity::name).join(", ");
        let (name, values) = text
            .split_once('=')
            .ok_or_else(|| format!("{text:?}: write NAME=VALUES, e.g. mass=0.8:1.2:5 ({})", names()))?;
        let quantity = Quantity::ALL
            .into_iter()
            .find(|q| q.name() == name)
            .ok_or_else(|| format!("{name:?} is not a perturbation; there are {}", names()))?;
        let number = |t: &str| t.trim().parse::<f64>().map_err(|_| format!("{text:?}: {t:?} is not a number"));
        let values: Vec<f64> = match values.split(':').collect::<Vec<_>>().as_slice() {
            [lo, hi, n] => {
                let (lo, hi) = (number(lo)?, number(hi)?);
                let n: usize = n.trim().parse().map_err(|_| format!("{text:?}: {n:?} is not a count"))?;
                if n < 2 {
                    return Err(format!("{text:?}: LO:HI:N needs N of 2 or more"));
                }
                // Rounded to 12 significant digits: 0.8, not 0.7999999999999999, in the table.
                (0..n)
                    .map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64)
                    .map(|v: f64| format!("{v:.11e}").parse().unwrap_or(v))
                    .collect()
            }
            [lo, hi] => {
                let (lo, hi) = (number(lo)?, number(hi)?);
                if lo.fract() != 0.0 || hi.fract() != 0.0 || lo > hi {
                    return Err(format!("{text:?}: LO:HI takes whole numbers, low first (or give LO:HI:N)"));
                }
                (lo as i64..=hi as i64).map(|v| v as f64).collect()
            }
            [list] => list.split(',').map(number).collect::<std::result::Result<_, _>>()?,
            _ => return Err(format!("{text:?}: VALUES is LO:HI:N, LO:HI or a list V1,V2,...")),
        };
        for &v in &values {
            let bad = match quantity {
                Quantity::Latency => v < 0.0 || v.fract() != 0.0,
                Quantity::ObsNoise => !(v >= 0.0 && v.is_finite()),
                _ => !(v > 0.0 && v.is_finite()),
            };
            if bad {
                return Err(format!(
                    "{text:?}: {v} is not a {} value ({})",
                    quantity.name(),
                    match quantity {
                        Quantity::Latency => "a whole number of steps >= 0",
                        Quantity::ObsNoise => "a standard deviation >= 0",
                        _ => "a scale > 0",
                    }
                ));
            }
        }
        Ok(Perturbation { quantity, values })
    }
}

/// The return of one policy at one value of one quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub quantity: Quantity,
    pub value: f64,
    pub return_mean: f64,
    pub return_std: f64,
    pub length_mean: f64,
    /// The share of the nominal return kept, measured from a floor (the return of doing
    /// nothing; 0 by default): `(return_mean - floor) / (nominal - floor)`. With a negative
    /// return (a distance to reduce) a plain ratio would grow as the policy got worse.
    pub kept: f64,
}

/// The nominal model's evaluation, then every value of every perturbation, each on the
/// same `episodes` episodes (evaluation 0 of `seed`'s protocol); `kept` measured from
/// `floor` ([`SweepRow::kept`]).
pub fn sweep(
    policy: &Policy,
    env: &mut Env,
    perturbations: &[Perturbation],
    episodes: usize,
    seed: u64,
    floor: f64,
) -> Result<(SweepRow, Vec<SweepRow>)> {
    if episodes == 0 {
        return Err(TrainError::Config {
            key: "episodes",
            problem: "at least 1".into(),
        });
    }
    let nominal = env.nominal_dynamics();
    let evaluate = |env: &mut Env, dynamics: Dynamics| -> Result<(f64, f64, f64)> {
        env.fix_dynamics(Some(dynamics))?;
        let (returns, lengths) = run_evaluation(env, seed, 0, episodes, |s, _| policy.act(s))?;
        let (mean, std) = crate::demos::mean_std(&returns);
        let length = lengths.iter().map(|&l| f64::from(l)).sum::<f64>() / returns.len() as f64;
        Ok((mean, std, length))
    };
    let (m, s, l) = evaluate(env, nominal.clone())?;
    let base = SweepRow {
        quantity: Quantity::Mass,
        value: 1.0,
        return_mean: m,
        return_std: s,
        length_mean: l,
        kept: 1.0,
    };
    let mut rows = Vec::new();
    for p in perturbations {
        for &value in &p.values {
            let (return_mean, return_std, length_mean) = evaluate(env, p.quantity.apply(&nominal, value))?;
            rows.push(SweepRow {
                quantity: p.quantity,
                value,
                return_mean,
                return_std,
                length_mean,
                kept: (return_mean - floor) / (m - floor),
            });
        }
    }
    env.fix_dynamics(None)?;
    Ok((base, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturbations_parse_as_ranges_counts_and_lists_or_say_what_is_wrong() {
        let p: Perturbation = "mass=0.8:1.2:5".parse().unwrap();
        assert_eq!(p.quantity, Quantity::Mass);
        assert_eq!(p.values, [0.8, 0.9, 1.0, 1.1, 1.2], "the steps as written, not 0.7999999999999999");
        assert_eq!("latency=0:2".parse::<Perturbation>().unwrap().values, [0.0, 1.0, 2.0]);
        assert_eq!("friction=0.7,1.3".parse::<Perturbation>().unwrap().values, [0.7, 1.3]);
        let e = "weight=1:2:3".parse::<Perturbation>().unwrap_err();
        assert!(e.contains("\"weight\" is not a perturbation; there are mass, friction"), "{e}");
        let e = "mass=0:1:3".parse::<Perturbation>().unwrap_err();
        assert!(e.contains("0 is not a mass value (a scale > 0)"), "{e}");
        let e = "latency=0.5,1".parse::<Perturbation>().unwrap_err();
        assert!(e.contains("whole number"), "{e}");
        assert!("mass".parse::<Perturbation>().is_err() && "mass=1:2:1".parse::<Perturbation>().is_err());
    }

    #[test]
    fn a_quantity_moves_only_itself_and_leaves_the_world_body_alone() {
        let nominal = Dynamics::nominal(3, 2);
        let d = Quantity::Mass.apply(&nominal, 1.5);
        assert_eq!(d.mass, [1.0, 1.5, 1.5]);
        assert_eq!(Quantity::Mass.apply(&d, 1.0), nominal);
        let d = Quantity::Latency.apply(&nominal, 2.0);
        assert_eq!((d.latency_steps, d.mass.clone()), (2, nominal.mass.clone()));
        assert_eq!(Quantity::Gain.apply(&nominal, 0.5).actuator_gain, [0.5, 0.5]);
    }
}
