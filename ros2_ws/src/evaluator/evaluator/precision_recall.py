"""Improved precision and recall (Kynkaanniemi et al. 2019; paper Section 5.2.3) on trajectories.

Each sample's radius is the distance to its k-th nearest neighbour in its own set, the sample
itself excluded by index.  A query lies in a set's manifold when ||q - t|| <= radius(t) for at
least one t of the set (``<=`` as in the paper's f and torch-fidelity; ties matter).  Precision:
fraction of generated samples in the real manifold; recall: fraction of real samples in the
generated manifold.  Trajectories are compared flattened (joint-major, 553 values), raw.

Exactness.  The reference is the float64 squared distance D(a, b) = sum_j (a_j - b_j)^2 of each
pair, computed by one function (``pair_sq_distances``: float64 differences, squared, numpy's
pairwise sum over the 553 values), so it is symmetric, exactly 0 for identical rows and the same
value wherever a pair occurs; every radius is the k-th smallest D of its row and every decision is
``D <= radius^2`` on these values.  ``precision_recall_reference`` computes all of them.

Speed without changing a decision.  The blocks are computed by one float32 GEMM each on
centred, power-of-two-scaled copies, augmented so that the GEMM returns the squared distance
directly: [a, |a|^2, 1] . [-2b, 1, |b|^2].  A proven bound E(a, b) = c (|a|^2 + |b|^2) + eta
covers every rounding between that float32 value and the float64 reference (float32 conversion,
the GEMM's accumulation in any order, the norms, the reference's own rounding; see
``_error_coefficient``).  Only pairs whose float32 value lies within E of a radius are
recomputed in float64 by ``pair_sq_distances``; the others are decided by the bound.  Radii: a
subset pass gives each row an upper bound of its k-th float32 distance; the full pass keeps the
pairs under it plus 2E; the exact radius is the k-th smallest reference value of those within 2E
of the k-th float32 value.  The self blocks are symmetric: only j >= i blocks are computed and
each serves both rows.  Memory is O(N d) float32 copies plus one row_batch x col_batch float32
block and the candidate lists, never the N x N matrix.

On a GPU (``precision_recall_device``, torch) the blocks run there with the same bound and the
re-checks stay float64 on the CPU: results are identical to the CPU path.  torch is imported
there only: the evaluator package does not depend on it (package.xml) and its node never loads
it (~3.3 s of import after evaluator.evaluator_node, python -c, median of 5 runs under load).
"""
from __future__ import annotations

from collections.abc import Callable
import math

import numpy as np

U32 = 2.0 ** -24  # unit roundoff of float32
U64 = 2.0 ** -53  # unit roundoff of float64
_ETA = 1e-37      # absolute bound (scaled units) for float32 underflow in products and norms
_RECHECK_CHUNK = 4096  # pairs per float64 re-check batch (4096 x 553 x 8 B = 18 MB)


def _flatten(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim < 2:
        raise ValueError(f'{name} must be (N, ...) samples; got shape {arr.shape}')
    arr = arr.reshape(arr.shape[0], -1)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} contain NaN or inf')
    return arr


def pair_sq_distances(x: np.ndarray, y: np.ndarray, i: np.ndarray,
                      j: np.ndarray) -> np.ndarray:
    """The reference D(x[i], y[j]) in float64 for index arrays i, j (the one definition).

    Differences in float64 (exact for float32 inputs of similar magnitude), squared, summed per
    row by numpy's pairwise summation of a contiguous row: the value of a pair never depends on
    the batch it is computed in, and D(a, b) == D(b, a).
    """
    out = np.empty(len(i), dtype=np.float64)
    for s in range(0, len(i), _RECHECK_CHUNK):
        diff = x[i[s:s + _RECHECK_CHUNK]].astype(np.float64)
        diff -= y[j[s:s + _RECHECK_CHUNK]]
        np.square(diff, out=diff)
        out[s:s + _RECHECK_CHUNK] = diff.sum(axis=1)
    return out


def _gamma(n: int, u: float) -> float:
    return n * u / (1.0 - n * u)


