"""The campaign's timeline: where the time went, one bar per job on its worker's lane.

ROS-free.  Reads ``logs/jobs.jsonl`` (written by the campaign as events arrive,
Campaign.record): ``campaign_start``, ``executor``, ``stage_start`` / ``stage_end``, and per
job (its Dask key ``task``, the worker's address) ``job_start`` / ``job_end`` (with the job's
CPU seconds), ``compute`` (a data set's or a training's span), the graph's ``domain`` (bring-up
starts), ``graph_up`` (its recorder subscribed: compute starts), ``graph_times`` (``t``:
tear-down starts) and ``domain_free``, and ``episodes`` (one per EM iteration).

:func:`job_rows` gives one row per job: start-up (a graph's bring-up, or a training's start-up),
compute, tear-down (or finish); :func:`write_csv` / :func:`plot` write ``timeline.csv`` /
``timeline.png``; :func:`measured_rates` turns the rows into the projection's rates
(latent_campaign.schedule).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Iterable

PHASES = ('startup', 'compute', 'teardown')
COLUMNS = ('job', 'stage', 'item', 'kind', 'worker', 'status', 'start_s', 'startup_s',
           'compute_s', 'teardown_s', 'end_s', 'wall_s', 'cpu_s', 'iterations')


def load_records(path: Path, run: str | None = None) -> list[dict]:
    """The records of one run of the campaign (default: the last one started; '*': all)."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        return []
    recs = []
    for line in lines:
        try:
            recs.append(json.loads(line))
        except ValueError:
            continue  # a line cut by a kill
    if run == '*':
        return recs
    if run is None:
        starts = [r['run'] for r in recs if r.get('ev') == 'campaign_start']
        run = starts[-1] if starts else (recs[-1].get('run') if recs else None)
    return [r for r in recs if r.get('run') == run]


def kind_of(stage: str) -> str:
    if stage.endswith('_showcase'):
        return 'showcase'
    return {'dataset': 'dataset', 'models': 'model', 'evaluation': 'evaluation'}.get(
        stage, 'policy')


def job_rows(records: Iterable[dict]) -> list[dict[str, Any]]:
    """One row per job that started: its phases in seconds from the campaign run's start, on
    lane ``worker`` (0, 1, ... in the order the workers first ran a job)."""
    recs = list(records)
    t0 = min((r['t'] for r in recs if r.get('ev') == 'campaign_start'),
             default=min((r['t'] for r in recs if 't' in r), default=0.0))
    jobs: dict[str, dict[str, Any]] = {}
    lanes: dict[str, int] = {}
    for r in recs:
        task = r.get('task')
        if not task:
            continue
        j = jobs.setdefault(task, {'iterations': 0})
        ev = r['ev']
        if ev == 'job_start':
            j['start'] = r['t']
            j['worker'] = lanes.setdefault(r.get('worker', '?'), len(lanes))
        elif ev == 'job_end':
            j['end'], j['status'], j['cpu'] = r['t'], r.get('status', ''), r.get('cpu_s')
        elif ev == 'compute':
            j['c0'], j['c1'], j['units'] = r['t0'], r['t1'], r.get('units')
        elif ev == 'domain':
            j['up0'] = r['t']
        elif ev == 'graph_up':
            j['c0'] = r['t']
        elif ev == 'graph_times':
            j['c1'] = r.get('t')
        elif ev == 'domain_free':
            j['down1'] = r['t']
        elif ev == 'episodes':
            j['iterations'] = max(j['iterations'], int(r.get('iteration', 0)))
    rows = []
    for task, j in jobs.items():
        if 'start' not in j:
            continue
        stage, item = (task.split(':') + ['', ''])[:2]
        end = j.get('end') or max(v for k, v in j.items() if k in (
            'start', 'up0', 'c0', 'c1', 'down1') and v is not None)  # still running: so far
        c0 = j.get('c0')
        c1 = j.get('c1') or (end if c0 is not None else None)
        if c0 is None:  # skipped (output there already) or stopped before its compute
            c0 = c1 = end
        c0, c1 = max(j['start'], c0), min(end, max(c0, c1))
        row = {'job': f'{stage}:{item}', 'stage': stage, 'item': item, 'kind': kind_of(stage),
               'worker': j.get('worker', 0), 'status': j.get('status', 'running'),
               'start_s': j['start'] - t0, 'startup_s': c0 - j['start'],
               'compute_s': c1 - c0, 'teardown_s': end - c1, 'end_s': end - t0,
               'wall_s': end - j['start'], 'cpu_s': j.get('cpu'),
               'iterations': j['iterations'],
               # for the rates: the graph's own bring-up and tear-down
               '_up': (c0 - j['up0']) if 'up0' in j and 'c0' in j else None,
               '_down': (j['down1'] - c1) if 'down1' in j else None,
               '_units': j.get('units')}
        rows.append(row)
    rows.sort(key=lambda r: (r['start_s'], r['job']))
    return rows


