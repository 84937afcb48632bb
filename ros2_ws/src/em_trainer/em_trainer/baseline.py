"""Trajectory-space baseline for the data-efficiency claim (paper Section 1).

The same trust-region bandit optimiser as the latent EM -- eq. (5) E-step on q(tau | z), eq. (6)
M-step on the image policy pi(tau | s), the same value function, scene seeds, episode budget and
reward -- but no generative model: the action is the trajectory itself or a few basis weights
per joint (:class:`em_trainer.actions.TrajectoryActionSpace`), clipped to
+-contracts.JOINT_VELOCITY_LIMIT.  Both Gaussians start at the zero trajectory (the arm stays
at home).  Two kinds (``EMConfig.trajectory_basis``; the campaign profile's ``baseline.kinds``):

* ``'white'`` (v1, the default): the 553 velocities themselves, so the policy's noise is white
  in time, std ``em.INIT_STD_TRAJECTORY`` (0.5 rad/s) per velocity at the start.
* ``'rbf<K>'`` (em_config ``'rbf<K>'``): K Gaussian radial-basis weights per joint
  (:func:`em_trainer.actions.rbf_basis`), 7 K actions: the noise is smooth and correlated over
  about 78 / (K - 1) steps, the kind of exploration direct policy search over movement
  primitives (DMP / ProMP weights) uses, with the same optimiser, so the comparison isolates the
  action representation.  Its initial weight std gives each joint's displacement the spread the
  white baseline starts with (:func:`em_trainer.actions.displacement_matched_std`: 0.086 for
  K = 8).  Why not CMA-ES: the task is contextual (the object's pose changes every episode and
  the policy maps the image to an action); a context-free search would look for one
  trajectory for every scene, a different problem.

Compare runs by ``episodes_to_target`` (the cumulative episodes at which the batch mean reward
first reaches ``reward_target``) on the same environment.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any, Callable, Optional

from em_trainer.em import METHOD_TRAJECTORY_SPACE, EMConfig, EpisodeBatch, IterationLog
from em_trainer.environment import Environment
from em_trainer.runs import run_training


def trajectory_space_config(config: EMConfig, **overrides: Any) -> EMConfig:
    """``config`` switched to the trajectory-space baseline (other fields kept unless given;
    ``trajectory_basis=K`` for the kind 'rbf<K>')."""
    return dataclasses.replace(config, method=METHOD_TRAJECTORY_SPACE, **overrides)


def run_baseline(env: Environment, config: EMConfig, run_dir: str | os.PathLike,
                 on_iteration: Optional[Callable[[IterationLog], None]] = None,
                 on_episodes: Optional[Callable[[EpisodeBatch], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> dict[str, Any]:
    """:func:`em_trainer.runs.run_training` with ``config`` switched to the baseline."""
    return run_training(env, trajectory_space_config(config), run_dir, on_iteration,
                        on_episodes, should_stop)
