"""The deployed graph's figures: pick latency and trials per second vs in-process evaluation.

    python bench/bench_deploy.py [--policy runs/quick/policies/VAE5/0] [--trials 50]

Runs ``deploy`` (the managed graph as separate processes, kinematic mode, mean actions) on a
trained policy and prints, from its summary.json: the median latency of one pick from the image
to the trajectory sent (pi_theta forward + the generator over its service + message), its parts,
the scene's execution round trip, deployed trials per second, and the trainer's in-process
evaluation of the same seeds in the same run (one scene per call, and batched).  Without a
trained policy (no --policy and no runs/quick) it first trains a tiny one (400 demonstrations,
VAE5 30 epochs, 3 EM iterations of 16 episodes) in a temporary folder.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import subprocess
import sys
import tempfile


def tiny_policy(folder: Path) -> Path:
    camp = folder / 'camp'
    for cmd in (['build_demonstrations', '--output', str(camp / 'dataset'), '--size', '400'],
                ['train_generative_model', '--dataset', str(camp / 'dataset'), '--model', 'VAE5',
                 '--profile', 'quick', '--epochs', '30', '--output', str(camp / 'models'),
                 '--no-progress'],
                ['train_policy', '--models-dir', str(camp / 'models'), '--model', 'VAE5',
                 '--iterations', '3', '--batch-size', '16', '--output',
                 str(camp / 'policies' / 'VAE5' / '0')]):
        subprocess.run(cmd, check=True, capture_output=True)
    return camp / 'policies' / 'VAE5' / '0'


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--policy', default='runs/quick/policies/VAE5/0')
    ap.add_argument('--trials', type=int, default=50)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix='bench_deploy_') as tmp:
        policy = Path(args.policy)
        if not policy.is_dir():
            print(f'{policy} not found: training a tiny policy first', flush=True)
            policy = tiny_policy(Path(tmp))
        out = Path(tmp) / 'deploy'
        proc = subprocess.run(['deploy', '--policy', str(policy), '--trials', str(args.trials),
                               '--video-trials', '0', '--output', str(out)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            print(proc.stdout[-3000:], proc.stderr[-3000:], file=sys.stderr)
            return 1
        s = json.loads((out / 'summary.json').read_text())
    ms = {k: 1e3 * s[f'median_latency_{k}_s'] for k in ('policy', 'generate', 'sent', 'execute',
                                                          'total')}
    ps, bt = s['in_process']['per_scene'], s['in_process']['batched']
    print(f'policy {policy} ({s["model_id"]}), {s["completed"]} trials, kinematic mode')
    print(f'pick latency, image -> trajectory sent (median): {ms["sent"]:.1f} ms '
          f'(pi_theta {ms["policy"]:.1f} ms, generator service {ms["generate"]:.1f} ms)')
    print(f'trajectory sent -> scene outcome (median): {ms["execute"]:.1f} ms; whole pick '
          f'incl. reset {ms["total"]:.1f} ms')
    print(f'trials/s: deployed graph {s["deployed_trials_per_s"]:.2f}; in-process evaluation '
          f'{ps["trials_per_s"]:.1f} (one scene per call), {bt["trials_per_s"]:.1f} (batched)')
    print(f'rewards: deployed == in-process per scene: {ps["identical"]}; max |diff| to the '
          f'batched evaluation {bt["max_abs_reward_difference"]:.2g}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
