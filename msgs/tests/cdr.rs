//! The CDR bytes of the mirrors, against byte sequences encoded by hand from the ROS 2
//! wire rules (little endian; each primitive aligned to its size from the start of the
//! payload; a sequence or string is a u32 count first; a string ends with a NUL that its
//! count includes). A field out of order, of the wrong width or missing changes the bytes.

use byteorder::LittleEndian;
use liayn_msgs::builtin_interfaces::Time;
use liayn_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use liayn_msgs::msg::{
    Action, EnvStep, Evaluation, LipschitzDiagnostics, Reset, Tensor, TransitionBatch, Weights,
};
use liayn_msgs::geometry_msgs::{Covariance, Point, Pose, PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3};
use liayn_msgs::nav_msgs::Odometry;
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_msgs::sensor_msgs::JointState;
use liayn_msgs::std_msgs::Header;

/// Little-endian CDR, written by hand.
#[derive(Default)]
struct Cdr(Vec<u8>);

impl Cdr {
    fn align(&mut self, n: usize) -> &mut Self {
        while !self.0.len().is_multiple_of(n) {
            self.0.push(0);
        }
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4).0.extend(v.to_le_bytes());
        self
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4).0.extend(v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8).0.extend(v.to_le_bytes());
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8).0.extend(v.to_le_bytes());
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.0.extend(s.as_bytes());
        self.0.push(0);
        self
    }
    fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4).0.extend(v.to_le_bytes());
        self
    }
    fn f32s(&mut self, vs: &[f32]) -> &mut Self {
        self.u32(vs.len() as u32);
        for v in vs {
            self.f32(*v);
        }
        self
    }
    fn u32s(&mut self, vs: &[u32]) -> &mut Self {
        self.u32(vs.len() as u32);
        for v in vs {
            self.u32(*v);
        }
        self
    }
    fn bools(&mut self, vs: &[bool]) -> &mut Self {
        self.u32(vs.len() as u32);
        for v in vs {
            self.u8(*v as u8);
        }
        self
    }
    fn f64s(&mut self, vs: &[f64]) -> &mut Self {
        self.u32(vs.len() as u32);
        for v in vs {
            self.f64(*v);
        }
        self
    }
    fn header(&mut self, sec: i32, nanosec: u32, frame: &str) -> &mut Self {
        self.i32(sec).u32(nanosec).str(frame)
    }
}

fn check<M>(value: &M, expected: &[u8])
where
    M: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let bytes = cdr_encoding::to_vec::<M, LittleEndian>(value).unwrap();
    assert_eq!(bytes, expected, "serialized bytes differ");
    let (back, used) = cdr_encoding::from_bytes::<M, LittleEndian>(expected).unwrap();
    assert_eq!(used, expected.len());
    assert_eq!(&back, value);
}

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

#[test]
fn action() {
    let msg = Action {
        header: header(1, 2, "ab"),
        episode: 3,
        step: 4,
        data: vec![0.5, -1.0],
    };
    let mut e = Cdr::default();
    e.header(1, 2, "ab").u32(3).u32(4).f64s(&[0.5, -1.0]);
    // sec 0..4, nanosec 4..8, "ab\0" 8..15, pad, episode 16, step 20, len 24, pad, data 32..48
    assert_eq!(e.0.len(), 48);
    check(&msg, &e.0);
}

#[test]
fn env_step() {
    let msg = EnvStep {
        header: header(0, 8_000_000, ""),
        episode: 7,
        step: 1,
        observation: vec![1.25, 2.5, -3.0],
        action: vec![0.1, -0.2],
        reward: 0.75,
        episode_return: 10.5,
        terminated: true,
        truncated: false,
        reward_term_names: vec!["forward".into(), "ctrl_cost".into()],
        reward_terms: vec![1.0, -0.25],
    };
    let mut e = Cdr::default();
    e.header(0, 8_000_000, "")
        .u32(7)
        .u32(1)
        .f64s(&[1.25, 2.5, -3.0])
        .f64s(&[0.1, -0.2])
        .f64(0.75)
        .f64(10.5)
        .u8(1)
        .u8(0)
        .u32(2)
        .str("forward")
        .str("ctrl_cost")
        .f64s(&[1.0, -0.25]);
    check(&msg, &e.0);
}

