"""Benchmarks of generative_models: prints its figures.

1. generation throughput of TrajectoryModel.generate for 10^5 latents on the CPU;
2. seconds per training epoch on 15750 demonstrations for each family, and the projected wall
   time of the paper profile (9 VAEs x 10000 epochs + 9 InfoGANs x 1000 epochs);
3. quality: reconstruction error of a beta-VAE after a short (quick-profile) training.

Without --dataset a synthetic data set of the right shape is used (generative_models.synthetic).

    PYTHONPATH=ros2_ws/src/latent_policy_common:ros2_ws/src/generative_models \\
        .venv/bin/python bench/bench_generative.py [--dataset DIR] [--threads 1]
"""
from __future__ import annotations

import argparse
from pathlib import Path
import tempfile
import time

import numpy as np
import torch

from generative_models import grid, training
from generative_models.infogan import MinMaxScaler
from generative_models.model import TrajectoryModel, build_module
from generative_models.registry import load_model
from generative_models.synthetic import make_synthetic_dataset
from latent_policy_common.dataset import load_dataset

PAPER_DEMOS = 15750


def _untrained_model(family: str, latent_dim: int, traj: np.ndarray) -> TrajectoryModel:
    torch.manual_seed(0)
    spec = {'model_id': f'bench_{family}', 'family': family, 'latent_dim': latent_dim,
            'scaler': MinMaxScaler.fit(traj).to_dict() if family == 'infogan' else None}
    return TrajectoryModel(build_module(family, latent_dim), spec, 'cpu')


def bench_throughput(traj: np.ndarray, n: int, repeats: int) -> None:
    print(f'\n== generation throughput, {n} latents, CPU, {torch.get_num_threads()} thread(s)')
    for family in ('vae', 'infogan'):
        m = _untrained_model(family, 3, traj)
        z = m.sample_prior(n, seed=0)
        m.generate(z[:1000])  # warm-up
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = m.generate(z)
            best = min(best, time.perf_counter() - t0)
        assert out.shape == (n, 7, 79)
        print(f'{family:8s} Na=3: {best:.3f} s for {n} -> {n / best:,.0f} trajectories/s '
              '(best of %d; generator cost does not depend on training)' % repeats)


def bench_epochs(ds, epochs: int, work: Path) -> None:
    n = len(ds)
    print(f'\n== seconds per training epoch, {n} demonstrations, batch 256, CPU, '
          f'{torch.get_num_threads()} thread(s)')
    per_epoch = {}
    for family, spec in (('vae', grid.get_spec('VAE5')), ('infogan', grid.get_spec('GAN5'))):
        cfg = grid.profile_config('paper', family).replace(epochs=epochs, checkpoint_every=1000)
        rows: list[dict] = []
        training.train(spec, ds, work / f'epochs_{family}', cfg, seed=0, device='cpu',
                       callback=lambda e, r: rows.append(r))
        secs = [r['seconds'] for r in rows[1:]] or [rows[0]['seconds']]  # skip warm-up epoch
        per_epoch[family] = float(np.median(secs))
        print(f'{family:8s} Na=3: {per_epoch[family]:.3f} s/epoch (median of {len(secs)})')
    scale = PAPER_DEMOS / n
    vae_h = 9 * 10000 * per_epoch['vae'] * scale / 3600
    gan_h = 9 * 1000 * per_epoch['infogan'] * scale / 3600
    print(f'projected paper profile on this CPU ({PAPER_DEMOS} demos): 9 VAEs x 10000 epochs '
          f'= {vae_h:.1f} h, 9 InfoGANs x 1000 epochs = {gan_h:.1f} h, total '
          f'{vae_h + gan_h:.1f} h (sequential)')


def bench_quality(n: int, epochs: int, work: Path) -> None:
    train_ds = make_synthetic_dataset(n, seed=10)
    held_out = make_synthetic_dataset(1000, seed=11).trajectories
    spec = grid.get_spec('VAE5')
    cfg = grid.profile_config('quick', 'vae').replace(epochs=epochs)
    print(f'\n== quality: {spec.model_id} (Na={spec.latent_dim}, KL threshold '
          f'{spec.kl_threshold}) after {epochs} quick-profile epochs on {n} synthetic demos')
    t0 = time.perf_counter()
    rec = training.train(spec, train_ds, work / 'quality', cfg, seed=0, device='cpu')
    wall = time.perf_counter() - t0
    m = load_model(work / 'quality')
    for name, x in (('train', train_ds.trajectories), ('held-out', held_out)):
        mse = float(np.mean((m.reconstruct(x) - x) ** 2))
        print(f'{name:8s}: reconstruction MSE {mse:.3e} (rad/s)^2, RMSE {np.sqrt(mse):.4f} rad/s, '
              f'{mse / x.var():.3f} of the data variance {x.var():.3e}')
    fl = rec['final_losses']
    print(f'final beta {rec["beta"]:.3e} (frozen at epoch {rec["beta_frozen_epoch"]}), '
          f'KL {fl["kl"]:.3f}, training recon {fl["recon"]:.3e}; {wall:.1f} s wall')


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--dataset', help='demonstration data set folder (default: synthetic)')
    p.add_argument('--threads', type=int, default=1, help='torch threads (default 1)')
    p.add_argument('--throughput-n', type=int, default=100_000)
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--epochs', type=int, default=3, help='epochs timed per family')
    p.add_argument('--quality-n', type=int, default=2000)
    p.add_argument('--quality-epochs', type=int, default=150)
    p.add_argument('--skip', nargs='*', default=(), choices=('throughput', 'epochs', 'quality'))
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.dataset:
        ds = load_dataset(args.dataset)
        print(f'data set {args.dataset}: {len(ds)} demonstrations')
    else:
        ds = make_synthetic_dataset(PAPER_DEMOS, seed=1)
        print(f'synthetic data set: {len(ds)} demonstrations (shape {ds.trajectories.shape})')
    with tempfile.TemporaryDirectory(prefix='bench_generative_') as tmp:
        work = Path(tmp)
        if 'throughput' not in args.skip:
            bench_throughput(ds.trajectories, args.throughput_n, args.repeats)
        if 'epochs' not in args.skip:
            bench_epochs(ds, args.epochs, work)
        if 'quality' not in args.skip:
            bench_quality(args.quality_n, args.quality_epochs, work)


if __name__ == '__main__':
    main()
