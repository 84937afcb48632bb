"""Settings of one model evaluation, with the paper's defaults, and seed derivation.

Every number the measures depend on lives in :class:`EvaluationSettings`; an evaluation is a pure
function of the settings and the recorded samples (see ``pipeline.recompute_from_samples``).
Randomness that is not stored in the samples (MMD permutations, the L3 train/test split) and the
randomness that draws the samples online (prior latents, training resamples, eps-ball points) is
derived from ``settings.seed`` through ``latent_policy_common.seeding.rng_for``, keyed by a named
stream and the indices of the batch, so no result depends on the order in which batches are
produced or replayed.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from typing import Any

import numpy as np

from latent_policy_common import contracts

MEASURE_DIP_DIR = 'dip_dir'
MEASURE_L3 = 'l3'
MEASURE_PRECISION_RECALL = 'precision_recall'
MEASURES = (MEASURE_DIP_DIR, MEASURE_L3, MEASURE_PRECISION_RECALL)

# DiP/DiR per-latent score (Appendix B).  'mean_mmd' is the paper's definition: the mean MMD^2
# over the significant interventions.  'mean_excess' is the authors' code: the mean of
# (MMD^2 - critical value) over the significant interventions.
DIP_SCORE_MEAN_MMD = 'mean_mmd'
DIP_SCORE_MEAN_EXCESS = 'mean_excess'
DIP_SCORES = (DIP_SCORE_MEAN_MMD, DIP_SCORE_MEAN_EXCESS)

# Sanity bounds of the real-valued settings: beyond them a measure is degenerate
# (gamma -> inf: every kernel value 0, DiP = DiR = 0) or the eps-ball / intervention leaves any
# prior's mass (latents are N(0, 1) or U(-1, 1)).  The paper's values are 15, 1.5 and 0.2.
MAX_MMD_GAMMA = 1e6
MAX_LATENT_RANGE = 10.0

@dataclass(frozen=True)
class EvaluationSettings:
    """Every parameter of the measures; defaults are the paper's (Section 6.3, Appendix B)."""

    seed: int = 0
    """Seed of every random stream of one model's evaluation (``seeding.rng_for``)."""
    measures: tuple[str, ...] = MEASURES
    """Which measures to compute: subset of ('dip_dir', 'l3', 'precision_recall')."""
    components: tuple[int, ...] = contracts.METRIC_COMPONENT_INDICES
    """End-state components used by DiP/DiR and L3 (N_s = 3: x, y, yaw)."""

    # --- DiP / DiR (Section 5.2.1, Appendix B) ---
    mmd_gamma: float = 15.0
    """Kernel k(a, b) = exp(-gamma ||a - b||^2)."""
    interventions: int = 5
    """D: interventions per latent dim, I_d = -a + 2a (d - 1) / (D - 1)."""
    intervention_range: float | None = None
    """a; None takes contracts.INTERVENTION_RANGE[prior] (1.5 for N(0, 1), 1 for U(-1, 1))."""
    samples_per_intervention: int = 200
    """n: prior samples per intervention and training end states per resample."""
    resamples: int = 10
    """p: resampled training sets S_r per intervention."""
    permutations: int = 100
    """Random re-splits of the pooled set in each MMD permutation test."""
    significance: float = 0.001
    """eta: critical value is the (1 - eta) quantile of the permutation null."""
    dip_score: str = DIP_SCORE_MEAN_MMD
    """Per-latent score: 'mean_mmd' (paper) or 'mean_excess' (authors' code)."""
    dip_top: int = 3
    """Number of latent dims summed in DiP (the paper's three; min(N_s, N_alpha) when fewer)."""
    mmd_chunk: int = 64
    """Permutation tests evaluated per vectorised chunk (memory ~ chunk * (2n)^2 * 8 bytes)."""

    # --- L3 (Section 5.2.2, Section 6.3) ---
    l3_anchors: int = 50
    """Latents drawn from the prior."""
    l3_points: int = 500
    """Points drawn uniformly (in volume) in each eps-ball."""
    l3_train: int = 350
    """Points the affine map is fitted on; the rest are the test set."""
    l3_epsilon: float = 0.2
    """Radius eps of the neighbourhood N_eps(alpha)."""

    # --- Precision / recall (Kynkaenniemi et al. 2019; Section 6.3) ---
    pr_samples: int = 15000
    """Generated trajectories and (at most) training trajectories compared."""
    pr_k: int = 3
    """k of the k-th nearest neighbour radius."""
    pr_reference_seed: int = 0
    """Seed of the fixed training subset (the same for every model, as in the paper)."""
    pr_row_batch: int = 1024
    """Rows of one distance block."""
    pr_col_batch: int = 8192
    """Columns of one distance block."""

    generation_batch: int = 1000
    """Most latents passed to one generate/execute call."""

    def __post_init__(self) -> None:
        def need(cond: bool, msg: str) -> None:
            if not cond:
                raise ValueError(f'invalid evaluation settings: {msg}')

        object.__setattr__(self, 'measures', tuple(self.measures))
        object.__setattr__(self, 'components', tuple(int(c) for c in self.components))
        need(isinstance(self.seed, (int, np.integer)) and self.seed >= 0,
             f'seed must be an integer >= 0, got {self.seed!r}')
        need(len(self.measures) > 0 and all(m in MEASURES for m in self.measures)
             and len(set(self.measures)) == len(self.measures),
             f'measures must be distinct names from {MEASURES}, got {self.measures}')
        need(len(self.components) > 0 and len(set(self.components)) == len(self.components)
             and all(0 <= c < contracts.END_STATE_DIM for c in self.components),
             f'components must be distinct indices in [0, {contracts.END_STATE_DIM}), '
             f'got {self.components}')
        for name in ('mmd_gamma', 'significance', 'l3_epsilon', 'intervention_range'):
            value = getattr(self, name)
            need(value is None or (isinstance(value, (int, float, np.floating, np.integer))
                                   and not isinstance(value, bool) and math.isfinite(value)),
                 f'{name} must be a finite number, got {value!r}')
        need(0 < self.mmd_gamma <= MAX_MMD_GAMMA,
             f'mmd_gamma must lie in (0, {MAX_MMD_GAMMA:g}], got {self.mmd_gamma}')
        need(self.interventions >= 2,
             f'interventions (D) must be >= 2 (I_d divides by D - 1), got {self.interventions}')
        need(self.intervention_range is None or 0 < self.intervention_range <= MAX_LATENT_RANGE,
             f'intervention_range must lie in (0, {MAX_LATENT_RANGE:g}] or be None, got '
             f'{self.intervention_range}')
        need(self.samples_per_intervention >= 2,
             'samples_per_intervention (n) must be >= 2 (the unbiased MMD^2 divides by n - 1), '
             f'got {self.samples_per_intervention}')
        need(self.resamples >= 1, f'resamples (p) must be >= 1, got {self.resamples}')
        need(self.permutations >= 1, f'permutations must be >= 1, got {self.permutations}')
        need(0.0 < self.significance < 1.0,
             f'significance (eta) must lie in (0, 1), got {self.significance}')
        need(self.dip_score in DIP_SCORES,
             f'dip_score must be one of {DIP_SCORES}, got {self.dip_score!r}')
        need(self.dip_top >= 1, f'dip_top must be >= 1, got {self.dip_top}')
        need(self.mmd_chunk >= 1, f'mmd_chunk must be >= 1, got {self.mmd_chunk}')
        need(self.l3_anchors >= 1, f'l3_anchors must be >= 1, got {self.l3_anchors}')
        need(0 < self.l3_epsilon <= MAX_LATENT_RANGE,
             f'l3_epsilon (eps) must lie in (0, {MAX_LATENT_RANGE:g}], got {self.l3_epsilon}')
        need(2 <= self.l3_train < self.l3_points,
             f'l3_train must satisfy 2 <= l3_train < l3_points (a test set must remain), '
             f'got l3_train={self.l3_train}, l3_points={self.l3_points}')
        need(self.pr_k >= 1, f'pr_k must be >= 1, got {self.pr_k}')
        need(self.pr_samples > self.pr_k,
             f'pr_samples must exceed pr_k (k-th neighbour excluding itself), '
             f'got pr_samples={self.pr_samples}, pr_k={self.pr_k}')
        need(self.pr_reference_seed >= 0,
             f'pr_reference_seed must be >= 0, got {self.pr_reference_seed}')
        need(self.pr_row_batch >= 1 and self.pr_col_batch >= 1,
             'pr_row_batch and pr_col_batch must be >= 1')
        need(self.generation_batch >= 1,
             f'generation_batch must be >= 1, got {self.generation_batch}')

    def check_latent_dim(self, latent_dim: int) -> None:
        """Checks that depend on N_alpha (raise ValueError with the reason)."""
        if latent_dim < 1:
            raise ValueError(f'latent_dim must be >= 1, got {latent_dim}')
        if MEASURE_L3 in self.measures and self.l3_train < latent_dim + 1:
            raise ValueError(f'l3_train={self.l3_train} points cannot determine an affine map '
                             f'of {latent_dim} latent dims (needs >= {latent_dim + 1})')

    def resolved_intervention_range(self, prior: str) -> float:
        """a of Appendix B for a prior (contracts.INTERVENTION_RANGE unless set)."""
        if self.intervention_range is not None:
            return float(self.intervention_range)
        if prior not in contracts.INTERVENTION_RANGE:
            raise ValueError(f'unknown prior {prior!r}; expected one of {contracts.PRIORS}')
        return float(contracts.INTERVENTION_RANGE[prior])

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d['measures'] = list(self.measures)
        d['components'] = list(self.components)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvaluationSettings:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f'unknown evaluation settings: {sorted(unknown)}')
        kw = dict(d)
        for k in ('measures', 'components'):
            if k in kw:
                kw[k] = tuple(kw[k])
        return cls(**kw)


def intervention_values(interventions: int, half_range: float) -> np.ndarray:
    """I_d = -a + 2a (d - 1) / (D - 1), d = 1..D (Appendix B), rounded to float32 (the latents'
    dtype), returned as float64 holding those float32 values."""
    d = np.arange(interventions, dtype=np.float64)
    vals = -half_range + 2.0 * half_range * d / (interventions - 1)
    return vals.astype(np.float32).astype(np.float64)
