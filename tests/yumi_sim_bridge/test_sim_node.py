"""The yumi_sim node from another process: reset, batched execution, motions, bad requests."""
from __future__ import annotations

import numpy as np
import pytest

from latent_policy_common import contracts
from latent_policy_common import conversions as cv


@pytest.fixture
def sim(launch, ros_client):
    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene, ResetScenes
    proc = launch('yumi_sim_bridge', 'yumi_sim', params={'motion_realtime': False},
                  namespace='/t')
    node = ros_client.node
    clients = {
        'reset': node.create_client(ResetScene, '/t/reset_scene'),
        'resets': node.create_client(ResetScenes, '/t/reset_scenes'),
        'execute': node.create_client(ExecuteTrajectories, '/t/execute_trajectories'),
    }
    for c in clients.values():
        ros_client.wait_for_service(c, 60.0, proc=proc)
    return proc, clients


def _execute_request(traj, **kw):
    from latent_policy_msgs.srv import ExecuteTrajectories
    traj = np.asarray(traj, np.float32)
    return ExecuteTrajectories.Request(num_trajectories=len(traj), num_joints=7, num_steps=79,
                                       trajectories=cv.to_float32_list(traj), **kw)


def test_reset_and_execute_round_trip(sim, ros_client):
    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene, ResetScenes
    from yumi_sim_bridge.demonstrations import build_dataset
    from yumi_sim_bridge.task import sample_task_state
    proc, c = sim
    resp = ros_client.call(c['reset'], ResetScene.Request(seed=3))
    assert resp.status == ResetScene.Response.STATUS_OK, resp.message
    assert (resp.image.height, resp.image.width, resp.image.encoding) == (128, 128, 'rgb8')
    assert np.allclose(cv.pose2d_to_array(resp.task_state), sample_task_state(3))
    img = cv.msg_to_image(resp.image)
    assert img.std() > 5  # a real rendering, not a blank buffer

    batch = ros_client.call(c['resets'], ResetScenes.Request(seeds=[1, 2, 3], render=True))
    assert batch.status == 0, batch.message
    imgs = cv.images_from_flat(batch.images, 3, batch.image_height, batch.image_width)
    assert np.array_equal(imgs[2], img)  # same seed, same image

    ds = build_dataset(8, seed=5)
    resp = ros_client.call(c['execute'], _execute_request(
        ds.trajectories, task_states=cv.to_float64_list(ds.goals)))
    assert resp.status == ExecuteTrajectories.Response.STATUS_OK, resp.message
    end = np.asarray(resp.end_states).reshape(8, 6)
    assert np.allclose(end, ds.end_states, atol=1e-6)
    assert np.all(np.asarray(resp.rewards) > 0.99) and all(resp.success)
    assert list(resp.item_status) == [0] * 8


def test_motion_publishes_every_step(sim, ros_client):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from yumi_sim_bridge.demonstrations import build_dataset
    proc, c = sim
    got = []
    ros_client.node.create_subscription(JointState, '/t/joint_states', got.append,
                                        QoSProfile(depth=200,
                                                   reliability=ReliabilityPolicy.RELIABLE))
    assert ros_client.spin_until(lambda: len(got) > 0, 10.0), 'no periodic joint_states'
    got.clear()
    ds = build_dataset(1, seed=9)
    resp = ros_client.call(c['execute'], _execute_request(ds.trajectories, as_motion=True))
    assert resp.status == 0, resp.message
    ros_client.spin_until(lambda: len(got) >= 80, 5.0)
    assert len(got) >= 80  # 80 configurations (reliable), plus periodic ones
    assert list(got[0].name) == list(contracts.JOINT_NAMES)
    final = np.array([m.position for m in got if len(m.velocity) and not any(m.velocity)][-1])
    q = np.asarray(contracts.HOME_POSE) + ds.trajectories[0].astype(np.float64).sum(1) * 0.1
    assert np.allclose(final, q, atol=1e-5)


