//! Demonstration bags: written with `DemoBagWriter`, loaded with `DemoSet::load`.
//!
//! The synthetic episodes encode (episode, step) in every value, so each loaded transition can
//! be checked against what was written, not only counted.

use std::path::{Path, PathBuf};

use liayn_bag::demos::{decode_env_step, subsample_offset, DEFAULT_TOPIC};
use liayn_bag::{
    ros2msg_schema, BagReader, ChunkCompression, DemoBagWriter, DemoError, DemoOptions, DemoSet,
    DemoWriterOptions, DimensionMismatch, EpisodeEnd, EpisodeRecord, Error, ReadMode, TopicSpec,
    WriterOptions,
};
use liayn_msgs::msg::EnvStep;
use liayn_msgs::RosMessage;

const OBS_DIM: usize = 3;
const ACT_DIM: usize = 2;

/// s_k of episode e.
fn obs(e: usize, k: usize) -> Vec<f64> {
    vec![e as f64, k as f64, 0.5 + e as f64 * 0.25]
}
/// a_k of episode e.
fn act(e: usize, k: usize) -> Vec<f64> {
    vec![1000.0 * e as f64 + k as f64, -(k as f64)]
}
/// r_k of episode e.
fn rew(e: usize, k: usize) -> f64 {
    e as f64 + 0.01 * k as f64
}

/// Episode lengths (transitions) and ends of the synthetic pool: both kinds of end, lengths
/// above and below u = 20, one shorter than some offsets.
const LENGTHS: [usize; 7] = [57, 100, 23, 81, 12, 64, 40];

fn end_of(e: usize) -> EpisodeEnd {
    if e.is_multiple_of(2) {
        EpisodeEnd::Terminated
    } else {
        EpisodeEnd::Truncated
    }
}

fn episode(e: usize, len: usize, end: EpisodeEnd) -> EpisodeRecord {
    EpisodeRecord {
        observations: (0..=len).map(|k| obs(e, k)).collect(),
        actions: (0..len).map(|k| act(e, k)).collect(),
        rewards: (0..len).map(|k| rew(e, k)).collect(),
        end,
    }
}

fn expert_return(e: usize) -> f64 {
    (0..LENGTHS[e]).map(|k| rew(e, k)).sum()
}

fn writer_options(env: Option<&str>) -> DemoWriterOptions {
    DemoWriterOptions {
        env_name: env.map(str::to_string),
        ..DemoWriterOptions::default()
    }
}

/// Writes the pool of `LENGTHS` episodes into `dir`.
fn write_pool(dir: &Path, options: DemoWriterOptions) {
    let mut w = DemoBagWriter::create(dir, options).unwrap();
    for (e, &len) in LENGTHS.iter().enumerate() {
        assert_eq!(
            w.write_episode(&episode(e, len, end_of(e))).unwrap(),
            e as u32
        );
    }
    w.finish().unwrap();
}

fn pool(tmp: &tempfile::TempDir, name: &str) -> PathBuf {
    let dir = tmp.path().join(name);
    write_pool(&dir, writer_options(Some("Hopper-v3")));
    dir
}

fn opts(n: usize, u: usize, seed: u64) -> DemoOptions {
    DemoOptions {
        num_episodes: n,
        subsample_every: u,
        seed,
        ..DemoOptions::default()
    }
}

fn step_msg(episode: u32, step: u32, last: Option<EpisodeEnd>) -> EnvStep {
    EnvStep {
        episode,
        step,
        observation: obs(episode as usize, step as usize),
        action: if step == 0 {
            vec![]
        } else {
            act(episode as usize, step as usize - 1)
        },
        reward: if step == 0 {
            0.0
        } else {
            rew(episode as usize, step as usize - 1)
        },
        episode_return: (0..step as usize).map(|k| rew(episode as usize, k)).sum(),
        terminated: last == Some(EpisodeEnd::Terminated),
        truncated: last == Some(EpisodeEnd::Truncated),
        ..EnvStep::default()
    }
}