#[test]
fn reset() {
    let msg = Reset {
        header: header(5, 0, "x"),
        reseed: true,
        seed: 0x0102_0304_0506_0708,
    };
    let mut e = Cdr::default();
    e.header(5, 0, "x").u8(1).u64(0x0102_0304_0506_0708);
    assert_eq!(e.0.len(), 24);
    check(&msg, &e.0);
}

#[test]
fn joint_state() {
    let msg = JointState {
        header: header(3, 500, "world"),
        name: vec!["thigh_joint".into(), "foot".into()],
        position: vec![0.1, 0.2],
        velocity: vec![-1.0, 1.0],
        effort: vec![],
    };
    let mut e = Cdr::default();
    e.header(3, 500, "world")
        .u32(2)
        .str("thigh_joint")
        .str("foot")
        .f64s(&[0.1, 0.2])
        .f64s(&[-1.0, 1.0])
        .f64s(&[]);
    check(&msg, &e.0);
}

/// The covariances are 36 doubles each with no count before them (fixed arrays).
#[test]
fn odometry() {
    let mut cov = [0.0; 36];
    cov[0] = 0.5;
    cov[35] = -2.0;
    let msg = Odometry {
        header: header(7, 20, "odom"),
        child_frame_id: "base".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point { x: 1.0, y: 2.0, z: 0.3 },
                orientation: Quaternion { x: 0.0, y: 0.1, z: 0.0, w: 0.99 },
            },
            covariance: Covariance(cov),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 { x: 0.4, y: 0.0, z: -0.1 },
                angular: Vector3 { x: 0.0, y: 0.0, z: 0.2 },
            },
            covariance: Covariance::default(),
        },
    };
    let mut e = Cdr::default();
    e.header(7, 20, "odom").str("base");
    for v in [1.0, 2.0, 0.3, 0.0, 0.1, 0.0, 0.99] {
        e.f64(v);
    }
    for v in cov {
        e.f64(v);
    }
    for v in [0.4, 0.0, -0.1, 0.0, 0.0, 0.2] {
        e.f64(v);
    }
    for _ in 0..36 {
        e.f64(0.0);
    }
    check(&msg, &e.0);
}

#[test]
fn clock() {
    let msg = Clock {
        clock: Time {
            sec: -2,
            nanosec: 999_999_999,
        },
    };
    let mut e = Cdr::default();
    e.i32(-2).u32(999_999_999);
    check(&msg, &e.0);
}

#[test]
fn diagnostic_array() {
    let msg = DiagnosticArray {
        header: header(1, 0, ""),
        status: vec![DiagnosticStatus {
            level: DiagnosticStatus::WARN,
            name: "sim".into(),
            message: "slow".into(),
            hardware_id: "".into(),
            values: vec![KeyValue {
                key: "rate".into(),
                value: "3".into(),
            }],
        }],
    };
    let mut e = Cdr::default();
    e.header(1, 0, "")
        .u32(1)
        .u8(1)
        .str("sim")
        .str("slow")
        .str("")
        .u32(1)
        .str("rate")
        .str("3");
    check(&msg, &e.0);
}

#[test]
fn weights() {
    let msg = Weights {
        header: header(2, 3, ""),
        name: "actor".into(),
        version: 7,
        incarnation: 0x0bad_f00d,
        learner_step: 100,
        env_steps: 2000,
        tensors: vec![
            Tensor {
                name: "l0.weight".into(),
                shape: vec![2, 1],
                dtype: "float32".into(),
                data: vec![0.5, -1.5],
            },
            Tensor {
                name: "b".into(),
                shape: vec![],
                dtype: "float32".into(),
                data: vec![3.0],
            },
        ],
        checksum: 0x0123_4567_89ab_cdef,
    };
    let mut e = Cdr::default();
    e.header(2, 3, "")
        .str("actor")
        .u64(7)
        .u64(0x0bad_f00d)
        .u64(100)
        .u64(2000)
        .u32(2)
        .str("l0.weight")
        .u32s(&[2, 1])
        .str("float32")
        .f32s(&[0.5, -1.5])
        .str("b")
        .u32s(&[])
        .str("float32")
        .f32s(&[3.0])
        .u64(0x0123_4567_89ab_cdef);
    check(&msg, &e.0);
}

