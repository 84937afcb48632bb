"""A synthetic demonstration data set of the right shape, for development, tests and benchmarks.

Each demonstration is a minimum-jerk point-to-point motion in joint space (velocity profile
dq/T * (30 s^2 - 60 s^3 + 30 s^4), s = t / T), zero-padded after its duration T.  The joint
displacement is a smooth nonlinear function of a task state z = (x, y, yaw) drawn from the
task patch, plus a little per-demonstration noise; T is drawn too.  So the data lie near a
4-dimensional manifold, like the real demonstrations (3 task factors + duration).  The
"end states" are the goals at grasp height, pointing down: only a placeholder of the right shape.
"""
from __future__ import annotations

import numpy as np

from latent_policy_common import contracts
from latent_policy_common.dataset import Dataset

MIN_ACTIVE_STEPS = 40


def minimum_jerk_velocity(displacement: np.ndarray, active_steps: np.ndarray) -> np.ndarray:
    """(N, 7) joint displacements (rad) and (N,) durations (steps) -> (N, 7, 79) velocities."""
    disp = np.asarray(displacement, dtype=np.float64)
    steps = np.asarray(active_steps, dtype=np.float64)
    duration = steps * contracts.DT  # T (s)
    t = np.arange(contracts.NUM_STEPS) * contracts.DT
    s = t[None, :] / duration[:, None]
    profile = np.where(s < 1.0, 30.0 * s**2 - 60.0 * s**3 + 30.0 * s**4, 0.0)
    vel = disp[:, :, None] * (profile / duration[:, None])[:, None, :]
    return vel.astype(contracts.TRAJECTORY_DTYPE)


def make_synthetic_dataset(n: int, seed: int, noise: float = 0.02) -> Dataset:
    """``n`` synthetic demonstrations, fully determined by ``seed``."""
    if int(n) != n or n < 1:
        raise ValueError(f'n must be a positive integer, got {n!r}')
    rng = np.random.default_rng(seed)
    goals = rng.uniform(contracts.TASK_LOW, contracts.TASK_HIGH, (n, 3))
    u = 2.0 * (goals - contracts.TASK_LOW) / (contracts.TASK_HIGH - contracts.TASK_LOW) - 1.0
    # Fixed (seed-independent) smooth map task -> joint displacement, so every seed draws from
    # the same distribution.
    fixed = np.random.default_rng(12345)
    lin = fixed.uniform(-0.6, 0.6, (3, contracts.NUM_JOINTS))
    quad = fixed.uniform(-0.3, 0.3, (3, contracts.NUM_JOINTS))
    disp = u @ lin + np.sin(np.pi * u) @ quad + 0.3 * u[:, 2:3] * u[:, 0:1]
    disp += noise * rng.standard_normal(disp.shape)
    active = rng.integers(MIN_ACTIVE_STEPS, contracts.NUM_STEPS + 1, n).astype(np.int32)
    traj = minimum_jerk_velocity(disp, active)
    end_states = np.zeros((n, contracts.END_STATE_DIM))
    end_states[:, 0:2] = goals[:, 0:2]
    end_states[:, 2] = contracts.TABLE_TOP_Z + contracts.GRASP_HEIGHT
    end_states[:, 3] = np.pi
    end_states[:, 5] = goals[:, 2]
    meta = {'source': 'generative_models.synthetic', 'seed': int(seed), 'noise': float(noise)}
    return Dataset(trajectories=traj, goals=goals, end_states=end_states, active_steps=active,
                   metadata=meta)
