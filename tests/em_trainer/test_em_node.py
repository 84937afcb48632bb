"""The em_trainer node trains over the real graph (simulator + generator processes): the same
learning curve as the core with in-process environments, every episode published, bad goals
answered with a reason, cancel at an iteration boundary, and a clear error for a dead peer."""
from __future__ import annotations

import time

import numpy as np
import pytest


@pytest.fixture
def graph(launch, ros_client, tiny_models):
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import TrainPolicy
    procs = {
        'sim': launch('yumi_sim_bridge', 'yumi_sim', namespace='/m'),
        'gen': launch('generative_models', 'trajectory_generator',
                      params={'models_dir': str(tiny_models)}, namespace='/m'),
        'em': launch('em_trainer', 'em_trainer', params={'peer_timeout': 5.0},
                     namespace='/m'),
    }
    client = ActionClient(ros_client.node, TrainPolicy, '/m/train_policy')
    assert client.wait_for_server(timeout_sec=60.0), procs['em'].output()
    # The peers serve before any goal (a loaded machine starts them slowly; the trainer waits
    # only its 5 s peer_timeout, and these tests are about training, not start-up).
    from latent_policy_msgs.srv import ResetScenes, SelectModel
    ros_client.wait_for_service(ros_client.node.create_client(ResetScenes, '/m/reset_scenes'),
                                60.0, procs['sim'])
    ros_client.wait_for_service(ros_client.node.create_client(SelectModel, '/m/select_model'),
                                60.0, procs['gen'])
    return procs, client


def _goal(out, **kw):
    from latent_policy_msgs.action import TrainPolicy
    g = TrainPolicy.Goal(method='latent', model_id='VAE1', seed=4, iterations=3, batch_size=8,
                         reward_target=0.05, output_dir=str(out))
    for k, v in kw.items():
        setattr(g, k, v)
    return g


def _run(ros_client, client, goal, feedback=None, on_feedback=None, timeout=180.0):
    def cb(f):
        if feedback is not None:
            feedback.append(f.feedback)
        if on_feedback is not None:
            on_feedback(f.feedback)
    handle = ros_client.wait_future(client.send_goal_async(goal, feedback_callback=cb), 30.0)
    assert handle.accepted
    return handle, ros_client.wait_future(handle.get_result_async(), timeout).result


