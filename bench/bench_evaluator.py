#!/usr/bin/env python3
"""Benchmarks of the evaluator core; prints its figures.

- precision/recall at 15000 x 15000 x 553 float32: blocked exact implementation against the
  naive full-matrix float64 one (size --naive-size) in the same run; wall time, tracemalloc peak;
- DiP/DiR at the paper's settings for N_alpha = 6, excluding execution (analytic end states);
- L3 at the paper's settings, excluding execution.

Run (after `source scripts/env.sh`):
    python bench/bench_evaluator.py [--pr-size 15000] [--naive-size 15000]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import time
import tracemalloc


def _args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--pr-size', type=int, default=15000, help='samples per set (paper: 15000)')
    p.add_argument('--naive-size', type=int, default=None,
                   help='samples per set of the naive run (default: --pr-size; 0 skips it; '
                        'needs ~3 x 8 N^2 bytes)')
    p.add_argument('--threads', type=int, default=2, help='BLAS threads')
    p.add_argument('--skip-pr', action='store_true', help='only DiP/DiR and L3')
    return p.parse_args()


def _timed(fn):
    tracemalloc.start()
    tracemalloc.reset_peak()
    t0 = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, wall, peak / 2 ** 20


def _trajectory_sets(n: int, seed: int):
    """Two sets of 553-d trajectories on a curved 6-d manifold (a fixed random tanh map)."""
    import numpy as np
    rng = np.random.default_rng(seed)
    w1 = rng.standard_normal((6, 64))
    w2 = rng.standard_normal((64, 553)) * 0.1
    real = np.tanh(rng.standard_normal((n, 6)) @ w1) @ w2
    gen = np.tanh((rng.standard_normal((n, 6)) * 0.9 + 0.1) @ w1) @ w2
    return real.astype(np.float32), gen.astype(np.float32)


def main() -> int:
    args = _args()
    for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ[var] = str(args.threads)
    # The analytic test generators live beside the evaluator tests.
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests' / 'evaluator'))
    from evaluator_synthetic import disentangled_end_states
    import numpy as np

    from evaluator import metrics as M
    from latent_policy_common import contracts

    print(f'numpy {np.__version__}, BLAS threads {args.threads}, cpus {os.cpu_count()}')
    if not args.skip_pr:
        n = args.pr_size
        naive_n = n if args.naive_size is None else args.naive_size
        real, gen = _trajectory_sets(max(n, naive_n), 0)
        (pr, wall, peak) = _timed(lambda: M.precision_recall(real[:n], gen[:n], k=3))
        print(f'precision/recall blocked  N={n} x {n} x 553: precision={pr[0]:.4f} '
              f'recall={pr[1]:.4f}  wall {wall:.1f} s  peak traced {peak:.0f} MiB')
        if naive_n:
            (prn, walln, peakn) = _timed(
                lambda: M.precision_recall_naive(real[:naive_n], gen[:naive_n], k=3))
            same = ' (identical)' if (naive_n == n and prn == pr) else ''
            print(f'precision/recall naive    N={naive_n} x {naive_n} x 553: '
                  f'precision={prn[0]:.4f} recall={prn[1]:.4f}  wall {walln:.1f} s  '
                  f'peak traced {peakn:.0f} MiB{same}')

    # DiP/DiR at the paper's settings, N_alpha = 6: 6 x 5 x 10 x 3 = 900 permutation tests.
    prior = contracts.PRIOR_NORMAL
    train = disentangled_end_states(contracts.sample_prior(prior, 15750, 6,
                                                           np.random.default_rng(0)))
    settings = M.EvaluationSettings(measures=('dip_dir',))
    res, wall, peak = _timed(lambda: M.evaluate_model(
        generate=None, end_states_of=disentangled_end_states, prior=prior, latent_dim=6,
        training_end_states=train, settings=settings))
    print(f'DiP/DiR paper settings Na=6 (900 tests of 400 points, 100 permutations): '
          f'compute {res.metadata["compute_s"]:.2f} s, sampling {res.metadata["sampling_s"]:.2f} '
          f's (analytic execution), peak traced {peak:.0f} MiB; DiP={res.dip:.4f} '
          f'DiR={res.dir:.3f} c_g={res.disentanglement.c_g}')

    settings = M.EvaluationSettings(measures=('l3',))
    res, wall, peak = _timed(lambda: M.evaluate_model(
        generate=None, end_states_of=disentangled_end_states, prior=prior, latent_dim=6,
        training_end_states=train, settings=settings))
    print(f'L3 paper settings Na=6 (50 anchors x 500 points): compute '
          f'{res.metadata["compute_s"]:.3f} s, sampling {res.metadata["sampling_s"]:.3f} s; '
          f'L3 MSE={res.l3_mse:.3e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
