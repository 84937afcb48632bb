"""A small self-contained stand-in for the simulator + generative model (tests, benchmarks).

It follows the same contracts as the real graph, so the EM core cannot tell the difference:

* Scenes: the task state z = (x, y, yaw) is drawn uniformly from the paper's patch
  (contracts.TASK_LOW/HIGH) by ``np.random.default_rng(seed)``; the observation image is a
  top-down rendering of a coloured elongated blob on a fixed textured background.  The blob's
  pixel position encodes (x, y); its orientation and colour encode yaw (yaw in [-1.55, 1.55]
  lies inside (-pi/2, pi/2), so orientation alone is unambiguous; colour helps the CNN).
* Generator g(alpha): a fixed random smooth map latent -> joint displacement dq (7,), shaped in
  time by a bell velocity profile over the first ``ACTIVE_STEPS`` steps, plus a zero-integral
  wiggle, zero-padded to 79 steps (float32 (N, 7, 79), rad/s).
* Execution: like the kinematic simulator, the end state depends only on the integrated joint
  displacement dq = sum_t tau[:, t] * DT (clipped to +-3 rad), through a smooth nonlinear
  "forward kinematics" whose home (dq = 0) is the centre of the patch.
* Reward (terminal, in [0, 1]): exp(-d^2 / (2 * 0.05^2)) * exp(-e_yaw^2 / (2 * 0.3^2)) with d
  the xy distance (m) between TCP and object and e_yaw the wrapped yaw error; success when
  d < 0.03 m and |e_yaw| < 0.15 rad.

With Na >= 3 latents from the prior cover the whole patch; with Na = 2 they cannot reach every
(x, y, yaw), like a generative model with poor recall.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from latent_policy_common import contracts

ACTIVE_STEPS = 60
POSITION_SIGMA = 0.05  # m
YAW_SIGMA = 0.3  # rad
SUCCESS_DISTANCE = 0.03  # m
SUCCESS_YAW = 0.15  # rad
_CENTRE = 0.5 * (contracts.TASK_LOW + contracts.TASK_HIGH)


def _profiles() -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(contracts.NUM_STEPS, dtype=np.float64)
    bell = np.where(t < ACTIVE_STEPS, np.sin(np.pi * t / ACTIVE_STEPS) ** 2, 0.0)
    wiggle = np.where(t < ACTIVE_STEPS, np.sin(2.0 * np.pi * t / ACTIVE_STEPS) * bell, 0.0)
    bell = bell / (bell.sum() * contracts.DT)  # integrates to 1 rad per unit displacement
    return bell, wiggle  # wiggle sums to exactly 0 (odd about the midpoint)


def forward_kinematics(dq: np.ndarray) -> np.ndarray:
    """Synthetic end state (N, 6) = (x, y, z, roll, pitch, yaw) from joint displacements (N, 7)."""
    dq = np.asarray(dq, dtype=np.float64)
    out = np.empty((dq.shape[0], contracts.END_STATE_DIM))
    out[:, 0] = _CENTRE[0] + 0.2 * np.tanh(0.8 * dq[:, 0] + 0.1 * dq[:, 1] * dq[:, 3])
    out[:, 1] = _CENTRE[1] + 0.22 * np.tanh(0.8 * dq[:, 1] - 0.1 * dq[:, 0] ** 2)
    out[:, 2] = contracts.GRASP_HEIGHT + 0.03 * np.tanh(dq[:, 2]) ** 2 + 0.02 * np.tanh(dq[:, 3])
    out[:, 3] = 0.1 * np.tanh(dq[:, 4])
    out[:, 4] = 0.1 * np.tanh(dq[:, 5])
    out[:, 5] = 2.0 * np.tanh(0.6 * dq[:, 6] + 0.1 * dq[:, 4])
    return out


def reward_and_success(end_states: np.ndarray, task_states: np.ndarray,
                       position_sigma: float = POSITION_SIGMA,
                       yaw_sigma: float = YAW_SIGMA) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic terminal reward in [0, 1] and success flag (see module docstring)."""
    d = np.linalg.norm(end_states[:, :2] - task_states[:, :2], axis=1)
    e_yaw = contracts.wrap_angle(end_states[:, 5] - task_states[:, 2])
    reward = (np.exp(-d ** 2 / (2.0 * position_sigma ** 2))
              * np.exp(-e_yaw ** 2 / (2.0 * yaw_sigma ** 2)))
    success = (d < SUCCESS_DISTANCE) & (np.abs(e_yaw) < SUCCESS_YAW)
    return reward, success


