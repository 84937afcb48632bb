"""Policies of the EM policy search (paper Section 4, Appendix A) and Gaussian helpers.

* :class:`ImagePolicy` is pi_theta(alpha | s): a small CNN on the RGB observation s giving a
  diagonal Gaussian over the (pre-squash) latent action.  The trunk ends in a spatial softmax
  (expected feature-point coordinates, as in guided policy search) concatenated with globally
  pooled features, so object position and colour/orientation are both easy to read out.
* :class:`VariationalPolicy` is q_phi(alpha | z): an MLP on the normalised compact task state z
  (object x, y, yaw) -- the input remapping trick of Appendix A.
* :class:`ValueFunction` is V(z), the baseline of the advantage A = r - V (eq. 5).

Both policies have a state-dependent mean and a state-independent, learnable log standard
deviation (one per action dimension), clamped to [min_log_std, max_log_std].  The mean heads are
initialised near zero and both log-stds to the same value, so at the start q_phi = pi_theta
(the E-step's trust region, KL(q || pi), starts at 0).

All densities are in the unbounded pre-squash action space u; the squash to the prior's support
(:mod:`em_trainer.actions`) is applied to the sample only.  Because the squash is a fixed
bijection (or the identity), density ratios q/pi and KL divergences are the same in u and alpha.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn
import torch.nn.functional as F

from latent_policy_common import contracts

LOG_2PI = math.log(2.0 * math.pi)
_TASK_LOW = torch.tensor(contracts.TASK_LOW, dtype=torch.float32)
_TASK_HIGH = torch.tensor(contracts.TASK_HIGH, dtype=torch.float32)


def diag_gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor,
                           log_std: torch.Tensor) -> torch.Tensor:
    """log N(x; mean, diag(exp(log_std))^2), summed over the last dimension."""
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * LOG_2PI).sum(-1)


def diag_gaussian_kl(mean_q: torch.Tensor, log_std_q: torch.Tensor, mean_p: torch.Tensor,
                     log_std_p: torch.Tensor) -> torch.Tensor:
    """Analytic KL(q || p) of diagonal Gaussians, summed over the last dimension.

    KL = sum_d [ log(sigma_p / sigma_q) + (sigma_q^2 + (mu_q - mu_p)^2) / (2 sigma_p^2) - 1/2 ].
    """
    var_ratio = torch.exp(2.0 * (log_std_q - log_std_p))
    mean_term = (mean_q - mean_p).pow(2) * torch.exp(-2.0 * log_std_p)
    return (log_std_p - log_std_q + 0.5 * (var_ratio + mean_term) - 0.5).sum(-1)


def normalize_task_state(z: torch.Tensor) -> torch.Tensor:
    """Map task states z (N, 3) from the patch contracts.TASK_LOW..TASK_HIGH to [-1, 1]."""
    low, high = _TASK_LOW.to(z), _TASK_HIGH.to(z)
    return 2.0 * (z - low) / (high - low) - 1.0


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def _small_init(layer: nn.Linear, scale: float = 0.01) -> None:
    with torch.no_grad():
        layer.weight.mul_(scale)
        layer.bias.zero_()


class _GaussianHead(nn.Module):
    """Mean from features, state-independent learnable log std."""

    def __init__(self, in_features: int, action_dim: int, init_log_std: float,
                 min_log_std: float, max_log_std: float) -> None:
        super().__init__()
        if not min_log_std <= init_log_std <= max_log_std:
            raise ValueError(f'init_log_std {init_log_std} outside [{min_log_std}, '
                             f'{max_log_std}]')
        self.mean = nn.Linear(in_features, action_dim)
        _small_init(self.mean)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))
        self.min_log_std = float(min_log_std)
        self.max_log_std = float(max_log_std)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.mean(h)
        log_std = self.log_std.clamp(self.min_log_std, self.max_log_std).expand_as(mean)
        return mean, log_std


class VariationalPolicy(nn.Module):
    """q_phi(alpha | z): diagonal Gaussian from an MLP on the normalised task state."""

    def __init__(self, action_dim: int, hidden_sizes: Sequence[int] = (64, 64),
                 init_log_std: float = 0.0, min_log_std: float = -5.0,
                 max_log_std: float = 1.0) -> None:
        super().__init__()
        sizes = [len(contracts.TASK_STATE_FIELDS), *hidden_sizes]
        self.trunk = nn.Sequential(_mlp(sizes), nn.Tanh())
        self.head = _GaussianHead(sizes[-1], action_dim, init_log_std, min_log_std, max_log_std)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log std (N, action_dim) for task states z (N, 3) in SI units."""
        return self.head(self.trunk(normalize_task_state(z)))


