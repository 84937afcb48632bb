"""Analysis (stage 6) and the study report (stage 7): tables shaped like the paper's, figures,
and finding-by-finding agreement with the paper, all computed from the campaign's own files."""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from latent_policy_common import graph_contract as gc
from latent_policy_common.files import atomic_write, read_json

MEASURES = ('dip', 'dir', 'l3_mse', 'precision', 'recall')
# Tables 3 and 4 inputs beyond the five measures (paper Section 6.3).
EXTRA = {'vae': ('latent_dim', 'beta'),
         'infogan': ('latent_dim', 'info_lambda', 'g_loss', 'i_loss', 'm_loss')}
LABEL = 'label'
"""The model's label: the maximum over iterations of the seed-averaged learning curve (Section
6.3 'the maximum reward achieved during EM policy training across all three random seeds',
read with Figure 3, which plots the mean over the seeds)."""
LABEL_MAX_OVER_SEEDS = 'label_max_over_seeds'
"""Sensitivity variant: the maximum over seeds of each seed's maximum (biased upward)."""


def _nan(v):
    return math.nan if v is None else float(v)


def load_runs(folder: Path, run_name: str) -> list[dict]:
    """run.json of every seed of policies/<run_name>/ (a model id, 'baseline', or
    '<model id>_paper_em'), in seed order."""
    root = folder / 'policies' / run_name
    runs = [read_json(p) for p in root.glob('*/run.json')] if root.is_dir() else []
    return sorted(runs, key=lambda r: int(r['seed']))


def seed_averaged(runs: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cumulative episodes, mean and std over seeds of the per-iteration mean reward); the
    curves are cut to the shortest run."""
    n = min(len(r['mean_rewards']) for r in runs)
    curves = np.array([r['mean_rewards'][:n] for r in runs], dtype=np.float64)
    return np.asarray(runs[0]['episodes'][:n], np.int64), curves.mean(0), curves.std(0)


def first_crossing(episodes: np.ndarray, curve: np.ndarray, target: float) -> int:
    """Cumulative episodes at the first iteration whose value reaches ``target``; -1 if none."""
    hit = np.flatnonzero(curve >= target)
    return int(episodes[hit[0]]) if hit.size else -1


def labels(runs: list[dict], target: float) -> dict[str, Any]:
    """The label and its variants from a model's runs (one per seed)."""
    if not runs:
        return {LABEL: math.nan, LABEL_MAX_OVER_SEEDS: math.nan, 'label_per_seed': [],
                'curve_per_seed': [], 'n_seeds': 0, 'episodes_to_target': -1}
    eps, mean, _ = seed_averaged(runs)
    n = len(eps)
    return {LABEL: float(mean.max()),
            # each seed's curve (cut to the shortest): the seed bootstrap resamples these
            'curve_per_seed': [[float(v) for v in r['mean_rewards'][:n]] for r in runs],
            LABEL_MAX_OVER_SEEDS: float(max(max(r['mean_rewards']) for r in runs)),
            'label_per_seed': [float(max(r['mean_rewards'])) for r in runs],
            'n_seeds': len(runs), 'episodes_to_target': first_crossing(eps, mean, target)}


def model_rows(folder: Path, profile, em_config: str = '') -> list[dict[str, Any]]:
    """One row per model: training parameters and losses (Tables 1-2), the five measures, and
    the labels of its policy runs with ``em_config`` (policies/<graph_contract.run_name>/)."""
    rows = []
    for model_id in profile.models.ids:
        spec = read_json(folder / 'models' / model_id / 'spec.json')
        metrics = read_json(folder / 'metrics' / f'{model_id}.json')
        losses = spec.get('final_losses', {})
        row = {'model_id': model_id, 'family': spec['family'],
               'latent_dim': int(spec['latent_dim']),
               'beta': _nan(spec.get('beta')), 'kl_threshold': _nan(spec.get('kl_threshold')),
               'beta_frozen_epoch': spec.get('beta_frozen_epoch'),
               'kl': _nan(losses.get('kl')), 'recon': _nan(losses.get('recon')),
               'info_lambda': _nan(spec.get('info_lambda')),
               'g_loss': _nan(losses.get('g_loss')), 'i_loss': _nan(losses.get('i_loss')),
               'm_loss': _nan(losses.get('m_loss'))}
        row.update({k: _nan(metrics['measures'].get(k)) for k in
                    ('dip', 'dir', 'l3_mse', 'l3_rmse_x1000', 'precision', 'recall')})
        row.update(labels(load_runs(folder, gc.run_name(model_id, em_config)),
                          profile.em.reward_target))
        rows.append(row)
    return rows


def _finite(rows, label):
    return [r for r in rows if all(math.isfinite(r[m]) for m in MEASURES + (label,))]


def correlation_tables(rows: list[dict], label: str = LABEL) -> dict[str, Any]:
    """Tables 3/4 (per family, with the family's extra inputs) and Table 6 for ``label``."""
    from evaluator.correlation import ard_table, family_tables
    usable = _finite(rows, label)
    try:
        return {'family_tables': family_tables(usable, MEASURES, label=label,
                                               extra_measures=EXTRA),
                'ard_table': ard_table(usable, MEASURES, label=label)}
    except ValueError as e:  # too few models of a family (a custom profile)
        return {'family_tables': {}, 'ard_table': [], 'analysis_error': str(e)}


