"""Analysis (stage 6) and the study report (stage 7): tables shaped like the paper's, figures,
and finding-by-finding agreement with the paper, all computed from the campaign's own files."""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from latent_policy_common.files import atomic_write, read_json

MEASURES = ('dip', 'dir', 'l3_mse', 'precision', 'recall')
EXTRA = {'vae': ('beta',), 'infogan': ('info_lambda',)}


def _nan(v):
    return math.nan if v is None else float(v)


def load_runs(folder: Path, model_id: str) -> list[dict]:
    root = folder / 'policies' / model_id
    return [read_json(p) for p in sorted(root.glob('*/run.json'))] if root.is_dir() else []


def model_rows(folder: Path, profile) -> list[dict[str, Any]]:
    rows = []
    for model_id in profile.models:
        spec = read_json(folder / 'models' / model_id / 'spec.json')
        metrics = read_json(folder / 'metrics' / f'{model_id}.json')
        runs = load_runs(folder, model_id)
        losses = spec.get('final_losses', {})
        row = {'model_id': model_id, 'family': spec['family'],
               'latent_dim': int(spec['latent_dim']),
               'beta': _nan(spec.get('beta')), 'kl_threshold': _nan(spec.get('kl_threshold')),
               'kl': _nan(losses.get('kl')), 'recon': _nan(losses.get('recon')),
               'info_lambda': _nan(spec.get('info_lambda')),
               'g_loss': _nan(losses.get('g_loss')), 'i_loss': _nan(losses.get('i_loss')),
               'm_loss': _nan(losses.get('m_loss'))}
        row.update({k: _nan(metrics['measures'].get(k)) for k in
                    ('dip', 'dir', 'l3_mse', 'l3_rmse_x1000', 'precision', 'recall')})
        # The model's label: maximum average reward over the seeds (Section 6.4).
        per_seed = [r['max_average_reward'] for r in runs]
        row['label'] = max(per_seed) if per_seed else math.nan
        row['label_per_seed'] = per_seed
        reached = [r['episodes_to_target'] for r in runs if r['episodes_to_target'] >= 0]
        row['episodes_to_target'] = min(reached) if reached else -1
        rows.append(row)
    return rows


def analyse(folder: Path, profile) -> dict[str, Any]:
    from evaluator.correlation import ard_table, family_tables
    rows = model_rows(folder, profile)
    usable = [r for r in rows if all(math.isfinite(r[m]) for m in MEASURES + ('label',))]
    out: dict[str, Any] = {'models': rows, 'measures': list(MEASURES)}
    try:
        out['family_tables'] = family_tables(usable, MEASURES, extra_measures=EXTRA)
        out['ard_table'] = ard_table(usable, MEASURES)
    except ValueError as e:  # too few models of a family (a custom profile)
        out['family_tables'], out['ard_table'], out['analysis_error'] = {}, [], str(e)
    base = load_runs(folder, 'baseline')
    out['baseline'] = base
    reached_latent = [r['episodes_to_target'] for r in rows if r['episodes_to_target'] >= 0]
    reached_base = [r['episodes_to_target'] for r in base if r['episodes_to_target'] >= 0]
    budget = profile.em_iterations * profile.em_batch_size
    out['data_efficiency'] = {
        'reward_target': profile.reward_target, 'episode_budget': budget,
        'best_latent_episodes_to_target': min(reached_latent) if reached_latent else None,
        'baseline_episodes_to_target': min(reached_base) if reached_base else None,
        'baseline_max_average_reward': max((r['max_average_reward'] for r in base),
                                           default=None),
        'best_latent_max_average_reward': max((r['label'] for r in rows), default=None),
    }
    de = out['data_efficiency']
    if de['best_latent_episodes_to_target']:
        # Not reaching the target within the budget counts as needing more than the budget.
        base_eps = de['baseline_episodes_to_target'] or budget
        de['ratio_at_least' if de['baseline_episodes_to_target'] is None else 'ratio'] = (
            base_eps / de['best_latent_episodes_to_target'])
    out['findings'] = findings(out)
    return out


def _cell(tables, family, row, measure):
    try:
        return next(r for r in tables[family] if r['row'] == row)[measure]
    except (KeyError, StopIteration):
        return math.nan


