"""InfoGAN (paper Section 5.1, eq. 9) and the per-element [-1, 1] data scaler.

All N_alpha latent dims are the code alpha ~ U(-1, 1) (no separate noise input); Q models a
unit-variance Gaussian over alpha whose mean is the Q head's output.  One training step:

1. D step (maximise eq. 9 over D; Q, which shares D's body, is trained here too)::

       m_loss = 0.5 * (BCE(D(tau), 1) + BCE(D(g(alpha)), 0))
       loss_D = m_loss + i_loss(g(alpha) detached)

2. G step (non-saturating generator loss)::

       g_loss = BCE(D(g(alpha)), 1)            # = mean of -log D(g(alpha))
       i_loss = lambda * mean over the batch of 0.5 * ||alpha - Q_mean(g(alpha))||^2
       loss_G = g_loss + i_loss

The generator may train with dropout after its hidden ReLUs (TrainConfig.generator_dropout;
the authors' code uses 0.3); samples are drawn in eval mode, without it.

Opt-in options (TrainConfig; each default is v1's step bit for bit, see
docs/infogan_diagnosis.md for what each does to training): ``q_optimizer='generator'`` (the
authors' split: D's step trains the shared body and the D head on the D loss alone, G's step
trains the generator and the Q head on g_loss + i_loss), ``d_loss_sum`` (the authors' sum of
D's two BCE terms), ``grad_clip`` (the authors' 100), ``instance_noise``, ``d_steps`` and
``data_scaling='global'`` (MinMaxScaler.fit).

Logged columns against the paper's Table 2 (G 2.23-2.81, I 0.10-10.32, M 0.54-0.78) and the
authors' training code (petrapoklukar/InfoGAN, InfoGAN_yumi.py, in its history):

- **G loss** = ``g_loss``, the same definition as the authors' ``g_loss`` (BCE of D on a fresh
  fake batch against 1).  The paper's 2.2-2.8 means D(g(alpha)) ~ 0.1: its discriminator rejects
  the fakes it is trained against -- which, in the authors' code, are drawn with dropout 0.3
  active in the generator.
- **I loss** = ``i_loss`` = lambda * 0.5 * sum over the N_alpha dims of (alpha - mu)^2, batch
  mean: eq. 9's right term for a unit-variance Q without the Gaussian's constant.  The authors'
  Q has a log-variance head too and their I loss is lambda * sum over dims of
  (0.919 + 0.5 log var + 0.5 ((alpha - mu) / var)^2) (their code divides by the variance, not
  the standard deviation), with dropout 0.3 in Q.  The definitions differ by the constant
  (0.919 lambda N_alpha alone is 0.18-19) and the learned variance, so the values are not
  comparable: a small ``i_loss`` here (0.0006-0.1 in study v1, a Q error of ~0.05 per code) is
  not a weaker information term than the paper's 0.1-10.
- **M loss** = ``m_loss``, the *mean* of D's two BCE terms.  The authors' logged D loss (the
  paper's "total model loss") is their *sum*, ``total_d_loss = d_real_loss + d_fake_loss``:
  the paper's M = 0.54-0.78 corresponds to ``m_loss`` = 0.27-0.39, and study v1's ``m_loss``
  0.65-0.69 to a sum of 1.29-1.39 ~ 2 log 2, a discriminator at chance.  Pearson correlations
  with the label do not depend on the factor 2.
- ``d_real``, ``d_fake``: mean D(tau) of the D step and mean D(g(alpha)) of the G step.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

from generative_models.architectures import DiscriminatorQ, Generator
from latent_policy_common import contracts

SCALER_KIND = 'minmax_per_element'
# Elements whose range over the data set is below this (e.g. the zero padding) map to 0 and
# back to their constant value.
_MIN_HALF_RANGE = 1e-6


class MinMaxScaler:
    """Per-element affine map of (7, 79) trajectories onto [-1, 1] (min/max over the data set)."""

    def __init__(self, data_min: np.ndarray, data_max: np.ndarray):
        lo = np.asarray(data_min, dtype=np.float64).reshape(contracts.TRAJECTORY_SHAPE)
        hi = np.asarray(data_max, dtype=np.float64).reshape(contracts.TRAJECTORY_SHAPE)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo)):
            raise ValueError('scaler bounds must be finite with data_max >= data_min')
        self.data_min = lo
        self.data_max = hi
        half = 0.5 * (hi - lo)
        self.center = 0.5 * (hi + lo)
        # An element that is constant over the data set (e.g. the zero padding after a
        # demonstration's last active step) has no range to scale: the forward map sends it to
        # 0 (dividing by 1 instead of 0), and the inverse map -- the limit of
        # x = center + y * half_range as the range shrinks to 0 -- gives the constant back
        # whatever the generator outputs there.  Unscaling such elements by 1 instead turned
        # the generator's residual noise in [-1, 1] into rad/s (+-0.06 rad/s over the padding
        # of every InfoGAN sample, 80x the demonstrations' roughness).
        constant = half < _MIN_HALF_RANGE
        self.half_range = np.where(constant, 1.0, half)
        self.inverse_half_range = np.where(constant, 0.0, half)

    @classmethod
    def fit(cls, trajectories: np.ndarray, mode: str = 'element') -> MinMaxScaler:
        """Bounds from the data set.  ``mode`` 'element' (v1): each element's own min/max.
        'global': one min/max over every non-constant element, so the scaled space keeps the
        raw space's geometry (distances divided by one factor, as precision/recall measures
        them); constant elements (the padding) stay constant."""
        arr = contracts.check_trajectories(trajectories)
        lo, hi = arr.min(axis=0).astype(np.float64), arr.max(axis=0).astype(np.float64)
        if mode == 'global':
            varying = 0.5 * (hi - lo) >= _MIN_HALF_RANGE
            if varying.any():
                lo = np.where(varying, lo[varying].min(), lo)
                hi = np.where(varying, hi[varying].max(), hi)
        elif mode != 'element':
            raise ValueError(f"scaler mode must be 'element' or 'global', got {mode!r}")
        return cls(lo, hi)

    def transform(self, trajectories: np.ndarray) -> np.ndarray:
        arr = np.asarray(trajectories, dtype=np.float64)
        return ((arr - self.center) / self.half_range).astype(np.float32)

    def inverse_transform(self, scaled: np.ndarray) -> np.ndarray:
        arr = np.asarray(scaled, dtype=np.float64)
        return (arr * self.inverse_half_range + self.center).astype(np.float32)

    def torch_params(self, device: torch.device | str) -> tuple[torch.Tensor, torch.Tensor]:
        """(center, inverse half range) as float32 tensors (7, 79) on ``device`` for batched
        unscaling (x = y * half + center; half = 0 on constant elements)."""
        return (torch.as_tensor(self.center, dtype=torch.float32, device=device),
                torch.as_tensor(self.inverse_half_range, dtype=torch.float32, device=device))

    def to_dict(self) -> dict[str, Any]:
        return {'kind': SCALER_KIND, 'data_min': self.data_min.ravel().tolist(),
                'data_max': self.data_max.ravel().tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MinMaxScaler:
        if not isinstance(d, dict) or d.get('kind') != SCALER_KIND:
            raise ValueError(f'scaler must be a dict with kind {SCALER_KIND!r}, got {d!r:.80}')
        lo, hi = np.asarray(d['data_min']), np.asarray(d['data_max'])
        if lo.size != contracts.TRAJECTORY_DIM or hi.size != contracts.TRAJECTORY_DIM:
            raise ValueError(f'scaler bounds must have {contracts.TRAJECTORY_DIM} values each')
        return cls(lo, hi)


class InfoGAN(nn.Module):
    """Generator g(alpha) (Table 7) and the shared discriminator / Q network (Table 8)."""

    def __init__(self, latent_dim: int):
        super().__init__()
        self.latent_dim = int(latent_dim)
        self.generator = Generator(latent_dim)
        self.discriminator = DiscriminatorQ(latent_dim)


def info_nll(alpha: torch.Tensor, q_mean: torch.Tensor) -> torch.Tensor:
    """-log Q(alpha|tau) of a unit-variance Gaussian, without its constant, batch mean."""
    return 0.5 * (alpha - q_mean).pow(2).sum(dim=1).mean()


def _clip(params: list[nn.Parameter], max_norm: float) -> None:
    if max_norm > 0:
        torch.nn.utils.clip_grad_norm_(params, max_norm)


def infogan_step(model: InfoGAN, real: torch.Tensor | tuple[torch.Tensor, ...],
                 info_lambda: float, opt_g: torch.optim.Optimizer,
                 opt_d: torch.optim.Optimizer, noise: torch.Generator | None = None, *,
                 q_optimizer: str = 'discriminator', d_loss_sum: bool = False,
                 grad_clip: float = 0.0, instance_noise: float = 0.0) -> dict[str, float]:
    """D step(s) and one G step on mini-batches of scaled trajectories (module docstring).

    ``real``: one batch, or a tuple of batches for one D step each (TrainConfig.d_steps).
    The keyword options are TrainConfig's (their defaults: study v1, bit for bit).
    ``q_optimizer='generator'``: opt_d holds the shared body and the D head, opt_g the
    generator and the Q head, and the D step minimises the D loss alone (the authors' code).
    """
    reals = real if isinstance(real, tuple) else (real,)
    model_disc = model.discriminator
    if instance_noise > 0:
        def disc(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return model_disc(x + instance_noise * torch.randn(
                x.shape, generator=noise, device=x.device, dtype=x.dtype))
    else:
        disc = model_disc
    shared_q = q_optimizer == 'discriminator'
    for real in reals:
        n = real.shape[0]
        alpha = torch.rand((n, model.latent_dim), generator=noise, device=real.device,
                           dtype=real.dtype) * 2.0 - 1.0  # U(-1, 1), the InfoGAN prior
        ones = torch.ones(n, device=real.device, dtype=real.dtype)
        zeros = torch.zeros_like(ones)
        fake = model.generator(alpha)

        opt_d.zero_grad(set_to_none=True)
        d_real, _ = disc(real)
        d_fake, q_mean = disc(fake.detach())
        m_loss = F.binary_cross_entropy(d_real, ones) + F.binary_cross_entropy(d_fake, zeros)
        if not d_loss_sum:
            m_loss = 0.5 * m_loss
        (m_loss + info_lambda * info_nll(alpha, q_mean) if shared_q else m_loss).backward()
        if grad_clip > 0:
            for part in ((model_disc.shared, model_disc.d_head)
                         + ((model_disc.q_head,) if shared_q else ())):
                _clip(list(part.parameters()), grad_clip)
        opt_d.step()

    opt_g.zero_grad(set_to_none=True)
    d_fake, q_mean = disc(fake)
    g_loss = F.binary_cross_entropy(d_fake, ones)
    i_loss = info_lambda * info_nll(alpha, q_mean)
    (g_loss + i_loss).backward()
    if grad_clip > 0:
        for part in (model.generator,) + (() if shared_q else (model_disc.q_head,)):
            _clip(list(part.parameters()), grad_clip)
    opt_g.step()
    return {'g_loss': g_loss.item(), 'i_loss': i_loss.item(), 'm_loss': m_loss.item(),
            'd_real': d_real.mean().item(), 'd_fake': d_fake.mean().item()}
