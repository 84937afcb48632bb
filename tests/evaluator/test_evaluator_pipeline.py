"""evaluate_model orchestration, offline recomputation, result records and settings checks."""
from __future__ import annotations

import dataclasses

from evaluator_synthetic import disentangled_end_states, execute_disentangled, generate
import numpy as np
import pytest

from evaluator import metrics as M
from latent_policy_common import contracts

SMALL = M.EvaluationSettings(samples_per_intervention=60, resamples=2, interventions=3,
                             permutations=40, l3_anchors=4, l3_points=120, l3_train=80,
                             pr_samples=300, generation_batch=128, seed=11)


@pytest.fixture(scope='module')
def training():
    lat = contracts.sample_prior(contracts.PRIOR_UNIFORM, 1000, 3, np.random.default_rng(5))
    return disentangled_end_states(lat), generate(lat)


def _run(training, settings=SMALL, **kw):
    es, traj = training
    return M.evaluate_model(generate=generate, execute=execute_disentangled,
                            prior=contracts.PRIOR_UNIFORM, latent_dim=3, training_end_states=es,
                            training_trajectories=traj, settings=settings, **kw)


@pytest.fixture(scope='module')
def online(training):
    records, stages = [], []
    res = _run(training, on_samples=records.append,
               progress=lambda stage, f: stages.append((stage, f)))
    return res, records, stages


def test_offline_recomputation_equals_online_exactly(online):
    res, records, _ = online
    shuffled = [records[i].to_dict() for i in np.random.default_rng(0).permutation(len(records))]
    again = M.recompute_from_samples(shuffled, SMALL)
    assert again == res
    assert again.same_numbers(res)
    assert np.array_equal(again.disentanglement.statistic, res.disentanglement.statistic)
    assert again.precision == res.precision and again.recall == res.recall
    assert again.l3_mse == res.l3_mse


def test_records_cover_every_sample_used(online):
    res, records, _ = online
    kinds = [r.kind for r in records]
    assert kinds.count(M.KIND_INTERVENTION) == 3 * 3
    assert kinds.count(M.KIND_TRAINING_RESAMPLE) == 3 * 3 * 2
    assert kinds.count(M.KIND_L3) == 4
    assert sum(r.size for r in records if r.kind == M.KIND_PR_GENERATED) == 300
    for r in records:
        for arr in (r.latents, r.end_states, r.trajectories):
            assert arr is None or arr.dtype == np.float32
    iv = [r for r in records if r.kind == M.KIND_INTERVENTION]
    assert {r.intervention_value for r in iv} == {-1.0, 0.0, 1.0}  # U(-1, 1): a = 1
    assert all(np.all(r.latents[:, r.latent_index] == r.intervention_value) for r in iv)
    assert all(r.trajectories.shape == (60, 7, 79) for r in iv)
    assert res.dir == 1.0 and res.precision > 0.9 and res.recall > 0.9  # same distribution
    assert res.metadata['prior'] == contracts.PRIOR_UNIFORM


def test_progress_reports_each_stage_in_order(online):
    _, _, stages = online
    names = []
    for s, f in stages:
        assert 0.0 <= f <= 1.0
        if not names or names[-1] != s:
            names.append(s)
    assert names == ['dip_dir_sampling', 'l3_sampling', 'precision_recall_sampling',
                     'dip_dir', 'l3', 'precision_recall']
    assert stages[-1] == ('precision_recall', 1.0)


def test_seeded_runs_repeat_and_seeds_differ(training, online):
    res = online[0]
    assert _run(training) == res
    other = _run(training, seed=12)
    assert other.settings.seed == 12
    assert not np.array_equal(other.disentanglement.statistic, res.disentanglement.statistic)


def test_result_json_round_trip(online, tmp_path):
    res = online[0]
    path = M.save_result(tmp_path / 'm.json', res)
    back = M.load_result(path)
    assert back == res and back.same_numbers(res)
    assert back.metadata['prior'] == contracts.PRIOR_UNIFORM
    with pytest.raises(FileExistsError):
        M.save_result(path, res)
    M.save_result(path, res, overwrite=True)


def test_cancellation_stops_the_evaluation(training):
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(M.EvaluationCancelled):
        _run(training, should_stop=stop)


def test_recompute_rejects_incomplete_or_duplicated_records(online):
    _, records, _ = online
    drop = [r for r in records if not (r.kind == M.KIND_TRAINING_RESAMPLE
                                       and r.resample_index == 1 and r.latent_index == 2)]
    with pytest.raises(ValueError, match='missing'):
        M.recompute_from_samples(drop, SMALL)
    with pytest.raises(ValueError, match='duplicate'):
        M.recompute_from_samples(records + records[:1], SMALL)
    wrong = dataclasses.replace(SMALL, samples_per_intervention=50)
    with pytest.raises(ValueError, match='expected 50'):
        M.recompute_from_samples(records, wrong)
    no_pr = [r for r in records if r.kind != M.KIND_PR_GENERATED]
    with pytest.raises(ValueError, match='pr_generated'):
        M.recompute_from_samples(no_pr, SMALL)
    # A subset of the measures needs only its own records.
    only_l3 = [r for r in records if r.kind == M.KIND_L3]
    res = M.recompute_from_samples(only_l3, dataclasses.replace(SMALL, measures=('l3',)))
    assert res.l3_mse == online[0].l3_mse and res.dip is None


@pytest.mark.parametrize('field, value, reason', [
    ('samples_per_intervention', 1, 'n'),
    ('l3_epsilon', 0.0, 'eps'),
    ('l3_epsilon', -0.1, 'eps'),
    ('interventions', 1, 'D'),
    ('resamples', 0, 'p'),
    ('permutations', 0, 'permutations'),
    ('significance', 0.0, 'eta'),
    ('significance', 1.0, 'eta'),
    ('mmd_gamma', 0.0, 'gamma'),
    ('l3_train', 500, 'test set'),
    ('pr_k', 0, 'pr_k'),
    ('pr_samples', 3, 'pr_k'),
    ('components', (0, 0), 'distinct'),
    ('components', (6,), 'components'),
    ('measures', ('dip',), 'measures'),
    ('dip_score', 'max', 'dip_score'),
    ('seed', -1, 'seed'),
])
def test_settings_validation(field, value, reason):
    with pytest.raises(ValueError, match=reason):
        M.EvaluationSettings(**{field: value})


def test_paper_defaults():
    s = M.EvaluationSettings()
    assert (s.mmd_gamma, s.interventions, s.samples_per_intervention, s.resamples,
            s.permutations, s.significance) == (15.0, 5, 200, 10, 100, 0.001)
    assert (s.l3_anchors, s.l3_points, s.l3_train, s.l3_epsilon) == (50, 500, 350, 0.2)
    assert (s.pr_samples, s.pr_k) == (15000, 3)
    assert s.components == contracts.METRIC_COMPONENT_INDICES
    assert M.EvaluationSettings.from_dict(s.to_dict()) == s


def test_argument_checks(training):
    es, traj = training
    with pytest.raises(ValueError, match='prior'):
        M.evaluate_model(generate=generate, execute=execute_disentangled, prior='laplace',
                         latent_dim=3, training_end_states=es, training_trajectories=traj)
    with pytest.raises(ValueError, match='without replacement'):
        _run((es[:10], traj))
    with pytest.raises(ValueError, match='affine'):
        _run(training, settings=dataclasses.replace(SMALL, l3_train=3))
    with pytest.raises(ValueError, match='end states'):
        M.evaluate_model(generate=generate, prior=contracts.PRIOR_UNIFORM, latent_dim=3,
                         training_end_states=es, training_trajectories=traj)