def data_efficiency(rows: list[dict], base: list[dict], profile) -> dict[str, Any]:
    """Episodes to the reward target on the seed-averaged curves: the best latent model (the
    one reaching it first) vs the trajectory-space baseline (which may run longer)."""
    target = profile.em.reward_target
    reached = [r for r in rows if r['episodes_to_target'] >= 0]
    best = min(reached, key=lambda r: r['episodes_to_target']) if reached else None
    de: dict[str, Any] = {'reward_target': target,
                          'latent_budget': profile.em.iterations * profile.em.batch_size,
                          'best_latent_model': best['model_id'] if best else None,
                          'best_latent_episodes_to_target':
                              best['episodes_to_target'] if best else None}
    if base:
        eps, mean, _ = seed_averaged(base)
        hit = first_crossing(eps, mean, target)
        de.update(baseline_seeds=len(base), baseline_episodes=int(eps[-1]),
                  baseline_max_average_reward=float(mean.max()),
                  baseline_episodes_to_target=hit if hit >= 0 else None)
        if best:
            if hit >= 0:
                de['ratio'] = hit / best['episodes_to_target']
            else:  # not reaching the target in its whole run counts as needing more
                de['ratio_at_least'] = int(eps[-1]) / best['episodes_to_target']
    return de


def faithful_comparison(folder: Path, profile, rows: list[dict]) -> dict[str, Any] | None:
    """EM as eqs. (5)/(6) are written (em_config 'paper') against the tuned defaults: the
    model ranking (Spearman over the labels) and the sign of every correlation finding."""
    from latent_campaign.findings import FINDINGS, cell
    from latent_campaign.prediction import spearman
    if not profile.faithful_em.seeds:
        return None
    faithful = model_rows(folder, profile, gc.EM_CONFIG_PAPER)
    both = [(t, f) for t, f in zip(rows, faithful)
            if math.isfinite(t[LABEL]) and math.isfinite(f[LABEL])]
    if len(both) < 3:
        return {'error': 'fewer than 3 models with both labels'}
    seeds = list(profile.faithful_em.seeds)
    # The tuned label over the same seeds as the faithful runs, and over all seeds.
    tuned_same = [float(np.mean([t['label_per_seed'][s] for s in seeds
                                 if s < len(t['label_per_seed'])])) for t, _ in both]
    rho_same, p_same = spearman(tuned_same, [f[LABEL] for _, f in both])
    rho_all, p_all = spearman([t[LABEL] for t, _ in both], [f[LABEL] for _, f in both])
    tuned_tables = correlation_tables(rows)
    faithful_tables = correlation_tables(faithful)
    signs = []
    for fd in FINDINGS:
        about = getattr(fd.judge, 'correlation', None)  # (family, measure, paper's sign)
        if about is None:
            continue
        t_txt, t_v = fd.judge({**tuned_tables, 'models': rows})
        f_txt, f_v = fd.judge({**faithful_tables, 'models': faithful})
        r_t = cell(tuned_tables, about[0], 'pearson_r', about[1])
        r_f = cell(faithful_tables, about[0], 'pearson_r', about[1])
        survives = (bool(np.sign(r_t) == np.sign(r_f)) if math.isfinite(r_t) and
                    math.isfinite(r_f) else None)
        signs.append({'finding': fd.text, 'tuned': t_txt, 'paper_em': f_txt,
                      'tuned_verdict': t_v, 'paper_em_verdict': f_v,
                      'sign_survives': survives})
    return {'seeds': seeds, 'n_models': len(both),
            'spearman_same_seeds': rho_same, 'spearman_same_seeds_p': p_same,
            'spearman_vs_label': rho_all, 'spearman_vs_label_p': p_all,
            'models': [{'model_id': t['model_id'], 'tuned_label': t[LABEL],
                        'tuned_same_seeds': ts, 'paper_em_label': f[LABEL]}
                       for (t, f), ts in zip(both, tuned_same)],
            'findings': signs}


def analyse(folder: Path, profile) -> dict[str, Any]:
    rows = model_rows(folder, profile)
    out: dict[str, Any] = {'models': rows, 'measures': list(MEASURES), 'label': LABEL,
                           'em_config': 'tuned'}
    base = load_runs(folder, 'baseline')
    out['baseline'] = base
    out['data_efficiency'] = data_efficiency(rows, base, profile)
    out.update(analysis_from_rows(rows, out['data_efficiency']))
    out['faithful_em'] = faithful_comparison(folder, profile, rows)
    return out