#[test]
fn episodes_split_first_n_and_every_transition_matches_what_was_written() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    let set = DemoSet::load(&bag, &opts(5, 1, 0)).unwrap();
    assert_eq!(set.episodes.len(), 5);
    assert_eq!((set.obs_dim, set.act_dim), (OBS_DIM, ACT_DIM));
    assert!(set.warnings.is_empty(), "{:?}", set.warnings);
    for (e, ep) in set.episodes.iter().enumerate() {
        // first N in bag order
        assert_eq!(ep.episode, e as u32);
        assert_eq!(ep.len, LENGTHS[e]);
        assert_eq!(ep.offset, 0);
        assert_eq!(ep.transitions.len(), LENGTHS[e]);
        assert_eq!(ep.terminated, end_of(e) == EpisodeEnd::Terminated);
        assert_eq!(ep.truncated, end_of(e) == EpisodeEnd::Truncated);
        for (k, t) in ep.transitions.iter().enumerate() {
            assert_eq!(t.index, k);
            assert_eq!(t.obs, obs(e, k));
            assert_eq!(t.action, act(e, k));
            assert_eq!(t.next_obs, obs(e, k + 1));
            assert_eq!(t.reward, rew(e, k));
            let last = k + 1 == LENGTHS[e];
            // the flags sit on the final transition only, and keep their kind
            assert_eq!(t.terminated, last && end_of(e) == EpisodeEnd::Terminated);
            assert_eq!(t.truncated, last && end_of(e) == EpisodeEnd::Truncated);
        }
        assert!((ep.expert_return - expert_return(e)).abs() < 1e-9);
    }
    assert_eq!(set.num_transitions(), LENGTHS[..5].iter().sum::<usize>());

    // all of the pool, and the default num_episodes (10) is more than there is
    let all = DemoSet::load(&bag, &opts(LENGTHS.len(), 1, 0)).unwrap();
    assert_eq!(all.episodes.len(), LENGTHS.len());
    assert_eq!(all.episodes[..5], set.episodes[..]);
}

#[test]
fn returns_and_their_mean_and_std_do_not_depend_on_subsampling() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    let n = 6;
    let want: Vec<f64> = (0..n).map(expert_return).collect();
    let mean = want.iter().sum::<f64>() / n as f64;
    let std = (want.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    for u in [1, 20] {
        let set = DemoSet::load(&bag, &opts(n, u, 5)).unwrap();
        let got = set.returns();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-9, "u {u}: {got:?} vs {want:?}");
        }
        assert!((set.return_mean - mean).abs() < 1e-9);
        assert!((set.return_std - std).abs() < 1e-9);
        assert!(set.return_std > 0.0);
    }
}

#[test]
fn temporal_dropout_keeps_offset_plus_multiples_of_u() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    let u = 20;
    let set = DemoSet::load(&bag, &opts(LENGTHS.len(), u, 42)).unwrap();
    assert_eq!(set.subsample_every, u);
    for (j, ep) in set.episodes.iter().enumerate() {
        assert!(ep.offset < u);
        assert_eq!(ep.offset, subsample_offset(42, j, u));
        let want: Vec<usize> = (ep.offset..LENGTHS[j]).step_by(u).collect();
        let got: Vec<usize> = ep.transitions.iter().map(|t| t.index).collect();
        assert_eq!(got, want, "episode {j}, offset {}", ep.offset);
        for w in got.windows(2) {
            assert_eq!(w[1] - w[0], u);
        }
        // the kept transitions are the real ones at those steps
        for t in &ep.transitions {
            assert_eq!(t.obs, obs(j, t.index));
            assert_eq!(t.action, act(j, t.index));
            assert_eq!(t.next_obs, obs(j, t.index + 1));
        }
        // nothing of the episode is lost before the first kept step beyond one stride
        if let Some(first) = got.first() {
            assert!(*first < u);
        }
    }
    // per-episode offsets differ within one seed (all equal would mean one draw reused)
    let offsets: Vec<usize> = set.episodes.iter().map(|e| e.offset).collect();
    assert!(offsets.windows(2).any(|w| w[0] != w[1]), "{offsets:?}");
}

