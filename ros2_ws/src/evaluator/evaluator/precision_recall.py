"""Improved precision and recall (Kynkaanniemi et al. 2019; paper Section 5.2.3) on trajectories.

Each sample's radius is the distance to its k-th nearest neighbour in its own set, the sample
itself excluded by index.  A query lies in a set's manifold when ||q - t|| <= radius(t) for at
least one t of the set (``<=`` as in the paper's f and torch-fidelity; ties matter).  Precision:
fraction of generated samples in the real manifold; recall: fraction of real samples in the
generated manifold.  Trajectories are compared flattened (joint-major, 553 values), raw.

Exactness: distances are never square-rooted; squared distances are computed in float64 per
(row, column) block as ||a||^2 + ||b||^2 - 2 a.b, clamped at 0, and pairs of bitwise-identical
rows (after mapping -0.0 to 0.0) are set to exactly 0.  So a sample's distance to a copy of
itself is 0 and identical sets give precision = recall = 1.  Memory is O(N d) plus one
row_batch x col_batch float64 block (67 MB at the defaults), never the N x N matrix.
"""
from __future__ import annotations

from typing import Callable

import numpy as np


def _flatten(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim < 2:
        raise ValueError(f'{name} must be (N, ...) samples; got shape {arr.shape}')
    arr = arr.reshape(arr.shape[0], -1)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} contain NaN or inf')
    return arr


def _group_ids(*sets: np.ndarray) -> list[np.ndarray]:
    """Integer ids per row, equal exactly when rows are bitwise equal (with -0.0 as 0.0)."""
    table: dict[bytes, int] = {}
    out = []
    for s in sets:
        canon = np.ascontiguousarray(s) + s.dtype.type(0)  # -0.0 + 0.0 = +0.0
        ids = np.empty(s.shape[0], dtype=np.int64)
        for i in range(s.shape[0]):
            ids[i] = table.setdefault(canon[i].tobytes(), len(table))
        out.append(ids)
    return out


class _Set:
    """One sample set with float64 rows, squared norms and duplicate ids."""

    def __init__(self, rows: np.ndarray, ids: np.ndarray) -> None:
        self.x = np.ascontiguousarray(rows, dtype=np.float64)
        self.sq = np.einsum('ij,ij->i', self.x, self.x)
        self.ids = ids

    def __len__(self) -> int:
        return self.x.shape[0]


def _block_sq(q: _Set, qi: np.ndarray | slice, t: _Set, c0: int, c1: int,
              fix_ties: bool) -> np.ndarray:
    d2 = q.x[qi] @ t.x[c0:c1].T
    d2 *= -2.0
    d2 += q.sq[qi][:, None]
    d2 += t.sq[None, c0:c1]
    np.maximum(d2, 0.0, out=d2)
    if fix_ties:
        d2[q.ids[qi][:, None] == t.ids[None, c0:c1]] = 0.0
    return d2


def _kth_radius_sq(s: _Set, k: int, row_batch: int, col_batch: int,
                   check_cancel: Callable[[], None] | None = None) -> np.ndarray:
    """Squared distance of each sample to its k-th nearest neighbour in s, itself excluded."""
    n = len(s)
    fix = np.unique(s.ids).size < n  # some rows repeat: their distances must be exactly 0
    out = np.empty(n)
    for r0 in range(0, n, row_batch):
        r1 = min(n, r0 + row_batch)
        best = np.full((r1 - r0, k), np.inf)
        for c0 in range(0, n, col_batch):
            if check_cancel is not None:  # cooperative cancel between blocks (issue 14)
                check_cancel()
            c1 = min(n, c0 + col_batch)
            d2 = _block_sq(s, slice(r0, r1), s, c0, c1, fix)
            lo, hi = max(r0, c0), min(r1, c1)
            if lo < hi:  # exclude the sample itself (by index, not by value)
                idx = np.arange(lo, hi)
                d2[idx - r0, idx - c0] = np.inf
            if d2.shape[1] > k:  # k smallest of the block, in place (no block-sized copy)
                d2.partition(k - 1, axis=1)
            cand = np.concatenate([best, d2[:, :k]], axis=1)
            best = np.partition(cand, k - 1, axis=1)[:, :k]
        out[r0:r1] = best.max(axis=1)
    return out


