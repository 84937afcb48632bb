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
  there is no generative model (g is the identity).  With ``basis=K`` (baseline kind
  ``'rbf<K>'``) u is instead K weights per joint of K Gaussian radial basis functions over the
  79 steps (:func:`rbf_basis`), tau = clip(u as (N, 7, K) @ Phi^T): a Gaussian policy over the
  weights is smooth, correlated noise in trajectory space.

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


# Baseline kinds (the trajectory-space baseline's action parametrisation; the campaign
# profile's baseline.kinds): 'white' is the v1 baseline, the 553 velocities themselves (white
# Gaussian noise around the policy's mean); 'rbf<K>' is K radial-basis weights per joint.
BASELINE_WHITE = 'white'
BASELINE_RBF = 'rbf'
RBF_MIN, RBF_MAX = 2, contracts.NUM_STEPS


def basis_of_kind(kind: str) -> int:
    """Basis functions per joint of a baseline kind: 'white' -> 0 (none: the 553 values),
    'rbf<K>' -> K (2 <= K <= 79); ValueError for anything else."""
    if kind == BASELINE_WHITE:
        return 0
    digits = kind[len(BASELINE_RBF):]
    if kind.startswith(BASELINE_RBF) and digits.isdigit() and digits == str(int(digits)):
        k = int(digits)
        if RBF_MIN <= k <= RBF_MAX:
            return k
    raise ValueError(f'unknown baseline kind {kind!r}; expected {BASELINE_WHITE!r} or '
                     f"'{BASELINE_RBF}<K>' with {RBF_MIN} <= K <= {RBF_MAX}")


def kind_of_basis(basis: int) -> str:
    """The baseline kind name of ``basis`` functions per joint (0: 'white')."""
    return BASELINE_WHITE if basis == 0 else f'{BASELINE_RBF}{int(basis)}'


def rbf_basis(k: int) -> np.ndarray:
    """(79, K) float64: K Gaussian bumps with centres evenly spaced over the 79 steps (the
    first at step 0, the last at step 78) and width (std) equal to their spacing, each row
    scaled to unit L2 norm.  With independent weights of std sigma every velocity has std
    sigma (as the white baseline's), but neighbouring steps are correlated over about one
    spacing (78 / (K - 1) steps): the policy explores smooth velocity profiles."""
    if not RBF_MIN <= k <= RBF_MAX:
        raise ValueError(f'need {RBF_MIN} <= K <= {RBF_MAX}; got {k}')
    t = np.arange(contracts.NUM_STEPS, dtype=np.float64)
    centres = np.linspace(0.0, contracts.NUM_STEPS - 1.0, k)
    width = centres[1] - centres[0]
    phi = np.exp(-0.5 * ((t[:, None] - centres[None, :]) / width) ** 2)
    return phi / np.linalg.norm(phi, axis=1, keepdims=True)


def displacement_matched_std(k: int, white_std: float) -> float:
    """The weight std of the ``'rbf<K>'`` baseline at which each joint's displacement over the
    trajectory (DT x the sum of its 79 velocities: where the arm ends up, which the terminal
    reward judges) has the std it has under the white baseline with per-velocity std
    ``white_std`` (sqrt(79) DT white_std): both kinds start with the same spread of end
    poses, the rbf one with smooth velocity profiles."""
    col = rbf_basis(k).sum(axis=0)  # the displacement per unit weight (in units of DT)
    return float(white_std * np.sqrt(contracts.NUM_STEPS) / np.linalg.norm(col))


class TrajectoryActionSpace:
    """u (N, 553) -> tau = clip(u as (N, 7, 79), +-JOINT_VELOCITY_LIMIT); no generator.

    ``basis=K`` > 0: u (N, 7 K) radial-basis weights, joint-major, -> tau = clip(u as (N, 7, K)
    @ rbf_basis(K)^T)."""

    uses_generator = False
    squash = SQUASH_CLIP

    def __init__(self, basis: int = 0) -> None:
        self.basis = int(basis)
        self._phi_t = None if self.basis == 0 else rbf_basis(self.basis).T.astype(np.float32)
        self.dim = (contracts.TRAJECTORY_DIM if self.basis == 0
                    else contracts.NUM_JOINTS * self.basis)
        self._limit = contracts.JOINT_VELOCITY_LIMIT.astype(np.float32)[None, :, None]

    def to_trajectories(self, u: np.ndarray,
                        generate: Callable[[np.ndarray], np.ndarray] | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Returns ``(alpha (N, 0) -- no latent, tau (N, 7, 79))``."""
        u = np.asarray(u, dtype=np.float32)
        if self._phi_t is None:
            raw = u.reshape(-1, *contracts.TRAJECTORY_SHAPE)
        else:
            raw = u.reshape(-1, contracts.NUM_JOINTS, self.basis) @ self._phi_t
        traj = np.clip(raw, -self._limit, self._limit)
        return np.zeros((u.shape[0], 0), np.float32), contracts.check_trajectories(traj)
