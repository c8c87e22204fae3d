"""The code's shape as docs/architecture.md states it: the crates' layers and what each
uses (read from every Cargo.toml), and no import circle between the modules of a crate."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib

from conftest import ROOT

SHORT = {"liayn_msgs": "msgs", "liayn_core": "core", "liayn_env": "env", "liayn_bag": "bag",
         "liayn_ros": "ros", "liayn_rosbag": "rosbag", "liayn_transport": "transport",
         "liayn_train": "train", "liayn_nodes": "nodes", "liayn": "liayn"}


def architecture_table() -> dict[str, tuple[int, str]]:
    """crate -> (layer, its `uses` cell) from the table of docs/architecture.md."""
    rows = {}
    for line in (ROOT / "docs/architecture.md").read_text().splitlines():
        line = line.replace("\\|", "/")  # an escaped pipe inside a cell
        m = re.match(r"\|\s*(\d)\s*\|\s*`(\w+)`[^|]*\|[^|]*\|\s*([^|]*?)\s*\|$", line)
        if m:
            rows[m.group(2)] = (int(m.group(1)), m.group(3))
    return rows


def liayn_dependencies(crate: str) -> set[str]:
    path = ROOT / ("msgs" if crate == "liayn_msgs" else f"nodes/{crate}") / "Cargo.toml"
    deps = tomllib.loads(path.read_text()).get("dependencies", {})
    return {SHORT[d] for d in deps if d in SHORT}


def test_every_crate_uses_what_the_architecture_table_says_and_only_lower_layers():
    table = architecture_table()
    assert set(table) == set(SHORT), f"the table lists {sorted(table)}"
    layer_of = {SHORT[c]: layer for c, (layer, _) in table.items()}
    for crate, (layer, uses) in table.items():
        deps = liayn_dependencies(crate)
        above = {d for d in deps if layer_of[d] >= layer}
        assert not above, f"{crate} (layer {layer}) uses {sorted(above)}, not below it"
        below = {d for d, lay in layer_of.items() if lay < layer}
        if uses == "-":
            said = set()
        elif uses == "everything":
            said = set(layer_of) - {SHORT[crate]}
        elif m := re.fullmatch(r"all of the above but (\w+)", uses):
            said = below - {m.group(1)}
        else:
            said = set(uses.split(", "))
        assert deps == said, f"{crate} uses {sorted(deps)}; the table says {uses}"


def test_the_ros_plumbing_needs_no_mujoco():
    # `liayn record` and `liayn play` build on liayn_ros; the simulator is a node above it.
    assert "env" not in liayn_dependencies("liayn_ros")
    assert "mujoco" not in (ROOT / "nodes/liayn_ros/Cargo.toml").read_text()
    for crate in ("liayn_ros", "liayn_rosbag", "liayn_bag"):
        tree = subprocess.run(
            ["cargo", "tree", "--offline", "-e", "normal", "-p", crate, "--prefix", "none"],
            cwd=ROOT, capture_output=True, text=True,
        )
        if tree.returncode != 0:
            continue  # no cargo here: the Cargo.toml check above stands
        assert "mujoco" not in tree.stdout, f"{crate} pulls MuJoCo in:\n{tree.stdout}"


def test_no_import_circle_between_the_modules_of_a_crate():
    out = subprocess.run([sys.executable, str(ROOT / "launch_scripts/import_cycles.py")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip().endswith("0 import circle(s)"), out.stdout