def findings(a: dict[str, Any]) -> list[dict[str, Any]]:
    t, rows = a.get('family_tables', {}), a['models']
    out = []

    def add(text, paper, value, agrees):
        out.append({'finding': text, 'paper': paper, 'this_run': value,
                    'agrees': bool(agrees) if agrees is not None else None})

    for fam, paper_r in (('vae', 0.969), ('infogan', 0.948)):
        rs = {m: _cell(t, fam, 'pearson_r', m) for m in MEASURES}
        lam = {m: _cell(t, fam, 'ard_lambda', m) for m in MEASURES}
        finite = {m: v for m, v in rs.items() if math.isfinite(v)}
        best = max(finite, key=finite.get) if finite else None
        lowest = min(lam, key=lambda m: lam[m] if math.isfinite(lam[m]) else math.inf)
        add(f'{fam}: recall is the strongest predictor (largest Pearson R, smallest ARD '
            'lambda)', f'R(recall) = {paper_r}, smallest lambda',
            f'R(recall) = {rs["recall"]:.3f}; largest R: {best}; smallest lambda: {lowest}',
            best == 'recall' and lowest == 'recall' if best else None)
    r = _cell(t, 'vae', 'pearson_r', 'precision')
    add('VAE precision positively correlated', 'R = 0.776', f'R = {r:.3f}',
        r > 0 if math.isfinite(r) else None)
    r = _cell(t, 'infogan', 'pearson_r', 'precision')
    add('GAN precision negatively correlated', 'R = -0.801', f'R = {r:.3f}',
        r < 0 if math.isfinite(r) else None)
    r = _cell(t, 'infogan', 'pearson_r', 'dir')
    add('GAN DiR positively correlated', 'R = 0.781', f'R = {r:.3f}',
        r > 0 if math.isfinite(r) else None)
    ps = [_cell(t, f, 'p_value', 'l3_mse') for f in ('vae', 'infogan')]
    add('L3 not significant (p > 0.05) in either family', 'not significant',
        'p = ' + ', '.join(f'{p:.3f}' for p in ps),
        all(p > 0.05 for p in ps) if all(math.isfinite(p) for p in ps) else None)
    vae = [x['l3_mse'] for x in rows if x['family'] == 'vae']
    gan = [x['l3_mse'] for x in rows if x['family'] == 'infogan']
    if vae and gan:
        below = sum(v < min(gan) for v in vae)
        add('VAEs below GANs on L3 (all VAEs but at most one below every GAN)',
            'all but one (VAE3)', f'{below} of {len(vae)} VAEs below every GAN',
            below >= len(vae) - 1)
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


