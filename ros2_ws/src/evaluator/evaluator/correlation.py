"""Correlation of the measures with policy performance (Section 6.3, Tables 3, 4 and 6).

- Pearson R and its two-sided p-value (scipy.stats.pearsonr) per measure and per family against
  the label (each model's maximum average reward over 3 seeds).
- ARD: scikit-learn ``ARDRegression()`` with default settings on robust-scaled features (median
  removed, divided by the 25-75 interquartile range: sklearn ``RobustScaler`` defaults), target
  the label; the relevance of feature i is ``lambda_[i]``, the estimated precision of its weight
  (lower = more relevant).  A feature of (near-)zero spread -- its interquartile range below
  NEAR_ZERO_SPREAD of its range, e.g. six of nine models at 0 -- is kept out of the fit (its
  lambda is NaN and the table names it): robust scaling would blow its few non-zero values up to
  hundreds or thousands of IQRs and ARD's lambda for it would be an artefact of that.
- Reading the findings with their power: :func:`fisher_z_power`, the probability of p < 0.05
  at n models if the true correlation were r (Fisher z approximation).
- Sensitivity: :func:`spearman`, :func:`log_pearson` (Pearson on log-transformed skewed
  measures) and :func:`partial_pearson` (Pearson of the residuals after regressing out a
  covariate, e.g. DiR controlling N_alpha).

Tables come back as plain rows (lists of dicts) for a report writer to turn into markdown / CSV.
A measure that is constant within a family has no Pearson R: its row holds NaN (as scipy does).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence
import warnings

import numpy as np

# scipy.stats and sklearn are imported by the functions that use them (each such import says
# 'deferred: node start-up'): the evaluator node imports this module through evaluator.metrics
# and never calls them; at its top they would add ~1.4 s (scipy.stats) and ~0.6 s (sklearn) to
# the node's start-up (python -c after importing evaluator.evaluator_node, median of 5 runs on
# the project's 2-core machine under load).

Values = Sequence[float] | np.ndarray
ALPHA = 0.05
"""Two-sided significance level of every test here (the paper's)."""
NEAR_ZERO_SPREAD = 0.01
"""A feature whose interquartile range is below this fraction of its range (max - min) has
(near-)zero spread: robust scaling would put its extreme model beyond 1 / NEAR_ZERO_SPREAD = 100
IQRs from the median.  Constant features (range 0) count too."""
LOG_MEASURES = ('l3_mse', 'precision', 'recall')
"""The skewed measures (several orders of magnitude, or piled up at 0) Pearson is also read on
the log scale for."""


def pearson(values: Values, label: Values) -> tuple[float, float]:
    """(R, two-sided p-value); (nan, nan) when either input is constant or n < 3."""
    from scipy import stats  # deferred: node start-up (see the top of this module)

    x = np.asarray(values, dtype=np.float64)
    y = np.asarray(label, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f'values and label must be equal-length 1-D; got {x.shape}, {y.shape}')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError('pearson inputs contain NaN or inf')
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan, math.nan
    res = stats.pearsonr(x, y)
    return float(res.statistic), float(res.pvalue)


def fisher_z_shift(r: float, n: int) -> float:
    """|E atanh(R_hat)| in standard errors, (|atanh r| + |r| / (2 (n - 1))) sqrt(n - 3): the
    distance of the Fisher z statistic from 0 if the true correlation is r (NaN for n <= 3)."""
    if n <= 3 or not math.isfinite(r) or abs(r) >= 1:
        return math.nan
    return (abs(math.atanh(r)) + abs(r) / (2 * (n - 1))) * math.sqrt(n - 3)


def fisher_z_power(r: float, n: int, alpha: float = ALPHA, same_sign: bool = False) -> float:
    """Probability that a two-sided Pearson test at ``n`` models gives p < ``alpha`` if the true
    correlation is ``r``: the Fisher z approximation atanh(R_hat) ~ N(atanh(r) + r / (2 (n - 1)),
    1 / (n - 3)), with Fisher's (1921) bias term in the mean (without it the power at n = 9 is
    0.04 low against the exact power; with it, within 0.02 for |r| 0.1-0.97 at n 9-20: tests/
    evaluator/test_correlation.py).  ``same_sign``: only the rejections with R_hat of r's sign
    (what 'agrees' needs).  NaN for n <= 3 or a non-finite r."""
    from scipy import stats  # deferred: node start-up (see the top of this module)
    shift = fisher_z_shift(r, n)
    if not math.isfinite(shift):
        return math.nan
    crit = float(stats.norm.ppf(1 - alpha / 2))
    upper = float(stats.norm.sf(crit - shift))
    return upper if same_sign else upper + float(stats.norm.cdf(-crit - shift))


def spearman(values: Values, label: Values) -> tuple[float, float]:
    """(rho, two-sided p) of scipy.stats.spearmanr; (nan, nan) for n < 3 or a constant input."""
    from scipy import stats  # deferred: node start-up (see the top of this module)
    x, y = np.asarray(values, np.float64), np.asarray(label, np.float64)
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan, math.nan
    res = stats.spearmanr(x, y)
    return float(res.statistic), float(res.pvalue)


def log_offset(values: Values) -> float:
    """The offset c of log10(x + c): half the smallest positive value (so zeros -- models that
    cover none of the data -- stay below every non-zero model); 0 when none is zero."""
    x = np.asarray(values, np.float64)
    if np.any(x < 0):
        raise ValueError('log transform of a negative measure')
    pos = x[x > 0]
    if pos.size == x.size:
        return 0.0
    return float(pos.min()) / 2 if pos.size else 1.0


def log_transform(values: Values, offset: float | None = None
                  ) -> np.ndarray:
    """log10(x + c), c = :func:`log_offset` of ``values`` unless given."""
    x = np.asarray(values, np.float64)
    c = log_offset(x) if offset is None else offset
    return np.log10(x + c)


def log_pearson(values: Values, label: Values) -> tuple[float, float]:
    """Pearson (R, two-sided p) of log10(x + c) against the label (c: :func:`log_offset`)."""
    return pearson(log_transform(values), label)


def partial_pearson(values: Values, label: Values, covariate: Values) -> tuple[float, float]:
    """Partial correlation of ``values`` and ``label`` controlling ``covariate``: Pearson R of
    the residuals of both after a least-squares line on the covariate, with its two-sided
    p-value from t = R sqrt((n - 3) / (1 - R^2)) on n - 3 degrees of freedom (one fewer than
    Pearson's for the covariate).  (nan, nan) when a residual is constant or n < 4."""
    from scipy import stats  # deferred: node start-up (see the top of this module)
    x, y, z = (np.asarray(v, np.float64) for v in (values, label, covariate))
    if not (x.shape == y.shape == z.shape and x.ndim == 1):
        raise ValueError('values, label and covariate must be equal-length 1-D')
    if x.size < 4:
        return math.nan, math.nan
    design = np.stack([np.ones_like(z), z], axis=1)

    def residual(v):
        coef, *_ = np.linalg.lstsq(design, v, rcond=None)
        return v - design @ coef
    rx, ry = residual(x), residual(y)
    tol = 1e-12 * max(1.0, float(np.abs(x).max()), float(np.abs(y).max()))
    if np.ptp(rx) <= tol or np.ptp(ry) <= tol:
        return math.nan, math.nan
    r = float(np.clip(np.corrcoef(rx, ry)[0, 1], -1.0, 1.0))
    df = x.size - 3
    if abs(r) == 1.0:
        return r, 0.0
    t = r * math.sqrt(df / (1 - r * r))
    return r, float(2 * stats.t.sf(abs(t), df))


def spread_ratio(features: np.ndarray) -> np.ndarray:
    """Per column: interquartile range (25-75) over range (max - min); 0 for a constant one."""
    x = np.asarray(features, dtype=np.float64)
    iqr = np.percentile(x, 75, axis=0) - np.percentile(x, 25, axis=0)
    rng = np.ptp(x, axis=0)
    return np.where(rng > 0, iqr / np.where(rng > 0, rng, 1.0), 0.0)


def near_zero_spread(features: np.ndarray) -> np.ndarray:
    """Boolean per column: (near-)zero spread (:data:`NEAR_ZERO_SPREAD`)."""
    return spread_ratio(features) < NEAR_ZERO_SPREAD


def robust_scale(features: np.ndarray) -> np.ndarray:
    """Median-centred, IQR(25-75)-scaled columns (a zero IQR scales by 1, as sklearn does)."""
    from sklearn.preprocessing import RobustScaler  # deferred: node start-up (module top)

    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f'features must be (n_models, n_features); got {x.shape}')
    return RobustScaler().fit_transform(x)


