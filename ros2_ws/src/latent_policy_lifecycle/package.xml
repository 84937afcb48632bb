<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>latent_policy_lifecycle</name>
  <version>0.1.0</version>
  <description>The lifecycle manager of the latent-policy graph (the role of
    nav2_lifecycle_manager): a list of managed node names, ordered configure / activate at
    start-up, reverse-order deactivate / cleanup / shutdown, a ManageLifecycleNodes service and
    an is_active service, and a heartbeat (each managed node's /diagnostics status) so that a dead
    or unresponsive node is reported on /diagnostics.  deploy and the campaign's job graphs bring
    their managed nodes up and down through it.</description>
  <maintainer email="dev@latent-policy.invalid">latent-policy developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>latent_policy_msgs</exec_depend>
  <exec_depend>latent_policy_common</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
