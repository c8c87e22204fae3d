#!/usr/bin/env bash
# Launches one experiment as a ROS 2 graph of separate processes on this machine:
# the learner node and W rollout workers (a simulator node + a policy node each, in
# namespace /w<rank>), every node's output in runs/<name>/logs/<node>.log.
#
#   launch_scripts/graph.sh PARAMS_FILE [WORKERS] [-- extra --ros-args for the learner]
#   launch_scripts/graph.sh params/sam_wgangp_idp.yaml 2
#
# The environment and the seed come from the params file (its `liayn_train:` block, as for
# `liayn train`). Demonstrations from a bag (`demos: {source: bag, path: ..., topic: ...}`)
# reach the learner through a bag player node (`liayn play`, topic /expert/step), as they
# would from `ros2 bag play`; LIAYN_DEMOS=file makes the learner read the bag itself.
# LIAYN_D_NODE=1 trains the discriminator in its own node (`liayn discriminator`); the
# learner then takes its weights, and both read the demonstration bag themselves.
# LIAYN_ACTOR_NODE=1 trains the actor in a policy trainer node (`liayn policy-trainer`);
# the learner is then the critic trainer. Runs on ROS_DOMAIN_ID (default 0), loopback.
#
# Every node is required, as ros2 launch's required nodes are (launch_scripts/supervise.bash
# has the details): the run ends well when the learner exits 0 (its budget, or Ctrl-C);
# the bag player and the split trainer nodes may end 0 before it (done). Any node that
# ends otherwise (an error, a crash, kill -9), or a simulator or policy node that ends at
# all, stops every other node (SIGINT, SIGKILL after LIAYN_KILL_AFTER = 3 s) and the script
# exits non-zero within ~3.5 s, naming the node and how it ended. Ctrl-C (or SIGTERM)
# stops every node with SIGINT, so each finishes what it writes (SIGKILL after
# LIAYN_STOP_TIMEOUT = 10 s, or at a second Ctrl-C at least 1 s after the first); the exit status is 0 only if every
# node ended well (the first failure's status otherwise, and the failing nodes are named).
# LIAYN_RESPAWN=1 restarts a simulator or policy node that ended, with the same arguments,
# after LIAYN_RESPAWN_DELAY seconds (default 1; LIAYN_RESPAWN_MAX: restarts per node,
# default no limit); the learner takes it back as a new incarnation. The learner, the
# trainers and the player stay required.
# The learner writes into runs/graph_<params>_w<W>/ (LIAYN_RUN_DIR: another folder);
# LIAYN_RESUME=1 makes the trainer nodes go on from their latest checkpoints there (the
# workers start afresh and take the current actor), with the budget of this launch.
set -uo pipefail
cd "$(dirname "$0")/.."

if [[ $# -lt 1 || ! -f "$1" ]]; then
    echo "usage: $0 PARAMS_FILE [WORKERS] [-- learner ROS args]" >&2
    exit 2
fi
params=$1
workers=${2:-1}
shift $(( $# >= 2 ? 2 : 1 ))
[[ "${1:-}" == "--" ]] && shift
liayn=target/release/liayn
if [[ ! -x $liayn ]]; then
    echo "$liayn is missing: run launch_scripts/setup.sh first" >&2
    exit 2
fi
field() { sed -n "s/^ *$1: *\([^ #]*\).*/\1/p" "$params" | head -n 1; }
env_name=$(field env)
seed=$(field seed)
seed=${seed:-0}
name=$(basename "$params" .yaml)_w${workers}
run_dir=${LIAYN_RUN_DIR:-runs/graph_$name}
logs=$run_dir/logs
mkdir -p "$logs"

sv_liayn=$liayn
sv_logs=$logs
# shellcheck source=launch_scripts/supervise.bash
source launch_scripts/supervise.bash

demos_line=$(grep -m 1 '^ *demos: *{' "$params" || true)
demos_field() { sed -n "s/.*[{ ,]$1: *\([^,} ]*\).*/\1/p" <<<"$demos_line"; }
player_args=()
d_node=${LIAYN_D_NODE:-0}
actor_node=${LIAYN_ACTOR_NODE:-0}
learner_flags=()
resume_flags=()
[[ ${LIAYN_RESUME:-0} == 1 ]] && resume_flags=(--resume)
learner_flags+=("${resume_flags[@]}")
trainers=1
if [[ $d_node == 1 ]]; then
    learner_flags+=(--remote-discriminator)
    trainers=$((trainers + 1))
fi
if [[ $actor_node == 1 ]]; then
    learner_flags+=(--remote-actor)
    trainers=$((trainers + 1))
fi
if [[ "${LIAYN_DEMOS:-player}" == player && $d_node != 1 && $actor_node != 1 && "$(demos_field source)" == bag ]]; then
    bag=$(demos_field path)
    topic=$(demos_field topic)
    topic=${topic:-/w0/step}
    player_args=(-p demos.source:=topic -p demos.topic:=/expert/step)
fi
sv_start learner end learner --run-dir "$run_dir" "${learner_flags[@]}" --ros-args --params-file "$params" \
    -p "workers:=$workers" "${player_args[@]}" "$@"
if [[ $d_node == 1 ]]; then
    sv_start discriminator once discriminator --run-dir "$run_dir/discriminator" "${resume_flags[@]}" --ros-args --params-file "$params" -p "workers:=$workers" "$@"
fi
if [[ $actor_node == 1 ]]; then
    sv_start policy_trainer once policy-trainer --run-dir "$run_dir/policy_trainer" "${resume_flags[@]}" --ros-args --params-file "$params" -p "workers:=$workers" "$@"
fi
if [[ ${#player_args[@]} -gt 0 ]]; then
    # Plays once the learner listens; the learner takes the first demos.num episodes. The
    # bags are in simulated time (Hopper's 16 episodes: 128 s): play ~1500 messages/s, a
    # pace the learner keeps (as `liayn graph` does).
    info=$($liayn bag info "$bag")
    seconds=$(sed -nE 's/^Duration: +([0-9.]+)s.*/\1/p' <<<"$info")
    count=$(grep -E "Topic: $topic " <<<"$info" | sed -nE 's/.*Count: ([0-9]+).*/\1/p')
    rate=$(awk -v s="${seconds:-0}" -v n="${count:-0}" 'BEGIN { r = (n > 0 && s > 0) ? s * 1500 / n : 1; printf "%.4f", (r < 0.001 ? 0.001 : r) }')
    sv_start player once play "$bag" --topics "$topic" -m "$topic:=/expert/step" --wait-for-subscribers --rate "$rate"
fi
for ((rank = 0; rank < workers; rank++)); do
    clock=false
    [[ $rank == 0 ]] && clock=true
    sv_start "sim$rank" worker sim --env "$env_name" --seed $((seed + rank)) \
        --ros-args -r "__ns:=/w$rank" -p "publish_clock:=$clock"
    sv_start "policy$rank" worker policy --env "$env_name" --rank "$rank" --seed "$seed" \
        --ros-args -r "__ns:=/w$rank" -p "trainers:=$trainers"
done
sv_run_showing_learner "$run_dir"
exit $?
