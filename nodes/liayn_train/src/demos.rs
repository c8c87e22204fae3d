//! Expert demonstrations for the discriminator (docs/method.md "Observations and demonstrations").
//!
//! A [`DemoSource`] hands over whole trajectories; [`ExpertData::build`] keeps the first N,
//! applies temporal dropout (trajectory `j` keeps transitions `i0_j + k u`, `0 <= k <
//! floor(l / u)`, with `i0_j` from [`subsample_offset`], the formula of liayn_bag's loader,
//! so a bag and an in-memory source of the same episodes give the same pairs) and wraps
//! absorbing states: a trajectory that ended in a failure termination also contributes
//! `(s_abs, 0)`, real states carry flag 0. D sees `(s, a)` pairs only.
//!
//! Sources: [`ExpertRollout`] rolls out the clean actor of a `task_reward` checkpoint; a
//! bag source (liayn_bag's `DemoSet`) plugs in through the same trait.

use std::path::PathBuf;

use liayn_core::absorbing::{absorbing_state, AbsorbingMode};
use liayn_env::Env;
use rand::Rng;

use crate::policy::Policy;
use crate::error::{Result, TrainError};
use crate::worker::mix_seed;

/// One expert trajectory, not subsampled.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoTrajectory {
    /// `s_t`, env-sized.
    pub obs: Vec<Vec<f64>>,
    /// `a_t`.
    pub actions: Vec<Vec<f64>>,
    /// It ended in a failure termination (else a time-out).
    pub terminated: bool,
    /// Sum of its task rewards.
    pub expert_return: f64,
}

/// Where demonstrations come from.
pub trait DemoSource {
    /// The first `n` trajectories of the pool, in the pool's order (fewer is an error).
    fn trajectories(&mut self, n: usize) -> Result<Vec<DemoTrajectory>>;
    /// One line saying what the source is, for the log.
    fn describe(&self) -> String;
}

/// Trajectories already in memory (tests, or a loader's output converted).
pub struct InMemory(pub Vec<DemoTrajectory>);

impl DemoSource for InMemory {
    fn trajectories(&mut self, n: usize) -> Result<Vec<DemoTrajectory>> {
        if self.0.len() < n {
            return Err(TrainError::Demos(format!(
                "{} trajectories in memory, {n} asked for",
                self.0.len()
            )));
        }
        Ok(self.0[..n].to_vec())
    }
    fn describe(&self) -> String {
        format!("{} trajectories in memory", self.0.len())
    }
}

/// Rolls out a trained policy's clean actor: episode `j` starts from the env reset after
/// `reseed(mix_seed(seed, j))`, so the pool is fixed by `(checkpoint, seed)`.
pub struct ExpertRollout {
    pub checkpoint: PathBuf,
    pub env: String,
    pub seed: u64,
}

impl DemoSource for ExpertRollout {
    fn trajectories(&mut self, n: usize) -> Result<Vec<DemoTrajectory>> {
        let policy = Policy::load(&self.checkpoint)?;
        if policy.env != self.env {
            return Err(TrainError::Demos(format!(
                "expert {} was trained on {}, not {}",
                self.checkpoint.display(),
                policy.env,
                self.env
            )));
        }
        let mut env = Env::new(&self.env, self.seed)?;
        (0..n)
            .map(|j| {
                env.reseed(mix_seed(self.seed, j as u64));
                let mut s = env.reset();
                let mut t = DemoTrajectory {
                    obs: vec![],
                    actions: vec![],
                    terminated: false,
                    expert_return: 0.0,
                };
                loop {
                    let a = policy.act(&s)?;
                    let step = env.step(&a)?;
                    t.obs.push(s);
                    t.actions.push(a);
                    t.expert_return += step.reward;
                    s = step.obs;
                    if step.terminated || step.truncated {
                        t.terminated = step.terminated;
                        return Ok(t);
                    }
                }
            })
            .collect()
    }
    fn describe(&self) -> String {
        format!(
            "clean actor of {} rolled out on {} (seed {})",
            self.checkpoint.display(),
            self.env,
            self.seed
        )
    }
}

