//! Short real runs on InvertedDoublePendulum: TD3 on the task reward and SAM imitation
//! complete and write their run directory; the same seed gives the same metrics; a run
//! resumed from a checkpoint is bit-identical to one that was never interrupted.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use liayn_train::checkpoint;
use liayn_train::config::{Mode, TrainConfig};
use liayn_train::metrics::{COLUMNS, TIMING_COLUMNS};
use liayn_train::{resume, train, RunOptions};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("liayn_train_it_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(dir: &Path) -> RunOptions {
    RunOptions {
        run_dir: dir.to_owned(),
        progress: false,
        log: false,
    }
}

/// Small networks and batches, 2 workers: seconds per run.
fn small(mode: Mode) -> TrainConfig {
    TrainConfig {
        env: "InvertedDoublePendulum".into(),
        mode,
        seed: 3,
        workers: 2,
        total_env_steps: 400,
        wall_clock_hours: 0.0,
        batch_size: 16,
        n_step: 3,
        replay_capacity: 1000,
        actor_hidden: vec![32, 24],
        critic_hidden: vec![32, 24],
        d_hidden: vec![16, 16],
        param_noise_every: 5,
        eval_every: 10,
        eval_episodes: 2,
        checkpoint_every: 0,
        demo_count: 3,
        demo_subsample: 5,
        ..TrainConfig::default()
    }
}

/// The TD3 run every imitation test takes its expert from (built once).
fn expert() -> &'static PathBuf {
    static EXPERT: OnceLock<PathBuf> = OnceLock::new();
    EXPERT.get_or_init(|| {
        let dir = tmp("expert");
        let cfg = TrainConfig {
            total_env_steps: 600,
            ..small(Mode::TaskReward)
        };
        train(cfg, &opts(&dir)).unwrap();
        dir
    })
}

fn imitation() -> TrainConfig {
    TrainConfig {
        demo_path: expert().display().to_string(),
        ..small(Mode::Imitation)
    }
}

/// The CSV without the timing columns.
fn metrics(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header, COLUMNS);
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !TIMING_COLUMNS.contains(&header[i]))
        .collect();
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| v[i].to_owned()).collect()
        })
        .collect()
}

fn column(rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let keep: Vec<&str> = COLUMNS
        .iter()
        .copied()
        .filter(|c| !TIMING_COLUMNS.contains(c))
        .collect();
    let i = keep.iter().position(|c| *c == name).unwrap();
    rows.iter()
        .map(|r| r[i].parse::<f64>().unwrap_or(f64::NAN))
        .collect()
}

