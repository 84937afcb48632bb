#!/usr/bin/env python3
"""Issue 13 targets, measured side by side in one run; each prints figure, goal and ratio.

1. pr:  precision/recall N x N x 553 float32 (k = 3): the project's float32-GEMM exact path
        against prdc 0.2 (installed for the benchmark only, into a cache folder, never into
        requirements) and the naive full-matrix float64 version, with the float32 GEMM floor of
        the same size measured in the same run; the results must be identical to the naive
        ones (prdc uses a strict `<`: its figures are printed, not compared).
2. em:  the quick profile's policy run (25 iterations x 48, real simulator, kinematic
        execution, a VAE generator) with the code before the speed-ups (full render per
        scene, per-minibatch image scaling), now (em_config 'tuned') and em_config 'fast',
        back to back (--em-variants picks): split into reset and render, generation,
        execution, E-step, M-step, value update and the rest, episodes/s (wall and CPU) and
        whether reference and now have bit-identical learning curves ('fast' is checked
        statistically by bench_em_equivalence.py).
3. gen: seconds per training epoch on 15750 demonstrations per family for torch threads and
        batch sizes (measurement only: training defaults are not changed), and the projected
        sequential wall time of the paper, study and quick profiles at the profiles' batch
        size (the measured epoch time scaled by the profile's data set size).
4. kin: kinematic execution of 10^5 trajectories on 2 threads with and without the
        below-table check, flags compared with the exhaustive per-step check on a subset.

Defaults are short (`make bench`); the issue's sizes: --pr-size 15000 --gen-epochs 3.

    source scripts/env.sh && python bench/bench_performance.py [--only pr kin] [--pr-size N]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_evaluator import _timed as _traced  # noqa: E402
from bench_evaluator import _trajectory_sets  # noqa: E402
from summary import record  # noqa: E402

PRDC_DIR = Path(os.environ.get('PRDC_DIR', Path.home() / '.cache' / 'latent-policy-bench' /
                               'prdc-0.2'))
PAPER_DEMOS = 15750


def _best(fn, repeats: int):
    """(best wall s, all walls, last output)."""
    walls, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return min(walls), walls, out


def _spread(walls) -> str:
    lo, hi = min(walls), max(walls)
    return f'best {lo:.2f} s, spread {lo:.2f}-{hi:.2f} s ({len(walls)} runs)'


# --- 1. precision/recall --------------------------------------------------------------------

def _prdc():
    """prdc 0.2's compute_prdc, pip-installed (no deps: it needs numpy and scikit-learn) into
    PRDC_DIR on first use; None when it cannot be installed."""
    if not (PRDC_DIR / 'prdc').is_dir():
        cmd = [sys.executable, '-m', 'pip', 'install', '--quiet', '--no-deps', '--target',
               str(PRDC_DIR), 'prdc==0.2']
        if subprocess.run(cmd, capture_output=True).returncode != 0:
            return None
    sys.path.insert(0, str(PRDC_DIR))
    try:
        from prdc import compute_prdc
    except ImportError:
        return None
    return compute_prdc


def bench_pr(n: int, repeats: int, naive: bool, threads: int) -> None:
    from evaluator import precision_recall as PR
    real, gen = _trajectory_sets(n, 0)
    print(f'\n== precision/recall N={n} x {n} x 553 float32, k=3, {threads} BLAS threads')
    left = np.ascontiguousarray(real)
    right = np.ascontiguousarray(gen)
    gemm, gemm_walls, _ = _best(lambda: left @ right.T, repeats)
    floor = 2.0 * gemm  # the cross block plus the two symmetric self blocks (half each)
    print(f'one float32 GEMM {n}x{n}x553: {_spread(gemm_walls)}; floor of the three blocks '
          f'with symmetric self blocks: {floor:.2f} s')
    (pr, wall0, peak) = _traced(lambda: PR.precision_recall(real, gen, k=3))
    best, walls, _ = _best(lambda: PR.precision_recall(real, gen, k=3), max(1, repeats - 1))
    walls = [wall0] + walls
    best = min(walls)
    print(f'project (float32 GEMM + float64 re-check): precision={pr[0]:.4f} '
          f'recall={pr[1]:.4f}  {_spread(walls)}, peak traced {peak:.0f} MiB above the inputs; '
          f'{best / floor:.2f}x the GEMM floor')
    goal_s = 4.0 * (n / 15000) ** 2
    record(f'precision/recall wall N={n}', f'{best:.2f} s',
           f'<= {goal_s:.2f} s (4 s at 15000, scaled N^2)', goal_s / best, best <= goal_s)
    record(f'precision/recall memory N={n}', f'{peak:.0f} MiB', '<= 1024 MiB', 1024 / peak,
           peak <= 1024)
    compute_prdc = _prdc()
    if compute_prdc is None:
        print('prdc 0.2: could not be installed (pip install --target failed): not compared')
        record(f'precision/recall vs prdc N={n}', 'prdc not installable', '>= 3.5x', None,
               None)
    else:
        (res, pwall, ppeak) = _traced(lambda: compute_prdc(real, gen, nearest_k=3))
        print(f'prdc 0.2: precision={res["precision"]:.4f} recall={res["recall"]:.4f} '
              f'(strict <)  wall {pwall:.2f} s, peak traced {ppeak:.0f} MiB; project is '
              f'{pwall / best:.2f}x faster')
        record(f'precision/recall vs prdc 0.2 N={n}', f'{pwall:.2f} s / {best:.2f} s',
               '>= 3.5x', pwall / best, pwall / best >= 3.5)
    if naive:
        (prn, nwall, npeak) = _traced(lambda: PR.precision_recall_naive(real, gen, k=3))
        same = 'identical' if prn == pr else f'DIFFERENT {prn}'
        print(f'naive full-matrix float64: precision={prn[0]:.4f} recall={prn[1]:.4f}  wall '
              f'{nwall:.2f} s, peak traced {npeak:.0f} MiB ({same}); project is '
              f'{nwall / best:.2f}x faster')
        record(f'precision/recall vs naive float64 N={n}', f'{nwall:.2f} s / {best:.2f} s',
               'identical results', nwall / best, prn == pr)


# --- 2. one EM iteration --------------------------------------------------------------------

EM_VARIANTS = ('reference', 'now', 'fast')

class _Clock:
    def __init__(self) -> None:
        self.spent: dict[str, float] = {}

    def wrap(self, name: str, fn):
        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                self.spent[name] = self.spent.get(name, 0.0) + time.perf_counter() - t0
        return timed


def _reference_reset_batch(self, seeds, render=True, width=None, height=None):
    """YumiSim.reset_batch before the composite: one full TinyRenderer render per scene."""
    from yumi_sim_bridge import simulator, task
    w, h = simulator._check_size(width, height, self.width, self.height)
    states = task.sample_task_states(seeds)
    if not render:
        return None, states
    images = np.empty((states.shape[0], h, w, 3), dtype=np.uint8)
    for i, z in enumerate(states):
        self.set_task_state(z)
        images[i] = self.render(w, h)
    return images, states


class _ScaledPerMinibatch:
    """An ImagePolicy seen by em.m_step as before the buffer was scaled once: ``scale`` passes
    the uint8 images through and ``forward_scaled`` is pi(images[idx]), which scales them."""

    def __init__(self, pi) -> None:
        self.pi = pi

    def scale(self, images):
        return images

    def forward_scaled(self, images):
        return self.pi(images)


def _em_runs(iterations: int, batch: int, variants=EM_VARIANTS) -> dict:
    """The reference, the current ('tuned') and the 'fast' policy run (each: fresh sim, model
    and trainer, seed 0), one iteration of each in turn, so that other work on the machine slows
    them alike.
    Per variant: per-phase seconds, wall and CPU seconds (its iterations only), the curve
    (every IterationLog field but wall_s)."""
    import torch

    from em_trainer import em
    from em_trainer.local_env import LocalEnvironment
    from generative_models.model import TrajectoryModel, build_module
    from yumi_sim_bridge import simulator
    torch.set_num_threads(1)
    real = em.e_step, em.m_step, em.value_update
    runs = {}
    for name in variants:
        torch.manual_seed(0)
        model = TrajectoryModel(build_module('vae', 3), {'model_id': 'bench_vae', 'family': 'vae',
                                                          'latent_dim': 3, 'scaler': None}, 'cpu')
        sim = simulator.YumiSim()
        env = LocalEnvironment(sim, model)
        clock = _Clock()
        if name == 'reference':
            env.reset = lambda seeds, render, sim=sim: _reference_reset_batch(
                sim, [int(v) for v in np.asarray(seeds).reshape(-1)], render)
            m_step = lambda pi, *a: real[1](_ScaledPerMinibatch(pi), *a)  # noqa: E731
        else:
            m_step = real[1]
        env.reset = clock.wrap('reset + render', env.reset)
        env.generate = clock.wrap('generation', env.generate)
        env.execute = clock.wrap('execution', env.execute)
        steps = (clock.wrap('E-step', real[0]), clock.wrap('M-step', m_step),
                 clock.wrap('value', real[2]))
        cfg = em.EMConfig(seed=0, iterations=iterations, batch_size=batch, latent_dim=3,
                          prior='normal', **em.em_config_overrides(
                              em.EM_CONFIG_FAST if name == 'fast' else em.EM_CONFIG_TUNED,
                              batch))
        runs[name] = {'sim': sim, 'trainer': em.EMTrainer(env, cfg), 'clock': clock,
                      'steps': steps, 'wall': 0.0, 'cpu': 0.0, 'cfg': cfg}
    # warm-up outside the timing: the kinematic loops' first call loads their compiled code
    warm = next(iter(runs.values()))['trainer'].env
    _, z = warm.reset(em.evaluation_seeds(0, 2), False)
    warm.execute(warm.generate(np.zeros((2, 3), np.float32)), z)
    for r in runs.values():
        r['clock'].spent.clear()
    try:
        for _ in range(iterations):
            for r in runs.values():
                em.e_step, em.m_step, em.value_update = r['steps']
                t0, c0 = time.perf_counter(), time.process_time()
                r['trainer'].run_iteration()
                r['wall'] += time.perf_counter() - t0
                r['cpu'] += time.process_time() - c0
    finally:
        em.e_step, em.m_step, em.value_update = real
        for r in runs.values():
            r['sim'].close()
    for r in runs.values():
        r['per'] = dict(r['clock'].spent)
        r['per']['rest'] = r['wall'] - sum(r['per'].values())
        r['curve'] = [{k: v for k, v in log.as_dict().items() if k != 'wall_s'}
                      for log in r['trainer'].logs]
    return runs


def bench_em(iterations: int, batch: int, variants=EM_VARIANTS) -> None:
    """The quick profile's policy run (iterations x batch episodes, a VAE generator, kinematic
    execution, torch 1 thread) with the code before the speed-ups (reference), now ('tuned',
    the study's path) and the 'fast' em_config, iteration by iteration in turn in one process:
    split, episodes/s (wall and CPU) and the learning curves."""
    load = os.getloadavg()[0]
    runs = _em_runs(iterations, batch, variants)
    print(f'\n== EM policy run, {iterations} iterations x batch {batch}, torch 1 thread; '
          'reference = full render per scene and per-minibatch image scaling, now = '
          "em_config 'tuned', fast = em_config 'fast'; the runs alternate iterations; load "
          f'average {load:.2f} at the start, {os.getloadavg()[0]:.2f} at the end')
    for k, r in runs.items():
        cfg = r['cfg']
        print(f'{k:9s}: image {cfg.image_size}, M-step {cfg.m_epochs} epochs of minibatches of '
              f'{cfg.m_minibatch} over a buffer of up to {cfg.m_buffer_size}')
    print(f'{"phase":15s} ' + ' '.join(f'{k:>18s}' for k in runs))
    for k in next(iter(runs.values()))['per']:
        cells = [f'{r["per"][k] / iterations * 1e3:8.1f} ms {r["per"][k] / r["wall"]:6.1%}'
                 for r in runs.values()]
        print(f'{k:15s} ' + ' '.join(cells))
    eps = {k: batch * iterations / v['wall'] for k, v in runs.items()}
    eps_cpu = {k: batch * iterations / v['cpu'] for k, v in runs.items()}
    for k, r in runs.items():
        print(f'{k:9s}: {r["wall"]:.1f} s wall ({eps[k]:.1f} episodes/s), {r["cpu"]:.1f} s CPU '
              f'({eps_cpu[k]:.1f} episodes/CPU s)')
    if 'reference' in runs and 'now' in runs:
        same = runs['reference']['curve'] == runs['now']['curve']
        ratio = eps['now'] / eps['reference']
        ratio_cpu = eps_cpu['now'] / eps_cpu['reference']
        print(f'now / reference: {ratio:.2f}x wall, {ratio_cpu:.2f}x CPU; learning curves '
              f'{"bit-identical" if same else "DIFFERENT"} ({len(runs["now"]["curve"])} '
              'iterations, every IterationLog field but wall_s)')
        record(f'EM policy run {iterations}x{batch} episodes/s', f'{eps["now"]:.1f} /s '
               f'(reference {eps["reference"]:.1f}; CPU {ratio_cpu:.2f}x)',
               '>= 2x at an identical curve', ratio, ratio >= 2.0 and same)
        record(f'EM learning curve {iterations}x{batch} vs reference',
               'bit-identical' if same else 'different', 'identical', None, same)
    if 'now' in runs and 'fast' in runs:
        ratio, ratio_cpu = eps['fast'] / eps['now'], eps_cpu['fast'] / eps_cpu['now']
        print(f'fast / now: {ratio:.2f}x wall, {ratio_cpu:.2f}x CPU (curves: '
              'bench/bench_em_equivalence.py)')
        record(f"EM 'fast' vs 'tuned' {iterations}x{batch} episodes/s",
               f'{eps["fast"]:.1f} /s (tuned {eps["now"]:.1f}; CPU {ratio_cpu:.2f}x)',
               '>= 2x, curves equivalent', ratio, ratio >= 2.0)


# --- 3. generative training seconds per epoch -----------------------------------------------

def bench_gen(epochs: int, threads_list, batches) -> None:
    import dataclasses

    import torch

    from generative_models import grid, training
    from generative_models.synthetic import make_synthetic_dataset
    from latent_campaign import profiles
    ds = make_synthetic_dataset(PAPER_DEMOS, seed=1)
    print(f'\n== seconds per training epoch, {len(ds)} synthetic demonstrations, CPU, VAE5 and '
          f'GAN5 (best and median of {epochs} epochs after a warm-up one; measurement only: the '
          f'training defaults are not changed); load average {os.getloadavg()[0]:.2f}')
    per: dict[tuple[str, int, int], float] = {}
    median: dict[tuple[str, int, int], float] = {}
    with tempfile.TemporaryDirectory(prefix='bench_perf_gen_') as tmp:
        for family, model_id in (('vae', 'VAE5'), ('infogan', 'GAN5')):
            for threads in threads_list:
                for batch in batches:
                    torch.set_num_threads(threads)
                    cfg = dataclasses.replace(grid.profile_config('paper', family),
                                              epochs=epochs + 1, checkpoint_every=10 ** 6,
                                              batch_size=batch)
                    rows: list[dict] = []
                    training.train(grid.get_spec(model_id), ds,
                                   Path(tmp) / f'{family}_{threads}_{batch}', cfg, seed=0,
                                   device='cpu', callback=lambda e, r: rows.append(r))
                    secs = [r['seconds'] for r in rows[1:]]
                    per[family, threads, batch] = float(min(secs))
                    median[family, threads, batch] = float(np.median(secs))
    torch.set_num_threads(1)
    print(f'{"family":8s} {"threads":>7s} {"batch":>6s} {"s/epoch":>8s} {"median":>8s} '
          f'{"demos/s":>9s}')
    for (family, threads, batch), sec in per.items():
        best = sec == min(v for k, v in per.items() if k[0] == family)
        print(f'{family:8s} {threads:7d} {batch:6d} {sec:8.3f} '
              f'{median[family, threads, batch]:8.3f} {PAPER_DEMOS / sec:9.0f}'
              f'{"  <- best" if best else ""}')
    for family in ('vae', 'infogan'):
        (f, t, b), sec = min(((k, v) for k, v in per.items() if k[0] == family),
                             key=lambda kv: kv[1])
        record(f'{family} s/epoch on {PAPER_DEMOS} demonstrations', f'{sec:.3f} s (threads {t}, '
               f'batch {b})', 'measure only', None, None)
    # Projection: every model of a profile, its family's epochs, at the profile's batch size
    # (a different batch would change the trained models); the epoch time scaled by the
    # profile's data set size.  Either one worker at the best thread count, or two
    # single-thread workers side by side on the 2 cores (half the 1-thread total, at best).
    print("projected generative training per profile at the profile's batch size: one worker "
          'at the best thread count / two 1-thread workers:')
    for prof in (p for p in profiles.PROFILES.values() if p.name != 'tiny'):
        total, single = 0.0, 0.0
        specs = [s for s in grid.PAPER_GRID if s.model_id in prof.models.ids]
        # the batch size the campaign trains at: the train config's (both families' alike)
        batch = grid.profile_config(prof.models.train_config, grid.FAMILY_VAE).batch_size
        if not any(b == batch for (_, _, b) in per) or 1 not in threads_list:
            print(f'  {prof.name}: batch {batch} or 1 thread not measured')
            continue
        for spec in specs:
            ep = prof.models.vae_epochs if spec.family == 'vae' else prof.models.gan_epochs
            scale = ep * prof.dataset.size / PAPER_DEMOS
            total += scale * min(v for (f, _, b), v in per.items()
                                 if f == spec.family and b == batch)
            single += scale * per[spec.family, 1, batch]
        print(f'  {prof.name:6s} ({len(specs)} models, {prof.dataset.size} demonstrations, '
              f'{prof.models.vae_epochs} VAE / {prof.models.gan_epochs} GAN epochs): '
              f'{total / 3600:8.2f} h '
              f'one worker, {single / 7200:8.2f} h two 1-thread workers')
        record(f'generative training, {prof.name} profile', f'{total / 3600:.2f} h CPU one '
               f'worker, {single / 7200:.2f} h two', 'measure only', None, None)


# --- 4. kinematic execution ---------------------------------------------------------------

def bench_kin(n: int, repeats: int, exhaustive_n: int) -> None:
    from latent_policy_common import contracts
    from yumi_sim_bridge import demonstrations, kinematics
    from yumi_sim_bridge.simulator import YumiSim
    ds = demonstrations.build_dataset(1000, seed=0)
    rng = np.random.default_rng(0)
    traj = ds.trajectories[rng.integers(0, len(ds), n)]
    traj = traj + rng.normal(0.0, 0.02, traj.shape).astype(np.float32)
    sim = YumiSim()
    kin = sim.kinematics
    print(f'\n== kinematic execution, N={n} demonstrations + N(0, 0.02) noise, 2 threads; load '
          f'average {os.getloadavg()[0]:.2f}')
    rates = {}
    for threads in (1, 2):  # the figure is 2 threads; 1 shows what the 2nd core adds
        for check in (False, True):
            c0 = time.process_time()
            best, walls, out = _best(lambda: kinematics.execute_kinematic(
                kin, traj, check_table=check, threads=threads), repeats)
            cpu = (time.process_time() - c0) / repeats
            if threads == 2:
                rates[check], res = n / best, out
            print(f'threads {threads} table_check={check!s:5}: {n / best:>11,.0f} traj/s '
                  f'({_spread(walls)}; {cpu / n * 1e6:.2f} CPU us per trajectory)')
    m = min(n, exhaustive_n)
    heights = kin.tcp_height(kinematics.joint_paths(traj[:m]))
    same = np.array_equal(res.item_status[:m] & 2 > 0,
                          (heights < contracts.TABLE_TOP_Z).any(axis=1))
    print(f'below-table flags equal to the exhaustive per-step check on {m}: {same}')
    sim.close()
    record(f'kinematic + table check N={n}', f'{rates[True]:,.0f} traj/s', '>= 500k/s',
           rates[True] / 5e5, rates[True] >= 5e5 and same)
    record(f'kinematic, no check N={n}', f'{rates[False]:,.0f} traj/s', 'vs 1M/s',
           rates[False] / 1e6, rates[False] >= 1e6)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--only', nargs='*', default=('pr', 'kin', 'em', 'gen'),
                   choices=('pr', 'kin', 'em', 'gen'))
    p.add_argument('--threads', type=int, default=2, help='BLAS threads (precision/recall)')
    p.add_argument('--pr-size', type=int, default=4000)
    p.add_argument('--no-naive', action='store_true', help='skip the naive (3 x 8 N^2 bytes)')
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--kin-n', type=int, default=100_000)
    p.add_argument('--em-iterations', type=int, default=25)
    p.add_argument('--em-batch', type=int, default=48)
    p.add_argument('--em-variants', nargs='+', default=list(EM_VARIANTS), choices=EM_VARIANTS)
    p.add_argument('--gen-epochs', type=int, default=3)
    p.add_argument('--gen-threads', type=int, nargs='+', default=[1, 2])
    p.add_argument('--gen-batches', type=int, nargs='+', default=[256, 1024])
    args = p.parse_args()
    from threadpoolctl import threadpool_limits
    threadpool_limits(args.threads)
    print(f'cores {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} (shared machine: '
          'other work runs beside this)')
    if 'pr' in args.only:
        bench_pr(args.pr_size, args.repeats, not args.no_naive, args.threads)
    if 'kin' in args.only:
        bench_kin(args.kin_n, args.repeats, 10_000)
    if 'em' in args.only:
        bench_em(args.em_iterations, args.em_batch, tuple(args.em_variants))
    if 'gen' in args.only:
        bench_gen(args.gen_epochs, args.gen_threads, args.gen_batches)
    print(f'load average at the end {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
