"""The trajectory_generator node from another process: generation, model switching, the
latent-action topic, and bad requests answered with errors while the node keeps serving."""
from __future__ import annotations

import numpy as np
import pytest

from latent_policy_common import contracts
from latent_policy_common import conversions as cv


@pytest.fixture
def gen(launch, ros_client, tiny_models):
    from latent_policy_msgs.srv import GenerateTrajectories, SelectModel
    proc = launch('generative_models', 'trajectory_generator',
                  params={'models_dir': str(tiny_models), 'model': 'VAE1'},
                  namespace='/g')
    node = ros_client.node
    c = {'gen': node.create_client(GenerateTrajectories, '/g/generate_trajectories'),
         'sel': node.create_client(SelectModel, '/g/select_model')}
    for cl in c.values():
        ros_client.wait_for_service(cl, 60.0, proc=proc)
    return proc, c


def _req(z, **kw):
    from latent_policy_msgs.srv import GenerateTrajectories
    z = np.asarray(z, np.float32)
    return GenerateTrajectories.Request(num_latents=z.shape[0], latent_dim=z.shape[1],
                                        latents=cv.to_float32_list(z), **kw)


def test_generate_matches_core_and_switches_models(gen, ros_client, tiny_models):
    from generative_models.registry import load_model
    from latent_policy_msgs.srv import SelectModel
    proc, c = gen
    z = np.random.default_rng(0).standard_normal((300, 2)).astype(np.float32)
    resp = ros_client.call(c['gen'], _req(z))
    assert resp.status == 0, resp.message
    assert (resp.model_id, resp.num_trajectories, resp.num_joints, resp.num_steps) == (
        'VAE1', 300, 7, 79)
    got = cv.trajectories_from_flat(resp.trajectories, 300, 7, 79)
    assert np.allclose(got, load_model(tiny_models / 'VAE1').generate(z), atol=1e-6)

    sel = ros_client.call(c['sel'], SelectModel.Request(model_id='GAN1'))
    assert sel.status == 0, sel.message
    assert (sel.info.model_id, sel.info.family, sel.info.prior, sel.info.latent_dim) == (
        'GAN1', 'infogan', contracts.PRIOR_UNIFORM, 2)
    u = np.random.default_rng(1).uniform(-1, 1, (10, 2)).astype(np.float32)
    resp = ros_client.call(c['gen'], _req(u, model_id='GAN1'))
    assert resp.status == 0 and resp.model_id == 'GAN1'
    assert np.allclose(cv.trajectories_from_flat(resp.trajectories, 10, 7, 79),
                       load_model(tiny_models / 'GAN1').generate(u), atol=1e-6)


def test_latent_topic_gives_joint_trajectory_and_model_info_is_latched(gen, ros_client,
                                                                       tiny_models):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float32MultiArray
    from trajectory_msgs.msg import JointTrajectory

    from generative_models.registry import load_model
    from latent_policy_msgs.msg import ModelInfo
    node = ros_client.node
    infos, trajs = [], []
    node.create_subscription(ModelInfo, '/g/model_info', infos.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    node.create_subscription(JointTrajectory, '/g/trajectory', trajs.append, 10)
    pub = node.create_publisher(Float32MultiArray, '/g/latent_action', 10)
    assert ros_client.spin_until(lambda: bool(infos), 10.0), 'model_info not latched'
    assert infos[0].model_id == 'VAE1'
    assert ros_client.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    pub.publish(Float32MultiArray(data=[0.5, -0.25]))
    assert ros_client.spin_until(lambda: bool(trajs), 10.0)
    traj = cv.joint_trajectory_to_array(trajs[0])
    want = load_model(tiny_models / 'VAE1').generate(np.array([[0.5, -0.25]], np.float32))[0]
    assert np.allclose(traj, want, atol=1e-6)


@pytest.mark.parametrize('case', ['dim', 'nan', 'empty', 'count', 'unknown_select',
                                  'other_model'])
def test_bad_requests(gen, ros_client, case):
    from latent_policy_msgs.srv import GenerateTrajectories, SelectModel
    proc, c = gen
    R = GenerateTrajectories.Response
    z = np.zeros((4, 2), np.float32)
    if case == 'unknown_select':
        resp = ros_client.call(c['sel'], SelectModel.Request(model_id='VAE42'))
        assert resp.status == SelectModel.Response.STATUS_UNKNOWN_MODEL
        assert 'VAE42' in resp.message and 'GAN1' in resp.message  # lists the known ones
    else:
        req, want = _req(z), R.STATUS_INVALID_REQUEST
        if case == 'dim':
            req = _req(np.zeros((4, 3)))
        elif case == 'nan':
            z[2, 1] = np.inf
            req = _req(z)
        elif case == 'empty':
            req = _req(np.zeros((0, 2)))
        elif case == 'count':
            req.num_latents = 5
        elif case == 'other_model':
            req.model_id, want = 'GAN9', R.STATUS_UNKNOWN_MODEL
        resp = ros_client.call(c['gen'], req)
        assert resp.status == want and resp.message, (resp.status, resp.message)
    assert proc.alive()
    assert ros_client.call(c['gen'], _req(np.zeros((1, 2)))).status == R.STATUS_OK
