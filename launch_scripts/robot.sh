#!/usr/bin/env bash
# SAM learning on a robot, in real time: the learner node (`liayn learner`) and the robot
# worker (`liayn robot`) on the robot's own topics (joint_states in, commands out, its
# std_srvs/srv/Trigger reset service), every node's output in <run dir>/logs/<node>.log.
#
#   launch_scripts/robot.sh PARAMS_FILE [-- extra --ros-args for the robot worker]
#   launch_scripts/robot.sh params/sam_wgangp_hopper.yaml
#
# With LIAYN_STAND_IN=1 (the default) a simulator stands in for the robot: `liayn sim
# --policy commands --rate 1 -p reset_on_end:=false`, free-running in real time, applying
# the newest command, its physics running on after a fall until its `~/reset` service is
# called, as a robot's would. LIAYN_STAND_IN=0 leaves the robot to you: remap the worker's
# `joint_states`, `commands` and `reset_service` to your robot's (docs/robot_learning.md).
#
# The worker appends a row per episode to <run dir>/robot_timing.csv (its control period,
# jitter, the states' age when acted on, late ticks). The learner's budget and the environment come from the params file (`liayn_train:`),
# with `workers: 1`. The learner writes into runs/robot_<params>/ (LIAYN_RUN_DIR: another
# folder); LIAYN_RESUME=1 goes on from its latest checkpoint there. LIAYN_SEED=K runs seed K
# (the learner's, the stand-in's and the worker's) instead of the params file's. The learner ends the
# run (its budget, or Ctrl-C); the worker and the stand-in are workers of supervise.bash:
# LIAYN_RESPAWN=1 restarts one that ended. LIAYN=PATH runs another liayn binary. Runs on
# ROS_DOMAIN_ID (default 0), loopback.
set -uo pipefail
cd "$(dirname "$0")/.."

if [[ $# -lt 1 || ! -f "$1" ]]; then
    echo "usage: $0 PARAMS_FILE [-- robot worker ROS args]" >&2
    exit 2
fi
params=$1
shift
[[ "${1:-}" == "--" ]] && shift
liayn=${LIAYN:-target/release/liayn}
if [[ ! -x $liayn ]]; then
    echo "$liayn is missing: run launch_scripts/setup.sh first" >&2
    exit 2
fi
field() { sed -n "s/^ *$1: *\([^ #]*\).*/\1/p" "$params" | head -n 1; }
env_name=$(field env)
seed=$(field seed)
seed=${LIAYN_SEED:-${seed:-0}}
run_dir=${LIAYN_RUN_DIR:-runs/robot_$(basename "$params" .yaml)}
logs=$run_dir/logs
mkdir -p "$logs"

sv_liayn=$liayn
sv_logs=$logs
# shellcheck source=launch_scripts/supervise.bash
source launch_scripts/supervise.bash

learner_flags=()
[[ ${LIAYN_RESUME:-0} == 1 ]] && learner_flags+=(--resume)
sv_start learner end learner --run-dir "$run_dir" "${learner_flags[@]}" --ros-args --params-file "$params" \
    -p workers:=1 -p threads:=1 -p seed:="$seed"
if [[ ${LIAYN_STAND_IN:-1} == 1 ]]; then
    sv_start sim worker sim --env "$env_name" --seed "$seed" --policy commands --rate 1 \
        --ros-args -p reset_on_end:=false -p publish_clock:=false
fi
sv_start robot worker robot --env "$env_name" --seed "$seed" --ros-args -p timing_log:="$run_dir/robot_timing.csv" "$@"
sv_run_showing_learner "$run_dir"
exit $?