def _figures(folder: Path, out: Path, a: dict) -> dict[str, str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figs = {}
    rows = a['models']
    fams = [f for f in ('vae', 'infogan') if any(r['family'] == f for r in rows)]
    fig, axes = plt.subplots(1, max(1, len(fams)), figsize=(6 * max(1, len(fams)), 4),
                             squeeze=False)
    for ax, fam in zip(axes[0], fams):
        for r in (r for r in rows if r['family'] == fam):
            runs = load_runs(folder, r['model_id'])
            if not runs:
                continue
            curves = np.array([x['mean_rewards'] for x in runs])
            eps = np.array(runs[0]['episodes'])
            m, s = curves.mean(0), curves.std(0)
            ax.plot(eps, m, label=r['model_id'])
            ax.fill_between(eps, m - s, m + s, alpha=0.2)
        for b in a.get('baseline', [])[:1]:
            ax.plot(b['episodes'], b['mean_rewards'], 'k--', label='trajectory-space baseline')
        ax.set_title(f'{fam}: mean reward vs episodes (std over seeds)')
        ax.set_xlabel('episodes')
        ax.set_ylabel('mean reward')
        ax.legend(fontsize=7)
    fig.tight_layout()
    figs['figure3'] = 'figure3_learning_curves.png'
    fig.savefig(out / figs['figure3'], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ids = [r['model_id'] for r in rows]
    ax[0].bar(ids, [r['dip'] for r in rows])
    ax[0].set_title('DiP per model')
    ax[1].bar(ids, [r['dir'] for r in rows], color='tab:orange')
    ax[1].set_title('DiR per model')
    for x in ax:
        x.tick_params(axis='x', rotation=45)
    fig.tight_layout()
    figs['figure4'] = 'figure4_dip_dir.png'
    fig.savefig(out / figs['figure4'], dpi=110)
    plt.close(fig)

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
    fig.tight_layout()
    figs['figure5'] = 'figure5_precision_recall.png'
    fig.savefig(out / figs['figure5'], dpi=110)
    plt.close(fig)
    return figs


def write_report(folder: Path, profile) -> Path:
    from latent_policy_common.bags import bag_summary
    a = read_json(folder / 'metrics' / 'analysis.json')
    out = folder / 'report'
    out.mkdir(exist_ok=True)
    rows = a['models']
    vae = [r for r in rows if r['family'] == 'vae']
    gan = [r for r in rows if r['family'] == 'infogan']
    t1 = ['model_id', 'latent_dim', 'kl_threshold', 'beta', 'kl', 'recon']
    t2 = ['model_id', 'latent_dim', 'info_lambda', 'g_loss', 'i_loss', 'm_loss']
    t5 = ['model_id', 'family', 'l3_mse', 'l3_rmse_x1000']
    allm = ['model_id', 'family', 'latent_dim', 'dip', 'dir', 'l3_mse', 'precision', 'recall',
            'label', 'episodes_to_target']
    _csv(out / 'table1_vae.csv', vae, t1)
    _csv(out / 'table2_infogan.csv', gan, t2)
    _csv(out / 'table5_l3.csv', rows, t5)
    _csv(out / 'models.csv', rows, allm)
    corr_md = []
    for fam, table in a.get('family_tables', {}).items():
        cols = [c for c in table[0] if c != 'row']
        _csv(out / f'table_{"3" if fam == "vae" else "4"}_{fam}_correlation.csv', table,
             ['row'] + cols)
        corr_md.append(f'**{fam}** (Table {"3" if fam == "vae" else "4"})\n\n' +
                       _table(table, ['row'] + cols))
    ard = a.get('ard_table', [])
    if ard:
        _csv(out / 'table6_ard.csv', ard, ['models', 'n_models'] + list(MEASURES))
    figs = _figures(folder, out, a)
    manifest = read_json(folder / 'manifest.json')
    from latent_campaign.stages import STAGES
    stage_rows = [{'stage': s, 'status': ('writing this report' if s == 'report' else
                                          manifest['stages'][s]['status']),
                   'seconds': manifest['stages'][s].get('seconds', math.nan)}
                  for s in STAGES if s in manifest['stages']]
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
    de = a.get('data_efficiency', {})
    replay_path = folder / 'report' / 'replay.json'
    replay = read_json(replay_path) if replay_path.is_file() else {'evaluations': [],
                                                                    'curves': []}
    replay_rows = ([{'what': f'evaluation {r["model_id"]}', 'bag': r.get('bag', ''),
                     'status': r['status']} for r in replay['evaluations']] +
                   [{'what': f'learning curve {r["run_id"]}', 'bag': '',
                     'status': r['status']} for r in replay['curves']])
    md = [f'# Campaign report: profile `{profile.name}`', '',
          f'Campaign folder `{folder}`; seed {profile.seed}; data set of '
          f'{profile.dataset_size} demonstrations; {len(rows)} generative models; policy seeds '
          f'{list(profile.policy_seeds)}; {profile.em_iterations} EM iterations of '
          f"{profile.em_batch_size} episodes. Every number below comes from this run's files "
          '(models/, metrics/, policies/).', '',
          '## Findings compared with the paper', '',
          _table([{**f, 'agrees': {True: 'yes', False: 'no', None: 'n/a'}[f['agrees']]}
                  for f in a['findings']], ['finding', 'paper', 'this_run', 'agrees']), '',
          '## Table 1: beta-VAEs (last epoch)', '', _table(vae, t1), '',
          '## Table 2: InfoGANs (last epoch)', '', _table(gan, t2), '',
          '## Table 5: latent local linearity', '',
          'L3 is the mean over anchors of the test MSE of the affine fits over (x, y, yaw) '
          "(m² and rad² mixed, as the paper's table says MSE); `l3_rmse_x1000` is the authors'"
          ' code convention, 1000·sqrt(MSE).', '', _table(rows, t5), '',
          '## All measures and labels', '',
          'Label = maximum average reward during EM training, maximum over seeds.', '',
          _table(rows, allm), '',
          '## Tables 3 and 4: Pearson R, p-values and ARD lambda per family', '',
          '\n\n'.join(corr_md) or a.get('analysis_error', 'n/a'), '',
          '## Table 6: ARD lambda (lower = more relevant)', '',
          _table(ard, ['models', 'n_models'] + list(MEASURES)) if ard else 'n/a', '',
          '## Data efficiency: latent EM vs the trajectory-space baseline', '',
          _table([de], list(de)) if de else 'n/a', '',
          '## Figures', '',
          f'![Figure 3]({figs["figure3"]})', '', f'![Figure 4]({figs["figure4"]})', '',
          f'![Figure 5]({figs["figure5"]})', '',
          '## Offline replay of the bags', '',
          'Every measure recomputed from the recorded evaluation samples and every learning '
          'curve rebuilt from the recorded episodes (`replay_bags`), compared with the online '
          'results.', '',
          _table(replay_rows, ['what', 'bag', 'status']) if replay_rows else 'no bags', '',
          '## Stages', '', _table(stage_rows, ['stage', 'status', 'seconds']), '',
          '## Bags', '', _table(bags, ['bag', 'messages', 'MB', 'splits', 'topics'])
          if bags else 'none', '']
    path = out / 'report.md'
    atomic_write(path, lambda f: f.write('\n'.join(md)), mode='w')
    return path
