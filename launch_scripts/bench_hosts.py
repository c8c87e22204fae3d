#!/usr/bin/env python3
"""The node suite on W "hosts" against the single process of W workers, measured in one run.

Each host is a network namespace on one bridge (tests/python/lan.py; root only): the learner
on one, one worker (simulator + policy node) on each of W others, DDS by multicast discovery
on the link (`ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`). SAM (WGAN-GP) on
InvertedDoublePendulum from the shipped bag. Every configuration runs at B and 3B env steps
per worker; the steady rate 2BW / (t(3B) - t(B)) leaves start-up out.

The hosts share this machine's cores: the measured rate is what docs/scale.md's model
predicts for W workers on one machine of that many cores, not on W machines.

    sudo launch_scripts/bench_hosts.py [--steps B] [--workers 1 2 4] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "python"))
from lan import Lan, can_make_hosts  # noqa: E402

LIAYN = str(ROOT / "target" / "release" / "liayn")
PARAMS = str(ROOT / "params" / "sam_wgangp_idp.yaml")
COMMON = ["-p", "eval.every:=1000000", "-p", "eval.episodes:=1"]


def timed(cmd: list[str], env: dict, log: Path, timeout: float = 1800) -> float:
    t0 = time.monotonic()
    with log.open("w") as out:
        res = subprocess.run(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, timeout=timeout, cwd=ROOT)
    if res.returncode != 0:
        sys.exit(f"failed ({res.returncode}): {' '.join(cmd)}; see {log}")
    return time.monotonic() - t0


def single(workers: int, steps: int, out: Path) -> float:
    run = out / f"single_{workers}_{steps}"
    cmd = [LIAYN, "train", "--run-dir", str(run), "--no-progress", "--ros-args", "--params-file", PARAMS,
           "-p", f"workers:={workers}", "-p", f"total_env_steps:={steps}", *COMMON]
    return timed(cmd, dict(os.environ), out / f"{run.name}.log")


def on_hosts(workers: int, steps: int, out: Path, domain: int) -> float:
    lan = Lan(["learner", *[f"w{r}" for r in range(workers)]], tag=os.getpid() % 200 + 20).up()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    run = out / f"hosts_{workers}_{steps}"
    started = []
    try:
        for r in range(workers):
            ns = f"__ns:=/w{r}"
            for node, args in (("sim", ["sim", "--env", "InvertedDoublePendulum", "--seed", str(r), "--ros-args",
                                        "-r", ns, "-p", f"publish_clock:={'true' if r == 0 else 'false'}"]),
                               ("policy", ["policy", "--env", "InvertedDoublePendulum", "--rank", str(r),
                                           "--ros-args", "-r", ns])):
                log = (out / f"{run.name}_{node}{r}.log").open("w")
                started.append(subprocess.Popen([*lan[f"w{r}"].prefix(), LIAYN, *args], env=env,
                                                stdout=log, stderr=subprocess.STDOUT, cwd=ROOT))
        learner = [*lan["learner"].prefix(), LIAYN, "learner", "--run-dir", str(run), "--ros-args",
                   "--params-file", PARAMS, "-p", f"workers:={workers}", "-p", f"total_env_steps:={steps}", *COMMON]
        return timed(learner, env, out / f"{run.name}_learner.log")
    finally:
        for p in started:
            p.kill()
            p.wait()
        lan.down()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=4000, help="B: env steps per worker of the short run")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--domain", type=int, default=58)
    ap.add_argument("--out", type=Path, help="keep every run's logs in this new folder (default: a temporary one)")
    args = ap.parse_args()
    if not can_make_hosts():
        sys.exit("needs root and iproute2 (network namespaces)")
    print(f"{'W':>3} {'single steady':>14} {'hosts steady':>13} {'ratio':>6} {'hosts start-up':>15}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=False)  # never mix two benchmarks' logs
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        for w in args.workers:
            short, long = args.steps * w, 3 * args.steps * w
            ts = [single(w, n, out) for n in (short, long)]
            th = [on_hosts(w, n, out, args.domain) for n in (short, long)]
            s_rate = (long - short) / (ts[1] - ts[0])
            h_rate = (long - short) / (th[1] - th[0])
            print(f"{w:>3} {s_rate:>14.1f} {h_rate:>13.1f} {h_rate / s_rate:>5.2f}x {th[0] - short / h_rate:>14.1f}s",
                  flush=True)


if __name__ == "__main__":
    main()