/// Demonstrations from a rosbag2 bag of `liayn_msgs/EnvStep` messages (liayn_bag's loader):
/// the first N complete episodes in bag order, read whole (`subsample_every: 1`) so that the
/// trainer subsamples them as any other source, with the same offsets as the loader's.
pub struct BagDemos {
    pub bag: PathBuf,
    pub topic: String,
    pub env: String,
}

impl DemoSource for BagDemos {
    fn trajectories(&mut self, n: usize) -> Result<Vec<DemoTrajectory>> {
        let spec = liayn_env::spec(&self.env)?;
        let opts = liayn_bag::DemoOptions {
            topic: self.topic.clone(),
            num_episodes: n,
            subsample_every: 1,
            seed: 0,
            expect_obs_dim: Some(spec.obs_dim),
            expect_act_dim: Some(spec.act_dim),
            // The canonical name (a task file's `name`, not its path), as bags record it.
            env_name: Some(spec.name.to_string()),
            read_mode: liayn_bag::ReadMode::Strict,
        };
        let set = liayn_bag::DemoSet::load(&self.bag, &opts)
            .map_err(|e| TrainError::Demos(e.to_string()))?;
        if set.episodes.len() < n {
            return Err(TrainError::Demos(format!(
                "{}: {} complete episodes on {}, {n} asked for",
                self.bag.display(),
                set.episodes.len(),
                self.topic
            )));
        }
        Ok(set
            .episodes
            .into_iter()
            .map(|e| DemoTrajectory {
                obs: e.transitions.iter().map(|t| t.obs.clone()).collect(),
                actions: e.transitions.iter().map(|t| t.action.clone()).collect(),
                terminated: e.terminated,
                expert_return: e.expert_return,
            })
            .collect())
    }
    fn describe(&self) -> String {
        format!("bag {} topic {}", self.bag.display(), self.topic)
    }
}

/// Builds whole trajectories from a live stream of `liayn_msgs/EnvStep` messages (a bag
/// player, or a simulator driven by an expert), in the order their episodes complete.
///
/// An episode begins with its step 0 and is complete at the step that terminates or
/// truncates it; `obs` are `s_0 .. s_{T-1}`, `actions[k]` is the action of step `k + 1`
/// (`a_k`), the return sums the rewards of steps 1..T. An exact re-send of the previous
/// message (the lock-step simulator's) is skipped. A message out of sequence (lost, or a
/// new episode before the end) drops the episode in progress, which is counted and named
/// in [`EpisodeAssembler::dropped`]; the next step 0 starts afresh.
#[derive(Default)]
pub struct EpisodeAssembler {
    current: Option<(u32, DemoTrajectory, u32)>,
    last: Option<liayn_msgs::msg::EnvStep>,
    dropped: Vec<String>,
}

impl EpisodeAssembler {
    /// Takes one message; returns the trajectory it completes, if any.
    pub fn push(&mut self, m: &liayn_msgs::msg::EnvStep) -> Option<DemoTrajectory> {
        if self.last.as_ref() == Some(m) {
            return None;
        }
        self.last = Some(m.clone());
        if m.step == 0 {
            if let Some((episode, _, step)) = self.current.take() {
                self.dropped.push(format!("episode {episode} ended without a last step after step {step}"));
            }
            if m.terminated || m.truncated {
                self.dropped.push(format!("episode {} ends at its step 0", m.episode));
                return None;
            }
            let t = DemoTrajectory { obs: vec![m.observation.clone()], actions: vec![], terminated: false, expert_return: 0.0 };
            self.current = Some((m.episode, t, 0));
            return None;
        }
        let (episode, mut t, step) = self.current.take()?;
        if m.episode != episode || m.step != step + 1 {
            self.dropped.push(format!(
                "episode {episode}: step {} of episode {} came after step {step}",
                m.step, m.episode
            ));
            return None;
        }
        t.actions.push(m.action.clone());
        t.expert_return += m.reward;
        if m.terminated || m.truncated {
            t.terminated = m.terminated;
            return Some(t);
        }
        t.obs.push(m.observation.clone());
        self.current = Some((episode, t, m.step));
        None
    }