def _error_coefficient(d: int) -> float:
    """c with |D32(a, b) - D(a, b)| <= c (na + nb) + eta, na, nb the float32 squared norms.

    In scaled units (the power-of-two scale is exact), A = ||a32||, B = ||b32||:
    - conversion a32 = fl32(fl64(a - mu) * 2^-e): per value relative error t = u32 + u64 + u32 u64,
      so | ||a32 - b32|| - ||a - b|| | <= t (A + B) / (1 - t) and the squares differ by at most
      4.0002 t (A^2 + B^2);
    - the norms na = fl32(fl64(sum a32^2)) (squares of float32 values are exact in float64):
      |na - A^2| <= 1.00001 u32 A^2;
    - the GEMM of the augmented rows, K = d + 2 products accumulated in float32 in any order (with
      or without FMA, blocked or split-K): at most gamma_K sum |terms| <= 2.0001 gamma_K (A^2+B^2);
    - the reference itself: |D - S| <= gamma64_(d+2) S and S <= 2.0001 (A^2 + B^2).
    The sum, times 1.01 for the float64 arithmetic of the thresholds and A^2 <= na (1 + 2 u32).
    Underflow (values below 2^-126 after scaling to max 1) adds at most ~1e-41: eta.
    """
    t = U32 + U64 + U32 * U64
    c = (4.0002 * t + 1.00001 * U32 + 2.0001 * _gamma(d + 2, U32)
         + 2.0001 * _gamma(d + 2, U64))
    return 1.01 * c * (1.0 + 4.0 * U32)


def _up32(x: np.ndarray) -> np.ndarray:
    """float32 values >= the float64 x (round to nearest, then one step up)."""
    return np.nextafter(x.astype(np.float32), np.float32(np.inf))


class _Prepared:
    """One set: original rows, augmented float32 GEMM factors, float32 squared norms."""

    def __init__(self, x: np.ndarray, mu: np.ndarray, scale: float,
                 check_cancel: Callable[[], None]) -> None:
        self.x = x  # original values: the float64 re-checks read these
        n, d = x.shape
        # Filled chunk by chunk with a cancel check between (first-touch page faults of the
        # two fresh float32 copies cost about 1 s per 100 MB on these machines).
        self.left = np.empty((n, d + 2), dtype=np.float32)   # [a, |a|^2, 1]
        self.right = np.empty((n, d + 2), dtype=np.float32)  # [-2a, 1, |a|^2]
        na = np.empty(n)
        for r0 in range(0, n, 2048):  # float64 only per chunk
            check_cancel()
            r1 = min(n, r0 + 2048)
            c = x[r0:r1] - mu
            c *= scale
            a = self.left[r0:r1, :d]
            a[...] = c
            c[:] = a
            na[r0:r1] = np.einsum('ij,ij->i', c, c)  # squares of float32 exact in float64
            np.multiply(a, -2.0, out=self.right[r0:r1, :d])
        self.n2 = na.astype(np.float32).astype(np.float64)  # the norms the GEMM uses
        self.left[:, d] = self.n2
        self.left[:, d + 1] = 1.0
        self.right[:, d] = 1.0
        self.right[:, d + 1] = self.n2

    def __len__(self) -> int:
        return self.x.shape[0]


