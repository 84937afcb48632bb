"""The sampling API: a trained generative model as latent -> trajectory map.

``TrajectoryModel`` is what the trajectory_generator node, the EM trainer and the evaluator use;
get one with ``generative_models.registry.load_model``.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from generative_models.grid import FAMILIES, FAMILY_INFOGAN, FAMILY_PRIOR, FAMILY_VAE
from generative_models.infogan import InfoGAN, MinMaxScaler
from generative_models.vae import BetaVAE
from latent_policy_common import contracts

DEFAULT_BATCH = 16384


def resolve_device(device: str | torch.device = 'auto') -> torch.device:
    """'auto' -> the first CUDA GPU when present, else the CPU; anything else as torch reads it."""
    if isinstance(device, torch.device):
        return device
    if device == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    dev = torch.device(device)
    if dev.type == 'cuda' and not torch.cuda.is_available():
        raise ValueError(f'device {device!r} requested but CUDA is not available; use cpu/auto')
    return dev


def build_module(family: str, latent_dim: int) -> nn.Module:
    """A fresh (randomly initialised from torch's global RNG) BetaVAE or InfoGAN."""
    if family == FAMILY_VAE:
        return BetaVAE(latent_dim)
    if family == FAMILY_INFOGAN:
        return InfoGAN(latent_dim)
    raise ValueError(f'unknown family {family!r}; expected one of {FAMILIES}')


class TrajectoryModel:
    """A trained beta-VAE decoder or InfoGAN generator with its prior and data scaler.

    Attributes: ``model_id``, ``family`` ('vae' | 'infogan'), ``latent_dim`` (N_alpha),
    ``prior`` (contracts.PRIOR_NORMAL | PRIOR_UNIFORM), ``spec`` (the spec.json dict),
    ``device`` and ``module`` (the torch module, in eval mode).
    """

    def __init__(self, module: nn.Module, spec: dict[str, Any],
                 device: str | torch.device = 'cpu'):
        self.spec = dict(spec)
        self.model_id = str(spec['model_id'])
        self.family = str(spec['family'])
        self.latent_dim = int(spec['latent_dim'])
        self.prior = FAMILY_PRIOR[self.family]
        self.device = resolve_device(device)
        self.module = module.to(self.device).eval()
        self.scaler = (MinMaxScaler.from_dict(spec['scaler'])
                       if self.family == FAMILY_INFOGAN else None)
        self._unscale = self.scaler.torch_params(self.device) if self.scaler else None

    def __repr__(self) -> str:
        return (f'TrajectoryModel({self.model_id!r}, family={self.family!r}, '
                f'latent_dim={self.latent_dim}, prior={self.prior!r}, device={self.device})')

    # --- validation --------------------------------------------------------------------------
    def check_latents(self, latents: Any) -> np.ndarray:
        """Validate a latent batch; returns it as float32 (N, Na) or raises ValueError."""
        if isinstance(latents, torch.Tensor):
            latents = latents.detach().cpu().numpy()
        arr = np.asarray(latents)
        if arr.ndim != 2 or arr.shape[1] != self.latent_dim:
            raise ValueError(f'{self.model_id}: latents must have shape (N, {self.latent_dim}); '
                             f'got {arr.shape}')
        if arr.shape[0] == 0:
            raise ValueError(f'{self.model_id}: empty latent batch')
        if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
            raise ValueError(f'{self.model_id}: latents must be real numbers, got {arr.dtype}')
        if not np.all(np.isfinite(arr)):
            raise ValueError(f'{self.model_id}: latents contain NaN or inf')
        return arr.astype(np.float32, copy=False)

    # --- sampling API ------------------------------------------------------------------------
    @torch.no_grad()
    def generate_tensor(self, latents: torch.Tensor) -> torch.Tensor:
        """(N, Na) float32 tensor -> (N, 7, 79) joint velocities (rad/s) on ``self.device``.

        No validation beyond torch's own; ``generate`` is the checked numpy entry point.
        """
        self.module.eval()
        out = self.module.generator(latents.to(self.device, torch.float32))
        if self._unscale is not None:  # InfoGAN works in [-1, 1]; back to rad/s
            center, half = self._unscale
            out = out * half + center
        return out

    def generate(self, latents: Any, batch_size: int = DEFAULT_BATCH) -> np.ndarray:
        """Trajectories for a batch of latents: (N, Na) -> (N, 7, 79) float32 joint velocities
        (rad/s), computed in eval mode without gradients, ``batch_size`` latents at a time on the
        model's device.  Raises ValueError for a wrong shape, an empty batch, NaN or inf."""
        arr = self.check_latents(latents)
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f'batch_size must be a positive integer, got {batch_size!r}')
        out = np.empty((arr.shape[0], *contracts.TRAJECTORY_SHAPE), dtype=np.float32)
        for i in range(0, arr.shape[0], batch_size):
            chunk = torch.from_numpy(arr[i:i + batch_size])
            out[i:i + batch_size] = self.generate_tensor(chunk).cpu().numpy()
        return out

    def sample_prior(self, n: int, seed: int | np.random.Generator) -> np.ndarray:
        """(n, Na) float32 latents from the model's prior (contracts.sample_prior)."""
        if int(n) != n or n < 1:
            raise ValueError(f'n must be a positive integer, got {n!r}')
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        return contracts.sample_prior(self.prior, int(n), self.latent_dim, rng)

    # --- beta-VAE extras ---------------------------------------------------------------------
    @torch.no_grad()
    def encode(self, trajectories: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """beta-VAE only: posterior (mean, log_std), each (N, Na), of raw trajectories."""
        if self.family != FAMILY_VAE:
            raise ValueError(f'{self.model_id} is an InfoGAN: it has no encoder')
        arr = contracts.check_trajectories(trajectories)
        self.module.eval()
        mean, log_std = self.module.encoder(torch.from_numpy(arr).to(self.device))
        return mean.cpu().numpy(), log_std.cpu().numpy()

    def reconstruct(self, trajectories: np.ndarray) -> np.ndarray:
        """beta-VAE only: g(posterior mean) of each trajectory, (N, 7, 79)."""
        mean, _ = self.encode(trajectories)
        return self.generate(mean)