#[test]
fn transition_batch() {
    let msg = TransitionBatch {
        header: header(1, 0, ""),
        worker: 3,
        incarnation: 0xdead_beef_0bad_cafe,
        sequence: 9,
        env_steps: 42,
        actor_version: 7,
        obs_dim: 2,
        act_dim: 1,
        obs: vec![1.0, 2.0, 3.0, 4.0],
        action: vec![0.25, -0.25],
        next_obs: vec![3.0, 4.0, 5.0, 6.0],
        terminated: vec![false, true],
        truncated: vec![false, false],
        absorbing: vec![false, false],
        latency: vec![0.004, 0.0125],
    };
    let mut e = Cdr::default();
    e.header(1, 0, "")
        .u32(3)
        .u64(0xdead_beef_0bad_cafe)
        .u64(9)
        .u64(42)
        .u64(7)
        .u32(2)
        .u32(1)
        .f32s(&[1.0, 2.0, 3.0, 4.0])
        .f32s(&[0.25, -0.25])
        .f32s(&[3.0, 4.0, 5.0, 6.0])
        .bools(&[false, true])
        .bools(&[false, false])
        .bools(&[false, false])
        .f32s(&[0.004, 0.0125]);
    check(&msg, &e.0);
    assert_eq!(msg.rows(), 2);
}

#[test]
fn evaluation() {
    let msg = Evaluation {
        header: header(4, 0, ""),
        env: "Hopper".into(),
        env_steps: 10_000,
        iteration: 5_000,
        actor_version: 12,
        episodes: 2,
        return_mean: 2.0,
        return_std: 1.0,
        length_mean: 15.0,
        length_std: 5.0,
        returns: vec![1.0, 3.0],
        lengths: vec![10, 20],
    };
    let mut e = Cdr::default();
    e.header(4, 0, "")
        .str("Hopper")
        .u64(10_000)
        .u64(5_000)
        .u64(12)
        .u32(2)
        .f64(2.0)
        .f64(1.0)
        .f64(15.0)
        .f64(5.0)
        .f64s(&[1.0, 3.0])
        .u32s(&[10, 20]);
    check(&msg, &e.0);
}

#[test]
fn lipschitz_diagnostics() {
    // Twenty-one float64s in declaration order, each distinct so that a swap shows; NaN and
    // +inf travel as their IEEE bits.
    let f: Vec<f64> = (0..21).map(|i| 0.5 + i as f64).collect();
    let msg = LipschitzDiagnostics {
        header: header(7, 8, "eval"),
        env_steps: 20_000,
        iteration: 5_000,
        pairs: 123,
        c_validity_mean: f[0],
        c_validity_min: f[1],
        grad_d_norm_mean: f[2],
        grad_d_norm_max: f[3],
        d_expert_mean: f[4],
        d_agent_mean: f[5],
        reward_lipschitz_max: f[6],
        g_mean: f[7],
        g_max: f[8],
        actor_jacobian_mean: f[9],
        actor_jacobian_max: f[10],
        h_mean: f[11],
        h_max: f[12],
        kappa_mean: f[13],
        kappa_min: f[14],
        q_grad_norm_mean: f[15],
        q_grad_norm_max: f[16],
        gamma_sq_c: f[17],
        q_lipschitz_bound: f64::INFINITY,
        premise_holds: true,
        weight_staleness: 3,
    };
    let mut e = Cdr::default();
    e.header(7, 8, "eval").u64(20_000).u64(5_000).u32(123);
    for &x in &f[..18] {
        e.f64(x);
    }
    e.f64(f64::INFINITY).u8(1).u32(3);
    check(&msg, &e.0);
    // NaN (not measured) survives the round trip bit for bit.
    let nan = LipschitzDiagnostics {
        g_mean: f64::NAN,
        ..msg
    };
    let bytes = cdr_encoding::to_vec::<_, LittleEndian>(&nan).unwrap();
    let (back, _) = cdr_encoding::from_bytes::<LipschitzDiagnostics, LittleEndian>(&bytes).unwrap();
    assert!(back.g_mean.is_nan() && back.q_lipschitz_bound == f64::INFINITY);
}

#[test]
fn a_swapped_field_is_caught() {
    // The same Action with episode and step exchanged on the wire decodes differently.
    let mut e = Cdr::default();
    e.header(1, 2, "ab").u32(4).u32(3).f64s(&[0.5, -1.0]);
    let (back, _) = cdr_encoding::from_bytes::<Action, LittleEndian>(&e.0).unwrap();
    assert_eq!((back.episode, back.step), (4, 3));
}
