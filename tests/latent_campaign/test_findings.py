"""The findings engine and the report's labels on hand-made studies whose verdicts are known:
agrees / disagrees / same sign but not significant / underpowered, rank findings, the label
(maximum of the seed-averaged curve, not the max over seeds), and the prediction's
leave-one-out."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from latent_campaign import findings as F
from latent_campaign import report as R
from latent_campaign.prediction import RidgePredictor, leave_one_out, predict

MEASURES = R.MEASURES


def _study(n_per_family=12, seeds=3, seed=0, recall_signal=1.0, precision_sign=+1.0,
           noise=0.02, gan_flip=True):
    """Model rows whose label is driven by recall (both families) and by precision with
    ``precision_sign`` for VAEs and the opposite sign for GANs; other measures are noise.
    Recall and precision form an orthogonal design (4 x 3 levels for 12 models), so
    R(recall) = 0.75 > R(precision) = 0.66 by construction (both p < 0.05 for 12 models)."""
    rng = np.random.default_rng(seed)
    rows = []
    for fam, prefix in (('vae', 'VAE'), ('infogan', 'GAN')):
        for k in range(n_per_family):
            m = {x: float(rng.uniform(0, 1)) for x in MEASURES}
            m['recall'], m['precision'] = (k % 4) / 3.0, (k // 4 % 3) / 2.0
            sign = precision_sign if fam == 'vae' or not gan_flip else -precision_sign
            label = (recall_signal * m['recall'] + 0.8 * sign * m['precision'] +
                     noise * rng.standard_normal())
            rows.append({'model_id': f'{prefix}{k + 1}', 'family': fam,
                         'latent_dim': (2, 3, 6)[k % 3], 'beta': float(rng.uniform(1e-4, 1e-3)),
                         'info_lambda': (0.1, 1.5, 3.5)[k % 3],
                         'g_loss': float(rng.uniform(0.6, 0.9)),
                         'i_loss': float(rng.uniform(0, 0.1)),
                         'm_loss': float(rng.uniform(0.6, 0.7)), 'kl_threshold': math.nan,
                         'label': label, 'label_per_seed': [label] * seeds, **m})
    return rows


def _analysis(rows, de=None):
    a = {'models': rows, **R.correlation_tables(rows)}
    a['data_efficiency'] = de or {}
    return a


def _verdicts(a):
    return {r['key']: r['verdict'] for r in F.judge(a)}


def test_strong_recall_and_precision_agree():
    v = _verdicts(_analysis(_study()))
    assert v['recall_strongest_pearson_vae'] == F.AGREES
    assert v['recall_strongest_pearson_gan'] == F.AGREES
    assert v['vae_precision_positive'] == F.AGREES
    assert v['gan_precision_negative'] == F.AGREES
    assert v['recall_smallest_ard_all'] == F.AGREES


def test_opposite_sign_disagrees_and_weak_effect_is_not_significant():
    # Precision correlates the other way round: both precision findings disagree.
    v = _verdicts(_analysis(_study(precision_sign=-1.0)))
    assert v['vae_precision_positive'] == F.DISAGREES
    assert v['gan_precision_negative'] == F.DISAGREES
    # A weak positive precision effect drowned in noise: same sign, p >= 0.05.
    rows = _study(recall_signal=0.0, noise=0.6, seed=3)
    a = _analysis(rows)
    r, p = F.cell(a, 'vae', 'pearson_r', 'precision'), F.cell(a, 'vae', 'p_value', 'precision')
    assert r > 0 and p >= 0.05, (r, p)
    assert _verdicts(a)['vae_precision_positive'] == F.NOT_SIGNIFICANT


def test_a_same_sign_match_at_high_p_is_never_agreement():
    judge = F.significant_correlation('vae', 'precision', +1)
    a = {'family_tables': {'vae': [{'row': 'pearson_r', 'precision': 0.31},
                                   {'row': 'p_value', 'precision': 0.80}]}}
    assert judge(a)[1] == F.NOT_SIGNIFICANT
    a['family_tables']['vae'][1]['precision'] = 0.01
    assert judge(a)[1] == F.AGREES
    a['family_tables']['vae'][0]['precision'] = math.nan  # constant measure: undefined R
    assert judge(a)[1] == F.DISAGREES


def test_few_models_or_seeds_are_underpowered_whatever_the_numbers():
    small = _verdicts(_analysis(_study(n_per_family=8, noise=0.0)))
    assert small['vae_precision_positive'] == F.UNDERPOWERED
    assert small['recall_strongest_pearson_gan'] == F.UNDERPOWERED
    one_seed = _verdicts(_analysis(_study(seeds=1)))
    assert set(one_seed[k] for k in one_seed if k != 'data_efficiency') == {F.UNDERPOWERED}


def test_non_significance_and_rank_findings():
    rows = _study()
    a = _analysis(rows)
    v = _verdicts(a)
    # L3 is noise here: not significant; its sign decides the 'negative in both' part.
    rs = [F.cell(a, f, 'pearson_r', 'l3_mse') for f in ('vae', 'infogan')]
    ps = [F.cell(a, f, 'p_value', 'l3_mse') for f in ('vae', 'infogan')]
    expect = F.AGREES if all(p >= 0.05 for p in ps) and all(r < 0 for r in rs) else F.DISAGREES
    assert v['l3_not_significant'] == expect
    # Make L3 drive the VAE label: significant -> the finding disagrees.
    for r in rows:
        if r['family'] == 'vae':
            r['label'] = -2.0 * r['l3_mse'] + 0.01 * r['recall']
    assert _verdicts(_analysis(rows))['l3_not_significant'] == F.DISAGREES
    # Rank: the two smallest GAN lambdas of the five measures.
    judge = F.smallest_lambdas(lambda a: {'dip': 9.0, 'dir': 1.0, 'l3_mse': 5.0,
                                          'precision': 7.0, 'recall': 2.0}, ('dir', 'recall'))
    assert judge({})[1] == F.AGREES
    judge = F.smallest_lambdas(lambda a: {'dip': 0.5, 'dir': 1.0, 'l3_mse': 5.0,
                                          'precision': 7.0, 'recall': 2.0}, ('dir', 'recall'))
    assert judge({})[1] == F.DISAGREES


def test_l3_order_best_policies_and_data_efficiency():
    rows = _study()
    for r in rows:
        r['l3_mse'] = 1e-4 if r['family'] == 'vae' else 1e-2
    rows[2]['l3_mse'] = 1.0  # one VAE above the GANs: still 'all but one'
    assert F.vaes_below_gans_on_l3({'models': rows})[1] == F.AGREES
    rows[3]['l3_mse'] = 1.0
    assert F.vaes_below_gans_on_l3({'models': rows})[1] == F.DISAGREES
    for r in rows:
        r['label'] = 0.1
    vae_betas = sorted(r['beta'] for r in rows if r['family'] == 'vae')
    low = [r for r in rows if r['family'] == 'vae' and r['latent_dim'] in (3, 6)
           and r['beta'] <= vae_betas[4]]
    low[0]['label'], low[1]['label'] = 0.9, 0.8
    assert F.best_policies_from_vaes({'models': rows})[1] == F.AGREES
    rows[-1]['label'] = 0.95  # a GAN is best
    assert F.best_policies_from_vaes({'models': rows})[1] == F.DISAGREES
    assert F.data_efficiency({'data_efficiency': {'ratio': 12.0}})[1] == F.AGREES
    assert F.data_efficiency({'data_efficiency': {'ratio': 9.0}})[1] == F.DISAGREES
    # A baseline stopped before 10x the latent episodes without reaching the target: no test.
    assert F.data_efficiency({'data_efficiency': {'ratio_at_least': 9.0}})[1] == F.UNDERPOWERED
    assert F.data_efficiency({'data_efficiency': {'ratio_at_least': 10.0,
                                                  'baseline_episodes': 12000}})[1] == F.AGREES


def test_every_paper_number_is_where_its_source_says(tmp_path):
    paper = Path(__file__).resolve().parents[2].parent / 'shared' / 'paper' / \
        '000_d96bdc84e13bdaf8.txt'
    if not paper.is_file():
        pytest.skip('shared/paper is not beside this checkout')
    lines = paper.read_text().splitlines()
    checked = 0
    for f in F.FINDINGS:
        if ('Table 3' not in f.source and 'Table 4' not in f.source) or \
                '=' not in f.paper.split(',')[0]:
            continue
        # The first number the finding quotes is on (or beside) the first line it cites.
        n = int(f.source.split(':')[1].split(',')[0].split(')')[0])
        first = f.paper.split(',')[0].split('=')[-1].strip().split(' ')[0]
        assert first.lstrip('-') in ' '.join(lines[n - 1:n + 1]), (f.key, first, n)
        checked += 1
    assert checked >= 10


# --- labels from run files --------------------------------------------------------------------
def _write_run(folder: Path, name: str, seed: int, curve: list[float], batch: int = 10):
    d = folder / 'policies' / name / str(seed)
    d.mkdir(parents=True)
    (d / 'run.json').write_text(json.dumps({
        'model_id': name, 'seed': seed, 'mean_rewards': curve,
        'episodes': [batch * (i + 1) for i in range(len(curve))],
        'max_average_reward': max(curve), 'episodes_to_target': -1}))


def test_label_is_the_max_of_the_seed_averaged_curve(tmp_path):
    # Seed 0 peaks early, seed 1 late: the seed-averaged curve peaks lower than either seed.
    _write_run(tmp_path, 'VAE1', 0, [0.1, 0.9, 0.2, 0.2])
    _write_run(tmp_path, 'VAE1', 1, [0.1, 0.2, 0.3, 0.8])
    _write_run(tmp_path, 'VAE1', 2, [0.1, 0.3, 0.4, 0.5])
    lab = R.labels(R.load_runs(tmp_path, 'VAE1'), target=0.45)
    assert lab['label'] == pytest.approx(max(np.mean([[0.1, 0.9, 0.2, 0.2], [0.1, 0.2, 0.3, 0.8],
                                                      [0.1, 0.3, 0.4, 0.5]], axis=0)))
    assert lab['label'] == pytest.approx(0.5)
    assert lab['label_max_over_seeds'] == pytest.approx(0.9)
    assert lab['label_per_seed'] == pytest.approx([0.9, 0.8, 0.5])
    assert lab['n_seeds'] == 3
    assert lab['episodes_to_target'] == 20  # seed mean (0.1, 0.467, 0.3, 0.5) first >= 0.45
    # Runs come back in seed order whatever the folder listing order.
    assert [r['seed'] for r in R.load_runs(tmp_path, 'VAE1')] == [0, 1, 2]


def test_data_efficiency_on_seed_averaged_curves():
    class P:
        reward_target, em_iterations, em_batch_size = 0.3, 4, 10
    rows = [{'model_id': 'VAE1', 'episodes_to_target': 30},
            {'model_id': 'VAE2', 'episodes_to_target': 20}]
    base = [{'mean_rewards': [0.0] * 40, 'episodes': [10 * (i + 1) for i in range(40)]}]
    de = R.data_efficiency(rows, base, P)
    assert de['best_latent_model'] == 'VAE2' and de['ratio_at_least'] == pytest.approx(20.0)
    base[0]['mean_rewards'][29] = 0.5
    de = R.data_efficiency(rows, base, P)
    assert de['baseline_episodes_to_target'] == 300 and de['ratio'] == pytest.approx(15.0)


# --- prediction -------------------------------------------------------------------------------
def test_prediction_recovers_a_linear_label_and_scores_a_held_out_model():
    rows = _study(noise=0.0, gan_flip=False)  # one linear map for both families
    loo = leave_one_out(rows)
    assert loo['n_models'] == 24
    assert loo['spearman_rho'] > 0.9 and loo['mae'] < loo['trivial_mae']
    held_out = rows[5]
    out = predict(rows[:5] + rows[6:], {m: held_out[m] for m in MEASURES})
    assert out['n_models'] == 23
    assert abs(out['predicted_label'] - held_out['label']) < 3 * out['loo_rmse'] + 0.05
    # A label of pure noise is not predictable: the rank correlation collapses.
    rng = np.random.default_rng(1)
    noisy = [{**r, 'label': float(rng.standard_normal())} for r in rows]
    assert leave_one_out(noisy)['spearman_rho'] < 0.6
    with pytest.raises(ValueError):
        RidgePredictor().fit(rows[:2])