@pytest.mark.parametrize('case', ['short', 'nan', 'empty', 'mode', 'motion_batch', 'shape',
                                  'task_states'])
def test_bad_requests_are_rejected_and_node_keeps_serving(sim, ros_client, case):
    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene
    proc, c = sim
    good = np.zeros((2, 7, 79), np.float32)
    req = _execute_request(good)
    if case == 'short':
        req.trajectories = cv.to_float32_list(np.zeros(553 * 2 - 1))
    elif case == 'nan':
        bad = good.copy()
        bad[1, 3, 4] = np.nan
        req = _execute_request(bad)
    elif case == 'empty':
        req = _execute_request(np.zeros((0, 7, 79)))
    elif case == 'mode':
        req.mode = 'teleport'
    elif case == 'motion_batch':
        req.as_motion = True
    elif case == 'shape':
        req.num_steps = 80
    elif case == 'task_states':
        req.task_states = cv.to_float64_list(np.zeros(5))
    resp = ros_client.call(c['execute'], req)
    assert resp.status == ExecuteTrajectories.Response.STATUS_INVALID_REQUEST
    assert resp.message
    assert proc.alive()
    ok = ros_client.call(c['reset'], ResetScene.Request(seed=1))
    assert ok.status == 0
    assert ros_client.call(c['execute'], _execute_request(good)).status == 0


def test_sigint_shuts_down_cleanly(sim):
    proc, _ = sim
    assert proc.stop() == 0, proc.output()[-2000:]


def test_parameters_load_from_yaml(launch, ros_client, tmp_path):
    """The node reads its parameters from its params file (latent_policy_bringup's
    config/yumi_sim.yaml), in any namespace."""
    from pathlib import Path

    from latent_policy_msgs.srv import ResetScene
    cfg = Path(__file__).resolve().parents[2] / 'ros2_ws' / 'src' / 'latent_policy_bringup' / \
        'config' / 'yumi_sim.yaml'
    text = cfg.read_text().replace('image_width: 128', 'image_width: 64')
    assert 'image_width: 64' in text
    (tmp_path / 'sim.yaml').write_text(text)
    proc = launch('yumi_sim_bridge', 'yumi_sim', namespace='/p',
                  args=['--ros-args', '--params-file', str(tmp_path / 'sim.yaml')])
    cli = ros_client.node.create_client(ResetScene, '/p/reset_scene')
    ros_client.wait_for_service(cli, 60.0, proc=proc)
    resp = ros_client.call(cli, ResetScene.Request(seed=1))
    assert resp.status == 0 and (resp.image.width, resp.image.height) == (64, 128)


def test_camera_published_on_reset_and_on_request(sim, ros_client):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image
    from std_srvs.srv import Trigger

    from latent_policy_msgs.srv import ResetScene
    proc, c = sim
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    images, infos = [], []
    node = ros_client.node
    node.create_subscription(Image, '/t/camera/image_raw', images.append, qos)
    node.create_subscription(CameraInfo, '/t/camera/camera_info', infos.append, qos)
    assert ros_client.spin_until(lambda: node.count_publishers('/t/camera/image_raw') > 0, 10)
    ros_client.spin_until(lambda: False, 0.5)
    resp = ros_client.call(c['reset'], ResetScene.Request(seed=4, image_width=64,
                                                          image_height=48))
    assert ros_client.spin_until(lambda: images and infos, 10.0)
    assert np.array_equal(cv.msg_to_image(images[-1]), cv.msg_to_image(resp.image))
    assert (infos[-1].width, infos[-1].height) == (64, 48) and infos[-1].k[0] > 0
    trig = node.create_client(Trigger, '/t/publish_camera')
    ros_client.wait_for_service(trig, 10.0, proc=proc)
    n = len(images)
    assert ros_client.call(trig, Trigger.Request()).success
    assert ros_client.spin_until(lambda: len(images) > n, 10.0)
    assert (images[-1].width, images[-1].height) == (128, 128)
