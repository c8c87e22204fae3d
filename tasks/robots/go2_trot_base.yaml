# tasks/robots/go2_trot.yaml observing its floating base as well, as a legged robot's
# policy usually does: gravity's direction, the angular and the linear velocity, each in the
# base's own frame (what an IMU and a state estimator give). No JointState carries them:
# `liayn deploy` takes them from the robot's nav_msgs/Odometry on `odom` (liayn sim
# publishes its own there), and demonstrations are converted with
# `liayn bag convert --odometry <topic>` (docs/robots.md). The rest is go2_trot.yaml's.
#   export EXAMPLE_ROBOT_DATA=$(python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")/cmeel.prefix/share/example-robot-data
#   liayn envs tasks/robots/go2_trot_base.yaml
name: go2_trot_base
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
observation:                  # the joints, as a JointState carries them, then the base
  - joint_positions: {exclude: [floating_base]}   # 12 leg joints (the base's pose is not a joint state)
  - joint_velocities: {exclude: [floating_base]}
  - base_gravity: {}          # 3: unit; (0, 0, -1) standing level
  - base_angular_velocity: {} # 3: rad/s
  - base_linear_velocity: {}  # 3: m/s, forward is +x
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
