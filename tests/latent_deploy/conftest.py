"""A tiny trained visuomotor policy (2 EM iterations on the tiny beta-VAE) for deploy tests."""
from __future__ import annotations

from pathlib import Path

import pytest

from lp_testing import built_once

RUN = Path('policies', 'VAE1', '3')


@pytest.fixture(scope='session')
def tiny_policy(tiny_models, tmp_path_factory):
    """(run folder, models folder) of a 2-iteration EM run on VAE1 (campaign layout)."""
    import torch

    from em_trainer.cli import make_config
    from em_trainer.local_env import LocalEnvironment
    from em_trainer.runs import run_training
    from generative_models.registry import load_model
    from yumi_sim_bridge.simulator import YumiSim

    torch.set_num_threads(1)

    def build(campaign: Path) -> None:
        model = load_model(tiny_models / 'VAE1')
        cfg = make_config('latent', 3, 2, 8, 0.05, model.latent_dim, model.prior)
        with YumiSim() as sim:
            run_training(LocalEnvironment(sim, model), cfg, campaign / RUN)

    return built_once(tmp_path_factory, 'campaign', build)[0] / RUN, tiny_models
