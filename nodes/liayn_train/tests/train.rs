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
        fm_hidden: vec![16, 16],
        ..small(Mode::Imitation)
    }
}

/// SAM with PURPLE, at a tau low enough that kappa < 1 happens in a short run.
fn purple() -> TrainConfig {
    TrainConfig {
        purple_enabled: true,
        purple_tau: 0.5,
        ..imitation()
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
        "fm_loss",
    ] {
        assert!(column(&m, c).iter().all(|x| x.is_finite()), "{c}");
    }
    // Every Lipschitz diagnostic, the forward model on by default; the bounds and kappa below.
    for c in COLUMNS[liayn_train::metrics::COLUMNS_V1..]
        .iter()
        .filter(|c| !c.contains("bound") && !c.contains("kappa") && !["purple_sigma", "actor_bc_loss"].contains(*c))
    {
        assert!(column(&m, c).iter().all(|x| x.is_finite()), "{c}");
    }
    // The bounds are +inf where the premise gamma^2 C < 1 fails, finite where it holds.
    for c in ["eval_q_lipschitz_bound", "eval_q_lipschitz_bound_corrected"] {
        assert!(column(&m, c).iter().all(|x| !x.is_nan() && *x > 0.0), "{c}");
    }
    for (b, p) in column(&m, "eval_q_lipschitz_bound")
        .iter()
        .zip(column(&m, "eval_premise_holds"))
    {
        assert_eq!(b.is_finite(), p == 1.0, "bound {b} premise {p}");
    }
    for c in ["kappa_mean", "kappa_min", "purple_sigma", "eval_kappa_mean"] {
        assert!(
            column(&m, c).iter().all(|x| x.is_nan()),
            "{c} without PURPLE"
        );
    }
    // Orderings every row must satisfy: min <= mean <= max, p90 <= max, H = gamma^2 G^2 ...
    let at = |c: &str| column(&m, c);
    for (lo, hi) in [
        ("eval_c_validity_min", "eval_c_validity"),
        ("eval_grad_d_norm_mean", "eval_grad_d_norm_max"),
        ("eval_g_mean", "eval_g_max"),
        ("eval_g_p90", "eval_g_max"),
        ("eval_h_mean", "eval_h_max"),
        ("eval_actor_jacobian_mean", "eval_actor_jacobian_max"),
        ("eval_q_grad_norm_mean", "eval_q_grad_norm_max"),
    ] {
        assert!(
            at(lo).iter().zip(at(hi)).all(|(a, b)| *a <= b),
            "{lo} <= {hi}"
        );
    }
    assert!(at("eval_c_validity").iter().all(|c| *c > 0.0 && *c <= 1.0));
    // gamma^2 C = gamma^2 max(G)^2 max(1, max(M)^2), from the row's own maxima.
    for ((c, g), a) in at("eval_gamma_sq_c")
        .iter()
        .zip(at("eval_g_max"))
        .zip(at("eval_actor_jacobian_max"))
    {
        let want = 0.99f64.powi(2) * g * g * (a * a).max(1.0);
        assert!((c - want).abs() <= 1e-9 * want, "{c} vs {want}");
    }
    // The forward model learns: its regression loss falls.
    let fm = at("fm_loss");
    assert!(fm.last().unwrap() < fm.first().unwrap(), "fm_loss {fm:?}");
    // D learns to tell the expert from the agent.
    let (de, da) = (column(&m, "d_expert"), column(&m, "d_agent"));
    assert!(
        de.last().unwrap() > da.last().unwrap(),
        "D(expert) {de:?} D(agent) {da:?}"
    );
    // The task reward is stored nowhere a learner reads in imitation mode.
    let t = checkpoint::load(&dir, |_| {}).unwrap();
    assert!(!t.replays_hold_task_rewards());
    assert!(t.expert_pairs() > 0);
}

