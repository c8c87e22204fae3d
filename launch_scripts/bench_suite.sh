#!/usr/bin/env bash
# Benchmark of the node suite against the single-process trainer, measured in one run:
# SAM (WGAN-GP) on InvertedDoublePendulum from the shipped bag, with W = 1, 2, 4 workers,
# each configuration for the same env-step budget (STEPS_PER_WORKER x W), timed end to end
# (start-up included: loading the demonstrations, DDS discovery):
#
#   single  liayn train            (W workers stepped in the trainer's process)
#   graph   liayn graph            (learner + W sim/policy node pairs composed in one process, DDS)
#   bus     liayn graph --in-process (the same, composed on the in-process bus: no DDS)
#   procs   launch_scripts/graph.sh (the same nodes as 1 + 2W processes, DDS)
#   split   liayn graph --remote-discriminator --remote-actor (the learner as critic
#           trainer, the discriminator and policy trainer nodes, W workers; composed, DDS)
#
# Prints env steps/s and iterations/s of each, and the suite's ratio to the single process.
#
#   launch_scripts/bench_suite.sh [STEPS_PER_WORKER]     (default 1500)
set -euo pipefail
cd "$(dirname "$0")/.."
per_worker=${1:-1500}
liayn=target/release/liayn
params=params/sam_wgangp_idp.yaml
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-57}
common=(-p eval.every:=1000000 -p eval.episodes:=1)

seconds() {  # seconds COMMAND...: wall-clock seconds of a command, its output in $out/log
    local t0 t1
    t0=$(date +%s.%N)
    "$@" >"$out/log" 2>&1 || { echo "failed: $*" >&2; tail -20 "$out/log" >&2; exit 1; }
    t1=$(date +%s.%N)
    awk "BEGIN { print $t1 - $t0 }"
}

printf '%-7s %3s %9s %8s %10s %8s %9s\n' mode W env_steps seconds "steps/s" "it/s" "vs single"
for w in 1 2 4; do
    steps=$((per_worker * w))
    iterations=$((steps / (2 * w)))
    budget=(-p "workers:=$w" -p "total_env_steps:=$steps" "${common[@]}")
    single=$(seconds "$liayn" train --run-dir "$out/single_$w" --no-progress \
        --ros-args --params-file "$params" "${budget[@]}")
    graph=$(seconds "$liayn" graph --workers "$w" --run-dir "$out/graph_$w" \
        --ros-args --params-file "$params" "${budget[@]}")
    bus=$(seconds "$liayn" graph --in-process --workers "$w" --run-dir "$out/bus_$w" \
        --ros-args --params-file "$params" "${budget[@]}")
    procs=$(seconds launch_scripts/graph.sh "$params" "$w" -- "${budget[@]}")
    split=$(seconds "$liayn" graph --workers "$w" --remote-discriminator --remote-actor --run-dir "$out/split_$w" \
        --ros-args --params-file "$params" "${budget[@]}")
    for mode in single graph bus procs split; do
        t=${!mode}
        awk -v m="$mode" -v w="$w" -v s="$steps" -v t="$t" -v i="$iterations" -v r="$single" \
            'BEGIN { printf "%-7s %3d %9d %8.1f %10.1f %8.1f %9.2f\n", m, w, s, t, s / t, i / t, r / t }'

    done
done