#[test]
fn a_short_episode_without_transitions_at_its_offset_warns() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    // episode 4 has 12 transitions: find a seed whose offset for it is >= 12
    let seed = (0..1000u64)
        .find(|&s| subsample_offset(s, 4, 20) >= 12)
        .unwrap();
    let set = DemoSet::load(&bag, &opts(5, 20, seed)).unwrap();
    assert!(set.episodes[4].transitions.is_empty());
    assert!(
        set.warnings.iter().any(|w| w.contains("episode 4")
            && w.contains("12 transition(s)")
            && w.contains("no transitions")),
        "{:?}",
        set.warnings
    );
    // its return still counts
    assert!((set.episodes[4].expert_return - expert_return(4)).abs() < 1e-9);
}

#[test]
fn a_seed_reproduces_and_seeds_differ() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    let a = DemoSet::load(&bag, &opts(LENGTHS.len(), 20, 7)).unwrap();
    let b = DemoSet::load(&bag, &opts(LENGTHS.len(), 20, 7)).unwrap();
    assert_eq!(a, b);
    let offsets = |s: &DemoSet| s.episodes.iter().map(|e| e.offset).collect::<Vec<_>>();
    let others: Vec<Vec<usize>> = (8..12)
        .map(|seed| offsets(&DemoSet::load(&bag, &opts(LENGTHS.len(), 20, seed)).unwrap()))
        .collect();
    assert!(others.iter().all(|o| *o != offsets(&a)), "{others:?}");
    // episode j's offset does not depend on N
    let fewer = DemoSet::load(&bag, &opts(3, 20, 7)).unwrap();
    assert_eq!(offsets(&fewer), offsets(&a)[..3]);
}

#[test]
fn fewer_complete_episodes_than_asked_says_how_many_there_are() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    let err = DemoSet::load(&bag, &DemoOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            DemoError::NotEnoughEpisodes {
                available: 7,
                requested: 10,
                dropped: 0,
                ..
            }
        ),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("7 complete episode(s)") && text.contains("10"),
        "{text}"
    );
}

fn dim(err: &DemoError) -> &DimensionMismatch {
    match err {
        DemoError::Dimension(d) => d,
        other => panic!("expected a dimension error, got {other:?}"),
    }
}

#[test]
fn dimension_mismatch_names_bag_topic_env_and_both_dims() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    let err = DemoSet::load(
        &bag,
        &DemoOptions {
            expect_obs_dim: Some(11),
            env_name: Some("Hopper-v3".into()),
            ..opts(2, 20, 0)
        },
    )
    .unwrap_err();
    let d = dim(&err);
    assert_eq!(
        (d.what, d.expected, d.found, d.index),
        ("observation", 11, 3, 0)
    );
    let text = err.to_string();
    for part in [
        bag.display().to_string().as_str(),
        DEFAULT_TOPIC,
        "Hopper-v3",
        "dimension 11",
        "dimension 3",
        "observation",
    ] {
        assert!(text.contains(part), "{part:?} not in: {text}");
    }

    let err = DemoSet::load(
        &bag,
        &DemoOptions {
            expect_obs_dim: Some(3),
            expect_act_dim: Some(6),
            env_name: Some("Hopper-v3".into()),
            ..opts(2, 20, 0)
        },
    )
    .unwrap_err();
    let text = err.to_string();
    // the first action is in message 1 (step 1)
    let d = dim(&err);
    assert_eq!((d.what, d.expected, d.found, d.index), ("action", 6, 2, 1));
    assert!(
        text.contains("action dimension 6") && text.contains("dimension 2"),
        "{text}"
    );

    // the right dims load
    let ok = DemoSet::load(
        &bag,
        &DemoOptions {
            expect_obs_dim: Some(3),
            expect_act_dim: Some(2),
            env_name: Some("Hopper-v3".into()),
            ..opts(2, 20, 0)
        },
    );
    assert!(ok.is_ok(), "{ok:?}");
}

