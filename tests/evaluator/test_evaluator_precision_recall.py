"""Improved precision and recall (Kynkaenniemi et al. 2019), blocked and exact."""
from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from evaluator import metrics as M
from evaluator import precision_recall as PR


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


# --- Exactness of the float32-GEMM path against the float64 reference ------------------------

def _near_tie_sets(seed: int, dtype, nudge: str) -> tuple[np.ndarray, np.ndarray]:
    """Queries exactly on another set's radius ('on'), or one ulp of one value inside/outside.

    Integer points (exact in float32) near two base points; a tie query is the reflection
    2 t - nb of t's 3rd neighbour nb through t: D(q, t) = D(nb, t) = radius(t)^2 exactly and q
    points away from the rest of the set, so the tie usually decides its membership.
    """
    rng = np.random.default_rng(seed)
    base = rng.integers(-20, 21, size=(2, 553)).astype(np.float64)

    def cloud(n, b):
        return b + (rng.random((n, 553)) < 0.05) * rng.integers(-9, 10, size=(n, 553))
    sets = [cloud(70, base[0]), np.concatenate([cloud(30, base[0]), cloud(30, base[1])])]
    for qi in (1, 0):  # generated rows on real radii, then real rows on generated radii
        s = sets[1 - qi]
        ties = []
        for t in rng.choice(len(s), size=20, replace=False):
            d = PR.pair_sq_distances(s, s, np.full(len(s), t), np.arange(len(s)))
            d[t] = np.inf
            nb = int(np.argsort(d, kind='stable')[2])
            q = 2 * s[t] - s[nb]  # exact (integers)
            j = int(np.flatnonzero(s[nb] != s[t])[0])
            q = q.astype(dtype)
            if nudge != 'on':
                away = np.inf if q[j] > s[t, j] else -np.inf
                q[j] = np.nextafter(q[j], dtype(s[t, j]) if nudge == 'in' else away)
            ties.append(q)
        sets[qi] = np.concatenate([sets[qi], np.array(ties, dtype=np.float64)])
    real, gen = (x.astype(dtype) for x in sets)
    return real, gen


def test_ties_decide_and_near_ties_equal_the_reference():
    got = {}
    for dtype in (np.float32, np.float64):
        for nudge in ('on', 'in', 'out'):
            real, gen = _near_tie_sets(7, dtype, nudge)
            want = PR.precision_recall_reference(real, gen, k=3)
            got[dtype, nudge] = want
            for rb, cb in ((8, 24), (1024, 8192), (33, 17)):
                assert PR.precision_recall(real, gen, k=3, row_batch=rb, col_batch=cb) == want
    # The ties decide: `<=` counts them, one float32 ulp outside does not (one float64 ulp is
    # below the reference's own rounding of a sum near 2000: still a tie there).
    assert got[np.float32, 'out'][0] < got[np.float32, 'on'][0]
    assert got[np.float32, 'out'][1] < got[np.float32, 'on'][1]


def test_pair_distances_do_not_depend_on_the_batch_and_are_symmetric():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(9000, 553)).astype(np.float32)
    i, j = rng.integers(9000, size=9000), rng.integers(9000, size=9000)
    batch = PR.pair_sq_distances(x, x, i, j)
    one = [PR.pair_sq_distances(x, x, i[m:m + 1], j[m:m + 1])[0] for m in range(0, 9000, 997)]
    assert np.array_equal(batch[::997], one)
    assert np.array_equal(batch, PR.pair_sq_distances(x, x, j, i))
    assert np.all(PR.pair_sq_distances(x, x, i, i) == 0.0)


def test_integer_lattice_ties_and_offsets_equal_the_reference():
    # Points of {0, 1, 2}^553 plus a large common offset: every distance an integer, many exact
    # ties in the radii and in the memberships; the offset makes float32 cancellation large.
    rng = np.random.default_rng(8)
    base = rng.integers(0, 3, size=(1, 553)).astype(np.float64)
    real = base + (rng.random((80, 553)) < 0.02) * rng.integers(-1, 2, size=(80, 553))
    gen = base + (rng.random((70, 553)) < 0.02) * rng.integers(-1, 2, size=(70, 553))
    for off in (0.0, 1000.0):
        r, g = (real + off).astype(np.float32), (gen + off).astype(np.float32)
        want = PR.precision_recall_reference(r, g, k=3)
        assert PR.precision_recall(r, g, k=3, row_batch=16, col_batch=40) == want
        assert PR.precision_recall(r, g, k=4) == PR.precision_recall_reference(r, g, k=4)
        rad = np.sqrt(PR._reference_radii_sq(r.reshape(80, -1), 3))
        assert np.array_equal(PR.manifold_radii(r, k=3, row_batch=16, col_batch=40), rad)


def test_torch_blocks_give_the_same_decisions():
    # The device path's code on the CPU device: the same bound, the same re-checks.
    real, gen = _near_tie_sets(9, np.float32, 'on')
    want = PR.precision_recall_reference(real, gen, k=3)
    assert PR.precision_recall_device(real, gen, k=3, device='cpu', row_batch=16,
                                      col_batch=48) == want


def test_same_decisions_as_the_float64_expansion_on_benign_data():
    # The float64 expansion (used before the float32-GEMM path) and the reference agree away
    # from float64 near-ties.
    rng = np.random.default_rng(10)
    basis = rng.normal(size=(5, 553))
    real = (np.tanh(rng.normal(size=(220, 5))) @ basis).astype(np.float32)
    gen = (np.tanh(rng.normal(size=(200, 5)) * 0.9 + 0.1) @ basis).astype(np.float32)
    gen[:4] = real[:4]
    real[30:33] = real[29]
    want = PR.precision_recall_naive(real, gen, k=3)
    assert PR.precision_recall(real, gen, k=3, row_batch=50, col_batch=64) == want
    assert PR.precision_recall_reference(real, gen, k=3) == want
