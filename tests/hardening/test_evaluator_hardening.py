"""evaluator against bad and hostile goals: non-finite and
degenerate settings and huge sizes are STATUS_INVALID_GOAL with the reason before any work,
results stay inside results_root and are never overwritten, and a cancel during the compute
phase ends the goal within about a second."""
from __future__ import annotations

import json
import time

from hardening_tools import STARTUP, run_goal
import pytest


@pytest.fixture
def egraph(launch, ros_client, tiny_models, tmp_path):
    from rclpy.action import ActionClient

    from latent_policy_msgs.action import EvaluateModel
    root = tmp_path / 'results'
    root.mkdir()
    procs = [launch('yumi_sim_bridge', 'yumi_sim', namespace='/he'),
             launch('generative_models', 'trajectory_generator',
                    params={'models_dir': str(tiny_models)}, namespace='/he'),
             launch('evaluator', 'evaluator', params={'results_root': str(root),
                                                      'peer_timeout': 20.0}, namespace='/he')]
    client = ActionClient(ros_client.node, EvaluateModel, '/he/evaluate_model')
    assert client.wait_for_server(timeout_sec=STARTUP), procs[-1].output()
    return procs, client, root


SMALL = dict(seed=1, samples_per_intervention=20, resamples=1, permutations=20,
             l3_anchors=2, l3_points=30, l3_train=20, pr_samples=60)


def goal(dataset, model_id='VAE1', **kw):
    from latent_policy_msgs.action import EvaluateModel
    g = EvaluateModel.Goal(model_id=model_id, dataset_path=str(dataset))
    for k, v in {**SMALL, **kw}.items():
        setattr(g, k, v)
    return g


BIG = 4294967295
BAD_SETTINGS = [
    {'mmd_gamma': float('inf')}, {'mmd_gamma': 1e308}, {'mmd_gamma': float('nan')},
    {'mmd_gamma': -1.0},
    {'l3_epsilon': float('inf')}, {'l3_epsilon': 1e30}, {'intervention_range': float('inf')},
    {'intervention_range': -2.0}, {'significance': float('nan')}, {'significance': 1.5},
    {'permutations': BIG}, {'interventions': BIG}, {'l3_points': BIG}, {'l3_anchors': BIG},
    {'samples_per_intervention': BIG}, {'resamples': BIG}, {'pr_samples': BIG}, {'pr_k': BIG},
    {'measures': ['l3', 'nonsense']}, {'measures': ['l3', 'l3']},
    # each within its own limit, together over max_trajectories / max_permutation_work
    {'l3_anchors': 10000, 'l3_points': 30},
    {'permutations': 1000, 'samples_per_intervention': 400},
]
# (pr_k = BIG is refused earlier by the settings' own pr_samples > pr_k rule, with its reason)
LIMITED = ('permutations', 'interventions', 'l3_points', 'l3_anchors',
           'samples_per_intervention', 'resamples', 'pr_samples')


def test_defects_5_7_9_bad_settings_are_invalid_fast(egraph, ros_client, demo_dataset):
    """Every bad goal of BAD_SETTINGS on one graph: INVALID with a reason, limits named."""
    from latent_policy_msgs.action import EvaluateModel
    procs, client, root = egraph
    for bad in BAD_SETTINGS:
        res, dt, _ = run_goal(ros_client, client, goal(demo_dataset, **bad), 60.0)
        assert res.status == EvaluateModel.Result.STATUS_INVALID_GOAL, (bad, res.message)
        assert res.message
        if any(k in LIMITED and (v == BIG or len(bad) > 1) for k, v in bad.items()):
            assert 'limit' in res.message and 'parameter max_' in res.message, res.message
        assert dt < 15.0, (bad, dt)
    assert all(p.alive() for p in procs)


def test_defect3_results_only_inside_results_root_never_overwritten(egraph, ros_client,
                                                                    demo_dataset, tmp_path):
    from latent_policy_msgs.action import EvaluateModel
    procs, client, root = egraph
    (root / 'file').write_text('x')
    for out in (str(tmp_path / 'elsewhere'), '../elsewhere', 'd/' * 2500, 'n' * 300, 'file',
                '/etc', '/'):
        res, _, _ = run_goal(ros_client, client, goal(demo_dataset, measures=['l3'],
                                                      output_dir=out), 60.0)
        assert res.status == EvaluateModel.Result.STATUS_INVALID_GOAL, (out[:40], res.message)
        assert res.message
    assert not (tmp_path / 'elsewhere').exists()
    g = goal(demo_dataset, measures=['l3'], output_dir='metrics')
    res, _, _ = run_goal(ros_client, client, g, 120.0)
    assert res.status == 0, res.message
    path = root / 'metrics' / 'VAE1.json'
    assert res.result_path == str(path.resolve()) and path.is_file()
    first = path.read_bytes()
    res2, _, _ = run_goal(ros_client, client, g, 60.0)
    assert res2.status == EvaluateModel.Result.STATUS_INVALID_GOAL
    assert 'overwrite_results' in res2.message
    assert path.read_bytes() == first
    assert json.loads(first)['settings']['measures'] == ['l3']


def test_defect6_cancel_in_the_compute_phase_ends_within_a_second(egraph, ros_client,
                                                                  demo_dataset):
    procs, client, root = egraph
    for measures in (['precision_recall'], ['dip_dir']):
        _cancel_in_compute(ros_client, client, demo_dataset, measures)


def _cancel_in_compute(ros_client, client, demo_dataset, measures):
    """The sampling phase ends with feedback at progress 1.0 of its stage; the cancel is sent
    while the measure is being computed and must end the goal promptly."""
    from latent_policy_msgs.action import EvaluateModel
    # 40000 generated samples: the float32-GEMM precision/recall needs ~10 s for them here; 60
    # resamples: DiP/DiR computed in 1.4 s with 20, too close to the 1 s wait below
    big = (dict(pr_samples=40000) if measures == ['precision_recall'] else
           dict(samples_per_intervention=200, resamples=60, permutations=100))
    fb = []
    handle = ros_client.wait_future(client.send_goal_async(
        goal(demo_dataset, measures=measures, **big),
        feedback_callback=lambda f: fb.append(f.feedback)), 30.0)
    assert handle.accepted
    fut = handle.get_result_async()
    sampled = lambda: any(f.stage.endswith('_sampling') and f.progress >= 1.0 for f in fb)  # noqa: E731
    assert ros_client.spin_until(lambda: sampled() or fut.done(), 120.0)
    assert not fut.done(), fut.result().result.message
    ros_client.spin_until(fut.done, 1.0)  # well inside the computation
    assert not fut.done(), 'computation too short for this test'
    t0 = time.monotonic()
    handle.cancel_goal_async()
    res = ros_client.wait_future(fut, 30.0).result
    dt = time.monotonic() - t0
    assert res.status == EvaluateModel.Result.STATUS_CANCELLED, res.message
    print(f'cancel of {measures[0]} in its compute phase took {dt:.2f} s')
    assert dt < 2.0, f'cancel took {dt:.2f} s'
