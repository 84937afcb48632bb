"""InfoGAN eq. 9: lambda weights the information term in both updates.

One :func:`infogan_step` with a fixed seed and optimisers of learning rate 0 (so the D step
leaves D/Q unchanged and the G step sees the same network as a hand-written reference); the
gradients each optimiser receives are recorded by a step pre-hook and compared with autograd
on the paper's losses, written out here independently:

    D/Q update: grad_D [ m_loss + lambda * 0.5 ||alpha - Q(g(alpha) detached)||^2 ]
    G update:   grad_G [ BCE(D(g(alpha)), 1) + lambda * 0.5 ||alpha - Q(g(alpha))||^2 ]

Adam's first steps are nearly invariant to the gradient's scale, which is why a training-level
test does not see a dropped lambda; the gradients themselves do.
"""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from generative_models.infogan import InfoGAN, infogan_step
from latent_policy_common import contracts

LATENT_DIM = 3
BATCH = 16
INIT_SEED, DATA_SEED, NOISE_SEED = 0, 1, 2


def _model() -> InfoGAN:
    torch.manual_seed(INIT_SEED)
    return InfoGAN(LATENT_DIM)


def _real() -> torch.Tensor:
    gen = torch.Generator().manual_seed(DATA_SEED)
    return torch.rand((BATCH, *contracts.TRAJECTORY_SHAPE), generator=gen) * 2.0 - 1.0


def _alpha() -> torch.Tensor:
    """The prior sample infogan_step draws first from its noise generator: U(-1, 1)."""
    gen = torch.Generator().manual_seed(NOISE_SEED)
    return torch.rand((BATCH, LATENT_DIM), generator=gen) * 2.0 - 1.0


def _recorded_step(info_lambda: float) -> tuple[dict[str, float], dict[str, list[torch.Tensor]]]:
    """One infogan_step; returns its losses and the gradients each optimiser stepped with."""
    model = _model()
    opt_g = torch.optim.SGD(model.generator.parameters(), lr=0.0)
    opt_d = torch.optim.SGD(model.discriminator.parameters(), lr=0.0)
    grads: dict[str, list[torch.Tensor]] = {}

    def recorder(name):
        def hook(opt, args, kwargs):
            grads[name] = [p.grad.detach().clone() for g in opt.param_groups
                           for p in g['params']]
        return hook

    opt_g.register_step_pre_hook(recorder('g'))
    opt_d.register_step_pre_hook(recorder('d'))
    out = infogan_step(model, _real(), info_lambda, opt_g, opt_d,
                       torch.Generator().manual_seed(NOISE_SEED))
    return out, grads


def _info_nll(alpha, q_mean):
    return 0.5 * ((alpha - q_mean) ** 2).sum(dim=1).mean()


def _reference(info_lambda: float) -> tuple[list[torch.Tensor], list[torch.Tensor], float]:
    """Eq. 9's D/Q and G gradients and the weighted information term, by hand."""
    model = _model()
    alpha, real = _alpha(), _real()
    fake = model.generator(alpha)
    d_params = list(model.discriminator.parameters())
    d_real, _ = model.discriminator(real)
    d_fake, q_mean = model.discriminator(fake.detach())
    m_loss = 0.5 * (F.binary_cross_entropy(d_real, torch.ones(BATCH))
                    + F.binary_cross_entropy(d_fake, torch.zeros(BATCH)))
    grad_d = torch.autograd.grad(m_loss + info_lambda * _info_nll(alpha, q_mean), d_params)
    d_fake, q_mean = model.discriminator(fake)
    info = info_lambda * _info_nll(alpha, q_mean)
    g_loss = F.binary_cross_entropy(d_fake, torch.ones(BATCH))
    grad_g = torch.autograd.grad(g_loss + info, list(model.generator.parameters()))
    return list(grad_d), list(grad_g), float(info.detach())


def _max_diff(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return max(float((x - y).abs().max()) for x, y in zip(a, b))


def _max_abs(a: list[torch.Tensor]) -> float:
    return max(float(x.abs().max()) for x in a)


# lambda = 1 would hide a dropped factor; 0.1 and 3.5 are the quick grid's extremes.
# 'g' fails on mistake 1 (lambda dropped from the information term of the G update), 'd' on
# mistake 2 (dropped from the D/Q update).
@pytest.mark.parametrize('info_lambda', [0.1, 3.5])
@pytest.mark.parametrize('update', ['g', 'd'])
def test_update_weights_the_information_term_by_lambda(update, info_lambda):
    out, grads = _recorded_step(info_lambda)
    ref_d, ref_g, ref_info = _reference(info_lambda)
    unweighted_d, unweighted_g, _ = _reference(1.0)
    ref, unweighted = {'g': (ref_g, unweighted_g), 'd': (ref_d, unweighted_d)}[update]
    # The test can tell: lambda = 1 instead of info_lambda moves the gradient well past the
    # tolerance used below.
    assert _max_diff(ref, unweighted) > 100 * 1e-6 * _max_abs(ref)
    assert _max_diff(grads[update], ref) <= 1e-6 * _max_abs(ref)
    # Table 2's I loss is the lambda-weighted term of eq. 9 (of the G step).
    assert out['i_loss'] == pytest.approx(ref_info, rel=1e-5)


def test_information_gradients_are_linear_in_lambda():
    """Implementation-independent form: grad(lambda) = grad(0) + lambda * grad of the I term."""
    _, g0 = _recorded_step(0.0)
    _, g1 = _recorded_step(1.0)
    _, g3 = _recorded_step(3.0)
    for name in ('g', 'd'):
        step1 = [b - a for a, b in zip(g0[name], g1[name])]
        step3 = [b - a for a, b in zip(g0[name], g3[name])]
        assert _max_abs(step1) > 1e-4, name  # the information term reaches these parameters
        assert _max_diff(step3, [3.0 * s for s in step1]) <= 1e-5 * _max_abs(step3), name
