"""The deployed graph: yumi_sim, trajectory_generator (serving the bundle's generator) and
visuomotor_policy as managed nodes, their lifecycle_manager and a bag recorder, in /deploy.

    ros2 launch latent_policy_bringup deploy.launch.py bundle:=runs/deploy/VAE5_0/bundle

The managed nodes and their lifecycle_manager start with autostart false, as the deploy command
starts them: bring them up (configure, then activate: yumi_sim, trajectory_generator,
visuomotor_policy) with the manager's STARTUP, ``ros2 service call
/deploy/lifecycle_manager/manage_nodes latent_policy_msgs/srv/ManageLifecycleNodes
"{command: 0}"``, then send PickObject goals to /deploy/pick.  Made
from latent_policy_bringup.graphs.GRAPHS['deploy']; runs on a full ROS 2 Jazzy install or the
docker image (not executed on the wheels-only development set-up: no launch_ros there).
"""
import os

from latent_deploy.bundle import MODELS_DIR, read_bundle_spec
from latent_policy_bringup.launching import launch_description


def bundle_generator(values):
    """The generator of the bundle: its one-model registry and the model's id."""
    bundle = str(values.get('bundle', ''))
    if not bundle:
        raise RuntimeError('deploy.launch.py needs bundle:=<folder made by export_policy>')
    return {'models_dir': os.path.join(bundle, MODELS_DIR),
            'model': read_bundle_spec(bundle, verify=False)['model_id']}


def generate_launch_description():
    return launch_description('deploy', derive=bundle_generator)
