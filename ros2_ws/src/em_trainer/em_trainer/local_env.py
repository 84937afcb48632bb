"""The EM environment with the simulator and generative-model cores in this process.

Used by the ``train_policy`` CLI, the tests and the benchmarks; the em_trainer node implements
the same :class:`em_trainer.environment.Environment` over ROS services instead, and both give the
same learning curve for the same seed (the node test checks it).
"""
from __future__ import annotations

from typing import Optional

import numpy as np


class LocalEnvironment:
    """Environment over a :class:`yumi_sim_bridge.simulator.YumiSim` and (for the latent EM) a
    :class:`generative_models.model.TrajectoryModel`; ``model=None`` serves the
    trajectory-space baseline, whose actions are the trajectories themselves."""

    def __init__(self, sim, model=None, mode: str = 'kinematic'):
        self.sim, self.model, self.mode = sim, model, mode

    def reset(self, seeds: np.ndarray, render: bool) -> tuple[Optional[np.ndarray], np.ndarray]:
        return self.sim.reset_batch([int(s) for s in np.asarray(seeds).reshape(-1)], render)

    def generate(self, latents: np.ndarray) -> np.ndarray:
        if self.model is None:
            raise ValueError('no generative model: the trajectory-space baseline does not '
                             'generate')
        return self.model.generate(latents)

    def execute(self, trajectories: np.ndarray, task_states: np.ndarray):
        res = self.sim.execute(trajectories, task_states, mode=self.mode)
        return res.end_states, res.rewards, res.success