def stage_spans(records: Iterable[dict]) -> dict[str, tuple[float, float | None]]:
    recs = list(records)
    t0 = min((r['t'] for r in recs if r.get('ev') == 'campaign_start'), default=0.0)
    out: dict[str, list] = {}
    for r in recs:
        if r.get('ev') == 'stage_start':
            out[r['stage']] = [r['t'] - t0, None]
        elif r.get('ev') == 'stage_end' and r['stage'] in out:
            out[r['stage']][1] = r['t'] - t0
    return {s: (a, b) for s, (a, b) in out.items()}


def write_csv(rows: list[dict], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([f'{r[c]:.2f}' if isinstance(r[c], float) else
                        '' if r[c] is None else r[c] for c in COLUMNS])
    return path


def plot(rows: list[dict], stages: dict[str, tuple[float, float | None]], path: Path,
         title: str = '') -> Path:
    """One lane per worker (a bar per job: start-up / bring-up, compute, tear-down, the
    compute coloured by stage) and a lane of the stages' spans above them."""
    # deferred: the campaign imports this module for measured_rates (its projection), which
    # draws nothing, and matplotlib.use('Agg') must run before pyplot is imported
    # (matplotlib.pyplot: ~1.6 s of import after latent_campaign.campaign, python -c, median
    # of 5 runs under load)
    import matplotlib
    matplotlib.use('Agg')
    # deferred: with matplotlib above (pyplot only after use('Agg'))
    from matplotlib.patches import Patch
    import matplotlib.pyplot as plt

    order = [s for s in ('dataset', 'models', 'evaluation', 'policies', 'baseline',
                         'faithful_em', 'analysis', 'report') if s in stages or any(
                             r['stage'].split('_showcase')[0] == s for r in rows)]
    cmap = plt.get_cmap('tab10')
    colour = {s: cmap(i % 10) for i, s in enumerate(order)}
    lanes = sorted({r['worker'] for r in rows})
    end = max([r['end_s'] for r in rows] + [b for _, b in stages.values() if b is not None]
              + [1.0])
    fig, ax = plt.subplots(figsize=(12, 1.6 + 0.9 * (len(lanes) + 1)))
    for r in rows:
        y = r['worker']
        base = r['stage'].split('_showcase')[0]
        x = r['start_s']
        for phase, face in zip(PHASES, ('0.75', colour.get(base, '0.4'), '0.45')):
            w = r[f'{phase}_s']
            if w > 0:
                ax.barh(y, w, left=x, height=0.7, color=face, edgecolor='white', linewidth=0.4,
                        hatch='//' if r['kind'] == 'showcase' and phase == 'compute' else None)
            x += w
        if r['wall_s'] > 0.04 * end:
            ax.text(r['start_s'] + r['wall_s'] / 2, y, r['item'].replace('/', ' s'),
                    ha='center', va='center', fontsize=6, clip_on=True)
    ys = len(lanes)
    for s in order:
        if s in stages:
            a, b = stages[s]
            b = end if b is None else b
            if b - a < 0.5 and not any(r['stage'] == s for r in rows):
                continue  # a stage this profile skips
            ax.barh(ys + (order.index(s) % 2) * 0.35, b - a, left=a, height=0.3,
                    color=colour[s], alpha=0.8)
            ax.text(a, ys + (order.index(s) % 2) * 0.35, f' {s} {b - a:.0f} s', va='center',
                    fontsize=6)
    ax.set_yticks(list(lanes) + [ys + 0.17])
    ax.set_yticklabels([f'worker {w}' for w in lanes] + ['stages'])
    ax.invert_yaxis()
    ax.set_xlim(0, end * 1.01)
    ax.set_xlabel('seconds since the campaign run started')
    handles = [Patch(color='0.75', label='start-up / graph bring-up'),
               Patch(color='0.45', label='tear-down / finish')] + [
        Patch(color=colour[s], label=f'{s} compute') for s in order
        if any(r['stage'].split('_showcase')[0] == s for r in rows)] + [
        Patch(facecolor='white', edgecolor='0.3', hatch='//', label='showcase')]
    ax.legend(handles=handles, fontsize=6, ncol=5, loc='upper center',
              bbox_to_anchor=(0.5, -0.25 if len(lanes) < 3 else -0.15), frameon=False)
    ax.set_title(title or 'campaign timeline', fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_timeline(folder: Path, out: Path, title: str = '') -> dict[str, Path] | None:
    """report/timeline.csv and timeline.png of the campaign run in ``folder`` (None: no
    record, a campaign from before the timeline was recorded)."""
    path = folder / 'logs' / 'jobs.jsonl'
    runs = list(dict.fromkeys(r['run'] for r in load_records(path, '*') if 'run' in r))
    for run in reversed(runs):  # the last run that ran jobs (not one that only reported)
        recs = load_records(path, run)
        rows = job_rows(recs)
        if rows:
            break
    else:
        return None
    return {'csv': write_csv(rows, out / 'timeline.csv'),
            'png': plot(rows, stage_spans(recs), out / 'timeline.png', title)}


def _mean(xs: list[float]) -> tuple[float, float] | None:
    return (sum(xs), float(len(xs))) if xs else None


def utilisation(rows: list[dict]) -> float | None:
    """The jobs' CPU seconds over their wall seconds (None: not recorded)."""
    known = [r for r in rows if r.get('cpu_s') and r['wall_s'] > 0]
    return (sum(r['cpu_s'] for r in known) / sum(r['wall_s'] for r in known)) if known else None


def _scaled(row: dict, use: float) -> dict:
    keys = ('startup_s', 'compute_s', 'teardown_s', 'wall_s', '_up', '_down')
    return {**row, **{k: row[k] * use for k in keys if row.get(k) is not None}}


def measured_rates(records: list[dict], profile, per_core: bool = False,
                   default_use: float | None = None) -> dict[str, tuple[float, float]]:
    """The projection's rates (latent_campaign.schedule) measured in one campaign run: key ->
    (seconds, units); only jobs that finished their compute count.  ``per_core``: as if each
    worker had a core of its own (each job's phases times its CPU seconds over its wall
    seconds, at most 1; the client's stages times the jobs' mean, ``default_use`` for a record
    without CPU seconds): rates measured while other
    work shared the cores, for a machine whose cores the campaign has to itself."""
    p = profile
    rows = [r for r in job_rows(records) if r['status'] == 'done' and r['compute_s'] > 0]
    mean_use = min(1.0, utilisation(rows) or default_use or 1.0) if per_core else 1.0
    if per_core:
        rows = [_scaled(r, min(1.0, r['cpu_s'] / r['wall_s']) if r.get('cpu_s') else mean_use)
                for r in rows]
    out: dict[str, tuple[float, float]] = {}

    def put(key: str, v: tuple[float, float] | None, scale: float = 1.0) -> None:
        if v is not None and v[0] > 0 and v[1] > 0:
            out[key] = (v[0] * scale, v[1])

    start = [r['t'] for r in records if r.get('ev') == 'campaign_start']
    opened = [r['t'] for r in records if r.get('ev') == 'executor']
    if start and opened:
        put('executor_start', (opened[0] - start[0], 1.0), mean_use)
    graph = [r for r in rows if r['_up'] is not None]
    # outside its graph, plus the dispatch: a worker's next job starts after a short gap
    gaps = []
    for lane in {r['worker'] for r in rows}:
        mine = sorted((r for r in job_rows(records) if r['worker'] == lane),
                      key=lambda r: r['start_s'])
        gaps += [b['start_s'] - a['end_s'] for a, b in zip(mine, mine[1:])
                 if 0 <= b['start_s'] - a['end_s'] < 3.0]
    outside = [r['startup_s'] - r['_up'] for r in graph]
    if outside:
        put('job_overhead', (sum(outside) / len(outside) + (sum(gaps) / len(gaps) if gaps
                                                             else 0.0), 1.0))
    for kind in ('evaluation', 'policy', 'showcase'):
        mine = [r for r in graph if r['kind'] == kind]
        put(f'graph_up/{kind}', _mean([r['_up'] for r in mine]))
        put(f'graph_down/{kind}', _mean([r['_down'] for r in mine if r['_down'] is not None]))
    for r in rows:
        if r['kind'] == 'dataset':
            put('dataset_demo', (r['compute_s'], float(p.dataset.size)))
    models = [r for r in rows if r['kind'] == 'model']
    put('model_start', _mean([r['startup_s'] + r['teardown_s'] for r in models]))
    for fam, epochs in (('vae', p.models.vae_epochs), ('gan', p.models.gan_epochs)):
        spans = [r['compute_s'] for r in models if r['item'].lower().startswith(fam)]
        if spans:
            put(f'{fam}_epoch', (sum(spans), len(spans) * epochs * p.dataset.size / 1000))
    evals = [r['compute_s'] for r in rows if r['kind'] == 'evaluation']
    put(f'evaluate/{p.name}', _mean(evals))  # ('evaluation/': a whole job, before)
    for stage, method, iterations in (
            ('policies', 'latent', p.em.iterations),
            ('baseline', 'baseline', p.baseline.iterations or p.em.iterations),
            ('faithful_em', 'faithful', p.em.iterations)):
        runs = [r['compute_s'] for r in rows if r['stage'] == stage]
        if runs:
            put(f'{method}_episode/b{p.em.batch_size}',
                (sum(runs), len(runs) * iterations * p.em.batch_size))
    put('showcase', _mean([r['compute_s'] for r in rows if r['kind'] == 'showcase']))
    for s, (a, b) in stage_spans(records).items():
        if s in ('analysis', 'report') and b is not None:
            put(f'{s}/{p.name}', (b - a, 1.0), mean_use)
    return out
