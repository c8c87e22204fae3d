# The Unitree Go2 quadruped from its URDF, with no hand-written MJCF: example-robot-data's
# go2_description (PyPI `example-robot-data`; STL collision meshes, DAE visuals) compiled
# by liayn, its 12 leg joints driven in effort as go2.ros2_control.xml describes them.
#   export EXAMPLE_ROBOT_DATA=$(python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
#   liayn envs tasks/robots/go2.yaml
name: go2
model: ${EXAMPLE_ROBOT_DATA}/robots/go2_description/urdf/go2.urdf
robot:
  base: floating              # a free joint `floating_base` over a floor
  base_height: 0.33           # the base's start height: the feet just touch in the reset pose
  package_paths: ["${EXAMPLE_ROBOT_DATA}/.."]   # package://example-robot-data/... resolves here
  ros2_control: go2.ros2_control.xml
  timestep: 0.002
  self_collision: false       # the base's convex collision hull overlaps the front thighs' at rest
control:
  rate_hz: 50                 # the controller's update rate: frame_skip 10 of 2 ms
  actuators: all              # the ros2_control description's order
  command_interface: effort
observation:
  - joint_positions: {exclude: [floating_base]}   # 12 leg joints
  - joint_velocities: {exclude: [floating_base]}
  - body_velocities: {names: [base]}              # angular (3) then linear (3), world frame
  - body_positions: {names: [base]}
reset:
  joint_positions:            # standing: thighs 0.8 rad, calves -1.5 rad (the URDF's calf range is [-2.72, -0.84])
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
horizon: 1000
terminate_when:
  - {body_height: base, min: 0.15}
reward:
  forward: {body: base}
  healthy: 1.0
  control_cost: 0.0005
