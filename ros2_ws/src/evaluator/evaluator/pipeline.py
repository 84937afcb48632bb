"""One model's evaluation: sampling through plain callables, and recomputation from samples.

``evaluate_model`` draws every sample the measures need (phase 1 of DiP/DiR, the L3
neighbourhoods, the precision/recall sets), rounds them to float32, hands each batch to
``on_samples`` (the node publishes it, so a bag holds everything), keeps it, and then computes
the measures with ``recompute_from_samples`` on exactly those records.  Replaying the records of
a bag through ``recompute_from_samples`` therefore gives the same numbers bit for bit (on the
same numpy/BLAS build; blocked matrix products may round differently elsewhere).

Random streams (``latent_policy_common.seeding.rng_for``, all derived from ``settings.seed``):
dip_latents(l, d), dip_training(l, d, r), l3_anchors(), l3_ball(i), pr_latents(b) draw samples
(online only); mmd_permutations(l, d, r) and l3_split(i) are used by the computation; the
precision/recall training subset uses ``settings.pr_reference_seed`` (fixed across models).
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import replace
import logging
import time
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from evaluator.disentanglement import DisentanglementResult, disentanglement
from evaluator.linearity import LinearityResult, local_linearity, sample_ball
from evaluator.precision_recall import precision_recall
from evaluator.results import EvaluationResult
from evaluator.samples import (
    KIND_INTERVENTION,
    KIND_L3,
    KIND_PR_GENERATED,
    KIND_PR_REFERENCE,
    KIND_TRAINING_RESAMPLE,
    SampleRecord,
    as_record,
)
from evaluator.settings import (
    MEASURE_DIP_DIR,
    MEASURE_L3,
    MEASURE_PRECISION_RECALL,
    EvaluationSettings,
    intervention_values,
)
from latent_policy_common import contracts
from latent_policy_common.files import package_versions
from latent_policy_common.seeding import rng_for

logger = logging.getLogger(__name__)

GenerateFn = Callable[[np.ndarray], np.ndarray]          # (n, Na) float32 -> (n, 7, 79)
ExecuteFn = Callable[[np.ndarray], np.ndarray]           # (n, 7, 79) -> (n, 6)
ProgressFn = Callable[[str, float], None]                # (stage, fraction in [0, 1])

# Progress stages, in order.
STAGE_DIP_SAMPLING = 'dip_dir_sampling'
STAGE_L3_SAMPLING = 'l3_sampling'
STAGE_PR_SAMPLING = 'precision_recall_sampling'
STAGE_DIP = 'dip_dir'
STAGE_L3 = 'l3'
STAGE_PR = 'precision_recall'


class EvaluationCancelled(RuntimeError):
    """Raised when ``should_stop()`` returned True; no result is produced."""


def evaluate_model(*, generate: GenerateFn | None, prior: str, latent_dim: int,
                   training_end_states: np.ndarray,
                   training_trajectories: np.ndarray | None = None,
                   execute: ExecuteFn | None = None,
                   end_states_of: Callable[[np.ndarray], np.ndarray] | None = None,
                   settings: EvaluationSettings | None = None, seed: int | None = None,
                   on_samples: Callable[[SampleRecord], None] | None = None,
                   progress: ProgressFn | None = None,
                   should_stop: Callable[[], bool] | None = None,
                   metadata: Mapping[str, Any] | None = None) -> EvaluationResult:
    """Evaluate one generative model (Section 5.2 measures, Section 6.3 settings).

    Args:
        generate: latents (n, Na) float32 -> trajectories (n, 7, 79); needed for precision /
            recall, and for DiP/DiR and L3 unless ``end_states_of`` is given.
        prior: contracts.PRIOR_NORMAL or contracts.PRIOR_UNIFORM.
        latent_dim: N_alpha.
        training_end_states: (N, 6) end states of the training trajectories (S_r source).
        training_trajectories: (N, 7, 79), the precision/recall reference (needed for it).
        execute: trajectories (n, 7, 79) float32 -> end states (n, 6).
        end_states_of: latents -> end states in one call (replaces generate + execute for DiP/DiR
            and L3; its records then carry no trajectories).
        settings: EvaluationSettings (paper defaults when None).
        seed: overrides ``settings.seed`` when given.
        on_samples: called with every SampleRecord before it is used.
        progress: called as progress(stage, fraction).
        should_stop: polled between batches; True raises EvaluationCancelled.
        metadata: copied into the result's metadata (model id, family, ...).
    """
    t0 = time.monotonic()
    settings = settings or EvaluationSettings()
    if seed is not None:
        settings = replace(settings, seed=int(seed))
    latent_dim, train_es, training_trajectories = _check_inputs(
        settings, prior, latent_dim, training_end_states, training_trajectories, generate,
        execute, end_states_of)
    sampler = _Sampler(settings, generate, execute, end_states_of, on_samples, progress,
                       should_stop)
    measures = settings.measures
    if MEASURE_DIP_DIR in measures:
        _sample_dip_dir(sampler, prior, latent_dim, train_es)
    if MEASURE_L3 in measures:
        _sample_l3(sampler, prior, latent_dim)
    if MEASURE_PRECISION_RECALL in measures:
        assert training_trajectories is not None  # _check_inputs requires it
        _sample_precision_recall(sampler, prior, latent_dim, training_trajectories)

    t_sampling = time.monotonic() - t0
    result = recompute_from_samples(sampler.records, settings, progress=progress,
                                    should_stop=should_stop)
    if result.latent_dim != latent_dim:  # pragma: no cover - guarded by construction
        raise RuntimeError('latent_dim of the records differs from the argument')
    result.metadata.update(dict(metadata or {}))
    result.metadata.update({
        'prior': prior,
        'intervention_range': (settings.resolved_intervention_range(prior)
                               if MEASURE_DIP_DIR in measures else None),
        'training_set_size': int(train_es.shape[0]),
        'sampling_s': t_sampling,
        'total_s': time.monotonic() - t0,
    })
    return result


def _check_inputs(settings: EvaluationSettings, prior: str, latent_dim: int,
                  training_end_states: np.ndarray, training_trajectories: np.ndarray | None,
                  generate: GenerateFn | None, execute: ExecuteFn | None,
                  end_states_of: Callable[[np.ndarray], np.ndarray] | None
                  ) -> tuple[int, np.ndarray, np.ndarray | None]:
    """Reject arguments that cannot give the selected measures, before any sample is drawn.

    Returns (latent_dim as int, the training end states as an array, the checked training
    trajectories or None when precision/recall is not selected).
    """
    if prior not in contracts.PRIORS:
        raise ValueError(f'unknown prior {prior!r}; expected one of {contracts.PRIORS}')
    latent_dim = int(latent_dim)
    settings.check_latent_dim(latent_dim)
    train_es = np.asarray(training_end_states)
    if train_es.ndim != 2 or train_es.shape[1] != contracts.END_STATE_DIM:
        raise ValueError(f'training_end_states must be (N, {contracts.END_STATE_DIM}); '
                         f'got {train_es.shape}')
    if not np.all(np.isfinite(train_es)):
        raise ValueError('training_end_states contain NaN or inf')
    measures = settings.measures
    needs_states = MEASURE_DIP_DIR in measures or MEASURE_L3 in measures
    if needs_states and end_states_of is None and (generate is None or execute is None):
        raise ValueError('DiP/DiR and L3 need end states: pass generate and execute, '
                         'or end_states_of')
    if MEASURE_DIP_DIR in measures and train_es.shape[0] < settings.samples_per_intervention:
        raise ValueError(f'DiP/DiR resamples n={settings.samples_per_intervention} training end '
                         f'states without replacement but only {train_es.shape[0]} are given')
    if MEASURE_PRECISION_RECALL in measures:
        if generate is None:
            raise ValueError('precision/recall needs generate')
        if training_trajectories is None:
            raise ValueError('precision/recall needs training_trajectories')
        training_trajectories = contracts.check_trajectories(training_trajectories)
        if training_trajectories.shape[0] <= settings.pr_k:
            raise ValueError(f'precision/recall needs more than k={settings.pr_k} training '
                             f'trajectories, got {training_trajectories.shape[0]}')
    return latent_dim, train_es, training_trajectories


class _Sampler:
    """The online side of one evaluation: keeps every record it emits, reports progress, polls
    ``should_stop`` and turns latents into end states through the model and the simulator."""

    def __init__(self, settings: EvaluationSettings, generate: GenerateFn | None,
                 execute: ExecuteFn | None,
                 end_states_of: Callable[[np.ndarray], np.ndarray] | None,
                 on_samples: Callable[[SampleRecord], None] | None,
                 progress: ProgressFn | None, should_stop: Callable[[], bool] | None) -> None:
        self.settings = settings
        self.generate = generate
        self.execute = execute
        self.end_states_of = end_states_of
        self.on_samples = on_samples
        self.progress = progress
        self.should_stop = should_stop
        self.records: list[SampleRecord] = []

    def check_stop(self) -> None:
        if self.should_stop is not None and self.should_stop():
            raise EvaluationCancelled('evaluation cancelled')

    def emit(self, rec: SampleRecord) -> None:
        """Hand ``rec`` to ``on_samples`` and keep it (after a cancel check)."""
        self.check_stop()
        if self.on_samples is not None:
            self.on_samples(rec)
        self.records.append(rec)

    def report(self, stage: str, fraction: float) -> None:
        if self.progress is not None:
            self.progress(stage, float(min(1.0, max(0.0, fraction))))

    def trajectories(self, latents: np.ndarray) -> np.ndarray:
        """g(latents): checked trajectories (n, 7, 79)."""
        assert self.generate is not None  # _check_inputs requires it
        return contracts.check_trajectories(self.generate(latents))

    def states(self, latents: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """(trajectories or None, end states), float32, in generation_batch chunks."""
        batch = self.settings.generation_batch
        trajs, ends = [], []
        for s in range(0, latents.shape[0], batch):
            lat = latents[s:s + batch]
            self.check_stop()
            if self.end_states_of is not None:
                es = np.asarray(self.end_states_of(lat))
            else:
                assert self.execute is not None  # _check_inputs requires it
                tr = self.trajectories(lat)
                es = np.asarray(self.execute(tr))
                trajs.append(tr)
            if es.shape != (lat.shape[0], contracts.END_STATE_DIM):
                raise ValueError(f'end states must be ({lat.shape[0]}, '
                                 f'{contracts.END_STATE_DIM}); got {es.shape}')
            ends.append(es.astype(np.float32))
        return (np.concatenate(trajs) if trajs else None), np.concatenate(ends)


def _sample_dip_dir(sampler: _Sampler, prior: str, latent_dim: int,
                    train_es: np.ndarray) -> None:
    """DiP/DiR phase 1 (Section 5.2.1, Appendix B): for every latent dim l and intervention
    alpha_l = I_d, the end states S_g^{l-I_d} of n prior samples, then the p resampled training
    sets S_r of n end states each (drawn without replacement)."""
    settings = sampler.settings
    n = settings.samples_per_intervention
    values = intervention_values(settings.interventions,
                                 settings.resolved_intervention_range(prior))
    total = latent_dim * settings.interventions
    for li in range(latent_dim):
        for d in range(settings.interventions):
            lat = contracts.sample_prior(prior, n, latent_dim,
                                         rng_for(settings.seed, 'dip_latents', li, d))
            lat[:, li] = np.float32(values[d])
            traj, es = sampler.states(lat)
            sampler.emit(SampleRecord(KIND_INTERVENTION, latent_index=li, intervention_index=d,
                                      intervention_value=float(values[d]), latents=lat,
                                      end_states=es, trajectories=traj))
            for r in range(settings.resamples):
                idx = rng_for(settings.seed, 'dip_training', li, d, r).choice(
                    train_es.shape[0], n, replace=False)
                sampler.emit(SampleRecord(KIND_TRAINING_RESAMPLE, latent_index=li,
                                          intervention_index=d, resample_index=r,
                                          end_states=train_es[idx].astype(np.float32),
                                          training_indices=idx))
            sampler.report(STAGE_DIP_SAMPLING, (li * settings.interventions + d + 1) / total)


def _sample_l3(sampler: _Sampler, prior: str, latent_dim: int) -> None:
    """L3 neighbourhoods (Section 5.2.2): anchors from the prior, and for each one
    ``l3_points`` latents in its epsilon-ball N_epsilon(alpha) with their end states."""
    settings = sampler.settings
    anchors = contracts.sample_prior(prior, settings.l3_anchors, latent_dim,
                                     rng_for(settings.seed, 'l3_anchors'))
    for i in range(settings.l3_anchors):
        pts = sample_ball(anchors[i], settings.l3_epsilon, settings.l3_points,
                          rng_for(settings.seed, 'l3_ball', i)).astype(np.float32)
        traj, es = sampler.states(pts)
        sampler.emit(SampleRecord(KIND_L3, latent_index=i, latents=pts, end_states=es,
                                  trajectories=traj))
        sampler.report(STAGE_L3_SAMPLING, (i + 1) / settings.l3_anchors)


def _sample_precision_recall(sampler: _Sampler, prior: str, latent_dim: int,
                             training_trajectories: np.ndarray) -> None:
    """Precision/recall sets (Section 5.2.3): the reference (a subset of the training
    trajectories, fixed across models by ``pr_reference_seed``), then ``pr_samples`` generated
    trajectories, both in generation_batch batches."""
    settings = sampler.settings
    n_train = training_trajectories.shape[0]
    n_ref = min(settings.pr_samples, n_train)
    if n_ref < settings.pr_samples:
        logger.warning('precision/recall: only %d training trajectories; using all of them '
                       'as the reference (pr_samples=%d)', n_train, settings.pr_samples)
    ref_idx = np.sort(rng_for(settings.pr_reference_seed, 'pr_reference').choice(
        n_train, n_ref, replace=False))
    batch = settings.generation_batch
    n_batches_ref = -(-n_ref // batch)
    n_batches_gen = -(-settings.pr_samples // batch)
    done, total = 0, n_batches_ref + n_batches_gen
    for b in range(n_batches_ref):
        idx = ref_idx[b * batch:(b + 1) * batch]
        sampler.emit(SampleRecord(KIND_PR_REFERENCE, batch_index=b,
                                  trajectories=training_trajectories[idx], training_indices=idx))
        done += 1
        sampler.report(STAGE_PR_SAMPLING, done / total)
    for b in range(n_batches_gen):
        size = min(batch, settings.pr_samples - b * batch)
        lat = contracts.sample_prior(prior, size, latent_dim,
                                     rng_for(settings.seed, 'pr_latents', b))
        sampler.check_stop()
        traj = sampler.trajectories(lat)
        if traj.shape[0] != size:
            raise ValueError(f'generate returned {traj.shape[0]} trajectories for '
                             f'{size} latents')
        sampler.emit(SampleRecord(KIND_PR_GENERATED, batch_index=b, latents=lat,
                                  trajectories=traj))
        done += 1
        sampler.report(STAGE_PR_SAMPLING, done / total)


# Records by kind, then by key (_key).  recompute_from_samples builds it as a defaultdict and
# the measures index it by kind, so a selected measure's kinds appear in ``record_counts`` (as
# 0) even when no record of them arrived.
_ByKind = dict[str, dict[tuple[int, ...], SampleRecord]]


def recompute_from_samples(records: Iterable[SampleRecord | Mapping[str, Any]],
                           settings: EvaluationSettings,
                           progress: ProgressFn | None = None,
                           should_stop: Callable[[], bool] | None = None) -> EvaluationResult:
    """The measures from recorded samples only (no generator, no simulator), in any order.

    ``records``: SampleRecords or mappings with their fields (as a bag reader yields them).
    Raises ValueError when the records do not match the settings (missing or duplicated batches,
    wrong sizes).
    """
    t0 = time.monotonic()
    by_kind: _ByKind = defaultdict(dict)
    for raw in records:
        rec = as_record(raw)
        key = _key(rec)
        if key in by_kind[rec.kind]:
            raise ValueError(f'duplicate {rec.kind} record for key {key}')
        by_kind[rec.kind][key] = rec
    latent_dim = _latent_dim(by_kind)

    def check_stop() -> None:
        if should_stop is not None and should_stop():
            raise EvaluationCancelled('evaluation cancelled')

    result = EvaluationResult(settings=settings, latent_dim=latent_dim)
    if MEASURE_DIP_DIR in settings.measures:
        check_stop()
        result.disentanglement = _compute_dip_dir(
            by_kind, settings, None if progress is None else (lambda f: progress(STAGE_DIP, f)),
            check_stop)
    if MEASURE_L3 in settings.measures:
        check_stop()
        result.linearity = _compute_l3(by_kind, settings)
        if progress is not None:
            progress(STAGE_L3, 1.0)
    if MEASURE_PRECISION_RECALL in settings.measures:
        check_stop()
        result.precision, result.recall, result.pr_counts = _compute_precision_recall(
            by_kind, settings, check_stop)
        if progress is not None:
            progress(STAGE_PR, 1.0)
    result.metadata.update({
        'compute_s': time.monotonic() - t0,
        'record_counts': {k: len(v) for k, v in sorted(by_kind.items())},
        'versions': package_versions('numpy', 'scipy', 'scikit-learn'),
    })
    return result


def _compute_dip_dir(by_kind: _ByKind, settings: EvaluationSettings,
                     progress: Callable[[float], None] | None,
                     check_stop: Callable[[], None]) -> DisentanglementResult:
    """DiP/DiR (Section 5.2.1, Appendix B phases 2-3) from the intervention and training
    resample records, after checking their sizes and intervention values."""
    n = settings.samples_per_intervention
    gen = by_kind[KIND_INTERVENTION]
    res = by_kind[KIND_TRAINING_RESAMPLE]
    for key, rec in gen.items():
        if rec.end_states is None or rec.end_states.shape[0] != n:
            raise ValueError(f'intervention record {key}: expected {n} end states')
        if rec.latents is not None and not np.all(
                rec.latents[:, rec.latent_index] == np.float32(rec.intervention_value)):
            raise ValueError(f'intervention record {key}: latents do not hold the '
                             f'intervention value {rec.intervention_value}')
    for key, rec in res.items():
        if rec.end_states is None or rec.end_states.shape[0] != n:
            raise ValueError(f'training_resample record {key}: expected {n} end states')
    values = [gen[(0, d)].intervention_value if (0, d) in gen else float('nan')
              for d in range(settings.interventions)]
    return disentanglement(
        {k: r.end_states for k, r in gen.items()},
        {k: r.end_states for k, r in res.items()}, values, settings,
        progress=progress, check_cancel=check_stop)


def _compute_l3(by_kind: _ByKind, settings: EvaluationSettings) -> LinearityResult:
    """Latent local linearity L3 (Section 5.2.2) from the neighbourhood records."""
    hood = {}
    for (i,), rec in by_kind[KIND_L3].items():
        if rec.latents is None or rec.end_states is None:
            raise ValueError(f'l3_neighbourhood record {i} lacks latents or end states')
        hood[i] = (rec.latents, rec.end_states)
    return local_linearity(hood, settings)


def _compute_precision_recall(by_kind: _ByKind, settings: EvaluationSettings,
                              check_stop: Callable[[], None]
                              ) -> tuple[float, float, dict[str, int]]:
    """Precision and recall (Section 5.2.3) of the generated against the reference
    trajectories, and the two set sizes."""
    ref = _concat_batches(by_kind[KIND_PR_REFERENCE], 'pr_reference')
    gen_t = _concat_batches(by_kind[KIND_PR_GENERATED], 'pr_generated')
    if gen_t.shape[0] != settings.pr_samples:
        raise ValueError(f'pr_generated records hold {gen_t.shape[0]} trajectories, '
                         f'settings.pr_samples={settings.pr_samples}')
    precision, recall = precision_recall(
        ref, gen_t, k=settings.pr_k, row_batch=settings.pr_row_batch,
        col_batch=settings.pr_col_batch, check_cancel=check_stop)
    return precision, recall, {'generated': int(gen_t.shape[0]), 'reference': int(ref.shape[0])}


def _key(rec: SampleRecord) -> tuple[int, ...]:
    if rec.kind == KIND_INTERVENTION:
        return (rec.latent_index, rec.intervention_index)
    if rec.kind == KIND_TRAINING_RESAMPLE:
        return (rec.latent_index, rec.intervention_index, rec.resample_index)
    if rec.kind == KIND_L3:
        return (rec.latent_index,)
    return (rec.batch_index,)


def _latent_dim(by_kind: Mapping[str, Mapping[tuple[int, ...], SampleRecord]]) -> int:
    dims = {rec.latents.shape[1] for recs in by_kind.values() for rec in recs.values()
            if rec.latents is not None}
    if len(dims) > 1:
        raise ValueError(f'records disagree on the latent dimension: {sorted(dims)}')
    if dims:
        return int(dims.pop())
    interventions = by_kind.get(KIND_INTERVENTION, {})
    if interventions:
        return 1 + max(k[0] for k in interventions)
    raise ValueError('cannot tell the latent dimension: no record carries latents')


def _concat_batches(recs: Mapping[tuple[int, ...], SampleRecord], kind: str) -> np.ndarray:
    if not recs:
        raise ValueError(f'no {kind} records')
    keys = sorted(recs)
    if keys != [(b,) for b in range(len(keys))]:
        raise ValueError(f'{kind} batch indices must be 0..{len(keys) - 1}; got '
                         f'{[k[0] for k in keys][:10]}')
    for k in keys:
        if recs[k].trajectories is None:
            raise ValueError(f'{kind} record {k[0]} lacks trajectories')
    return np.concatenate([recs[k].trajectories for k in keys])
