"""Analysis (stage 6) and the study report (stage 7): tables shaped like the paper's, figures,
and finding-by-finding agreement with the paper, all computed from the campaign's own files."""
from __future__ import annotations

import argparse
import csv
import dataclasses
import math
from pathlib import Path
import sys
from typing import Any

import numpy as np

from evaluator.correlation import NEAR_ZERO_SPREAD, ard_table, family_tables
from latent_campaign import findings
from latent_campaign.findings import FINDINGS, cell
from latent_campaign.prediction import leave_one_out, spearman, study_analysis_path
from latent_campaign.schedule import baseline_em_config
from latent_campaign.sensitivity import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, finding_sensitivity
from latent_campaign.stages import STAGES
from latent_campaign.timeline import write_timeline
from latent_policy_common import graph_contract as gc
from latent_policy_common.bags import bag_summary
from latent_policy_common.files import atomic_write, read_json

# Two kinds of import stay in the functions that use them:
# - matplotlib ('deferred: figures'): matplotlib.use('Agg') (_figures) must run before pyplot
#   is imported, and the analysis stage and reread_findings draw nothing (matplotlib.pyplot
#   ~1.6 s of import after latent_campaign.campaign, python -c, median of 5 runs under load);
# - em_trainer.em ('deferred: torch'): torch (~3.3 s of import) only for the faithful-EM
#   comparison (em_config_changes), which reread_findings and a profile without faithful EM
#   never make.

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


LEVEL_OFF_WINDOW = 5
"""Iterations K of the level-off rule (:func:`levels_off`): 240 episodes at N = 48, a fifth
of the study's 1200-episode budget."""
LEVEL_OFF_GAIN = 0.01
"""Reward gain below which a curve counts as levelled off: about the standard error of the
difference of two 5-iteration means of a 3-seed curve at N = 48 (0.016 for rewards of std
~0.3), so a curve still rising by 0.002 per iteration (0.05 per window) is not called flat."""
LEVEL_OFF_RULE = (
    f"a model's seed-averaged learning curve has levelled off when its mean over the last "
    f'{LEVEL_OFF_WINDOW} iterations exceeds its mean over the {LEVEL_OFF_WINDOW} iterations '
    f'before by less than {LEVEL_OFF_GAIN} (mean reward); a run of fewer than '
    f'{2 * LEVEL_OFF_WINDOW} iterations is not judged')


def budget_label(episodes: np.ndarray, curve: np.ndarray, budget: int) -> float:
    """The label the run would have had with ``budget`` episodes: the maximum of ``curve``
    over the iterations whose cumulative episodes are within the budget; NaN when the run
    stopped before the budget (its last iteration ends below it) or none fits."""
    episodes = np.asarray(episodes)
    keep = episodes <= budget
    if not len(episodes) or episodes[-1] < budget or not keep.any():
        return math.nan
    return float(np.asarray(curve)[keep].max())


def curve_auc(episodes: np.ndarray, curve: np.ndarray) -> float:
    """The area under the learning curve per episode: each iteration's mean reward weighted
    by its episodes, over all episodes (the mean reward of every training episode when the
    curve is the per-iteration batch mean); NaN for an empty curve."""
    episodes = np.asarray(episodes, np.float64)
    if not len(episodes):
        return math.nan
    widths = np.diff(episodes, prepend=0.0)
    return float(np.dot(widths, np.asarray(curve, np.float64)) / episodes[-1])


def levels_off(curve, window: int = LEVEL_OFF_WINDOW,
               threshold: float = LEVEL_OFF_GAIN) -> dict[str, Any]:
    """:data:`LEVEL_OFF_RULE` applied to ``curve`` (one value per iteration): {'gain': the mean
    of the last ``window`` values minus the mean of the ``window`` before, 'levelled_off':
    gain < threshold}; both None when the curve has fewer than 2 ``window`` values."""
    c = np.asarray(curve, np.float64)
    if len(c) < 2 * window:
        return {'gain': None, 'levelled_off': None}
    gain = float(c[-window:].mean() - c[-2 * window:-window].mean())
    return {'gain': gain, 'levelled_off': bool(gain < threshold)}


