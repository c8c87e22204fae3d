#!/usr/bin/env bash
# One rollout worker of the node suite: a simulator node and a policy node in namespace
# /w<RANK>, for a learner that runs elsewhere (another process, or another host on the LAN).
#
#   launch_scripts/worker.sh ENV RANK [SEED]
#
# Across hosts, export the same ROS_DOMAIN_ID on every host and
# ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (liayn stays on loopback otherwise); the nodes find
# each other by multicast on the link. The worker waits for the learner's actor, is paced
# by it, and can be stopped or killed and started again at any time: the learner takes it
# back as a new incarnation. It runs until stopped: when a learner's run ends, it waits for
# the next learner. Ctrl-C (or SIGTERM) stops both nodes with SIGINT (SIGKILL after
# LIAYN_STOP_TIMEOUT = 10 s, or at a second Ctrl-C). Both nodes are required: if one ends
# on its own (an error, a crash, kill -9), the other gets SIGINT, SIGKILL after
# LIAYN_KILL_AFTER = 3 s, and the script exits non-zero within ~3.5 s, naming the node and
# how it ended. LIAYN_RESPAWN=1 restarts a node that ended instead, with the same
# arguments, after LIAYN_RESPAWN_DELAY seconds (default 1; LIAYN_RESPAWN_MAX restarts per
# node, default no limit); details in launch_scripts/supervise.bash. Logs in
# runs/worker<RANK>_logs/ (LIAYN_LOGS: another folder).
set -uo pipefail
cd "$(dirname "$0")/.."
if [[ $# -lt 2 ]]; then
    echo "usage: $0 ENV RANK [SEED]" >&2
    exit 2
fi
env_name=$1
rank=$2
seed=${3:-0}
liayn=target/release/liayn
[[ -x $liayn ]] || { echo "$liayn is missing: run launch_scripts/setup.sh first" >&2; exit 2; }
logs=${LIAYN_LOGS:-runs/worker${rank}_logs}
mkdir -p "$logs"
clock=false
[[ $rank == 0 ]] && clock=true
sv_liayn=$liayn
sv_logs=$logs
# shellcheck source=launch_scripts/supervise.bash
source launch_scripts/supervise.bash
sv_start sim worker sim --env "$env_name" --seed $((seed + rank)) \
    --ros-args -r "__ns:=/w$rank" -p "publish_clock:=$clock"
sv_start policy worker policy --env "$env_name" --rank "$rank" --seed "$seed" \
    --ros-args -r "__ns:=/w$rank"
echo "worker $rank: sim (pid ${sv_pid[sim]}), policy (pid ${sv_pid[policy]}), logs in $logs"
# Until a signal, or until one of the two ends on its own.
sv_run
