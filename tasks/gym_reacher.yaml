# Gymnasium's reacher (envs/mujoco/assets/reacher.xml, gymnasium on PyPI): a two-link arm
# brings its fingertip to a target. The reward is Gym's Reacher reward; the observation
# carries the raw angles where Gym takes their cosines and sines.
#   export GYMNASIUM_MUJOCO_ASSETS=$(python -c "import gymnasium, os; print(os.path.dirname(gymnasium.__file__))")/envs/mujoco/assets
name: gym_reacher
model: ${GYMNASIUM_MUJOCO_ASSETS}/reacher.xml
control:
  frame_skip: 2
  actuators: all            # unnamed in the MJCF: called by their joints, joint0 and joint1
  command_interface: effort
observation:
  - joint_positions: {}                              # joint0, joint1, target_x, target_y
  - joint_velocities: {joints: [joint0, joint1]}
  - body_positions: {names: [fingertip, target]}
reset:
  qpos_noise: 0.1
  qvel_noise: 0.005
horizon: 50
reward:
  distance: {from: {body: fingertip}, to: {body: target}}
  control_cost: 1.0
