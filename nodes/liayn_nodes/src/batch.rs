//! `liayn_msgs/TransitionBatch` to and from the replay's rows
//! ([`liayn_core::replay::Transition`]), the way back checking the layout.
//!
//! Flags per row (see `msgs/msg/TransitionBatch.msg`):
//! `terminated = terminal`, `truncated = episode_end && !terminal`, and `absorbing` when
//! wrapping is on and `s'` is the absorbing state; so `episode_end = terminated ||
//! truncated` on the way back.

use liayn_core::absorbing::{is_absorbing, AbsorbingMode};
use liayn_core::replay::Transition;
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::msg::TransitionBatch;
use liayn_msgs::std_msgs::Header;

/// A batch whose layout is not what its fields or the receiver say.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("transition batch of worker {worker}, sequence {sequence}: {problem}")]
pub struct BatchError {
    pub worker: u32,
    pub sequence: u64,
    pub problem: String,
}

/// Where a batch comes from and how far its worker is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchOrigin {
    pub worker: u32,
    /// Drawn when the worker starts: a new value under the same rank is a restart.
    pub incarnation: u64,
    pub sequence: u64,
    pub env_steps: u64,
    /// The version of the actor weights that acted (0: none yet).
    pub actor_version: u64,
}

/// The batch of `rows`, all with `obs_dim` / `act_dim` values.
pub fn batch_of(
    origin: BatchOrigin,
    obs_dim: usize,
    act_dim: usize,
    rows: &[Transition],
    mode: AbsorbingMode,
    stamp: Time,
) -> Result<TransitionBatch, BatchError> {
    let err = |problem: String| BatchError {
        worker: origin.worker,
        sequence: origin.sequence,
        problem,
    };
    let dim = |n: usize, what: &str| {
        u32::try_from(n).map_err(|_| err(format!("{what} {n} does not fit in uint32")))
    };
    let mut b = TransitionBatch {
        header: Header::stamped(stamp),
        worker: origin.worker,
        incarnation: origin.incarnation,
        sequence: origin.sequence,
        env_steps: origin.env_steps,
        actor_version: origin.actor_version,
        obs_dim: dim(obs_dim, "obs_dim")?,
        act_dim: dim(act_dim, "act_dim")?,
        ..TransitionBatch::default()
    };
    for (i, t) in rows.iter().enumerate() {
        if t.obs.len() != obs_dim || t.next_obs.len() != obs_dim || t.action.len() != act_dim {
            return Err(err(format!(
                "row {i} has |s| = {}, |a| = {}, |s'| = {}; expected {obs_dim}, {act_dim}, {obs_dim}",
                t.obs.len(),
                t.action.len(),
                t.next_obs.len()
            )));
        }
        b.obs.extend_from_slice(&t.obs);
        b.action.extend_from_slice(&t.action);
        b.next_obs.extend_from_slice(&t.next_obs);
        b.terminated.push(t.terminal);
        b.truncated.push(t.episode_end && !t.terminal);
        b.absorbing
            .push(mode == AbsorbingMode::On && is_absorbing(&t.next_obs));
    }
    Ok(b)
}

