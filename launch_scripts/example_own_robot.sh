#!/usr/bin/env bash
# Your own robot, end to end, on a model nobody here wrote: Gymnasium's reacher under the
# task file tasks/gym_reacher.yaml (effort commands), with ROBOT=panda the Franka Panda from
# its URDF under tasks/robots/panda.yaml (position steps), or with ROBOT=go2 the Unitree Go2
# from its URDF and ros2_control description under tasks/robots/go2_trot.yaml (position
# targets, a scripted trot); docs/robots.md.
#
#   1. the robot: `liayn sim --policy commands --rate 1` runs the model in real time and takes
#      ros2_control-style effort commands (a 0.5 s pause between episodes, as a robot put back);
#   2. a scripted controller, a real ROS 2 peer (rclpy: launch_scripts/scripted_reacher.py,
#      a Jacobian-transpose PD in effort; scripted_arm.py, damped least squares in position; scripted_trot.py, an open-loop trot),
#      drives it, and `liayn record` records its joint_states and its commands (and the
#      Go2's odometry, its floating base);
#   3. `liayn bag convert` makes the demonstrations;
#   4. SAM trains from them with the task file (1 worker, as the benchmark card);
#   5. `liayn deploy` runs the learnt policy against the simulator, and the task returns of
#      the scripted controller, the imitation and zero commands are printed side by side.
#
#   [ROBOT=reacher|panda|go2] launch_scripts/example_own_robot.sh [OUT_DIR] [DEMO_EPISODES] [ENV_STEPS]
#                                        (default runs/example_<robot> 20 50000; ENV_STEPS 0:
#                                        record and convert only)
set -euo pipefail
cd "$(dirname "$0")/.."
robot=${ROBOT:-reacher}
out=${1:-runs/example_$robot}
episodes=${2:-20}
steps=${3:-50000}
liayn=${LIAYN:-target/release/liayn}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-59} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
[[ -e $out ]] && { echo "$out exists; give another OUT_DIR or remove it" >&2; exit 2; }
mkdir -p "$out"
case $robot in
    reacher)
        task=tasks/gym_reacher.yaml
        ns=/reacher
        commands=$ns/forward_effort_controller/commands
        command_joints=joint0,joint1
        export GYMNASIUM_MUJOCO_ASSETS
        GYMNASIUM_MUJOCO_ASSETS=$(.venv/bin/python -c "import gymnasium, os; print(os.path.dirname(gymnasium.__file__))")/envs/mujoco/assets
        controller_cmd=(.venv/bin/python launch_scripts/scripted_reacher.py)
        ;;
    panda)
        task=tasks/robots/panda.yaml
        ns=/panda
        commands=$ns/forward_position_controller/commands
        command_joints=panda_joint1,panda_joint2,panda_joint3,panda_joint4,panda_joint5,panda_joint6,panda_joint7
        export EXAMPLE_ROBOT_DATA
        EXAMPLE_ROBOT_DATA=$(.venv/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
        # The controller's kinematics: the model liayn compiles from the URDF.
        "$liayn" envs --mjcf "$task" >"$out/panda.xml"
        controller_cmd=(.venv/bin/python launch_scripts/scripted_arm.py --mjcf "$out/panda.xml")
        ;;
    go2)
        task=tasks/robots/go2_trot.yaml
        ns=/go2
        commands=$ns/forward_position_controller/commands
        command_joints=$(for leg in FL FR RL RR; do printf '%s_hip_joint,%s_thigh_joint,%s_calf_joint,' $leg $leg $leg; done)
        command_joints=${command_joints%,}
        export EXAMPLE_ROBOT_DATA
        EXAMPLE_ROBOT_DATA=$(.venv/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
        controller_cmd=(.venv/bin/python launch_scripts/scripted_trot.py)
        # The floating base's pose and twist, as a robot's state estimator publishes them.
        odometry=$ns/odom
        ;;
    *) echo "ROBOT=$robot: reacher, panda or go2" >&2; exit 2 ;;
