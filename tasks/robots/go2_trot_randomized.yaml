# tasks/robots/go2_trot.yaml with its dynamics drawn anew each episode (the `randomize:`
# section at the end; docs/robots.md, "Domain randomisation"): for training a policy that
# keeps its trot under model error in the masses and the feet's friction. The rest is
# go2_trot.yaml's, and its demonstrations serve both.
#   export EXAMPLE_ROBOT_DATA=$(python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
#   liayn envs tasks/robots/go2_trot_randomized.yaml
name: go2_trot
model: ${EXAMPLE_ROBOT_DATA}/robots/go2_description/urdf/go2.urdf
robot:
  base: floating              # a free joint `floating_base` over a floor
  base_height: 0.33           # the base's start height: the feet just touch in the reset pose
  package_paths: ["${EXAMPLE_ROBOT_DATA}/.."]   # package://example-robot-data/... resolves here
  ros2_control: go2.ros2_control.xml
  servo: {kp: 30, kv: 1}      # the motors' PD: N m/rad and N m s/rad, within each joint's <limit effort>
  timestep: 0.002
  self_collision: false       # the base's convex collision hull overlaps the front thighs' at rest
control:
  rate_hz: 50                 # frame_skip 10 of 2 ms
  actuators: all              # the ros2_control description's order
  command_interface: position # the joint targets
observation:                  # what a JointState carries: the trot is a cycle in joint space
  - joint_positions: {exclude: [floating_base]}   # 12 leg joints (the base's pose is not a joint state)
  - joint_velocities: {exclude: [floating_base]}
reset:
  joint_positions:            # standing: thighs 0.8 rad, calves -1.5 rad
    FL_thigh_joint: 0.8
    FR_thigh_joint: 0.8
    RL_thigh_joint: 0.8
    RR_thigh_joint: 0.8
    FL_calf_joint: -1.5
    FR_calf_joint: -1.5
    RL_calf_joint: -1.5
    RR_calf_joint: -1.5
  qpos_noise: 0.01
  qvel_noise: 0.01
horizon: 500                  # 10 s
terminate_when:
  - {body_height: base, min: 0.15}
reward:
  forward: {body: base}       # the base's speed along x, m/s, every step
  healthy: 0.1

randomize:
  mass: [0.9, 1.1]            # per body
  friction: [0.7, 1.3]
  # No latency draw: `liayn deploy` against `liayn sim` lands each command within its
  # control step, and one step late takes 50-90% of any trot's return (the policies
  # trained with latency_steps [0, 1] fell back to standing: docs/robots.md).
