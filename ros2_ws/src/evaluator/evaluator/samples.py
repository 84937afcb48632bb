"""Sample records: every batch of samples one evaluation used, as plain arrays.

The evaluator node publishes each record (docs/design.md "Graph": "publishes the samples it used")
so a bag holds everything the measures need; ``pipeline.recompute_from_samples`` turns a collection
of records, in any order, back into the same numbers. Arrays are float32 because the messages are
float32; the online path rounds to float32 before it computes, so both paths see equal inputs.

Kinds and the fields they use (unused integer fields are -1, unused arrays None):

==================  ===========================================  ==============================
kind                keys                                         arrays
==================  ===========================================  ==============================
intervention        latent_index l, intervention_index d,        latents (n, Na), end_states
                    intervention_value I_d                       (n, 6), trajectories (n, 7, 79)
training_resample   latent_index l, intervention_index d,        end_states (n, 6) of S_r,
                    resample_index r                             training_indices (n,)
l3_neighbourhood    latent_index = anchor index i                latents (P, Na), end_states
                                                                 (P, 6), trajectories
pr_generated        batch_index b                                latents (B, Na), trajectories
pr_reference        batch_index b                                trajectories, training_indices
==================  ===========================================  ==============================
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from latent_policy_common import contracts

KIND_INTERVENTION = 'intervention'
KIND_TRAINING_RESAMPLE = 'training_resample'
KIND_L3 = 'l3_neighbourhood'
KIND_PR_GENERATED = 'pr_generated'
KIND_PR_REFERENCE = 'pr_reference'
KINDS = (KIND_INTERVENTION, KIND_TRAINING_RESAMPLE, KIND_L3, KIND_PR_GENERATED,
         KIND_PR_REFERENCE)

_ARRAY_FIELDS = ('latents', 'end_states', 'trajectories', 'training_indices')
_INT_FIELDS = ('latent_index', 'intervention_index', 'resample_index', 'batch_index')


@dataclass
class SampleRecord:
    """One batch of samples (see the module docstring for which fields each kind uses)."""

    kind: str
    latent_index: int = -1
    intervention_index: int = -1
    intervention_value: float = math.nan
    resample_index: int = -1
    batch_index: int = -1
    latents: np.ndarray | None = None          # (n, Na) float32
    end_states: np.ndarray | None = None       # (n, 6) float32
    trajectories: np.ndarray | None = None     # (n, 7, 79) float32
    training_indices: np.ndarray | None = None  # (n,) int64, rows of the training set

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'unknown sample record kind {self.kind!r}; expected one of {KINDS}')
        for name in _INT_FIELDS:
            setattr(self, name, int(getattr(self, name)))
        self.intervention_value = float(self.intervention_value)
        if self.latents is not None:
            self.latents = _as_2d(self.latents, 'latents', None, np.float32)
        if self.end_states is not None:
            self.end_states = _as_2d(self.end_states, 'end_states', contracts.END_STATE_DIM,
                                     np.float32)
        if self.trajectories is not None:
            t = np.asarray(self.trajectories)
            if t.ndim == 2 and t.shape[1] == contracts.TRAJECTORY_DIM:
                t = t.reshape(-1, *contracts.TRAJECTORY_SHAPE)
            if t.ndim != 3 or t.shape[1:] != contracts.TRAJECTORY_SHAPE:
                raise ValueError(f'{self.kind} record: trajectories must have shape '
                                 f'(n, {contracts.NUM_JOINTS}, {contracts.NUM_STEPS}); '
                                 f'got {t.shape}')
            self.trajectories = np.ascontiguousarray(t, dtype=np.float32)
        if self.training_indices is not None:
            self.training_indices = np.asarray(self.training_indices, dtype=np.int64).ravel()
        rows = {name: getattr(self, name).shape[0] for name in _ARRAY_FIELDS
                if getattr(self, name) is not None}
        if len(set(rows.values())) > 1:
            raise ValueError(f'{self.kind} record: arrays disagree on the sample count: {rows}')

    @property
    def size(self) -> int:
        """Number of samples in the batch."""
        for name in _ARRAY_FIELDS:
            arr = getattr(self, name)
            if arr is not None:
                return int(arr.shape[0])
        return 0

    def to_dict(self) -> dict[str, Any]:
        """A plain dict (arrays stay numpy arrays)."""
        return {'kind': self.kind, 'latent_index': self.latent_index,
                'intervention_index': self.intervention_index,
                'intervention_value': self.intervention_value,
                'resample_index': self.resample_index, 'batch_index': self.batch_index,
                'latents': self.latents, 'end_states': self.end_states,
                'trajectories': self.trajectories, 'training_indices': self.training_indices}

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> SampleRecord:
        """Build from a dict; empty arrays (a message's empty float32[]) become None."""
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k not in _ARRAY_FIELDS + _INT_FIELDS + ('kind', 'intervention_value'):
                raise ValueError(f'unknown sample record field {k!r}')
            if k in _ARRAY_FIELDS and v is not None and np.asarray(v).size == 0:
                v = None
            kw[k] = v
        if 'kind' not in kw:
            raise ValueError('sample record without a kind')
        return cls(**kw)


def as_record(rec: SampleRecord | Mapping[str, Any]) -> SampleRecord:
    """Accept a SampleRecord or a mapping with its fields."""
    if isinstance(rec, SampleRecord):
        return rec
    if isinstance(rec, Mapping):
        return SampleRecord.from_mapping(rec)
    raise ValueError(f'expected a SampleRecord or a mapping, got {type(rec).__name__}')


def _as_2d(arr: Any, name: str, cols: int | None, dtype: type) -> np.ndarray:
    a = np.asarray(arr)
    if a.ndim == 1 and cols is not None and a.size % cols == 0:
        a = a.reshape(-1, cols)
    if a.ndim != 2 or (cols is not None and a.shape[1] != cols):
        want = f'(n, {cols})' if cols is not None else '(n, Na)'
        raise ValueError(f'{name} must have shape {want}; got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} contain NaN or inf')
    return np.ascontiguousarray(a, dtype=dtype)
