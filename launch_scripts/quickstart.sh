#!/usr/bin/env bash
# The README's first command: set everything up on a fresh machine, then run the main job:
# SAM on Hopper imitating the shipped expert from its bag (bags/hopper_expert, 10
# demonstrations subsampled by 20), as the node suite composed in one process (`liayn
# graph`: a bag player node, the learner and one rollout worker, a MuJoCo simulator node and
# a policy node, over loopback DDS on ROS_DOMAIN_ID), for 300k env steps. An evaluation of 5
# episodes every 1000 iterations (2000 env steps) keeps evaluation a small share of the run;
# a progress line every 10 s shows the last return beside the expert's. It writes
# runs/quickstart/ (eval.csv, learning_curve.png, the diagnostics bag, checkpoints/). Ctrl-C
# ends it cleanly with a checkpoint; `target/release/liayn graph --resume --run-dir
# runs/quickstart` goes on from it. If runs/quickstart already holds a run, it resumes it.
#
#   launch_scripts/quickstart.sh            # the main job
#   launch_scripts/quickstart.sh --full     # the paper's configuration: 16 workers, 10M env
#                                           # steps, 10 evaluation episodes every 10 iterations
# Other arguments go to the run's --ros-args, e.g. `-p total_env_steps:=500000`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash launch_scripts/setup.sh
run_dir=runs/quickstart
if [[ -e $run_dir/checkpoints/latest ]]; then
    echo "quickstart: $run_dir holds a run; resuming it (remove the folder to start afresh)"
    exec target/release/liayn graph --resume --run-dir "$run_dir"
fi
if [[ ${1:-} == --full ]]; then
    shift
    exec target/release/liayn graph --run-dir "$run_dir" \
        --ros-args --params-file params/sam_wgangp_hopper.yaml "$@"
fi
exec target/release/liayn graph --workers 1 --run-dir "$run_dir" \
    --ros-args --params-file params/sam_wgangp_hopper.yaml -p total_env_steps:=300000 \
    -p eval.every:=1000 -p eval.episodes:=5 "$@"
