"""Task states z = (x, y, yaw) of the object, as pure functions of a seed (paper Section 6.1).

The object is a box lying on the table, drawn uniformly from the paper's patch
x in [0.20, 0.45] m, y in [-0.30, 0.00] m, yaw in [-1.55, 1.55] rad (contracts.TASK_LOW/HIGH).
Its local x axis, the narrow side the fingers close across, points at ``yaw``.
"""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from latent_policy_common import contracts

# Object box size along its local x (narrow, grasped across), y and z, in m.
OBJECT_SIZE = (0.02, 0.04, 0.04)


def check_seed(seed: int) -> int:
    """A seed must be a non-negative integer (numpy's SeedSequence rule)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f'seed must be a non-negative integer; got {seed!r}')
    if seed < 0:
        raise ValueError(f'seed must be non-negative; got {seed}')
    return int(seed)


def sample_task_state(seed: int) -> np.ndarray:
    """The task state (x, y, yaw) for ``seed``: uniform on the patch, (3,) float64."""
    rng = np.random.default_rng(check_seed(seed))
    return rng.uniform(contracts.TASK_LOW, contracts.TASK_HIGH)


def sample_task_states(seeds: Iterable[int]) -> np.ndarray:
    """(N, 3) task states, row i equal to ``sample_task_state(seeds[i])``."""
    seeds = list(seeds)
    if len(seeds) == 0:
        raise ValueError('seeds must not be empty')
    return np.stack([sample_task_state(s) for s in seeds])


def check_task_state(task_state: np.ndarray) -> np.ndarray:
    """Validate one (3,) task state inside the patch; returns float64.  Raises ValueError."""
    z = np.asarray(task_state, dtype=np.float64)
    if z.shape != (3,) or not np.all(np.isfinite(z)):
        raise ValueError(f'task state must be 3 finite numbers (x, y, yaw); got {task_state!r}')
    if np.any(z < contracts.TASK_LOW - 1e-9) or np.any(z > contracts.TASK_HIGH + 1e-9):
        raise ValueError(f'task state {z.tolist()} outside the patch '
                         f'[{contracts.TASK_LOW.tolist()}, {contracts.TASK_HIGH.tolist()}]')
    return z


def object_pose(task_state: np.ndarray) -> tuple[tuple[float, float, float],
                                                  tuple[float, float, float, float]]:
    """Object pose for a task state: position (x, y, z of the box centre), quaternion xyzw."""
    x, y, yaw = check_task_state(task_state)
    pos = (float(x), float(y), contracts.TABLE_TOP_Z + OBJECT_SIZE[2] / 2.0)
    quat = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
    return pos, quat
