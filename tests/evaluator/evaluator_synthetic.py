"""Analytic generators and executors for the evaluator tests and benchmarks (no simulator)."""
from __future__ import annotations

import numpy as np

from latent_policy_common import contracts

# Fixed mixing of latents into the rest of the trajectory (seeded, never changes).
_W = np.random.default_rng(1234).standard_normal((8, contracts.TRAJECTORY_DIM - 8)) * 0.05


def disentangled_end_states(latents: np.ndarray) -> np.ndarray:
    """x, y, yaw each driven by one latent dim (a0, a1, a2); z, roll, pitch constant."""
    a = np.asarray(latents, dtype=np.float64)
    out = np.zeros((a.shape[0], contracts.END_STATE_DIM))
    out[:, 0] = 0.3 + 0.1 * a[:, 0]
    out[:, 1] = -0.15 + 0.1 * a[:, 1]
    out[:, 2] = 0.035
    out[:, 3] = np.pi
    out[:, 5] = 0.5 * a[:, 2]
    return out


def entangled_end_states(latents: np.ndarray) -> np.ndarray:
    """Every component driven by the same combination of all latent dims."""
    a = np.asarray(latents, dtype=np.float64)
    s = a[:, :3].sum(axis=1) / np.sqrt(3.0)
    out = np.zeros((a.shape[0], contracts.END_STATE_DIM))
    out[:, 0] = 0.3 + 0.1 * s
    out[:, 1] = -0.15 + 0.1 * s
    out[:, 5] = 0.5 * s
    return out


def generate(latents: np.ndarray) -> np.ndarray:
    """A 'generator': latents in the first entries, a fixed linear mixing in the rest."""
    a = np.asarray(latents, dtype=np.float64)
    na = a.shape[1]
    flat = np.zeros((a.shape[0], contracts.TRAJECTORY_DIM))
    flat[:, :na] = a
    flat[:, 8:] = a @ _W[:na]
    return flat.reshape(-1, *contracts.TRAJECTORY_SHAPE).astype(np.float32)


def execute_disentangled(trajectories: np.ndarray) -> np.ndarray:
    """'Executes' a trajectory of ``generate``: reads its latents back, maps them analytically."""
    flat = np.asarray(trajectories, dtype=np.float64).reshape(trajectories.shape[0], -1)
    return disentangled_end_states(flat[:, :3])
