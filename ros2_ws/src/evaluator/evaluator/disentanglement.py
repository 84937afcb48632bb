"""Disentangling precision and recall, DiP and DiR (Section 5.2.1, Appendix B).

Phase 1 (sampling) happens in ``pipeline``; this module is phases 2 and 3 on the recorded end
states.  For latent dim l, intervention d and resample r, and each end-state component j, a
permutation test compares proj_j S_g^{l-I_d} (the n intervened samples) with proj_j S_r (n
resampled training end states) using the 1-D unbiased MMD^2 with k(a, b) = exp(-gamma (a - b)^2).
The intervention is significant for j when MMD^2 > c_eta, the (1 - eta) quantile of the null.

Score (decision documented for the campaign): per (l, j), the mean MMD^2 over the significant
(d, r) pairs out of the p * D performed (the paper's Appendix B, "average MMD score calculated on
a subset of p * D performed interventions that were significant").  ``dip_score='mean_excess'``
gives the authors' code's variant, the mean of (MMD^2 - c_eta) over the same pairs.  A (l, j)
with no significant pair has no score; a latent dim with no scored component contributes nothing.
c_g(l) = argmax_j score (lowest j on ties), d_g(l) = its score.  DiP = sum of the dip_top (3)
largest d_g (ties: lower l first), DiR = distinct c_g among them / N_s.  With N_s = 3 this is the
main text's "min(N_s, N_alpha) pairs".

Effective level: with B permutations the smallest attainable p-value is 1 / (B + 1), so at the
paper's B = 100 and eta = 0.001 the critical value (numpy's linear quantile) lies between the two
largest null values and a test under H0 passes with probability about 1 / (B + 1).  Over the
p * D = 50 tests of each (l, j), a latent dim that controls nothing will often collect a few
significant pairs with small MMD^2; they enter DiP only when they rank among the top d_g.

The permutations of test (l, d, r) come from ``rng_for(seed, 'mmd_permutations', l, d, r)`` and
are shared by the N_s components of that test (each test is individually exact).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping

import numpy as np

from evaluator.mmd import (
    draw_permutations,
    mmd2_from_kernel,
    null_quantile,
    pooled_kernel,
    split_members,
)
from evaluator.settings import DIP_SCORE_MEAN_MMD, EvaluationSettings
from latent_policy_common.seeding import rng_for

CHUNK_BYTES = 32 << 20  # most bytes of pooled kernels per chunk of permutation tests


@dataclass
class DisentanglementResult:
    """DiP, DiR and everything they were computed from (shapes: Na x D x p x N_s)."""

    dip: float
    dir: float
    c_g: list[int | None]            # index into settings.components, per latent dim
    d_g: list[float | None]          # per latent dim
    selected: list[int]              # latent dims in DiP, largest d_g first
    score: list[list[float | None]]  # (Na, N_s) mean over significant pairs
    n_significant: list[list[int]]   # (Na, N_s) significant (d, r) pairs
    statistic: np.ndarray            # (Na, D, p, N_s) MMD^2_u
    critical_value: np.ndarray       # (Na, D, p, N_s)
    p_value: np.ndarray              # (Na, D, p, N_s)
    intervention_values: list[float]

    def to_dict(self) -> dict[str, Any]:
        return {'dip': self.dip, 'dir': self.dir, 'c_g': self.c_g, 'd_g': self.d_g,
                'selected': self.selected, 'score': self.score,
                'n_significant': self.n_significant,
                'statistic': self.statistic.tolist(),
                'critical_value': self.critical_value.tolist(),
                'p_value': self.p_value.tolist(),
                'intervention_values': self.intervention_values}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DisentanglementResult:
        kw = dict(d)
        for k in ('statistic', 'critical_value', 'p_value'):
            kw[k] = np.asarray(kw[k], dtype=np.float64)
        return cls(**kw)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DisentanglementResult):
            return NotImplemented
        return nan_equal(self.to_dict(), other.to_dict())


def disentanglement(generated: Mapping[tuple[int, int], np.ndarray],
                    training: Mapping[tuple[int, int, int], np.ndarray],
                    intervention_values: list[float],
                    settings: EvaluationSettings,
                    progress: Callable[[float], None] | None = None,
                    check_cancel: Callable[[], None] | None = None) -> DisentanglementResult:
    """Phases 2 and 3 of Appendix B.

    generated[(l, d)]: (n, 6) end states of intervention I_d on latent dim l.
    training[(l, d, r)]: (n, 6) resampled training end states of resample r for that test.
    Keys must cover l < Na, d < D, r < p exactly.  ``check_cancel()`` is called before each
    chunk of permutation tests; it raises to abandon the computation.
    """
    n_d, n_p = settings.interventions, settings.resamples
    comps = np.asarray(settings.components)
    n_s = comps.size
    latent_dims = sorted({k[0] for k in generated})
    n_a = len(latent_dims)
    if latent_dims != list(range(n_a)) or n_a == 0:
        raise ValueError(f'interventions must cover latent dims 0..Na-1; got {latent_dims}')
    want_g = {(li, d) for li in range(n_a) for d in range(n_d)}
    want_r = {(li, d, r) for li in range(n_a) for d in range(n_d) for r in range(n_p)}
    _check_keys('intervention', set(generated), want_g)
    _check_keys('training_resample', set(training), want_r)

    keys = sorted(want_r)
    n_tests = len(keys)
    stat = np.empty((n_tests, n_s))
    crit = np.empty((n_tests, n_s))
    pval = np.empty((n_tests, n_s))
    # One chunk = up to mmd_chunk (test, component) kernels; the N_s kernels of a test share
    # its splits, so each test costs one (N_s 2n x 2n) @ (2n x B) product.
    # Capped at about CHUNK_BYTES of kernels: a chunk's arrays are fresh memory, and first-touch
    # page faults (about 1 s per 100 MB here) would space the cancel checks seconds apart.
    # Results do not depend on the chunking (each test has its own permutation stream).
    big_m = len(next(iter(generated.values()))) + len(next(iter(training.values())))
    tests_per_chunk = max(1, min(settings.mmd_chunk // n_s,
                                 CHUNK_BYTES // (8 * n_s * big_m * big_m)))
    for start in range(0, n_tests, tests_per_chunk):
        if check_cancel is not None:
            check_cancel()
        chunk = keys[start:start + tests_per_chunk]
        pooled, members = [], []
        for (li, d, r) in chunk:
            sg = np.asarray(generated[(li, d)], dtype=np.float64)[:, comps]
            sr = np.asarray(training[(li, d, r)], dtype=np.float64)[:, comps]
            m, n = sg.shape[0], sr.shape[0]
            perms = draw_permutations(rng_for(settings.seed, 'mmd_permutations', li, d, r),
                                      settings.permutations, m + n)
            members.append(split_members(m, n, perms))
            pooled.append(np.concatenate([sg, sr]).T[:, :, None])  # (N_s, M, 1)
        big_m = pooled[0].shape[1]
        kern = pooled_kernel(np.concatenate(pooled), settings.mmd_gamma)
        vals = mmd2_from_kernel(kern.reshape(len(chunk), n_s, big_m, big_m),
                                np.stack(members))              # (chunk, N_s, 1 + B)
        obs, null = vals[..., 0], vals[..., 1:]
        sl = slice(start, start + len(chunk))
        stat[sl] = obs
        crit[sl] = null_quantile(null, settings.significance)
        pval[sl] = (1 + np.count_nonzero(null >= obs[..., None], axis=-1)) / (1 + null.shape[-1])
        if progress is not None:
            progress(min(1.0, (start + len(chunk)) / n_tests))

    shape = (n_a, n_d, n_p, n_s)
    stat, crit, pval = stat.reshape(shape), crit.reshape(shape), pval.reshape(shape)
    return _phase3(stat, crit, pval, list(map(float, intervention_values)), settings)


def _phase3(stat: np.ndarray, crit: np.ndarray, pval: np.ndarray, values: list[float],
            settings: EvaluationSettings) -> DisentanglementResult:
    n_a, _, _, n_s = stat.shape
    sig = stat > crit
    value = stat if settings.dip_score == DIP_SCORE_MEAN_MMD else stat - crit
    n_sig = sig.sum(axis=(1, 2))                               # (Na, N_s)
    total = np.where(sig, value, 0.0).sum(axis=(1, 2))
    with np.errstate(invalid='ignore', divide='ignore'):
        score = np.where(n_sig > 0, total / np.maximum(n_sig, 1), np.nan)
    c_g: list[int | None] = []
    d_g: list[float | None] = []
    for li in range(n_a):
        if np.all(np.isnan(score[li])):
            c_g.append(None)
            d_g.append(None)
        else:
            j = int(np.nanargmax(score[li]))
            c_g.append(j)
            d_g.append(float(score[li, j]))
    eligible = [li for li in range(n_a) if d_g[li] is not None]
    eligible.sort(key=lambda li: (-d_g[li], li))
    selected = eligible[:settings.dip_top]
    dip = float(sum(d_g[li] for li in selected)) if selected else 0.0
    dir_ = len({c_g[li] for li in selected}) / n_s
    return DisentanglementResult(
        dip=dip, dir=float(dir_), c_g=c_g, d_g=d_g, selected=selected,
        score=[[None if math.isnan(v) else float(v) for v in row] for row in score],
        n_significant=n_sig.astype(int).tolist(), statistic=stat, critical_value=crit,
        p_value=pval, intervention_values=values)


def _check_keys(kind: str, have: set, want: set) -> None:
    missing, extra = sorted(want - have), sorted(have - want)
    if missing or extra:
        raise ValueError(f'{kind} records do not match the settings: missing {missing[:5]}'
                         f'{"..." if len(missing) > 5 else ""}, unexpected {extra[:5]}'
                         f'{"..." if len(extra) > 5 else ""}')


def nan_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(nan_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(nan_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b
