"""Action spaces: what the policies' Gaussian sample u becomes before execution.

Both policies are Gaussians over an unbounded action u (:mod:`em_trainer.policies`).  The
action space turns u into what the environment runs:

* :class:`LatentActionSpace` (the paper's method): alpha = squash(u), tau = g(alpha) by the
  environment's generator.  The squash keeps actions inside the prior's support:
  - prior N(0, I) (beta-VAE): identity -- the Gaussian already lives on R^Na.  With
    ``init_std=1`` the initial policy is the prior; the default 0.7 (EMConfig) starts a little
    narrower, which wastes fewer early episodes in the prior's tails.
  - prior U(-1, 1) (InfoGAN): alpha = tanh(u).  tanh is a smooth bijection R -> (-1, 1), so
    importance ratios and KL terms computed on u equal those on alpha (the Jacobians cancel) and
    no probability mass piles up on the boundary, which clipping would do.  ``'clip'`` is
    available as an alternative (then the E-step still optimises the Gaussian on u, treating the
    clip as part of the environment).
* :class:`TrajectoryActionSpace` (the baseline, :mod:`em_trainer.baseline`): u is the flattened
  553-dim joint-major trajectory itself, clipped per joint to +-contracts.JOINT_VELOCITY_LIMIT;
  there is no generative model (g is the identity).

In every case the reward is a function of u, so optimising the Gaussian on u is exact.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from latent_policy_common import contracts

SQUASH_AUTO = 'auto'
SQUASH_NONE = 'none'
SQUASH_TANH = 'tanh'
SQUASH_CLIP = 'clip'
SQUASHES = (SQUASH_AUTO, SQUASH_NONE, SQUASH_TANH, SQUASH_CLIP)


def resolve_squash(prior: str, squash: str) -> str:
    """The squash used for ``prior``: 'auto' is 'none' for N(0, I) and 'tanh' for U(-1, 1)."""
    if squash not in SQUASHES:
        raise ValueError(f'unknown action_squash {squash!r}; expected one of {SQUASHES}')
    if prior not in contracts.PRIORS:
        raise ValueError(f'unknown prior {prior!r}; expected one of {contracts.PRIORS}')
    if squash == SQUASH_AUTO:
        return SQUASH_NONE if prior == contracts.PRIOR_NORMAL else SQUASH_TANH
    return squash


class LatentActionSpace:
    """u -> alpha = squash(u) -> tau = generate(alpha)."""

    uses_generator = True

    def __init__(self, latent_dim: int, prior: str, squash: str = SQUASH_AUTO) -> None:
        if latent_dim < 1:
            raise ValueError(f'latent_dim must be >= 1; got {latent_dim}')
        self.dim = int(latent_dim)
        self.prior = prior
        self.squash = resolve_squash(prior, squash)

    def to_latents(self, u: np.ndarray) -> np.ndarray:
        """alpha = squash(u), float32 (N, Na)."""
        u = np.asarray(u, dtype=np.float32)
        if self.squash == SQUASH_TANH:
            return np.tanh(u)
        if self.squash == SQUASH_CLIP:
            return np.clip(u, -1.0, 1.0)
        return u

    def to_trajectories(self, u: np.ndarray,
                        generate: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray,
                                                                               np.ndarray]:
        """Returns ``(alpha (N, Na), tau (N, 7, 79))``."""
        alpha = self.to_latents(u)
        traj = contracts.check_trajectories(generate(alpha))
        if traj.shape[0] != alpha.shape[0]:
            raise ValueError(f'generate returned {traj.shape[0]} trajectories for '
                             f'{alpha.shape[0]} latents')
        return alpha, traj


class TrajectoryActionSpace:
    """u (N, 553) -> tau = clip(u as (N, 7, 79), +-JOINT_VELOCITY_LIMIT); no generator."""

    uses_generator = False
    squash = SQUASH_CLIP

    def __init__(self) -> None:
        self.dim = contracts.TRAJECTORY_DIM
        self._limit = contracts.JOINT_VELOCITY_LIMIT.astype(np.float32)[None, :, None]

    def to_trajectories(self, u: np.ndarray,
                        generate: Callable[[np.ndarray], np.ndarray] | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Returns ``(alpha (N, 0) -- no latent, tau (N, 7, 79))``."""
        u = np.asarray(u, dtype=np.float32)
        traj = np.clip(u.reshape(-1, *contracts.TRAJECTORY_SHAPE), -self._limit, self._limit)
        return np.zeros((u.shape[0], 0), np.float32), contracts.check_trajectories(traj)
