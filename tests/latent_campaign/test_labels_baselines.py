"""Labels at fixed budgets, the area under the curve, the level-off rule, data efficiency
against each baseline kind and the faithful-EM configurations a campaign runs (ROS-free,
fast)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from latent_campaign import findings as F
from latent_campaign import report as R
from latent_campaign.profiles import STUDY, TINY, updated
from latent_campaign.schedule import check_policy_configs, plan_jobs, policy_runs
from lp_testing import write_run_json

_write_run = write_run_json


def test_the_label_at_a_budget_is_the_maximum_within_it():
    eps = np.arange(1, 11) * 10
    curve = np.array([0.1, 0.5, 0.2, 0.3, 0.4, 0.9, 0.1, 0.1, 0.1, 0.95])
    assert R.budget_label(eps, curve, 50) == 0.5
    assert R.budget_label(eps, curve, 59) == 0.5  # iteration 6 ends at 60 > 59
    assert R.budget_label(eps, curve, 60) == 0.9
    assert R.budget_label(eps, curve, 100) == 0.95 == curve.max()
    assert math.isnan(R.budget_label(eps, curve, 101))  # the run stopped before the budget
    assert math.isnan(R.budget_label(eps, curve, 5))  # no iteration within it
    assert math.isnan(R.budget_label(np.array([]), np.array([]), 10))


def test_the_area_under_the_curve_is_the_mean_reward_per_episode():
    eps = np.arange(1, 5) * 48
    curve = np.array([0.0, 0.2, 0.4, 0.6])
    assert R.curve_auc(eps, curve) == pytest.approx(0.3)  # equal batches: the mean
    # unequal iterations weigh by their episodes: (10 x 0 + 30 x 1) / 40
    assert R.curve_auc(np.array([10, 40]), np.array([0.0, 1.0])) == pytest.approx(0.75)
    assert math.isnan(R.curve_auc(np.array([]), np.array([])))


def test_the_level_off_rule():
    rng = np.random.default_rng(0)
    flat = 0.4 + 0.003 * rng.standard_normal(25)
    rising = 0.1 + 0.004 * np.arange(25)  # +0.02 per 5-iteration window
    got = R.levels_off(flat)
    assert got['levelled_off'] is True and abs(got['gain']) < R.LEVEL_OFF_GAIN
    got = R.levels_off(rising)
    assert got['levelled_off'] is False and got['gain'] == pytest.approx(0.02)
    # the gain is the mean of the last K minus the mean of the K before, exactly
    c = [0.0] * 15 + [0.1, 0.2, 0.3, 0.4, 0.5] + [0.6] * 5
    assert R.levels_off(c, window=5)['gain'] == pytest.approx(0.6 - 0.3)
    assert R.levels_off(c, window=5, threshold=0.31)['levelled_off'] is True
    assert R.levels_off([0.1] * 9) == {'gain': None, 'levelled_off': None}  # < 2 K
    assert str(R.LEVEL_OFF_WINDOW) in R.LEVEL_OFF_RULE and str(R.LEVEL_OFF_GAIN) in \
        R.LEVEL_OFF_RULE


def test_labels_carry_the_budget_labels_auc_and_the_rule(tmp_path):
    up = [0.01 * i for i in range(12)]
    _write_run(tmp_path, 'VAE1', 0, up)
    _write_run(tmp_path, 'VAE1', 1, [v + 0.02 for v in up])
    lab = R.labels(R.load_runs(tmp_path, 'VAE1'), 0.5, budgets=(60, 120, 600))
    mean = np.array(up) + 0.01
    assert lab['label'] == pytest.approx(mean.max())
    assert lab['label_at_60'] == pytest.approx(mean[5])
    assert lab['label_at_120'] == pytest.approx(mean.max())
    assert math.isnan(lab['label_at_600'])
    assert lab['auc'] == pytest.approx(mean.mean())
    assert lab['last_gain'] == pytest.approx(0.05) and lab['levelled_off'] is False
    empty = R.labels([], 0.5, budgets=(60,))
    assert math.isnan(empty['label_at_60']) and empty['levelled_off'] is None

    P = updated(TINY, {'em.iterations': 12, 'em.batch_size': 10,
                       'policies.label_budgets': (60, 120)})
    rows = [{'model_id': 'VAE1', **lab},
            {'model_id': 'VAE2', **R.labels([{'seed': 0, 'mean_rewards': [0.3] * 12,
                                              'episodes': list(range(10, 130, 10))}], 0.5)}]
    cs = R.curve_summary(rows, P)
    assert [b['model_id'] for b in cs['best_models']] == ['VAE2', 'VAE1']
    assert cs['best_levelled_off'] is False and (cs['levelled_off'], cs['judged']) == (1, 2)
    md = '\n'.join(R._curves_md({'curves': cs}, rows))
    assert 'label_at_60' in md and 'budget-limited' in md and R.LEVEL_OFF_RULE in md


def _profile():
    return updated(TINY, {'em.reward_target': 0.3, 'em.iterations': 4, 'em.batch_size': 10})


def test_data_efficiency_against_each_baseline_kind():
    rows = [{'model_id': 'VAE1', 'episodes_to_target': 30},
            {'model_id': 'VAE2', 'episodes_to_target': 20}]
    never = [{'mean_rewards': [0.0] * 40, 'episodes': [10 * (i + 1) for i in range(40)]}]
    # v1: the white baseline alone, as a list (its fields as before, named 'white')
    v1 = R.data_efficiency(rows, never, _profile())
    assert v1['ratio_at_least'] == pytest.approx(20.0) and v1['baseline_kind'] == 'white'
    assert list(v1)[:9] == ['reward_target', 'latent_budget', 'best_latent_model',
                            'best_latent_episodes_to_target', 'baseline_seeds',
                            'baseline_episodes', 'baseline_max_average_reward',
                            'baseline_episodes_to_target', 'ratio_at_least']
    assert F.data_efficiency({'data_efficiency': v1})[0] == (
        'at least 20.0x (the baseline never reached the target in 400 episodes)')
    # a smooth baseline reaching the target at 300 episodes is the stronger one
    smooth = [{'mean_rewards': [0.0] * 29 + [0.5] + [0.1] * 10,
               'episodes': [10 * (i + 1) for i in range(40)]}]
    de = R.data_efficiency(rows, {'white': never, 'rbf8': smooth}, _profile())
    assert de['baseline_kind'] == 'rbf8' and de['ratio'] == pytest.approx(15.0)
    assert 'ratio_at_least' not in de and de['baseline_episodes_to_target'] == 300
    each = {b['kind']: b for b in de['baselines']}
    assert each['white']['ratio_at_least'] == pytest.approx(20.0)
    assert each['rbf8']['ratio'] == pytest.approx(15.0)
    assert each['rbf8']['baseline_max_within_latent_budget'] == 0.0  # 40 latent episodes
    text, verdict = F.data_efficiency({'data_efficiency': de})
    assert text == '15.0x fewer episodes to the target than the rbf8 baseline'
    assert verdict == F.AGREES
    # neither reaches it: the one with the higher best reward
    better = [{'mean_rewards': [0.2] * 40, 'episodes': never[0]['episodes']}]
    de = R.data_efficiency(rows, {'white': never, 'rbf4': better}, _profile())
    assert de['baseline_kind'] == 'rbf4' and de['baseline_max_average_reward'] == 0.2
    md = '\n'.join(R._data_efficiency_md(de))
    assert '| rbf4 |' in md and '| white |' in md
    assert R.data_efficiency(rows, {'white': []}, _profile())['best_latent_model'] == 'VAE2'


def test_a_campaign_runs_every_baseline_kind_and_faithful_configuration():
    p = updated(TINY, {'baseline.kinds': ('white', 'rbf8'),
                       'faithful_em.configs': ('paper', 'paper_same_m_updates')})
    runs = {stage: (rs, it) for stage, rs, it in policy_runs(p)}
    base, iterations = runs['baseline']
    assert [r.item for r in base] == ['baseline/0', 'baseline_rbf8_em/0']
    assert [(r.method, r.em_config) for r in base] == [('trajectory_space', ''),
                                                       ('trajectory_space', 'rbf8')]
    assert iterations == TINY.em.iterations
    faithful = [r.item for r in runs['faithful_em'][0]]
    assert faithful == [f'{m}_{c}_em/0' for c in ('paper', 'paper_same_m_updates')
                        for m in TINY.models.ids]
    jobs = {j.key: j for j in plan_jobs(p, ['dataset', 'baseline', 'faithful_em'])}
    assert jobs['baseline:baseline_rbf8_em/0'].method == 'baseline'
    assert jobs['faithful_em:VAE1_paper_same_m_updates_em/0'].method == 'faithful'
    # v1's profiles keep v1's runs
    v1 = {stage: [r.item for r in rs] for stage, rs, _ in policy_runs(STUDY)}
    assert v1['baseline'] == ['baseline/0', 'baseline/1']
    assert v1['faithful_em'] == [f'{m}_paper_em/0' for m in STUDY.models.ids]
    check_policy_configs(p)
    for bad in (updated(TINY, {'baseline.kinds': ('rbf1',)}),
                updated(TINY, {'faithful_em.configs': ('nope',)}),
                updated(TINY, {'faithful_em.configs': ('rbf8',)})):
        with pytest.raises(ValueError):
            check_policy_configs(bad)


def test_the_faithful_configurations_say_what_they_change():
    assert R.em_config_changes('paper', 48) == (
        'kl_coef 0.5 -> 1.0; normalize_advantages True -> False; e_kl_limit 1.0 -> None; '
        'm_buffer_size 512 -> 48; M-step updates 96 -> 12')
    assert R.em_config_changes('paper_same_m_updates', 48).endswith(
        'm_epochs 12 -> 96; m_buffer_size 512 -> 48; M-step updates 96 -> 96')
    assert R.em_config_changes('kl_weight_1', 48) == ('kl_coef 0.5 -> 1.0; '
                                                      'M-step updates 96 -> 96')


def test_the_analysis_of_a_campaign_with_two_baselines_and_two_faithful_configs(tmp_path):
    # a campaign folder as the stages leave it (models/, metrics/, policies/), 6 models
    p = updated(TINY, {'baseline.kinds': ('white', 'rbf4'), 'baseline.iterations': 12,
                       'faithful_em.configs': ('paper', 'kl_weight_1'),
                       'policies.label_budgets': (32, 48), 'em.reward_target': 0.3})
    rng = np.random.default_rng(1)
    for k, m in enumerate(p.models.ids):
        fam = 'vae' if m.startswith('VAE') else 'infogan'
        d = tmp_path / 'models' / m
        d.mkdir(parents=True)
        (d / 'spec.json').write_text(json.dumps({
            'family': fam, 'latent_dim': (2, 3, 6)[k % 3], 'beta': 1e-4 * (k + 1),
            'info_lambda': 1.0, 'final_losses': {'g_loss': 0.7, 'i_loss': 0.01,
                                                 'm_loss': 0.6}}))
        (tmp_path / 'metrics').mkdir(exist_ok=True)
        (tmp_path / 'metrics' / f'{m}.json').write_text(json.dumps({'measures': {
            x: float(rng.uniform(0.1, 1)) for x in ('dip', 'dir', 'l3_mse', 'precision',
                                                    'recall')}}))
        top = 0.1 + 0.05 * k
        _write_run(tmp_path, m, 0, [top * (i + 1) / 3 for i in range(3)], batch=16)
        _write_run(tmp_path, f'{m}_paper_em', 0, [top / 2] * 3, batch=16)
        _write_run(tmp_path, f'{m}_kl_weight_1_em', 0, [top / 3 + 0.01 * k] * 3, batch=16)
    _write_run(tmp_path, 'baseline', 0, [0.01] * 12, batch=16)
    _write_run(tmp_path, 'baseline_rbf4_em', 0, [0.02] * 10 + [0.35, 0.1], batch=16)
    a = R.analyse(tmp_path, p)
    de = a['data_efficiency']
    gan9 = next(r for r in a['models'] if r['model_id'] == 'GAN9')
    assert gan9['label_at_32'] == pytest.approx(0.35 * 2 / 3)
    assert gan9['label_at_48'] == pytest.approx(0.35) == gan9['label']
    assert de['best_latent_model'] == 'GAN5'  # the first of GAN5 and GAN9 at 0.3 after 48
    assert de['baseline_kind'] == 'rbf4' and de['baseline_episodes_to_target'] == 176
    assert de['ratio'] == pytest.approx(176 / 48)
    assert [b['kind'] for b in de['baselines']] == ['white', 'rbf4']
    assert [len(a['baseline']), list(a['baselines'])] == [1, ['rbf4']]
    assert a['faithful_em']['em_config'] == 'paper'
    other = a['faithful_em_configs'][0]
    assert other['em_config'] == 'kl_weight_1' and other['changes'].startswith('kl_coef 0.5')
    assert a['curves']['label_budgets'] == [32, 48] and a['curves']['judged'] == 0
    md = R._faithful_md(a)
    assert '| kl_weight_1 |' in md and '**paper**' in md and 'M-step updates 96 -> 12' in md
