"""kill -9 of each node type mid-work: the caller gets an error within its timeout,
and a restarted node resumes without losing finished work.  (The bag recorder's kill -9 is
covered by tests/latent_campaign: a killed recorder's split bag opens up to its last split.)"""
from __future__ import annotations

import json
import time

from hardening_tools import STARTUP, run_goal


def _wait_feedback(ros_client, client, goal, pred, timeout=120.0):
    fb = []
    handle = ros_client.wait_future(client.send_goal_async(
        goal, feedback_callback=lambda f: fb.append(f.feedback)), 30.0)
    assert handle.accepted
    fut = handle.get_result_async()
    assert ros_client.spin_until(lambda: any(pred(f) for f in fb) or fut.done(), timeout)
    assert not fut.done(), fut.result().result.message
    return handle, fut


def _until_answered(ros_client, client, request, proc, timeout=STARTUP):
    """Call a restarted node's service until it answers.  Right after a kill -9 the dead
    server's discovery entry lingers (its lease), so the service looks available at once and a
    request sent before the new server is matched is lost: a real caller retries, so does this."""
    ros_client.wait_for_service(client, timeout, proc)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            return ros_client.call(client, request, 5.0)
        except TimeoutError:
            assert proc.alive(), proc.output()
    raise AssertionError(f'{client.srv_name} never answered:\n{proc.output()[-2000:]}')


def test_kill9_sim_then_trainer_mid_run(launch, ros_client, tiny_models, tmp_path):
    """Simulator killed mid-run: the trainer answers PEER_UNAVAILABLE within its peer_timeout;
    trainer killed mid-run: restarted, it resumes from its last checkpoint, logs where, and
    keeps every finished iteration."""
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import TrainPolicy
    sim = launch('yumi_sim_bridge', 'yumi_sim', namespace='/k')
    gen = launch('generative_models', 'trajectory_generator',
                 params={'models_dir': str(tiny_models)}, namespace='/k')
    params = {'peer_timeout': 5.0, 'results_root': str(tmp_path)}
    em = launch('em_trainer', 'em_trainer', params=params, namespace='/k')
    client = ActionClient(ros_client.node, TrainPolicy, '/k/train_policy')
    assert client.wait_for_server(timeout_sec=STARTUP), em.output()
    # The peers are up and serving before the goal (a loaded machine starts torch slowly; the
    # trainer waits peer_timeout for them, and this test is about the kills, not start-up).
    from latent_policy_msgs.srv import ResetScene, SelectModel
    ros_client.wait_for_service(ros_client.node.create_client(SelectModel, '/k/select_model'),
                                STARTUP, gen)
    ros_client.wait_for_service(ros_client.node.create_client(ResetScene, '/k/reset_scene'),
                                STARTUP, sim)
    goal = TrainPolicy.Goal(method='latent', model_id='VAE1', seed=3, iterations=6,
                            batch_size=4, reward_target=0.1, output_dir='run')

    _, fut = _wait_feedback(ros_client, client, goal, lambda f: f.iteration >= 1)
    sim.kill()
    t0 = time.monotonic()
    res = ros_client.wait_future(fut, 60.0).result
    assert res.status == TrainPolicy.Result.STATUS_PEER_UNAVAILABLE, res.message
    assert time.monotonic() - t0 < 5.0 + 10.0, 'no error within the peer timeout'
    assert em.alive()
    sim2 = launch('yumi_sim_bridge', 'yumi_sim', namespace='/k')
    reset = ros_client.node.create_client(ResetScene, '/k/reset_scene')
    assert _until_answered(ros_client, reset, ResetScene.Request(seed=1), sim2).status == 0
    time.sleep(2.0)  # the trainer matches the new simulator too

    _, fut = _wait_feedback(ros_client, client, goal, lambda f: f.iteration >= 3)
    em.kill()
    rows = [json.loads(line) for line in (tmp_path / 'run' / 'log.jsonl').read_text()
            .splitlines() if line.strip()]
    assert len(rows) >= 3
    em2 = launch('em_trainer', 'em_trainer', params=params, namespace='/k')
    client2 = ActionClient(ros_client.node, TrainPolicy, '/k/train_policy')
    assert client2.wait_for_server(timeout_sec=STARTUP), em2.output()
    res, _, _ = run_goal(ros_client, client2, goal, 180.0, restarted=True)
    assert res.status == 0 and len(res.mean_rewards) == 6, res.message
    assert list(res.mean_rewards[:len(rows)]) == [r['mean_reward'] for r in rows]
    assert 'resuming' in em2.output() and 'iterations done' in em2.output()


def test_kill9_generator_then_evaluator_mid_goal(launch, ros_client, tiny_models, demo_dataset,
                                                  tmp_path):
    """Generator killed mid-evaluation: PEER_UNAVAILABLE within the evaluator's peer_timeout;
    evaluator killed mid-goal: no partial result file, and a restarted one scores the model."""
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import EvaluateModel
    launch('yumi_sim_bridge', 'yumi_sim', namespace='/k2')
    gen_params = {'models_dir': str(tiny_models)}
    gen = launch('generative_models', 'trajectory_generator', params=gen_params,
                 namespace='/k2')
    params = {'peer_timeout': 5.0, 'results_root': str(tmp_path)}
    ev = launch('evaluator', 'evaluator', params=params, namespace='/k2')
    client = ActionClient(ros_client.node, EvaluateModel, '/k2/evaluate_model')
    assert client.wait_for_server(timeout_sec=STARTUP), ev.output()
    # The generator is up and serving before the goal (a loaded machine starts torch slowly;
    # the evaluator waits peer_timeout for it, and this test is about the kill, not start-up).
    from latent_policy_msgs.srv import SelectModel
    ros_client.wait_for_service(ros_client.node.create_client(SelectModel, '/k2/select_model'),
                                STARTUP, gen)
    goal = EvaluateModel.Goal(model_id='VAE1', dataset_path=str(demo_dataset), seed=1,
                              measures=['precision_recall'], pr_samples=40000,
                              output_dir='metrics')

    _, fut = _wait_feedback(ros_client, client, goal, lambda f: 0.2 < f.progress < 0.8)
    gen.kill()
    t0 = time.monotonic()
    res = ros_client.wait_future(fut, 60.0).result
    assert res.status == EvaluateModel.Result.STATUS_PEER_UNAVAILABLE, res.message
    assert time.monotonic() - t0 < 5.0 + 10.0
    assert ev.alive()
    gen2 = launch('generative_models', 'trajectory_generator', params=gen_params,
                  namespace='/k2')
    select = ros_client.node.create_client(SelectModel, '/k2/select_model')
    assert _until_answered(ros_client, select, SelectModel.Request(model_id='VAE1'),
                           gen2).status == 0
    time.sleep(2.0)  # the evaluator matches the new generator too

    _, fut = _wait_feedback(ros_client, client, goal, lambda f: f.progress > 0.2)
    ev.kill()
    assert not (tmp_path / 'metrics' / 'VAE1.json').exists()
    ev2 = launch('evaluator', 'evaluator', params=params, namespace='/k2')
    client2 = ActionClient(ros_client.node, EvaluateModel, '/k2/evaluate_model')
    assert client2.wait_for_server(timeout_sec=STARTUP), ev2.output()
    goal.pr_samples = 200
    res, _, _ = run_goal(ros_client, client2, goal, 120.0, restarted=True)
    assert res.status == 0, res.message
    assert (tmp_path / 'metrics' / 'VAE1.json').is_file()
