<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>latent_policy_msgs</name>
  <version>0.1.0</version>
  <description>Messages, services and actions of the latent-policy graph: scene reset, batched
    trajectory execution and generation, episodes, evaluation samples, metrics, policy training
    and model evaluation actions, the deployed policy's pick action and scene outcome, and the
    lifecycle manager's command service.</description>
  <maintainer email="dev@latent-policy.invalid">latent-policy developers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>trajectory_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
