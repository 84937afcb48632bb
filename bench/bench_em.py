"""Benchmark: EM over latent actions vs the trajectory-space baseline.

Learning curves (mean batch reward vs episodes) of both methods on the same environment, the
same reward and the same episode budget, the episodes each needs to reach a reward target and
their ratio; plus the compute time of one iteration (N = 64) at 64x64 and 128x128 images.

Runs on the synthetic environment (em_trainer.synthetic) by default; the lead reruns it with
the real simulator and models by swapping the environment.

    PYTHONPATH=$(ls -d ros2_ws/src/*/ | tr '\\n' ':') .venv/bin/python bench/bench_em.py \
        [--iterations 60] [--seeds 0 1] [--prior uniform] [--target 0.4] [--threads 1]
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import sys
import tempfile
import time

import numpy as np
import torch

from em_trainer.baseline import trajectory_space_config
from em_trainer.em import EMConfig, EMTrainer
from em_trainer.runs import run_training
from em_trainer.synthetic import SyntheticEnvironment


def _curve_row(results, iteration):
    cells = []
    for r in results:
        cells.append(f"{r['mean_rewards'][iteration]:8.3f}" if iteration < len(r['mean_rewards'])
                     else '       -')
    return ' '.join(cells)


def _time_iteration(cfg, env_image_size, repeats=3):
    env = SyntheticEnvironment(cfg.latent_dim, cfg.prior, image_size=env_image_size)
    trainer = EMTrainer(env, cfg)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        trainer.run_iteration()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--iterations', type=int, default=60)
    ap.add_argument('--batch-size', type=int, default=64)
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    ap.add_argument('--prior', default='uniform', choices=['uniform', 'normal'])
    ap.add_argument('--latent-dim', type=int, default=3)
    ap.add_argument('--target', type=float, default=0.4)
    ap.add_argument('--baseline-std', type=float, default=0.5,
                    help='initial std (rad/s per element) of the trajectory-space Gaussians')
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--out', default=None, help='run folders (default: a temporary folder)')
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    base = EMConfig(prior=args.prior, latent_dim=args.latent_dim, iterations=args.iterations,
                    batch_size=args.batch_size, reward_target=args.target)
    print(f'# synthetic env: Na={args.latent_dim}, prior={args.prior}, N={args.batch_size}, '
          f'{args.iterations} iterations ({args.iterations * args.batch_size} episodes), '
          f'target mean reward {args.target}, torch threads {args.threads}')

    # Compute per iteration (N = 64 episodes), latent EM.
    t64 = _time_iteration(dataclasses.replace(base, batch_size=64), 64)
    t128d = _time_iteration(dataclasses.replace(base, batch_size=64), 128)
    t128 = _time_iteration(dataclasses.replace(base, batch_size=64, image_size=0), 128)
    print(f'compute per iteration (N=64, latent EM): 64x64 {t64:.2f} s; 128x128 downscaled '
          f'to 64x64 {t128d:.2f} s; 128x128 full {t128:.2f} s')

    tmp = tempfile.TemporaryDirectory(prefix='bench_em_') if args.out is None else None
    out = Path(args.out if args.out is not None else tmp.name)
    results = {'latent': [], 'trajectory_space': []}
    for seed in args.seeds:
        for method in results:
            cfg = dataclasses.replace(base, seed=seed)
            if method == 'trajectory_space':
                cfg = trajectory_space_config(cfg, init_std=args.baseline_std)
            env = SyntheticEnvironment(args.latent_dim, args.prior, image_size=64)
            t0 = time.perf_counter()
            r = run_training(env, cfg, out / f'{method}_seed{seed}')
            r['wall_s'] = time.perf_counter() - t0
            results[method].append(r)
            print(f'{method:16s} seed {seed}: max average reward {r["max_average_reward"]:.3f}, '
                  f'final {r["mean_rewards"][-1]:.3f}, episodes to target '
                  f'{r["episodes_to_target"]}, {r["wall_s"]:.0f} s', flush=True)

    runs = results['latent'] + results['trajectory_space']
    print('\n# learning curves: mean batch reward per iteration')
    header = ' '.join(f'{m[:4]}:s{s}'.rjust(8) for m in results for s in args.seeds)
    print(f'{"episodes":>8s} {header}')
    for it in range(args.iterations):
        if it % 5 == 4 or it == 0 or it == args.iterations - 1:
            print(f'{(it + 1) * args.batch_size:8d} {_curve_row(runs, it)}')

    print('\n# episodes to reach mean reward', args.target)
    budget = args.iterations * args.batch_size
    for seed_i, seed in enumerate(args.seeds):
        lat = results['latent'][seed_i]['episodes_to_target']
        bas = results['trajectory_space'][seed_i]['episodes_to_target']
        if lat < 0:
            ratio = 'n/a (latent EM did not reach the target)'
        elif bas < 0:
            ratio = f'> {budget / lat:.1f} (baseline not reached within {budget})'
        else:
            ratio = f'{bas / lat:.1f}'
        print(f'seed {seed}: latent {lat}, trajectory space {bas}, ratio {ratio}')
    print('\n# episodes to reach lower targets (first iteration with mean reward >= t; -1: never)')
    for t in (0.05, 0.1, 0.2):
        cells = []
        for method, rs in results.items():
            eps = [next((e for e, m in zip(r['episodes'], r['mean_rewards']) if m >= t), -1)
                   for r in rs]
            cells.append(f'{method} {eps}')
        print(f'target {t}: ' + '; '.join(cells))
    for method, rs in results.items():
        m = np.array([r['max_average_reward'] for r in rs])
        print(f'{method}: max average reward {m.mean():.3f} +- {m.std():.3f} over {len(rs)} seeds')
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == '__main__':
    sys.exit(main())