esac
pids=()
trap 'for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done' EXIT

value() { grep '^summary:' "$1" | tr ' ' '\n' | sed -n "s/^$2=//p"; }
mean() { tr ',' '\n' | awk '{ s += $1; n++ } END { if (n) printf "%.2f", s / n; else print "nan" }'; }
# A free-running simulator of the task for N episodes (seed S), its summary in LOG.
robot() {  # robot N S LOG
    "$liayn" sim --task "$task" --policy commands --rate 1 --episodes "$1" --seed "$2" \
        --ros-args -r __ns:=$ns -r commands:=$commands -p episode_pause:=0.5 >"$3" 2>&1
}

echo "1-2. recording $episodes episodes of the scripted controller (rclpy) on $task"
odometry=${odometry:-}
"$liayn" record -o "$out/plain" $ns/joint_states $commands ${odometry:+$odometry} >"$out/record.log" 2>&1 &
recorder=$!; pids+=($recorder)
# The controller's topic relative (forward_*_controller/commands), resolved in the namespace.
"${controller_cmd[@]}" --ros-args -r __ns:=$ns >"$out/controller.log" 2>&1 &
controller=$!; pids+=($controller)
sleep 2  # both discovered before the first state
robot $((episodes + 1)) 1 "$out/sim_scripted.log"
sleep 1
kill -INT $controller $recorder
wait $controller $recorder || true
# The first episode may start before the controller's first answer: left out of the mean,
# here and in the two runs below, which replay the same reset seed.
scripted=$(value "$out/sim_scripted.log" returns | cut -d, -f2-)
echo "   scripted controller returns: $scripted"

echo "3. converting"
"$liayn" bag convert "$out/plain" --task "$task" -o "$out/demos" --joint-states $ns/joint_states \
    --commands $commands --command-joints $command_joints --split gap:0.25 ${odometry:+--odometry $odometry} | tee "$out/convert.log"

[[ $steps == 0 ]] && { echo "ENV_STEPS 0: the demonstrations are in $out/demos"; exit 0; }
echo "4. SAM from the demonstrations, $steps env steps"
# TRAIN_ARGS: more trainer parameters, e.g. "-p seed:=1".
"$liayn" train --run-dir "$out/sam" --no-progress --ros-args --params-file params/sam_wgangp_hopper.yaml \
    -p env:="$task" -p demos.path:="$out/demos" -p demos.num:="$episodes" -p demos.subsample:=1 \
    -p total_env_steps:="$steps" -p workers:=1 -p eval.every:=1000 -p eval.episodes:=10 -p threads:=1 \
    ${TRAIN_ARGS:-} >"$out/train.log" 2>&1
tail -n 2 "$out/train.log"

echo "5. the learnt policy as a controller (liayn deploy) against the simulator"
"$liayn" deploy --env "$task" --policy "$out/sam" --ros-args -r __ns:=$ns -r commands:=$commands \
    -p command_joints:="[${command_joints//,/, }]" >"$out/deploy.log" 2>&1 &
deploy=$!; pids+=($deploy)
sleep 2
robot $((episodes + 1)) 1 "$out/sim_deployed.log"
kill -INT $deploy; wait $deploy || true
deployed=$(value "$out/sim_deployed.log" returns | cut -d, -f2-)
robot $((episodes + 1)) 1 "$out/sim_zero.log"  # nobody commands: zero torques, or servos at 0
zero=$(value "$out/sim_zero.log" returns | cut -d, -f2-)

{
    echo "task $task, $episodes demonstrations, SAM for $steps env steps (1 worker)"
    echo "mean task return over the same $episodes episodes (reset seed 1, the first left out): scripted controller $(echo "$scripted" | mean), imitation deployed $(echo "$deployed" | mean), zero commands $(echo "$zero" | mean)"
    echo "deploy loop: $(grep '^summary:' "$out/deploy.log" | cut -d' ' -f2-)"
} | tee "$out/report.txt"