def test_node_curve_equals_core_and_episodes_are_published(graph, ros_client, tiny_models,
                                                           tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from em_trainer.cli import make_config
    from em_trainer.local_env import LocalEnvironment
    from em_trainer.runs import run_training
    from generative_models.registry import load_model
    from latent_policy_msgs.msg import Episode
    from yumi_sim_bridge.simulator import YumiSim
    procs, client = graph
    episodes, feedback = [], []
    ros_client.node.create_subscription(Episode, '/m/episodes', episodes.append,
                                        QoSProfile(depth=1000,
                                                   reliability=ReliabilityPolicy.RELIABLE))
    _, res = _run(ros_client, client, _goal(tmp_path / 'node'), feedback)
    assert res.status == 0, res.message
    assert len(res.mean_rewards) == 3 and list(res.episodes) == [8, 16, 24]
    assert [f.iteration for f in feedback] == [1, 2, 3]
    # the core's per-iteration log line reaches the node's log (run_node forwards it)
    log = procs['em'].output()
    assert sum(f'episodes {n}, mean reward' in log for n in (8, 16, 24)) == 3, log[-2000:]

    model = load_model(tiny_models / 'VAE1')
    cfg = make_config('latent', 4, 3, 8, 0.05, model.latent_dim, model.prior)
    with YumiSim() as sim:
        core = run_training(LocalEnvironment(sim, model), cfg, tmp_path / 'core')
    assert list(res.mean_rewards) == core['mean_rewards']  # bit-identical curve
    assert res.max_average_reward == core['max_average_reward']

    ros_client.spin_until(lambda: len(episodes) >= 24, 10.0)
    assert len(episodes) == 24
    by_iter = [np.mean([e.reward for e in episodes if e.iteration == i]) for i in range(3)]
    assert np.allclose(by_iter, res.mean_rewards, rtol=0, atol=1e-12)
    e = episodes[0]
    assert e.observation.height == 128 and len(e.latent_action) == 2
    assert list(e.trajectory.shape) == [7, 79]


def test_an_rbf_baseline_through_the_node_equals_the_core(graph, ros_client, tmp_path):
    # the baseline kind 'rbf4' travels as the goal's em_config: 28 basis weights, its own run id
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from em_trainer.actions import rbf_basis
    from em_trainer.cli import make_config
    from em_trainer.local_env import LocalEnvironment
    from em_trainer.runs import run_training
    from latent_policy_msgs.msg import Episode
    from yumi_sim_bridge.simulator import YumiSim
    _, client = graph
    episodes = []
    ros_client.node.create_subscription(Episode, '/m/episodes', episodes.append,
                                        QoSProfile(depth=1000,
                                                   reliability=ReliabilityPolicy.RELIABLE))
    _, res = _run(ros_client, client, _goal(tmp_path / 'node', method='trajectory_space',
                                            model_id='', iterations=2, em_config='rbf4'))
    assert res.status == 0, res.message
    cfg = make_config('trajectory_space', 4, 2, 8, 0.05, em_config='rbf4')
    with YumiSim() as sim:
        core = run_training(LocalEnvironment(sim), cfg, tmp_path / 'core')
    assert list(res.mean_rewards) == core['mean_rewards']  # bit-identical curve
    ros_client.spin_until(lambda: len(episodes) >= 16, 10.0)
    assert {e.run_id for e in episodes} == {'baseline_rbf4_em/4'}
    traj = np.array(episodes[0].trajectory.data, np.float64).reshape(7, 79)
    w, *_ = np.linalg.lstsq(rbf_basis(4), traj.T, rcond=None)  # smooth: in the basis' span
    np.testing.assert_allclose(rbf_basis(4) @ w, traj.T, atol=1e-5)


@pytest.mark.parametrize('case', ['unknown_model', 'no_output', 'batch', 'method',
                                  'em_config', 'baseline_kind_for_latent'])
def test_bad_goals_get_a_reason(graph, ros_client, tmp_path, case):
    from latent_policy_msgs.action import TrainPolicy
    procs, client = graph
    goal = _goal(tmp_path / 'x')
    if case == 'unknown_model':
        goal.model_id = 'VAE99'
    elif case == 'no_output':
        goal.output_dir = ''
    elif case == 'batch':
        goal.batch_size = 1
    elif case == 'method':
        goal.method = 'random_search'
    elif case == 'em_config':
        goal.em_config = 'nope'
    elif case == 'baseline_kind_for_latent':
        goal.em_config = 'rbf8'
    _, res = _run(ros_client, client, goal)
    assert res.status == TrainPolicy.Result.STATUS_INVALID_GOAL and res.message
    assert all(p.alive() for p in procs.values())


def test_cancel_stops_at_iteration_boundary_and_resumes(graph, ros_client, tmp_path):
    from latent_policy_msgs.action import TrainPolicy
    procs, client = graph
    out = tmp_path / 'run'
    state = {}

    def on_feedback(f):
        if f.iteration == 1 and 'h' in state:
            state['h'].cancel_goal_async()
    goal = _goal(out, iterations=6)
    fut = client.send_goal_async(goal, feedback_callback=lambda f: on_feedback(f.feedback))
    state['h'] = ros_client.wait_future(fut, 30.0)
    res = ros_client.wait_future(state['h'].get_result_async(), 120.0).result
    assert res.status == TrainPolicy.Result.STATUS_CANCELLED, res.message
    done = len(res.mean_rewards)
    assert 1 <= done < 6
    assert list((out / 'checkpoints').glob('*.pt'))
    _, res2 = _run(ros_client, client, goal)  # resumes from the folder
    assert res2.status == 0 and len(res2.mean_rewards) == 6
    assert list(res2.mean_rewards[:done]) == list(res.mean_rewards)


def test_dead_generator_gives_peer_unavailable(graph, ros_client, tmp_path):
    from latent_policy_msgs.action import TrainPolicy
    procs, client = graph
    procs['gen'].stop()
    t0 = time.monotonic()
    _, res = _run(ros_client, client, _goal(tmp_path / 'dead'), timeout=60.0)
    assert res.status == TrainPolicy.Result.STATUS_PEER_UNAVAILABLE, res.message
    assert 'select_model' in res.message or 'generate' in res.message
    assert time.monotonic() - t0 < 40.0
    assert procs['em'].alive()