class _NumpyBlocks:
    """Block operations on the CPU (numpy, BLAS threads for the GEMM)."""

    def __init__(self, *sets: _Prepared) -> None:
        self.left = [s.left for s in sets]
        self.right = [s.right for s in sets]

    def block(self, a: int, r0: int, r1: int, b: int, c0: int, c1: int):
        return self.left[a][r0:r1] @ self.right[b][c0:c1].T

    @staticmethod
    def kth_smallest(d, k: int) -> np.ndarray:
        return np.partition(d, k - 1, axis=1)[:, k - 1].astype(np.float64)

    @staticmethod
    def set_inf(d, rows: np.ndarray, cols: np.ndarray) -> None:
        d[rows, cols] = np.inf

    @staticmethod
    def under(d, thr: np.ndarray, per_row: bool, col0: int = 0):
        """(row, col, value) of the entries of d[:, col0:] <= thr (per row or per column)."""
        view = d[:, col0:] if col0 else d
        t = thr[:, None] if per_row else thr[None, :]
        flat = np.flatnonzero(view <= t)
        w = view.shape[1]
        vals = view.reshape(-1)[flat] if view.flags.c_contiguous else view[flat // w, flat % w]
        return flat // w, flat % w + col0, vals.astype(np.float64)


class _TorchBlocks(_NumpyBlocks):
    """The same operations with torch on a device (float32 GEMM, no TF32)."""

    def __init__(self, device: str, *sets: _Prepared) -> None:
        import torch  # deferred: torch is optional for the evaluator (see the module top)
        self.torch = torch
        self.device = torch.device(device)
        self.left = [torch.from_numpy(s.left).to(self.device) for s in sets]
        self.right = [torch.from_numpy(s.right).to(self.device) for s in sets]

    def block(self, a: int, r0: int, r1: int, b: int, c0: int, c1: int):
        return self.torch.mm(self.left[a][r0:r1], self.right[b][c0:c1].T)

    def kth_smallest(self, d, k: int) -> np.ndarray:
        return d.kthvalue(k, dim=1).values.double().cpu().numpy()

    def set_inf(self, d, rows: np.ndarray, cols: np.ndarray) -> None:
        d[self.torch.from_numpy(rows).to(self.device),
          self.torch.from_numpy(cols).to(self.device)] = float('inf')

    def under(self, d, thr: np.ndarray, per_row: bool, col0: int = 0):
        view = d[:, col0:]
        t = self.torch.from_numpy(np.ascontiguousarray(thr)).to(self.device)
        t = t[:, None] if per_row else t[None, :]
        idx = self.torch.nonzero(view <= t)
        vals = view[idx[:, 0], idx[:, 1]].double().cpu().numpy()
        idx = idx.cpu().numpy()
        return idx[:, 0], idx[:, 1] + col0, vals


class _Problem:
    """Both sets prepared on one common centre and scale, with the bound's coefficient."""

    def __init__(self, sets: list[np.ndarray], device: str | None,
                 check_cancel: Callable[[], None] | None = None) -> None:
        # called between distance blocks; it raises to abandon the computation (node cancel)
        self.check_cancel = check_cancel or (lambda: None)
        d = sets[0].shape[1]
        mu = sum(s.sum(axis=0, dtype=np.float64) for s in sets) / sum(len(s) for s in sets)
        big = max(float(np.max(np.maximum(np.abs(s.max(axis=0) - mu), np.abs(s.min(axis=0) - mu))))
                  for s in sets)
        # Scale so that max |value| is in [0.5, 1): nothing overflows in float32 and underflow
        # stays below eta.  Outside [1e-100, 1e100] the reference itself under/overflows.
        self.fallback = not (big == 0.0 or 1e-100 < big < 1e100)
        e = math.frexp(big)[1] if big > 0.0 else 0
        self.scale = 2.0 ** -e
        self.s2 = self.scale * self.scale  # exact: D32 ~ D * s2
        self.c = _error_coefficient(d)
        self.sets = [_Prepared(s, mu, self.scale, self.check_cancel) for s in sets]
        self.ops = (_NumpyBlocks(*self.sets) if device is None
                    else _TorchBlocks(device, *self.sets))

    def bound(self, a: int, ia: np.ndarray, b: int, ib: np.ndarray) -> np.ndarray:
        """E in scaled units for the pairs (ia of set a, ib of set b)."""
        return self.c * (self.sets[a].n2[ia] + self.sets[b].n2[ib]) + _ETA


def _sort_by_row_then_value(rows: np.ndarray, vals: np.ndarray) -> np.ndarray:
    """Order of (row, float32 value) pairs: one int64 argsort (float32 bits made monotone)."""
    bits = vals.astype(np.float32).view(np.uint32).astype(np.int64)
    key = np.where(bits & 0x80000000, 0xFFFFFFFF - bits, bits | 0x80000000)
    return np.argsort(key | (rows.astype(np.int64) << 32), kind='stable')


class _Radii:
    """Each row's radius^2 known to lie in [lo, hi] (scaled units); exact values on demand.

    ``exact(idx)`` gives the reference k-th smallest D of rows idx (float64, original units)
    from the row's candidates within 2E of its k-th float32 value (computed once per row).
    The candidates come in row buckets (rows b*row_batch ... (b+1)*row_batch - 1, each bucket's
    parts in the order they were found); they are sorted and reduced bucket by bucket, with a
    cancel check between buckets (near-duplicate samples can give each row thousands).
    """

    def __init__(self, p: _Problem, a: int, k: int, row_batch: int,
                 buckets: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]]) -> None:
        s = p.sets[a]
        n = len(s)
        v_k, e_k = np.empty(n), np.empty(n)
        kept_rows, kept_cols = [], []
        for b, parts in enumerate(buckets):
            p.check_cancel()
            r0, r1 = b * row_batch, min(n, (b + 1) * row_batch)
            rows, cols, vals = (np.concatenate([q[c] for q in parts]) for c in range(3))
            order = _sort_by_row_then_value(rows, vals)
            rows, cols, vals = rows[order], cols[order], vals[order].astype(np.float64)
            starts = np.searchsorted(rows, np.arange(r0, r1))
            counts = np.diff(np.append(starts, len(rows)))
            if np.any(counts < k):  # cannot happen: the subset's k nearest are always kept
                raise AssertionError('precision_recall: fewer than k candidates in a row')
            first_k = (starts[:, None] + np.arange(k)[None, :]).ravel()
            v_k[r0:r1] = vals[starts + k - 1]
            # k candidates have D <= v_k + e_k; every D >= its float32 value - E
            e_k[r0:r1] = p.bound(a, rows[first_k], a, cols[first_k]).reshape(-1, k).max(axis=1)
            keep = vals <= v_k[rows] + e_k[rows] + p.bound(a, rows, a, cols)
            kept_rows.append(rows[keep])
            kept_cols.append(cols[keep])
        self.hi = v_k + e_k
        self.lo = v_k - (p.c * (s.n2 + s.n2.max()) + _ETA)
        self.rows, self.cols = np.concatenate(kept_rows), np.concatenate(kept_cols)
        self.starts = np.searchsorted(self.rows, np.arange(n + 1))
        self.k, self.x = k, s.x
        self.value = np.full(n, np.nan)

    def exact(self, idx: np.ndarray) -> np.ndarray:
        todo = np.unique(idx[np.isnan(self.value[idx])])
        if todo.size:
            first, lens = self.starts[todo], self.starts[todo + 1] - self.starts[todo]
            offs = np.cumsum(lens) - lens
            sel = np.arange(lens.sum()) - np.repeat(offs, lens) + np.repeat(first, lens)
            rows = self.rows[sel]
            d = pair_sq_distances(self.x, self.x, rows, self.cols[sel])
            order = np.lexsort((d, rows))
            self.value[todo] = d[order][np.searchsorted(rows[order], todo) + self.k - 1]
        return self.value[idx]


