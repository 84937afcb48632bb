"""Correlation of the measures with policy performance (Section 6.3, Tables 3, 4 and 6).

- Pearson R and its two-sided p-value (scipy.stats.pearsonr) per measure and per family against
  the label (each model's maximum average reward over 3 seeds).
- ARD: scikit-learn ``ARDRegression()`` with default settings on robust-scaled features (median
  removed, divided by the 25-75 interquartile range: sklearn ``RobustScaler`` defaults), target
  the label; the relevance of feature i is ``lambda_[i]``, the estimated precision of its weight
  (lower = more relevant).

Tables come back as plain rows (lists of dicts) for a report writer to turn into markdown / CSV.
A measure that is constant within a family has no Pearson R: its row holds NaN (as scipy does).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence
import warnings

import numpy as np


def pearson(values: Sequence[float], label: Sequence[float]) -> tuple[float, float]:
    """(R, two-sided p-value); (nan, nan) when either input is constant or n < 3."""
    from scipy import stats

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


def robust_scale(features: np.ndarray) -> np.ndarray:
    """Median-centred, IQR(25-75)-scaled columns (a zero IQR scales by 1, as sklearn does)."""
    from sklearn.preprocessing import RobustScaler

    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f'features must be (n_models, n_features); got {x.shape}')
    return RobustScaler().fit_transform(x)


def ard_relevance(features: np.ndarray, target: Sequence[float]) -> np.ndarray:
    """lambda_ of sklearn ARDRegression() (defaults) on robust-scaled features; lower = more
    relevant.  features: (n_models, n_features); target: (n_models,)."""
    from sklearn.linear_model import ARDRegression

    x = robust_scale(features)
    y = np.asarray(target, dtype=np.float64)
    if y.shape != (x.shape[0],):
        raise ValueError(f'target must have shape ({x.shape[0]},); got {y.shape}')
    if x.shape[0] < 2:
        raise ValueError('ARD needs at least 2 models')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError('ARD inputs contain NaN or inf')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', category=RuntimeWarning)
        model = ARDRegression().fit(x, y)
    return np.asarray(model.lambda_, dtype=np.float64)


def _column(models: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    try:
        return np.asarray([float(m[key]) for m in models], dtype=np.float64)
    except KeyError as e:
        raise ValueError(f'a model row lacks {key!r}') from e


def correlation_table(models: Sequence[Mapping[str, Any]], measures: Sequence[str],
                      label: str = 'label') -> list[dict[str, Any]]:
    """Tables 3 / 4 for one family: rows 'pearson_r', 'p_value', 'ard_lambda', one column per
    measure (plus 'row' naming the row).  ``models``: one mapping per model with the measures
    and the label."""
    if len(models) < 3:
        raise ValueError(f'correlation needs at least 3 models, got {len(models)}')
    y = _column(models, label)
    cols = {name: _column(models, name) for name in measures}
    r_row: dict[str, Any] = {'row': 'pearson_r'}
    p_row: dict[str, Any] = {'row': 'p_value'}
    for name, x in cols.items():
        r_row[name], p_row[name] = pearson(x, y)
    lam = ard_relevance(np.stack([cols[n] for n in measures], axis=1), y)
    ard_row: dict[str, Any] = {'row': 'ard_lambda'}
    ard_row.update({name: float(v) for name, v in zip(measures, lam)})
    return [r_row, p_row, ard_row]


def ard_table(models: Sequence[Mapping[str, Any]], measures: Sequence[str],
              label: str = 'label', family: str = 'family') -> list[dict[str, Any]]:
    """Table 6: ARD lambda_ per family and for all models together (row 'models' = family name
    or 'ALL'), one column per measure."""
    families = sorted({str(m[family]) for m in models})
    groups = [(f, [m for m in models if str(m[family]) == f]) for f in families]
    groups.append(('ALL', list(models)))
    rows = []
    for name, group in groups:
        lam = ard_relevance(np.stack([_column(group, c) for c in measures], axis=1),
                            _column(group, label))
        row: dict[str, Any] = {'models': name, 'n_models': len(group)}
        row.update({c: float(v) for c, v in zip(measures, lam)})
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