def ard_relevance(features: np.ndarray, target: Sequence[float]) -> np.ndarray:
    """lambda_ of sklearn ARDRegression() (defaults) on robust-scaled features; lower = more
    relevant.  features: (n_models, n_features); target: (n_models,).  Columns of
    (near-)zero spread (:func:`near_zero_spread`) are left out of the fit: NaN."""
    from sklearn.linear_model import ARDRegression  # deferred: node start-up (module top)

    raw = np.asarray(features, dtype=np.float64)
    if raw.ndim != 2:
        raise ValueError(f'features must be (n_models, n_features); got {raw.shape}')
    y = np.asarray(target, dtype=np.float64)
    if y.shape != (raw.shape[0],):
        raise ValueError(f'target must have shape ({raw.shape[0]},); got {y.shape}')
    if raw.shape[0] < 2:
        raise ValueError('ARD needs at least 2 models')
    if not (np.all(np.isfinite(raw)) and np.all(np.isfinite(y))):
        raise ValueError('ARD inputs contain NaN or inf')
    keep = ~near_zero_spread(raw)
    out = np.full(raw.shape[1], math.nan)
    if not keep.any():
        return out
    x = robust_scale(raw[:, keep])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', category=RuntimeWarning)
        model = ARDRegression().fit(x, y)
    out[keep] = np.asarray(model.lambda_, dtype=np.float64)
    return out