#[test]
fn a_dimension_that_changes_inside_the_bag_is_an_error_even_without_expectations() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("mixed");
    let mut w = DemoBagWriter::create(&dir, writer_options(None)).unwrap();
    w.write_episode(&episode(0, 5, EpisodeEnd::Truncated))
        .unwrap();
    let mut bad = episode(1, 5, EpisodeEnd::Truncated);
    bad.observations[3].push(9.0);
    w.write_episode(&bad).unwrap();
    w.finish().unwrap();
    let err = DemoSet::load(&dir, &opts(2, 1, 0)).unwrap_err();
    // episode 0 is messages 0..=5, episode 1 starts at 6; its step 3 is message 9
    let d = dim(&err);
    assert_eq!(
        (d.what, d.expected, d.found, d.index, d.episode, d.step),
        ("observation", 3, 4, 9, 1, 3)
    );
    assert!(err.to_string().contains("the env"), "{err}");
    assert!(err.to_string().contains("first observation"), "{err}");
}

#[test]
fn missing_topic_lists_the_topics_there_are() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("two_topics");
    let mut w = DemoBagWriter::create(&dir, writer_options(None)).unwrap();
    w.write_episode(&episode(0, 3, EpisodeEnd::Terminated))
        .unwrap();
    let chatter = w
        .bag_mut()
        .add_topic(TopicSpec::new(
            "/chatter",
            "std_msgs/msg/String",
            ros2msg_schema("string data", &[]),
        ))
        .unwrap();
    let cdr = liayn_bag::cdr::CdrWriter::new().string("hi").finish();
    w.bag_mut()
        .write(chatter, 1_717_000_100_000_000_000, &cdr)
        .unwrap();
    w.finish().unwrap();

    let err = DemoSet::load(
        &dir,
        &DemoOptions {
            topic: "/w1/step".into(),
            ..opts(1, 20, 0)
        },
    )
    .unwrap_err();
    assert!(matches!(err, DemoError::NoSuchTopic { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("/w1/step"), "{text}");
    assert!(text.contains("/w0/step (liayn_msgs/msg/EnvStep)"), "{text}");
    assert!(text.contains("/chatter (std_msgs/msg/String)"), "{text}");

    // a topic of another type
    let err = DemoSet::load(
        &dir,
        &DemoOptions {
            topic: "/chatter".into(),
            ..opts(1, 20, 0)
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, DemoError::WrongType { found, .. } if found == "std_msgs/msg/String"),
        "{err:?}"
    );
    // the EnvStep topic still loads beside the other one
    assert_eq!(
        DemoSet::load(&dir, &opts(1, 1, 0)).unwrap().episodes[0].len,
        3
    );
}

#[test]
fn written_bag_carries_the_envstep_schema_qos_and_env_and_a_custom_topic() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("custom");
    write_pool(
        &dir,
        DemoWriterOptions {
            topic: "/w2/step".into(),
            ..writer_options(Some("Walker2d-v3"))
        },
    );
    let reader = BagReader::open(&dir, ReadMode::Strict).unwrap();
    let topic = reader.topic("/w2/step").unwrap();
    assert_eq!(topic.type_name, EnvStep::TYPE_NAME);
    assert_eq!(topic.schema.text, EnvStep::schema_text());
    assert_eq!(topic.schema.encoding, "ros2msg");
    assert_eq!(topic.offered_qos_profiles.len(), 1);
    assert_eq!(topic.offered_qos_profiles[0].depth, 64);
    let expected_messages: usize = LENGTHS.iter().map(|l| l + 1).sum();
    assert_eq!(topic.message_count, expected_messages as u64);
    assert_eq!(
        reader
            .metadata()
            .unwrap()
            .custom_data
            .get("liayn_env")
            .map(String::as_str),
        Some("Walker2d-v3")
    );
    // messages decode and carry the running return
    let msgs: Vec<EnvStep> = reader
        .messages_on(&["/w2/step"])
        .unwrap()
        .map(|m| decode_env_step(&m.unwrap().data).unwrap())
        .collect();
    let last0 = &msgs[LENGTHS[0]];
    assert!(last0.terminated && !last0.truncated);
    assert!((last0.episode_return - expert_return(0)).abs() < 1e-9);
    assert_eq!(msgs[LENGTHS[0] + 1].step, 0);
    assert_eq!(msgs[LENGTHS[0] + 1].episode, 1);

    let set = DemoSet::load(
        &dir,
        &DemoOptions {
            topic: "/w2/step".into(),
            env_name: Some("Walker2d-v3".into()),
            ..opts(2, 20, 0)
        },
    )
    .unwrap();
    assert_eq!(set.episodes.len(), 2);
    assert!(set.to_string().contains("Walker2d-v3"), "{set}");

    // demonstrations of another env are refused
    let err = DemoSet::load(
        &dir,
        &DemoOptions {
            topic: "/w2/step".into(),
            env_name: Some("HalfCheetah-v3".into()),
            ..opts(2, 20, 0)
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, DemoError::EnvMismatch { recorded, expected, .. }
            if recorded == "Walker2d-v3" && expected == "HalfCheetah-v3"),
        "{err:?}"
    );

    // a bare .mcap has no metadata.yaml: the env comes from the embedded bag information
    let mcap = dir.join("custom_0.mcap");
    let err = DemoSet::load(
        &mcap,
        &DemoOptions {
            topic: "/w2/step".into(),
            env_name: Some("HalfCheetah-v3".into()),
            ..opts(2, 20, 0)
        },
    )
    .unwrap_err();
    assert!(matches!(err, DemoError::EnvMismatch { .. }), "{err:?}");
}

