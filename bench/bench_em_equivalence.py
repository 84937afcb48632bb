#!/usr/bin/env python3
"""Is a faster EM path statistically equivalent to the old one? (issue 24's criterion)

Both versions (named em_configs of em_trainer.em.em_config_overrides: --old 'tuned', --new
'fast') train policies on the quick profile's VAE5 and GAN5 models (real simulator, kinematic
execution, torch 1 thread) for 5 seeds each at the quick profile's EM settings (25 iterations
x 48 episodes).  For every (model, seed) the old and the new run alternate iterations in one
process, so that other load on the machine hits both alike; their compute seconds give the
episodes per second of each version.

Figures per model and version: per-seed label (the run's max batch-mean reward, the campaign's
``max_average_reward``) and AUC (the mean of the batch-mean reward over the iterations: the area
under the curve per episode); the seed-averaged label (max of the seed-averaged curve) and AUC
with 95% intervals (percentile bootstrap over the seeds, 10000 resamples, fixed seed); Welch's
t-test over the per-seed labels.  Verdict "equivalent" when, on every model, the new version's
seed-averaged label and AUC lie within the old version's 95% intervals and the test does not
reject at 0.05.

The models come from --models-dir (a campaign's models/ folder) or the cache folder
(--cache, default ~/.cache/latent-policy-bench/em-equivalence): when missing there, a
quick-profile data set (2000 demonstrations, seed 0) and the two models (150 VAE / 200 GAN
epochs, the quick training config) are trained into it first (~10 min on 2 idle cores).  Each
finished (model, seed) is kept in <cache>/pairs (keyed by the versions, models and sizes), so
an interrupted run resumes; --fresh reruns them all.

    source scripts/env.sh && nice -n 5 python bench/bench_em_equivalence.py \
        [--models VAE5 GAN5] [--seeds 0 1 2 3 4] [--old tuned] [--new fast] [--jobs 2]
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import hashlib
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

CACHE = Path(os.environ.get('EM_EQUIVALENCE_CACHE',
                            Path.home() / '.cache' / 'latent-policy-bench' / 'em-equivalence'))
BOOTSTRAP = 10000
ALPHA = 0.05


def _work_tree_guard(path: Path) -> None:
    repo = Path(__file__).resolve().parents[1]
    if path.resolve().is_relative_to(repo):
        raise SystemExit(f'the cache {path} is inside the work tree {repo}: pick one outside')


def ensure_models(cache: Path, model_ids) -> Path:
    """The models folder holding ``model_ids``: trained into ``cache`` at the quick profile's
    sizes when missing (the data set first)."""
    from latent_campaign.profiles import QUICK
    models = cache / 'models'
    missing = [m for m in model_ids if not (models / m / 'spec.json').is_file()]
    if not missing:
        return models
    _work_tree_guard(cache)
    from generative_models import training
    from generative_models.grid import get_spec
    from yumi_sim_bridge import demonstrations
    dataset = cache / 'dataset'
    if not (dataset / 'metadata.json').is_file():
        print(f'building the quick data set ({QUICK.dataset_size} demonstrations) in {dataset}',
              flush=True)
        rc = demonstrations.main(['--output', str(dataset), '--size', str(QUICK.dataset_size),
                                  '--seed', str(QUICK.seed), '--planner', QUICK.planner,
                                  '--no-progress'])
        if rc:
            raise SystemExit(f'build_demonstrations failed ({rc})')
    for m in missing:
        epochs = QUICK.vae_epochs if get_spec(m).family == 'vae' else QUICK.gan_epochs
        print(f'training {m} ({epochs} epochs, quick config) into {models}', flush=True)
        rc = training.main(['--dataset', str(dataset), '--model', m, '--output', str(models),
                            '--profile', QUICK.train_config, '--epochs', str(epochs),
                            '--seed', str(QUICK.seed), '--device', 'cpu', '--threads', '1',
                            '--no-progress'])
        if rc:
            raise SystemExit(f'train_generative_model {m} failed ({rc})')
    return models


def _parse_config(name: str):
    """'name' (an em_config) or 'name={json overrides}' (exploration)."""
    if '=' in name:
        label, js = name.split('=', 1)
        return label, '', json.loads(js)
    return name, name, {}


def run_pair(models_dir: str, model_id: str, seed: int, versions, iterations: int,
             batch: int, target: float) -> dict:
    """One seed of every version on one model, iterations alternating; per version the curve
    and the compute seconds (wall and CPU) of its iterations."""
    import torch

    from em_trainer import em
    from em_trainer.cli import make_config
    from em_trainer.local_env import LocalEnvironment
    from generative_models.registry import load_model
    from yumi_sim_bridge.simulator import YumiSim
    torch.set_num_threads(1)
    runs = {}
    for label, name, overrides in versions:
        model = load_model(model_id, models_dir)
        sim = YumiSim()
        env = LocalEnvironment(sim, model)
        cfg = make_config('latent', seed, iterations, batch, target, model.latent_dim,
                          model.prior, overrides, name)
        runs[label] = {'sim': sim, 'trainer': em.EMTrainer(env, cfg), 'wall': 0.0, 'cpu': 0.0}
    # warm-up outside the timing: the kinematic loops' first call loads their compiled code
    first = next(iter(runs.values()))['trainer']
    images, z = first.env.reset(em.evaluation_seeds(seed, 2), False)
    first.env.execute(first.env.generate(np.zeros((2, first.action_space.dim), np.float32)), z)
    try:
        for _ in range(iterations):
            for r in runs.values():
                t0, c0 = time.perf_counter(), time.process_time()
                r['trainer'].run_iteration()
                r['wall'] += time.perf_counter() - t0
                r['cpu'] += time.process_time() - c0
    finally:
        for r in runs.values():
            r['sim'].close()
    return {label: {'curve': [log.mean_reward for log in r['trainer'].logs],
                    'wall': r['wall'], 'cpu': r['cpu'],
                    'image_size': r['trainer'].config.image_size,
                    'm_epochs': r['trainer'].config.m_epochs}
            for label, r in runs.items()}


def _bootstrap(curves: np.ndarray, rng: np.random.Generator):
    """95% percentile intervals of (max of the seed-averaged curve, its mean) over seeds."""
    n = curves.shape[0]
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))
    means = curves[idx].mean(axis=1)  # (B, iterations)
    labels, aucs = means.max(axis=1), means.mean(axis=1)
    q = [100 * ALPHA / 2, 100 * (1 - ALPHA / 2)]
    return np.percentile(labels, q), np.percentile(aucs, q)


def compare(results: dict, old: str, new: str) -> tuple[bool, list[str]]:
    """Per model: the figures, the intervals, the test; (all models pass, lines)."""
    from scipy import stats
    lines, ok_all = [], True
    for model_id, per_seed in results.items():
        seeds = sorted(per_seed)
        curves = {v: np.array([per_seed[s][v]['curve'] for s in seeds]) for v in (old, new)}
        fig = {}
        for v, c in curves.items():
            avg = c.mean(axis=0)
            fig[v] = {'labels': c.max(axis=1), 'aucs': c.mean(axis=1), 'label': avg.max(),
                      'auc': avg.mean(),
                      'ci': _bootstrap(c, np.random.default_rng(0))}
        lines.append(f'\n{model_id}: {len(seeds)} seeds {seeds}')
        lines.append(f'  {"version":8s} {"per-seed labels":>40s}  {"per-seed AUCs":>40s}')
        for v in (old, new):
            lines.append(f'  {v:8s} {" ".join(f"{x:.3f}" for x in fig[v]["labels"]):>40s}  '
                         f'{" ".join(f"{x:.3f}" for x in fig[v]["aucs"]):>40s}')
        for v in (old, new):
            (l_lo, l_hi), (a_lo, a_hi) = fig[v]['ci']
            lines.append(f'  {v:8s} seed-averaged label {fig[v]["label"]:.3f} '
                         f'[95% {l_lo:.3f}, {l_hi:.3f}]  AUC {fig[v]["auc"]:.3f} '
                         f'[95% {a_lo:.3f}, {a_hi:.3f}]')
        (l_lo, l_hi), (a_lo, a_hi) = fig[old]['ci']
        label_in = l_lo <= fig[new]['label'] <= l_hi
        auc_in = a_lo <= fig[new]['auc'] <= a_hi
        test = stats.ttest_ind(fig[new]['labels'], fig[old]['labels'], equal_var=False)
        p = float(test.pvalue)
        not_rejected = not p < ALPHA  # nan (identical constant labels) does not reject
        ok = bool(label_in and auc_in and not_rejected)
        ok_all &= ok
        lines.append(f"  {new} label within {old}'s interval: {label_in}; AUC within: "
                     f'{auc_in}; Welch t-test on per-seed labels p = {p:.3f} '
                     f'({"not rejected" if not_rejected else "REJECTED"} at {ALPHA}) -> '
                     f'{"pass" if ok else "FAIL"}')
    return ok_all, lines


def main(argv=None) -> int:
    from latent_campaign.profiles import QUICK
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--models', nargs='+', default=['VAE5', 'GAN5'])
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
    ap.add_argument('--iterations', type=int, default=QUICK.em_iterations)
    ap.add_argument('--batch-size', type=int, default=QUICK.em_batch_size)
    ap.add_argument('--old', default='tuned', help='em_config of the old version')
    ap.add_argument('--new', default='fast',
                    help="em_config of the new version, or 'label={EMConfig overrides}'")
    ap.add_argument('--models-dir', help="a campaign's models/ folder (default: the cache)")
    ap.add_argument('--cache', default=str(CACHE))
    ap.add_argument('--jobs', type=int, default=2, help='processes ((model, seed) pairs)')
    ap.add_argument('--fresh', action='store_true',
                    help='rerun every (model, seed), also those the cache holds')
    ap.add_argument('--json', help='write every figure to this file')
    args = ap.parse_args(argv)
    models_dir = (Path(args.models_dir) if args.models_dir
                  else ensure_models(Path(args.cache), args.models))
    versions = [_parse_config(args.old), _parse_config(args.new)]
    old, new = versions[0][0], versions[1][0]
    load0 = os.getloadavg()
    print(f'EM equivalence: {old!r} vs {new!r}, models {args.models} from {models_dir}, seeds '
          f'{args.seeds}, {args.iterations} iterations x {args.batch_size} episodes, torch 1 '
          f'thread, {args.jobs} processes, cores {os.cpu_count()}; load average '
          f'{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} at the start', flush=True)
    t0 = time.time()
    results: dict = {m: {} for m in args.models}
    pairs = Path(args.cache) / 'pairs'  # one file per finished (model, seed): a rerun resumes
    _work_tree_guard(pairs)
    pairs.mkdir(parents=True, exist_ok=True)
    versions_key = json.dumps(versions, sort_keys=True)

    def pair_file(m: str, s: int) -> Path:
        key = f'{versions_key}|{models_dir.resolve()}|{m}|{s}|{args.iterations}|{args.batch_size}'
        return pairs / f'{m}_{s}_{hashlib.sha256(key.encode()).hexdigest()[:16]}.json'

    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {}
        for s in args.seeds:
            for m in args.models:
                if args.fresh or not pair_file(m, s).is_file():
                    futures[m, s] = pool.submit(run_pair, str(models_dir), m, s, versions,
                                                args.iterations, args.batch_size,
                                                QUICK.reward_target)
        for s in args.seeds:
            for m in args.models:
                if (m, s) in futures:
                    results[m][s] = futures[m, s].result()
                    pair_file(m, s).write_text(json.dumps(results[m][s]))
                    how = ''
                else:
                    results[m][s] = json.loads(pair_file(m, s).read_text())
                    how = ' (from an earlier run: --fresh reruns it)'
                r = results[m][s]
            print(f'  {m} seed {s}: ' + '; '.join(
                f'{v} label {max(r[v]["curve"]):.3f} AUC {np.mean(r[v]["curve"]):.3f} '
                f'{r[v]["wall"]:.0f} s' for v in (old, new))
                + f' (load {os.getloadavg()[0]:.2f}){how}', flush=True)
    ok, lines = compare(results, old, new)
    print('\n'.join(lines))
    episodes = args.iterations * args.batch_size * len(args.seeds) * len(args.models)
    speed = {}
    for v in (old, new):
        wall = sum(results[m][s][v]['wall'] for m in args.models for s in args.seeds)
        cpu = sum(results[m][s][v]['cpu'] for m in args.models for s in args.seeds)
        speed[v] = (episodes / wall, episodes / cpu)
        one = results[args.models[0]][args.seeds[0]][v]
        print(f'{v:8s}: image {one["image_size"]}, M-step {one["m_epochs"]} epochs; '
              f'{episodes} episodes in {wall:.0f} s compute ({speed[v][0]:.1f} episodes/s per '
              f'worker; {speed[v][1]:.1f} per CPU s)')
    ratio, ratio_cpu = speed[new][0] / speed[old][0], speed[new][1] / speed[old][1]
    load1 = os.getloadavg()
    print(f'speed ratio {new}/{old}: {ratio:.2f}x episodes/s wall, {ratio_cpu:.2f}x CPU '
          f'(same run, interleaved); {time.time() - t0:.0f} s in all; load average '
          f'{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f} at the end')
    print(f'verdict: {"equivalent" if ok else "not equivalent"}; speed ratio {ratio:.2f}x')
    if args.json:
        Path(args.json).write_text(json.dumps(
            {'old': old, 'new': new, 'results': results, 'equivalent': ok,
             'speed_ratio': ratio, 'speed_ratio_cpu': ratio_cpu}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
