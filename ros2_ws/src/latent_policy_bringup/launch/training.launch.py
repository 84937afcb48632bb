"""The training graph: simulator, generator, em_trainer, their lifecycle_manager
and a bag recorder (the campaign's policy jobs).

    ros2 launch latent_policy_bringup training.launch.py [namespace:=/lp] [seed:=3] ...

The managed nodes and their lifecycle_manager start with autostart false (as the campaign's
jobs start them): bring them up with the manager's STARTUP (docs/nodes.md, "Parameter files,
graphs and launch files"). Made from latent_policy_bringup.graphs.GRAPHS['training'] (its
launch arguments and their defaults are listed there and by `ros2 launch ... --show-args`).
Runs on a full ROS 2 Jazzy install or the docker image; not executed on the wheels-only
development set-up (no launch_ros there).
"""
from latent_policy_bringup.launching import launch_description


def generate_launch_description():
    return launch_description('training')