/// Copies a bag folder and cuts its `.mcap` to `len` bytes.
fn cut_copy(src: &Path, dst: &Path, len: u64) -> PathBuf {
    std::fs::create_dir_all(dst).unwrap();
    for entry in std::fs::read_dir(src).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dst.join(entry.file_name())).unwrap();
    }
    let mcap = std::fs::read_dir(dst)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap();
    let f = std::fs::OpenOptions::new().write(true).open(&mcap).unwrap();
    f.set_len(len).unwrap();
    dst.to_path_buf()
}

#[test]
fn a_truncated_bag_loads_leniently_without_its_partial_episode_and_warns() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("full");
    write_pool(
        &dir,
        DemoWriterOptions {
            bag: WriterOptions {
                chunk_size: 2048,
                compression: ChunkCompression::None,
                ..WriterOptions::default()
            },
            ..writer_options(None)
        },
    );
    let mcap = dir.join("full_0.mcap");
    let size = std::fs::metadata(&mcap).unwrap().len();

    // cut at 60% and then forward until the recovered data ends mid-episode inside
    // episode 3 or later (so at least 3 episodes are complete)
    let mut found = None;
    for i in 0..200u64 {
        let len = size * 6 / 10 + i * 37;
        let cut = cut_copy(&dir, &tmp.path().join(format!("cut{i}")), len);
        let reader = BagReader::open(&cut, ReadMode::Lenient).unwrap();
        assert_eq!(reader.truncations().len(), 1);
        let last = reader
            .messages_on(&[DEFAULT_TOPIC])
            .unwrap()
            .last()
            .map(|m| decode_env_step(&m.unwrap().data).unwrap())
            .unwrap();
        if !last.is_last() && last.episode >= 3 {
            found = Some((cut, last));
            break;
        }
    }
    let (cut, last) = found.expect("no cut point ends mid-episode");
    let complete = last.episode as usize;

    // strict refuses the cut file
    let err = DemoSet::load(&cut, &opts(1, 20, 0)).unwrap_err();
    assert!(
        matches!(err, DemoError::Bag(Error::Truncated { .. })),
        "{err:?}"
    );

    // lenient: every complete episode, not the partial one, and says so
    let lenient = |n| DemoOptions {
        read_mode: ReadMode::Lenient,
        ..opts(n, 1, 0)
    };
    let set = DemoSet::load(&cut, &lenient(complete)).unwrap();
    assert_eq!(set.episodes.len(), complete);
    for (e, ep) in set.episodes.iter().enumerate() {
        assert_eq!(ep.len, LENGTHS[e]);
    }
    assert_eq!(set.episodes_in_bag, complete);
    assert_eq!(set.dropped_episodes, 1);
    let text = set.warnings.join("\n");
    assert!(text.contains("truncated at byte"), "{text}");
    assert!(
        text.contains(&format!("the bag ends in the middle of episode {complete}"))
            && text.contains("incomplete episode was dropped"),
        "{text}"
    );

    // one more than there is
    let err = DemoSet::load(&cut, &lenient(complete + 1)).unwrap_err();
    assert!(
        matches!(err, DemoError::NotEnoughEpisodes { available, dropped: 1, .. } if available == complete),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .contains("1 incomplete episode(s) were dropped"),
        "{err}"
    );
}

