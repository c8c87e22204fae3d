//! The public surface: names, dimensions, errors, accessors.

use liayn_env::FreeJointState;
use liayn_env::{all_specs, spec, Env, EnvError, TaskHandle};

const NAMES: [&str; 6] = [
    "InvertedDoublePendulum",
    "Hopper",
    "Walker2d",
    "HalfCheetah",
    "Ant",
    "Humanoid",
];

#[test]
fn specs_come_in_the_papers_order_with_the_gym_dimensions() {
    let got: Vec<_> = all_specs()
        .iter()
        .map(|s| (s.name, s.obs_dim, s.act_dim, s.horizon))
        .collect();
    assert_eq!(
        got,
        [
            ("InvertedDoublePendulum", 11, 1, 1000),
            ("Hopper", 11, 3, 1000),
            ("Walker2d", 17, 6, 1000),
            ("HalfCheetah", 17, 6, 1000),
            ("Ant", 111, 8, 1000),
            ("Humanoid", 376, 17, 1000),
        ]
    );
    for s in all_specs() {
        assert_eq!(spec(s.name).unwrap(), s);
        assert_eq!(spec(&s.gym_id()).unwrap(), s, "Gym id {} is accepted", s.gym_id());
    }
    assert_eq!(
        spec("InvertedDoublePendulum-v2").unwrap().name,
        "InvertedDoublePendulum"
    );
    assert_eq!(spec("Ant-v3").unwrap().name, "Ant");
}

#[test]
fn unknown_names_are_refused_with_the_list_of_valid_ones() {
    for bad in ["hopper", "Hopper-v4", "", "Swimmer"] {
        let err = spec(bad).unwrap_err();
        let EnvError::UnknownEnv { name, known } = &err else {
            panic!("expected UnknownEnv for {bad:?}, got {err:?}");
        };
        assert_eq!(name, bad);
        let mut expected: Vec<String> = NAMES.map(String::from).into();
        expected.extend(["AntZeroContacts".to_owned(), "HumanoidZeroContacts".to_owned()]);
        assert_eq!(known, &expected);
        let message = err.to_string();
        for valid in &expected {
            assert!(message.contains(valid), "{message:?} lists {valid}");
        }
        assert!(matches!(Env::new(bad, 0), Err(EnvError::UnknownEnv { .. })));
        assert!(matches!(TaskHandle::open(bad), Err(EnvError::UnknownEnv { .. })));
    }
}

#[test]
fn model_timestep_and_frame_skip_match_the_spec() {
    for s in all_specs() {
        let env = Env::new(s.name, 0).unwrap();
        assert_eq!(env.spec(), s);
        assert_eq!(env.dt(), s.timestep * s.frame_skip as f64);
        assert_eq!(env.dt(), s.dt());
        assert!(env.model_xml().contains(&format!("timestep=\"{}\"", s.timestep)));
        assert_eq!(env.model_xml(), TaskHandle::open(s.name).unwrap().model_xml());
    }
}

