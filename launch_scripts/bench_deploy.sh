#!/usr/bin/env bash
# Benchmark of `liayn deploy` (the policy as a controller node) driving the free-running
# simulator (`liayn sim --policy commands --rate 1`: real time, like a robot), against the
# same expert in lock-step with the simulator (`liayn demos`, the reference), in one run:
# the return of each episode (same reset seeds), and the control loop's rate, jitter and
# state-to-command latency as the deploy node measures them.
#
#   launch_scripts/bench_deploy.sh [ENV] [EPISODES]      (default Hopper 5)
set -euo pipefail
cd "$(dirname "$0")/.."
env=${1:-Hopper}
episodes=${2:-5}
liayn=target/release/liayn
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-58}

# The reference: the expert in lock-step (it waits for each step, sees each state fresh).
"$liayn" demos --env "$env" --episodes "$episodes" --seed 0 -o "$out/lockstep" >"$out/demos.log" 2>&1 \
    || { tail -20 "$out/demos.log" >&2; exit 1; }
lockstep=$(grep -E '^episode' "$out/demos.log" | sed -E 's/.*return +([-0-9.]+),.*/\1/' | paste -sd,)

# Deployed: the simulator runs in real time and applies the newest command; the deploy
# node ticks at the task's control rate on its own clock.
"$liayn" sim --env "$env" --policy commands --rate 1 --episodes "$episodes" --seed 0 \
    --ros-args -r __ns:=/bench >"$out/sim.log" 2>&1 &
sim=$!
"$liayn" deploy --env "$env" --policy "experts/$env" --ros-args -r __ns:=/bench >"$out/deploy.log" 2>&1 &
deploy=$!
wait "$sim" || { tail -20 "$out/sim.log" >&2; kill "$deploy"; exit 1; }
kill -INT "$deploy"
wait "$deploy" || true
value() { grep '^summary:' "$1" | tr ' ' '\n' | sed -n "s/^$2=//p"; }
deployed=$(value "$out/sim.log" returns)

echo "env $env, $episodes episodes (reset seed 0), $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
echo "lock-step returns: $lockstep"
echo "deployed returns:  $deployed"
awk -v a="$lockstep" -v b="$deployed" 'BEGIN {
    n = split(a, x, ","); split(b, y, ",");
    for (i = 1; i <= n; i++) { sa += x[i]; sb += y[i] }
    printf "mean: lock-step %.1f, deployed %.1f, ratio %.3f\n", sa / n, sb / n, sb / sa }'
echo "simulator: steps before the first command $(value "$out/sim.log" steps_before_first_command), commands $(value "$out/sim.log" commands), refused $(value "$out/sim.log" rejected_commands)"
echo "deploy: period $(value "$out/deploy.log" period_mean_ms) ms (target $("$liayn" envs --json | python3 -c "import json,sys; print([r['dt'] * 1000 for r in json.load(sys.stdin) if r['name'] == '$env'][0])") ms), jitter std $(value "$out/deploy.log" jitter_std_ms) ms, max $(value "$out/deploy.log" jitter_max_ms) ms, latency mean $(value "$out/deploy.log" latency_mean_ms) ms, max $(value "$out/deploy.log" latency_max_ms) ms, compute $(value "$out/deploy.log" compute_mean_ms) ms, stale ticks (waiting for the first state included) $(value "$out/deploy.log" stale_ticks)"