/// The rows of `batch`, checked against the dimensions the receiver expects: array
/// lengths, flag lengths, finite values.
pub fn rows_of(
    batch: &TransitionBatch,
    obs_dim: usize,
    act_dim: usize,
) -> Result<Vec<Transition>, BatchError> {
    let err = |problem: String| BatchError {
        worker: batch.worker,
        sequence: batch.sequence,
        problem,
    };
    if (batch.obs_dim as usize, batch.act_dim as usize) != (obs_dim, act_dim) {
        return Err(err(format!(
            "obs_dim {} and act_dim {}, expected {obs_dim} and {act_dim}",
            batch.obs_dim, batch.act_dim
        )));
    }
    let rows = batch.rows();
    for (name, len, want) in [
        ("obs", batch.obs.len(), rows * obs_dim),
        ("action", batch.action.len(), rows * act_dim),
        ("next_obs", batch.next_obs.len(), rows * obs_dim),
        ("truncated", batch.truncated.len(), rows),
        ("absorbing", batch.absorbing.len(), rows),
    ] {
        if len != want {
            return Err(err(format!(
                "`{name}` has {len} values, expected {want} ({rows} rows)"
            )));
        }
    }
    for (name, values) in [
        ("obs", &batch.obs),
        ("action", &batch.action),
        ("next_obs", &batch.next_obs),
    ] {
        if let Some(i) = values.iter().position(|x| !x.is_finite()) {
            return Err(err(format!("`{name}`[{i}] is {}", values[i])));
        }
    }
    // Measured by a robot worker (one per row), or not at all.
    if !batch.latency.is_empty() && batch.latency.len() != rows {
        return Err(err(format!(
            "`latency` has {} values, expected {rows} (one per row) or none",
            batch.latency.len()
        )));
    }
    if let Some(i) = batch.latency.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        return Err(err(format!("`latency`[{i}] is {}, not a number of seconds >= 0", batch.latency[i])));
    }
    Ok((0..rows)
        .map(|i| Transition {
            obs: batch.obs[i * obs_dim..(i + 1) * obs_dim].to_vec(),
            action: batch.action[i * act_dim..(i + 1) * act_dim].to_vec(),
            next_obs: batch.next_obs[i * obs_dim..(i + 1) * obs_dim].to_vec(),
            terminal: batch.terminated[i],
            episode_end: batch.terminated[i] || batch.truncated[i],
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_core::absorbing::wrap_transition;

    const ORIGIN: BatchOrigin = BatchOrigin {
        worker: 2,
        incarnation: 77,
        sequence: 5,
        env_steps: 300,
        actor_version: 4,
    };

    #[test]
    fn wrapped_rows_round_trip_with_their_flags() {
        let mut rows = wrap_transition(
            &[1.0, 2.0],
            &[0.5],
            &[3.0, 4.0],
            false,
            false,
            AbsorbingMode::On,
        );
        rows.extend(wrap_transition(
            &[3.0, 4.0],
            &[0.1],
            &[5.0, 6.0],
            true,
            false,
            AbsorbingMode::On,
        ));
        rows.extend(wrap_transition(
            &[0.0, 1.0],
            &[0.2],
            &[1.0, 2.0],
            false,
            true,
            AbsorbingMode::On,
        ));
        assert_eq!(rows.len(), 4);
        let b = batch_of(ORIGIN, 3, 1, &rows, AbsorbingMode::On, Time::default()).unwrap();
        assert_eq!(b.terminated, [false, false, false, false]);
        assert_eq!(b.truncated, [false, false, true, true]);
        assert_eq!(b.absorbing, [false, true, true, false]);
        assert_eq!(&b.obs[3..6], &[3.0, 4.0, 0.0]);
        assert_eq!(rows_of(&b, 3, 1).unwrap(), rows);

        let plain = wrap_transition(&[1.0], &[0.5], &[2.0], true, false, AbsorbingMode::Off);
        let b = batch_of(ORIGIN, 1, 1, &plain, AbsorbingMode::Off, Time::default()).unwrap();
        assert_eq!(
            (b.terminated[0], b.truncated[0], b.absorbing[0]),
            (true, false, false)
        );
        assert_eq!(rows_of(&b, 1, 1).unwrap(), plain);
    }

    #[test]
    fn bad_layouts_are_refused_with_the_field_named() {
        let rows = wrap_transition(
            &[1.0, 2.0],
            &[0.5],
            &[3.0, 4.0],
            false,
            false,
            AbsorbingMode::Off,
        );
        assert!(batch_of(ORIGIN, 3, 1, &rows, AbsorbingMode::Off, Time::default()).is_err());
        let good = batch_of(ORIGIN, 2, 1, &rows, AbsorbingMode::Off, Time::default()).unwrap();
        let err = rows_of(&good, 3, 1).unwrap_err().to_string();
        assert!(
            err.contains("worker 2, sequence 5") && err.contains("obs_dim 2"),
            "{err}"
        );
        let mut short = good.clone();
        short.next_obs.pop();
        let err = rows_of(&short, 2, 1).unwrap_err().to_string();
        assert!(err.contains("`next_obs` has 1 values, expected 2"), "{err}");
        let mut flags = good.clone();
        flags.absorbing.clear();
        assert!(rows_of(&flags, 2, 1)
            .unwrap_err()
            .to_string()
            .contains("`absorbing`"));
        // A latency per row, or none; never negative.
        let mut timed = good.clone();
        timed.latency = vec![0.012];
        assert!(rows_of(&timed, 2, 1).is_ok());
        timed.latency = vec![0.012, 0.01];
        assert!(rows_of(&timed, 2, 1).unwrap_err().to_string().contains("`latency` has 2 values, expected 1"));
        timed.latency = vec![-0.5];
        assert!(rows_of(&timed, 2, 1).unwrap_err().to_string().contains("`latency`[0] is -0.5"));
        let mut nan = good;
        nan.action[0] = f32::NAN;
        assert!(rows_of(&nan, 2, 1)
            .unwrap_err()
            .to_string()
            .contains("`action`[0] is NaN"));
    }
}
