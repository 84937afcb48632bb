"""Network architectures of the paper's Appendix C (Tables 7 and 8).

Trajectories travel through the networks flattened joint-major to 553 values
(contracts.TRAJECTORY_DIM): element ``j * 79 + t`` is joint ``j`` at step ``t``, so a plain
row-major ``reshape(N, 7, 79)`` restores the (joints, steps) layout.
"""
from __future__ import annotations

import torch
from torch import nn

from latent_policy_common import contracts

# Hidden sizes of the generator (Table 7); the encoder and discriminator mirror them.
GENERATOR_HIDDEN = (128, 256, 512)
DISCRIMINATOR_HIDDEN = (256, 128)
Q_HIDDEN = 64


def _check_latent_dim(latent_dim: int) -> int:
    if int(latent_dim) != latent_dim or latent_dim < 1:
        raise ValueError(f'latent_dim must be a positive integer, got {latent_dim!r}')
    return int(latent_dim)


def _linear_bn_relu(n_in: int, n_out: int) -> list[nn.Module]:
    return [nn.Linear(n_in, n_out), nn.BatchNorm1d(n_out), nn.ReLU()]


class ReLUDropout(nn.Module):
    """ReLU followed by dropout with rate ``p`` (0: a plain ReLU).

    One module in the ReLU's place, so a network's state-dict keys do not depend on ``p``
    (dropout has no parameters and is inert in eval mode): a model trained with dropout loads
    into the network built with ``p = 0``.
    """

    def __init__(self, p: float = 0.0):
        super().__init__()
        self.p = float(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.relu(x)
        return nn.functional.dropout(x, self.p, self.training) if self.p > 0 else x


class Generator(nn.Module):
    """g(alpha): Linear(Na,128)+BN+ReLU, Linear(128,256)+BN+ReLU, Linear(256,512)+BN+ReLU,
    Linear(512,553), reshaped joint-major to (7, 79) (Appendix C, Table 7).

    The VAE decoder and the InfoGAN generator are this same network.  ``set_dropout(p)`` puts
    dropout after each hidden ReLU while in train mode (the InfoGAN authors' generator,
    ``FullyConnectedGNet`` with dropout 0.3; Table 7 lists none); the state dict is the same
    for every ``p``.
    """

    def __init__(self, latent_dim: int, dropout: float = 0.0):
        super().__init__()
        self.latent_dim = _check_latent_dim(latent_dim)
        layers: list[nn.Module] = []
        n_in = self.latent_dim
        for n_out in GENERATOR_HIDDEN:
            layers += [nn.Linear(n_in, n_out), nn.BatchNorm1d(n_out), ReLUDropout()]
            n_in = n_out
        layers.append(nn.Linear(n_in, contracts.TRAJECTORY_DIM))
        self.net = nn.Sequential(*layers)
        self.set_dropout(dropout)
        self.smoothing = 0
        self._to_raw: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    def set_smoothing(self, window: int, to_raw: tuple[torch.Tensor, torch.Tensor] | None = None
                      ) -> None:
        """A centred moving average over ``window`` steps (odd; 0 or 1: none) of the output's
        raw trajectories along time, per joint, in train and eval mode alike: part of the
        model, not a training aid (no parameters: the state dict is the same for every window).

        ``to_raw``: (center, inverse half range), each (7, 79), the InfoGAN scaler's map
        x = y * half + center (MinMaxScaler.torch_params); the average is taken on x and mapped
        back, and elements the scaler holds constant (half 0) stay at their constant.  None:
        the output is raw already (the VAE decoder)."""
        if int(window) != window or window < 0 or (window > 1 and window % 2 == 0):
            raise ValueError(f'smoothing window must be 0, 1 or an odd integer, got {window!r}')
        if window > contracts.TRAJECTORY_SHAPE[1]:
            raise ValueError(f'smoothing window {window} is longer than a trajectory')
        self.smoothing = int(window)
        self._to_raw = None
        if to_raw is not None:
            center, half = (torch.as_tensor(t, dtype=torch.float32) for t in to_raw)
            varying = half > 0
            self._to_raw = (center, half, torch.where(varying, 1.0 / torch.where(
                varying, half, torch.ones_like(half)), torch.zeros_like(half)))

    def set_dropout(self, p: float) -> None:
        """Dropout rate after each hidden ReLU in train mode (0 <= p < 1)."""
        if not 0.0 <= p < 1.0:
            raise ValueError(f'dropout must be in [0, 1), got {p!r}')
        for m in self.net:
            if isinstance(m, ReLUDropout):
                m.p = float(p)

    @property
    def dropout(self) -> float:
        return next(m.p for m in self.net if isinstance(m, ReLUDropout))

    def forward(self, alpha: torch.Tensor) -> torch.Tensor:
        """(N, Na) latents -> (N, 7, 79) trajectories (in the family's data space)."""
        out = self.net(alpha).reshape(-1, *contracts.TRAJECTORY_SHAPE)
        if self.smoothing > 1:
            if self._to_raw is not None:
                center, half, inv = (t.to(out.device) for t in self._to_raw)
                out = out * half + center
            w = self.smoothing // 2
            out = nn.functional.avg_pool1d(
                nn.functional.pad(out, (w, w), mode='replicate'), self.smoothing, stride=1)
            if self._to_raw is not None:
                out = (out - center) * inv
        return out


class Encoder(nn.Module):
    """q(alpha | tau) of the beta-VAE: the generator mirrored, Linear(553,512)+BN+ReLU,
    Linear(512,256)+BN+ReLU, Linear(256,128)+BN+ReLU, then two Linear(128,Na) heads for the
    mean and the log standard deviation of the diagonal Gaussian posterior (Appendix C.1).
    """

    def __init__(self, latent_dim: int):
        super().__init__()
        self.latent_dim = _check_latent_dim(latent_dim)
        layers: list[nn.Module] = []
        n_in = contracts.TRAJECTORY_DIM
        for n_out in reversed(GENERATOR_HIDDEN):
            layers += _linear_bn_relu(n_in, n_out)
            n_in = n_out
        self.body = nn.Sequential(*layers)
        self.mean = nn.Linear(n_in, self.latent_dim)
        self.log_std = nn.Linear(n_in, self.latent_dim)

    def forward(self, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, 7, 79) or (N, 553) trajectories -> (mean, log_std), each (N, Na)."""
        h = self.body(tau.reshape(-1, contracts.TRAJECTORY_DIM))
        return self.mean(h), self.log_std(h)


class DiscriminatorQ(nn.Module):
    """InfoGAN discriminator D and Q network sharing their body (Appendix C.2, Table 8).

    Shared: Linear(553,256)+ReLU, Linear(256,128)+ReLU.  D head: Linear(128,1)+Sigmoid.
    Q head: Linear(128,64), Linear(64,Na) -- the mean of a unit-variance Gaussian
    Q(alpha | tau) over the latent code (Table 8 lists no activation between the two layers).
    """

    def __init__(self, latent_dim: int):
        super().__init__()
        self.latent_dim = _check_latent_dim(latent_dim)
        layers: list[nn.Module] = []
        n_in = contracts.TRAJECTORY_DIM
        for n_out in DISCRIMINATOR_HIDDEN:
            layers += [nn.Linear(n_in, n_out), nn.ReLU()]
            n_in = n_out
        self.shared = nn.Sequential(*layers)
        self.d_head = nn.Sequential(nn.Linear(n_in, 1), nn.Sigmoid())
        self.q_head = nn.Sequential(nn.Linear(n_in, Q_HIDDEN),
                                    nn.Linear(Q_HIDDEN, self.latent_dim))

    def forward(self, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, 7, 79) or (N, 553) trajectories -> (D probability (N,), Q mean (N, Na))."""
        h = self.shared(tau.reshape(-1, contracts.TRAJECTORY_DIM))
        return self.d_head(h).squeeze(-1), self.q_head(h)