fn check_run_dir(dir: &Path, rows: usize) {
    let m = metrics(dir);
    assert_eq!(m.len(), rows, "rows in metrics.csv");
    let png = std::fs::read(dir.join("learning_curve.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 10_000,
        "a plot with text and lines, not a blank image: {} bytes",
        png.len()
    );
    let ckpt = checkpoint::resolve(dir).unwrap();
    assert!(ckpt.join("state.safetensors").is_file() && ckpt.join("manifest.json").is_file());
    assert!(dir.join("params.yaml").is_file());
    let ret = column(&m, "eval_return_mean");
    assert!(ret.iter().all(|r| r.is_finite() && *r > 0.0), "{ret:?}");
    assert!(column(&m, "critic_loss").iter().all(|x| x.is_finite()));
}

#[test]
fn td3_run_writes_csv_png_and_checkpoint() {
    let dir = expert();
    // 600 steps, 4 per iteration, a row every 10 iterations.
    check_run_dir(dir, 15);
    let m = metrics(dir);
    assert!(
        column(&m, "d_loss").iter().all(|x| x.is_nan()),
        "no discriminator in task_reward mode"
    );
    assert!(column(&m, "reward_mean").iter().all(|x| x.is_finite()));
    // The checkpoint's policy loads and acts inside the bounds.
    let p = checkpoint::Policy::load(dir).unwrap();
    let a = p.act(&[0.0; 11]).unwrap();
    assert!(a.len() == 1 && a[0].abs() <= 1.0);
}

#[test]
fn imitation_run_writes_csv_png_and_checkpoint() {
    let dir = tmp("imitation");
    let s = train(imitation(), &opts(&dir)).unwrap();
    assert_eq!((s.env_steps, s.iterations), (400, 100));
    check_run_dir(&dir, 10);
    let m = metrics(&dir);
    for c in [
        "d_loss",
        "d_expert",
        "d_agent",
        "penalty",
        "penalty_grad_norm",
        "eval_c_validity",
        "reward_mean",
    ] {
        assert!(column(&m, c).iter().all(|x| x.is_finite()), "{c}");
    }
    // D learns to tell the expert from the agent.
    let (de, da) = (column(&m, "d_expert"), column(&m, "d_agent"));
    assert!(
        de.last().unwrap() > da.last().unwrap(),
        "D(expert) {de:?} D(agent) {da:?}"
    );
    // The task reward is stored nowhere a learner reads in imitation mode.
    let t = checkpoint::load(&dir, |_| {}).unwrap();
    assert!(t.workers.iter().all(|w| w.task_rewards.is_none()));
    assert!(t.expert.as_ref().unwrap().rows > 0);
}

#[test]
fn same_seed_same_metrics_other_seed_other_metrics() {
    let (a, b, c) = (tmp("seed_a"), tmp("seed_b"), tmp("seed_c"));
    train(imitation(), &opts(&a)).unwrap();
    train(imitation(), &opts(&b)).unwrap();
    train(
        TrainConfig {
            seed: 4,
            ..imitation()
        },
        &opts(&c),
    )
    .unwrap();
    let (ma, mb, mc) = (metrics(&a), metrics(&b), metrics(&c));
    assert_eq!(ma, mb, "same seed, different metrics");
    assert_ne!(ma, mc, "another seed gave the same metrics");
}

fn actor_bits(dir: &Path) -> Vec<u32> {
    let p = checkpoint::Policy::load(dir).unwrap();
    p.actor
        .params()
        .to_flat()
        .unwrap()
        .iter()
        .map(|&x| (x as f32).to_bits())
        .collect()
}

/// A run stopped after 25 iterations (mid-episode for some worker, mid-way between two
/// metric rows) and resumed in a new trainer reproduces the uninterrupted run bit for bit.
#[test]
fn resume_is_bit_identical_to_an_uninterrupted_run() {
    for mode in [Mode::Imitation, Mode::TaskReward] {
        let base = match mode {
            Mode::Imitation => imitation(),
            Mode::TaskReward => small(Mode::TaskReward),
        };
        let (full, part) = (
            tmp(&format!("full_{mode:?}")),
            tmp(&format!("part_{mode:?}")),
        );
        train(
            TrainConfig {
                total_env_steps: 200,
                ..base.clone()
            },
            &opts(&full),
        )
        .unwrap();
        train(
            TrainConfig {
                total_env_steps: 100,
                ..base.clone()
            },
            &opts(&part),
        )
        .unwrap();
        let t = checkpoint::load(&part, |_| {}).unwrap();
        assert_eq!(t.iteration, 25);
        assert!(
            t.workers.iter().any(|w| !w.episode_actions.is_empty()),
            "checkpoint not mid-episode"
        );
        let s = resume(&part, Some(200), false, false).unwrap();
        assert_eq!(s.env_steps, 200);
        assert_eq!(
            metrics(&part),
            metrics(&full),
            "{mode:?}: resumed metrics differ"
        );
        assert_eq!(metrics(&full).len(), 5);
        assert_eq!(
            actor_bits(&part),
            actor_bits(&full),
            "{mode:?}: resumed actor differs"
        );
    }
}

#[test]
fn a_bad_resume_path_is_named() {
    let e = checkpoint::resolve(Path::new("/nonexistent/run"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("/nonexistent/run"), "{e}");
}