/// `actor.bc_weight`: the actor's error on the demonstrations' actions, logged as
/// `actor_bc_loss`, falls over a short run; without it the column stays empty.
#[test]
fn the_behaviour_cloning_term_pulls_the_actor_to_the_demonstrations_and_is_logged() {
    let dir = tmp("bc_term");
    train(TrainConfig { actor_bc_weight: 10.0, total_env_steps: 800, ..imitation() }, &opts(&dir)).unwrap();
    let bc = column(&metrics(&dir), "actor_bc_loss");
    assert!(bc.iter().all(|x| x.is_finite() && *x >= 0.0), "{bc:?}");
    let (first, last) = (bc[0], bc[bc.len() - 1]);
    assert!(last < 0.5 * first, "the error on the demonstrations falls: {first} -> {last} ({bc:?})");
    let plain = tmp("bc_term_off");
    train(TrainConfig { total_env_steps: 800, ..imitation() }, &opts(&plain)).unwrap();
    assert!(column(&metrics(&plain), "actor_bc_loss").iter().all(|x| x.is_nan()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&plain);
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

/// Runs `base` for 200 env steps into one directory and for 100 into another: `(full, half)`.
fn full_and_half(base: &TrainConfig, name: &str) -> (PathBuf, PathBuf) {
    let (full, half) = (tmp(&format!("full_{name}")), tmp(&format!("part_{name}")));
    for (dir, steps) in [(&full, 200), (&half, 100)] {
        let cfg = TrainConfig {
            total_env_steps: steps,
            ..base.clone()
        };
        train(cfg, &opts(dir)).unwrap();
    }
    (full, half)
}

/// A run stopped after 25 iterations (mid-episode for some worker, mid-way between two
/// metric rows) and resumed in a new trainer reproduces the uninterrupted run bit for bit.
#[test]
fn resume_is_bit_identical_to_an_uninterrupted_run() {
    for mode in [Mode::Imitation, Mode::TaskReward] {
        let base = match mode {
            Mode::Imitation => imitation(),
            Mode::TaskReward | Mode::BehaviourCloning | Mode::Gail => small(Mode::TaskReward),
        };
        let (full, part) = full_and_half(&base, &format!("{mode:?}"));
        let t = checkpoint::load(&part, |_| {}).unwrap();
        assert_eq!(t.iterations(), 25);
        assert!(
            t.mid_episode(),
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

/// The same, with the forward model and PURPLE on (per pair and per batch): f_psi's weights
/// and Adam state and PURPLE's running moments resume exactly.
#[test]
fn resume_is_bit_identical_with_forward_model_and_purple() {
    use liayn_core::purple::KappaMode;
    for kappa in [KappaMode::PerPair, KappaMode::BatchScalar] {
        let base = TrainConfig {
            purple_kappa: kappa,
            ..purple()
        };
        let (full, part) = full_and_half(&base, &format!("purple_{kappa:?}"));
        let t = checkpoint::load(&part, |_| {}).unwrap();
        assert!(t.forward_model().is_some() && t.purple().is_some());
        assert!(t.purple().unwrap().moments().count() > 0.0);
        resume(&part, Some(200), false, false).unwrap();
        let m = metrics(&full);
        assert_eq!(metrics(&part), m, "{kappa:?}: resumed metrics differ");
        assert_eq!(
            actor_bits(&part),
            actor_bits(&full),
            "{kappa:?}: resumed actor differs"
        );
        // PURPLE acted: kappa below 1 somewhere, never below kappa_min.
        let (kmean, kmin) = (column(&m, "kappa_mean"), column(&m, "kappa_min"));
        assert!(kmin.iter().all(|k| *k >= 0.7 && *k <= 1.0), "{kmin:?}");
        assert!(kmean.iter().any(|k| *k < 1.0), "{kmean:?}");
        assert!(column(&m, "purple_sigma")
            .iter()
            .all(|x| x.is_finite() && *x > 0.0));
        assert!(column(&m, "eval_kappa_mean").iter().all(|x| x.is_finite()));
    }
}

/// The forward model is a pure observer without PURPLE: every other column of a SAM run is
/// the same with it on and off; PURPLE changes the run.
#[test]
fn forward_model_alone_changes_nothing_else() {
    let (on, off, with_purple) = (tmp("fm_on"), tmp("fm_off"), tmp("fm_purple"));
    let steps = 120;
    train(
        TrainConfig {
            total_env_steps: steps,
            ..imitation()
        },
        &opts(&on),
    )
    .unwrap();
    train(
        TrainConfig {
            total_env_steps: steps,
            fm_enabled: false,
            ..imitation()
        },
        &opts(&off),
    )
    .unwrap();
    train(
        TrainConfig {
            total_env_steps: steps,
            ..purple()
        },
        &opts(&with_purple),
    )
    .unwrap();
    let (a, b, c) = (metrics(&on), metrics(&off), metrics(&with_purple));
    let fm_cols = [
        "eval_g_mean",
        "eval_g_p90",
        "eval_g_max",
        "eval_h_mean",
        "eval_h_p90",
        "eval_h_max",
        "eval_gamma_sq_c",
        "eval_premise_holds",
        "eval_q_lipschitz_bound",
        "eval_q_lipschitz_bound_corrected",
        "fm_loss",
    ];
    for name in COLUMNS.iter().filter(|c| !TIMING_COLUMNS.contains(c)) {
        let (x, y) = (column(&a, name), column(&b, name));
        let same = x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits());
        if fm_cols.contains(name) {
            assert!(
                y.iter().all(|v| v.is_nan()),
                "{name} without the forward model"
            );
            assert!(
                x.iter().all(|v| !v.is_nan()),
                "{name} with the forward model"
            );
        } else {
            assert!(
                same,
                "{name} changed with the forward model: {x:?} vs {y:?}"
            );
        }
    }
    assert_eq!(actor_bits(&on), actor_bits(&off));
    assert_ne!(
        column(&a, "critic_loss"),
        column(&c, "critic_loss"),
        "PURPLE changed nothing"
    );
}

/// Sets the first value of tensor `name` of a safetensors file to `value` (f32).
fn poke_f32(file: &Path, name: &str, value: f32) {
    let mut bytes = std::fs::read(file).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let start = header[name]["data_offsets"][0].as_u64().unwrap() as usize + 8 + n;
    bytes[start..start + 4].copy_from_slice(&value.to_le_bytes());
    std::fs::write(file, bytes).unwrap();
}

/// A damaged newest checkpoint (a NaN or an absurd weight, a truncated file) is refused with
/// the file, the tensor and the problem, and resuming the run falls back to the previous one.
#[test]
fn damaged_checkpoints_are_refused_and_resume_falls_back_to_the_newest_intact_one() {
    let dir = tmp("damaged");
    let cfg = TrainConfig { checkpoint_every: 100, checkpoint_keep: 2, ..small(Mode::TaskReward) };
    train(cfg, &opts(&dir)).unwrap();
    let ckpts = dir.join("checkpoints");
    let (older, newest) = (ckpts.join("step_000000000300"), ckpts.join("step_000000000400"));
    assert!(older.is_dir() && newest.is_dir());
    assert_eq!(std::fs::read_to_string(ckpts.join("latest")).unwrap().trim(), "step_000000000400");
    assert!(!ckpts.join(".latest.tmp").exists(), "latest is renamed into place");
    let state = newest.join("state.safetensors");
    let intact = std::fs::read(&state).unwrap();
    let tensor = "actor/l0.weight";
    for (value, says) in [(f32::NAN, "is NaN"), (1e30, "beyond")] {
        std::fs::write(&state, &intact).unwrap();
        poke_f32(&state, tensor, value);
        let e = checkpoint::load(&newest, |_| {}).err().expect("a damaged checkpoint loads").to_string();
        assert!(e.contains("state.safetensors") && e.contains(tensor) && e.contains(says), "{e}");
        let (t, from) = checkpoint::load_newest_intact(&dir, |_| {}).unwrap();
        assert_eq!((from, t.env_steps()), (older.clone(), 300));
    }
    std::fs::write(&state, &intact[..intact.len() / 2]).unwrap();
    let (_, from) = checkpoint::load_newest_intact(&dir, |_| {}).unwrap();
    assert_eq!(from, older);
    // Resuming the run goes on from there; a checkpoint named itself has no fallback.
    let s = resume(&dir, Some(500), false, false).unwrap();
    assert_eq!(s.env_steps, 500);
    let last = checkpoint::resolve(&dir).unwrap();
    assert!(last.ends_with("step_000000000500"), "{}", last.display());
    std::fs::write(last.join("state.safetensors"), b"junk").unwrap();
    assert!(checkpoint::load_newest_intact(&last, |_| {}).is_err());
}

#[test]
fn a_resume_whose_latest_is_missing_empty_or_dangling_keeps_the_runs_settings() {
    // The settings a default config does not have: a resume that fell back to the
    // defaults (eval.every 10, checkpoint.every_env_steps 100000) would show them.
    let dir = tmp("latest_gone");
    let cfg = TrainConfig { checkpoint_every: 100, checkpoint_keep: 3, eval_every: 30, ..small(Mode::TaskReward) };
    train(cfg, &opts(&dir)).unwrap();
    let ckpts = dir.join("checkpoints");
    let latest = ckpts.join("latest");
    let newest = ckpts.join("step_000000000400");
    for (case, damage) in [
        ("missing", None),
        ("empty", Some("")),
        ("dangling", Some("step_000000009999")),
    ] {
        match damage {
            None => std::fs::remove_file(&latest).unwrap(),
            Some(name) => std::fs::write(&latest, name).unwrap(),
        }
        let (saved, from) = checkpoint::saved_config(&dir).unwrap();
        assert_eq!(from, newest, "{case}");
        assert_eq!((saved.eval_every, saved.checkpoint_every), (30, 100), "{case}");
        let (t, from) = checkpoint::load_newest_intact(&dir, |_| {}).unwrap();
        assert_eq!((from, t.env_steps()), (newest.clone(), 400), "{case}");
        assert_eq!((t.cfg().eval_every, t.cfg().checkpoint_every), (30, 100), "{case}");
        std::fs::write(&latest, "step_000000000400").unwrap();
    }
    // A resume after such a fallback checkpoints on the run's own schedule.
    std::fs::remove_file(&latest).unwrap();
    let s = resume(&dir, Some(600), false, false).unwrap();
    assert_eq!(s.env_steps, 600);
    assert!(ckpts.join("step_000000000500").is_dir(), "checkpoint.every_env_steps 100 kept");
}

#[test]
fn a_bad_resume_path_is_named() {
    let e = checkpoint::resolve(Path::new("/nonexistent/run"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("/nonexistent/run"), "{e}");
}

#[test]
fn warm_up_is_counted_in_iterations_so_trainer_nodes_agree() {
    use liayn_train::trainer::Trainer;
    // 5 warm-up steps at 2 steps per iteration: iterations 1..=3 start with 0, 2 and 4
    // steps behind them, so they are the warm-up's; iteration 4 learns.
    let cfg = TrainConfig {
        warmup_steps: 5,
        rollout_len: 2,
        workers: 1,
        ..small(Mode::TaskReward)
    };
    let mut single = Trainer::from_config(cfg.clone()).unwrap();
    assert_eq!(single.warmup_iterations(), 3);
    for _ in 0..3 {
        single.run_iteration().unwrap();
    }
    assert_eq!(single.agent().critic_steps(), 0);
    single.run_iteration().unwrap();
    assert_eq!(single.agent().critic_steps(), cfg.train_steps as u64 * cfg.agent_steps as u64);
    // A trainer node holds no rollouts and counts only received steps: it keeps the
    // warm-up it was built with, and its iterations take no env step, though its
    // configuration (and so its checkpoints) keeps the run's rollout_len.
    let mut node = Trainer::from_config(cfg).unwrap();
    node.take_rollouts_from_nodes();
    assert_eq!(node.warmup_iterations(), 3);
    for _ in 0..3 {
        node.run_iteration().unwrap();
    }
    assert_eq!((node.iterations(), node.env_steps(), node.cfg().rollout_len), (3, 0, 2));
}

/// `diagnostics.skip_constant_dims` changes the diagnostics and nothing else: on
/// InvertedDoublePendulum, whose constraint-force entries are always 0, `M` and `||grad Q||`
/// lose the normaliser's 1e4 on those entries; training (returns, losses) is the same.
#[test]
fn skipping_constant_dimensions_changes_only_the_jacobian_diagnostics() {
    let (full, skip) = (tmp("jac_full"), tmp("jac_skip"));
    train(imitation(), &opts(&full)).unwrap();
    train(
        TrainConfig {
            diag_skip_constant_dims: true,
            ..imitation()
        },
        &opts(&skip),
    )
    .unwrap();
    let (mf, ms) = (metrics(&full), metrics(&skip));
    for c in ["eval_return_mean", "critic_loss", "d_loss", "eval_c_validity"] {
        assert_eq!(column(&mf, c), column(&ms, c), "{c}");
    }
    for c in ["eval_actor_jacobian_mean", "eval_q_grad_norm_mean"] {
        for (f, s) in column(&mf, c).into_iter().zip(column(&ms, c)) {
            assert!(f > 100.0 && s > 0.0 && s < f / 10.0, "{c}: {f} with every dimension, {s} without the constant ones");
        }
    }
}

/// Behaviour kept: the card's protocol on InvertedDoublePendulum, seed 0 (the shipped bag,
/// `params/sam_wgangp_idp.yaml`, 1 worker, 1 thread, an evaluation every 1000 iterations),
/// gives the first metrics row of `tests/fixtures/idp_seed0_card_first_evaluation.csv` to
/// the printed digits, every column but the timing ones. The fixture was written by a
/// binary built before the refactoring of issue 33 (2026-12-23); a change that moves the
/// numbers on purpose rewrites it and says why.
#[test]
fn the_card_protocol_reproduces_its_first_evaluation_to_the_printed_digits() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let args: Vec<String> = [
        "--ros-args".to_owned(),
        "--params-file".to_owned(),
        root.join("params/sam_wgangp_idp.yaml").display().to_string(),
    ]
    .into_iter()
    .chain(
        [
            "env:=InvertedDoublePendulum".to_owned(),
            format!("demos.path:={}", root.join("bags/idp_expert").display()),
            "seed:=0".into(),
            "workers:=1".into(),
            "threads:=1".into(),
            "total_env_steps:=2000".into(),
            "wall_clock_hours:=0.0".into(),
            "eval.every:=1000".into(),
            "eval.episodes:=10".into(),
            "checkpoint.every_env_steps:=20000".into(),
        ]
        .into_iter()
        .flat_map(|p| ["-p".to_owned(), p]),
    )
    .collect();
    let (_, ros) = liayn_ros::ros_args::split_ros_args(args).unwrap();
    let cfg = TrainConfig::from_ros_args(&ros).unwrap();
    let dir = tmp("card_first_evaluation");
    train(cfg, &opts(&dir)).unwrap();
    let rows = |path: &Path| -> Vec<Vec<String>> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect()
    };
    // One fixture per machine the project has run on: the same binary gives the same digits
    // run after run on one machine, but not across two (candle's CPU kernels pick their SIMD
    // path by the CPU, likely, and 2000 steps of training amplify the last bits). The
    // second machine's equals the shipped card CSV of Dec 18 (124.718...). A change of the
    // numerics matches neither.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let got = rows(&dir.join("metrics.csv"));
    let mismatches: Vec<String> = ["idp_seed0_card_first_evaluation.csv", "idp_seed0_card_first_evaluation_second_machine.csv"]
        .iter()
        .map(|name| {
            let expected = rows(&fixtures.join(name));
            assert_eq!(got[0], expected[0], "the metrics columns changed ({name})");
            let differ: Vec<String> = expected[0]
                .iter()
                .enumerate()
                .filter(|(k, column)| !TIMING_COLUMNS.contains(&column.as_str()) && got[1][*k] != expected[1][*k])
                .map(|(k, column)| format!("{column} {} (fixture {})", got[1][k], expected[1][k]))
                .collect();
            format!("{name}: {}", differ.join(", "))
        })
        .filter(|m| !m.ends_with(": "))
        .collect();
    assert!(mismatches.len() < 2, "the first evaluation matches no machine's fixture: {mismatches:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Behaviour cloning on InvertedDoublePendulum from the shipped bag, every 5th transition.
fn idp_bc() -> TrainConfig {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    TrainConfig {
        env: "InvertedDoublePendulum".into(),
        mode: Mode::BehaviourCloning,
        demo_source: liayn_train::config::DemoSourceKind::Bag,
        demo_path: root.join("bags/idp_expert").display().to_string(),
        demo_subsample: 5,
        ..TrainConfig::default()
    }
}

/// Behaviour cloning from the shipped IDP bag: the held-out loss falls from the first
/// validation to the kept one, the run directory holds its CSVs and a policy, and the kept
/// policy, loaded back, plays the evaluation recorded for it.
#[test]
fn behaviour_cloning_keeps_the_actor_of_the_lowest_held_out_loss_and_exports_it() {
    use liayn_train::policy::Policy;
    let cfg = TrainConfig {
        seed: 1,
        demo_count: 4,
        bc_max_steps: 1500,
        bc_validate_every: 300,
        bc_patience: 10,
        bc_holdout: 1,
        eval_episodes: 2,
        actor_hidden: vec![64, 64],
        ..idp_bc()
    };
    let dir = tmp("bc");
    let summary = liayn_train::bc::run(&cfg, &dir, false).unwrap();
    assert_eq!(summary.steps, 1500);
    // Its host is on record, as a SAM run's is.
    let hosts = std::fs::read_to_string(dir.join("hosts.log")).unwrap();
    assert!(hosts.contains("liayn bc, fresh"), "{hosts}");
    let rows: Vec<Vec<f64>> = std::fs::read_to_string(dir.join("bc.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 5, "a row per validation");
    let best = rows.iter().find(|r| r[0] as u64 == summary.best_step).unwrap();
    assert_eq!(best[3], summary.best_validation_loss);
    assert!(rows.iter().all(|r| r[3] >= summary.best_validation_loss));
    assert!(summary.best_validation_loss < rows[0][3] || summary.best_step == 300, "{rows:?}");
    let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    assert!(eval.lines().skip(1).all(|l| l.starts_with("0,")), "no env steps: {eval}");

    let policy = Policy::load(&summary.policy).unwrap();
    let from_run_dir = Policy::load(&dir).unwrap();
    let mut env = liayn_env::Env::new("InvertedDoublePendulum", 0).unwrap();
    let s0 = liayn_env::Env::new("InvertedDoublePendulum", 1).unwrap().reset();
    assert_eq!(from_run_dir.act(&s0).unwrap(), policy.act(&s0).unwrap(), "the run directory loads its kept actor");
    let k = rows.iter().position(|r| r[0] as u64 == summary.best_step).unwrap() as u64;
    let (returns, _) = liayn_train::trainer::run_evaluation(&mut env, cfg.seed, k, 2, |s, _| Ok(policy.act(s)?)).unwrap();
    let mean = returns.iter().sum::<f64>() / 2.0;
    assert_eq!(mean, summary.return_mean, "the kept policy plays its recorded evaluation again");
    let again = liayn_train::bc::run(&cfg, &dir, false).unwrap_err().to_string();
    assert!(again.contains("already holds a behaviour-cloning run"), "{again}");
}

/// On-policy GAIL from the shipped IDP bag, a few short rollouts: a row of the card's
/// columns per evaluation at the env steps taken, the penalty only when asked, the best
/// policy in the run directory playing its recorded evaluation again, and a run directory
/// that is not written over.
#[test]
fn on_policy_gail_evaluates_on_schedule_and_exports_its_best_policy() {
    use liayn_train::policy::Policy;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let base = TrainConfig {
        env: "InvertedDoublePendulum".into(),
        mode: Mode::Gail,
        seed: 2,
        demo_source: liayn_train::config::DemoSourceKind::Bag,
        demo_path: root.join("bags/idp_expert").display().to_string(),
        demo_count: 4,
        demo_subsample: 5,
        ppo_rollout: 256,
        ppo_epochs: 2,
        gail_d_steps: 2,
        gail_d_batch: 64,
        total_env_steps: 1536,
        eval_every: 2,
        eval_episodes: 2,
        wall_clock_hours: 0.0,
        ..TrainConfig::default()
    };
    let read = |dir: &Path| -> (Vec<String>, Vec<Vec<f64>>) {
        let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap().split(',').map(str::to_string).collect();
        (header, lines.map(|l| l.split(',').map(|c| c.parse().unwrap()).collect()).collect())
    };
    for (kind, penalised) in [(liayn_core::penalty::PenaltyKind::WganGp, true), (liayn_core::penalty::PenaltyKind::NoGp, false)] {
        let cfg = TrainConfig { penalty_kind: kind, ..base.clone() };
        let dir = tmp(&format!("gail_{penalised}"));
        let summary = liayn_train::gail::run(&cfg, &dir, false).unwrap();
        assert_eq!((summary.iterations, summary.env_steps), (6, 1536));
        let (header, rows) = read(&dir);
        let col = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("{name}: {header:?}"));
        assert_eq!(rows.len(), 3, "every 2 of 6 rollouts: {rows:?}");
        let steps: Vec<f64> = rows.iter().map(|r| r[col("env_steps")]).collect();
        assert_eq!(steps, [512.0, 1024.0, 1536.0]);
        // The mean gradient norm at the penalty points: none without the penalty.
        let at_points: f64 = rows.iter().map(|r| r[col("penalty_grad_norm")]).sum();
        assert_eq!(at_points > 0.0, penalised, "penalty_grad_norm column {at_points}");
        assert!(rows.iter().all(|r| (0.0..=1.0).contains(&r[col("eval_c_validity")])));

        // The best policy plays its evaluation again.
        let policy = Policy::load(&dir.join("best_policy")).unwrap();
        let returns: Vec<f64> = rows.iter().map(|r| r[col("eval_return_mean")]).collect();
        let k = returns.iter().enumerate().fold(0, |b, (i, &r)| if r > returns[b] { i } else { b });
        let mut env = liayn_env::Env::new("InvertedDoublePendulum", 0).unwrap();
        let (again, _) = liayn_train::trainer::run_evaluation(&mut env, cfg.seed, k as u64, 2, |s, _| Ok(policy.act(s)?)).unwrap();
        assert!((again.iter().sum::<f64>() / 2.0 - returns[k]).abs() < 1e-6 * returns[k].abs().max(1.0), "{again:?} vs {}", returns[k]);
        let e = liayn_train::gail::run(&cfg, &dir, false).unwrap_err().to_string();
        assert!(e.contains("already holds a gail run"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// `actor.init` from a behaviour-cloning run: SAM's actor, its target and the normaliser
/// start as the policy's; during `actor.warmup_env_steps` only the critic moves, after it
/// the actor too. A policy of other sizes is refused with both named.
#[test]
fn a_warm_start_takes_the_policys_actor_and_holds_it_through_the_critics_warm_up() {
    use liayn_train::policy::Policy;
    let bc = TrainConfig {
        demo_count: 3,
        bc_max_steps: 200,
        bc_validate_every: 100,
        eval_episodes: 1,
        actor_hidden: vec![32, 24],
        ..idp_bc()
    };
    let bc_dir = tmp("warm_bc");
    liayn_train::bc::run(&bc, &bc_dir, false).unwrap();
    let policy = Policy::load(&bc_dir).unwrap();
    let warm = TrainConfig {
        actor_init: bc_dir.display().to_string(),
        actor_warmup_env_steps: 100,
        ..imitation()
    };
    let mut t = liayn_train::Trainer::from_config(warm.clone()).unwrap();
    let bc_params = policy.actor.params().to_flat().unwrap();
    assert_eq!(t.agent().actor.params().to_flat().unwrap(), bc_params);
    assert_eq!(t.agent().actor_target.params().to_flat().unwrap(), bc_params);
    assert_eq!(t.norm(), &policy.norm);
    let critic0 = t.agent().critic.params().to_flat().unwrap();
    // 4 env steps an iteration (2 workers x 2): the 24th ends at 96, before the warm-up's end.
    while t.env_steps() < 96 {
        t.run_iteration().unwrap();
    }
    assert_eq!(t.agent().actor.params().to_flat().unwrap(), bc_params, "the actor waits for the critic");
    assert_eq!(t.norm(), &policy.norm, "the policy's statistics are kept");
    assert_ne!(t.agent().critic.params().to_flat().unwrap(), critic0, "the critic learns meanwhile");
    while t.env_steps() < 140 {
        t.run_iteration().unwrap();
    }
    assert_ne!(t.agent().actor.params().to_flat().unwrap(), bc_params, "then the actor learns");

    let other = TrainConfig { actor_hidden: vec![16, 16], ..warm };
    let e = liayn_train::Trainer::from_config(other).err().unwrap().to_string();
    assert!(e.contains("actor.init") && e.contains("[32, 24]") && e.contains("[16, 16]"), "{e}");
    let _ = std::fs::remove_dir_all(&bc_dir);
}
