<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>latent_campaign</name>
  <version>0.1.0</version>
  <description>The scripted study of Section 6 of the paper: campaign orchestrator, bag replay and report; its jobs drive their graphs through latent_policy_commander.</description>
  <maintainer email="dev@latent-policy.invalid">latent-policy developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>latent_policy_msgs</exec_depend>
  <exec_depend>latent_policy_common</exec_depend>
  <!-- the node table: its graphs, parameter files -->
  <exec_depend>latent_policy_bringup</exec_depend>
  <exec_depend>latent_policy_commander</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the stages run these packages' nodes and CLIs; analysis uses the evaluator core -->
  <exec_depend>yumi_sim_bridge</exec_depend>
  <exec_depend>generative_models</exec_depend>
  <exec_depend>em_trainer</exec_depend>
  <exec_depend>evaluator</exec_depend>
  <exec_depend>latent_policy_lifecycle</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
