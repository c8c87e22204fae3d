"""Env steps per second of a plain MuJoCo loop in Python, on liayn's own MJCF.

The baseline for `cargo bench -p liayn_env` (benches/env_steps.rs), which runs this script
and prints its figure next to the Rust ones. One "env step" is what Gymnasium's
`do_simulation` does: write `ctrl`, then `mj_step` `frame_skip` times (one call with
`nstep`). Nothing else: no observation, reward or termination check. Every `--episode`
env steps the data is reset with `mj_resetData`, as a time limit would. The figure is the
best of `--rounds` timed rounds (the one least disturbed by other processes).

    python bench_mujoco_python.py --probe target/release/liayn-env-probe --env Hopper \\
        --frame-skip 4 --seconds 2
    python bench_mujoco_python.py --xml hopper.xml --frame-skip 4

The model comes either from `liayn-env-probe --dump-xml ENV` (the very text the Rust crate
compiles) or from a file. Prints one JSON object: env, frame_skip, steps (all rounds),
rounds, steps_per_s (best round), mujoco version.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time

import mujoco
import numpy as np


def load_model(args) -> mujoco.MjModel:
    if args.xml:
        return mujoco.MjModel.from_xml_path(args.xml)
    xml = subprocess.run(
        [args.probe, "--dump-xml", args.env], check=True, capture_output=True, text=True
    ).stdout
    return mujoco.MjModel.from_xml_string(xml)


def steps_per_second(model, frame_skip: int, seconds: float, rounds: int, episode: int, seed: int):
    """Best rate over `rounds` timed rounds sharing `seconds` (the least disturbed one)."""
    data = mujoco.MjData(model)
    low, high = model.actuator_ctrlrange.T
    # A fixed table of uniform random controls, cycled, so drawing them costs nothing.
    actions = np.random.default_rng(seed).uniform(low, high, size=(4096, model.nu))

    def run(n_steps: int, start: int) -> None:
        for k in range(start, start + n_steps):
            data.ctrl[:] = actions[k % len(actions)]
            mujoco.mj_step(model, data, nstep=frame_skip)
            if (k + 1) % episode == 0:
                mujoco.mj_resetData(model, data)

    run(200, 0)  # warm-up
    mujoco.mj_resetData(model, data)
    k, best = 0, 0.0
    for _ in range(rounds):
        steps, began = 0, time.perf_counter()
        while True:
            run(256, k)
            k += 256
            steps += 256
            elapsed = time.perf_counter() - began
            if elapsed >= seconds / rounds:
                best = max(best, steps / elapsed)
                break
    return k, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--probe", help="path of liayn-env-probe (with --env)")
    source.add_argument("--xml", help="path of an MJCF file")
    parser.add_argument("--env", default="", help="environment name for --probe")
    parser.add_argument("--frame-skip", type=int, required=True)
    parser.add_argument("--seconds", type=float, default=2.0, help="timed duration, all rounds")
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds; the best is kept")
    parser.add_argument("--episode", type=int, default=1000, help="env steps between resets")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.probe and not args.env:
        parser.error("--probe needs --env")

    model = load_model(args)
    steps, best = steps_per_second(
        model, args.frame_skip, args.seconds, args.rounds, args.episode, args.seed
    )
    print(json.dumps({
        "env": args.env or args.xml,
        "frame_skip": args.frame_skip,
        "steps": steps,
        "rounds": args.rounds,
        "steps_per_s": best,
        "mujoco": mujoco.__version__,
    }))


if __name__ == "__main__":
    main()
