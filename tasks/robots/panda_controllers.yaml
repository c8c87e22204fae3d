# The controller_manager parameters of a Panda driven by a forward position controller, as a
# ros2_control launch gives them to ros2_control_node. A task file may name it
# (control.controllers: panda_controllers.yaml, control.controller: arm_controller): the
# control rate is then its update_rate, and the actuators are the controller's joints, in
# its order (docs/task_files.md). tests/python/test_robots.py compiles the Panda with it.
controller_manager:
  ros__parameters:
    update_rate: 50
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster
    arm_controller:
      type: position_controllers/JointGroupPositionController
arm_controller:
  ros__parameters:
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
