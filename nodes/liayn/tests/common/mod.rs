//! Helpers of the tests that start `liayn` nodes as processes and talk to them over DDS.

#![allow(dead_code)]

use std::fs::File;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use liayn_msgs::RosMessage;
use liayn_ros::context::{DdsConfig, MAX_SAFE_DOMAIN_ID};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};

/// A DDS domain of its own for test number `index` of a test binary: tests of one
/// binary run in parallel threads of one process, so the index separates them; the pid
/// spreads concurrent runs (another checkout's tests, say) over the safe range 1..=101.
pub fn domain_for(index: u16) -> u16 {
    let span = MAX_SAFE_DOMAIN_ID as u32; // ids 1..=101
    (1 + (std::process::id() * 7 + index as u32) % span) as u16
}

/// A namespace of its own for a test, so two runs that draw one domain still do not
/// hear each other's topics.
pub fn namespace_for(tag: &str) -> String {
    format!("/t{}_{tag}", std::process::id())
}

/// A child process, killed (by its pid) and reaped when dropped.
pub struct ChildGuard {
    pub child: Child,
    pub stdout: PathBuf,
    pub stderr: PathBuf,
}

impl ChildGuard {
    pub fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    pub fn stdout_text(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }

    /// Waits for the child to exit by itself, up to `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Sends SIGINT, as Ctrl-C would.
    pub fn interrupt(&self) {
        // SAFETY: kill(2) on the pid of our own child.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGINT);
        }
    }

    pub fn is_running(&mut self) -> bool {
        self.child.try_wait().expect("try_wait").is_none()
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `liayn ARGS` on `domain`, its output in files under the test's temp folder.
pub fn spawn_liayn(tag: &str, domain: u16, args: &[&str]) -> ChildGuard {
    let dir = std::env::temp_dir().join(format!("liayn_test_{}_{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (stdout, stderr) = (dir.join("stdout"), dir.join("stderr"));
    let child = Command::new(env!("CARGO_BIN_EXE_liayn"))
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(File::create(&stdout).unwrap())
        .stderr(File::create(&stderr).unwrap())
        .spawn()
        .expect("start liayn");
    ChildGuard {
        child,
        stdout,
        stderr,
    }
}

/// A ros2-client node of the test itself on `domain`, on loopback.
pub fn test_node(domain: u16, name: &str) -> (Context, Node) {
    let context = DdsConfig::localhost(domain)
        .create_context()
        .expect("DDS participant");
    let node = context
        .new_node(
            NodeName::new("/", name).unwrap(),
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .expect("node");
    (context, node)
}

pub fn subscribe<M: RosMessage>(
    node: &mut Node,
    topic: &str,
    qos: QosProfile,
) -> ros2_client::Subscription<M> {
    let topic = node
        .create_topic(
            &Name::parse(topic).unwrap(),
            MessageTypeName::new(M::PACKAGE, M::NAME),
            &qos,
        )
        .unwrap();
    node.create_subscription(&topic, Some(qos)).unwrap()
}

pub fn publisher<M: RosMessage>(
    node: &mut Node,
    topic: &str,
    qos: QosProfile,
) -> ros2_client::Publisher<M> {
    let topic = node
        .create_topic(
            &Name::parse(topic).unwrap(),
            MessageTypeName::new(M::PACKAGE, M::NAME),
            &qos,
        )
        .unwrap();
    node.create_publisher(&topic, Some(qos)).unwrap()
}

/// The next message on `sub` for which `keep` holds, within `timeout`.
pub fn recv_where<M: RosMessage>(
    sub: &ros2_client::Subscription<M>,
    timeout: Duration,
    mut keep: impl FnMut(&M) -> bool,
) -> Option<M> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        match sub.take() {
            Ok(Some((msg, _))) if keep(&msg) => return Some(msg),
            Ok(Some(_)) => {}
            Ok(None) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => panic!("reading a subscription failed: {e:?}"),
        }
    }
    None
}

/// Waits until `text()` contains `needle`, within `timeout`.
pub fn wait_for_text(timeout: Duration, needle: &str, text: impl Fn() -> String) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if text().contains(needle) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}