#[test]
fn observations_and_actions_have_the_spec_dimensions() {
    for s in all_specs() {
        let mut env = Env::new(s.name, 3).unwrap();
        assert_eq!(env.observation().len(), s.obs_dim, "{}", s.name);
        assert_eq!(env.reset().len(), s.obs_dim, "{}", s.name);
        assert_eq!(env.action_low().len(), s.act_dim);
        assert_eq!(env.action_high().len(), s.act_dim);
        assert!(env.action_low().iter().zip(env.action_high()).all(|(lo, hi)| lo < hi));
        let step = env.step(&vec![0.0; s.act_dim]).unwrap();
        assert_eq!(step.obs.len(), s.obs_dim, "{}", s.name);
        assert!(step.obs.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn action_bounds_are_the_actuator_control_ranges() {
    let expect = [
        ("InvertedDoublePendulum", 1.0),
        ("Hopper", 1.0),
        ("Walker2d", 1.0),
        ("HalfCheetah", 1.0),
        ("Ant", 1.0),
        ("Humanoid", 0.4),
    ];
    for (name, bound) in expect {
        let env = Env::new(name, 0).unwrap();
        assert!(env.action_high().iter().all(|&h| h == bound), "{name}");
        assert!(env.action_low().iter().all(|&l| l == -bound), "{name}");
    }
}

#[test]
fn bad_actions_are_errors_and_leave_the_state_alone() {
    for s in all_specs() {
        let mut env = Env::new(s.name, 1).unwrap();
        env.reset();
        let (qpos, qvel, time) = (env.qpos(), env.qvel(), env.sim_time());
        let mut bad_actions = vec![vec![0.0; s.act_dim + 1], Vec::new()];
        if s.act_dim > 1 {
            bad_actions.push(vec![0.0; s.act_dim - 1]);
        }
        for poison in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut a = vec![0.1; s.act_dim];
            a[s.act_dim - 1] = poison;
            bad_actions.push(a);
        }
        for action in bad_actions {
            match env.step(&action) {
                Err(EnvError::BadAction { env: name, reason }) => {
                    assert_eq!(name, s.name);
                    assert!(!reason.is_empty());
                }
                other => panic!("{}: {action:?} gave {other:?}", s.name),
            }
        }
        assert_eq!(env.qpos(), qpos);
        assert_eq!(env.qvel(), qvel);
        assert_eq!(env.sim_time(), time);
        assert_eq!(env.elapsed_steps(), 0);
    }
}

#[test]
fn bad_states_are_errors_and_leave_the_state_alone() {
    for s in all_specs() {
        let mut env = Env::new(s.name, 1).unwrap();
        env.reset();
        let (qpos, qvel) = (env.qpos(), env.qvel());
        let mut short = qpos.clone();
        short.pop();
        let mut long = qvel.clone();
        long.push(0.0);
        let mut nan = qvel.clone();
        nan[0] = f64::NAN;
        let mut inf = qpos.clone();
        inf[0] = f64::INFINITY;
        for (q, v) in [(&short, &qvel), (&qpos, &long), (&qpos, &nan), (&inf, &qvel)] {
            let result = env.set_state(q, v);
            assert!(
                matches!(result, Err(EnvError::BadState { .. })),
                "{}: {result:?}",
                s.name
            );
        }
        assert_eq!(env.qpos(), qpos);
        assert_eq!(env.qvel(), qvel);
    }
}

#[test]
fn set_state_round_trips_and_refreshes_the_observation() {
    let mut env = Env::new("Hopper", 0).unwrap();
    env.reset();
    let qpos = vec![0.3, 1.2, 0.05, -0.1, -0.2, 0.1];
    let qvel = vec![0.5, -0.1, 0.2, 1.0, -1.0, 20.0];
    env.set_state(&qpos, &qvel).unwrap();
    assert_eq!(env.qpos(), qpos);
    assert_eq!(env.qvel(), qvel);
    // Hopper's observation: qpos without x, then qvel clipped to +-10.
    let mut expected = qpos[1..].to_vec();
    expected.extend(qvel.iter().map(|v| v.clamp(-10.0, 10.0)));
    assert_eq!(env.observation(), expected);
}

#[test]
fn joints_are_the_one_dof_joints_in_model_order() {
    let hopper = Env::new("Hopper", 0).unwrap();
    assert_eq!(
        hopper.joint_names(),
        ["rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint"]
    );
    assert_eq!(hopper.joint_positions(), hopper.qpos());
    assert_eq!(hopper.joint_velocities(), hopper.qvel());
    assert!(hopper.free_joint().is_none());

    for name in ["Ant", "Humanoid"] {
        let mut env = Env::new(name, 5).unwrap();
        env.reset();
        let (qpos, qvel) = (env.qpos(), env.qvel());
        // The free root takes 7 position and 6 velocity coordinates; the rest are hinges.
        assert_eq!(env.joint_names().len(), qpos.len() - 7);
        assert_eq!(env.joint_positions(), qpos[7..]);
        assert_eq!(env.joint_velocities(), qvel[6..]);
        let root = env.free_joint().expect("free root joint");
        assert_eq!(root.name, "root");
        assert_eq!(root.position, [qpos[0], qpos[1], qpos[2]]);
        assert_eq!(root.quaternion_wxyz, [qpos[3], qpos[4], qpos[5], qpos[6]]);
        assert_eq!(root.linear_velocity, [qvel[0], qvel[1], qvel[2]]);
        assert_eq!(root.angular_velocity_local, [qvel[3], qvel[4], qvel[5]]);
    }
    let ant = Env::new("Ant", 0).unwrap();
    assert_eq!(ant.joint_names()[..2], ["hip_1".to_string(), "ankle_1".to_string()]);
}

/// A joint state and the base's odometry (pose in the world, twist in the body frame, as
/// `nav_msgs/Odometry` has them) give back the env's own observation, on Ant whose
/// observation holds the root's height, orientation and velocities.
#[test]
fn a_joint_state_with_the_bases_odometry_gives_the_envs_observation() {
    let mut env = Env::new("AntZeroContacts", 3).unwrap();
    env.reset();
    for k in 0..15 {
        let a: Vec<f64> = (0..8).map(|j| ((k * 8 + j) as f64 * 0.7).sin()).collect();
        env.step(&a).unwrap();
    }
    let root = env.free_joint().unwrap();
    assert_eq!(root.body, "torso");
    // Through the body frame and back.
    let again = FreeJointState::from_body_frame_twist(
        root.name.clone(),
        root.body.clone(),
        root.position,
        root.quaternion_wxyz,
        root.linear_velocity_local(),
        root.angular_velocity_local,
    );
    for i in 0..3 {
        assert!((again.linear_velocity[i] - root.linear_velocity[i]).abs() < 1e-12, "{again:?} {root:?}");
    }
    assert!(root.linear_velocity.iter().any(|v| v.abs() > 1e-3), "the base moves: {root:?}");
    let names = env.joint_names().to_vec();
    let mut other = Env::new("AntZeroContacts", 4).unwrap();
    other.reset();
    assert!(other.joint_state_map(&names, true).is_err(), "the root's pose is not in a JointState");
    let map = other.robot_state_map(&names, true, true).unwrap();
    let seen = other
        .observe_robot_state(&map, &env.joint_positions(), &env.joint_velocities(), Some(&again))
        .unwrap();
    let own = env.observation();
    assert_eq!(seen.len(), own.len());
    for (i, (a, b)) in seen.iter().zip(&own).enumerate() {
        assert!((a - b).abs() < 1e-9, "observation[{i}]: {a} from the messages, {b} the env's");
    }
    // Without the base, the root's entries are the reference pose's, not the env's.
    let without = other.observe_robot_state(&map, &env.joint_positions(), &env.joint_velocities(), None).unwrap();
    assert_ne!(without, own);
    // A base for a model with no free joint is refused.
    let mut hopper = Env::new("Hopper", 0).unwrap();
    let hm = hopper.joint_state_map(&hopper.joint_names().to_vec(), true).unwrap();
    let (p, v) = (hopper.joint_positions(), hopper.joint_velocities());
    let e = hopper.observe_robot_state(&hm, &p, &v, Some(&again)).unwrap_err().to_string();
    assert!(e.contains("no free root joint"), "{e}");
}

#[test]
fn joint_efforts_are_the_motor_torques_on_each_joint() {
    // Hopper's three motors have gear 200 on thigh, leg, foot; the root is unactuated.
    let mut env = Env::new("Hopper", 0).unwrap();
    env.reset();
    env.step(&[0.5, -0.25, 3.0]).unwrap();
    let efforts = env.joint_efforts();
    assert_eq!(efforts.len(), env.joint_names().len());
    // The out-of-range 3.0 is clamped to the control range [-1, 1] by MuJoCo.
    assert_eq!(efforts, [0.0, 0.0, 0.0, 100.0, -50.0, 200.0]);
}

#[test]
fn env_can_move_to_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<Env>();
    let mut env = Env::new("Walker2d", 9).unwrap();
    env.reset();
    let handle = std::thread::spawn(move || {
        let step = env.step(&[0.0; 6]).unwrap();
        (env, step)
    });
    let (env, step) = handle.join().unwrap();
    assert_eq!(env.elapsed_steps(), 1);
    assert_eq!(step.obs.len(), 17);
}

/// The paper-era variants: the base env's dimensions and dynamics, with the contact-force
/// entries of the observation and the contact cost zero.
#[test]
fn zero_contact_variants_step_like_their_base_with_the_contact_forces_zero() {
    for (base, variant, contact_entries) in [
        ("Ant", "AntZeroContacts", 27..111),
        ("Humanoid", "HumanoidZeroContacts", 292..376),
    ] {
        let (b, v) = (spec(base).unwrap(), spec(variant).unwrap());
        assert_eq!(
            (v.obs_dim, v.act_dim, v.horizon, v.frame_skip, v.timestep),
            (b.obs_dim, b.act_dim, b.horizon, b.frame_skip, b.timestep)
        );
        assert!(liayn_env::builtin_specs().contains(v) && !all_specs().contains(v));
        let mut real = Env::new(base, 3).unwrap();
        let mut zero = Env::new(variant, 3).unwrap();
        let (o_real, o_zero) = (real.reset(), zero.reset());
        assert_eq!(o_real[..contact_entries.start], o_zero[..contact_entries.start]);
        let mut saw_contact = false;
        for t in 0..60 {
            // A fixed open-loop gait: enough to put feet on the ground and the body down.
            let action: Vec<f64> = (0..b.act_dim)
                .map(|i| 0.4 * real.action_high()[i] * ((t as f64) * 0.3 + i as f64).sin())
                .collect();
            let (sr, sz) = (real.step(&action).unwrap(), zero.step(&action).unwrap());
            assert_eq!(real.qpos(), zero.qpos(), "{variant}: step {t}: dynamics differ");
            assert_eq!(real.qvel(), zero.qvel());
            assert_eq!(
                sr.obs[..contact_entries.start],
                sz.obs[..contact_entries.start]
            );
            assert!(sz.obs[contact_entries.clone()].iter().all(|&x| x == 0.0));
            assert_eq!(sz.terms.contact_cost, 0.0);
            assert!((sz.reward - (sr.reward + sr.terms.contact_cost)).abs() < 1e-12);
            saw_contact |= sr.obs[contact_entries.clone()].iter().any(|&x| x != 0.0);
            if sr.terminated {
                break;
            }
        }
        assert!(saw_contact, "{base}: the sample never touched the ground");
    }
}
