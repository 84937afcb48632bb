"""Improved precision and recall (Kynkaenniemi et al. 2019), blocked and exact."""
from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from evaluator import metrics as M


def _brute(real: np.ndarray, gen: np.ndarray, k: int) -> tuple[float, float]:
    """The paper's f written with scipy's exact pairwise distances."""
    r = real.reshape(len(real), -1).astype(np.float64)
    g = gen.reshape(len(gen), -1).astype(np.float64)

    def radius(a):
        d = cdist(a, a)
        np.fill_diagonal(d, np.inf)
        return np.sort(d, axis=1)[:, k - 1]

    rr, rg = radius(r), radius(g)
    cross = cdist(g, r)
    return (float(np.mean((cross <= rr[None]).any(1))),
            float(np.mean((cross.T <= rg[None]).any(1))))


def test_identical_sets_give_one_even_with_duplicates():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(60, 7, 79)).astype(np.float32) * 3.0 + 10.0
    x[10:15] = x[3]  # six copies of one row: its radius is exactly 0
    assert M.precision_recall(x, x.copy(), k=3, row_batch=16, col_batch=23) == (1.0, 1.0)
    assert M.manifold_radii(x, k=3)[3] == 0.0


def test_far_apart_sets_give_zero():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(50, 553)).astype(np.float32)
    b = a + 100.0
    assert M.precision_recall(a, b, k=3) == (0.0, 0.0)


def test_blocked_equals_brute_force_and_naive():
    rng = np.random.default_rng(2)
    basis = rng.normal(size=(4, 553))  # data on a 4-d subspace of trajectory space
    real = (rng.normal(size=(120, 4)) @ basis).astype(np.float32)
    gen = ((rng.normal(size=(90, 4)) * 0.7 + 0.6) @ basis).astype(np.float32)
    gen[:5] = real[:5]  # shared rows: exact zero cross distances
    want = _brute(real, gen, 3)
    assert 0.0 < want[0] < 1.0 and 0.0 < want[1] < 1.0
    for rb, cb in ((7, 13), (1000, 1000), (1, 120)):
        assert M.precision_recall(real, gen, k=3, row_batch=rb, col_batch=cb) == want
    assert M.precision_recall_naive(real, gen, k=3) == want
    assert M.precision_recall(real, gen, k=5) == _brute(real, gen, 5)


def test_membership_is_inclusive_on_ties():
    # 1-D points on a grid: radii and cross distances are exact small integers.
    real = np.array([[0.0], [1.0], [2.0], [3.0], [4.0]])
    gen = np.array([[6.0], [7.0], [8.0], [9.0], [10.0]])
    # radius of real 4.0 with k=1 is 1; gen 6 is at distance 2 > 1: outside; with k=2
    # (radius 2) it lies exactly on the boundary and counts (<=).
    assert M.precision_recall(real, gen, k=1) == (0.0, 0.0)
    assert M.precision_recall(real, gen, k=2)[0] == 0.2
