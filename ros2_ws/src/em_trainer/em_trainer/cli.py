"""train_policy: one EM policy training run with the cores in this process (no ROS graph).

    train_policy --models-dir runs/quick/models --model VAE5 --seed 0 --output runs/p/VAE5/0
    train_policy --method trajectory_space --seed 0 --output runs/p/baseline/0

Prints one line per iteration; an existing run folder is resumed.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys

import torch

from em_trainer.em import (
    EM_CONFIG_DEFAULT,
    METHOD_TRAJECTORY_SPACE,
    METHODS,
    EMConfig,
    em_config_overrides,
    trajectory_init_std,
)
from em_trainer.local_env import LocalEnvironment
from em_trainer.runs import run_training
from generative_models.registry import load_model


def make_config(method: str, seed: int, iterations: int, batch_size: int, reward_target: float,
                latent_dim: int = 3, prior: str = 'normal', overrides: dict | None = None,
                em_config: str = ''):
    """The EMConfig of one run, shared by this CLI and the em_trainer node; ``em_config``
    names a configuration of em.em_config_overrides ('' for em.EM_CONFIG_DEFAULT; 'paper', the
    faithful one-change configurations, or a baseline kind 'rbf<K>' for 'trajectory_space')."""
    if method not in METHODS:
        raise ValueError(f'unknown method {method!r}')
    named = em_config_overrides(em_config, batch_size)
    if method == METHOD_TRAJECTORY_SPACE:  # the baseline's init std is stored in config.json
        named = {'init_std': trajectory_init_std(named.get('trajectory_basis', 0)), **named}
    cfg = EMConfig(method=method, seed=seed, iterations=iterations, batch_size=batch_size,
                   latent_dim=latent_dim, prior=prior, reward_target=reward_target, **named)
    return dataclasses.replace(cfg, **(overrides or {}))


def build_config(args, latent_dim: int, prior: str):
    return make_config(args.method, args.seed, args.iterations, args.batch_size,
                       args.reward_target, latent_dim, prior,
                       json.loads(args.config) if args.config else None, args.em_config)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--method', choices=('latent', 'trajectory_space'), default='latent')
    ap.add_argument('--models-dir', help='registry folder (models/<id>/)')
    ap.add_argument('--model', help='model id (or folder) for the latent EM')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--iterations', type=int, default=20)
    ap.add_argument('--batch-size', type=int, default=64)
    ap.add_argument('--reward-target', type=float, default=0.6)
    ap.add_argument('--em-config', default=EM_CONFIG_DEFAULT,
                    help="'tuned' (defaults tuned on the grid models; the study's results), "
                         "'fast' ('tuned' with 32-pixel images and 8 M-step epochs), "
                         "'paper' (eqs. 5/6 as written: KL weight 1, raw advantage, "
                         'current-batch M-step), one of its changes alone (kl_weight_1, '
                         'raw_advantage, no_trust_region, batch_m_step, paper_same_m_updates: '
                         "em_trainer.em.EM_CONFIGS), or for --method trajectory_space a "
                         "baseline kind 'rbf<K>' (K radial-basis weights per joint)")
    ap.add_argument('--config', help='JSON object of further EMConfig fields')
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--output', required=True, help='run folder (resumed when it exists)')
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format='%(message)s')
    # deferred: the em_trainer node imports make_config from this module and never simulates
    # in-process; the simulator (pybullet) would add ~0.4 s to its start-up (python -c after
    # importing em_trainer.trainer_node and em_trainer.em, median of 5 runs under load)
    from yumi_sim_bridge.simulator import YumiSim
    torch.set_num_threads(args.threads)
    model = None
    try:
        if args.method == 'latent':
            if not args.model:
                ap.error('--model is required for the latent EM')
            model = load_model(args.model, args.models_dir)
            cfg = build_config(args, model.latent_dim, model.prior)
        else:
            cfg = build_config(args, 3, 'normal')
        with YumiSim() as sim:
            res = run_training(LocalEnvironment(sim, model), cfg, args.output,
                               on_iteration=lambda log: print(
                                   f'iteration {log.iteration}: episodes {log.episodes} '
                                   f'mean reward {log.mean_reward:.4f}', flush=True))
    except (ValueError, FileNotFoundError) as e:
        print(f'train_policy: {e}', file=sys.stderr)
        return 2
    print(json.dumps({k: res[k] for k in ('max_average_reward', 'episodes_to_target')}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