class SpatialSoftmax(nn.Module):
    """Expected (row, col) image coordinates in [-1, 1] of each channel's softmax map."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, c, h, w = x.shape
        attention = F.softmax(x.reshape(n, c, h * w), dim=-1).reshape(n, c, h, w)
        rows = torch.linspace(-1.0, 1.0, h, dtype=x.dtype, device=x.device)
        cols = torch.linspace(-1.0, 1.0, w, dtype=x.dtype, device=x.device)
        er = (attention.sum(3) * rows).sum(-1)
        ec = (attention.sum(2) * cols).sum(-1)
        return torch.cat([er, ec], dim=1)


class ImagePolicy(nn.Module):
    """pi_theta(alpha | s): small CNN on the RGB image, diagonal Gaussian over the action.

    Input images are uint8 (N, H, W, 3) (any H, W >= 16); they are scaled to [-0.5, 0.5].
    Conv(5x5, s2) -> Conv(3x3, s2) -> Conv(3x3, s1), ReLU, then [spatial softmax, global
    average pool] -> MLP -> Gaussian head.
    """

    def __init__(self, action_dim: int, channels: Sequence[int] = (8, 16, 16),
                 hidden_sizes: Sequence[int] = (64,), init_log_std: float = 0.0,
                 min_log_std: float = -5.0, max_log_std: float = 1.0) -> None:
        super().__init__()
        if len(channels) != 3:
            raise ValueError(f'channels must have 3 entries; got {channels}')
        c1, c2, c3 = channels
        self.conv = nn.Sequential(
            nn.Conv2d(3, c1, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=1, padding=1),
        )
        self.keypoints = SpatialSoftmax()
        sizes = [3 * c3, *hidden_sizes]
        self.mlp = nn.Sequential(_mlp(sizes), nn.Tanh())
        self.head = _GaussianHead(sizes[-1], action_dim, init_log_std, min_log_std, max_log_std)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log std (N, action_dim) for uint8 images (N, H, W, 3)."""
        return self.forward_scaled(self.scale(images))

    @staticmethod
    def scale(images: torch.Tensor) -> torch.Tensor:
        """uint8 images (N, H, W, 3) -> float32 (N, H, W, 3) in [-0.5, 0.5] (the input scaling;
        elementwise, so scaling a whole buffer once and indexing it equals indexing first)."""
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f'images must be (N, H, W, 3); got {tuple(images.shape)}')
        return images.to(torch.float32) / 255.0 - 0.5

    def forward_scaled(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward` for images already scaled by :meth:`scale` (N, H, W, 3)."""
        f = self.conv(x.permute(0, 3, 1, 2))  # channels-last strides, as the images' layout
        h = torch.cat([self.keypoints(f), F.relu(f).mean(dim=(2, 3))], dim=1)
        return self.head(self.mlp(h))


class ValueFunction(nn.Module):
    """V(z): expected terminal reward of pi_theta from task state z (eq. 5's baseline)."""

    def __init__(self, hidden_sizes: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        self.net = _mlp([len(contracts.TASK_STATE_FIELDS), *hidden_sizes, 1])
        _small_init(self.net[-1])  # V starts at ~0: no spurious advantages at iteration 0

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(normalize_task_state(z)).squeeze(-1)
