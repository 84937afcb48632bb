"""EM training on the synthetic environment: improvement, image-vs-variational gap, determinism."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from em_trainer.em import EMConfig, EMTrainer, evaluation_seeds, scene_seeds
from em_trainer.synthetic import SyntheticEnvironment
from latent_policy_common import contracts

# A wider reward than the synthetic default makes a short run informative.
ENV_KW = dict(latent_dim=3, prior=contracts.PRIOR_NORMAL, image_size=64, position_sigma=0.1,
              yaw_sigma=0.6)
GAP = 0.1  # image policy (from images alone) vs variational policy (from z), mean reward


def _no_wall(logs):
    return [{k: v for k, v in log.as_dict().items() if k != 'wall_s'} for log in logs]


@pytest.fixture(scope='module')
def trained():
    torch.set_num_threads(1)
    env = SyntheticEnvironment(**ENV_KW)
    cfg = EMConfig(prior=contracts.PRIOR_NORMAL, latent_dim=3, seed=1, iterations=20)
    trainer = EMTrainer(env, cfg)
    seeds = evaluation_seeds(cfg.seed, 128)
    before = trainer.evaluate(seeds, 'variational')['mean_reward']
    trainer.train()
    return trainer, seeds, before


def test_iterations_raise_the_mean_reward(trained):
    trainer, seeds, before = trained
    means = [log.mean_reward for log in trainer.logs]
    assert np.mean(means[-3:]) > np.mean(means[:3]) + 0.15, means
    after = trainer.evaluate(seeds, 'variational')['mean_reward']
    assert after > before + 0.3, (before, after)
    assert [log.episodes for log in trainer.logs] == [64 * (i + 1) for i in range(20)]


def test_image_policy_reaches_variational_policy_reward(trained):
    trainer, seeds, _ = trained
    image = trainer.evaluate(seeds, 'image')['mean_reward']
    variational = trainer.evaluate(seeds, 'variational')['mean_reward']
    assert variational > 0.5
    assert image >= variational - GAP, (image, variational)


def test_same_seed_same_run_different_seed_different_run():
    torch.set_num_threads(1)
    env = SyntheticEnvironment(**ENV_KW)
    cfg = EMConfig(prior=contracts.PRIOR_NORMAL, seed=3, iterations=3, batch_size=16,
                   m_buffer_size=32)
    a, b = EMTrainer(env, cfg), EMTrainer(SyntheticEnvironment(**ENV_KW), cfg)
    a.train()
    b.train()
    assert _no_wall(a.logs) == _no_wall(b.logs)
    for pa, pb in zip(a.pi.state_dict().values(), b.pi.state_dict().values()):
        assert torch.equal(pa, pb)
    c = EMTrainer(env, dataclasses.replace(cfg, seed=4))
    c.train()
    assert _no_wall(c.logs) != _no_wall(a.logs)


def test_scene_seeds_derive_from_run_seed_and_iteration():
    assert np.array_equal(scene_seeds(5, 2, 8), scene_seeds(5, 2, 8))
    assert scene_seeds(5, 2, 8).dtype == np.uint64
    assert not np.array_equal(scene_seeds(5, 2, 8), scene_seeds(5, 3, 8))
    assert not np.array_equal(scene_seeds(5, 2, 8), scene_seeds(6, 2, 8))
    assert not np.intersect1d(scene_seeds(5, 0, 64), evaluation_seeds(5, 64)).size


def test_episode_batches_carry_the_episodes():
    env = SyntheticEnvironment(latent_dim=2, prior=contracts.PRIOR_UNIFORM, image_size=32)
    cfg = EMConfig(prior=contracts.PRIOR_UNIFORM, latent_dim=2, iterations=2, batch_size=8,
                   m_buffer_size=16, image_size=0)
    batches = []
    trainer = EMTrainer(env, cfg)
    trainer.train(on_episodes=batches.append)
    assert [b.iteration for b in batches] == [0, 1]
    assert [b.episodes_before for b in batches] == [0, 8]
    b = batches[1]
    assert b.images.shape == (8, 32, 32, 3) and b.images.dtype == np.uint8
    assert b.latent_actions.shape == (8, 2) and np.all(np.abs(b.latent_actions) <= 1.0)
    assert b.trajectories.shape == (8, 7, 79) and b.end_states.shape == (8, 6)
    assert np.array_equal(b.scene_seeds, scene_seeds(0, 1, 8))
    _, z = env.reset(b.scene_seeds, False)
    np.testing.assert_array_equal(z, b.task_states)
    # the recorded episode reproduces: same trajectory, same reward
    np.testing.assert_array_equal(env.generate(b.latent_actions), b.trajectories)
    np.testing.assert_allclose(env.execute(b.trajectories, z)[1], b.rewards)
    assert trainer.logs[1].mean_reward == pytest.approx(float(b.rewards.mean()))


def test_bad_config_is_rejected():
    with pytest.raises(ValueError):
        EMConfig(method='ppo')
    with pytest.raises(ValueError):
        EMConfig(prior='laplace')
    with pytest.raises(ValueError):
        EMConfig(batch_size=0)
    with pytest.raises(ValueError):
        EMConfig(batch_size=64, m_buffer_size=32)
    with pytest.raises(ValueError):
        EMConfig.from_dict({'seed': 1, 'learning_rate': 3})
