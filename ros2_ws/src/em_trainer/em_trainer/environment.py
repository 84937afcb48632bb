"""The trainer's view of the world: three batched calls (Algorithm 1's inner loop).

The EM core never talks to ROS or to a simulator directly.  It drives an object that
satisfies :class:`Environment`: the trainer node implements it with the ``yumi_sim`` and
``trajectory_generator`` services (ResetScenes, GenerateTrajectories, ExecuteTrajectories);
tests, benchmarks and the CLI implement it with in-process cores (e.g.
:class:`em_trainer.synthetic.SyntheticEnvironment`).

The ``check_*`` helpers validate what an implementation returns against the data contracts
(docs/design.md "Data contracts"), so a wrong shape fails loudly at the boundary instead of deep
inside the optimiser.
"""
from __future__ import annotations

from typing import Optional, Protocol, runtime_checkable

import numpy as np

from latent_policy_common import contracts


@runtime_checkable
class Environment(Protocol):
    """Batched scene reset, latent -> trajectory generation and trajectory execution."""

    def reset(self, seeds: np.ndarray, render: bool) -> tuple[Optional[np.ndarray], np.ndarray]:
        """Draw one scene per seed (uint64, (N,)).

        Returns ``(images, task_states)``: images (N, H, W, 3) uint8 RGB observations s_i, or
        None when ``render`` is false; task states z_i (N, 3) float64 (object x, y in m, yaw in
        rad).  The same seed must always give the same scene and image.
        """

    def generate(self, latents: np.ndarray) -> np.ndarray:
        """Map latent actions alpha (N, Na) float32 to trajectories tau = g(alpha), (N, 7, 79)."""

    def execute(self, trajectories: np.ndarray,
                task_states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run trajectories (N, 7, 79) from the home pose in scenes with objects at z (N, 3).

        Returns ``(end_states (N, 6), rewards (N,) in [0, 1], success (N,) bool)``.
        """


def check_reset_output(images: Optional[np.ndarray], task_states: np.ndarray, n: int,
                       render: bool) -> tuple[Optional[np.ndarray], np.ndarray]:
    """Validate ``Environment.reset`` output for ``n`` seeds; returns the arrays typed."""
    z = np.asarray(task_states, dtype=np.float64)
    if z.shape != (n, len(contracts.TASK_STATE_FIELDS)):
        raise ValueError(f'reset returned task states of shape {z.shape}; expected ({n}, 3)')
    if not np.all(np.isfinite(z)):
        raise ValueError('reset returned non-finite task states')
    if not render:
        return None, z
    if images is None:
        raise ValueError('reset(render=True) returned no images')
    img = np.asarray(images)
    if img.ndim != 4 or img.shape[0] != n or img.shape[3] != 3:
        raise ValueError(f'reset returned images of shape {img.shape}; expected ({n}, H, W, 3)')
    if img.dtype != np.uint8:
        raise ValueError(f'reset returned images of dtype {img.dtype}; expected uint8')
    return img, z


def check_execute_output(end_states: np.ndarray, rewards: np.ndarray, success: np.ndarray,
                         n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate ``Environment.execute`` output for ``n`` trajectories; returns typed arrays."""
    e = np.asarray(end_states, dtype=np.float64)
    r = np.asarray(rewards, dtype=np.float64)
    s = np.asarray(success, dtype=bool)
    if e.shape != (n, contracts.END_STATE_DIM):
        raise ValueError(f'execute returned end states of shape {e.shape}; expected ({n}, 6)')
    if r.shape != (n,) or s.shape != (n,):
        raise ValueError(
            f'execute returned rewards {r.shape} / success {s.shape}; expected ({n},)')
    if not np.all(np.isfinite(r)):
        raise ValueError('execute returned non-finite rewards')
    return e, r, s