def _cross_membership(g: _Set, r: _Set, rad_g: np.ndarray, rad_r: np.ndarray, row_batch: int,
                      col_batch: int, check_cancel: Callable[[], None] | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """One pass over the generated x real blocks, for both directions.

    Returns (g_in_real: some real t with ||g - t||^2 <= rad_r(t), per generated sample;
             r_in_gen: some generated t with ||r - t||^2 <= rad_g(t), per real sample).
    """
    fix = bool(np.intersect1d(g.ids, r.ids).size)
    g_in = np.zeros(len(g), dtype=bool)
    r_in = np.zeros(len(r), dtype=bool)
    for r0 in range(0, len(g), row_batch):
        r1 = min(len(g), r0 + row_batch)
        for c0 in range(0, len(r), col_batch):
            if check_cancel is not None:
                check_cancel()
            c1 = min(len(r), c0 + col_batch)
            d2 = _block_sq(g, slice(r0, r1), r, c0, c1, fix)
            g_in[r0:r1] |= np.any(d2 <= rad_r[None, c0:c1], axis=1)
            r_in[c0:c1] |= np.any(d2 <= rad_g[r0:r1, None], axis=0)
    return g_in, r_in


def manifold_radii(samples: np.ndarray, k: int = 3, row_batch: int = 1024,
                   col_batch: int = 8192) -> np.ndarray:
    """Distances to the k-th nearest neighbour within the set (itself excluded), float64."""
    x = _flatten(samples, 'samples')
    if x.shape[0] <= k:
        raise ValueError(f'need more than k={k} samples, got {x.shape[0]}')
    (ids,) = _group_ids(x)
    return np.sqrt(_kth_radius_sq(_Set(x, ids), k, row_batch, col_batch))


def precision_recall(real: np.ndarray, generated: np.ndarray, k: int = 3,
                     row_batch: int = 1024, col_batch: int = 8192,
                     check_cancel: Callable[[], None] | None = None) -> tuple[float, float]:
    """(precision, recall) of ``generated`` against ``real`` (Kynkaanniemi et al. 2019).

    real (N_r, ...), generated (N_g, ...): flattened per sample; both need more than k samples.
    ``check_cancel()`` is called between distance blocks; it raises to abandon the computation.
    """
    if k < 1:
        raise ValueError(f'k must be >= 1, got {k}')
    if row_batch < 1 or col_batch < 1:
        raise ValueError('row_batch and col_batch must be >= 1')
    xr = _flatten(real, 'real')
    xg = _flatten(generated, 'generated')
    if xr.shape[1] != xg.shape[1]:
        raise ValueError(f'real and generated sample sizes differ: {xr.shape[1]} vs '
                         f'{xg.shape[1]}')
    for name, x in (('real', xr), ('generated', xg)):
        if x.shape[0] <= k:
            raise ValueError(f'{name} needs more than k={k} samples, got {x.shape[0]}')
    if xr.dtype != xg.dtype:
        dt = np.result_type(xr.dtype, xg.dtype)
        xr, xg = xr.astype(dt), xg.astype(dt)
    ids_r, ids_g = _group_ids(xr, xg)
    sr, sg = _Set(xr, ids_r), _Set(xg, ids_g)
    rad_r = _kth_radius_sq(sr, k, row_batch, col_batch, check_cancel)
    rad_g = _kth_radius_sq(sg, k, row_batch, col_batch, check_cancel)
    g_in, r_in = _cross_membership(sg, sr, rad_g, rad_r, row_batch, col_batch, check_cancel)
    return float(np.mean(g_in)), float(np.mean(r_in))


def precision_recall_naive(real: np.ndarray, generated: np.ndarray,
                           k: int = 3) -> tuple[float, float]:
    """Reference: full float64 distance matrices (memory O(N^2)); for tests and benchmarks."""
    xr = _flatten(real, 'real').astype(np.float64)
    xg = _flatten(generated, 'generated').astype(np.float64)

    def sqd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d2 = a @ b.T
        d2 *= -2.0
        d2 += (a * a).sum(1)[:, None]
        d2 += (b * b).sum(1)[None, :]
        return np.maximum(d2, 0.0, out=d2)

    def radii(a: np.ndarray) -> np.ndarray:
        d2 = sqd(a, a)
        np.fill_diagonal(d2, np.inf)
        return np.partition(d2, k - 1, axis=1)[:, k - 1]

    rr, rg = radii(xr), radii(xg)
    cross = sqd(xg, xr)  # (N_g, N_r)
    precision = float(np.mean(np.any(cross <= rr[None, :], axis=1)))
    recall = float(np.mean(np.any(cross.T <= rg[None, :], axis=1)))
    return precision, recall
