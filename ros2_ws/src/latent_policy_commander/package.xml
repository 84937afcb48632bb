<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>latent_policy_commander</name>
  <version>0.1.0</version>
  <description>The task-level client of the latent-policy graph, in the role of nav2's
    nav2_simple_commander (BasicNavigator): it starts node processes from their installed
    executables (as `ros2 run` does) and stops them by PID, and one Commander object owns the
    action and service clients and offers the tasks select_model, evaluate, train_policy, pick,
    showcase, record / stop, lifecycle up / down (through the graph's lifecycle_manager) and
    wait_until_ready.  The campaign and deploy
    both drive their graphs through it; callers never build a goal or touch rclpy.  Also the
    bag_recorder node that the record task runs (ros2 bag record's role, from wheels).</description>
  <maintainer email="dev@latent-policy.invalid">latent-policy developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>latent_policy_msgs</exec_depend>
  <exec_depend>latent_policy_common</exec_depend>
  <exec_depend>latent_policy_lifecycle</exec_depend>
  <!-- Graph.add_graph: the node table -->
  <exec_depend>latent_policy_bringup</exec_depend>
  <!-- the evaluate task's settings (EvaluationSettings <-> EvaluateModel goal) -->
  <exec_depend>evaluator</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
