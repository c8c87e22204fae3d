#!/usr/bin/env bash
# The README's first command: set everything up on a fresh machine, then run the main job:
# SAM with the WGAN-GP penalty on Hopper, imitating the shipped expert from its bag
# (bags/hopper_expert, 10 demonstrations subsampled by 20), as the node suite composed in
# one process (`liayn graph`: a bag player node, the learner and 2 rollout workers, each a
# MuJoCo simulator node and a policy node, over loopback DDS on ROS_DOMAIN_ID). It prints
# its evaluations (eval.every iterations of the params file) and a progress line every
# 10 s, and writes runs/quickstart/eval.csv, learning_curve.png, the diagnostics bag and
# checkpoints/. Ctrl-C ends it cleanly with a checkpoint. Extra arguments go to the --ros-args of the
# run, e.g. `-p total_env_steps:=200000`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash launch_scripts/setup.sh
exec target/release/liayn graph --workers 2 --run-dir runs/quickstart \
    --ros-args --params-file params/sam_wgangp_hopper.yaml -p total_env_steps:=1000000 "$@"
