"""beta-VAE (paper Section 5.1, eq. 7) and its beta schedule (Section 6.2).

Loss minimised per mini-batch (the negative of eq. 7)::

    L = recon + beta * KL
    recon = mean over the batch and the 553 elements of (tau - g(alpha'))^2,  alpha' ~ q(alpha|tau)
    KL    = mean over the batch of sum_l KL(N(mu_l, sigma_l^2) || N(0, 1))

The reconstruction term is the per-element mean squared error (a fixed-variance Gaussian
log-likelihood up to scale and constant).  With it the paper's numbers are on the same scale:
Table 1 has reconstruction losses ~1e-2 and betas 3e-3 .. 1.6e-2.  Trajectories enter raw
(rad/s); the VAE needs no scaler.

Beta schedule (``BetaSchedule``, Section 6.2): beta starts at 0.  After every epoch, with that
epoch's mean KL: if KL > threshold, beta rises -- to ``beta_start`` the first time, then by the
factor ``beta_growth ** min(1, (KL - threshold) / 1 nat)`` (geometric, so a fixed relative
resolution over the decades the paper's betas span, 3e-3 .. 1.6e-2, and slowed near the
threshold) -- and the schedule is *armed*; if KL <= threshold and the schedule
is armed, beta is frozen for the rest of training.  Arming keeps an untrained encoder, whose KL
may start below the threshold, from freezing beta at 0.  If the KL never exceeds the threshold
beta stays 0 and the schedule never freezes (recorded as beta_frozen=False).  The growth factor
is the schedule's rate: it must be slow enough that the KL follows beta (quasi-static), else
beta overshoots and the held KL ends below the threshold.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from generative_models.architectures import Encoder, Generator

# Within this many nats above the threshold beta grows more slowly (see BetaSchedule.update).
SLOWDOWN_NATS = 1.0


class BetaVAE(nn.Module):
    """Encoder q(alpha|tau) and decoder g(alpha) (the Generator of Table 7)."""

    def __init__(self, latent_dim: int):
        super().__init__()
        self.latent_dim = int(latent_dim)
        self.encoder = Encoder(latent_dim)
        self.generator = Generator(latent_dim)

    def forward(self, tau: torch.Tensor, noise: torch.Generator | None = None):
        """Reparameterised pass: returns (reconstruction (N, 7, 79), mean, log_std)."""
        mean, log_std = self.encoder(tau)
        eps = torch.randn(mean.shape, generator=noise, device=mean.device, dtype=mean.dtype)
        alpha = mean + torch.exp(log_std) * eps
        return self.generator(alpha), mean, log_std


def kl_to_standard_normal(mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, exp(log_std)^2) || N(0, I)) summed over latent dims, averaged over the batch."""
    kl = 0.5 * (mean.pow(2) + torch.exp(2.0 * log_std) - 1.0) - log_std
    return kl.sum(dim=1).mean()


def reconstruction_loss(recon: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """Per-element mean squared error (see the module docstring)."""
    return (recon - tau.reshape(recon.shape)).pow(2).mean()


def vae_loss(model: BetaVAE, tau: torch.Tensor, beta: float,
             noise: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """Loss terms of eq. 7 for one mini-batch: {'loss', 'recon', 'kl'}."""
    recon, mean, log_std = model(tau, noise)
    rec = reconstruction_loss(recon, tau)
    kl = kl_to_standard_normal(mean, log_std)
    return {'loss': rec + beta * kl, 'recon': rec, 'kl': kl}


@dataclass
class BetaSchedule:
    """beta starts at 0 and rises until the KL term drops below ``kl_threshold``, then stays
    fixed (Section 6.2; see the module docstring).  ``update`` runs once per epoch."""

    kl_threshold: float
    beta_start: float
    beta_growth: float
    beta: float = 0.0
    armed: bool = False
    frozen: bool = False
    frozen_epoch: int | None = None

    def __post_init__(self):
        if not self.kl_threshold > 0:
            raise ValueError(f'kl_threshold must be > 0, got {self.kl_threshold!r}')
        if not self.beta_start > 0:
            raise ValueError(f'beta_start must be > 0, got {self.beta_start!r}')
        if not self.beta_growth >= 1.0:
            raise ValueError(f'beta_growth must be >= 1, got {self.beta_growth!r}')

    def update(self, kl: float, epoch: int) -> float:
        """Advance after ``epoch`` (0-based) with its mean KL; returns beta for the next epoch."""
        if not self.frozen:
            if kl > self.kl_threshold:
                self.armed = True
                # Geometric growth, slowed near the threshold (proportional in log beta) so
                # that beta does not overshoot while the KL lags behind it.
                closeness = min(1.0, (kl - self.kl_threshold) / SLOWDOWN_NATS)
                self.beta = (self.beta_start if self.beta == 0.0
                             else self.beta * self.beta_growth ** closeness)
            elif self.armed:
                self.frozen = True
                self.frozen_epoch = int(epoch)
        return self.beta

    def state_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_state_dict(cls, d: dict) -> BetaSchedule:
        return cls(**d)
