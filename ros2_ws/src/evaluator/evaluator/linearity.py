"""Latent local linearity, L3 (Section 5.2.2, eq. (10); Section 6.3).

For each of the anchors alpha_i drawn from the prior, P points alpha' are drawn uniformly (in
volume) in the open eps-ball N_eps(alpha_i); an affine map f(alpha') = A alpha' + b is fitted by
least squares from alpha' to the N_s end-state components on ``l3_train`` of them and its mean
squared error is measured on the rest.  L3 is the mean of the per-anchor test MSEs.

Units and conventions (state them in every report):
- ``l3_mse``: mean over anchors of the test MSE, averaged over test points and the N_s components
  (x, y in m^2, yaw in rad^2 mixed; the paper's "MSE").
- ``l3_rmse_x1000``: the authors' code's figure, mean over anchors of 1000 * sqrt(test MSE)
  (mm / mrad scale).  Whether the authors took the root before or after averaging over anchors is
  not known; per-anchor MSEs are kept in the result, so either can be derived.
The train/test split of anchor i is ``rng_for(seed, 'l3_split', i).permutation(P)``.  Yaw is fitted
as is (no wrapping): the task patch keeps yaw inside (-pi/2, pi/2).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from evaluator.settings import EvaluationSettings
from latent_policy_common.seeding import rng_for


@dataclass
class LinearityResult:
    l3_mse: float
    l3_rmse_x1000: float
    per_anchor_mse: list[float]

    def to_dict(self) -> dict[str, Any]:
        return {'l3_mse': self.l3_mse, 'l3_rmse_x1000': self.l3_rmse_x1000,
                'per_anchor_mse': self.per_anchor_mse}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> LinearityResult:
        return cls(**d)


def sample_ball(center: np.ndarray, radius: float, count: int,
                rng: np.random.Generator) -> np.ndarray:
    """``count`` points uniform in volume in the ball of ``radius`` around ``center`` (Na,).

    Direction: a normalised standard normal vector; radius: eps * U^(1/Na) (so the radial density
    grows as r^(Na - 1), as it must for uniformity in Na dims).  Returns float64 (count, Na).
    """
    center = np.asarray(center, dtype=np.float64)
    dim = center.shape[0]
    g = rng.standard_normal((count, dim))
    norms = np.linalg.norm(g, axis=1, keepdims=True)
    norms[norms == 0] = 1.0
    r = radius * rng.uniform(0.0, 1.0, (count, 1)) ** (1.0 / dim)
    return center + g / norms * r


def affine_test_mse(latents: np.ndarray, targets: np.ndarray, train_idx: np.ndarray,
                    test_idx: np.ndarray) -> float:
    """Fit targets ~ A latents + b on train rows by least squares; MSE on test rows."""
    x = np.asarray(latents, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    design = np.concatenate([x, np.ones((x.shape[0], 1))], axis=1)
    coef, *_ = np.linalg.lstsq(design[train_idx], y[train_idx], rcond=None)
    resid = design[test_idx] @ coef - y[test_idx]
    return float(np.mean(resid * resid))


def local_linearity(neighbourhoods: Mapping[int, tuple[np.ndarray, np.ndarray]],
                    settings: EvaluationSettings) -> LinearityResult:
    """L3 from neighbourhoods[i] = (latents (P, Na), end_states (P, 6)), i = 0..anchors-1."""
    want = set(range(settings.l3_anchors))
    if set(neighbourhoods) != want:
        missing = sorted(want - set(neighbourhoods))
        extra = sorted(set(neighbourhoods) - want)
        raise ValueError(f'l3_neighbourhood records do not match l3_anchors='
                         f'{settings.l3_anchors}: missing {missing[:5]}, unexpected {extra[:5]}')
    comps = list(settings.components)
    mses = []
    for i in range(settings.l3_anchors):
        lat, es = neighbourhoods[i]
        if lat.shape[0] != settings.l3_points or es.shape[0] != settings.l3_points:
            raise ValueError(f'L3 anchor {i}: expected {settings.l3_points} points, got '
                             f'{lat.shape[0]} latents and {es.shape[0]} end states')
        if settings.l3_train < lat.shape[1] + 1:
            raise ValueError(f'l3_train={settings.l3_train} cannot fit an affine map of '
                             f'{lat.shape[1]} latent dims')
        order = rng_for(settings.seed, 'l3_split', i).permutation(settings.l3_points)
        mses.append(affine_test_mse(lat, np.asarray(es, dtype=np.float64)[:, comps],
                                    order[:settings.l3_train], order[settings.l3_train:]))
    per = np.asarray(mses)
    return LinearityResult(l3_mse=float(per.mean()),
                           l3_rmse_x1000=float(np.mean(1000.0 * np.sqrt(per))),
                           per_anchor_mse=[float(v) for v in per])
