# dm_control's walker (suite/walker.xml, dm_control on PyPI): walk forward without falling.
# Termination and reward follow Gym's Walker2d on dm_control's model.
#   export DM_CONTROL_SUITE=$(python -c "import dm_control, os; print(os.path.dirname(dm_control.__file__))")/suite
name: dmc_walker
model: ${DM_CONTROL_SUITE}/walker.xml
control:
  frame_skip: 10            # dm_control's control step: 25 ms over 2.5 ms physics steps
  actuators: all
  command_interface: effort
observation:
  - joint_positions: {exclude: [rootx]}
  - joint_velocities: {clip: [-10, 10]}
reset:
  qpos_noise: 0.005
  qvel_noise: 0.005
horizon: 1000
terminate_when:
  - {body_height: torso, min: 0.8, max: 2.0}
  - {joint: rooty, min: -1.0, max: 1.0}
reward:
  forward: {body: torso}
  healthy: 1.0
  control_cost: 0.001
