#!/usr/bin/env bash
# A learnt policy deployed against the free-running simulator: the protocol behind the
# "deployed" columns of docs/robots.md. `liayn deploy` runs POLICY (a run directory, a
# policy file) at the control rate as a ros2_control-style controller, and `liayn sim
# --policy commands --rate 1` plays 21 episodes of reset seed 1 in real time against it
# (a 0.5 s pause between episodes, as a robot put back). The first episode may start before
# the controller's first command, so the mean left out of it is printed.
#
#   ROBOT=panda|go2 launch_scripts/deploy_check.sh POLICY OUT_DIR
#   ROBOT=go2 TASK=tasks/robots/go2_trot_base.yaml launch_scripts/deploy_check.sh POLICY OUT_DIR
#
# TASK: another task file of the robot (one observing the Go2's base takes the simulator's
# odometry, on <namespace>/odom).
# OUT_DIR gets deploy.log and sim.log (their last lines are the `summary:` lines).
set -euo pipefail
cd "$(dirname "$0")/.."
policy=$1
out=$2
liayn=${LIAYN:-target/release/liayn}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-58} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
case ${ROBOT:-panda} in
    panda) task=tasks/robots/panda.yaml ns=/panda joints=$(printf 'panda_joint%s, ' 1 2 3 4 5 6 7) ;;
    go2) task=tasks/robots/go2_trot.yaml ns=/go2
         joints=$(for leg in FL FR RL RR; do printf '%s_hip_joint, %s_thigh_joint, %s_calf_joint, ' $leg $leg $leg; done) ;;
    *) echo "ROBOT=$ROBOT: panda or go2" >&2; exit 2 ;;
esac
joints=${joints%, }
task=${TASK:-$task}
commands=$ns/forward_position_controller/commands
export EXAMPLE_ROBOT_DATA
EXAMPLE_ROBOT_DATA=${EXAMPLE_ROBOT_DATA:-$(.venv/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data}
[[ -e $out ]] && { echo "$out exists; give another OUT_DIR or remove it" >&2; exit 2; }
mkdir -p "$out"
"$liayn" deploy --env "$task" --policy "$policy" --ros-args -r __ns:=$ns -r commands:=$commands \
    -p command_joints:="[$joints]" >"$out/deploy.log" 2>&1 &
deploy=$!
trap 'kill $deploy 2>/dev/null || true' EXIT
sleep 2  # discovered before the first state
"$liayn" sim --task "$task" --policy commands --rate 1 --episodes 21 --seed 1 \
    --ros-args -r __ns:=$ns -r commands:=$commands -p episode_pause:=0.5 >"$out/sim.log" 2>&1
kill -INT $deploy
wait $deploy || true
returns=$(grep '^summary:' "$out/sim.log" | tr ' ' '\n' | sed -n 's/^returns=//p' | cut -d, -f2-)
echo "$policy deployed: mean task return over episodes 2-21: $(echo "$returns" | tr ',' '\n' | awk '{ s += $1; n++ } END { printf "%.2f", s / n }')"
echo "deploy loop: $(grep '^summary:' "$out/deploy.log" | cut -d' ' -f2-)"
