#!/usr/bin/env python3
"""A scripted trot for the Unitree Go2 of tasks/robots/go2_trot.yaml, as a ROS 2 node in
rclpy: it answers each `sensor_msgs/JointState` on `joint_states` with the 12 joint targets
of an open-loop trot, as a `std_msgs/Float64MultiArray` on
`forward_position_controller/commands` (the ros2_control description's joint order: FL, FR,
RL, RR legs, each hip, thigh, calf): what a ros2_control forward position controller takes.
The diagonal pairs (FL+RR, FR+RL) swing in antiphase; each thigh swings about the standing
pose and each calf folds to lift the foot just before it swings forward. The gait starts
from the standing pose at each episode, its amplitude ramped in over half a second. The
demonstrator of launch_scripts/example_own_robot.sh's Go2 run.

    .venv/bin/python launch_scripts/scripted_trot.py [--seconds S] [--ros-args ...]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

LEGS = ["FL", "FR", "RL", "RR"]
JOINTS = [f"{leg}_{part}_joint" for leg in LEGS for part in ("hip", "thigh", "calf")]
LEG_PHASE = {"FL": 0.0, "RR": 0.0, "FR": math.pi, "RL": math.pi}   # a trot: diagonals together
STAND = {"hip": 0.0, "thigh": 0.8, "calf": -1.5}   # the task's reset pose
PERIOD = 0.4        # s per gait cycle
THIGH_AMP = 0.45    # rad about the standing thigh angle
CALF_AMP = 0.6      # rad of calf fold at the top of the swing
LIFT_LEAD = -0.8    # rad: the phase of the fold against the thigh's swing
RAMP = 0.5          # s to reach full amplitude
NEW_EPISODE_GAP = 0.25   # s without joint states: the robot was reset


class Trot:
    """`command(t)`: the 12 joint targets `t` seconds into an episode."""

    def command(self, t: float) -> list[float]:
        ramp = min(1.0, t / RAMP)
        phase = 2 * math.pi * t / PERIOD
        out = []
        for leg in LEGS:
            p = phase + LEG_PHASE[leg]
            out += [
                STAND["hip"],
                # A positive thigh angle swings the foot backwards: forwards while lifted.
                STAND["thigh"] + ramp * THIGH_AMP * math.cos(p),
                STAND["calf"] - ramp * CALF_AMP * max(0.0, math.sin(p + LIFT_LEAD)),
            ]
        return out


class EpisodeClock:
    """Seconds into the episode of each joint state, from its stamp (the simulator's time);
    a stamp that goes back, or a pause of NEW_EPISODE_GAP in arrival, starts a new episode."""

    def __init__(self):
        self.start = None
        self.last_stamp = None
        self.last_arrival = -math.inf

    def elapsed(self, stamp: float) -> float:
        arrival = time.monotonic()
        if self.last_stamp is None or stamp < self.last_stamp or arrival - self.last_arrival > NEW_EPISODE_GAP:
            self.start = stamp
        self.last_stamp, self.last_arrival = stamp, arrival
        return stamp - self.start


def main() -> int:
    from scripted_node import run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: on Ctrl-C)")
    args, ros_args = parser.parse_known_args()
    trot, clock = Trot(), EpisodeClock()

    def answer(msg, logger):
        if not set(JOINTS) <= set(msg.name):
            logger.error(f"joint state without the Go2's 12 leg joints: {list(msg.name)}")
            return None
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        return trot.command(clock.elapsed(stamp))

    return run("scripted_trot", "forward_position_controller/commands", answer, args.seconds, ros_args)


if __name__ == "__main__":
    sys.exit(main())