def analysis_from_rows(rows: list[dict], de: dict[str, Any]) -> dict[str, Any]:
    """Everything of the analysis that follows from the model rows (and the data-efficiency
    numbers) alone: Tables 3, 4 and 6, the findings with their power, the expected agreement,
    the sensitivity readings and the prediction.  ``reread_findings`` reruns it on a committed
    analysis.json, whose run folders are not committed."""
    from latent_campaign import findings
    from latent_campaign.prediction import leave_one_out
    from latent_campaign.sensitivity import finding_sensitivity
    out: dict[str, Any] = {'models': rows, 'data_efficiency': de}
    out.update(correlation_tables(rows))
    alt = {**correlation_tables(rows, LABEL_MAX_OVER_SEEDS), 'data_efficiency': de,
           'models': [{**r, LABEL: r[LABEL_MAX_OVER_SEEDS]} for r in rows]}
    out['power'] = findings.power(out)
    out['findings'] = findings.judge(out)
    for row, other in zip(out['findings'], findings.judge(alt)):
        row['verdict_max_over_seeds'] = other['verdict']
        row['this_run_max_over_seeds'] = other['this_run']
    out['expected_agreement'] = findings.expected_agreement(out['findings'])
    out['sensitivity'] = finding_sensitivity(out)
    try:
        out['prediction'] = leave_one_out(_finite(rows, LABEL))
    except ValueError as e:
        out['prediction'] = {'error': str(e)}
    del out['models'], out['data_efficiency']
    return out


# --- writing ---------------------------------------------------------------------------------
def _fmt(v, digits=4):
    if isinstance(v, float):
        if not math.isfinite(v):
            return 'n/a'
        return f'{v:.{digits}g}'
    return str(v)


def _table(rows: list[dict], cols: list[str], headers: list[str] | None = None) -> str:
    headers = headers or cols
    lines = ['| ' + ' | '.join(headers) + ' |', '|' + '---|' * len(cols)]
    lines += ['| ' + ' | '.join(_fmt(r.get(c, '')) for c in cols) + ' |' for r in rows]
    return '\n'.join(lines)


def _csv(path: Path, rows: list[dict], cols: list[str]) -> None:
    def write(f):
        w = csv.DictWriter(f, fieldnames=cols, extrasaction='ignore')
        w.writeheader()
        w.writerows(rows)
    atomic_write(path, write, mode='w')


def _save(fig, out: Path, name: str, dpi: int = 110) -> str:
    """Lay out, write and close one figure; returns its file name (relative to the report)."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(out / name, dpi=dpi)
    plt.close(fig)
    return name


def _figures(folder: Path, out: Path, a: dict) -> dict[str, str]:
    """Every figure of the report, drawn in this order; returns {key: file name}."""
    import matplotlib
    matplotlib.use('Agg')
    rows = a['models']
    base = a.get('baseline', [])
    figs = {'figure3': _figure3_learning_curves(folder, out, a, rows, base),
            'figure4': _figure4_dip_dir(out, rows),
            'figure5': _figure5_precision_recall(out, rows)}
    if base:
        figs['baseline'] = _figure_baseline(folder, out, a, rows, base)
    training = _figure_training_curves(folder, out, rows)
    if training is not None:
        figs['training'] = training
    return figs


def _figure3_learning_curves(folder: Path, out: Path, a: dict, rows: list[dict],
                             base: list[dict]) -> str:
    """Figure 3: mean reward vs episodes per family (mean and std over seeds), with the
    trajectory-space baseline over the latent runs' budget."""
    import matplotlib.pyplot as plt
    fams = [f for f in ('vae', 'infogan') if any(r['family'] == f for r in rows)]
    fig, axes = plt.subplots(1, max(1, len(fams)), figsize=(6 * max(1, len(fams)), 4),
                             squeeze=False)
    for ax, fam in zip(axes[0], fams):
        for r in (r for r in rows if r['family'] == fam):
            runs = load_runs(folder, r['model_id'])
            if not runs:
                continue
            eps, m, sd = seed_averaged(runs)
            ax.plot(eps, m, label=r['model_id'])
            ax.fill_between(eps, m - sd, m + sd, alpha=0.15)
        if base:  # the baseline over the latent runs' budget (its whole run: figure_baseline)
            eps, m, _ = seed_averaged(base)
            keep = eps <= a['data_efficiency'].get('latent_budget', eps[-1])
            ax.plot(eps[keep], m[keep], 'k--', label='trajectory-space baseline')
        ax.set_title(f'{fam}: mean reward vs episodes (mean and std over seeds)')
        ax.set_xlabel('episodes')
        ax.set_ylabel('mean reward')
        ax.legend(fontsize=7, ncol=2)
    return _save(fig, out, 'figure3_learning_curves.png', dpi=110)