    /// Why episodes were dropped so far.
    pub fn dropped(&self) -> &[String] {
        &self.dropped
    }
}

/// The subsampling offset `i0` of kept trajectory `j`: one rule for bags and in-memory
/// demonstrations, kept where the bag loader uses it.
pub use liayn_bag::demos::subsample_offset;

/// The expert `(s, a)` pairs D trains on, flat rows of `obs_dim + act_dim` f32.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpertData {
    pub rows: usize,
    pub width: usize,
    pub pairs: Vec<f32>,
    /// Mean and population std of the kept trajectories' returns.
    pub return_mean: f64,
    pub return_std: f64,
    pub trajectories: usize,
}

impl ExpertData {
    /// Keeps the first `n` trajectories of `source`, subsamples with `u` and `seed`, wraps.
    pub fn build(
        source: &mut dyn DemoSource,
        n: usize,
        u: usize,
        seed: u64,
        absorbing: AbsorbingMode,
    ) -> Result<Self> {
        let trajs = source.trajectories(n)?;
        let (obs_dim, act_dim) = match trajs
            .first()
            .and_then(|t| Some((t.obs.first()?.len(), t.actions.first()?.len())))
        {
            Some(d) => d,
            None => {
                return Err(TrainError::Demos(format!(
                    "{}: no transitions",
                    source.describe()
                )))
            }
        };
        let width = absorbing.obs_dim(obs_dim) + act_dim;
        let mut pairs = Vec::new();
        for (j, t) in trajs.iter().enumerate() {
            let l = t.obs.len();
            if t.actions.len() != l
                || t.obs.iter().any(|s| s.len() != obs_dim)
                || t.actions.iter().any(|a| a.len() != act_dim)
            {
                return Err(TrainError::Demos(format!(
                    "trajectory {j}: inconsistent sizes"
                )));
            }
            for i in kept_steps(seed, j, l, u) {
                pairs.extend(t.obs[i].iter().map(|&x| x as f32));
                if absorbing == AbsorbingMode::On {
                    pairs.push(0.0);
                }
                pairs.extend(t.actions[i].iter().map(|&x| x as f32));
            }
            if t.terminated && absorbing == AbsorbingMode::On {
                pairs.extend(absorbing_state(obs_dim));
                pairs.extend(std::iter::repeat_n(0.0f32, act_dim));
            }
        }
        let rets: Vec<f64> = trajs.iter().map(|t| t.expert_return).collect();
        let (return_mean, return_std) = mean_std(&rets);
        Ok(ExpertData {
            rows: pairs.len() / width,
            width,
            pairs,
            return_mean,
            return_std,
            trajectories: trajs.len(),
        })
    }

    /// `rows` pairs drawn uniformly with replacement, flat.
    pub fn sample<R: Rng + ?Sized>(&self, rows: usize, rng: &mut R, out: &mut Vec<f32>) {
        for _ in 0..rows {
            let i = rng.random_range(0..self.rows);
            out.extend_from_slice(&self.pairs[i * self.width..(i + 1) * self.width]);
        }
    }
}

/// The demonstrations `demos.source` and `demos.path` name: an expert checkpoint rolled
/// out, or a bag (a topic is heard by the learner node, not here).
pub fn configured_source(cfg: &crate::config::TrainConfig) -> Result<Box<dyn DemoSource>> {
    use crate::config::DemoSourceKind;
    Ok(match cfg.demo_source {
        DemoSourceKind::Expert => Box::new(ExpertRollout {
            checkpoint: PathBuf::from(&cfg.demo_path),
            env: cfg.env.clone(),
            seed: cfg.demo_seed,
        }),
        DemoSourceKind::Bag => Box::new(BagDemos {
            bag: PathBuf::from(&cfg.demo_path),
            topic: cfg.demo_topic.clone(),
            env: cfg.env.clone(),
        }),
        DemoSourceKind::Topic => {
            return Err(TrainError::Config {
                key: "demos.source",
                problem: "`topic` is heard by the learner node (liayn learner, liayn graph); \
                          here use `bag` (demos.path: the bag) or `expert`"
                    .into(),
            })
        }
    })
}

