"""em_trainer against bad and hostile goals: every failure path ends
with a non-OK status and a message (never status 0 with an empty one), a truncated checkpoint
is refused naming its file, and a resumed run says in the log where it resumed."""
from __future__ import annotations

import math

from hardening_tools import STARTUP, run_goal
import pytest


@pytest.fixture
def tgraph(launch, ros_client, tiny_models, tmp_path):
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import TrainPolicy
    root = tmp_path / 'runs'
    root.mkdir()
    procs = {
        'sim': launch('yumi_sim_bridge', 'yumi_sim', namespace='/ht'),
        'gen': launch('generative_models', 'trajectory_generator',
                      params={'models_dir': str(tiny_models)}, namespace='/ht'),
        'em': launch('em_trainer', 'em_trainer', params={'peer_timeout': 5.0,
                                                         'results_root': str(root)},
                     namespace='/ht'),
    }
    client = ActionClient(ros_client.node, TrainPolicy, '/ht/train_policy')
    assert client.wait_for_server(timeout_sec=STARTUP), procs['em'].output()
    return procs, client, root


def tgoal(out, **kw):
    from latent_policy_msgs.action import TrainPolicy
    g = TrainPolicy.Goal(method='latent', model_id='VAE1', seed=2, iterations=1, batch_size=4,
                         reward_target=0.1, output_dir=str(out))
    for k, v in kw.items():
        setattr(g, k, v)
    return g


def test_defects_5_9_bad_goals_end_with_a_reason(tgraph, ros_client, tmp_path):
    from latent_policy_msgs.action import TrainPolicy
    procs, client, root = tgraph
    (root / 'file').write_text('x')
    bad = [dict(reward_target=math.nan), dict(reward_target=math.inf),
           dict(reward_target=-math.inf), dict(reward_target=2.0),
           dict(output_dir='d' * 5000), dict(output_dir='n' * 300),
           dict(output_dir='/'.join(['p'] * 2100)), dict(output_dir=str(tmp_path / 'outside')),
           dict(output_dir='../outside'), dict(output_dir='file/run'), dict(output_dir='file'),
           dict(output_dir='/etc'), dict(batch_size=4294967295), dict(iterations=4294967295),
           dict(method='nonsense'), dict(model_id='../../etc/passwd'),
           dict(model_id='x' * 300)]
    for kw in bad:
        res, dt, _ = run_goal(ros_client, client, tgoal('run', **kw), 60.0)
        assert res.status == TrainPolicy.Result.STATUS_INVALID_GOAL, (kw, res.status,
                                                                      res.message)
        assert res.message, kw
        assert dt < 20.0
    assert not (tmp_path / 'outside').exists()
    assert procs['em'].alive()


def test_defects_5_10_truncated_checkpoint_refused_and_resume_logged(tgraph, ros_client):
    from latent_policy_msgs.action import TrainPolicy
    procs, client, root = tgraph
    res, _, _ = run_goal(ros_client, client, tgoal('run', iterations=2), 120.0)
    assert res.status == 0, res.message
    res, _, _ = run_goal(ros_client, client, tgoal('run', iterations=3), 120.0)
    assert res.status == 0 and len(res.mean_rewards) == 3, res.message
    log = procs['em'].output()
    assert 'resuming' in log and 'iter_000002.pt' in log and '2 of 3 iterations done' in log, (
        log[-2000:])
    ckpt = root / 'run' / 'checkpoints' / 'iter_000003.pt'
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[:len(data) // 3])
    res, _, _ = run_goal(ros_client, client, tgoal('run', iterations=4), 60.0)
    assert res.status == TrainPolicy.Result.STATUS_INVALID_GOAL, (res.status, res.message)
    assert 'iter_000003.pt' in res.message
    assert procs['em'].alive()
