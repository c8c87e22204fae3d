# dm_control's quadruped (suite/quadruped.xml, dm_control on PyPI): a free-floating body
# on twelve position servos (eight of them drive tendons), with an IMU.
#   export DM_CONTROL_SUITE=$(python -c "import dm_control, os; print(os.path.dirname(dm_control.__file__))")/suite
name: dmc_quadruped
model: ${DM_CONTROL_SUITE}/quadruped.xml
control:
  frame_skip: 4               # 20 ms over 5 ms physics steps, as dm_control
  actuators: all
  command_interface: position # <position> actuators (kp 1000)
observation:
  - joint_positions: {exclude: [root]}     # 16 leg joints
  - joint_velocities: {exclude: [root]}
  - sensors: {names: [imu_accel, imu_gyro, velocimeter], clip: [-50, 50]}
  - body_velocities: {names: [torso]}      # angular (3) then linear (3), world frame
  - body_positions: {names: [torso]}
reset:
  qpos_noise: 0.01
  qvel_noise: 0.01
horizon: 1000
terminate_when:
  - {body_height: torso, min: 0.2}
reward:
  forward: {body: torso}
  healthy: 1.0
  control_cost: 0.01