def labels(runs: list[dict], target: float, budgets: tuple[int, ...] = ()) -> dict[str, Any]:
    """The label and its variants from a model's runs (one per seed): at each of ``budgets``
    (``label_at_<B>``), the area under the curve per episode (``auc``) and the level-off rule
    on the seed-averaged curve (``last_gain``, ``levelled_off``)."""
    at = {f'label_at_{b}': math.nan for b in budgets}
    if not runs:
        return {LABEL: math.nan, LABEL_MAX_OVER_SEEDS: math.nan, 'label_per_seed': [],
                'curve_per_seed': [], 'n_seeds': 0, 'episodes_to_target': -1, **at,
                'auc': math.nan, 'last_gain': None, 'levelled_off': None}
    eps, mean, _ = seed_averaged(runs)
    n = len(eps)
    flat = levels_off(mean)
    return {LABEL: float(mean.max()),
            # each seed's curve (cut to the shortest): the seed bootstrap resamples these
            'curve_per_seed': [[float(v) for v in r['mean_rewards'][:n]] for r in runs],
            LABEL_MAX_OVER_SEEDS: float(max(max(r['mean_rewards']) for r in runs)),
            'label_per_seed': [float(max(r['mean_rewards'])) for r in runs],
            'n_seeds': len(runs), 'episodes_to_target': first_crossing(eps, mean, target),
            **{f'label_at_{b}': budget_label(eps, mean, b) for b in budgets},
            'auc': curve_auc(eps, mean), 'last_gain': flat['gain'],
            'levelled_off': flat['levelled_off']}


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
                          profile.em.reward_target,
                          tuple(profile.policies.label_budgets)))
        rows.append(row)
    return rows


def _finite(rows, label):
    return [r for r in rows if all(math.isfinite(r[m]) for m in MEASURES + (label,))]


def correlation_tables(rows: list[dict], label: str = LABEL) -> dict[str, Any]:
    """Tables 3/4 (per family, with the family's extra inputs) and Table 6 for ``label``."""
    usable = _finite(rows, label)
    try:
        return {'family_tables': family_tables(usable, MEASURES, label=label,
                                               extra_measures=EXTRA),
                'ard_table': ard_table(usable, MEASURES, label=label)}
    except ValueError as e:  # too few models of a family (a custom profile)
        return {'family_tables': {}, 'ard_table': [], 'analysis_error': str(e)}


def baseline_runs(folder: Path, profile) -> dict[str, list[dict]]:
    """{baseline kind: its runs} for the profile's baseline.kinds (policies/baseline/ for
    'white', policies/baseline_<kind>_em/ for the others)."""
    return {kind: load_runs(folder, gc.run_name(gc.BASELINE_RUN, baseline_em_config(kind)))
            for kind in profile.baseline.kinds}


def _against_baseline(base: list[dict], best: dict | None, target: float,
                      latent_budget: int) -> dict[str, Any]:
    """Episodes to the target of one baseline's seed-averaged curve and the ratio to the best
    latent model's; also its best mean reward within the latent runs' budget."""
    eps, mean, _ = seed_averaged(base)
    hit = first_crossing(eps, mean, target)
    d: dict[str, Any] = dict(baseline_seeds=len(base), baseline_episodes=int(eps[-1]),
                             baseline_max_average_reward=float(mean.max()),
                             baseline_episodes_to_target=hit if hit >= 0 else None)
    if best:
        if hit >= 0:
            d['ratio'] = hit / best['episodes_to_target']
        else:  # not reaching the target in its whole run counts as needing more
            d['ratio_at_least'] = int(eps[-1]) / best['episodes_to_target']
    within = eps <= latent_budget
    d['baseline_max_within_latent_budget'] = float(mean[within].max()) if within.any() \
        else math.nan
    return d


