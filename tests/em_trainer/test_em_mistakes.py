"""One EM iteration against Algorithm 1.

* E-step advantage (eq. 5): A = r - V(z), for a value function that is far from constant (the
  initial V is ~0 by design, so A = r would pass unnoticed at iteration 0 otherwise).
* Sampling (Section 4.1): the batch's actions are u = mu_pi(s) + sigma_pi(s) eps for the
  iteration's recorded noise eps, alpha = squash(u), never q_phi's sample, while q differs from pi.

The arguments :func:`em_trainer.em.e_step` receives are recorded by a wrapper that then runs the
real E-step, so the iteration itself is unchanged.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from em_trainer import em
from em_trainer.em import EMConfig, EMTrainer, downscale_images
from em_trainer.policies import diag_gaussian_log_prob
from em_trainer.synthetic import SyntheticEnvironment
from latent_policy_common import contracts
from latent_policy_common.seeding import rng_for

N, NA = 16, 2
SMALL = dict(latent_dim=NA, batch_size=N, m_buffer_size=N, image_size=0, e_epochs=2,
             m_epochs=1, value_epochs=1)


@pytest.fixture
def e_step_calls(monkeypatch):
    """The keyword view of every e_step call of the test (the real e_step still runs)."""
    calls = []
    real = em.e_step

    def recording(q, optimizer, z, actions, logp_old, advantages, pi_mean, pi_log_std,
                  config, generator):
        calls.append({'z': z.clone(), 'actions': actions.clone(),
                      'logp_old': logp_old.clone(), 'advantages': advantages.clone(),
                      'pi_mean': pi_mean.clone(), 'pi_log_std': pi_log_std.clone()})
        return real(q, optimizer, z, actions, logp_old, advantages, pi_mean, pi_log_std,
                    config, generator)

    monkeypatch.setattr(em, 'e_step', recording)
    return calls


def _trainer(prior: str, **kw) -> tuple[SyntheticEnvironment, EMTrainer]:
    torch.set_num_threads(1)
    env = SyntheticEnvironment(latent_dim=NA, prior=prior, image_size=32)
    return env, EMTrainer(env, EMConfig(prior=prior, **{**SMALL, **kw}))


def _first_scenes(env: SyntheticEnvironment, cfg: EMConfig, render: bool):
    return env.reset(em.scene_seeds(cfg.seed, 0, cfg.batch_size), render)


@pytest.mark.parametrize('normalize', [False, True])
def test_e_step_advantage_is_reward_minus_value_baseline(e_step_calls, normalize):
    """Mistake 4 (A = r, no baseline) fails here."""
    env, trainer = _trainer(contracts.PRIOR_NORMAL, normalize_advantages=normalize)
    # A value function that varies over the task patch by about the reward's own range.
    with torch.no_grad():
        last = trainer.value.net[-1]
        last.weight.copy_(torch.linspace(-1.0, 1.0, last.weight.numel()).reshape_as(last.weight))
        last.bias.fill_(0.4)
    _, z_np = _first_scenes(env, trainer.config, render=False)
    z = torch.from_numpy(z_np).to(torch.float32)
    with torch.no_grad():
        v = trainer.value(z).numpy().astype(np.float64)
    assert v.std() > 0.1  # V is not constant over the batch
    batches = []
    log = trainer.run_iteration(on_episodes=batches.append)
    r = batches[0].rewards.astype(np.float64)
    raw = r - v
    assert log.advantage_std == pytest.approx(raw.std(ddof=1), rel=1e-4)
    if normalize:
        want = (raw - raw.mean()) / raw.std(ddof=1)
        without_baseline = (r - r.mean()) / r.std(ddof=1)
    else:
        want, without_baseline = raw, r
    got = e_step_calls[0]['advantages'].numpy()
    assert np.abs(want - without_baseline).max() > 0.2  # A = r would be told apart
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_batch_actions_are_pi_samples_for_the_recorded_noise(e_step_calls):
    """Mistake 5 (latent actions drawn from q(alpha|z) instead of pi(alpha|s)) fails here."""
    env, trainer = _trainer(contracts.PRIOR_UNIFORM)  # tanh squash: alpha = tanh(u)
    cfg = trainer.config
    # Make q_phi clearly differ from pi_theta (they start equal by construction).
    with torch.no_grad():
        trainer.q.head.mean.bias.copy_(torch.tensor([0.8, -0.6]))
        trainer.q.head.log_std.fill_(float(np.log(0.2)))
    images, z_np = _first_scenes(env, cfg, render=True)
    with torch.no_grad():
        pi_mean, pi_log_std = trainer.pi(downscale_images(images, cfg.image_size))
        q_mean, q_log_std = trainer.q(torch.from_numpy(z_np).to(torch.float32))
    rng = rng_for(cfg.seed, 'em_actions', 0)
    eps = torch.from_numpy(rng.standard_normal((N, NA)).astype(np.float32))
    u_pi = pi_mean + pi_log_std.exp() * eps
    u_q = q_mean + q_log_std.exp() * eps
    assert float((torch.tanh(u_pi) - torch.tanh(u_q)).abs().max()) > 0.3

    batches = []
    trainer.run_iteration(on_episodes=batches.append)
    batch, call = batches[0], e_step_calls[0]
    np.testing.assert_allclose(batch.latent_actions, torch.tanh(u_pi).numpy(), atol=1e-6)
    np.testing.assert_array_equal(batch.trajectories, env.generate(batch.latent_actions))
    # The E-step's importance weights use the sampling policy: u and log pi(u | s).
    np.testing.assert_allclose(call['actions'].numpy(), u_pi.numpy(), atol=1e-6)
    np.testing.assert_allclose(call['logp_old'].numpy(),
                               diag_gaussian_log_prob(u_pi, pi_mean, pi_log_std).numpy(),
                               atol=1e-5)
    np.testing.assert_allclose(call['pi_mean'].numpy(), pi_mean.numpy(), atol=1e-6)
