"""Batched kinematics of the right YuMi arm in numpy (float64): FK, end states, Jacobian, IK.

Also the kinematic execution of trajectory batches (docs/design.md "Execution", kinematic mode):
from ``contracts.HOME_POSE``, q_{t+1} = clip(q_t + qdot_t * DT, JOINT_LOWER, JOINT_UPPER), done for
all trajectories at once (the only Python loops run over chunks and time steps, never over
trajectories).

End-state convention (x, y, z, roll, pitch, yaw)
-----------------------------------------------
(x, y, z) is the TCP (link ``yumi_tcp_r``) in the world frame.  The orientation is that of the
*grasp frame* G = R_tcp Ry(pi), the TCP frame turned half a turn about its y axis so that G's z
axis points up when the tool points down, and G's x axis is the x axis of ``gripper_r_base`` (the
axis the fingers close along; the gripper base sits at Rz(pi) on link_7).  (roll, pitch, yaw) are
G's URDF/ZYX angles, G = Rz(yaw) Ry(pitch) Rx(roll).  Hence:

* yaw = atan2(-R_tcp[1, 0], -R_tcp[0, 0]) is the angle of the finger axis projected on the
  table, well defined whenever the tool points roughly down; HOME_POSE has yaw 0;
* (roll, pitch) = (0, 0) means pointing straight down; they measure the tilt away from it.

The grasp pose of an object at yaw psi is therefore R_tcp = Rz(psi) Ry(pi).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import threading

import numpy as np

from latent_policy_common import contracts
from yumi_sim_bridge.urdf_model import ArmChain

NUM_PATH_POINTS = contracts.NUM_STEPS + 1  # q_0 (home) .. q_79
STATUS_JOINT_LIMIT = 1  # item_status bit: a joint was clipped to its position limit
STATUS_BELOW_TABLE = 2  # item_status bit: the TCP went below the table top at some q_t
_CHUNK = 512  # trajectories per chunk: keeps the working set in cache
_BLOCK = 8 * _CHUNK  # trajectories per thread-pool task (FK of their q_79 in one go)
_CERTIFY_EVERY = 4  # steps between TCP-height evaluations of the table check
# Checkpoints q_L of the table check (L = 0, 4, .., 76, 79) and the steps strictly inside each
# segment between consecutive ones (0 pads segments with fewer steps).
_SEGMENTS = np.unique(np.r_[np.arange(0, NUM_PATH_POINTS, _CERTIFY_EVERY), contracts.NUM_STEPS])
_INTERIOR = np.array([[t if t < hi else 0 for t in range(lo + 1, lo + _CERTIFY_EVERY)]
                      for lo, hi in zip(_SEGMENTS[:-1], _SEGMENTS[1:])])
_WEIGHT_REL = 1e-5  # relative inflation of the float32 segment weights (their error <= ~1e-6)
_F32_HEIGHT_TOL = 1e-4  # m: bound on |float32 - float64 TCP height| (tested with a margin)
_FLIP = np.diag([-1.0, 1.0, -1.0])  # Ry(pi): TCP frame <-> grasp frame


def _cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of an array (numpy; the one place FK takes its trigonometry from).

    numpy's float64 cos/sin are scalar libm here (~9-14 ns per value) and dominate FK; its
    float32 ones are SIMD (~1 ns), which the table check uses (_below_table_at).  torch's
    vectorised kernels are ~10x faster in isolation, but showed intermittent 100x stalls inside
    execute_kinematic on this 2-core machine, so they are not used (README, Execution).
    """
    return np.cos(x), np.sin(x)


