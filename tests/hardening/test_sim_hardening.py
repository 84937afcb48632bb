"""yumi_sim against bad and hostile requests: per-request limits
answered quickly with the limit named, task states checked as reset_scene checks them, and
writable parameters that take effect (the rest read-only)."""
from __future__ import annotations

import time

from hardening_tools import STARTUP, set_parameter
import numpy as np
import pytest

from latent_policy_common import contracts
from latent_policy_common import conversions as cv


@pytest.fixture
def sim(launch, ros_client):
    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene, ResetScenes
    proc = launch('yumi_sim_bridge', 'yumi_sim', namespace='/hs')
    node = ros_client.node
    c = {'reset': node.create_client(ResetScene, '/hs/reset_scene'),
         'resets': node.create_client(ResetScenes, '/hs/reset_scenes'),
         'exec': node.create_client(ExecuteTrajectories, '/hs/execute_trajectories')}
    for cl in c.values():
        ros_client.wait_for_service(cl, STARTUP, proc=proc)
    return proc, c


def _exec_req(n, mode='', task_states=None):
    from latent_policy_msgs.srv import ExecuteTrajectories
    t = np.zeros((n, *contracts.TRAJECTORY_SHAPE), np.float32)
    req = ExecuteTrajectories.Request(num_trajectories=n, num_joints=7, num_steps=79,
                                      trajectories=cv.to_float32_list(t), mode=mode)
    if task_states is not None:
        req.task_states = cv.to_float64_list(np.asarray(task_states, np.float64))
    return req


def test_defect7_physics_batch_is_capped_and_answers_fast(sim, ros_client):
    from latent_policy_msgs.srv import ExecuteTrajectories
    proc, c = sim
    t0 = time.monotonic()
    resp = ros_client.call(c['exec'], _exec_req(200, mode='physics'))
    assert resp.status == ExecuteTrajectories.Response.STATUS_INVALID_REQUEST
    assert 'max_physics_trajectories' in resp.message and '16' in resp.message
    assert time.monotonic() - t0 < 5.0
    resp = ros_client.call(c['exec'], _exec_req(16385))
    assert resp.status == ExecuteTrajectories.Response.STATUS_INVALID_REQUEST
    assert 'max_trajectories' in resp.message
    assert ros_client.call(c['exec'], _exec_req(2, mode='physics')).status == 0


def test_defect7_image_limits(sim, ros_client):
    from latent_policy_msgs.srv import ResetScene, ResetScenes
    proc, c = sim
    t0 = time.monotonic()
    resp = ros_client.call(c['reset'], ResetScene.Request(seed=1, image_width=4096,
                                                          image_height=4096))
    assert resp.status == ResetScene.Response.STATUS_INVALID_REQUEST
    assert 'max_image_pixels' in resp.message
    for n, side, limit in ((20, 1024, 'max_batch_pixels'), (5000, 8, 'max_scenes')):
        resp = ros_client.call(c['resets'], ResetScenes.Request(
            seeds=list(range(n)), render=True, image_width=side, image_height=side))
        assert resp.status == ResetScenes.Response.STATUS_INVALID_REQUEST
        assert limit in resp.message, resp.message
    assert time.monotonic() - t0 < 5.0
    assert ros_client.call(c['reset'], ResetScene.Request(seed=2)).status == 0


def test_defect9_task_states_outside_the_patch_are_refused(sim, ros_client):
    from latent_policy_msgs.srv import ExecuteTrajectories
    proc, c = sim
    for z in ([0.0, 0.0, 0.0], [0.3, -0.1, 3.0], [0.3, 0.5, 0.0], [float('nan'), -0.1, 0.0],
              [1e300, -0.1, 0.0], [0.3, -float('inf'), 0.0]):
        resp = ros_client.call(c['exec'], _exec_req(1, task_states=[z]))
        assert resp.status == ExecuteTrajectories.Response.STATUS_INVALID_REQUEST, z
        assert 'task state' in resp.message
    ok = ros_client.call(c['exec'], _exec_req(1, task_states=[[0.3, -0.15, 0.2]]))
    assert ok.status == 0, ok.message


def _set(ros_client, name, value):
    return set_parameter(ros_client, '/hs/yumi_sim', name, value)


def test_defect8_writable_parameters_take_effect(sim, ros_client):
    from sensor_msgs.msg import Image, JointState

    from latent_policy_msgs.srv import ResetScene
    proc, c = sim
    states, images = [], []
    ros_client.node.create_subscription(JointState, '/hs/joint_states',
                                        lambda m: states.append(time.monotonic()), 50)
    ros_client.node.create_subscription(Image, '/hs/camera/image_raw', images.append, 10)
    assert ros_client.spin_until(lambda: len(states) >= 2, 10.0)
    res = _set(ros_client, 'joint_state_rate', 20.0)
    assert res.successful, res.reason
    ros_client.spin_until(lambda: False, 0.5)
    n0 = len(states)
    ros_client.spin_until(lambda: False, 2.0)
    rate = (len(states) - n0) / 2.0
    assert rate > 10.0, f'joint_states at {rate:.1f} Hz after joint_state_rate=20'
    assert not _set(ros_client, 'joint_state_rate', -1.0).successful  # out of its range

    assert _set(ros_client, 'publish_on_reset', False).successful
    ros_client.spin_until(lambda: False, 0.5)
    images.clear()
    assert ros_client.call(c['reset'], ResetScene.Request(seed=5)).status == 0
    ros_client.spin_until(lambda: False, 1.5)
    assert not images, 'publish_on_reset=false still publishes'

    for name, value in (('image_width', 64), ('seed', 3), ('max_trajectories', 10 ** 6),
                        ('execution_mode', 'physics')):
        res = _set(ros_client, name, value)
        assert not res.successful, f'{name} accepted at run time but has no effect'
    assert proc.alive()
