#!/bin/bash
# Source the system ROS and the workspace, then run the command (e.g. `ros2 run yumi_sim_bridge yumi_sim`).
set -e
source /opt/ros/jazzy/setup.bash
source /opt/latent_policy/ros2_ws/install/setup.bash
exec "$@"
