"""The evaluator node scores a model over the real graph (simulator + generator processes);
its numbers equal the core's, the published samples recompute them exactly, bad goals are
answered with a reason, and a cancelled goal stops."""
from __future__ import annotations

import json

import numpy as np
import pytest

from evaluator import metrics as M
from evaluator.ros_conversions import (
    GOAL_SETTINGS,
    msg_to_record,
    settings_from_goal,
    settings_to_goal,
)
from evaluator.settings import EvaluationSettings

SMALL = dict(seed=3, samples_per_intervention=30, resamples=1, permutations=50,
             l3_anchors=3, l3_points=40, l3_train=28, pr_samples=100)


@pytest.fixture
def graph(launch, ros_client, tiny_models):
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import EvaluateModel
    procs = [launch('yumi_sim_bridge', 'yumi_sim', namespace='/e'),
             launch('generative_models', 'trajectory_generator',
                    params={'models_dir': str(tiny_models)}, namespace='/e'),
             launch('evaluator', 'evaluator', namespace='/e')]
    client = ActionClient(ros_client.node, EvaluateModel, '/e/evaluate_model')
    assert client.wait_for_server(timeout_sec=60.0), procs[-1].output()
    return procs, client


def _goal(model_id, dataset, **kw):
    from latent_policy_msgs.action import EvaluateModel
    g = EvaluateModel.Goal(model_id=model_id, dataset_path=str(dataset))
    for k, v in {**SMALL, **kw}.items():
        setattr(g, k, v)
    return g


def _run(ros_client, client, goal, timeout=240.0, feedback=None, cancel_after=None):
    fut = client.send_goal_async(goal, feedback_callback=(
        (lambda f: feedback.append(f.feedback)) if feedback is not None else None))
    handle = ros_client.wait_future(fut, 30.0)
    assert handle.accepted
    if cancel_after is not None:
        ros_client.spin_until(lambda: len(feedback) >= cancel_after, 60.0)
        handle.cancel_goal_async()
    return ros_client.wait_future(handle.get_result_async(), timeout).result