/// The steps of trajectory `j` (of `len` steps) that temporal dropout keeps: every `u`-th
/// from the trajectory's seeded offset (`u <= 1`: every step).
pub fn kept_steps(seed: u64, j: usize, len: usize, u: usize) -> impl Iterator<Item = usize> {
    let u = u.max(1);
    let i0 = subsample_offset(seed, j, u);
    (0..len / u).map(move |k| i0 + k * u)
}

/// Mean and population standard deviation (ddof 0).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn traj(len: usize, terminated: bool) -> DemoTrajectory {
        DemoTrajectory {
            obs: (0..len).map(|t| vec![t as f64, -(t as f64)]).collect(),
            actions: (0..len).map(|t| vec![t as f64 * 0.5]).collect(),
            terminated,
            expert_return: len as f64,
        }
    }

    /// The messages a simulator publishes for `t` (episode `episode`), reward 1 a step.
    fn messages(t: &DemoTrajectory, episode: u32) -> Vec<liayn_msgs::msg::EnvStep> {
        let len = t.actions.len();
        (0..=len)
            .map(|k| liayn_msgs::msg::EnvStep {
                episode,
                step: k as u32,
                // s_T is whatever the env gave; not part of the trajectory.
                observation: t.obs.get(k).cloned().unwrap_or_else(|| vec![99.0, 99.0]),
                action: if k == 0 { vec![] } else { t.actions[k - 1].clone() },
                reward: if k == 0 { 0.0 } else { 1.0 },
                terminated: k == len && t.terminated,
                truncated: k == len && !t.terminated,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn live_messages_assemble_into_the_trajectories_they_came_from() {
        let (a, b, c) = (traj(4, true), traj(6, false), traj(3, false));
        let mut stream = Vec::new();
        // Joined mid-episode: the tail of an earlier one is ignored.
        stream.extend(messages(&traj(5, false), 7).into_iter().skip(2));
        stream.extend(messages(&a, 8));
        // A re-send of the step before (the lock-step sim's) is skipped.
        let mut bm = messages(&b, 9);
        bm.insert(3, bm[2].clone());
        stream.extend(bm);
        // An episode with a lost message is dropped, the next one is whole.
        let mut lost = messages(&traj(5, false), 10);
        lost.remove(2);
        stream.extend(lost);
        stream.extend(messages(&c, 11));
        let mut asm = EpisodeAssembler::default();
        let got: Vec<DemoTrajectory> = stream.iter().filter_map(|m| asm.push(m)).collect();
        assert_eq!(got, vec![a, b, c]);
        assert_eq!(asm.dropped().len(), 1, "{:?}", asm.dropped());
        assert!(asm.dropped()[0].contains("episode 10"), "{:?}", asm.dropped());
    }

    #[test]
    fn temporal_dropout_keeps_floor_l_over_u_transitions_from_the_offset() {
        let mut src = InMemory(vec![
            traj(1000, false),
            traj(999, false),
            traj(57, true),
            traj(5, false),
        ]);
        let d = ExpertData::build(&mut src, 3, 20, 7, AbsorbingMode::On).unwrap();
        assert_eq!(d.width, 2 + 1 + 1);
        // 50 + 49 + 2 subsampled pairs, plus one absorbing pair for the failed trajectory.
        assert_eq!(d.rows, 50 + 49 + 2 + 1);
        let rows: Vec<&[f32]> = d.pairs.chunks(4).collect();
        for (j, range) in [(0usize, 0..50usize), (1, 50..99), (2, 99..101)] {
            let i0 = subsample_offset(7, j, 20);
            for (k, r) in range.enumerate() {
                let t = (i0 + 20 * k) as f32;
                assert_eq!(rows[r], &[t, -t, 0.0, t * 0.5], "trajectory {j} pair {k}");
            }
        }
        assert_eq!(rows[101], &[0.0, 0.0, 1.0, 0.0], "absorbing pair");
        // The offsets differ across trajectories and stay below u.
        let offs: Vec<usize> = (0..10).map(|j| subsample_offset(7, j, 20)).collect();
        assert!(
            offs.iter().all(|&o| o < 20) && offs.windows(2).any(|w| w[0] != w[1]),
            "{offs:?}"
        );
        assert_eq!(
            (d.return_mean, d.trajectories),
            ((1000.0 + 999.0 + 57.0) / 3.0, 3)
        );
        // Without wrapping: no flag, no absorbing pair.
        let d = ExpertData::build(&mut src, 3, 20, 7, AbsorbingMode::Off).unwrap();
        assert_eq!((d.width, d.rows), (3, 101));
        assert!(ExpertData::build(&mut src, 5, 20, 7, AbsorbingMode::Off).is_err());
    }

    /// Episodes written to a bag with liayn_bag's writer and read back through [`BagDemos`]
    /// give the same expert pairs as the same episodes in memory, and the same offsets as
    /// liayn_bag's own subsampling.
    #[test]
    fn bag_source_gives_the_pairs_of_the_in_memory_source() {
        use liayn_bag::{DemoBagWriter, DemoWriterOptions, EpisodeEnd, EpisodeRecord};
        let dir = std::env::temp_dir().join(format!("liayn_train_bag_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (obs_dim, act_dim) = (11, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut trajs = Vec::new();
        let opts = DemoWriterOptions {
            env_name: Some("InvertedDoublePendulum".into()),
            ..Default::default()
        };
        let mut w = DemoBagWriter::create(&dir, opts).unwrap();
        for (len, terminated) in [(43usize, true), (60, false), (25, true)] {
            let obs: Vec<Vec<f64>> = (0..=len)
                .map(|_| (0..obs_dim).map(|_| rng.random::<f64>()).collect())
                .collect();
            let actions: Vec<Vec<f64>> = (0..len)
                .map(|_| (0..act_dim).map(|_| rng.random::<f64>() - 0.5).collect())
                .collect();
            let rewards: Vec<f64> = (0..len).map(|_| rng.random::<f64>()).collect();
            let end = if terminated {
                EpisodeEnd::Terminated
            } else {
                EpisodeEnd::Truncated
            };
            w.write_episode(&EpisodeRecord {
                observations: obs.clone(),
                actions: actions.clone(),
                rewards: rewards.clone(),
                end,
            })
            .unwrap();
            trajs.push(DemoTrajectory {
                obs: obs[..len].to_vec(),
                actions,
                terminated,
                expert_return: rewards.iter().sum(),
            });
        }
        w.finish().unwrap();
        let mut bag = BagDemos {
            bag: dir.clone(),
            topic: liayn_bag::demos::DEFAULT_TOPIC.into(),
            env: "InvertedDoublePendulum".into(),
        };
        let from_bag = ExpertData::build(&mut bag, 3, 4, 9, AbsorbingMode::On).unwrap();
        let from_mem = ExpertData::build(&mut InMemory(trajs), 3, 4, 9, AbsorbingMode::On).unwrap();
        assert_eq!(from_bag.pairs, from_mem.pairs);
        assert_eq!(from_bag.rows, 10 + 15 + 6 + 2);
        assert!((from_bag.return_mean - from_mem.return_mean).abs() < 1e-9);
        assert!(
            ExpertData::build(&mut bag, 4, 4, 9, AbsorbingMode::On).is_err(),
            "only 3 episodes in the bag"
        );
    }
}
