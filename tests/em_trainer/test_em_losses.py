"""E-/M-step losses, Gaussian helpers and action squashing against hand-computed values."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from em_trainer.actions import LatentActionSpace, TrajectoryActionSpace
from em_trainer.em import e_step_loss, m_step_loss, value_loss
from em_trainer.policies import (
    ImagePolicy,
    ValueFunction,
    VariationalPolicy,
    diag_gaussian_kl,
    diag_gaussian_log_prob,
    normalize_task_state,
)
from latent_policy_common import contracts


def t(x):
    return torch.tensor(x, dtype=torch.float64)


def test_kl_of_identical_gaussians_is_zero():
    mean = t([[0.3, -1.2, 4.0], [0.0, 0.0, 0.0]])
    log_std = t([[-0.5, 0.1, 1.0], [0.0, -2.0, 0.3]])
    kl = diag_gaussian_kl(mean, log_std, mean, log_std)
    assert torch.allclose(kl, torch.zeros(2, dtype=torch.float64), atol=1e-12)


def test_kl_matches_hand_computed_value():
    # KL(N(1, 0.5^2) || N(0, 1)) = log(1/0.5) + (0.25 + 1) / 2 - 1/2 = 0.693147 + 0.125
    kl = diag_gaussian_kl(t([1.0]), t([math.log(0.5)]), t([0.0]), t([0.0]))
    assert float(kl) == pytest.approx(math.log(2.0) + 0.125, abs=1e-12)
    # Two dims sum; second: KL(N(0, 1) || N(2, 2^2)) = log 2 + (1 + 4) / 8 - 1/2
    kl2 = diag_gaussian_kl(t([1.0, 0.0]), t([math.log(0.5), 0.0]), t([0.0, 2.0]),
                           t([0.0, math.log(2.0)]))
    assert float(kl2) == pytest.approx(math.log(2) + 0.125 + math.log(2) + 5 / 8 - 0.5, abs=1e-12)
    # KL is not symmetric
    assert float(diag_gaussian_kl(t([0.0]), t([0.0]), t([1.0]), t([math.log(0.5)]))) != \
        pytest.approx(float(kl))


def test_log_prob_matches_formula():
    x, m, s = t([[0.5, -1.0]]), t([[0.0, 1.0]]), t([[0.0, math.log(2.0)]])
    expected = (-0.5 * 0.25 - 0.5 * math.log(2 * math.pi)) + \
        (-0.5 * 1.0 - math.log(2.0) - 0.5 * math.log(2 * math.pi))
    assert float(diag_gaussian_log_prob(x, m, s)) == pytest.approx(expected, abs=1e-12)


def test_e_step_loss_matches_hand_computation():
    # Two samples, one action dim; q and pi differ so the ratio and KL are non-trivial.
    u = t([[0.5], [-1.0]])
    pi_mean, pi_log_std = t([[0.0], [0.0]]), t([[0.0], [0.0]])
    q_mean, q_log_std = t([[0.5], [0.0]]), t([[math.log(0.5)], [0.0]])
    adv = t([1.0, -2.0])
    logp_old = diag_gaussian_log_prob(u, pi_mean, pi_log_std)
    loss, info = e_step_loss(q_mean, q_log_std, u, logp_old, adv, pi_mean, pi_log_std,
                             kl_coef=0.5)

    def npdf(x, m, s):
        return math.exp(-0.5 * ((x - m) / s) ** 2) / (s * math.sqrt(2 * math.pi))
    r1 = npdf(0.5, 0.5, 0.5) / npdf(0.5, 0.0, 1.0)
    r2 = npdf(-1.0, 0.0, 1.0) / npdf(-1.0, 0.0, 1.0)  # = 1
    surrogate = (r1 * 1.0 + r2 * -2.0) / 2
    kl1 = math.log(1 / 0.5) + (0.25 + 0.25) / 2 - 0.5
    kl = (kl1 + 0.0) / 2
    assert float(info['surrogate']) == pytest.approx(surrogate, abs=1e-10)
    assert float(info['kl']) == pytest.approx(kl, abs=1e-10)
    assert float(loss) == pytest.approx(-(surrogate - 0.5 * kl), abs=1e-10)
    assert float(info['ratio_max']) == pytest.approx(r1, abs=1e-10)


def test_e_step_loss_at_q_equal_pi_is_mean_advantage_and_gradient_points_to_good_actions():
    u = t([[1.0], [-1.0]])
    mean = torch.zeros(2, 1, dtype=torch.float64, requires_grad=True)
    log_std = torch.zeros(2, 1, dtype=torch.float64)
    logp = diag_gaussian_log_prob(u, mean.detach(), log_std)
    adv = t([1.0, 0.0])
    loss, info = e_step_loss(mean, log_std, u, logp, adv, mean.detach(), log_std)
    assert float(loss.detach()) == pytest.approx(-0.5)  # ratio 1, KL 0
    loss.backward()
    # d(-ratio*A)/d mean for sample 0 = -(u - m)/sigma^2 * A / N = -0.5 (moves q toward u=1)
    assert mean.grad[0, 0].item() == pytest.approx(-0.5)
    assert mean.grad[1, 0].item() == pytest.approx(0.0)


def test_m_step_loss_is_mean_kl_and_trains_only_pi():
    q_mean = t([[1.0], [0.0]]).requires_grad_(True)
    q_log_std = t([[math.log(0.5)], [0.0]])
    pi_mean = t([[0.0], [0.0]]).requires_grad_(True)
    pi_log_std = t([[0.0], [0.0]]).requires_grad_(True)
    loss = m_step_loss(q_mean, q_log_std, pi_mean, pi_log_std)
    assert float(loss.detach()) == pytest.approx((math.log(2.0) + 0.125 + 0.0) / 2, abs=1e-12)
    loss.backward()
    assert q_mean.grad is None  # q_phi is held constant in the M-step
    assert pi_mean.grad[0, 0].item() == pytest.approx(-(1.0 - 0.0) / 2)  # toward q's mean


def test_value_loss_is_mse():
    assert float(value_loss(t([0.0, 1.0]), t([1.0, 1.0]))) == pytest.approx(0.5)


def test_initial_policies_agree_and_shapes():
    torch.manual_seed(0)
    pi = ImagePolicy(3, init_log_std=0.0)
    q = VariationalPolicy(3, init_log_std=0.0)
    images = torch.randint(0, 256, (5, 64, 64, 3), dtype=torch.uint8)
    z = torch.tensor(np.random.default_rng(0).uniform(contracts.TASK_LOW, contracts.TASK_HIGH,
                                                      (5, 3)), dtype=torch.float32)
    pm, ps = pi(images)
    qm, qs = q(z)
    assert pm.shape == qm.shape == (5, 3)
    # the trust region starts at ~0
    assert float(diag_gaussian_kl(qm, qs, pm, ps).detach().max()) < 1e-3
    assert ValueFunction()(z).shape == (5,)
    with pytest.raises(ValueError):
        pi(images[..., :2])


def test_normalize_task_state_maps_patch_to_unit_box():
    z = torch.tensor(np.stack([contracts.TASK_LOW, contracts.TASK_HIGH]), dtype=torch.float32)
    assert torch.allclose(normalize_task_state(z), torch.tensor([[-1.0] * 3, [1.0] * 3]))


def test_squash_respects_prior_support():
    u = np.array([[-10.0, 0.0, 3.0]], np.float32)
    uniform = LatentActionSpace(3, contracts.PRIOR_UNIFORM)
    assert uniform.squash == 'tanh'
    a = uniform.to_latents(u)
    assert np.all(np.abs(a) <= 1.0) and a[0, 1] == 0.0  # float32 tanh(-10) rounds to -1
    assert abs(a[0, 2]) < 1.0 and a[0, 2] == pytest.approx(math.tanh(3.0))
    assert np.array_equal(LatentActionSpace(3, contracts.PRIOR_NORMAL).to_latents(u), u)
    assert np.array_equal(LatentActionSpace(3, contracts.PRIOR_UNIFORM, 'clip').to_latents(u),
                          np.array([[-1.0, 0.0, 1.0]], np.float32))
    with pytest.raises(ValueError):
        LatentActionSpace(3, 'laplace')


def test_trajectory_action_space_clips_to_velocity_limits():
    space = TrajectoryActionSpace()
    assert space.dim == 553
    u = np.full((2, 553), 100.0, np.float32)
    u[1] = -100.0
    alpha, traj = space.to_trajectories(u)
    assert alpha.shape == (2, 0) and traj.shape == (2, 7, 79)
    np.testing.assert_allclose(traj[0, :, 0], contracts.JOINT_VELOCITY_LIMIT, rtol=1e-6)
    np.testing.assert_allclose(traj[1, :, -1], -contracts.JOINT_VELOCITY_LIMIT, rtol=1e-6)
    # joint-major flattening: element j*79 + k is joint j, step k
    v = np.zeros((1, 553), np.float32)
    v[0, 2 * 79 + 5] = 0.25
    assert space.to_trajectories(v)[1][0, 2, 5] == pytest.approx(0.25)


class _ScaledPerMinibatch:
    """The policy as m_step saw it before scaling the buffer once: pi(images[idx]) scales each
    minibatch (the committed study's code)."""

    def __init__(self, pi):
        self.pi = pi

    def scale(self, images):
        return images

    def forward_scaled(self, images):
        return self.pi(images)


def test_m_step_with_the_buffer_scaled_once_is_bit_identical():
    # m_step scales the whole buffer once (ImagePolicy.scale) and indexes it: the parameters
    # after it must equal, bit for bit, those of scaling each minibatch (the committed study's
    # code), and forward == forward_scaled(scale(.)) exactly
    from em_trainer.em import EMConfig, m_step
    cfg = EMConfig(batch_size=16, m_epochs=3, m_minibatch=24, m_buffer_size=80)
    images = torch.randint(0, 256, (80, 64, 64, 3), dtype=torch.uint8,
                           generator=torch.Generator().manual_seed(3))
    q_mean = torch.randn(80, 3, generator=torch.Generator().manual_seed(4))
    q_log_std = torch.full((80, 3), -0.4)
    params = []
    for wrap in (lambda pi: pi, _ScaledPerMinibatch):
        torch.manual_seed(5)
        pi = ImagePolicy(3, init_log_std=-0.35)
        opt = torch.optim.Adam(pi.parameters(), lr=3e-3)
        m_step(wrap(pi), opt, images, q_mean, q_log_std, cfg, torch.Generator().manual_seed(6))
        params.append([p.detach().clone() for p in pi.parameters()])
        with torch.no_grad():
            a, b = pi(images[:7]), pi.forward_scaled(pi.scale(images)[:7])
        assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert all(torch.equal(x, y) for x, y in zip(*params))
    # and the conv input equals, values and strides, that of the study's forward, which
    # permuted to (N, 3, H, W) before scaling
    before = images.permute(0, 3, 1, 2).to(torch.float32) / 255.0 - 0.5
    now = ImagePolicy.scale(images).permute(0, 3, 1, 2)
    assert torch.equal(before, now) and before.stride() == now.stride()
    assert not torch.equal(params[0][0], ImagePolicy(3).conv[0].weight)  # it trained