def rot_z(angle: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about z."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def grasp_rotation(yaw: np.ndarray) -> np.ndarray:
    """TCP rotation pointing straight down with its finger axis at ``yaw``: Rz(yaw) Ry(pi)."""
    return rot_z(yaw) @ _FLIP


def end_state_from_transform(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(N, 6) end states from TCP positions (N, 3) and rotations (N, 3, 3) (module docstring)."""
    pos = np.asarray(pos, dtype=np.float64)
    rot = np.asarray(rot, dtype=np.float64)
    out = np.empty(pos.shape[:-1] + (6,))
    out[..., :3] = pos
    # G = R Ry(pi) has columns (-x, y, -z) of R.
    out[..., 3] = np.arctan2(rot[..., 2, 1], -rot[..., 2, 2])
    out[..., 4] = np.arcsin(np.clip(rot[..., 2, 0], -1.0, 1.0))
    out[..., 5] = np.arctan2(-rot[..., 1, 0], -rot[..., 0, 0])
    return out


def rotation_from_end_state(rpy: np.ndarray) -> np.ndarray:
    """Inverse of the orientation part of :func:`end_state_from_transform`: (N, 3) -> R_tcp."""
    rpy = np.asarray(rpy, dtype=np.float64)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    rx = np.zeros(rpy.shape[:-1] + (3, 3))
    rx[..., 0, 0] = 1.0
    rx[..., 1, 1], rx[..., 1, 2], rx[..., 2, 1], rx[..., 2, 2] = cr, -sr, sr, cr
    ry = np.zeros_like(rx)
    ry[..., 1, 1] = 1.0
    ry[..., 0, 0], ry[..., 0, 2], ry[..., 2, 0], ry[..., 2, 2] = cp, sp, -sp, cp
    return rot_z(y) @ ry @ rx @ _FLIP


def _rotate_columns(t: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
    """In place: t <- t Rz(q) for (N, 3, 4) affine transforms, given cos/sin of q."""
    col0 = t[:, :, 0].copy()
    col1 = t[:, :, 1]
    t[:, :, 0] = col0 * c[:, None] + col1 * s[:, None]
    t[:, :, 1] = col1 * c[:, None] - col0 * s[:, None]


def _sparse_terms(m: np.ndarray) -> list[list[tuple[int, float]]]:
    """For each column k of a constant (4, 4) affine matrix, its nonzero (row, factor) terms."""
    return [[(i, float(m[i, k])) for i in range(4) if m[i, k] != 0.0] for k in range(4)]


def _times_constant(row: list, terms: list[list[tuple[int, float]]]) -> list:
    """Row vector (4 entries, arrays or floats) times a constant affine matrix (_sparse_terms).

    The terms are summed in row order, as a dense product would; a dropped term is an exact
    zero and a factor of +-1 is exact, so the result equals the dense sum bit for bit.
    """
    out = []
    for col in terms:
        acc = None
        for i, f in col:
            if f == 1.0:
                term, sign = row[i], 1.0
            elif f == -1.0:
                term, sign = row[i], -1.0
            else:
                term, sign = row[i] * f, 1.0
            if acc is None:
                acc = term if sign > 0 else -term
            else:
                acc = acc + term if sign > 0 else acc - term
        out.append(0.0 if acc is None else acc)
    return out


_TINY = 1e-9  # link-matrix entries below this are rounding of cos(pi/2) (tcp_height_fast)


def _lean_terms(m: np.ndarray) -> list:
    """Columns 0-2 of a constant affine matrix as ('perm', (row, sign)) after dropping entries
    below _TINY (each must then be a single +-1), column 3 as ('sum', [(row, factor), ..])."""
    out = []
    for k in range(3):
        nz = [(i, float(m[i, k])) for i in range(3) if abs(m[i, k]) >= _TINY]
        if len(nz) != 1 or abs(abs(nz[0][1]) - 1.0) > _TINY:
            raise ValueError('link rotations must be signed permutations up to rounding')
        out.append(('perm', (nz[0][0], 1.0 if nz[0][1] > 0 else -1.0)))
    terms = [(i, float(m[i, 3])) for i in (3, 0, 1, 2) if abs(m[i, 3]) >= _TINY]
    out.append(('sum', terms))
    return out


class ArmKinematics:
    """Forward/inverse kinematics of the right arm described by an :class:`ArmChain`."""

    def __init__(self, chain: ArmChain):
        self.chain = chain
        self._first = (chain.base @ chain.origins[0])[:3]   # (3, 4) world -> joint 1 frame
        self._links = chain.origins[1:]                      # (6, 4, 4)
        self._tool = chain.tool                              # (4, 4)
        # Row 2 (z) of world -> joint-1 frame, for the TCP-height-only FK.
        self._z_row = (chain.base @ chain.origins[0])[2].copy()
        # TCP in the joint-7 frame: q7 turns about an axis through the TCP, so z ignores it.
        if not np.allclose(self._tool[:2, 3], 0.0):
            raise ValueError('the TCP must lie on link_7 z (the last joint axis)')
        self._tcp_in_7 = self._tool[:, 3].copy()
        # reach[j] bounds the distance from joint j's axis to the TCP for every configuration
        # (sum of the link offsets after it; the TCP lies on joint 7's axis).  Moving joint j by
        # dq moves the TCP by at most reach[j] * |dq|: the table check's certificate.
        offsets = [np.linalg.norm(o[:3, 3]) for o in self._links] + [
            np.linalg.norm(self._tool[:3, 3])]
        reach = np.array([sum(offsets[j:]) for j in range(contracts.NUM_JOINTS)])
        reach[-1] = 0.0
        self.reach = reach
        # Row-vector times constant link matrix, with the exact zeros of the link matrices
        # dropped and factors of +-1 applied as sign only: bit-identical to the dense sums
        # ((a m0k + b m1k) + c m2k) + d m3k, at a third of the operations (_sparse_terms).
        self._link_terms = [_sparse_terms(m) for m in self._links] + [_sparse_terms(self._tool)]
        self._lean_terms = [_lean_terms(m) for m in self._links]
        tool = _lean_terms(self._tool)
        if tool[:3] != [('perm', (0, 1.0)), ('perm', (1, 1.0)), ('perm', (2, 1.0))] or \
                sorted(i for i, _ in tool[3][1]) != [2, 3]:
            raise ValueError('the tool transform must be a translation along link_7 z')
        self._lean_tool_z = dict(tool[3][1])[2]

    def _fk_columns(self, q: list[np.ndarray]) -> list[list[np.ndarray]]:
        """TCP transform as nested lists t[row][col] (3 x 4) of arrays, from per-joint arrays."""
        t = [[float(v) for v in row] for row in self._first]
        for j in range(contracts.NUM_JOINTS):
            c, s = _cos_sin(q[j])
            for row in t:  # row <- row Rz(q_j)
                row[0], row[1] = row[0] * c + row[1] * s, row[1] * c - row[0] * s
            terms = self._link_terms[j]
            t = [_times_constant(row, terms) for row in t]
        return t

    # --- forward kinematics ------------------------------------------------------------------
    def joint_frames(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint frames and TCP for (N, 7) configurations.

        Returns ``frames`` (N, 7, 3, 4): joint j's frame (axis = its z column, origin = its last
        column) in the world, and ``tcp`` (N, 3, 4).
        """
        q = np.asarray(q, dtype=np.float64)
        n = q.shape[0]
        c, s = _cos_sin(q)
        frames = np.empty((n, contracts.NUM_JOINTS, 3, 4))
        t = np.broadcast_to(self._first, (n, 3, 4)).copy()
        for j in range(contracts.NUM_JOINTS):
            frames[:, j] = t
            _rotate_columns(t, c[:, j], s[:, j])
            nxt = self._links[j] if j + 1 < contracts.NUM_JOINTS else self._tool
            t = t @ nxt
        return frames, t

    def fk(self, q: np.ndarray) -> np.ndarray:
        """TCP transforms (N, 3, 4) (rotation | position) for (N, 7) configurations."""
        q = np.asarray(q, dtype=np.float64)
        t = self._fk_columns([q[:, j] for j in range(contracts.NUM_JOINTS)])
        out = np.empty((q.shape[0], 3, 4))
        for r in range(3):
            for k in range(4):
                out[:, r, k] = t[r][k]
        return out

    def end_states(self, q: np.ndarray) -> np.ndarray:
        """(N, 6) end states (module docstring) for (N, 7) configurations."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        t = self._fk_columns([q[:, j] for j in range(contracts.NUM_JOINTS)])
        out = np.empty((q.shape[0], 6))
        for r in range(3):
            out[:, r] = t[r][3]
        # as end_state_from_transform: G = R Ry(pi) has columns (-x, y, -z) of R
        out[:, 3] = np.arctan2(t[2][1], -t[2][2])
        out[:, 4] = np.arcsin(np.clip(t[2][0], -1.0, 1.0))
        out[:, 5] = np.arctan2(-t[1][0], -t[0][0])
        return out

    def tcp_height(self, q: np.ndarray) -> np.ndarray:
        """World z of the TCP for configurations (..., 7); cheaper than :meth:`fk`."""
        q = np.asarray(q, dtype=np.float64)
        return self.tcp_height_of_joints([q[..., j] for j in range(contracts.NUM_JOINTS)])

    def tcp_height_of_joints(self, joints: list[np.ndarray]) -> np.ndarray:
        """:meth:`tcp_height` from one array per joint (all of one shape; joint 7 unused)."""
        r = [float(v) for v in self._z_row]
        for j in range(contracts.NUM_JOINTS - 1):
            c, s = _cos_sin(joints[j])
            r[0], r[1] = r[0] * c + r[1] * s, r[1] * c - r[0] * s  # row vector times Rz(q_j)
            r = _times_constant(r, self._link_terms[j])
        # Rz(q_7) leaves the TCP (on joint 7's axis) in place
        out = _times_constant(r, self._link_terms[-1])[3]
        return np.broadcast_to(out, np.shape(joints[0])) if np.ndim(out) == 0 else out

    def tcp_height_fast(self, joints: list[np.ndarray]) -> np.ndarray:
        """:meth:`tcp_height_of_joints` from float32 arrays, leaner: the link matrices' entries
        below _TINY (cos(pi/2) rounding, ~5e-12) are dropped and their +-1 entries become a
        relabelling with a sign, so a joint costs a rotation and its offsets.  Within
        _F32_HEIGHT_TOL / 10 of the float64 height (tested); the table check's fast path."""
        vals = [float(v) for v in self._z_row]  # row entries: value = sign * array
        signs = [1.0, 1.0, 1.0, 1.0]
        for j in range(contracts.NUM_JOINTS - 1):
            c, s = _cos_sin(joints[j])
            a0, a1 = vals[0], vals[1]
            same = signs[0] * signs[1] > 0
            t, u = a0 * c, a1 * s
            v, w = a1 * c, a0 * s
            new0, new1 = (t + u if same else t - u), (v - w if same else v + w)
            row = [(new0, signs[0]), (new1, signs[1]), (vals[2], signs[2]), (vals[3], signs[3])]
            vals, signs = self._apply_lean(row, self._lean_terms[j])
        (a2, s2), (a3, s3) = (vals[2], signs[2]), (vals[3], signs[3])
        f = self._lean_tool_z
        return a3 * s3 + a2 * (s2 * f)

    @staticmethod
    def _apply_lean(row, lean):
        vals, signs = [], []
        for kind, terms in lean:
            if kind == 'perm':
                i, sign = terms
                vals.append(row[i][0])
                signs.append(row[i][1] * sign)
            else:  # offset column: sum of f_i * row_i with the unit term first
                acc = None
                for i, f in terms:
                    a, sign = row[i]
                    term = a * (f * sign) if f * sign != 1.0 else a
                    acc = term if acc is None else acc + term
                vals.append(acc)
                signs.append(1.0)
        return vals, signs

    # --- inverse kinematics ------------------------------------------------------------------
    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometric Jacobian (N, 6, 7) (linear; angular) of the TCP, and the TCP (N, 3, 4)."""
        frames, tcp = self.joint_frames(q)
        axes = frames[:, :, :, 2]
        lever = tcp[:, None, :, 3] - frames[:, :, :, 3]
        jac = np.concatenate([np.cross(axes, lever), axes], axis=2).transpose(0, 2, 1)
        return jac, tcp

    def solve_ik(self, q_start: np.ndarray, positions: np.ndarray, rotations: np.ndarray,
                 iterations: int = 50, damping: float = 1e-3, tol: float = 1e-10,
                 margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Batched damped-least-squares IK from ``q_start`` (N, 7) to TCP poses.

        dq = J^T (J J^T + damping^2 I)^-1 e, with e the position error and the orientation
        error 0.5 * sum_k R[:, k] x R_goal[:, k]; q stays clipped to the joint limits shrunk by
        ``margin`` (rad), and the redundant degree of freedom absorbs the clipping.
        Returns (q (N, 7), residual (N,) = max(|e_p| in m, |e_o| in rad)).
        """
        q = np.array(q_start, dtype=np.float64)
        positions = np.asarray(positions, dtype=np.float64)
        rotations = np.asarray(rotations, dtype=np.float64)
        eye = np.eye(6) * damping ** 2
        lo, hi = contracts.JOINT_LOWER + margin, contracts.JOINT_UPPER - margin
        residual = np.full(q.shape[0], np.inf)
        for _ in range(iterations):
            jac, tcp = self.jacobian(q)
            err = np.concatenate([
                positions - tcp[:, :, 3],
                0.5 * np.cross(tcp[:, :, :3], rotations, axis=1).sum(axis=2),
            ], axis=1)
            residual = np.maximum(np.linalg.norm(err[:, :3], axis=1),
                                  np.linalg.norm(err[:, 3:], axis=1))
            active = residual > tol
            if not np.any(active):
                break
            ja, ea = jac[active], err[active]
            step = np.linalg.solve(ja @ ja.transpose(0, 2, 1) + eye, ea[:, :, None])
            dq = (ja.transpose(0, 2, 1) @ step)[:, :, 0]
            q[active] = np.clip(q[active] + dq, lo, hi)
        return q, residual


@dataclass
class KinematicResult:
    """Kinematic execution of a batch (see :func:`execute_kinematic`)."""

    final_positions: np.ndarray  # (N, 7) q_79
    end_states: np.ndarray       # (N, 6)
    item_status: np.ndarray      # (N,) uint8, STATUS_* bits


# Internally paths are time-major, (79, 7, B): q_1..q_79 of B trajectories, so that each time
# step and each joint is a contiguous row and numpy vectorises across trajectories.

def _clipped_paths(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sequential clipped integration; ``d`` (79, 7, B) holds qdot*DT with q_0 added at t=0.

    Returns paths (79, 7, B) of q_1..q_79 and whether each trajectory was clipped: the
    reference definition of clipping (tests compare the fast paths against it).
    """
    lo, hi = contracts.JOINT_LOWER[:, None], contracts.JOINT_UPPER[:, None]
    out = np.empty_like(d)
    q = np.clip(d[0], lo, hi)
    clipped = np.any(q != d[0], axis=0)
    out[0] = q
    for t in range(1, d.shape[0]):
        raw = q + d[t]
        q = np.clip(raw, lo, hi)
        clipped |= np.any(q != raw, axis=0)
        out[t] = q
    return out, clipped


def _reflect(paths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clipped integration of unclipped paths S (79, 7, B) by the one-sided reflection map.

    For a joint that only ever leaves one side, sequential clipping gives
    q_t = S_t + max(0, max_{s<=t} (lower - S_s)) (or the mirror image for the upper limit)
    exactly; a joint that needs both sides is left to the step-by-step loop (returned mask).
    """
    lo, hi = contracts.JOINT_LOWER[:, None], contracts.JOINT_UPPER[:, None]
    low = np.maximum(lo - paths, 0.0)
    high = np.maximum(paths - hi, 0.0)
    for t in range(1, paths.shape[0]):  # running maxima along time, row by row
        np.maximum(low[t], low[t - 1], out=low[t])
        np.maximum(high[t], high[t - 1], out=high[t])
    out = paths + low - high
    both = np.any((low[-1] > 0) & (high[-1] > 0), axis=0)
    both |= np.any((out < lo) | (out > hi), axis=(0, 1))
    return out, both


def _increments(traj: np.ndarray, q0: np.ndarray, out: np.ndarray) -> np.ndarray:
    """qdot_t * DT in float64, time-major (79, 7, B), with q_0 added to the first step."""
    np.multiply(traj.transpose(2, 1, 0), contracts.DT, out=out, dtype=np.float64)
    out[0] += q0[:, None]
    return out


def _segment_sums(x: np.ndarray) -> np.ndarray:
    """Sums of (79, ...) rows over the steps of each segment between _SEGMENTS checkpoints.

    (np.add.reduceat does the same but is ~10x slower on these shapes.)
    """
    full = (_SEGMENTS.size - 1) * _CERTIFY_EVERY
    if full > x.shape[0]:  # the last segment is shorter
        full -= _CERTIFY_EVERY
    out = np.empty((_SEGMENTS.size - 1,) + x.shape[1:])
    k = full // _CERTIFY_EVERY
    out[:k] = x[:full].reshape((k, _CERTIFY_EVERY) + x.shape[1:]).sum(axis=1)
    if k < out.shape[0]:
        out[k] = x[full:].sum(axis=0)
    return out


def _integrate_chunk(traj: np.ndarray, q0: np.ndarray, buf: np.ndarray,
                     weights: np.ndarray | None = None, reach: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Paths (79, 7, B) of q_1..q_79 and clipped flags for a (B, 7, 79) float32 chunk.

    Adding the increments in time order is exactly the sequential q_{t+1} = q_t + qdot_t DT.
    Trajectories that leave the limits are clipped by the reflection map (:func:`_reflect`),
    or step by step where a joint meets both of its limits.  With ``weights`` (K, B), also
    stores there, for each segment k of steps _SEGMENTS[k] <= t < _SEGMENTS[k + 1], the bound
    sum_t sum_j reach_j |qdot_t,j DT| on how far the TCP can move (_below_table), from one
    float32 product |qdot| @ (reach DT) inflated by _WEIGHT_REL for its rounding.  Raises
    ValueError on NaN or inf: a non-finite increment makes the unclipped sum at q_79 non-finite.
    """
    d = _increments(traj, q0, buf[:, :, :traj.shape[0]])
    if weights is not None:
        # float32 |qdot| @ (reach DT): relative error <= ~1e-6, covered by _WEIGHT_REL
        b, k = traj.shape[0], _SEGMENTS.size - 1
        step = np.zeros((b, k * _CERTIFY_EVERY), dtype=np.float32)  # steps past q_79: 0
        np.matmul((reach * contracts.DT).astype(np.float32), np.abs(traj),
                  out=step[:, :contracts.NUM_STEPS])
        step = step.reshape(b, k, _CERTIFY_EVERY)
        acc = step[:, :, 0].copy()
        for i in range(1, _CERTIFY_EVERY):
            acc += step[:, :, i]
        np.multiply(acc.T, 1.0 + _WEIGHT_REL, out=weights)
    for t in range(1, d.shape[0]):
        np.add(d[t], d[t - 1], out=d[t])
    if not np.all(np.isfinite(d[-1])):
        raise ValueError('trajectories contain NaN or inf')
    lo, hi = contracts.JOINT_LOWER[:, None], contracts.JOINT_UPPER[:, None]
    clipped = np.any(d.min(axis=0) < lo, axis=0) | np.any(d.max(axis=0) > hi, axis=0)
    if np.any(clipped):
        # On an unclipped trajectory the reflection adds exact zeros, so for many clipped ones
        # the whole chunk is reflected (no gather/scatter along the batch axis).
        idx = np.flatnonzero(clipped)
        if 4 * idx.size >= traj.shape[0]:
            d[...], both = _reflect(d)
            idx = np.flatnonzero(both)
        else:
            reflected, both = _reflect(d[:, :, idx])
            d[:, :, idx] = reflected
            idx = idx[both]
        if idx.size:
            inc = _increments(traj[idx], q0, np.empty(d.shape[:2] + (idx.size,)))
            d[:, :, idx], _ = _clipped_paths(inc)
    return d, clipped


def _below_table_at(kin: ArmKinematics, joints: list[np.ndarray],
                    table_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Whether the TCP is below ``table_z`` at configurations given per joint (float64).  Exact.

    The heights are computed in float32 (numpy's float32 sin/cos are SIMD, ~15x faster than its
    scalar float64 ones) and are within _F32_HEIGHT_TOL of the float64 heights; only the
    configurations closer than that to the table are recomputed in float64, so the decision is
    the float64 one.  Returns (below, a lower bound on the height), both of the joints' shape.
    """
    z = kin.tcp_height_fast([q.astype(np.float32) for q in joints[:-1]]).astype(np.float64)
    below = z < table_z
    unsure = np.abs(z - table_z) <= _F32_HEIGHT_TOL
    if np.any(unsure):
        below[unsure] = kin.tcp_height_of_joints([q[unsure] for q in joints]) < table_z
    return below, z - _F32_HEIGHT_TOL


def _below_table(kin: ArmKinematics, q0_height: float, paths: np.ndarray,
                 weights: np.ndarray, table_z: float) -> np.ndarray:
    """Whether the TCP is below ``table_z`` at any q_1..q_79 of (79, 7, B) paths.  Exact.

    The TCP height is evaluated (:func:`_below_table_at`, which also gives lower bounds z) at the
    checkpoints q_L, L in _SEGMENTS.  ``weights`` (K, B) holds W, the bound on how far the TCP
    can move between consecutive checkpoints L < R (_integrate_chunk; clipping only shortens a
    step).  A q_t with L < t < R is within C of q_L and W - C of q_R for some 0 <= C <= W, so
    its height is at least max(z_L - C, z_R - W + C) >= (z_L + z_R - W) / 2: a segment where
    that is above the table needs no more work; the configurations inside the other segments are
    evaluated.  The result equals the exhaustive check at a fraction of its cost.
    """
    b = paths.shape[2]
    zc = np.empty((_SEGMENTS.size, b))
    zc[0] = q0_height
    sub = paths[_SEGMENTS[1:] - 1]
    below_ck, zc[1:] = _below_table_at(
        kin, [sub[:, j] for j in range(contracts.NUM_JOINTS)], table_z)
    below = np.any(below_ck, axis=0)
    # inflated for the rounding of the weights
    bound = 0.5 * (zc[:-1] + zc[1:] - weights * (1.0 + 1e-9))
    todo = (bound < table_z + 1e-9) & ~below[None, :]
    if np.any(todo):
        segs, cols = np.nonzero(todo)
        rows, cols = _INTERIOR[segs].ravel(), np.repeat(cols, _INTERIOR.shape[1])
        keep = rows > 0  # segments shorter than _CERTIFY_EVERY: padding
        q = paths[rows[keep] - 1, :, cols[keep]]
        hit, _ = _below_table_at(kin, [q[:, j] for j in range(contracts.NUM_JOINTS)], table_z)
        below[cols[keep][hit]] = True
    return below


def execute_kinematic(kin: ArmKinematics, trajectories: np.ndarray,
                      check_table: bool = True, table_z: float = contracts.TABLE_TOP_Z,
                      threads: int = 1) -> KinematicResult:
    """Kinematic execution of (N, 7, 79) joint-velocity trajectories from HOME_POSE.

    q_{t+1} = clip(q_t + qdot_t * DT, JOINT_LOWER, JOINT_UPPER) (docs/design.md "Execution"), end
    state from FK of q_79.  ``check_table`` sets STATUS_BELOW_TABLE when the TCP is below
    ``table_z`` at any q_t (exact, by checkpoints and a travelled-distance bound:
    :func:`_below_table`).  ``threads`` > 1 runs blocks in a thread pool (results identical).
    Integration, clipping and the table check run per chunk of _CHUNK trajectories, so the
    working set stays in cache; FK of q_79 runs per block of _BLOCK, so that numpy's per-call
    overhead is small against its arrays.
    """
    traj = _check_batch_shape(trajectories)  # NaN/inf: found by the integration
    if threads < 1:
        raise ValueError(f'threads must be >= 1; got {threads}')
    n = traj.shape[0]
    q0 = np.asarray(contracts.HOME_POSE, dtype=np.float64)
    q0_height = float(kin.tcp_height(q0[None])[0])
    final = np.empty((n, contracts.NUM_JOINTS))
    ends = np.empty((n, contracts.END_STATE_DIM))
    status = np.zeros(n, dtype=np.uint8)
    starts = list(range(0, n, _BLOCK))
    local = threading.local()

    def run(block_start: int) -> None:
        buf = getattr(local, 'buf', None)
        if buf is None:
            b = min(n, _CHUNK)
            buf = local.buf = np.empty((contracts.NUM_STEPS, contracts.NUM_JOINTS, b))
            local.chunk = np.empty((b,) + contracts.TRAJECTORY_SHAPE, dtype=traj.dtype)
            local.weights = np.empty((_SEGMENTS.size - 1, b))
        block_stop = min(block_start + _BLOCK, n)
        for start in range(block_start, block_stop, _CHUNK):
            sl = slice(start, min(start + _CHUNK, block_stop))
            weights = local.weights[:, :sl.stop - sl.start] if check_table else None
            # A sequential copy first: the time-major integration reads the chunk transposed,
            # which from main memory (a cold chunk) costs ~5x the copy; from cache it does not.
            chunk = local.chunk[:sl.stop - sl.start]
            np.copyto(chunk, traj[sl])
            paths, clipped = _integrate_chunk(chunk, q0, buf, weights, kin.reach)
            final[sl] = paths[-1].T
            flags = clipped.astype(np.uint8) * STATUS_JOINT_LIMIT
            if check_table:
                below = _below_table(kin, q0_height, paths, weights, table_z)
                flags |= below.astype(np.uint8) * STATUS_BELOW_TABLE
            status[sl] = flags
        ends[block_start:block_stop] = kin.end_states(final[block_start:block_stop])

    if threads == 1 or len(starts) == 1:
        for start in starts:
            run(start)
    else:  # numpy releases the GIL inside its loops: blocks run in parallel
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(run, starts))
    return KinematicResult(final_positions=final, end_states=ends, item_status=status)


def _check_batch_shape(trajectories: np.ndarray) -> np.ndarray:
    """contracts.check_trajectories without its pass over every value for NaN/inf.

    Shape, emptiness and dtype are checked here; execute_kinematic finds NaN and inf during
    the integration (_integrate_chunk) and raises the same ValueError.
    """
    arr = np.asarray(trajectories)
    if arr.ndim == 2 and arr.shape == contracts.TRAJECTORY_SHAPE:
        arr = arr[None]
    contracts.check_trajectories(arr[:1] if arr.ndim == 3 and arr.shape[0] else arr)
    return arr.astype(contracts.TRAJECTORY_DTYPE, copy=False)


def joint_paths(trajectories: np.ndarray) -> np.ndarray:
    """(N, 80, 7) configurations q_0..q_79 (0.1 s apart) of the kinematic execution."""
    traj = contracts.check_trajectories(trajectories)
    q0 = np.asarray(contracts.HOME_POSE, dtype=np.float64)
    out = np.empty((traj.shape[0], contracts.NUM_STEPS + 1, contracts.NUM_JOINTS))
    out[:, 0] = q0
    buf = np.empty((contracts.NUM_STEPS, contracts.NUM_JOINTS, min(traj.shape[0], _CHUNK)))
    for start in range(0, traj.shape[0], _CHUNK):
        sl = slice(start, min(start + _CHUNK, traj.shape[0]))
        paths, _ = _integrate_chunk(traj[sl], q0, buf)
        out[sl, 1:] = paths.transpose(2, 0, 1)
    return out


def joint_path(trajectory: np.ndarray) -> np.ndarray:
    """(80, 7) configurations q_0..q_79 of one trajectory's kinematic execution (0.1 s apart)."""
    traj = contracts.check_trajectories(trajectory)
    if traj.shape[0] != 1:
        raise ValueError('joint_path takes one trajectory (7, 79); got a batch of '
                         f'{traj.shape[0]}')
    return joint_paths(traj)[0]
