"""Named EM configurations: 'tuned' is today's path bit for bit; 'fast' trains pi_theta on
smaller images with fewer M-step minibatches (bench/bench_em_equivalence.py checks its curves)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from em_trainer import em
from em_trainer.cli import make_config
from em_trainer.em import EMConfig, EMTrainer
from em_trainer.synthetic import SyntheticEnvironment
from latent_policy_common import contracts

RUN = dict(seed=4, iterations=3, batch_size=16, reward_target=0.3, latent_dim=3,
           prior=contracts.PRIOR_NORMAL)


def _env():
    return SyntheticEnvironment(3, contracts.PRIOR_NORMAL, image_size=64, position_sigma=0.1)


def _train(cfg: EMConfig) -> EMTrainer:
    torch.set_num_threads(1)
    trainer = EMTrainer(_env(), cfg)
    trainer.train()
    return trainer


def _no_wall(trainer):
    return [{k: v for k, v in log.as_dict().items() if k != 'wall_s'} for log in trainer.logs]


def test_tuned_is_the_plain_emconfig_run_bit_for_bit():
    # 'tuned' keeps the study's path: the same config as EMConfig's own defaults (the code
    # the committed results came from), and a short run of each gives identical curves,
    # parameters and M-step buffers
    tuned = make_config('latent', RUN['seed'], RUN['iterations'], RUN['batch_size'],
                        RUN['reward_target'], em_config=em.EM_CONFIG_TUNED)
    plain = EMConfig(method='latent', **RUN)
    assert tuned == plain
    assert (tuned.image_size, tuned.m_epochs, tuned.m_minibatch) == (64, 12, 64)
    a, b = _train(tuned), _train(plain)
    assert _no_wall(a) == _no_wall(b)
    for x, y in zip(a.pi.state_dict().values(), b.pi.state_dict().values()):
        assert torch.equal(x, y)
    assert torch.equal(a._buffer_images, b._buffer_images)
    assert a._buffer_images.shape[1:] == (64, 64, 3)


def test_empty_name_is_the_default_and_unknown_names_are_rejected():
    assert em.em_config_overrides('', 48) == em.em_config_overrides(em.EM_CONFIG_DEFAULT, 48)
    assert em.EM_CONFIG_DEFAULT in em.EM_CONFIGS
    with pytest.raises(ValueError, match='unknown em_config'):
        em.em_config_overrides('v0', 48)
    # the large-batch rule of 'tuned' holds for 'fast' too
    assert em.em_config_overrides('fast', 600)['m_buffer_size'] == 600


def test_fast_trains_pi_on_smaller_images_with_fewer_minibatches():
    fast = make_config('latent', RUN['seed'], RUN['iterations'], RUN['batch_size'],
                       RUN['reward_target'], em_config=em.EM_CONFIG_FAST)
    assert fast.image_size == em.FAST_IMAGE_SIZE < 64
    assert fast.m_epochs == em.FAST_M_EPOCHS < 12
    # everything else is 'tuned'
    tuned = make_config('latent', RUN['seed'], RUN['iterations'], RUN['batch_size'],
                        RUN['reward_target'], em_config=em.EM_CONFIG_TUNED)
    differ = {k for k, v in fast.to_dict().items() if tuned.to_dict()[k] != v}
    assert differ == {'image_size', 'm_epochs'}
    trainer = _train(fast)
    size = em.FAST_IMAGE_SIZE
    assert trainer._buffer_images.shape[1:] == (size, size, 3)
    # the buffer holds the area-downscaled renders of the run's scenes
    seeds = em.scene_seeds(fast.seed, RUN['iterations'] - 1, RUN['batch_size'])
    images, _ = _env().reset(seeds, True)
    assert torch.equal(trainer._buffer_images[-RUN['batch_size']:],
                       em.downscale_images(images, size))
    # Adam steps of pi_theta: m_epochs x minibatches of the buffer, per iteration
    n = RUN['batch_size']
    steps = sum(fast.m_epochs * math.ceil(min(n * (i + 1), fast.m_buffer_size)
                                          / fast.m_minibatch)
                for i in range(RUN['iterations']))
    state = trainer.opt_pi.state_dict()['state']
    assert {int(s['step']) for s in state.values()} == {steps}
    # and its policy acts on full-size observations (downscaled inside act/evaluate)
    alpha, traj = trainer.act(images=images[:4])
    assert alpha.shape == (4, 3) and np.isfinite(traj).all()


def _bench():
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / 'bench' / 'bench_em_equivalence.py'
    spec = importlib.util.spec_from_file_location('bench_em_equivalence', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_equivalence_verdict_accepts_the_same_and_rejects_a_worse_curve():
    # the bench's criterion on made-up curves: 5 seeds of a rising curve with seed noise; the
    # same runs shifted by 0.002 pass, runs 0.15 lower everywhere fail (label, AUC, t-test).
    # (Two versions equal in law fail the interval checks by chance: about 17% per check.)
    bench = _bench()
    base = np.linspace(0.1, 0.5, 25)

    def seeds(shift, noise_seed):
        r = np.random.default_rng(noise_seed)
        return {s: base + shift + r.normal(0, 0.03) + r.normal(0, 0.02, 25) for s in range(5)}

    old, worse = seeds(0.0, 1), seeds(-0.15, 3)
    same = {s: c + 0.002 for s, c in old.items()}
    for new, expected in ((same, True), (worse, False)):
        results = {'M': {s: {'old': {'curve': list(old[s])}, 'new': {'curve': list(new[s])}}
                         for s in range(5)}}
        ok, lines = bench.compare(results, 'old', 'new')
        assert ok is expected, '\n'.join(lines)