def _figure4_dip_dir(out: Path, rows: list[dict]) -> str:
    """DiP and DiR (Section 5.2.1) per model."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ids = [r['model_id'] for r in rows]
    ax[0].bar(ids, [r['dip'] for r in rows])
    ax[0].set_title('DiP per model')
    ax[1].bar(ids, [r['dir'] for r in rows], color='tab:orange')
    ax[1].set_title('DiR per model')
    for x in ax:
        x.tick_params(axis='x', rotation=45)
    return _save(fig, out, 'figure4_dip_dir.png', dpi=110)


def _figure5_precision_recall(out: Path, rows: list[dict]) -> str:
    """Precision vs recall (Section 5.2.3) per model, one marker per family."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 4))
    for fam, marker in (('vae', 'o'), ('infogan', 's')):
        sel = [r for r in rows if r['family'] == fam]
        ax.scatter([r['recall'] for r in sel], [r['precision'] for r in sel], marker=marker,
                   label=fam)
        for r in sel:
            ax.annotate(r['model_id'], (r['recall'], r['precision']), fontsize=7)
    ax.set_xlabel('recall')
    ax.set_ylabel('precision')
    ax.set_title('precision vs recall per model')
    ax.legend()
    return _save(fig, out, 'figure5_precision_recall.png', dpi=110)


