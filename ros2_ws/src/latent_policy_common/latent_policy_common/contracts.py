"""The one source of truth for every constant shared between packages.

docs/design.md "Data contracts": a trajectory is a float32 array (7, 79) of right-arm joint
velocities in rad/s, joints in chain order, steps of 0.1 s, zero-padded at the end, flattened
joint-major to 553 values.  End states are (x, y, z, roll, pitch, yaw) of the right TCP in the
world frame; the metrics use (x, y, yaw).  Task states z are the object's (x, y, yaw) drawn
uniformly from the paper's 750 cm^2 x 3.1 rad patch (Section 6.1).
"""
from __future__ import annotations

import math

import numpy as np

# --- Trajectory (docs/design.md, paper Section 6.1: 79 steps at 10 Hz) ---------------------------
NUM_JOINTS = 7
NUM_STEPS = 79
DT = 0.1  # seconds per step (10 Hz)
TRAJECTORY_SHAPE = (NUM_JOINTS, NUM_STEPS)
TRAJECTORY_DIM = NUM_JOINTS * NUM_STEPS  # 553, flattened joint-major
TRAJECTORY_DTYPE = np.float32

# Right arm, physical chain order (ABB axes 1, 2, 7, 3, 4, 5, 6).
JOINT_NAMES = (
    'yumi_joint_1_r',
    'yumi_joint_2_r',
    'yumi_joint_7_r',
    'yumi_joint_3_r',
    'yumi_joint_4_r',
    'yumi_joint_5_r',
    'yumi_joint_6_r',
)
# Position limits (rad) and velocity limits (rad/s), same order (yumi_description URDF).
JOINT_LOWER = np.array([-2.94088, -2.50455, -2.94088, -2.15548, -5.06145, -1.53589, -3.99680])
JOINT_UPPER = np.array([2.94088, 0.75922, 2.94088, 1.39626, 5.06145, 2.40855, 3.99680])
JOINT_VELOCITY_LIMIT = np.array([3.14159, 3.14159, 3.14159, 3.14159, 6.98132, 6.98132, 6.98132])

# The fixed home ("ready") pose: TCP at (0.325, -0.15, 0.20) pointing down, yaw 0 (within 1e-5 m
# and 1e-4 rad).  Found by moving the ready pose of shared/notes/yumi.md (79.7, -101.5, -77.9,
# 37.9, 28.2, -88.0, 47.3 deg, whose yumi_joint_5_r sat on its lower limit) along its self-motion
# manifold (the arm angle: null-space steps of the TCP Jacobian, re-projected by DLS IK) to the
# point that best keeps the demonstrations inside the limits.  Joint margins to the nearest limit
# (rad): 1.648, 1.215, 1.339, 0.737, 4.402, 0.318, 2.786.  From it the planner's stepwise IK
# (yumi_sim_bridge.demonstrations) solves a 26 x 31 x 32 grid over the whole task patch and 15750
# random goals in one solution family (largest joint change between neighbouring grid goals
# 0.2 rad), with every demonstration >= 0.26 rad inside every limit and the TCP >= 0.0348 m above
# the table; demonstrations plus N(0, 0.02) rad/s noise clip in 0 of 20000 cases (60% before).
HOME_POSE_DEG = (74.09, -73.87, -91.78, 37.80, 37.79, -69.79, 69.38)
HOME_POSE = np.deg2rad(np.array(HOME_POSE_DEG))

# --- End state ------------------------------------------------------------------------------
END_STATE_FIELDS = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
END_STATE_DIM = len(END_STATE_FIELDS)
# The end-state factors the metrics use (N_s = 3: object position x, y and picking angle).
METRIC_COMPONENTS = ('x', 'y', 'yaw')
METRIC_COMPONENT_INDICES = tuple(END_STATE_FIELDS.index(c) for c in METRIC_COMPONENTS)

# --- Task state z (paper Section 6.1: 750 cm^2 x 3.1 rad) -----------------------------------
TASK_STATE_FIELDS = ('x', 'y', 'yaw')
TASK_X_RANGE = (0.20, 0.45)  # m
TASK_Y_RANGE = (-0.30, 0.00)  # m
TASK_YAW_RANGE = (-1.55, 1.55)  # rad
TASK_LOW = np.array([TASK_X_RANGE[0], TASK_Y_RANGE[0], TASK_YAW_RANGE[0]])
TASK_HIGH = np.array([TASK_X_RANGE[1], TASK_Y_RANGE[1], TASK_YAW_RANGE[1]])
TABLE_TOP_Z = 0.0  # m, world frame
GRASP_HEIGHT = 0.035  # m: TCP height above the table top for a top-down grasp

# --- Latent priors (paper Section 5.1) --------------------------------------------------------
PRIOR_NORMAL = 'normal'    # beta-VAE: N(0, I)
PRIOR_UNIFORM = 'uniform'  # InfoGAN: U(-1, 1)
PRIORS = (PRIOR_NORMAL, PRIOR_UNIFORM)
# Half-width a of the intervention range [-a, a] for DiP/DiR (Appendix B): 1.5 for N(0, 1),
# the prior's support (1) for U(-1, 1).
INTERVENTION_RANGE = {PRIOR_NORMAL: 1.5, PRIOR_UNIFORM: 1.0}


def sample_prior(prior: str, n: int, latent_dim: int, rng: np.random.Generator) -> np.ndarray:
    """Draw (n, latent_dim) float32 latents from a named prior."""
    if prior == PRIOR_NORMAL:
        out = rng.standard_normal((n, latent_dim))
    elif prior == PRIOR_UNIFORM:
        out = rng.uniform(-1.0, 1.0, (n, latent_dim))
    else:
        raise ValueError(f'unknown prior {prior!r}; expected one of {PRIORS}')
    return out.astype(np.float32)


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def check_trajectories(traj: np.ndarray) -> np.ndarray:
    """Validate a batch against the contract; returns it as float32 (N, 7, 79).

    Raises ValueError with a message a user can act on.
    """
    arr = np.asarray(traj)
    if arr.ndim == 2 and arr.shape == TRAJECTORY_SHAPE:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != TRAJECTORY_SHAPE:
        raise ValueError(
            f'trajectories must have shape (N, {NUM_JOINTS}, {NUM_STEPS}); got {arr.shape}')
    if arr.shape[0] == 0:
        raise ValueError('empty trajectory batch')
    if not np.all(np.isfinite(arr)):
        raise ValueError('trajectories contain NaN or inf')
    return arr.astype(TRAJECTORY_DTYPE, copy=False)
