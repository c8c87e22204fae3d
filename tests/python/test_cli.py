"""The `liayn` command line: listings, errors, parameters."""

import json

import pytest

from conftest import ROOT, release_binary, run_liayn

# The Gymnasium env that carries each liayn env's semantics (see test_envs_vs_gymnasium).
GYM_IDS = {
    "InvertedDoublePendulum": ("InvertedDoublePendulum-v4", {}),
    "Hopper": ("Hopper-v4", {}),
    "Walker2d": ("Walker2d-v4", {}),
    "HalfCheetah": ("HalfCheetah-v4", {}),
    "Ant": ("Ant-v4", {"use_contact_forces": True}),
    "Humanoid": ("Humanoid-v4", {}),
    # The paper-era variants: the same sizes, contact forces zero.
    "AntZeroContacts": ("Ant-v4", {"use_contact_forces": True}),
    "HumanoidZeroContacts": ("Humanoid-v4", {}),
}


def test_envs_json_is_exactly_the_listing():
    out = run_liayn("envs", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert [r["name"] for r in rows] == list(GYM_IDS)
    assert all(list(r) == ["name", "obs_dim", "act_dim", "horizon", "dt"] for r in rows), rows


def test_envs_sizes_match_gymnasium():
    import gymnasium

    rows = json.loads(run_liayn("envs", "--json").stdout)
    for r in rows:
        gym_id, kwargs = GYM_IDS[r["name"]]
        env = gymnasium.make(gym_id, **kwargs)
        try:
            assert r["obs_dim"] == env.observation_space.shape[0], gym_id
            assert r["act_dim"] == env.action_space.shape[0], gym_id
            assert r["horizon"] == env.spec.max_episode_steps, gym_id
        finally:
            env.close()


def test_envs_table():
    out = run_liayn("envs")
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    assert lines[0].split()[:5] == ["name", "obs_dim", "act_dim", "horizon", "dt"]
    assert [line.split()[0] for line in lines[1:]] == list(GYM_IDS)
    assert lines[2].split() == ["Hopper", "11", "3", "1000", "0.0080", "built", "in"]


def test_help_lists_the_nodes():
    out = run_liayn("--help")
    assert out.returncode == 0
    for sub in ("envs", "sim", "random-agent"):
        assert sub in out.stdout
    assert "--ros-args" in out.stdout


def test_unknown_env_is_a_clear_error():
    out = run_liayn("sim", "--env", "Hoper")
    assert out.returncode != 0
    assert 'unknown environment "Hoper"' in out.stderr
    assert "Hopper, Walker2d, HalfCheetah" in out.stderr
    out = run_liayn("random-agent", "--env", "Hoper")
    assert out.returncode != 0 and 'unknown environment "Hoper"' in out.stderr


@pytest.mark.parametrize(
    "args, code, needles",
    [
        (["--ros-args", "--remapp", "a:=b"], 2, ["unknown argument `--remapp`"]),
        (["--ros-args", "-p"], 2, ["`-p` needs a value"]),
        (["--ros-args", "-p", "seed=3"], 2, ["expected `name:=value`"]),
        (["--ros-args", "-p", "seed:=abc"], 1, ["`seed`", "an integer", "command line -p"]),
        (["--ros-args", "-p", "sed:=3"], 1, ["unknown parameter `sed`", "env, "]),
        (["--ros-args", "-p", "rate:=-1.0"], 1, ["`rate`", ">= 0"]),
        (["--rate", "-1"], 1, ["`rate`", ">= 0"]),
        (["--steps", "-5"], 2, ["--steps", "-5 is negative; give a whole number >= 0"]),
        (["--ros-args", "-p", "policy:=greedy"], 1, ["`policy`", "`none`, `random` or `commands`"]),
        (["--seed", "1", "--ros-args", "-p", "seed:=2"], 1, ["set both by command-line flag --seed"]),
        (["--ros-args", "-r", "__ns:=w0"], 1, ["must be absolute"]),
    ],
)
def test_bad_ros_args_say_what_is_wrong(args, code, needles):
    out = run_liayn("sim", *args)
    assert out.returncode == code, out.stderr
    for needle in needles:
        assert needle in out.stderr, out.stderr


def test_bad_params_files_name_the_key_and_the_file(tmp_path):
    cases = {
        "unknown.yaml": ("sim:\n  ros__parameters:\n    sed: 3\n", "unknown parameter `sed`"),
        "typed.yaml": ("/**/sim:\n  ros__parameters:\n    seed: three\n", "parameter `seed`"),
        "broken.yaml": ("sim:\n  ros__parameters: [\n", "not YAML"),
    }
    for name, (text, needle) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        out = run_liayn("sim", "--ros-args", "--params-file", str(path))
        assert out.returncode == 1, (name, out.stderr)
        assert needle in out.stderr and str(path) in out.stderr, (name, out.stderr)
    missing = tmp_path / "missing.yaml"
    out = run_liayn("sim", "--ros-args", "--params-file", str(missing))
    assert out.returncode == 1 and str(missing) in out.stderr and "cannot read" in out.stderr


def test_the_shipped_params_file_runs(tmp_path):
    out = run_liayn(
        "sim", "--policy", "random", "--steps", "50",
        "--ros-args", "--params-file", str(ROOT / "params" / "sim.yaml"),
        "-r", "__ns:=/cli_params",
    )
    assert out.returncode == 0, out.stderr
    assert "summary: steps=50 " in out.stdout


def test_params_file_values_apply(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    max_episodes: 2\n"
                    "/cli/sim:\n  ros__parameters:\n    env: InvertedDoublePendulum\n    policy: random\n")
    out = run_liayn("sim", "--ros-args", "--params-file", str(path), "-r", "__ns:=/cli")
    assert out.returncode == 0, out.stderr
    assert "summary: steps=" in out.stdout and " episodes=2 " in out.stdout, out.stdout
    assert "env InvertedDoublePendulum" in out.stderr


def test_bad_dds_environment_is_refused():
    import os
    import subprocess

    from conftest import release_binary

    for var, value, needle in [
        ("ROS_DOMAIN_ID", "300", "ROS_DOMAIN_ID=`300`: must be an integer in 0..=232"),
        ("ROS_DOMAIN_ID", "x", "ROS_DOMAIN_ID=`x`"),
        ("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF", "ROS_AUTOMATIC_DISCOVERY_RANGE=`OFF`"),
        ("LIAYN_UNRESPONSIVE_READER_TIMEOUT", "-1", "LIAYN_UNRESPONSIVE_READER_TIMEOUT=`-1`: must be"),
    ]:
        env = dict(os.environ, ROS_DOMAIN_ID="1")
        env[var] = value
        out = subprocess.run([str(release_binary("liayn")), "sim"], capture_output=True,
                             text=True, timeout=60, env=env)
        assert out.returncode == 1 and needle in out.stderr, out.stderr


@pytest.mark.parametrize("launch", sorted((ROOT / "launch_scripts").glob("*.launch.xml")), ids=lambda p: p.name)
def test_launch_files_run_real_commands(launch):
    """The ROS 2 launch files (untested under ros2 launch here: no ROS 2 on this machine)
    are well-formed and every node they start is a liayn subcommand whose flags it knows."""
    import re
    import xml.etree.ElementTree as ET

    root = ET.parse(launch).getroot()
    args = {a.get("name"): a.get("default") for a in root.iter("arg")}
    cmds = [e.get("cmd") for e in root.iter("executable")]
    assert cmds, launch
    for cmd in cmds:
        cmd = re.sub(r"\$\(var (\w+)\)", lambda m: args[m.group(1)], cmd)
        words = cmd.split()
        assert words[0] == "liayn", cmd
        own = words[1:words.index("--ros-args")] if "--ros-args" in words else words[1:]
        sub, flags = own[0], [w for w in own[1:] if w.startswith("--")]
        out = run_liayn(sub, "--help")
        assert out.returncode == 0, (cmd, out.stderr)
        for f in flags:
            assert f in out.stdout, (cmd, f)


def test_experiment_script_trains_each_variant_once_and_writes_its_figure(tmp_path):
    """`experiment.sh` at a smoke budget: the variants' runs, the PNGs and the table; a run
    shared by two figures (the base configuration) is trained once and then resumed."""
    import os
    import subprocess

    from conftest import next_domain_id

    env = dict(os.environ, EXP_ROOT=str(tmp_path), EXP_STEPS="48", EXP_EVAL_EVERY="8",
               ROS_DOMAIN_ID=str(next_domain_id()))

    def experiment(name, *flags):
        out = subprocess.run(["bash", "launch_scripts/experiment.sh", name, *flags], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stdout + out.stderr
        return out.stdout

    first = experiment("absorbing")
    root = tmp_path / "exp_idp"
    assert sorted(p.name for p in root.iterdir()) == ["absorbing", "absorbing=false_s0", "base_s0"]
    table = (root / "absorbing" / "table.md").read_text()
    assert "reduced budget: 1 worker" in table
    rows = [line for line in table.splitlines() if line.startswith("| absorbing |") or line.startswith("| no-absorbing |")]
    assert len(rows) == 4, table  # two variants, in the return table and the C-validity table
    assert all(r.split("|")[3].strip() == "3" for r in rows), rows  # 3 evaluations of 48 steps
    for png in ["return.png", "c_validity.png"]:
        assert (root / "absorbing" / png).stat().st_size > 1000
    assert "resuming" not in first
    second = experiment("reward_forms")
    assert f"resuming {root / 'base_s0'}" in second, second
    assert (root / "reward_forms" / "table.md").read_text().count("| minimax |") == 2
    # --plot-only trains nothing and says what is missing; --only trains what it names.
    experiment("gp_variants", "--plot-only")
    table = (root / "gp_variants" / "table.md").read_text()
    assert "Not run yet: DRAGAN seed 0, NAGARD seed 0." in table and "| WGAN-GP |" in table, table
    assert not (root / "penalty.kind=dragan_s0").exists()
    # --sn all puts spectral norm on every layer (the paper's text) in each variant: they are
    # runs of their own.
    experiment("gp_variants", "--only", "NAGARD", "--sn", "all")
    assert (root / "discriminator.spectral_norm=all,penalty.kind=nagard_s0" / "metrics.csv").is_file()
    params = (root / "discriminator.spectral_norm=all,penalty.kind=nagard_s0" / "params.yaml").read_text()
    assert 'spectral_norm: "all"' in params and 'kind: "nagard"' in params, params
    table = (root / "gp_variants" / "table.md").read_text()
    assert "spectral norm on all layers" in table and "Not run yet: WGAN-GP seed 0, DRAGAN seed 0." in table, table
    # A smaller budget afterwards: the runs are not trained further and the figure is cut.
    env["EXP_STEPS"] = "24"
    experiment("absorbing")
    rows = [line for line in (root / "absorbing" / "table.md").read_text().splitlines() if line.startswith("| absorbing |")]
    assert [r.split("|")[3].strip() for r in rows] == ["1", "1"], rows
    assert len((root / "base_s0" / "metrics.csv").read_text().splitlines()) == 1 + 3
    # A variant that fails (here: its checkpoint is damaged, so it cannot go on to a larger
    # budget) does not stop the figure: the others are trained and drawn, the failed one is
    # drawn up to where it stopped and named, and the script's exit status says so.
    ckpt = root / "absorbing=false_s0" / "checkpoints"
    for f in ckpt.rglob("state.safetensors"):
        f.write_bytes(b"not a safetensors file")
    env["EXP_STEPS"] = "64"
    out = subprocess.run(["bash", "launch_scripts/experiment.sh", "absorbing"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "failed: no-absorbing seed 0" in out.stderr, out.stderr
    table = (root / "absorbing" / "table.md").read_text()
    assert "Failed (drawn up to where they stopped): no-absorbing seed 0." in table, table
    points = {line.split("|")[1].strip(): line.split("|")[3].strip() for line in table.splitlines()
              if line.startswith("| absorbing |") or line.startswith("| no-absorbing |")}
    assert points == {"absorbing": "4", "no-absorbing": "3"}, table


def test_graph_script_runs_the_node_suite_and_resumes_it(tmp_path):
    """`graph.sh`: learner, bag player, simulator and policy node as separate processes over
    DDS, to a small budget; then again with LIAYN_RESUME=1 to a larger one."""
    import os
    import subprocess

    from conftest import next_domain_id

    env = dict(os.environ, LIAYN_RUN_DIR=str(tmp_path / "g"), ROS_DOMAIN_ID=str(next_domain_id()))

    def graph(steps, **extra):
        out = subprocess.run(
            ["bash", "launch_scripts/graph.sh", "params/sam_wgangp_idp.yaml", "1", "--",
             "-p", f"total_env_steps:={steps}", "-p", "wall_clock_hours:=0.0", "-p", "eval.every:=16",
             "-p", "eval.episodes:=1", "-p", "checkpoint.every_env_steps:=32"],
            cwd=ROOT, env=dict(env, **extra), capture_output=True, text=True, timeout=240)
        assert out.returncode == 0 and "every node ended well" in out.stdout, out.stdout + out.stderr
        return out.stdout

    import re

    def summary(out):
        m = re.search(r"^summary: iterations=(\d+) env_steps=(\d+) ", out, re.M)
        assert m, out
        return int(m.group(1)), int(m.group(2))

    first = graph(64)
    it1, steps1 = summary(first)
    # One iteration per 2 env steps; the policy node may have sent a few steps more than the
    # budget before it stopped (they are in the replay, not paid by an iteration).
    assert it1 == 32 and 64 <= steps1 <= 64 + 100, first
    rows = (tmp_path / "g" / "eval.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["16", "32"], rows
    second = graph(96, LIAYN_RESUME="1")
    it2, steps2 = summary(second)
    # It goes on from the checkpoint: an iteration per 2 of the steps it receives after the
    # resume, to the new budget (again with perhaps a step or two received and not paid).
    assert steps2 >= 96 and it1 + (96 - steps1) // 2 <= it2 <= it1 + (steps2 - steps1) // 2, (steps1, second)
    rows = (tmp_path / "g" / "eval.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [str(k) for k in range(16, it2 + 1, 16)], rows
    # The run dir alone resumes the learner node with the checkpoint's configuration (here at
    # its budget already: it ends at once, well, without a worker).
    out = subprocess.run([str(ROOT / "target/release/liayn"), "learner", "--resume", "--run-dir", str(tmp_path / "g")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"at iteration {it2}, {steps2} env steps" in out.stderr, out.stderr
    # The one-process trainer does not take it: it says which command does, and leaves the
    # run as it was.
    before = sorted(p.name for p in (tmp_path / "g").iterdir())
    out = subprocess.run([str(ROOT / "target/release/liayn"), "train", "--resume", str(tmp_path / "g")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "liayn graph --resume --run-dir" in out.stderr, out.stderr
    assert sorted(p.name for p in (tmp_path / "g").iterdir()) == before


def test_graph_with_a_bad_demonstration_source_fails_within_30_s_with_the_reason(tmp_path):
    """The composed graph does not wait for demonstrations that cannot come: a missing or
    foreign bag ends it with the bag player's error, a bag with fewer episodes than demos.num
    with the learner's account of what it heard."""
    import os
    import subprocess
    import time

    from conftest import next_domain_id

    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as RosbagsWriter
    from rosbags.typesys import Stores, get_typestore

    (tmp_path / "not_a_bag").mkdir()
    (tmp_path / "not_a_bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    # A bag whose demonstration topic holds std_msgs/String (written by rosbags): refused
    # before any node starts, naming the type found and the one expected (it once gave
    # 2000 `unreadable message` warnings, then waited out demos.timeout_s, 300 s).
    store = get_typestore(Stores.ROS2_HUMBLE)
    string = store.types["std_msgs/msg/String"]
    with RosbagsWriter(tmp_path / "strings", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/w0/step", "std_msgs/msg/String", typestore=store)
        for k in range(2000):
            w.write(conn, 1_000_000 * (k + 1), bytes(store.serialize_cdr(string(data=f"x{k}"), "std_msgs/msg/String")))
    cases = [
        (["-p", f"demos.path:={tmp_path / 'missing'}"], "missing", 30),
        (["-p", f"demos.path:={tmp_path / 'not_a_bag'}"], "not_a_bag", 30),
        (["-p", "demos.path:=bags/idp_expert", "-p", "demos.num:=50"], "heard 16 of the 50 demonstration episodes", 30),
        (["-p", f"demos.path:={tmp_path / 'strings'}", "-p", "demos.topic:=/w0/step"],
         "holds std_msgs/msg/String, not demonstrations: demos.topic must be a topic of type liayn_msgs/msg/EnvStep", 10),
    ]
    for extra, says, bound in cases:
        env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()))
        start = time.monotonic()
        out = subprocess.run(
            [str(ROOT / "target/release/liayn"), "graph", "--workers", "1", "--run-dir", str(tmp_path / "run"),
             "--ros-args", "--params-file", "params/sam_wgangp_idp.yaml", *extra],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        took = time.monotonic() - start
        assert out.returncode != 0, out.stdout + out.stderr
        assert says in out.stderr, out.stderr
        assert took < bound, f"{took:.1f} s"
        assert "results in" not in out.stdout and not (tmp_path / "run").exists(), out.stdout
        assert out.stderr.count("unreadable message") <= 10, out.stderr[-2000:]



@pytest.mark.parametrize("env,n_step,bag", [("HalfCheetah", 1, "halfcheetah"), ("Hopper", 10, "hopper"),
                                            ("AntZeroContacts", 1, "ant"),
                                            ("HumanoidZeroContacts", 1, "humanoid"),
                                            ("InvertedDoublePendulum", 10, "idp")])
def test_card_runs_take_the_envs_own_sam_file(tmp_path, env, n_step, bag):
    """`card.sh run` trains from the env's params/sam_wgangp_<env>.yaml where there is one
    (the 1-step targets of HalfCheetah, Ant and Humanoid, decisions 0011-0013), else the
    Hopper file: the configuration it hands the trainer, printed by the real binary."""
    import os
    import subprocess
    from conftest import next_domain_id

    # The trainer's command line, printed as a params file instead of run.
    shim = tmp_path / "liayn"
    shim.write_text(
        "#!/usr/bin/env bash\n"
        "[[ $1 == train ]] || exit 9\n"
        "shift; while [[ $1 != --ros-args ]]; do shift; done\n"
        f"exec {release_binary('liayn')} train --print-params \"$@\"\n"
    )
    shim.chmod(0o755)
    env_vars = dict(os.environ, LIAYN=str(shim), CARD_RUNS=str(tmp_path / "runs"),
                    ROS_DOMAIN_ID=str(next_domain_id()))
    out = subprocess.run(["bash", "launch_scripts/card.sh", "run", env, "0"], cwd=ROOT, env=env_vars,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert f"    env: \"{env}\"" in out.stdout, out.stdout
    assert f"    n_step: {n_step}\n" in out.stdout, out.stdout
    assert f"bags/{bag}_expert" in out.stdout, out.stdout
    assert "    workers: 1\n" in out.stdout, out.stdout


@pytest.mark.parametrize("params_file", sorted(p.name for p in (ROOT / "params").glob("*.yaml")
                                               if "liayn_train:" in p.read_text()))
def test_every_shipped_trainer_file_loads_and_names_a_bag_of_its_env(params_file):
    """Each trainer file in params/ is accepted by the real binary, and one that trains
    from a bag names a shipped bag recorded in the file's own env (the bag's metadata)."""
    import subprocess
    import yaml

    out = subprocess.run([str(release_binary("liayn")), "train", "--print-params", "--ros-args",
                          "--params-file", f"params/{params_file}"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    printed = yaml.safe_load(out.stdout)["liayn_train"]["ros__parameters"]
    if printed["mode"] not in ("imitation", "gail") or printed["demos"]["source"] != "bag":
        return
    metadata = ROOT / printed["demos"]["path"] / "metadata.yaml"
    assert metadata.is_file(), f"{params_file}: no bag at {metadata.parent}"
    # A task file records its demonstrations under its `name:`.
    env = printed["env"]
    if env.endswith(".yaml"):
        env = yaml.safe_load((ROOT / env).read_text())["name"]
    assert f"liayn_env: {env}\n" in metadata.read_text(), \
        f"{params_file}: {metadata.parent.name} was not recorded in {env}"


def test_a_node_starting_logs_no_live_parameter_as_set():
    # ros2-client runs the set action for every declared value at start; the node once
    # logged `parameter rate set: 0 -> 0` for it, as if someone had set it.
    out = run_liayn("sim", "--env", "Hopper", "--policy", "random", "--steps", "300", timeout=60)
    assert out.returncode == 0, out.stderr
    assert "parameter rate set" not in out.stderr and "set to" not in out.stderr, out.stderr
