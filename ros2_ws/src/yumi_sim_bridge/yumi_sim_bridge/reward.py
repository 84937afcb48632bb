"""Terminal reward of the picking task (paper Section 6.1) and its success predicate.

The paper gives the reward only as "terminal" (Section 3, ``r(s, tau)``); this module fixes one.
The object's *grasp pose* for a task state z = (x, y, yaw) is the TCP at
(x, y, TABLE_TOP_Z + GRASP_HEIGHT) pointing straight down with TCP yaw equal to the object yaw
(end-state convention in :mod:`yumi_sim_bridge.kinematics`: yaw is the angle of the TCP x axis,
i.e. the axis the fingers close along, projected on the table).  With e_p the 3-D distance from
the end state's TCP position to the grasp position and e_yaw the wrapped yaw difference,

    r = exp(-e_p^2 / (2 sigma_p^2)) * exp(-(1 - cos e_yaw) / sigma_yaw^2)       in (0, 1],

sigma_p = POSITION_SCALE (5 cm) and sigma_yaw = YAW_SCALE (0.5 rad).  For small errors the yaw term
is exp(-e_yaw^2 / (2 sigma_yaw^2)), so r is a product of two Gaussians; the cosine form keeps it
smooth and 2*pi-periodic.  r = 1 exactly at the grasp pose and decreases strictly with either
error, and the length scales keep a usable gradient across the 25 x 30 cm patch (r = 0.61 at 5 cm,
0.14 at 10 cm, 0.011 at 15 cm).  Roll and pitch do not enter the reward.

Success: e_p <= SUCCESS_POSITION_TOLERANCE (1 cm) and |e_yaw| <= SUCCESS_YAW_TOLERANCE (0.1 rad).
"""
from __future__ import annotations

import numpy as np

from latent_policy_common import contracts

POSITION_SCALE = 0.05  # m, sigma_p of the Gaussian position term
YAW_SCALE = 0.5  # rad, sigma_yaw of the yaw term
SUCCESS_POSITION_TOLERANCE = 0.01  # m
SUCCESS_YAW_TOLERANCE = 0.1  # rad
GRASP_Z = contracts.TABLE_TOP_Z + contracts.GRASP_HEIGHT  # m, TCP height of the grasp pose

_X, _Y, _Z = 0, 1, 2
_YAW = contracts.END_STATE_FIELDS.index('yaw')


def _as_batch(arr: np.ndarray, dim: int, name: str) -> np.ndarray:
    out = np.asarray(arr, dtype=np.float64)
    if out.ndim == 1 and out.shape == (dim,):
        out = out[None]
    if out.ndim != 2 or out.shape[1] != dim:
        raise ValueError(f'{name} must have shape (N, {dim}); got {np.shape(arr)}')
    if not np.all(np.isfinite(out)):
        raise ValueError(f'{name} contain NaN or inf')
    return out


def check_task_states(task_states: np.ndarray) -> np.ndarray:
    """Validate (N, 3) task states (x, y, yaw); returns float64.  Raises ValueError."""
    return _as_batch(task_states, len(contracts.TASK_STATE_FIELDS), 'task states')


def grasp_pose(task_states: np.ndarray) -> np.ndarray:
    """The grasp pose of each task state as an end state (x, y, GRASP_Z, 0, 0, yaw), (N, 6)."""
    z = check_task_states(task_states)
    out = np.zeros((z.shape[0], contracts.END_STATE_DIM))
    out[:, _X] = z[:, 0]
    out[:, _Y] = z[:, 1]
    out[:, _Z] = GRASP_Z
    out[:, _YAW] = z[:, 2]
    return out


def errors(end_states: np.ndarray, task_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error e_p (m, 3-D distance) and wrapped yaw error e_yaw (rad) per row."""
    e = _as_batch(end_states, contracts.END_STATE_DIM, 'end states')
    z = check_task_states(task_states)
    if e.shape[0] != z.shape[0]:
        raise ValueError(f'{e.shape[0]} end states but {z.shape[0]} task states')
    goal = grasp_pose(z)
    e_p = np.linalg.norm(e[:, :3] - goal[:, :3], axis=1)
    e_yaw = contracts.wrap_angle(e[:, _YAW] - goal[:, _YAW])
    return e_p, e_yaw


def reward(end_states: np.ndarray, task_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Terminal reward r in (0, 1] and success flags for (N, 6) end states vs (N, 3) task states.

    See the module docstring for the formula; ``reward(grasp_pose(z), z)`` is (1, True).
    """
    e_p, e_yaw = errors(end_states, task_states)
    r = np.exp(-0.5 * (e_p / POSITION_SCALE) ** 2 - (1.0 - np.cos(e_yaw)) / YAW_SCALE ** 2)
    success = (e_p <= SUCCESS_POSITION_TOLERANCE) & (np.abs(e_yaw) <= SUCCESS_YAW_TOLERANCE)
    return r, success
