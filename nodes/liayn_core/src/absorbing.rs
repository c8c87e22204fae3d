//! Absorbing states (Kostrikov et al. 2019, DAC; docs/method.md "Absorbing states").
//!
//! With wrapping on, every state carries one extra flag (0 for real states). A failure
//! termination (not a time-out) at `(s_T, a_T)` becomes
//!
//! ```text
//! ([s_T, 0], a_T, s_abs)          not terminal
//! (s_abs, 0, s_abs)               not terminal, ends the episode
//! s_abs = [0, ..., 0, 1]
//! ```
//!
//! so that the TD target bootstraps from the learned value of the absorbing state instead of
//! assuming 0, and the discriminator can score it. A time-out ends the episode without being
//! terminal. Expert trajectories are wrapped the same way before training. With wrapping off,
//! states keep their size and a failure termination is terminal (no bootstrap).

use serde::{Deserialize, Serialize};

use crate::replay::Transition;

/// Absorbing-state wrapping on or off (an ablation of the paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AbsorbingMode {
    On,
    Off,
}

impl AbsorbingMode {
    /// The stored state size for environment states of size `state_dim`.
    pub fn obs_dim(self, state_dim: usize) -> usize {
        match self {
            AbsorbingMode::On => state_dim + 1,
            AbsorbingMode::Off => state_dim,
        }
    }
}

/// `[s, flag]`.
pub fn with_flag(s: &[f32], flag: f32) -> Vec<f32> {
    let mut v = Vec::with_capacity(s.len() + 1);
    v.extend_from_slice(s);
    v.push(flag);
    v
}

/// `s_abs = [0, ..., 0, 1]` for environment states of size `state_dim`.
pub fn absorbing_state(state_dim: usize) -> Vec<f32> {
    with_flag(&vec![0.0; state_dim], 1.0)
}

/// Whether a (wrapped) state is the absorbing one.
pub fn is_absorbing(obs: &[f32]) -> bool {
    obs.last().is_some_and(|&f| f > 0.5)
}

/// The stored transitions for one environment step (one, or two after a wrapped failure).
/// `terminated` wins over `truncated` when both hold.
pub fn wrap_transition(
    obs: &[f32],
    action: &[f32],
    next_obs: &[f32],
    terminated: bool,
    truncated: bool,
    mode: AbsorbingMode,
) -> Vec<Transition> {
    match mode {
        AbsorbingMode::Off => vec![Transition {
            obs: obs.to_vec(),
            action: action.to_vec(),
            next_obs: next_obs.to_vec(),
            terminal: terminated,
            episode_end: terminated || truncated,
        }],
        AbsorbingMode::On => {
            let s = with_flag(obs, 0.0);
            if terminated {
                let s_abs = absorbing_state(obs.len());
                vec![
                    Transition {
                        obs: s,
                        action: action.to_vec(),
                        next_obs: s_abs.clone(),
                        terminal: false,
                        episode_end: false,
                    },
                    Transition {
                        obs: s_abs.clone(),
                        action: vec![0.0; action.len()],
                        next_obs: s_abs,
                        terminal: false,
                        episode_end: true,
                    },
                ]
            } else {
                vec![Transition {
                    obs: s,
                    action: action.to_vec(),
                    next_obs: with_flag(next_obs, 0.0),
                    terminal: false,
                    episode_end: truncated,
                }]
            }
        }
    }
}

/// Wraps a whole trajectory (`obs[t]`, `actions[t]`, `next_obs[t]`); `terminated` says
/// whether its last step was a failure termination (else it ended on a time-out or was cut).
pub fn wrap_trajectory(
    obs: &[Vec<f32>],
    actions: &[Vec<f32>],
    next_obs: &[Vec<f32>],
    terminated: bool,
    mode: AbsorbingMode,
) -> Vec<Transition> {
    let n = obs.len().min(actions.len()).min(next_obs.len());
    (0..n)
        .flat_map(|t| {
            let last = t + 1 == n;
            wrap_transition(
                &obs[t],
                &actions[t],
                &next_obs[t],
                last && terminated,
                last && !terminated,
                mode,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failure_becomes_two_transitions_ending_on_the_absorbing_loop() {
        let w = wrap_transition(
            &[1.0, 2.0],
            &[0.3],
            &[3.0, 4.0],
            true,
            true,
            AbsorbingMode::On,
        );
        assert_eq!(w.len(), 2);
        assert_eq!(w[0].obs, vec![1.0, 2.0, 0.0]);
        assert_eq!(w[0].next_obs, vec![0.0, 0.0, 1.0]);
        assert!(!w[0].terminal && !w[0].episode_end);
        assert_eq!(w[1].obs, w[1].next_obs);
        assert!(is_absorbing(&w[1].obs) && !w[1].terminal && w[1].episode_end);
        assert_eq!(w[1].action, vec![0.0]);
    }

    #[test]
    fn time_out_ends_the_episode_without_terminal_and_off_mode_is_terminal() {
        let w = wrap_transition(&[1.0], &[0.3], &[2.0], false, true, AbsorbingMode::On);
        assert_eq!(w.len(), 1);
        assert!(!w[0].terminal && w[0].episode_end && !is_absorbing(&w[0].next_obs));
        let w = wrap_transition(&[1.0], &[0.3], &[2.0], true, false, AbsorbingMode::Off);
        assert_eq!(w.len(), 1);
        assert!(w[0].terminal && w[0].episode_end && w[0].obs == vec![1.0]);
    }

    #[test]
    fn trajectory_wrapping_only_touches_the_last_step() {
        let obs: Vec<Vec<f32>> = (0..4).map(|t| vec![t as f32]).collect();
        let next: Vec<Vec<f32>> = (1..5).map(|t| vec![t as f32]).collect();
        let acts = vec![vec![0.1f32]; 4];
        let w = wrap_trajectory(&obs, &acts, &next, true, AbsorbingMode::On);
        assert_eq!(w.len(), 5);
        assert!(w[..3]
            .iter()
            .all(|t| !t.episode_end && !is_absorbing(&t.next_obs)));
        assert!(is_absorbing(&w[3].next_obs) && w[4].episode_end);
        let w = wrap_trajectory(&obs, &acts, &next, false, AbsorbingMode::On);
        assert_eq!(w.len(), 4);
        assert!(w[3].episode_end && !w[3].terminal);
    }
}
