<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>latent_deploy</name>
  <version>0.1.0</version>
  <description>Robot-style deployment of a trained visuomotor policy: self-contained policy
    bundles (export_policy), the visuomotor_policy managed node (camera image to
    right_arm_controller/joint_trajectory), and the deploy command that brings the managed graph
    up and runs seeded trials with Wilson intervals, a bag and a video.  An orchestrator-level
    package beside latent_campaign (both drive their graphs through latent_policy_commander);
    no core package depends on it.</description>
  <maintainer email="dev@latent-policy.invalid">latent-policy developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>latent_policy_msgs</exec_depend>
  <exec_depend>latent_policy_common</exec_depend>
  <!-- the node table: its graphs, parameter files -->
  <exec_depend>latent_policy_bringup</exec_depend>
  <exec_depend>em_trainer</exec_depend>
  <exec_depend>generative_models</exec_depend>
  <exec_depend>yumi_sim_bridge</exec_depend>
  <exec_depend>latent_policy_commander</exec_depend>
  <!-- the graph's lifecycle_manager executable -->
  <exec_depend>latent_policy_lifecycle</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-opencv</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