def render_scenes(task_states: np.ndarray, size: int = 64) -> np.ndarray:
    """Top-down RGB uint8 images (N, size, size, 3) of blobs at task states (N, 3)."""
    z = np.asarray(task_states, dtype=np.float64)
    n = z.shape[0]
    margin = 0.12 * size
    span = size - 2.0 * margin
    rel = (z[:, :2] - contracts.TASK_LOW[:2]) / (contracts.TASK_HIGH[:2] - contracts.TASK_LOW[:2])
    row_c = margin + rel[:, 0] * span  # image rows follow x
    col_c = margin + rel[:, 1] * span  # image columns follow y
    yaw = z[:, 2]
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float64) + 0.5
    dr = rows[None] - row_c[:, None, None]
    dc = cols[None] - col_c[:, None, None]
    c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
    along = c * dr + s * dc
    across = -s * dr + c * dc
    a, b = 0.13 * size, 0.05 * size
    radius = np.sqrt((along / a) ** 2 + (across / b) ** 2)
    alpha = np.clip((1.15 - radius) / 0.3, 0.0, 1.0)[..., None]  # soft edge
    hue = ((yaw - contracts.TASK_LOW[2]) / (contracts.TASK_HIGH[2] - contracts.TASK_LOW[2]))
    colour = np.stack([230.0 * hue, 60.0 + 120.0 * (1.0 - np.abs(2.0 * hue - 1.0)),
                       230.0 * (1.0 - hue)], axis=1)[:, None, None, :]
    checker = ((rows // max(1, size // 8) + cols // max(1, size // 8)) % 2)[None, ..., None]
    background = 90.0 + 20.0 * checker + np.zeros((n, size, size, 3))
    img = (1.0 - alpha) * background + alpha * colour
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


class SyntheticEnvironment:
    """In-process :class:`em_trainer.environment.Environment` for tests and benchmarks.

    Args:
        latent_dim: Na, the generator's latent size.
        prior: contracts.PRIOR_NORMAL or PRIOR_UNIFORM; scales the generator so the prior's
            typical set covers the task patch.
        image_size: side of the square observation images (pixels).
        seed: seed of the fixed random generator weights (not of the scenes: those come from
            the seeds passed to ``reset``).
        position_sigma, yaw_sigma: widths of the reward's Gaussian factors (m, rad).
    """

    def __init__(self, latent_dim: int = 3, prior: str = contracts.PRIOR_UNIFORM,
                 image_size: int = 64, seed: int = 0, position_sigma: float = POSITION_SIGMA,
                 yaw_sigma: float = YAW_SIGMA) -> None:
        if position_sigma <= 0.0 or yaw_sigma <= 0.0:
            raise ValueError('position_sigma and yaw_sigma must be > 0')
        self.position_sigma = float(position_sigma)
        self.yaw_sigma = float(yaw_sigma)
        if latent_dim < 1:
            raise ValueError(f'latent_dim must be >= 1; got {latent_dim}')
        if prior not in contracts.PRIORS:
            raise ValueError(f'unknown prior {prior!r}; expected one of {contracts.PRIORS}')
        self.latent_dim = latent_dim
        self.prior = prior
        self.image_size = image_size
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0xE3]))
        # Latent -> 3 effective displacements (x-, y-, yaw-joints): orthonormal rows scaled so
        # the image of the prior's support contains the patch's pre-image (radius ~2.3).
        k = min(3, latent_dim)
        basis, _ = np.linalg.qr(rng.standard_normal((latent_dim, latent_dim)))
        self._rot = np.zeros((3, latent_dim))
        self._rot[:k] = basis[:k]
        self._scale = 2.5 if prior == contracts.PRIOR_UNIFORM else 1.3
        self._w_nonlin = rng.standard_normal((3, latent_dim)) / np.sqrt(latent_dim)
        self._w_other = rng.standard_normal((4, latent_dim)) / np.sqrt(latent_dim)
        self._w_wiggle = rng.standard_normal((7, latent_dim)) / np.sqrt(latent_dim)
        self._bell, self._wiggle = _profiles()

    def reset(self, seeds: np.ndarray, render: bool) -> tuple[Optional[np.ndarray], np.ndarray]:
        seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
        low, high = contracts.TASK_LOW, contracts.TASK_HIGH
        z = (np.stack([np.random.default_rng(int(s)).uniform(low, high) for s in seeds])
             if seeds.size else np.zeros((0, 3)))
        images = render_scenes(z, self.image_size) if render else None
        return images, z

    def latent_to_displacement(self, latents: np.ndarray) -> np.ndarray:
        """The generator's joint displacement dq (N, 7) for latents (N, Na)."""
        a = np.asarray(latents, dtype=np.float64)
        e = self._scale * a @ self._rot.T + 0.2 * np.sin(2.0 * a @ self._w_nonlin.T)
        dq = np.zeros((a.shape[0], contracts.NUM_JOINTS))
        dq[:, 0], dq[:, 1], dq[:, 6] = e[:, 0], e[:, 1], e[:, 2]
        dq[:, 2:6] = 0.3 * np.tanh(a @ self._w_other.T)
        return dq

    def generate(self, latents: np.ndarray) -> np.ndarray:
        a = np.asarray(latents, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.latent_dim:
            raise ValueError(f'latents must be (N, {self.latent_dim}); got {a.shape}')
        dq = self.latent_to_displacement(a)
        wig = 0.2 * np.tanh(a @ self._w_wiggle.T)
        traj = dq[:, :, None] * self._bell + wig[:, :, None] * self._wiggle
        return traj.astype(contracts.TRAJECTORY_DTYPE)

    def execute(self, trajectories: np.ndarray,
                task_states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        traj = contracts.check_trajectories(trajectories).astype(np.float64)
        z = np.asarray(task_states, dtype=np.float64)
        if z.shape != (traj.shape[0], 3):
            raise ValueError(f'task_states must be ({traj.shape[0]}, 3); got {z.shape}')
        dq = np.clip(traj.sum(axis=2) * contracts.DT, -3.0, 3.0)
        end = forward_kinematics(dq)
        reward, success = reward_and_success(end, z, self.position_sigma, self.yaw_sigma)
        return end, reward, success
