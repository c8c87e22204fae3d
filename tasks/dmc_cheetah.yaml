# dm_control's cheetah (suite/cheetah.xml, from the dm_control package on PyPI) as a
# liayn task: run forward in the x-z plane. The observation and reward follow Gym's
# HalfCheetah on dm_control's own model; dm_control's tolerance reward is not reproduced.
#   export DM_CONTROL_SUITE=$(python -c "import dm_control, os; print(os.path.dirname(dm_control.__file__))")/suite
name: dmc_cheetah
model: ${DM_CONTROL_SUITE}/cheetah.xml
control:
  frame_skip: 1             # dm_control acts every 10 ms physics step
  actuators: all            # bthigh, bshin, bfoot, fthigh, fshin, ffoot
  command_interface: effort # <motor> actuators
observation:
  - joint_positions: {exclude: [rootx]}   # 8: height, pitch, six joint angles
  - joint_velocities: {}                  # 9
reset:
  qpos_noise: 0.1
  qvel_noise: {normal: 0.1}
horizon: 1000
reward:
  forward: {body: torso}
  control_cost: 0.1
