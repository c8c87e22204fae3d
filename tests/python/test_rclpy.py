"""liayn's nodes against the ROS 2 client library itself: rclpy on its default middleware
(Fast DDS, `rmw_fastrtps_cpp`), from the PyPI wheels of ROS 2 Kilted, with no ROS install.

What a ROS 2 user reaches for first: the standard message types liayn publishes, the graph
(node names, namespaces, each node's publishers), the parameter services, `/rosout`, and
bags recorded from and played to rclpy nodes. Each test has a ROS_DOMAIN_ID of its own and
keeps Fast DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), as liayn is by default.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import os
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from conftest import ROOT, run_liayn  # noqa: E402

HOPPER_JOINTS = ["rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint"]


@pytest.fixture
def ros(domain_id, monkeypatch):
    """An rclpy node on the test's domain, on loopback."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    node.spin_until = lambda done, timeout: _spin_until(executor, done, timeout)
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=context)


def _spin_until(executor, done, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if done():
            return True
        executor.spin_once(timeout_sec=0.05)
    return done()


def call(node, srv_type, name: str, request, timeout: float = 10.0):
    client = node.create_client(srv_type, name)
    assert node.spin_until(client.service_is_ready, timeout), f"{name} never appeared"
    future = client.call_async(request)
    assert node.spin_until(future.done, timeout), f"{name} gave no answer in {timeout} s"
    return future.result()


def test_the_free_running_simulator_resets_when_its_trigger_service_is_called(liayn, ros, ros_namespace):
    """`~/reset` (std_srvs/srv/Trigger), as a robot offers one: rclpy's client calls it on a
    simulator running free in real time, each call starts a new episode and is answered
    with its index, and the node counts the resets it served."""
    ns = ros_namespace
    joints = []
    ros.create_subscription(JointState, f"{ns}/joint_states", joints.append, 10)
    sim = liayn("sim", "--env", "Hopper", "--policy", "commands", "--rate", "1", "--ros-args", "-r", f"__ns:={ns}")
    assert ros.spin_until(lambda: len(joints) >= 10, 30), sim.stderr()
    services = dict(ros.get_service_names_and_types_by_node("sim", ns))
    assert services.get(f"{ns}/sim/reset") == ["std_srvs/srv/Trigger"], services
    episodes = []
    for _ in range(2):
        answer = call(ros, Trigger, f"{ns}/sim/reset", Trigger.Request())
        assert answer.success, answer.message
        assert answer.message.startswith("episode ") and answer.message.endswith(" started"), answer.message
        episodes.append(int(answer.message.split()[1]))
    assert episodes[1] > episodes[0] >= 1, episodes
    # The episode just started runs on in real time: joint states keep coming.
    seen = len(joints)
    assert ros.spin_until(lambda: len(joints) >= seen + 10, 10)
    sim.interrupt()
    assert sim.wait(10) == 0, sim.stderr()
    summary = next(line for line in sim.stdout().splitlines() if line.startswith("summary:"))
    assert " resets=2 " in summary, summary
    assert sim.stderr().count("reset requested at episode") == 2, sim.stderr()


def test_the_simulator_as_rclpy_sees_it(liayn, ros, ros_namespace):
    ns = ros_namespace
    rosout = []
    ros.create_subscription(
        Log, "/rosout", rosout.append,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    joints, clocks = [], []
    ros.create_subscription(JointState, f"{ns}/joint_states", joints.append, 10)
    ros.create_subscription(Clock, "/clock", clocks.append, 10)
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", "--rate", "1", "--ros-args", "-r", f"__ns:={ns}")

    # Standard types, decoded by rclpy's own type support.
    assert ros.spin_until(lambda: len(joints) >= 20 and len(clocks) >= 20, 30), sim.stderr()
    assert list(joints[-1].name) == HOPPER_JOINTS and len(joints[-1].position) == 6
    assert clocks[-1].clock.sec * 10**9 + clocks[-1].clock.nanosec > 0

    # The graph: the node, its namespace, what it publishes and subscribes to, typed.
    assert ("sim", ns) in ros.get_node_names_and_namespaces()
    pubs = dict(ros.get_publisher_names_and_types_by_node("sim", ns))
    assert pubs[f"{ns}/joint_states"] == ["sensor_msgs/msg/JointState"], pubs
    assert pubs[f"{ns}/step"] == ["liayn_msgs/msg/EnvStep"], pubs
    assert pubs["/clock"] == ["rosgraph_msgs/msg/Clock"], pubs
    assert "/rosout" in pubs, pubs

    # /rosout: the node's own log lines, under its rcl logger name.
    logger = ns.strip("/").replace("/", ".") + ".sim"
    assert ros.spin_until(lambda: any(m.name == logger and m.msg.startswith("sim on ") for m in rosout), 15), \
        [(m.name, m.msg) for m in rosout]
    progress = [m for m in rosout if m.name == logger and "steps/s" in m.msg]
    assert ros.spin_until(lambda: any(m.name == logger and "steps/s" in m.msg for m in rosout), 10)
    assert all(m.level == Log.INFO for m in progress)

    # Parameter services: list, get, and a set of a fixed parameter refused with the reason.
    listed = call(ros, ListParameters, f"{ns}/sim/list_parameters", ListParameters.Request())
    assert {"env", "rate", "policy", "use_sim_time"} <= set(listed.result.names), listed.result.names
    got = call(ros, GetParameters, f"{ns}/sim/get_parameters", GetParameters.Request(names=["env", "rate"]))
    assert got.values[0].type == ParameterType.PARAMETER_STRING and got.values[0].string_value == "Hopper"
    assert got.values[1].type == ParameterType.PARAMETER_DOUBLE and got.values[1].double_value == 1.0
    started = time.monotonic()
    refused = set_parameter(ros, f"{ns}/sim", "env", string("Walker2d"))
    assert time.monotonic() - started < 5
    assert not refused.successful
    assert "read-only while the node runs" in refused.reason and "rate" in refused.reason, refused.reason
    assert not set_parameter(ros, f"{ns}/sim", "rate", double(-1.0)).successful

    # A live parameter: `rate` (the real-time factor) set to 4 makes simulated time run
    # four times as fast as the wall clock from the next step on.
    def sim_seconds_per_second(window: float) -> float:
        ros.spin_until(lambda: False, 0.3)
        first, t0 = stamp(clocks[-1]), time.monotonic()
        ros.spin_until(lambda: False, window)
        return (stamp(clocks[-1]) - first) / (time.monotonic() - t0)

    before = sim_seconds_per_second(2.0)
    accepted = set_parameter(ros, f"{ns}/sim", "rate", double(4.0))
    assert accepted.successful, accepted.reason
    assert sim.wait_for_stderr("parameter rate set: 1 -> 4", 5), sim.stderr()
    after = sim_seconds_per_second(2.0)
    assert 0.8 < before < 1.2 and 3.2 < after < 4.8, (before, after)
    got = call(ros, GetParameters, f"{ns}/sim/get_parameters", GetParameters.Request(names=["rate"]))
    assert got.values[0].double_value == 4.0
    sim.kill()


def stamp(clock) -> float:
    return clock.clock.sec + clock.clock.nanosec * 1e-9


def double(x: float) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=x)


def integer(i: int) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=i)