def _figure_baseline(folder: Path, out: Path, a: dict, rows: list[dict],
                     base: list[dict]) -> str:
    """Data efficiency: the baseline's whole run against the best latent model's curve."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    eps, m, sd = seed_averaged(base)
    ax.plot(eps, m, 'k', label=f'trajectory-space baseline ({len(base)} seeds)')
    ax.fill_between(eps, m - sd, m + sd, color='k', alpha=0.15)
    best = max((r for r in rows if math.isfinite(r[LABEL])), key=lambda r: r[LABEL],
               default=None)
    if best:
        be, bm, _ = seed_averaged(load_runs(folder, best['model_id']))
        ax.plot(be, bm, label=f"best latent model {best['model_id']}")
    ax.axhline(a['data_efficiency']['reward_target'], color='grey', ls=':',
               label='reward target')
    ax.set_xscale('log')
    ax.set_xlabel('episodes (log)')
    ax.set_ylabel('mean reward')
    ax.set_title('data efficiency: latent EM vs direct trajectory search')
    ax.legend(fontsize=7)
    return _save(fig, out, 'figure_baseline.png', dpi=110)


def _figure_training_curves(folder: Path, out: Path, rows: list[dict]) -> str | None:
    """The generative models' training logs (beta-VAE KL and reconstruction, InfoGAN G loss);
    None unless every model has one."""
    import matplotlib.pyplot as plt
    logs = {r['model_id']: folder / 'models' / r['model_id'] / 'training_log.csv' for r in rows}
    if not (all(p.is_file() for p in logs.values()) and logs):
        return None
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    for r in rows:
        with open(logs[r['model_id']]) as f:
            log = list(csv.DictReader(f))
        ep = [int(x['epoch']) for x in log]
        if r['family'] == 'vae':
            axes[0].plot(ep, [float(x['kl']) for x in log], label=r['model_id'])
            axes[1].plot(ep, [float(x['recon']) for x in log], label=r['model_id'])
        else:
            axes[2].plot(ep, [float(x['g_loss']) for x in log], label=r['model_id'])
    for t in sorted({r['kl_threshold'] for r in rows if math.isfinite(r['kl_threshold'])}):
        axes[0].axhline(t, color='grey', ls=':', lw=0.8)
    axes[0].set_ylim(0, 10)
    axes[0].set_title('beta-VAE KL per epoch (dotted: thresholds)')
    axes[1].set_yscale('log')
    axes[1].set_title('beta-VAE reconstruction MSE per epoch')
    axes[2].set_title('InfoGAN G loss per epoch')
    for x in axes:
        x.set_xlabel('epoch')
        x.legend(fontsize=6, ncol=3)
    return _save(fig, out, 'figure_training_curves.png', dpi=100)


def _expected_md(a: dict) -> str:
    """The expected number of agreements if the paper were exactly right, beside the
    observed."""
    ea = a.get('expected_agreement') or {}
    if not ea.get('findings'):
        return ''
    lo, hi = ea['power_range']
    return (f"**Read with its power.** Of the paper's {ea['findings']} significant "
            'correlations, this study would reproduce (same sign and p < 0.05) '
            f"**{ea['expected_if_paper_true']:.1f}** on average if the paper's R were exactly "
            f"true; **{ea['observed']}** agree here.  Their power at this study's n is "
            f"{lo:.2f}-{hi:.2f}; **{ea['underpowered']} of {ea['findings']} are underpowered** "
            '(power < 0.8): a miss there is weak evidence against the paper.  Power: the '
            "probability of a two-sided p < 0.05 at this n if the paper's R were true, from "
            'the Fisher z approximation (atanh(R) normal, mean atanh(r) + r/(2(n - 1)), '
            'variance 1/(n - 3)).  A rank '
            'finding agrees only where its R is also significant.')


def _verdict_table(a: dict) -> str:
    pw = a.get('power', {})
    head = (f"Models per family: VAE {pw.get('models', {}).get('vae', 0)}, GAN "
            f"{pw.get('models', {}).get('infogan', 0)} (the paper: 9 each); seeds per label: "
            f"{pw.get('min_seeds', 0)} (the paper: 3).  Label: the maximum over iterations of "
            'the seed-averaged learning curve; the last column judges the same findings with '
            "the max-over-seeds label.  Rule: a finding the paper reports as significant "
            'agrees only with the same sign and p < 0.05 here.')
    expected = _expected_md(a)
    return head + ('\n\n' + expected if expected else '') + '\n\n' + _table(
        [{'power_text': '', **r} for r in a['findings']],
        ['finding', 'source', 'paper', 'rule', 'this_run', 'verdict', 'verdict_max_over_seeds',
         'power_text'], ['finding', 'source', 'paper', 'rule', 'this_run', 'verdict',
                         'verdict_max_over_seeds', "power if the paper's R were true"])


def _sensitivity_md(a: dict) -> list[str]:
    """The correlation findings read other ways (latent_campaign.sensitivity)."""
    from latent_campaign.sensitivity import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED
    rows = a.get('sensitivity') or []
    if not rows:
        return []
    methods = sorted({c['bootstrap']['method'] for r in rows for c in r['cells']
                      if 'bootstrap' in c})
    return ['## Sensitivity of the correlation findings', '',
            'Pearson R (the test above) beside Spearman rho, Pearson on log10(x + c) of the '
            'skewed measures (L3, precision, recall; c = half the smallest positive value), '
            "DiR's partial correlation controlling N_alpha, and a 95% bootstrap interval of R "
            f"over the policy seeds ({BOOTSTRAP_RESAMPLES} resamples of each model's seeds, "
            f'numpy default_rng({BOOTSTRAP_SEED}); label from: {", ".join(methods)}).', '',
            _table(rows, ['finding', 'pearson', 'spearman', 'log_pearson', 'partial_n_alpha',
                          'bootstrap_95'],
                   ['finding', 'Pearson R (p)', 'Spearman rho (p)', 'Pearson on log (p)',
                    'partial R given N_alpha (p)', 'bootstrap 95% of R over seeds']), '']


def _prediction_md(a: dict) -> str:
    pr = a.get('prediction') or {}
    if 'error' in pr or not pr:
        return f"n/a ({pr.get('error', 'no models')})"
    perm = pr.get('permutation') or {}
    noise = pr.get('noise_ceiling') or {}
    extra = ''
    if perm.get('count'):
        extra = (f"\n\nPermutation test ({perm['count']} permutations of the labels within each "
                 f"family, seed {perm['seed']}, the nested procedure rerun on each): p(MAE) "
                 f"{_fmt(perm.get('mae_p'))}, p(Spearman) {_fmt(perm.get('spearman_p'))}.  ")
    if noise.get('models'):
        extra += (f"Noise ceiling: the labels' seed-to-seed standard error is "
                  f"{_fmt(noise['label_se_rms'])} (RMS over {noise['models']} models, from the "
                  "per-seed maxima), so even a predictor of each model's many-seed label would "
                  f"show an MAE of about {_fmt(noise['mae_floor'])} against these labels.")
    return (f"{pr['model']} fitted on all models but one, predicting the one left out, for "
            f"each of the {pr['n_models']} models (`predict_policy` scores a new model the "
            'same way, without training a policy; the design is registered in '
            'docs/prediction_registration.md).\n\n' +
            _table([{'MAE': pr['mae'], 'RMSE': pr['rmse'],
                     'MAE of predicting the mean label': pr['trivial_mae'],
                     'MAE of the family mean': pr.get('family_mean_mae', math.nan),
                     'Spearman rho (predicted vs actual)': pr['spearman_rho'],
                     'p': pr['spearman_p']}],
                   ['MAE', 'RMSE', 'MAE of predicting the mean label', 'MAE of the family mean',
                    'Spearman rho (predicted vs actual)', 'p']) + extra + '\n\n' +
            _table(pr['per_model'], ['model_id', 'actual', 'predicted', 'alpha']))


def _faithful_md(a: dict) -> str:
    fe = a.get('faithful_em')
    if not fe:
        return 'Not run in this profile (faithful_em.seeds is empty).'
    if 'error' in fe:
        return f"n/a ({fe['error']})"
    return (f"EM with eqs. (5)/(6) as written (KL weight 1, raw advantage A = r - V(z), no "
            f"hard trust region, M-step on the current batch) on seed(s) {fe['seeds']}, "
            'against the tuned defaults that produced the labels above (kl_coef 0.5, '
            'standardised advantages, 1-nat trust region, 512-scene M-step buffer, tuned on '
            'grid models).\n\n' +
            _table([{'Spearman (same seeds)': fe['spearman_same_seeds'],
                     'p': fe['spearman_same_seeds_p'],
                     'Spearman (vs the 3-seed label)': fe['spearman_vs_label'],
                     'p ': fe['spearman_vs_label_p'], 'models': fe['n_models']}],
                   ['Spearman (same seeds)', 'p', 'Spearman (vs the 3-seed label)', 'p ',
                    'models']) + '\n\n' +
            _table(fe['models'], ['model_id', 'tuned_label', 'tuned_same_seeds',
                                  'paper_em_label']) + '\n\n' +
            'Correlation findings under each configuration (the faithful runs have fewer '
            'seeds, so their verdicts are computed without the power rule):\n\n' +
            _table(fe['findings'], ['finding', 'tuned', 'tuned_verdict', 'paper_em',
                                    'paper_em_verdict', 'sign_survives']))


SCOPE = (
    "- The M-step's domain adaptation (Appendix A) is not implemented: the policy is trained "
    'and evaluated in the same simulator.\n'
    '- The robot, its camera, the demonstrations and the reward are substitutes: a pybullet '
    'YuMi with a fixed camera, demonstrations from a minimum-jerk planner (a 3-parameter '
    'family, so the data manifold is thin and precision/recall are small numbers), and the '
    'terminal reward of the README.\n'
    "- The study profile's generative-model epochs and learning rates deviate from the "
    "paper's 10000 / 1000 epochs (generative_models/grid.py 'study': chosen from probe runs "
    "on the study's data set; the training curves are plotted below).\n"
    '- The labels come from the tuned EM configuration (defaults tuned on grid models); the '
    'faithful-EM section shows what the literal eqs. (5)/(6) give.\n')


_SPREAD_NOTE = ('A measure of near-zero spread (interquartile range below 1% of its range: '
                'evaluator.correlation.NEAR_ZERO_SPREAD) is left out of the fit (n/a), not '
                'robust-scaled to hundreds of IQRs; the last column names it.')


# Columns of the report's tables (markdown and CSV).
TABLE1_COLUMNS = ['model_id', 'latent_dim', 'kl_threshold', 'beta', 'beta_frozen_epoch', 'kl',
                  'recon']
TABLE2_COLUMNS = ['model_id', 'latent_dim', 'info_lambda', 'g_loss', 'i_loss', 'm_loss']
TABLE5_COLUMNS = ['model_id', 'family', 'l3_mse', 'l3_rmse_x1000']
ALL_MEASURES_COLUMNS = ['model_id', 'family', 'latent_dim', 'dip', 'dir', 'l3_mse', 'precision',
                        'recall', LABEL, LABEL_MAX_OVER_SEEDS, 'n_seeds', 'episodes_to_target']
FINDINGS_COLUMNS = ['key', 'finding', 'source', 'paper', 'rule', 'this_run', 'verdict',
                    'verdict_max_over_seeds', 'power', 'p_agree', 'power_text']
SENSITIVITY_COLUMNS = ['key', 'finding', 'pearson', 'spearman', 'log_pearson',
                       'partial_n_alpha', 'bootstrap_95']
TABLE6_COLUMNS = ['models', 'n_models'] + list(MEASURES) + ['near_zero_spread']


def write_report(folder: Path, profile) -> Path:
    """report/report.md with its CSV tables and PNG figures, from metrics/analysis.json and the
    campaign's files; returns the markdown's path."""
    a = read_json(folder / 'metrics' / 'analysis.json')
    out = folder / 'report'
    out.mkdir(exist_ok=True)
    rows = a['models']
    vae = [r for r in rows if r['family'] == 'vae']
    gan = [r for r in rows if r['family'] == 'infogan']
    _csv(out / 'table1_vae.csv', vae, TABLE1_COLUMNS)
    _csv(out / 'table2_infogan.csv', gan, TABLE2_COLUMNS)
    _csv(out / 'table5_l3.csv', rows, TABLE5_COLUMNS)
    _csv(out / 'models.csv', rows, ALL_MEASURES_COLUMNS)
    _csv(out / 'findings.csv', a['findings'], FINDINGS_COLUMNS)
    if a.get('sensitivity'):
        _csv(out / 'sensitivity.csv', a['sensitivity'], SENSITIVITY_COLUMNS)
    corr_md = _correlation_tables_md(out, a)
    ard = a.get('ard_table', [])
    if ard:
        _csv(out / 'table6_ard.csv', ard, TABLE6_COLUMNS)
    figs = _figures(folder, out, a)
    md = [*_intro_md(folder, profile, rows, a),
          '## Table 1: beta-VAEs (last epoch)', '', _table(vae, TABLE1_COLUMNS), '',
          '## Table 2: InfoGANs (last epoch)', '', _table(gan, TABLE2_COLUMNS), '',
          *_measures_md(rows),
          '## Tables 3 and 4: Pearson R, p-values and ARD lambda per family', '',
          '\n\n'.join(corr_md) or a.get('analysis_error', 'n/a'), '',
          '## Table 6: ARD lambda (lower = more relevant)', '',
          _SPREAD_NOTE, '',
          _table(ard, TABLE6_COLUMNS) if ard else 'n/a', '',
          *_data_efficiency_md(a.get('data_efficiency', {})),
          *_figures_md(figs),
          *_replay_md(folder),
          *_stages_md(read_json(folder / 'manifest.json')),
          *_timeline_md(folder, out, profile),
          *_bags_md(folder),
          *_configuration_md(profile)]
    path = out / 'report.md'
    atomic_write(path, lambda f: f.write('\n'.join(md)), mode='w')
    return path


def _intro_md(folder: Path, profile, rows: list[dict], a: dict) -> list[str]:
    """The title, the run's size, the scope, and the sections that judge the paper: the
    findings (Section 6.3), prediction before training and faithful EM (eqs. 5/6)."""
    return [f'# Campaign report: profile `{profile.name}`', '',
            f'Campaign folder `{folder}`; seed {profile.seed}; data set of '
            f'{profile.dataset.size} demonstrations; {len(rows)} generative models; policy seeds '
            f'{list(profile.policies.seeds)}; {profile.em.iterations} EM iterations of '
            f"{profile.em.batch_size} episodes. Every number below comes from this run's files "
            '(models/, metrics/, policies/).', '',
            '## Scope', '', SCOPE,
            '## Findings compared with the paper', '', _verdict_table(a), '',
            *_sensitivity_md(a),
            '## Prediction before training (leave one model out)', '', _prediction_md(a), '',
            '## Faithful EM (eqs. 5/6 as written) vs the tuned defaults', '', _faithful_md(a),
            '']


def _correlation_tables_md(out: Path, a: dict) -> list[str]:
    """Tables 3 (beta-VAE) and 4 (InfoGAN): writes each family's CSV, returns its markdown."""
    corr_md = []
    for fam, table in a.get('family_tables', {}).items():
        cols = [c for c in table[0] if c != 'row']
        _csv(out / f'table_{"3" if fam == "vae" else "4"}_{fam}_correlation.csv', table,
             ['row'] + cols)
        corr_md.append(f'**{fam}** (Table {"3" if fam == "vae" else "4"})\n\n' +
                       _table(table, ['row'] + cols))
    return corr_md