def data_efficiency(rows: list[dict], base: list[dict] | dict[str, list[dict]],
                    profile) -> dict[str, Any]:
    """Episodes to the reward target on the seed-averaged curves: the best latent model (the
    one reaching it first) vs each trajectory-space baseline kind (which may run longer;
    ``base``: {kind: runs}, or the runs of the one 'white' baseline).  The top-level
    baseline_* fields and the ratio are the strongest baseline's (``baseline_kind``: the one
    reaching the target in the fewest episodes, else the highest best reward), so the
    data-efficiency finding is judged against it; ``baselines`` has every kind's."""
    target = profile.em.reward_target
    kinds = base if isinstance(base, dict) else {'white': base}
    reached = [r for r in rows if r['episodes_to_target'] >= 0]
    best = min(reached, key=lambda r: r['episodes_to_target']) if reached else None
    budget = profile.em.iterations * profile.em.batch_size
    de: dict[str, Any] = {'reward_target': target,
                          'latent_budget': budget,
                          'best_latent_model': best['model_id'] if best else None,
                          'best_latent_episodes_to_target':
                              best['episodes_to_target'] if best else None}
    each = {k: _against_baseline(runs, best, target, budget) for k, runs in kinds.items()
            if runs}
    if each:
        def strength(k: str):
            hit = each[k]['baseline_episodes_to_target']
            return (hit is None, hit or 0, -each[k]['baseline_max_average_reward'])
        strongest = min(each, key=strength)
        de.update({k: v for k, v in each[strongest].items()
                   if k != 'baseline_max_within_latent_budget'})
        de['baseline_kind'] = strongest
        de['baselines'] = [{'kind': k, **v} for k, v in each.items()]
    return de


def em_config_changes(name: str, batch_size: int) -> str:
    """What a named EM configuration changes from the tuned defaults, from
    em_trainer.em.em_config_overrides itself: 'field tuned -> this; ...' and the M-step's Adam
    steps per iteration once its buffer is full."""
    from em_trainer.em import EMConfig, em_config_overrides, m_step_updates  # deferred: torch
    tuned = EMConfig(batch_size=batch_size, **em_config_overrides('', batch_size))
    this = dataclasses.replace(tuned, **em_config_overrides(name, batch_size))
    a, b = tuned.to_dict(), this.to_dict()
    parts = [f'{k} {a[k]} -> {b[k]}' for k in a if a[k] != b[k]]
    return '; '.join(parts + [f'M-step updates {m_step_updates(tuned)} -> '
                              f'{m_step_updates(this)}'])


