"""The typed result record of one model's evaluation, saved as JSON (docs/design.md, Artifacts)."""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any

from evaluator.disentanglement import DisentanglementResult, nan_equal
from evaluator.linearity import LinearityResult
from evaluator.settings import EvaluationSettings
from latent_policy_common.files import read_json, write_json

SCHEMA = 'latent_policy.evaluator.result/1'


@dataclass
class EvaluationResult:
    """All measures of one model, their settings and seed.

    Equality compares the numbers and settings only; ``metadata`` (model id, prior, versions,
    wall times) is excluded, so an online result equals its offline recomputation.
    """

    settings: EvaluationSettings
    latent_dim: int
    disentanglement: DisentanglementResult | None = None
    linearity: LinearityResult | None = None
    precision: float | None = None
    recall: float | None = None
    pr_counts: dict[str, int] | None = None  # {'generated': N_g, 'reference': N_r}
    metadata: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def dip(self) -> float | None:
        return None if self.disentanglement is None else self.disentanglement.dip

    @property
    def dir(self) -> float | None:
        return None if self.disentanglement is None else self.disentanglement.dir

    @property
    def l3_mse(self) -> float | None:
        return None if self.linearity is None else self.linearity.l3_mse

    @property
    def l3_rmse_x1000(self) -> float | None:
        return None if self.linearity is None else self.linearity.l3_rmse_x1000

    def summary(self) -> dict[str, float | None]:
        """The scalar measures, labelled with their convention."""
        return {'dip': self.dip, 'dir': self.dir,
                'l3_mse': self.l3_mse, 'l3_rmse_x1000': self.l3_rmse_x1000,
                'precision': self.precision, 'recall': self.recall}

    def to_dict(self) -> dict[str, Any]:
        return {
            'schema': SCHEMA,
            'measures': self.summary(),
            'units': {'l3_mse': 'mean over anchors of test MSE over (x, y, yaw); m^2 / rad^2',
                      'l3_rmse_x1000': 'mean over anchors of 1000 * sqrt(test MSE) '
                                       "(authors' code convention)",
                      'dip': f'sum of top d_g, score={self.settings.dip_score}, MMD^2_u',
                      'dir': 'distinct c_g among the top / N_s'},
            'latent_dim': self.latent_dim,
            'settings': self.settings.to_dict(),
            'disentanglement': (None if self.disentanglement is None
                                else self.disentanglement.to_dict()),
            'linearity': None if self.linearity is None else self.linearity.to_dict(),
            'precision': self.precision,
            'recall': self.recall,
            'pr_counts': self.pr_counts,
            'metadata': self.metadata,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvaluationResult:
        if d.get('schema') != SCHEMA:
            raise ValueError(f'not an evaluation result (schema {d.get("schema")!r}, '
                             f'expected {SCHEMA!r})')
        dis = d.get('disentanglement')
        lin = d.get('linearity')
        return cls(settings=EvaluationSettings.from_dict(d['settings']),
                   latent_dim=int(d['latent_dim']),
                   disentanglement=None if dis is None else DisentanglementResult.from_dict(dis),
                   linearity=None if lin is None else LinearityResult.from_dict(lin),
                   precision=d.get('precision'), recall=d.get('recall'),
                   pr_counts=d.get('pr_counts'), metadata=dict(d.get('metadata') or {}))

    def same_numbers(self, other: EvaluationResult) -> bool:
        """Equality of every number (NaN equals NaN), settings included."""
        a, b = self.to_dict(), other.to_dict()
        a.pop('metadata')
        b.pop('metadata')
        return nan_equal(a, b)


def save_result(path: str | os.PathLike, result: EvaluationResult,
                overwrite: bool = False) -> Path:
    """Write the record atomically; an existing file is replaced only with overwrite=True."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f'evaluation result {path} exists; pass overwrite=True to replace')
    return write_json(path, result.to_dict())


def load_result(path: str | os.PathLike) -> EvaluationResult:
    """Read a record written by :func:`save_result`."""
    return EvaluationResult.from_dict(read_json(path))
