#!/usr/bin/env bash
# Benchmark of the node suite against the single-process trainer, measured in one run:
# SAM (WGAN-GP) on InvertedDoublePendulum from the shipped bag, with W = 1, 2, 4 workers,
# each configuration for the same env-step budget per worker, timed end to end:
#
#   single  liayn train            (W workers stepped in the trainer's process)
#   graph   liayn graph            (learner + W sim/policy node pairs composed in one process, DDS)
#   bus     liayn graph --in-process (the same, composed on the in-process bus: no DDS)
#   procs   launch_scripts/graph.sh (the same nodes as 1 + 2W processes, DDS)
#   split   liayn graph --remote-discriminator --remote-actor (the learner as critic
#           trainer, the discriminator and policy trainer nodes, W workers; composed, DDS)
#
# Each configuration runs twice, at B and 3B env steps per worker. The steady rate is
# 2B / (t(3B) - t(B)): start-up (discovery, loading the demonstrations, the player) cancels
# out, as it would over a long run. Printed: env steps/s end to end at 3B, the steady rate,
# the start-up it implies, and the suite's ratios to the single process for both.
#
#   launch_scripts/bench_suite.sh [B] [W...]        (default B = 4000, W = 1 2 4)
#
# Extra learner parameters for every configuration: BENCH_PARAMS="-p weights.every:=1";
# fewer configurations: BENCH_MODES="single bus" (single must be among them).
# Run it on a quiet machine: it measures wall clock.
set -euo pipefail
cd "$(dirname "$0")/.."
per_worker=${1:-4000}
shift || true
worker_counts=("$@")
[[ ${#worker_counts[@]} -gt 0 ]] || worker_counts=(1 2 4)
liayn=target/release/liayn
params=params/sam_wgangp_idp.yaml
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-57}
read -r -a bench_params <<<"${BENCH_PARAMS:-}"
common=(-p eval.every:=1000000 -p eval.episodes:=1 "${bench_params[@]}")

seconds() {  # seconds COMMAND...: wall-clock seconds of a command, its output in $out/log
    local t0 t1
    t0=$(date +%s.%N)
    "$@" >"$out/log" 2>&1 || { echo "failed: $*" >&2; tail -20 "$out/log" >&2; exit 1; }
    t1=$(date +%s.%N)
    awk "BEGIN { print $t1 - $t0 }"
}

run_mode() {  # run_mode MODE W STEPS: seconds of one configuration
    local mode=$1 w=$2 steps=$3 dir=$out/$1_$2_$3
    local budget=(-p "workers:=$w" -p "total_env_steps:=$steps" "${common[@]}")
    case $mode in
        single) seconds "$liayn" train --run-dir "$dir" --no-progress --ros-args --params-file "$params" "${budget[@]}" ;;
        graph) seconds "$liayn" graph --workers "$w" --run-dir "$dir" --ros-args --params-file "$params" "${budget[@]}" ;;
        bus) seconds "$liayn" graph --in-process --workers "$w" --run-dir "$dir" --ros-args --params-file "$params" "${budget[@]}" ;;
        procs) LIAYN_RUN_DIR=$dir seconds launch_scripts/graph.sh "$params" "$w" -- "${budget[@]}" ;;
        split) seconds "$liayn" graph --workers "$w" --remote-discriminator --remote-actor --run-dir "$dir" \
            --ros-args --params-file "$params" "${budget[@]}" ;;
    esac
}

read -r -a modes <<<"${BENCH_MODES:-single graph bus procs split}"
printf '%-7s %3s %10s %9s %9s %9s %9s %8s\n' mode W "steps/s" "vs single" steady "vs single" "start-up" "3B s"
for w in "${worker_counts[@]}"; do
    short=$((per_worker * w))
    long=$((3 * per_worker * w))
    declare -A t_short t_long
    for mode in "${modes[@]}"; do
        t_short[$mode]=$(run_mode "$mode" "$w" "$short")
        t_long[$mode]=$(run_mode "$mode" "$w" "$long")
    done
    for mode in "${modes[@]}"; do
        awk -v m="$mode" -v w="$w" -v s="$short" -v l="$long" -v ts="${t_short[$mode]}" -v tl="${t_long[$mode]}" \
            -v rs="${t_short[single]}" -v rl="${t_long[single]}" 'BEGIN {
                e2e = l / tl; steady = (l - s) / (tl - ts); start = ts - s / steady
                single_e2e = l / rl; single_steady = (l - s) / (rl - rs)
                printf "%-7s %3d %10.1f %8.2fx %9.1f %8.2fx %8.1fs %8.1f\n", m, w, e2e, e2e / single_e2e, steady, steady / single_steady, start, tl
            }'
    done
done