def faithful_comparison(folder: Path, profile, rows: list[dict],
                        em_config: str = gc.EM_CONFIG_PAPER) -> dict[str, Any] | None:
    """EM in a named configuration (em_config 'paper': eqs. (5)/(6) as written, or one of its
    changes alone) against the tuned defaults: the model ranking (Spearman over the labels)
    and the sign of every correlation finding."""
    if not profile.faithful_em.seeds:
        return None
    faithful = model_rows(folder, profile, em_config)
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
    return {'em_config': em_config,
            'changes': em_config_changes(em_config, profile.em.batch_size),
            'seeds': seeds, 'n_models': len(both),
            'best_label': max(f[LABEL] for _, f in both),
            'mean_label': float(np.mean([f[LABEL] for _, f in both])),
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
    kinds = baseline_runs(folder, profile)
    out['baseline'] = kinds.get('white', [])
    out['baselines'] = {k: runs for k, runs in kinds.items() if k != 'white'}
    out['data_efficiency'] = data_efficiency(rows, kinds, profile)
    out.update(analysis_from_rows(rows, out['data_efficiency']))
    out['curves'] = curve_summary(rows, profile)
    comparisons = [faithful_comparison(folder, profile, rows, c)
                   for c in profile.faithful_em.configs]
    out['faithful_em'] = comparisons[0] if comparisons else None
    out['faithful_em_configs'] = [c for c in comparisons[1:] if c]
    return out


BEST_MODELS = 3
"""The models whose curves the level-off rule is reported for first (the highest labels)."""


def curve_summary(rows: list[dict], profile) -> dict[str, Any]:
    """The labels' budget dependence: the level-off rule, whether the best models' curves
    levelled off, and how many of all did."""
    judged = [r for r in rows if r.get('levelled_off') is not None]
    best = sorted((r for r in rows if math.isfinite(r[LABEL])), key=lambda r: r[LABEL],
                  reverse=True)[:BEST_MODELS]
    return {'rule': LEVEL_OFF_RULE, 'budget': profile.em.iterations * profile.em.batch_size,
            'label_budgets': list(profile.policies.label_budgets),
            'best_models': [{'model_id': r['model_id'], LABEL: r[LABEL],
                             'last_gain': r.get('last_gain'),
                             'levelled_off': r.get('levelled_off')} for r in best],
            'best_levelled_off': bool(best) and all(r.get('levelled_off') for r in best),
            'levelled_off': sum(bool(r.get('levelled_off')) for r in judged),
            'judged': len(judged)}


def analysis_from_rows(rows: list[dict], de: dict[str, Any]) -> dict[str, Any]:
    """Everything of the analysis that follows from the model rows (and the data-efficiency
    numbers) alone: Tables 3, 4 and 6, the findings with their power, the expected agreement,
    the sensitivity readings and the prediction.  ``reread_findings`` reruns it on a committed
    analysis.json, whose run folders are not committed."""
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
    import matplotlib.pyplot as plt  # deferred: figures (module top)
    fig.tight_layout()
    fig.savefig(out / name, dpi=dpi)
    plt.close(fig)
    return name


def _figures(folder: Path, out: Path, a: dict) -> dict[str, str]:
    """Every figure of the report, drawn in this order; returns {key: file name}."""
    import matplotlib  # deferred: figures (module top)
    matplotlib.use('Agg')
    rows = a['models']
    bases = {k: runs for k, runs in {'white': a.get('baseline', []),
                                     **(a.get('baselines') or {})}.items() if runs}
    figs = {'figure3': _figure3_learning_curves(folder, out, a, rows, bases),
            'figure4': _figure4_dip_dir(out, rows),
            'figure5': _figure5_precision_recall(out, rows)}
    if bases:
        figs['baseline'] = _figure_baseline(folder, out, a, rows, bases)
    training = _figure_training_curves(folder, out, rows)
    if training is not None:
        figs['training'] = training
    return figs


def _baseline_name(kind: str) -> str:
    """A baseline kind's legend ('white' keeps v1's 'trajectory-space baseline')."""
    return 'trajectory-space baseline' if kind == 'white' else f'{kind} trajectory baseline'


_BASELINE_STYLES = ('--', ':', '-.')


def _figure3_learning_curves(folder: Path, out: Path, a: dict, rows: list[dict],
                             bases: dict[str, list[dict]]) -> str:
    """Figure 3: mean reward vs episodes per family (mean and std over seeds), with each
    trajectory-space baseline kind over the latent runs' budget."""
    import matplotlib.pyplot as plt  # deferred: figures (module top)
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
        # the baselines over the latent runs' budget (their whole runs: figure_baseline)
        for (kind, base), ls in zip(bases.items(), _BASELINE_STYLES * len(bases)):
            eps, m, _ = seed_averaged(base)
            keep = eps <= a['data_efficiency'].get('latent_budget', eps[-1])
            ax.plot(eps[keep], m[keep], 'k' + ls, label=_baseline_name(kind))
        ax.set_title(f'{fam}: mean reward vs episodes (mean and std over seeds)')
        ax.set_xlabel('episodes')
        ax.set_ylabel('mean reward')
        ax.legend(fontsize=7, ncol=2)
    return _save(fig, out, 'figure3_learning_curves.png', dpi=110)


def _figure4_dip_dir(out: Path, rows: list[dict]) -> str:
    """DiP and DiR (Section 5.2.1) per model."""
    import matplotlib.pyplot as plt  # deferred: figures (module top)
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
    import matplotlib.pyplot as plt  # deferred: figures (module top)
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
                     bases: dict[str, list[dict]]) -> str:
    """Data efficiency: each baseline's whole run against the best latent model's curve."""
    import matplotlib.pyplot as plt  # deferred: figures (module top)
    fig, ax = plt.subplots(figsize=(6, 4))
    for (kind, base), ls in zip(bases.items(), ('-',) + _BASELINE_STYLES * len(bases)):
        eps, m, sd = seed_averaged(base)
        ax.plot(eps, m, 'k' + ls, label=f'{_baseline_name(kind)} ({len(base)} seeds)')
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
    import matplotlib.pyplot as plt  # deferred: figures (module top)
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
    configs = [fe] + [c for c in a.get('faithful_em_configs') or [] if 'error' not in c]
    text = (f"EM with eqs. (5)/(6) as written (KL weight 1, raw advantage A = r - V(z), no "
            f"hard trust region, M-step on the current batch) on seed(s) {fe['seeds']}, "
            'against the tuned defaults that produced the labels above (kl_coef 0.5, '
            'standardised advantages, 1-nat trust region, 512-scene M-step buffer, tuned on '
            'grid models).\n\n')
    if fe.get('em_config', 'paper') != 'paper' or len(configs) > 1:
        text = (f"EM in named configurations on seed(s) {fe['seeds']} against the tuned "
                "defaults that produced the labels above, one change at a time "
                "(em_trainer.em.em_config_overrides; 'paper' is eqs. (5)/(6) as written with "
                "the default 12 M-step epochs, i.e. fewer M-step updates as well).\n\n" +
                _table([{**c, 'sign_survives': sum(bool(f['sign_survives'])
                                                   for f in c['findings']),
                         'of': len(c['findings'])} for c in configs],
                       ['em_config', 'changes', 'best_label', 'mean_label',
                        'spearman_same_seeds', 'spearman_same_seeds_p', 'sign_survives', 'of'],
                       ['em_config', 'changes from the tuned defaults', 'best label',
                        'mean label', 'Spearman vs tuned (same seeds)', 'p',
                        'finding signs kept', 'of']) + '\n\n')
    return text + '\n\n'.join(_faithful_detail_md(c, len(configs) > 1) for c in configs)


