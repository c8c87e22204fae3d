# tasks/robots/panda.yaml with its dynamics drawn anew each episode (the `randomize:` section
# at the end; docs/robots.md, "Domain randomisation"), for training a policy that holds under
# model error. The rest is panda.yaml's. The Franka Emika Panda arm from its URDF, with no hand-written MJCF: example-robot-data's
# panda_description (STL collision meshes, DAE visuals) compiled by liayn. A reaching task:
# bring the hand's tool centre point (panda_hand_tcp) to a target drawn each episode in a
# box in front of the robot. The URDF has no ros2_control block, so the task file lists the
# driven joints (robot.actuated_joints): the seven arm joints, as position servos (what a
# ros2_control forward position controller commands). The target is a body on three slides
# (robot.target), so a JointState carries its position like a joint's.
#   export EXAMPLE_ROBOT_DATA=$(python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
#   liayn envs tasks/robots/panda.yaml
name: panda                   # the same task as panda.yaml (its demonstrations serve both)
model: ${EXAMPLE_ROBOT_DATA}/robots/panda_description/urdf/panda.urdf
robot:
  base: fixed                 # panda_link0 welded to the world at the origin
  package_paths: ["${EXAMPLE_ROBOT_DATA}/.."]
  actuated_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
                    panda_joint7]
  servo: {kp: 1000, kv: 60}   # position servos: N m/rad and N m s/rad, within each joint's <limit effort>
  armature: 0.1               # the reflected rotor inertia of a geared joint, kg m^2
  timestep: 0.002
  self_collision: false       # the closed fingers' collision boxes overlap
  target: [0.45, 0.0, 0.45]   # the centre of the targets' box (m, in the base frame)
control:
  rate_hz: 50                 # frame_skip 10 of 2 ms
  actuators: all              # actuated_joints' order
  command_interface: position
  action: delta               # the action is a step from the measured joint positions ...
  max_delta: 0.15             # ... of at most 0.15 rad per 20 ms control step (action 1)
observation:                  # goal-relative: the arm's state and what is left to reach
  - joint_positions: {joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
                               panda_joint6, panda_joint7]}
  - joint_velocities: {joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
                               panda_joint6, panda_joint7]}
  # Hand to target, in decimetres: the discriminator's Lipschitz bound is per unit of its raw
  # input, and in metres a reach's last centimetres would be a change it may barely see
  # (docs/decisions/0016).
  - offset: {from: {body: panda_hand_tcp}, to: {body: target}, scale: 10}
reset:
  joint_positions:            # the Panda's "ready" pose
    panda_joint2: -0.785
    panda_joint4: -2.356
    panda_joint6: 1.571
    panda_joint7: 0.785
  joint_noise: {target_x: 0.15, target_y: 0.25, target_z: 0.15}   # the targets' box: +-15, 25, 15 cm
  qpos_noise: 0.0
horizon: 150                  # 3 s
reward:
  distance: {from: {body: panda_hand_tcp}, to: {body: target}}    # minus the distance, every step
randomize:                    # drawn per episode from the env's seeded generator
  mass: [0.8, 1.2]            # each link's mass and inertia
  damping: [0.5, 1.5]         # every joint's damping
  actuator_gain: [0.7, 1.3]   # each servo's kp (and kv with it)
  latency_steps: [0, 2]       # commands land 0 to 2 control steps (0-40 ms) late