def _measures_md(rows: list[dict]) -> list[str]:
    """Table 5 (L3, Section 5.2.2) and every model's measures and labels."""
    return ['## Table 5: latent local linearity', '',
            'L3 is the mean over anchors of the test MSE of the affine fits over (x, y, yaw) '
            "(m² and rad² mixed, as the paper's table says MSE); `l3_rmse_x1000` is the authors'"
            ' code convention, 1000·sqrt(MSE).', '', _table(rows, TABLE5_COLUMNS), '',
            '## All measures and labels', '',
            'label = maximum over iterations of the seed-averaged learning curve (the mean batch '
            'reward of pi per iteration); label_max_over_seeds = maximum over seeds of each '
            "seed's maximum (sensitivity); episodes_to_target on the seed-averaged curve.", '',
            _table(rows, ALL_MEASURES_COLUMNS), '']


def _data_efficiency_md(de: dict) -> list[str]:
    return ['## Data efficiency: latent EM vs the trajectory-space baseline', '',
            _table([de], list(de)) if de else 'n/a', '']


def _figures_md(figs: dict[str, str]) -> list[str]:
    """Figures 3-5 first, then the others in the order they were drawn."""
    extra_figs = [f'![{k}]({v})' for k, v in figs.items()
                  if k not in ('figure3', 'figure4', 'figure5')]
    return ['## Figures', '',
            f'![Figure 3]({figs["figure3"]})', '', f'![Figure 4]({figs["figure4"]})', '',
            f'![Figure 5]({figs["figure5"]})', '', *extra_figs, '']


