"""The findings engine and the report's labels on hand-made studies whose verdicts are known:
agrees / disagrees / same sign but not significant / underpowered, rank findings, the label
(maximum of the seed-averaged curve, not the max over seeds), and the prediction's
leave-one-out."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from latent_campaign import findings as F
from latent_campaign import report as R
from latent_campaign.prediction import RidgePredictor, leave_one_out, predict
from lp_testing import write_run_json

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
_write_run = write_run_json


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
    from latent_campaign.profiles import TINY, updated
    P = updated(TINY, {'em.reward_target': 0.3, 'em.iterations': 4, 'em.batch_size': 10})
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
    loo = leave_one_out(rows, permutations=0)
    assert loo['n_models'] == 24
    assert loo['spearman_rho'] > 0.9 and loo['mae'] < loo['trivial_mae']
    held_out = rows[5]
    out = predict(rows[:5] + rows[6:], {m: held_out[m] for m in MEASURES},
                  family=held_out['family'], permutations=0)
    assert out['n_models'] == 23
    assert abs(out['predicted_label'] - held_out['label']) < 3 * out['loo_rmse'] + 0.05
    # A label of pure noise is not predictable: the rank correlation collapses.
    rng = np.random.default_rng(1)
    noisy = [{**r, 'label': float(rng.standard_normal())} for r in rows]
    assert leave_one_out(noisy, permutations=0)['spearman_rho'] < 0.6
    with pytest.raises(ValueError):
        RidgePredictor().fit(rows[:2])


# --- power, sensitivity, rank findings ---------------------------------------------------------
def _simulated_agreement(rho: float, n: int, reps: int = 40000, seed: int = 0) -> float:
    """P(same sign and two-sided p < 0.05) of Pearson's test, n bivariate normal samples of
    correlation rho: the exact figure, by simulation (independent of the Fisher z code)."""
    from scipy import stats
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((reps, n, 2))
    x, y = z[..., 0], rho * z[..., 0] + math.sqrt(1 - rho ** 2) * z[..., 1]
    xc, yc = x - x.mean(1, keepdims=True), y - y.mean(1, keepdims=True)
    r = (xc * yc).sum(1) / np.sqrt((xc ** 2).sum(1) * (yc ** 2).sum(1))
    p = 2 * stats.t.sf(np.abs(r) * np.sqrt((n - 2) / (1 - r ** 2)), n - 2)
    return float(np.mean((p < 0.05) & (np.sign(r) == np.sign(rho))))


PAPER_R_SIGNIFICANT = {'vae_precision_positive': 0.776, 'vae_dir_positive': 0.668,
                       'vae_beta_negative': -0.791, 'gan_precision_negative': -0.801,
                       'gan_dir_positive': 0.781, 'gan_latent_dim_positive': 0.823,
                       'gan_g_loss_negative': -0.672, 'gan_i_loss_positive': 0.698}


@pytest.mark.parametrize('n_per_family', [9, 12])
def test_power_and_expected_agreement_on_a_synthetic_study(n_per_family):
    """A study of n models per family: each correlation finding's power is the exact power of
    the paper's R at that n (simulated here, tolerance 0.03 per finding, 0.15 on the sum of
    eight), and the observed count is the number of those findings that agree."""
    rows = _study(n_per_family=n_per_family)
    a = _analysis(rows)
    judged = {r['key']: r for r in F.judge(a)}
    exact = {k: _simulated_agreement(r, n_per_family, seed=i)
             for i, (k, r) in enumerate(PAPER_R_SIGNIFICANT.items())}
    for k, want in exact.items():
        assert judged[k]['p_agree'] == pytest.approx(want, abs=0.03), k
        assert judged[k]['power_by_family'][k.split('_')[0].replace('gan', 'infogan')]['n'] \
            == n_per_family
    ea = F.expected_agreement(list(judged.values()))
    assert ea['findings'] == 8
    assert ea['expected_if_paper_true'] == pytest.approx(sum(exact.values()), abs=0.15)
    assert ea['observed'] == sum(judged[k]['verdict'] == F.AGREES for k in PAPER_R_SIGNIFICANT)
    low = {k for k in PAPER_R_SIGNIFICANT if judged[k]['power'] < F.POWER_WANTED}
    assert ea['underpowered'] == len(low)
    for k in PAPER_R_SIGNIFICANT:
        assert ('underpowered' in judged[k]['power_text']) == (k in low), judged[k]
    if n_per_family == 9:  # at the study's n the paper's weaker correlations are underpowered
        assert {'vae_dir_positive', 'gan_g_loss_negative'} <= low
    # A not-significant finding agrees with probability prod(1 - power) (no sign stated).
    dip = judged['dip_not_significant']
    want = np.prod([1 - v['power'] for v in dip['power_by_family'].values()])
    assert dip['p_agree'] == pytest.approx(want, abs=0.02)


def test_a_rank_finding_agrees_only_where_the_largest_r_is_significant():
    judge = F.largest_pearson('vae', 'recall', F.FIVE)
    rs = {'dip': 0.1, 'dir': 0.2, 'l3_mse': -0.1, 'precision': 0.3, 'recall': 0.585}
    ps = {m: 0.5 for m in rs}
    ps['recall'] = 0.098
    a = {'family_tables': {'vae': [{'row': 'pearson_r', **rs}, {'row': 'p_value', **ps}]}}
    assert judge(a)[1] == F.NOT_SIGNIFICANT
    a['family_tables']['vae'][1]['recall'] = 0.01
    assert judge(a)[1] == F.AGREES
    a['family_tables']['vae'][0]['dir'] = 0.9
    assert judge(a)[1] == F.DISAGREES


def test_a_borderline_p_between_one_and_two_sided_is_not_agreement():
    # R ~ +0.62 at 9 models: one-sided p < 0.05, two-sided > 0.05 -> same sign, not significant.
    rows = _study(n_per_family=9)
    rng = np.random.default_rng(0)
    vae = [r for r in rows if r['family'] == 'vae']
    x = np.arange(9, dtype=float)
    for _ in range(5000):
        y = x + rng.normal(0, 4.0, 9)
        rr = np.corrcoef(x, y)[0, 1]
        if 0.59 < rr < 0.64:
            break
    for r, xi, yi in zip(vae, x, y):
        r['precision'], r['label'] = float(xi), float(yi)
    a = _analysis(rows)
    p = F.cell(a, 'vae', 'p_value', 'precision')
    assert 0.05 < p < 0.1, p
    assert _verdicts(a)['vae_precision_positive'] == F.NOT_SIGNIFICANT


def test_near_zero_spread_recall_is_out_of_ard_and_said_so():
    rows = _study(n_per_family=9)
    gan = [r for r in rows if r['family'] == 'infogan']
    for k, r in enumerate(gan):  # six of nine GANs cover none of the data
        r['recall'] = (0, 0, 0, 0, 0, 0, 1.3e-4, 0.14, 0.19)[k]
    a = _analysis(rows)
    lam = F.ard_row(a, 'infogan')
    assert math.isnan(lam['recall']) and all(math.isfinite(lam[m]) for m in F.FIVE
                                             if m != 'recall')
    text, verdict = F.FINDINGS[[f.key for f in F.FINDINGS].index('recall_smallest_ard_gan')
                               ].judge(a)
    assert verdict == F.DISAGREES and 'recall: near-zero spread' in text
    # Robust scaling of the kept measures: no lambda from a 1e3-scaled column.
    assert {r['models']: r['near_zero_spread'] for r in a['ard_table']}['infogan'] == 'recall'


def test_the_seed_bootstrap_of_r():
    from latent_campaign import sensitivity as S
    rows = _study(n_per_family=9)
    for r in rows:  # identical seeds: every resample gives the label itself
        r['label_per_seed'] = [r['label']] * 3
    c = S.cell_sensitivity(rows, 'vae', 'recall', resamples=200)
    r0 = c['pearson'][0]
    assert c['bootstrap']['low'] == pytest.approx(r0) and c['bootstrap']['high'] == \
        pytest.approx(r0) and c['bootstrap']['method'] == S.MAXIMA
    rng = np.random.default_rng(2)
    for r in rows:  # seed noise: the interval widens and contains R; seeded -> reproducible
        r['label_per_seed'] = list(r['label'] + 0.2 * rng.standard_normal(3))
        r['label_per_seed'] = [v - np.mean(r['label_per_seed']) + r['label']
                               for v in r['label_per_seed']]
    c1 = S.cell_sensitivity(rows, 'vae', 'recall', resamples=500)
    c2 = S.cell_sensitivity(rows, 'vae', 'recall', resamples=500)
    assert c1['bootstrap'] == c2['bootstrap']
    assert c1['bootstrap']['low'] < r0 < c1['bootstrap']['high']
    assert c1['bootstrap']['high'] - c1['bootstrap']['low'] > 0.05
    # With the seeds' curves the label is the max of the resampled mean curve.
    for r in rows:
        r['curve_per_seed'] = [[0.0, v] for v in r['label_per_seed']]
    labels, method = S.resampled_labels([rows[0]], resamples=50, seed=1)
    assert method == S.CURVES
    per = np.asarray(rows[0]['label_per_seed'])
    idx = np.random.default_rng(1).integers(0, 3, size=(50, 3))
    np.testing.assert_allclose(labels[:, 0], np.maximum(per[idx].mean(1), 0.0))


def test_dir_partial_correlation_given_n_alpha_in_the_sensitivity_table():
    from evaluator.correlation import partial_pearson
    from latent_campaign import sensitivity as S
    rows = _study(n_per_family=9)
    for r in rows:  # DiR follows N_alpha and the label follows N_alpha only: confounded
        r['dir'] = {2: 0.33, 3: 0.67, 6: 1.0}[r['latent_dim']] + 0.01 * (hash(r['model_id']) %
                                                                         7)
        r['label'] = 0.1 * r['latent_dim'] + 0.01 * (hash(r['model_id'] + 'x') % 5)
    sv = {x['key']: x for x in S.finding_sensitivity(_analysis(rows))}
    (cell,) = sv['gan_dir_positive']['cells']
    gan = [r for r in rows if r['family'] == 'infogan']
    want = partial_pearson([r['dir'] for r in gan], [r['label'] for r in gan],
                           [r['latent_dim'] for r in gan])
    assert cell['partial_n_alpha'] == pytest.approx(want)
    assert cell['pearson'][0] > 0.8 and sv['gan_dir_positive']['partial_n_alpha'] != '-'
    assert sv['vae_precision_positive']['partial_n_alpha'] == '-'
    assert sv['vae_precision_positive']['log_pearson'] != '-'


# --- the registered predictor ------------------------------------------------------------------
def _reference_fit_predict(train, new, alpha):
    """The registered design written out independently: log10(x + c) of L3, precision,
    recall (c = half the smallest positive training value), median / IQR of the training rows,
    ridge with one intercept per family (within-family centring); a zero IQR scales by the
    standard deviation."""
    from latent_campaign.prediction import FEATURES, LOG_FEATURES
    x = np.asarray([[r[f] for f in FEATURES] for r in train], float)
    xn = np.asarray([[new[f] for f in FEATURES]], float)
    for j, f in enumerate(FEATURES):
        if f in LOG_FEATURES:
            pos = x[:, j][x[:, j] > 0]
            c = 0.0 if pos.size == len(x) else pos.min() / 2
            x[:, j], xn[:, j] = np.log10(x[:, j] + c), np.log10(np.maximum(xn[:, j] + c,
                                                                            pos.min() / 2))
    q1, med, q3 = np.percentile(x, [25, 50, 75], axis=0)
    scale = np.where(q3 > q1, q3 - q1, np.where(x.std(0) > 0, x.std(0), 1.0))
    z, zn = (x - med) / scale, (xn - med) / scale
    y = np.asarray([r['label'] for r in train])
    fam = np.asarray([r['family'] for r in train])
    zc, yc = z.copy(), y.copy()
    for f in set(fam):
        zc[fam == f] -= z[fam == f].mean(0)
        yc[fam == f] -= y[fam == f].mean()
    w = np.linalg.solve(zc.T @ zc + alpha * np.eye(z.shape[1]), zc.T @ yc)
    m = fam == new['family']
    return float(y[m].mean() + (zn[0] - z[m].mean(0)) @ w)


def test_leave_one_out_fits_everything_on_the_other_models_only():
    """No leakage: every out-of-sample prediction equals the design fitted without the
    held-out model (a scaler or log offset fitted on all rows would differ: the held-out
    model is an extreme one), with the alpha the inner leave-one-out of that fold chose."""
    from latent_campaign.prediction import ALPHAS
    rows = _study(n_per_family=6, noise=0.05, seed=5)
    rows[0]['dip'], rows[0]['recall'], rows[0]['precision'] = 25.0, 1e-5, 0.0
    rows[7]['l3_mse'] = 1e3
    loo = leave_one_out(rows, permutations=0)
    for i, got in enumerate(loo['per_model']):
        rest = rows[:i] + rows[i + 1:]
        inner = [np.mean([abs(_reference_fit_predict(rest[:j] + rest[j + 1:], rest[j], a) -
                              rest[j]['label']) for j in range(len(rest))]) for a in ALPHAS]
        assert np.all(np.isfinite(inner))
        alpha = ALPHAS[int(np.argmin(inner))]
        assert got['alpha'] == alpha, (i, got, inner)
        assert got['predicted'] == pytest.approx(_reference_fit_predict(rest, rows[i], alpha),
                                                 abs=1e-9), i


def test_family_intercepts_permutation_p_values_and_noise_ceiling():
    rows = _study(n_per_family=9, noise=0.01, gan_flip=False)
    for r in rows:  # a large family offset the measures know nothing about
        r['label'] += 1.0 if r['family'] == 'infogan' else 0.0
        r['label_per_seed'] = [r['label'] - 0.03, r['label'], r['label'] + 0.03]
    loo = leave_one_out(rows, permutations=200, seed=3)
    assert loo['mae'] < 0.5 * loo['family_mean_mae'] < loo['trivial_mae']
    perm = loo['permutation']
    assert perm['count'] == 200 and perm['mae_p'] == pytest.approx(1 / 201)
    assert perm['spearman_p'] <= 0.05
    assert loo == leave_one_out(rows, permutations=200, seed=3)  # seeded
    se = 0.03 / math.sqrt(3)  # std (ddof 1) of (-0.03, 0, 0.03) is 0.03
    assert loo['noise_ceiling']['label_se_rms'] == pytest.approx(se)
    assert loo['noise_ceiling']['mae_floor'] == pytest.approx(se * math.sqrt(2 / math.pi))
    # Labels unrelated to the measures (within each family): not significant.
    rng = np.random.default_rng(9)
    noise = [{**r, 'label': float(rng.standard_normal())} for r in rows]
    assert leave_one_out(noise, permutations=200)['permutation']['mae_p'] > 0.05