def boolean(b: bool) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=b)


def string(text: str) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text)


def set_parameter(node, fqn: str, name: str, value: ParameterValue):
    response = call(node, SetParameters, f"{fqn}/set_parameters",
                    SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
    return response.results[0]


def joint_state(i: int) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.frame_id = i, "base"
    m.name, m.position, m.velocity = ["a", "b"], [float(i), -0.5 * i], [1.0, 2.0]
    return m


def test_a_bag_recorded_from_rclpy_plays_back_to_rclpy(liayn, ros, ros_namespace, tmp_path):
    topic = f"{ros_namespace}/joints"
    publisher = ros.create_publisher(JointState, topic, 10)
    bag = tmp_path / "joints"
    rec = liayn("record", "-o", str(bag), topic, tag="record")
    assert rec.wait_for_stderr(f"into {bag}"), rec.stderr()
    # The recorder subscribes once it discovers the publisher; then 100 numbered messages.
    assert rec.wait_for_stderr(f"recording {topic} (", timeout=30), rec.stderr()
    ros.spin_until(lambda: False, 1.0)
    for i in range(100):
        publisher.publish(joint_state(i))
        ros.spin_until(lambda: False, 0.01)
    ros.spin_until(lambda: False, 1.0)
    rec.interrupt()
    assert rec.wait(timeout=30) == 0, rec.stderr()
    assert "messages=100 " in rec.stdout(), rec.stdout()

    heard = []
    ros.create_subscription(JointState, f"{ros_namespace}/replay", heard.append, 100)
    player = liayn("play", str(bag), "--wait-for-subscribers", "--remap", f"{topic}:={ros_namespace}/replay",
                   tag="play")
    assert ros.spin_until(lambda: player.proc.poll() is not None, 60), player.stderr()
    ros.spin_until(lambda: len(heard) >= 100, 5)
    assert [m.header.stamp.sec for m in heard] == list(range(100)), [m.header.stamp.sec for m in heard][:5]
    assert list(heard[7].name) == ["a", "b"] and list(heard[7].position) == [7.0, -3.5]


def test_qos_overrides_shape_the_recorder_and_the_player(liayn, ros, ros_namespace, tmp_path):
    # `--qos-profile-overrides-path`, as ros2 bag takes it; rclpy's graph shows the QoS each
    # liayn endpoint asks for or offers.
    topic, replay = f"{ros_namespace}/latched", f"{ros_namespace}/replay"
    latched = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publisher = ros.create_publisher(JointState, topic, latched)
    overrides = tmp_path / "overrides.yaml"
    overrides.write_text(f"{topic}:\n  reliability: best_effort\n  durability: volatile\n  depth: 7\n")
    bag = tmp_path / "bag"
    rec = liayn("record", "-o", str(bag), topic, "--qos-profile-overrides-path", str(overrides), tag="record")
    assert rec.wait_for_stderr(f"recording {topic} (", timeout=30), rec.stderr()

    def endpoint(infos, node_name):
        return next((i for i in infos if i.node_name == node_name), None)

    assert ros.spin_until(lambda: endpoint(ros.get_subscriptions_info_by_topic(topic), "recorder"), 10)
    sub = endpoint(ros.get_subscriptions_info_by_topic(topic), "recorder").qos_profile
    # Without the file the recorder would ask for what every publisher offers: reliable,
    # transient local.
    assert (sub.reliability, sub.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE), sub
    assert "best_effort volatile keep_last 7" in rec.stderr(), rec.stderr()
    for i in range(20):
        publisher.publish(joint_state(i))
        ros.spin_until(lambda: False, 0.02)
    ros.spin_until(lambda: False, 1.0)
    rec.interrupt()
    assert rec.wait(timeout=30) == 0, rec.stderr()

    # The player offers what the bag recorded (reliable, transient local) unless told.
    overrides.write_text(f"{topic}:\n  durability: volatile\n")
    player = liayn("play", str(bag), "--loop", "--remap", f"{topic}:={replay}",
                   "--qos-profile-overrides-path", str(overrides), tag="play")
    # (The player's raw writers are not listed as its node's: any publisher on the topic.)
    assert ros.spin_until(lambda: ros.get_publishers_info_by_topic(replay), 15), player.stderr()
    (pub,) = [i.qos_profile for i in ros.get_publishers_info_by_topic(replay)]
    assert (pub.reliability, pub.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE), pub
    player.interrupt()
    assert player.wait(timeout=30) == 0, player.stderr()

    # A bad file is refused at start, naming the parameter, the file and the topic's key.
    overrides.write_text(f"{topic}:\n  durabilty: volatile\n")
    bad = liayn("record", "-o", str(tmp_path / "never"), topic, "--qos-profile-overrides-path", str(overrides),
                tag="bad")
    assert bad.wait(timeout=30) != 0
    assert "qos_profile_overrides_path" in bad.stderr() and "durabilty" in bad.stderr() and topic in bad.stderr(), \
        bad.stderr()
    assert not (tmp_path / "never").exists()


def test_training_diagnostics_reach_rclpy(liayn, ros, tmp_path):
    arrays = []
    ros.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    trainer = liayn(
        "train", "--run-dir", str(tmp_path / "run"), "--no-progress", "--ros-args",
        "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
        "-p", "workers:=1", "-p", "batch_size:=32", "-p", "total_env_steps:=1000",
        "-p", "eval.every:=25", "-p", "eval.episodes:=1", tag="train",
    )
    ros.spin_until(lambda: trainer.proc.poll() is not None, 240)
    assert trainer.wait(timeout=30) == 0, trainer.stderr()
    ros.spin_until(lambda: False, 0.5)
    assert arrays, trainer.stderr()
    status = arrays[-1].status[0]
    assert status.name == "liayn_train: lipschitz" and status.level in (b"\x00", b"\x01", 0, 1)
    keys = {kv.key for kv in status.values}
    assert {"c_validity_mean", "iteration", "env_steps"} <= keys, keys


def timed_get(node, fqn: str, names: list[str]):
    """get_parameters on `fqn`, and how long the answer took once the service was there."""
    client = node.create_client(GetParameters, f"{fqn}/get_parameters")
    assert node.spin_until(client.service_is_ready, 60), f"{fqn}/get_parameters never appeared"
    times = []
    for _ in range(3):
        started = time.monotonic()
        future = client.call_async(GetParameters.Request(names=names))
        assert node.spin_until(future.done, 10), f"{fqn}/get_parameters gave no answer in 10 s"
        times.append(time.monotonic() - started)
    node.destroy_client(client)
    return future.result(), min(times)


def test_every_node_of_a_training_graph_answers_its_parameter_services(liayn, ros, tmp_path, capsys):
    """While a split graph trains (learner, discriminator, policy trainer, simulator, policy
    node; an evaluator and a bag player beside it), every node lists and gets its
    parameters; the learner takes a live `eval.every` and refuses a fixed `gamma`."""
    params = str(ROOT / "params/sam_wgangp_idp.yaml")
    rosout = []
    ros.create_subscription(
        Log, "/rosout", rosout.append,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    graph = liayn(
        "graph", "--workers", "1", "--remote-discriminator", "--remote-actor",
        "--run-dir", str(tmp_path / "run"), "--ros-args", "--params-file", params,
        "-p", "total_env_steps:=1000000", "-p", "eval.every:=100000", "-p", "eval.episodes:=1",
        "-p", "batch_size:=32", tag="graph")
    graph_started = time.monotonic()
    evaluator = liayn("evaluator", "--run-dir", str(tmp_path / "evaluator"), "--ros-args",
                      "--params-file", params, "-p", "eval.episodes:=1", tag="evaluator")
    player = liayn("play", str(ROOT / "bags/idp_expert"), "--loop", "--ros-args",
                   "-r", "__ns:=/replay", "-r", "/w0/step:=/replay/step", tag="player")
    assert graph.wait_for_stderr("taking /transitions", 120), graph.stderr()
    ros.spin_until(lambda: False, 3)

    nodes = {
        "/learner": "gamma", "/discriminator": "use_sim_time", "/policy_trainer": "use_sim_time",
        "/w0/sim": "env", "/w0/policy": "env", "/evaluator": "use_sim_time", "/replay/player": "bag",
    }
    latencies = {}
    for fqn, key in nodes.items():
        listed = call(ros, ListParameters, f"{fqn}/list_parameters", ListParameters.Request(), timeout=60)
        assert key in listed.result.names, (fqn, listed.result.names)
        got, latencies[fqn] = timed_get(ros, fqn, [key])
        assert got.values[0].type != ParameterType.PARAMETER_NOT_SET, fqn
    with capsys.disabled():
        print("\nget_parameters answer times while training (best of 3):",
              {k: f"{v * 1000:.1f} ms" for k, v in latencies.items()})
    assert all(t < 0.5 for t in latencies.values()), latencies
    assert graph.proc.poll() is None and evaluator.proc.poll() is None and player.proc.poll() is None

    got, _ = timed_get(ros, "/learner", ["gamma", "eval.every"])
    assert abs(got.values[0].double_value - 0.99) < 1e-9 and got.values[1].integer_value == 100000
    refused = set_parameter(ros, "/learner", "gamma", double(0.995))
    assert not refused.successful and "read-only while the node runs" in refused.reason, refused.reason
    # eval.every from 100000 to 20: evaluations (and their log lines) start at once.
    assert "eval return" not in graph.stderr()
    accepted = set_parameter(ros, "/learner", "eval.every", integer(20))
    assert accepted.successful, accepted.reason
    assert graph.wait_for_stderr("parameter eval.every set to 20", 10), graph.stderr()
    assert graph.wait_for_stderr("eval return", 60), graph.stderr()[-3000:]
    # The policy node's exploration noise is live too; its environment is not.
    accepted = set_parameter(ros, "/w0/policy", "action_noise_std", double(0.05))
    assert accepted.successful, accepted.reason
    assert graph.wait_for_stderr("parameter action_noise_std set to 0.05", 10), graph.stderr()[-3000:]
    refused = set_parameter(ros, "/w0/policy", "env", string("Hopper"))
    assert not refused.successful and "read-only while the node runs" in refused.reason, refused.reason
    negative = set_parameter(ros, "/w0/policy", "action_noise_std", double(-1.0))
    assert not negative.successful and ">= 0" in negative.reason, negative.reason
    # The graph's nodes log to /rosout under their rcl logger names, and a healthy run
    # prints no WARN or ERROR line in its first 30 s (nor after, up to here).
    assert ros.spin_until(lambda: {"learner", "w0.sim"} <= {m.name for m in rosout}, 10), \
        sorted({m.name for m in rosout})
    assert ros.spin_until(lambda: any(m.name == "learner" and "eval return" in m.msg for m in rosout), 10), \
        [m.msg for m in rosout if m.name == "learner"][-5:]
    ros.spin_until(lambda: False, max(0.0, 30 - (time.monotonic() - graph_started)))
    noisy = [line for line in graph.stderr().splitlines() if "WARN" in line or "ERROR" in line]
    assert not noisy, noisy[:5]
    graph.interrupt()
    assert graph.wait(60) == 0, graph.stderr()[-3000:]


def test_a_paused_trainer_holds_and_goes_on(liayn, ros, tmp_path):
    """`liayn train` with `paused` set true stops before its next iteration, and goes on when
    it is set false; its configuration is on its parameter services."""
    trainer = liayn(
        "train", "--run-dir", str(tmp_path / "run"), "--no-progress", "--ros-args",
        "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
        "-p", "workers:=1", "-p", "batch_size:=32", "-p", "total_env_steps:=100000",
        "-p", "eval.every:=25", "-p", "eval.episodes:=1", tag="train")
    assert trainer.wait_for_stderr("recording the diagnostics", 60), trainer.stderr()
    got, _ = timed_get(ros, "/liayn_train", ["env", "paused", "total_env_steps"])
    assert got.values[0].string_value == "InvertedDoublePendulum", got.values
    assert got.values[1].bool_value is False and got.values[2].integer_value == 100000
    assert set_parameter(ros, "/liayn_train", "paused", boolean(True)).successful
    deadline = time.monotonic() + 30
    while "paused at iteration" not in trainer.stdout() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "paused at iteration" in trainer.stdout(), trainer.stdout()[-2000:]
    held = trainer.stdout().count("eval return")
    ros.spin_until(lambda: False, 3)
    assert trainer.stdout().count("eval return") == held
    assert set_parameter(ros, "/liayn_train", "paused", boolean(False)).successful
    deadline = time.monotonic() + 30
    while trainer.stdout().count("eval return") <= held and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "resumed at iteration" in trainer.stdout() and trainer.stdout().count("eval return") > held
    trainer.interrupt()
    assert trainer.wait(60) == 0, trainer.stderr()[-2000:]