def _replay_md(folder: Path) -> list[str]:
    """The offline replay's verdict per evaluation and learning curve (report/replay.json)."""
    replay_path = folder / 'report' / 'replay.json'
    replay = read_json(replay_path) if replay_path.is_file() else {'evaluations': [],
                                                                    'curves': []}
    replay_rows = ([{'what': f'evaluation {r["model_id"]}', 'bag': r.get('bag', ''),
                     'status': r['status']} for r in replay['evaluations']] +
                   [{'what': f'learning curve {r["run_id"]}', 'bag': '',
                     'status': r['status']} for r in replay['curves']])
    return ['## Offline replay of the bags', '',
            'Every measure recomputed from the recorded evaluation samples and every learning '
            'curve rebuilt from the recorded episodes (`replay_bags`), compared with the online '
            'results.', '',
            _table(replay_rows, ['what', 'bag', 'status']) if replay_rows else 'no bags', '']


def _configuration_md(profile) -> list[str]:
    """The resolved configuration the campaign ran with (manifest.json 'config')."""
    return ['## Configuration', '',
            "The resolved profile (latent_campaign.profiles; the campaign folder's "
            '`config.yaml` reproduces it with `campaign --config`):', '',
            '```yaml', profile.to_yaml().rstrip(), '```', '']


def _stages_md(manifest: dict) -> list[str]:
    """Each stage's status and wall time from the manifest (this one is being written)."""
    from latent_campaign.stages import STAGES
    stage_rows = [{'stage': s, 'status': ('writing this report' if s == 'report' else
                                          manifest['stages'][s]['status']),
                   'seconds': manifest['stages'][s].get('seconds', math.nan)}
                  for s in STAGES if s in manifest['stages']]
    return ['## Stages', '', _table(stage_rows, ['stage', 'status', 'seconds']), '']