def test_scores_equal_core_and_replay(graph, ros_client, tiny_models, demo_dataset, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from generative_models.registry import load_model
    from latent_policy_common.dataset import load_dataset
    from latent_policy_msgs.msg import EvaluationSamples
    from yumi_sim_bridge.simulator import YumiSim
    procs, client = graph
    samples, feedback = [], []
    ros_client.node.create_subscription(EvaluationSamples, '/e/evaluation_samples',
                                        samples.append,
                                        QoSProfile(depth=1000,
                                                   reliability=ReliabilityPolicy.RELIABLE))
    res = _run(ros_client, client, _goal('VAE1', demo_dataset), feedback=feedback)
    assert res.status == 0, res.message
    m = res.metrics
    assert m.model_id == 'VAE1' and m.latent_dim == 2
    assert all(np.isfinite([m.dip, m.dir, m.l3_mse, m.precision, m.recall]))
    # Feedback (a topic) and the result (a service response) travel on separate channels, so
    # the last feedback (progress 1.0, published before the result) may arrive after it.
    ros_client.spin_until(lambda: bool(feedback) and feedback[-1].progress >= 1.0, 15.0)
    assert feedback and feedback[-1].progress == pytest.approx(1.0)

    # The same evaluation in-process with the cores gives the same numbers.
    ds = load_dataset(demo_dataset)
    model = load_model(tiny_models / 'VAE1')
    settings = M.EvaluationSettings(
        seed=3, samples_per_intervention=30, resamples=1, permutations=50, l3_anchors=3,
        l3_points=40, l3_train=28, pr_samples=100)
    with YumiSim() as sim:
        sim.reset(0)
        core = M.evaluate_model(generate=model.generate,
                                execute=lambda t: sim.execute(t).end_states,
                                prior=model.prior, latent_dim=2,
                                training_end_states=ds.end_states,
                                training_trajectories=ds.trajectories, settings=settings)
    online = M.EvaluationResult.from_dict(json.loads(m.result_json))
    assert core.same_numbers(online)

    # Everything needed to recompute is in the published samples: one message per record, as
    # many as the result's record_counts say (the campaign stops its recorder on that count).
    ros_client.spin_until(lambda: len(samples) >= sum(online.metadata['record_counts'].values()),
                          10.0)
    assert len(samples) == sum(online.metadata['record_counts'].values())
    replay = M.recompute_from_samples([msg_to_record(s) for s in samples], online.settings)
    assert replay.same_numbers(online)

    # Replayed from a bag: equal; a bag that lost a record is 'incomplete', never a crash.
    from rclpy.serialization import serialize_message

    from evaluator.offline import replay_bag
    from latent_policy_common.bags import SplitBagWriter
    for name, keep in (('full', samples), ('lost', [s for s in samples
                                                   if s.kind != 'pr_generated'])):
        with SplitBagWriter(tmp_path / name) as w:
            w.add_topic('/e/evaluation_samples', 'latent_policy_msgs/msg/EvaluationSamples')
            w.add_topic('/e/metrics', 'latent_policy_msgs/msg/ModelMetrics')
            for i, s in enumerate(keep):
                w.write('/e/evaluation_samples', i, serialize_message(s))
            w.write('/e/metrics', len(keep), serialize_message(m))
        (row,) = replay_bag(tmp_path / name)
        assert row['status'] == ('ok' if name == 'full' else 'incomplete'), row
    assert 'pr_generated' in row['reason']


@pytest.mark.graph
def test_goal_fields_are_the_settings_fields_with_one_round_trip():
    """The EvaluateModel goal spells every setting it carries as EvaluationSettings does, and
    settings_to_goal / settings_from_goal are inverse (None range <-> 0 <-> by prior)."""
    from latent_policy_msgs.action import EvaluateModel
    goal_fields = set(EvaluateModel.Goal.get_fields_and_field_types())
    assert goal_fields == {'model_id', 'dataset_path', 'output_dir', 'seed', 'measures',
                           *GOAL_SETTINGS}
    assert set(GOAL_SETTINGS) <= {f for f in EvaluationSettings().to_dict()}
    for s in (EvaluationSettings(), EvaluationSettings(**SMALL),
              EvaluationSettings(seed=7, measures=('l3',), mmd_gamma=3.5, interventions=4,
                                 significance=0.01, intervention_range=0.8, l3_epsilon=0.1,
                                 pr_k=5)):
        goal = settings_to_goal(s, model_id='VAE1', dataset_path='/d', output_dir='/o')
        assert (goal.model_id, goal.dataset_path, goal.output_dir) == ('VAE1', '/d', '/o')
        assert settings_from_goal(goal) == s
    with pytest.raises(ValueError, match='dip_score'):
        settings_to_goal(EvaluationSettings(dip_score='mean_excess'), 'VAE1', '/d', '/o')


@pytest.mark.parametrize('case', ['unknown_model', 'n_too_small', 'no_dataset', 'eps'])
def test_bad_goals_get_a_reason(graph, ros_client, demo_dataset, case):
    from latent_policy_msgs.action import EvaluateModel
    procs, client = graph
    goal = _goal('VAE1', demo_dataset)
    if case == 'unknown_model':
        goal.model_id = 'VAE77'
    elif case == 'n_too_small':
        goal.samples_per_intervention = 1
    elif case == 'no_dataset':
        goal.dataset_path = ''
    elif case == 'eps':
        goal.l3_epsilon = -0.5
    res = _run(ros_client, client, goal, timeout=60.0)
    assert res.status == EvaluateModel.Result.STATUS_INVALID_GOAL, res.message
    assert res.message
    assert all(p.alive() for p in procs)


def test_cancel_stops_promptly(graph, ros_client, demo_dataset):
    import time

    from latent_policy_msgs.action import EvaluateModel
    procs, client = graph
    feedback = []
    t0 = time.monotonic()
    res = _run(ros_client, client, _goal('VAE1', demo_dataset, samples_per_intervention=200,
                                         resamples=10, pr_samples=2000),
               feedback=feedback, cancel_after=1)
    assert res.status == EvaluateModel.Result.STATUS_CANCELLED, res.message
    assert time.monotonic() - t0 < 60.0
