"""beta-VAE eq. 7 terms against hand-computed values (fast; the mutation target's guard)."""
from __future__ import annotations

import math

import pytest
import torch

from generative_models.vae import (
    BetaVAE,
    kl_to_standard_normal,
    reconstruction_loss,
    vae_loss,
)
from latent_policy_common import contracts


def test_kl_to_standard_normal_known_answer():
    # 3 samples x 2 latent dims (not square: summing over the batch instead of the latent
    # dims, then averaging, would give another number)
    mean = torch.tensor([[0.0, 1.0], [2.0, -1.0], [0.5, 0.0]], dtype=torch.float64)
    log_std = torch.tensor([[0.0, math.log(2.0)], [math.log(0.5), 0.0], [0.0, 0.0]],
                           dtype=torch.float64)

    def kl(m, s):  # KL(N(m, s^2) || N(0, 1)) of one dimension
        return 0.5 * (m * m + s * s - 1.0) - math.log(s)

    rows = [kl(0.0, 1.0) + kl(1.0, 2.0), kl(2.0, 0.5) + kl(-1.0, 1.0), kl(0.5, 1.0)]
    assert float(kl_to_standard_normal(mean, log_std)) == pytest.approx(sum(rows) / 3,
                                                                        rel=1e-12)
    assert float(kl_to_standard_normal(torch.zeros(3, 4), torch.zeros(3, 4))) == 0.0


def test_reconstruction_loss_is_per_element_mean_square():
    tau = torch.full((2, *contracts.TRAJECTORY_SHAPE), 0.25, dtype=torch.float64)
    recon = tau.clone()
    recon[0, 3, 10] = 2.25
    recon[1, 0, 0] = -0.75
    want = (4.0 + 1.0) / (2 * contracts.TRAJECTORY_DIM)  # only the differences count
    assert float(reconstruction_loss(recon, tau)) == pytest.approx(want, rel=1e-12)
    # tau may come flat (N, 553): it is compared element by element in joint-major order
    assert float(reconstruction_loss(recon, tau.reshape(2, -1))) == pytest.approx(want)


@pytest.mark.parametrize('beta', [0.0, 0.01, 3.0])
def test_vae_loss_is_recon_plus_beta_kl(beta):
    torch.manual_seed(0)
    model = BetaVAE(2)
    tau = torch.randn((8, *contracts.TRAJECTORY_SHAPE))
    terms = vae_loss(model, tau, beta, torch.Generator().manual_seed(1))
    recon, mean, log_std = model(tau, torch.Generator().manual_seed(1))
    assert float(terms['recon']) == pytest.approx(float(reconstruction_loss(recon, tau)))
    assert float(terms['kl']) == pytest.approx(float(kl_to_standard_normal(mean, log_std)))
    assert float(terms['kl']) > 0.0
    assert float(terms['loss']) == pytest.approx(float(terms['recon'] + beta * terms['kl']))
