# The Franka Emika Panda arm from its URDF, with no hand-written MJCF: example-robot-data's
# panda_description (STL collision meshes, DAE visuals) compiled by liayn. The URDF has no
# ros2_control block, so the task file lists the driven joints (robot.actuated_joints):
# the seven arm joints and the first finger as position servos (the second finger mimics
# the first, as the URDF's <mimic> says).
#   export EXAMPLE_ROBOT_DATA=$(python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
#   liayn envs tasks/robots/panda.yaml
name: panda
model: ${EXAMPLE_ROBOT_DATA}/robots/panda_description/urdf/panda.urdf
robot:
  base: fixed                 # panda_link0 welded to the world at the origin
  package_paths: ["${EXAMPLE_ROBOT_DATA}/.."]
  actuated_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
                    panda_joint7, panda_finger_joint1]
  servo: {kp: 1000, kv: 60}    # position servos: N m/rad and N m s/rad, within each joint's <limit effort>
  armature: 0.1               # the reflected rotor inertia of a geared joint, kg m^2
  timestep: 0.002
  self_collision: false       # the closed fingers' collision boxes overlap
control:
  rate_hz: 100                # frame_skip 5 of 2 ms
  actuators: all              # actuated_joints' order
  command_interface: position
observation:
  - joint_positions: {exclude: [panda_finger_joint2]}
  - joint_velocities: {exclude: [panda_finger_joint2]}
  - body_positions: {names: [panda_hand_tcp]}
reset:
  joint_positions:            # the Panda's "ready" pose
    panda_joint2: -0.785
    panda_joint4: -2.356
    panda_joint6: 1.571
    panda_joint7: 0.785
  qpos_noise: 0.01
horizon: 500
