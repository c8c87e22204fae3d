#!/usr/bin/env bash
# The README's first command: set everything up on a fresh machine, then run the main job.
# For now the main job is the MuJoCo simulator node driving Hopper with uniform random
# actions, publishing joint_states, /clock and step on ROS 2 (loopback DDS, ROS_DOMAIN_ID
# honoured), printing its progress. Extra arguments go to `liayn sim`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash launch_scripts/setup.sh
exec target/release/liayn sim --env Hopper --policy random --steps 20000 "$@"
