<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>latent_policy_bringup</name>
  <version>0.1.0</version>
  <description>The node table of the latent-policy graph (nav2_bringup's role): config/NODE.yaml
    for every node (each parameter with its default and a comment), the graphs (simulation,
    evaluation, training, deployment) as data (latent_policy_bringup.graphs: package,
    executable, node name, namespace, remappings, parameter file and overrides per node), the
    launch files made from them, and the generator of docker/compose.yaml.  latent_campaign's
    jobs and latent_deploy's deploy build their graphs from this table.</description>
  <maintainer email="dev@latent-policy.invalid">latent-policy developers</maintainer>
  <license>MIT</license>

  <!-- the launch files (launch/*.launch.py, a full ROS 2 install or the docker image) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the packages whose nodes the graphs start.  The graphs also start
       latent_policy_commander's bag_recorder and latent_deploy's visuomotor_policy (and
       deploy.launch.py reads a bundle with latent_deploy.bundle); those two packages depend on
       this one (they read its table),
       so naming them here would be a dependency cycle that colcon refuses to order:
       tests/test_bringup.py checks that every executable of the table is installed. -->
  <exec_depend>yumi_sim_bridge</exec_depend>
  <exec_depend>generative_models</exec_depend>
  <exec_depend>evaluator</exec_depend>
  <exec_depend>em_trainer</exec_depend>
  <exec_depend>latent_policy_lifecycle</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