def _timeline_md(folder: Path, out: Path, profile) -> list[str]:
    """report/timeline.png and timeline.csv of this run of the campaign (logs/jobs.jsonl,
    latent_campaign.timeline): one bar per job on its worker."""
    from latent_campaign.timeline import write_timeline
    files = write_timeline(folder, out, f'campaign timeline: profile {profile.name}')
    if files is None:
        return ['## Timeline', '', 'no timeline record (logs/jobs.jsonl) in this campaign', '']
    return ['## Timeline', '',
            'Where the time of the last run of the campaign that ran jobs went: one bar per job '
            'on its worker '
            '(light grey: start-up or graph bring-up; colour: compute, by stage; dark grey: '
            "tear-down or finish), the stages' spans above (each from its first job's start "
            'to when the campaign had all its results; they overlap). Per job in '
            "[timeline.csv](timeline.csv) (seconds from the run's start; `cpu_s`: the CPU "
            "seconds of the job's processes).", '',
            '![timeline](timeline.png)', '']


def _bags_md(folder: Path) -> list[str]:
    """Every bag's message count, size, splits and topics (the last section)."""
    from latent_policy_common.bags import bag_summary
    bags = []
    for b in sorted((folder / 'bags').glob('*')):
        try:
            s = bag_summary(b)
            bags.append({'bag': b.name, 'messages': s['message_count'],
                         'MB': s['bytes'] / 1e6, 'splits': s['splits'],
                         'topics': ', '.join(f'{k} ({v["count"]})'
                                             for k, v in s['topics'].items())})
        except FileNotFoundError:
            bags.append({'bag': b.name, 'messages': 0, 'MB': 0.0, 'splits': 0,
                         'topics': 'no closed split'})
    return ['## Bags', '', _table(bags, ['bag', 'messages', 'MB', 'splits', 'topics'])
            if bags else 'none', '']


# --- rereading a committed study ----------------------------------------------------------------
def study_analysis_path(study: Path) -> Path:
    """analysis.json of a study: metrics/analysis.json of a campaign folder, or analysis.json
    at the top of a committed results folder (results/study)."""
    for p in (study / 'metrics' / 'analysis.json', study / 'analysis.json'):
        if p.is_file():
            return p
    raise FileNotFoundError(f'{study} has neither metrics/analysis.json (a campaign folder) nor '
                            'analysis.json (a committed results folder)')


def reread(study: Path, output: Path) -> Path:
    """The findings with their power, the sensitivity readings, Table 6 and the prediction
    recomputed from a study's analysis.json alone (its model rows and data-efficiency
    numbers): ``output``/findings_power.md with findings_power.csv and sensitivity.csv."""
    from evaluator.correlation import NEAR_ZERO_SPREAD
    src = study_analysis_path(study)
    a = read_json(src)
    new = analysis_from_rows(a['models'], a.get('data_efficiency', {}))
    output.mkdir(parents=True, exist_ok=True)
    _csv(output / 'findings_power.csv', new['findings'], FINDINGS_COLUMNS)
    _csv(output / 'sensitivity.csv', new['sensitivity'], SENSITIVITY_COLUMNS)
    ard = new.get('ard_table', [])
    counts = {v: sum(r['verdict'] == v for r in new['findings'])
              for v in ('agrees', 'same sign but not significant', 'disagrees',
                        'underpowered')}
    md = ['# Findings read with their power', '',
          f'Recomputed by `reread_findings` from `{src}` alone (its {len(a["models"])} model '
          'rows: measures, labels, per-seed maxima; and its data-efficiency numbers), with the '
          'analysis code of this checkout: the findings with their power (Fisher z), the '
          'sensitivity readings, Table 6 with measures of near-zero spread (IQR < '
          f'{NEAR_ZERO_SPREAD:.0%} of the range) left out of ARD, a rank finding agreeing only '
          "where its R is significant, and the registered predictor.  The figures, the "
          "faithful-EM comparison and the replay stay as the study's report.md has them (they "
          'need the run folders, which are not committed).', '',
          'Verdicts: ' + ', '.join(f'{n} {v}' for v, n in counts.items() if n) + '.', '',
          _verdict_table(new), '', *_sensitivity_md(new),
          '## Table 6: ARD lambda (lower = more relevant)', '', _SPREAD_NOTE, '',
          _table(ard, TABLE6_COLUMNS) if ard else 'n/a', '',
          '## Prediction before training (leave one model out)', '', _prediction_md(new), '']
    path = output / 'findings_power.md'
    atomic_write(path, lambda f: f.write('\n'.join(md)), mode='w')
    return path


def reread_main(argv=None) -> int:
    import argparse
    import sys
    ap = argparse.ArgumentParser(description="Recompute a finished study's findings with their "
                                             'power, the sensitivity readings and the '
                                             'prediction from its analysis.json alone.')
    ap.add_argument('study', help='campaign folder (metrics/analysis.json) or committed '
                                  'results folder (analysis.json at its top)')
    ap.add_argument('--output', help='folder for findings_power.md and its CSVs (default: the '
                                     'study folder)')
    args = ap.parse_args(argv)
    try:
        path = reread(Path(args.study), Path(args.output or args.study))
    except (FileNotFoundError, KeyError, ValueError) as e:
        print(f'reread_findings: {e}', file=sys.stderr)
        return 2
    print(f'[reread_findings] wrote {path}')
    return 0