def _faithful_detail_md(fe: dict, titled: bool) -> str:
    """One configuration's ranking and finding signs against the tuned labels."""
    return ((f"**{fe.get('em_config', 'paper')}**\n\n" if titled else '') +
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
    if a.get('curves'):
        _csv(out / 'labels_at_budgets.csv', rows, _budget_columns(a['curves']))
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
          *_curves_md(a, rows),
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
    top = {k: v for k, v in de.items() if k != 'baselines'}
    each = de.get('baselines') or []
    return ['## Data efficiency: latent EM vs the trajectory-space baseline', '',
            _table([top], list(top)) if de else 'n/a', '',
            *(['Every baseline kind (em_trainer.baseline: white, the 553 velocities; rbf<K>, '
               'K radial-basis weights per joint), each with the same episode budget; the row '
               'above is the strongest (fewest episodes to the target, else the highest best '
               'reward), which the finding is judged against.', '',
               _table(each, ['kind', 'baseline_seeds', 'baseline_episodes',
                             'baseline_max_average_reward',
                             'baseline_max_within_latent_budget',
                             'baseline_episodes_to_target', 'ratio', 'ratio_at_least']), '']
              if len(each) > 1 else [])]


def _curves_md(a: dict, rows: list[dict]) -> list[str]:
    """The labels at fixed budgets, the area under the curve and the level-off rule."""
    cs = a.get('curves')
    if not cs:
        return []
    best = ', '.join(f"{b['model_id']} ({_fmt(b['last_gain'])}"
                     f"{', levelled off' if b['levelled_off'] else ''})"
                     for b in cs['best_models'])
    verdict = ('have levelled off' if cs['best_levelled_off'] else
               'have not all levelled off: the labels are budget-limited')
    return ['## Labels at fixed budgets and the level-off rule', '',
            f"The label at a budget is the maximum of the seed-averaged curve over the "
            f"iterations within that many episodes (n/a: the run is shorter); auc is the area "
            f"under the seed-averaged curve per episode (the mean reward of all "
            f"{cs['budget']} training episodes).  Rule: {cs['rule']}.  The best models' "
            f"curves (gain over the last window: {best}) {verdict}; "
            f"{cs['levelled_off']} of {cs['judged']} curves have.", '',
            _table(rows, _budget_columns(cs)), '']


def _budget_columns(cs: dict) -> list[str]:
    return ['model_id', LABEL, *(f'label_at_{b}' for b in cs['label_budgets']), 'auc',
            'last_gain', 'levelled_off']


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
    stage_rows = [{'stage': s, 'status': ('writing this report' if s == 'report' else
                                          manifest['stages'][s]['status']),
                   'seconds': manifest['stages'][s].get('seconds', math.nan)}
                  for s in STAGES if s in manifest['stages']]
    return ['## Stages', '', _table(stage_rows, ['stage', 'status', 'seconds']), '']


def _timeline_md(folder: Path, out: Path, profile) -> list[str]:
    """report/timeline.png and timeline.csv of this run of the campaign (logs/jobs.jsonl,
    latent_campaign.timeline): one bar per job on its worker."""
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
def reread(study: Path, output: Path) -> Path:
    """The findings with their power, the sensitivity readings, Table 6 and the prediction
    recomputed from a study's analysis.json alone (its model rows and data-efficiency
    numbers): ``output``/findings_power.md with findings_power.csv and sensitivity.csv."""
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