#[test]
fn a_finished_bag_that_stops_mid_episode_drops_it_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("stopped");
    let mut w = DemoBagWriter::create(&dir, writer_options(None)).unwrap();
    w.write_episode(&episode(0, 30, EpisodeEnd::Truncated))
        .unwrap();
    w.write_episode(&episode(1, 17, EpisodeEnd::Terminated))
        .unwrap();
    w.write_episode(&episode(2, 9, EpisodeEnd::Unfinished))
        .unwrap();
    w.finish().unwrap();

    let err = DemoSet::load(&dir, &opts(3, 1, 0)).unwrap_err();
    assert!(
        matches!(
            err,
            DemoError::NotEnoughEpisodes {
                available: 2,
                requested: 3,
                dropped: 1,
                ..
            }
        ),
        "{err:?}"
    );
    let set = DemoSet::load(&dir, &opts(2, 1, 0)).unwrap();
    assert_eq!(set.episodes.len(), 2);
    assert!(set.episodes[1].terminated);
    assert_eq!((set.episodes_in_bag, set.dropped_episodes), (2, 1));
    assert_eq!(set.warnings.len(), 1, "{:?}", set.warnings);
    let w = &set.warnings[0];
    assert!(
        w.contains("the bag ends in the middle of episode 2")
            && w.contains("message 49")
            && w.contains("9 step(s) so far"),
        "{w}"
    );
}

#[test]
fn leading_partial_and_abandoned_episodes_are_dropped_with_warnings() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ragged");
    let mut w = DemoBagWriter::create(&dir, writer_options(None)).unwrap();
    // recording started in the middle of episode 7
    for k in 40..43 {
        w.write_step(&step_msg(7, k, None)).unwrap();
    }
    w.write_step(&step_msg(7, 43, Some(EpisodeEnd::Truncated)))
        .unwrap();
    // episode 8 is reset after 2 steps
    for k in 0..3 {
        w.write_step(&step_msg(8, k, None)).unwrap();
    }
    // episode 9 is complete
    for k in 0..5 {
        w.write_step(&step_msg(9, k, None)).unwrap();
    }
    w.write_step(&step_msg(9, 5, Some(EpisodeEnd::Terminated)))
        .unwrap();
    // and the bag ends in episode 10
    for k in 0..2 {
        w.write_step(&step_msg(10, k, None)).unwrap();
    }
    w.finish().unwrap();

    let set = DemoSet::load(&dir, &opts(1, 1, 0)).unwrap();
    assert_eq!(set.episodes.len(), 1);
    assert_eq!((set.episodes_in_bag, set.dropped_episodes), (1, 3));
    let ep = &set.episodes[0];
    assert_eq!((ep.episode, ep.len), (9, 5));
    assert_eq!(ep.transitions[2].obs, obs(9, 2));
    assert!(ep.terminated && !ep.truncated);
    let text = set.warnings.join("\n");
    assert!(
        text.contains("4 message(s) before the first step 0"),
        "{text}"
    );
    assert!(
        text.contains("episode 8") && text.contains("abandoned after 2 step(s)"),
        "{text}"
    );
    assert!(text.contains("middle of episode 10"), "{text}");
    assert_eq!(set.warnings.len(), 3, "{text}");

    let err = DemoSet::load(&dir, &opts(2, 1, 0)).unwrap_err();
    assert!(
        matches!(
            err,
            DemoError::NotEnoughEpisodes {
                available: 1,
                dropped: 3,
                ..
            }
        ),
        "{err:?}"
    );
}

