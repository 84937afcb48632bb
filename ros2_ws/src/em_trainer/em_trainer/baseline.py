"""Trajectory-space baseline for the data-efficiency claim (paper Section 1).

The same trust-region bandit optimiser as the latent EM -- eq. (5) E-step on q(tau | z), eq. (6)
M-step on the image policy pi(tau | s), the same value function, scene seeds, episode budget and
reward -- but the action is the 553-dim joint-major trajectory itself and there is no
generative model: the "generate" step is the identity followed by a clip of every velocity to
+-contracts.JOINT_VELOCITY_LIMIT (:class:`em_trainer.actions.TrajectoryActionSpace`).  Both
Gaussians start at the zero trajectory (the arm stays at home) with std
``EMConfig.init_std`` (default ``em.INIT_STD_TRAJECTORY``, 0.5 rad/s per element).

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
    """``config`` switched to the trajectory-space baseline (other fields kept unless given)."""
    return dataclasses.replace(config, method=METHOD_TRAJECTORY_SPACE, **overrides)


def run_baseline(env: Environment, config: EMConfig, run_dir: str | os.PathLike,
                 on_iteration: Optional[Callable[[IterationLog], None]] = None,
                 on_episodes: Optional[Callable[[EpisodeBatch], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> dict[str, Any]:
    """:func:`em_trainer.runs.run_training` with ``config`` switched to the baseline."""
    return run_training(env, trajectory_space_config(config), run_dir, on_iteration,
                        on_episodes, should_stop)
