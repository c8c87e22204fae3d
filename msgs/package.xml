<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>liayn_msgs</name>
  <version>0.1.0</version>
  <description>
    Messages of liayn, off-policy adversarial imitation learning as ROS 2 nodes:
    environment steps, actions and reset requests exchanged with the simulator node;
    transition batches, weights (named tensors with a version and a checksum) and
    evaluation results exchanged between the learning nodes; the Lipschitz diagnostics
    (C-validity, G, H, PURPLE's kappa, the bound on the critic's gradient) of each evaluation.
    The Rust crate in the same folder mirrors these definitions (it include_str!s the
    .msg files), so ROS 2 nodes in any language and the liayn nodes share one source.
  </description>
  <maintainer email="maintainers@liayn.invalid">liayn maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <test_depend>ament_lint_auto</test_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
