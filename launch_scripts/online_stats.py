#!/usr/bin/env python3
"""The table of docs/robot_learning.md from online runs (`launch_scripts/robot.sh`): per run,
the first evaluation at 90% of the expert (env steps, and wall clock from the learner's
start), the mean of the last 5 evaluations as a share of the expert's return, and the
worker's control loop from its summary line (logs/robot.log): period, jitter, latency from
state to command, and the share of late ticks.

    launch_scripts/online_stats.py --expert 3337.3 runs/online/hopper_seed0 runs/online/hopper_seed1 ...

With --floor R the shares are of the gap from R (doing nothing's return) to the expert's:
`(return - R) / (expert - R)`, for a task whose return is negative (the Panda's reach:
`--expert -2.9 --floor -56.9`).
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path


def evaluations(run: Path) -> list[dict[str, float]]:
    with (run / "eval.csv").open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def worker_summary(run: Path) -> dict[str, str]:
    lines = [line for line in (run / "logs" / "robot.log").read_text(errors="replace").splitlines()
             if line.startswith("summary:")]
    if not lines:
        return {}
    return dict(kv.split("=", 1) for kv in lines[-1].split()[1:] if "=" in kv)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--expert", type=float, required=True, help="the expert's return")
    ap.add_argument("--floor", type=float, default=0.0, help="doing nothing's return (default 0)")
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args()
    share = lambda r: (r - args.floor) / (args.expert - args.floor)
    print("| run | first at 90%: env steps (wall clock) | mean of last 5 / expert | period mean, jitter std (worst) | latency mean (max) | late ticks |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        rows = evaluations(run)
        first = next((r for r in rows if share(r["eval_return_mean"]) >= 0.9), None)
        last5 = [r["eval_return_mean"] for r in rows[-5:]]
        w = worker_summary(run)
        seed = re.sub(r".*seed", "seed ", run.name)
        reached = f"{first['env_steps'] / 1000:.0f}k ({first['wall_clock_s'] / 60:.1f} min)" if first else "not reached"
        late = (f"{int(w['late_ticks'])} of {int(w['commands'])} ({100 * int(w['late_ticks']) / int(w['commands']):.3f}%)"
                if w else "-")
        loop = f"{w['period_mean_ms']} ms, {w['jitter_std_ms']} ms ({w['jitter_max_ms']} ms)" if w else "-"
        latency = f"{w['latency_mean_ms']} ms ({w['latency_max_ms']} ms)" if w else "-"
        print(f"| {seed} | {reached} | {share(sum(last5) / len(last5)):.2f} | {loop} | {latency} | {late} |")


if __name__ == "__main__":
    main()