def _column(models: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    try:
        return np.asarray([float(m[key]) for m in models], dtype=np.float64)
    except KeyError as e:
        raise ValueError(f'a model row lacks {key!r}') from e


def correlation_table(models: Sequence[Mapping[str, Any]], measures: Sequence[str],
                      label: str = 'label') -> list[dict[str, Any]]:
    """Tables 3 / 4 for one family: rows 'pearson_r', 'p_value', 'ard_lambda' and
    'iqr_over_range' (the spread that decides whether ARD sees the measure: below
    NEAR_ZERO_SPREAD it does not, and its lambda is NaN), one column per measure (plus 'row'
    naming the row).  ``models``: one mapping per model with the measures
    and the label."""
    if len(models) < 3:
        raise ValueError(f'correlation needs at least 3 models, got {len(models)}')
    y = _column(models, label)
    cols = {name: _column(models, name) for name in measures}
    r_row: dict[str, Any] = {'row': 'pearson_r'}
    p_row: dict[str, Any] = {'row': 'p_value'}
    for name, x in cols.items():
        r_row[name], p_row[name] = pearson(x, y)
    feats = np.stack([cols[n] for n in measures], axis=1)
    lam = ard_relevance(feats, y)
    ard_row: dict[str, Any] = {'row': 'ard_lambda'}
    ard_row.update({name: float(v) for name, v in zip(measures, lam)})
    spread: dict[str, Any] = {'row': 'iqr_over_range'}
    spread.update({name: float(v) for name, v in zip(measures, spread_ratio(feats))})
    return [r_row, p_row, ard_row, spread]


def ard_table(models: Sequence[Mapping[str, Any]], measures: Sequence[str],
              label: str = 'label', family: str = 'family') -> list[dict[str, Any]]:
    """Table 6: ARD lambda_ per family and for all models together (row 'models' = family name
    or 'ALL'), one column per measure; 'near_zero_spread' lists the measures left out of that
    row's fit (their lambda is NaN)."""
    families = sorted({str(m[family]) for m in models})
    groups = [(f, [m for m in models if str(m[family]) == f]) for f in families]
    groups.append(('ALL', list(models)))
    rows = []
    for name, group in groups:
        feats = np.stack([_column(group, c) for c in measures], axis=1)
        lam = ard_relevance(feats, _column(group, label))
        row: dict[str, Any] = {'models': name, 'n_models': len(group)}
        row.update({c: float(v) for c, v in zip(measures, lam)})
        row['near_zero_spread'] = ', '.join(
            c for c, z in zip(measures, near_zero_spread(feats)) if z)
        rows.append(row)
    return rows


def family_tables(models: Sequence[Mapping[str, Any]], measures: Sequence[str],
                  label: str = 'label', family: str = 'family',
                  extra_measures: Mapping[str, Sequence[str]] | None = None
                  ) -> dict[str, list[dict[str, Any]]]:
    """correlation_table per family; ``extra_measures[family]`` adds family-specific columns
    (e.g. beta for VAEs, lambda and the losses for GANs, as in Tables 3 and 4)."""
    out = {}
    for f in sorted({str(m[family]) for m in models}):
        group = [m for m in models if str(m[family]) == f]
        cols = list(measures) + list((extra_measures or {}).get(f, ()))
        out[f] = correlation_table(group, cols, label)
    return out