/// Writes the given steps and loads one episode.
fn load_steps(
    tmp: &tempfile::TempDir,
    name: &str,
    steps: &[EnvStep],
) -> Result<DemoSet, DemoError> {
    let dir = tmp.path().join(name);
    let mut w = DemoBagWriter::create(&dir, writer_options(None)).unwrap();
    for s in steps {
        w.write_step(s).unwrap();
    }
    w.finish().unwrap();
    DemoSet::load(&dir, &opts(1, 1, 0))
}

#[test]
fn inconsistent_sequences_are_errors_that_say_where() {
    let tmp = tempfile::tempdir().unwrap();
    let t0 = DemoWriterOptions::default().start_time_ns;
    let period = DemoWriterOptions::default().step_period_ns;

    // a skipped step
    let err = load_steps(
        &tmp,
        "gap",
        &[
            step_msg(0, 0, None),
            step_msg(0, 1, None),
            step_msg(0, 3, None),
        ],
    )
    .unwrap_err();
    assert!(
        matches!(&err, DemoError::Sequence { index: 2, episode: 0, step: 3, log_time, .. }
            if *log_time == t0 + 2 * period),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("message 2") && text.contains("expected step 2"),
        "{text}"
    );
    assert!(text.contains(DEFAULT_TOPIC), "{text}");

    // a repeated step with other content (an exact copy is a re-send, see below)
    let mut other = step_msg(0, 1, None);
    other.observation[0] += 1.0;
    let err = load_steps(
        &tmp,
        "repeat",
        &[step_msg(0, 0, None), step_msg(0, 1, None), other],
    )
    .unwrap_err();
    assert!(
        matches!(err, DemoError::Sequence { index: 2, .. }),
        "{err:?}"
    );

    // the episode number changes without a step 0
    let err = load_steps(
        &tmp,
        "renumbered",
        &[
            step_msg(0, 0, None),
            step_msg(0, 1, None),
            step_msg(1, 2, None),
        ],
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("episode number changed from 0 to 1"),
        "{err}"
    );

    // a step > 0 right after an episode ended: an error although the one episode asked for
    // is complete before it (the whole topic is checked)
    let err = load_steps(
        &tmp,
        "after_end",
        &[
            step_msg(0, 0, None),
            step_msg(0, 1, Some(EpisodeEnd::Truncated)),
            step_msg(0, 2, None),
        ],
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            DemoError::Sequence {
                index: 2,
                step: 2,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("should be step 0"), "{err}");

    // step 0 marked as the end
    let err = load_steps(
        &tmp,
        "empty",
        &[step_msg(0, 0, Some(EpisodeEnd::Terminated))],
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            DemoError::Sequence {
                index: 0,
                step: 0,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn a_recorded_return_that_disagrees_with_the_rewards_warns() {
    let tmp = tempfile::tempdir().unwrap();
    let mut last = step_msg(0, 2, Some(EpisodeEnd::Truncated));
    let sum = last.episode_return;
    let set = load_steps(
        &tmp,
        "agree",
        &[step_msg(0, 0, None), step_msg(0, 1, None), last.clone()],
    )
    .unwrap();
    assert!(set.warnings.is_empty(), "{:?}", set.warnings);
    last.episode_return += 1.0;
    let set = load_steps(
        &tmp,
        "disagree",
        &[step_msg(0, 0, None), step_msg(0, 1, None), last],
    )
    .unwrap();
    assert_eq!(set.episodes[0].expert_return, sum);
    assert_eq!(set.warnings.len(), 1);
    assert!(
        set.warnings[0].contains("episode_return"),
        "{:?}",
        set.warnings
    );
}

#[test]
fn a_payload_that_is_not_an_envstep_names_its_index_and_time() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("garbage");
    let mut w = DemoBagWriter::create(&dir, writer_options(None)).unwrap();
    w.write_step(&step_msg(0, 0, None)).unwrap();
    w.write_step(&step_msg(0, 1, None)).unwrap();
    // a std_msgs/String where an EnvStep belongs, at a receive time of its own
    let t = w.next_log_time() + 1234;
    w.write_raw_at(t, &liayn_bag::cdr::CdrWriter::new().string("oops").finish())
        .unwrap();
    assert_eq!(
        w.next_log_time(),
        t + DemoWriterOptions::default().step_period_ns
    );
    w.write_step(&step_msg(0, 2, Some(EpisodeEnd::Truncated)))
        .unwrap();
    w.finish().unwrap();
    let err = DemoSet::load(&dir, &opts(1, 1, 0)).unwrap_err();
    assert!(
        matches!(&err, DemoError::Decode { index: 2, log_time, .. } if *log_time == t),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("message 2") && text.contains(&t.to_string()),
        "{text}"
    );
    assert!(
        text.contains("does not decode as liayn_msgs/msg/EnvStep"),
        "{text}"
    );
}

#[test]
fn bad_options_and_bad_episodes_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let bag = pool(&tmp, "pool");
    for (o, name) in [
        (opts(0, 20, 0), "num_episodes"),
        (opts(1, 0, 0), "subsample_every"),
    ] {
        let err = DemoSet::load(&bag, &o).unwrap_err();
        assert!(
            matches!(err, DemoError::InvalidOption { option, .. } if option == name),
            "{err:?}"
        );
    }
    let mut w = DemoBagWriter::create(tmp.path().join("bad"), writer_options(None)).unwrap();
    let mut e = episode(0, 4, EpisodeEnd::Terminated);
    e.rewards.pop();
    assert!(matches!(
        w.write_episode(&e),
        Err(DemoError::BadEpisode { .. })
    ));
    let empty = EpisodeRecord {
        observations: vec![obs(0, 0)],
        actions: vec![],
        rewards: vec![],
        end: EpisodeEnd::Terminated,
    };
    assert!(matches!(
        w.write_episode(&empty),
        Err(DemoError::BadEpisode { .. })
    ));
    // a bag that does not exist
    let err = DemoSet::load(tmp.path().join("nope"), &opts(1, 20, 0)).unwrap_err();
    assert!(
        matches!(err, DemoError::Bag(Error::NotFound { .. })),
        "{err:?}"
    );
}

#[test]
fn the_simulators_resends_are_one_step_each_and_counted() {
    let tmp = tempfile::tempdir().unwrap();
    // Step 0 re-sent twice before an agent answered, step 2 once.
    let steps = [
        step_msg(0, 0, None),
        step_msg(0, 0, None),
        step_msg(0, 0, None),
        step_msg(0, 1, None),
        step_msg(0, 2, None),
        step_msg(0, 2, None),
        step_msg(0, 3, Some(EpisodeEnd::Truncated)),
    ];
    let set = load_steps(&tmp, "resent", &steps).unwrap();
    assert_eq!(set.resent_messages, 3);
    assert_eq!((set.episodes_in_bag, set.dropped_episodes), (1, 0));
    let ep = &set.episodes[0];
    assert_eq!(ep.len, 3);
    let firsts: Vec<&[f64]> = ep.transitions.iter().map(|t| t.obs.as_slice()).collect();
    assert_eq!(firsts, [obs(0, 0).as_slice(), &obs(0, 1), &obs(0, 2)]);
    assert!(set.warnings.is_empty(), "{:?}", set.warnings);
}
