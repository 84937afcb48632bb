"""Sensitivity of the correlation findings: the same cells of Tables 3 / 4 read other ways.

Per correlation finding (``findings.Finding.kind``) and family:

- Spearman's rho (rank correlation: immune to one extreme model);
- Pearson on log10(x + c) for the skewed measures (``evaluator.correlation.LOG_MEASURES``:
  L3, precision, recall; c = half the smallest positive value, so zeros stay lowest);
- for DiR, the partial correlation controlling N_alpha (DiR <= 2/3 whenever N_alpha = 2, so
  DiR and N_alpha are confounded);
- a bootstrap interval of R over the policy seeds: each model's seeds are resampled with
  replacement (BOOTSTRAP_RESAMPLES times, numpy default_rng(BOOTSTRAP_SEED)), its label
  recomputed, and R recomputed over the family; the 2.5 / 97.5 percentiles.  With the seeds'
  learning curves (``curve_per_seed``) the label is the maximum of the resampled seeds' mean
  curve, as the label itself; an analysis that keeps only each seed's maximum
  (``label_per_seed``, results/study v1) shifts the label by the resampled seeds' mean maximum
  minus all seeds' mean maximum (said in ``bootstrap_method``).

Pure functions over an analysis's model rows: no ROS, no files.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from evaluator.correlation import LOG_MEASURES, log_pearson, partial_pearson, pearson, spearman
from latent_campaign.findings import FAMILY_NAME, FINDINGS

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
FIVE = ('dip', 'dir', 'l3_mse', 'precision', 'recall')
CURVES, MAXIMA = 'seed curves', 'per-seed maxima (shift)'


def _usable(rows: Sequence[Mapping[str, Any]], family: str, measure: str,
            label: str = 'label') -> list[Mapping[str, Any]]:
    def ok(v):
        return v is not None and math.isfinite(float(v))
    return [r for r in rows if r.get('family') == family
            and all(ok(r.get(m)) for m in (*FIVE, measure, label))]


def resampled_labels(rows: Sequence[Mapping[str, Any]], resamples: int = BOOTSTRAP_RESAMPLES,
                     seed: int = BOOTSTRAP_SEED) -> tuple[np.ndarray, str]:
    """(resamples, n_models) labels with each model's seeds resampled with replacement, and the
    method (CURVES where every row has ``curve_per_seed``, else MAXIMA)."""
    rng = np.random.default_rng(seed)
    use_curves = all(len(r.get('curve_per_seed') or ()) > 0 for r in rows)
    out = np.empty((resamples, len(rows)))
    for j, r in enumerate(rows):
        if use_curves:
            curves = np.asarray(r['curve_per_seed'], np.float64)  # (seeds, iterations)
            idx = rng.integers(0, curves.shape[0], size=(resamples, curves.shape[0]))
            out[:, j] = curves[idx].mean(axis=1).max(axis=1)
        else:
            per = np.asarray(r.get('label_per_seed') or [r['label']], np.float64)
            idx = rng.integers(0, per.size, size=(resamples, per.size))
            out[:, j] = float(r['label']) + per[idx].mean(axis=1) - per.mean()
    return out, CURVES if use_curves else MAXIMA


def bootstrap_r(x: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    """Pearson R of ``x`` against each row of ``labels`` (resamples, n): the 2.5 / 97.5
    percentiles and the number of resamples where R is undefined (a constant label)."""
    x = np.asarray(x, np.float64)
    if np.ptp(x) == 0:
        return {'low': math.nan, 'high': math.nan, 'undefined': int(labels.shape[0])}
    xc = x - x.mean()
    yc = labels - labels.mean(axis=1, keepdims=True)
    den = np.sqrt((xc ** 2).sum()) * np.sqrt((yc ** 2).sum(axis=1))
    ok = den > 0
    r = (yc[ok] @ xc) / den[ok]
    if not r.size:
        return {'low': math.nan, 'high': math.nan, 'undefined': int(labels.shape[0])}
    lo, hi = np.percentile(r, [2.5, 97.5])
    return {'low': float(lo), 'high': float(hi), 'undefined': int((~ok).sum())}


def cell_sensitivity(rows: Sequence[Mapping[str, Any]], family: str, measure: str,
                     resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED
                     ) -> dict[str, Any]:
    """Every sensitivity reading of one Table 3 / 4 cell (family, measure)."""
    use = _usable(rows, family, measure)
    out: dict[str, Any] = {'family': family, 'measure': measure, 'n': len(use)}
    if len(use) < 3:
        return out
    x = np.asarray([float(r[measure]) for r in use])
    y = np.asarray([float(r['label']) for r in use])
    out['pearson'] = pearson(x, y)
    out['spearman'] = spearman(x, y)
    if measure in LOG_MEASURES:
        out['log_pearson'] = log_pearson(x, y)
    if measure == 'dir':
        out['partial_n_alpha'] = partial_pearson(
            x, y, [float(r['latent_dim']) for r in use])
    labels, method = resampled_labels(use, resamples, seed)
    out['bootstrap'] = {**bootstrap_r(x, labels), 'resamples': resamples, 'seed': seed,
                        'method': method}
    return out


def _rp(v: tuple[float, float] | None) -> str:
    if v is None:
        return '-'
    r, p = v
    return 'undefined (constant)' if not math.isfinite(r) else f'{r:+.3f} (p {p:.3g})'


def finding_sensitivity(analysis: Mapping[str, Any], resamples: int = BOOTSTRAP_RESAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> list[dict[str, Any]]:
    """One row per correlation finding: its cells' readings (``cells``) and text columns for
    the report (Spearman, log-Pearson, partial R controlling N_alpha, bootstrap interval)."""
    rows = analysis.get('models', [])
    out = []
    for f in FINDINGS:
        if not f.paper_r:
            continue
        cells = [cell_sensitivity(rows, fam, f.measure, resamples, seed) for fam, _ in f.paper_r]
        multi = len(cells) > 1

        def col(key, fmt, cells=cells, multi=multi):
            parts = []
            for c in cells:
                if key not in c and key != 'bootstrap':
                    continue
                txt = fmt(c.get(key))
                parts.append(f"{FAMILY_NAME[c['family']]} {txt}" if multi else txt)
            return '; '.join(parts) or '-'

        def ci(b):
            if not b or not math.isfinite(b['low']):
                return 'undefined'
            return f"[{b['low']:+.2f}, {b['high']:+.2f}]"
        out.append({'key': f.key, 'finding': f.text,
                    'pearson': col('pearson', _rp), 'spearman': col('spearman', _rp),
                    'log_pearson': col('log_pearson', _rp),
                    'partial_n_alpha': col('partial_n_alpha', _rp),
                    'bootstrap_95': col('bootstrap', ci), 'cells': cells})
    return out