def _radius_candidates(p: _Problem, a: int, k: int, row_batch: int, col_batch: int) -> _Radii:
    """Radius intervals of set a's rows (k-th neighbour, itself excluded by index)."""
    s = p.sets[a]
    n = len(s)
    ops = p.ops
    nmax = float(s.n2.max())
    # 1. Upper bound of each row's k-th float32 distance from a fixed column subset.
    m = min(n, max(k + 1, col_batch // 16))
    sub = np.unique(np.linspace(0, n - 1, m).round().astype(np.int64))
    pos = np.full(n, -1)
    pos[sub] = np.arange(len(sub))
    u = np.empty(n)
    for r0 in range(0, n, row_batch):
        p.check_cancel()
        r1 = min(n, r0 + row_batch)
        d = _sub_block(ops, a, r0, r1, sub)
        rows = np.arange(r0, r1)
        hit = pos[rows] >= 0
        ops.set_inf(d, rows[hit] - r0, pos[rows[hit]])
        u[r0:r1] = ops.kth_smallest(d, k)
    thr = _up32(u + 2.0 * (p.c * (s.n2 + nmax) + _ETA))
    # 2. Every pair under its row's threshold, each j >= i block serving rows i and j;
    # the (row, col, value) parts go to the bucket of their rows (r // row_batch).
    buckets: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [
        [] for _ in range(0, n, row_batch)]
    for r0 in range(0, n, row_batch):
        r1 = min(n, r0 + row_batch)
        for c0 in range(r0, n, col_batch):
            p.check_cancel()
            c1 = min(n, c0 + col_batch)
            d = ops.block(a, r0, r1, a, c0, c1)
            lo, hi = max(r0, c0), min(r1, c1)
            if lo < hi:
                idx = np.arange(lo, hi)
                ops.set_inf(d, idx - r0, idx - c0)
            i, j, v = ops.under(d, thr[r0:r1], per_row=True)
            buckets[r0 // row_batch].append((i + r0, j + c0, v))
            j0 = max(r1, c0) - c0  # columns outside the row block: also rows of their own
            if j0 < c1 - c0:
                i, j, v = ops.under(d, thr[c0 + j0:c1], per_row=False, col0=j0)
                rows, b = j + c0, (j + c0) // row_batch
                for bb in range((c0 + j0) // row_batch, (c1 - 1) // row_batch + 1):
                    m = b == bb
                    buckets[bb].append((rows[m], i[m] + r0, v[m]))
            del d
    # 3. Intervals from the k-th float32 value; exact values later, for the rows that need them.
    return _Radii(p, a, k, row_batch, buckets)


def _kth_radius_sq(p: _Problem, a: int, k: int, row_batch: int, col_batch: int) -> np.ndarray:
    """Reference k-th smallest D of each row of set a (itself excluded by index), float64."""
    radii = _radius_candidates(p, a, k, row_batch, col_batch)
    return radii.exact(np.arange(len(p.sets[a])))


def _sub_block(ops, a: int, r0: int, r1: int, sub: np.ndarray):
    """Rows r0:r1 of set a against the subset columns (one GEMM on the gathered columns)."""
    if isinstance(ops, _TorchBlocks):
        cols = ops.right[a][ops.torch.from_numpy(sub).to(ops.device)]
        return ops.torch.mm(ops.left[a][r0:r1], cols.T)
    return ops.left[a][r0:r1] @ ops.right[a][sub].T


def _cross_membership(p: _Problem, rad_g: _Radii, rad_r: _Radii, row_batch: int,
                      col_batch: int) -> tuple[np.ndarray, np.ndarray]:
    """One pass over the generated (set 1) x real (set 0) blocks, for both directions.

    Returns (g_in_real: some real t with D(g, t) <= radius_r(t)^2, per generated sample;
             r_in_gen: some generated t with D(r, t) <= radius_g(t)^2, per real sample).
    A pair is decided by its float32 value when it is more than E inside the radius interval's
    low end or beyond its high end; the rest, few, by the reference D and the exact radius.
    """
    g, r = p.sets[1], p.sets[0]
    ops = p.ops
    thr_r = _up32(rad_r.hi + p.c * (r.n2 + g.n2.max()) + _ETA)  # per real column
    thr_g = _up32(rad_g.hi + p.c * (g.n2 + r.n2.max()) + _ETA)  # per generated row
    g_in = np.zeros(len(g), dtype=bool)
    r_in = np.zeros(len(r), dtype=bool)
    open_g, open_r = [], []  # undecided pairs
    for r0 in range(0, len(g), row_batch):
        r1 = min(len(g), r0 + row_batch)
        for c0 in range(0, len(r), col_batch):
            p.check_cancel()
            c1 = min(len(r), c0 + col_batch)
            d = ops.block(1, r0, r1, 0, c0, c1)
            for per_row, inside, rad, opened in ((False, g_in, rad_r, open_g),
                                                 (True, r_in, rad_g, open_r)):
                i, j, v = ops.under(d, thr_g[r0:r1] if per_row else thr_r[c0:c1], per_row)
                gi, rj = i + r0, j + c0
                # query, and the sample of the other set whose ball it may lie in
                (q, qa), (t, ta) = ((rj, 0), (gi, 1)) if per_row else ((gi, 1), (rj, 0))
                e = p.bound(qa, q, ta, t)
                inside[q[v + e <= rad.lo[t]]] = True
                unsure = (v + e > rad.lo[t]) & (v - e <= rad.hi[t])
                opened.append((q[unsure], t[unsure]))
            del d
    for inside, opened, qs, ts, rad in ((g_in, open_g, g, r, rad_r), (r_in, open_r, r, g, rad_g)):
        q = np.concatenate([o[0] for o in opened])
        t = np.concatenate([o[1] for o in opened])
        todo = ~inside[q]
        q, t = q[todo], t[todo]
        inside[q[pair_sq_distances(qs.x, ts.x, q, t) <= rad.exact(t)]] = True
    return g_in, r_in


def _validate(real: np.ndarray, generated: np.ndarray, k: int, row_batch: int,
              col_batch: int) -> tuple[np.ndarray, np.ndarray]:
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
    return xr, xg


def _precision_recall(real: np.ndarray, generated: np.ndarray, k: int, row_batch: int,
                      col_batch: int, device: str | None,
                      check_cancel: Callable[[], None] | None = None) -> tuple[float, float]:
    xr, xg = _validate(real, generated, k, row_batch, col_batch)
    p = _Problem([xr, xg], device, check_cancel)
    if p.fallback:
        return precision_recall_reference(xr, xg, k)
    rad_r = _radius_candidates(p, 0, k, row_batch, col_batch)
    rad_g = _radius_candidates(p, 1, k, row_batch, col_batch)
    g_in, r_in = _cross_membership(p, rad_g, rad_r, row_batch, col_batch)
    return float(np.mean(g_in)), float(np.mean(r_in))


def manifold_radii(samples: np.ndarray, k: int = 3, row_batch: int = 1024,
                   col_batch: int = 8192) -> np.ndarray:
    """Distances to the k-th nearest neighbour within the set (itself excluded), float64."""
    x = _flatten(samples, 'samples')
    if x.shape[0] <= k:
        raise ValueError(f'need more than k={k} samples, got {x.shape[0]}')
    p = _Problem([x], None)
    if p.fallback:
        return np.sqrt(_reference_radii_sq(x, k))
    return np.sqrt(_kth_radius_sq(p, 0, k, row_batch, col_batch))


def precision_recall(real: np.ndarray, generated: np.ndarray, k: int = 3,
                     row_batch: int = 1024, col_batch: int = 8192,
                     check_cancel: Callable[[], None] | None = None) -> tuple[float, float]:
    """(precision, recall) of ``generated`` against ``real`` (Kynkaanniemi et al. 2019).

    real (N_r, ...), generated (N_g, ...): flattened per sample; both need more than k samples.
    Equal to ``precision_recall_reference`` (float32 GEMM blocks, float64 re-check near radii).
    ``check_cancel()`` is called between distance blocks; it raises to abandon the computation.
    """
    return _precision_recall(real, generated, k, row_batch, col_batch, None, check_cancel)


def precision_recall_device(real: np.ndarray, generated: np.ndarray, k: int = 3,
                            device: str = 'cuda', row_batch: int = 4096,
                            col_batch: int = 16384) -> tuple[float, float]:
    """``precision_recall`` with the float32 blocks on a torch device (e.g. 'cuda').

    Same decisions as the CPU path: the GEMM runs at full float32 precision (TF32 and reduced
    precision reductions off for the call) and the bound covers any accumulation order.
    """
    import torch  # deferred: torch is optional for the evaluator (see the module top)
    matmul = torch.backends.cuda.matmul
    saved = (torch.get_float32_matmul_precision(), matmul.allow_tf32,
             torch.backends.cudnn.allow_tf32)
    torch.set_float32_matmul_precision('highest')
    matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    try:
        with torch.inference_mode():
            return _precision_recall(real, generated, k, row_batch, col_batch, device)
    finally:
        torch.set_float32_matmul_precision(saved[0])
        matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved[1], saved[2]


def _reference_rows(x: np.ndarray, y: np.ndarray, fn: Callable[[int, np.ndarray], None]) -> None:
    """fn(i, D(x[i], y[:])) for every row i of x, by ``pair_sq_distances``."""
    cols = np.arange(len(y))
    for i in range(len(x)):
        fn(i, pair_sq_distances(x, y, np.full(len(y), i), cols))


def _reference_radii_sq(x: np.ndarray, k: int) -> np.ndarray:
    out = np.empty(len(x))

    def row(i: int, d: np.ndarray) -> None:
        d[i] = np.inf
        out[i] = np.partition(d, k - 1)[k - 1]
    _reference_rows(x, x, row)
    return out


def precision_recall_reference(real: np.ndarray, generated: np.ndarray,
                               k: int = 3) -> tuple[float, float]:
    """The exact reference: every pair's D by ``pair_sq_distances``, O(N^2 d) time, O(N) memory.

    For tests, benchmarks and data outside the float32 range; decisions as defined above.
    """
    xr, xg = _validate(real, generated, k, 1, 1)
    rr, rg = _reference_radii_sq(xr, k), _reference_radii_sq(xg, k)
    g_in = np.zeros(len(xg), dtype=bool)
    r_in = np.zeros(len(xr), dtype=bool)

    def row(i: int, d: np.ndarray) -> None:  # d: D(g_i, every real sample)
        g_in[i] = bool(np.any(d <= rr))
        r_in[:] |= d <= rg[i]
    _reference_rows(xg, xr, row)
    return float(np.mean(g_in)), float(np.mean(r_in))


def precision_recall_naive(real: np.ndarray, generated: np.ndarray,
                           k: int = 3) -> tuple[float, float]:
    """Naive full float64 distance matrices (||a||^2 + ||b||^2 - 2 a.b, memory O(N^2)).

    For benchmarks; it can differ from the reference within float64 rounding of near-ties.
    """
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
