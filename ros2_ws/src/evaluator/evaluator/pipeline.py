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

from evaluator.disentanglement import disentanglement
from evaluator.linearity import local_linearity, sample_ball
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

    records: list[SampleRecord] = []

    def emit(rec: SampleRecord) -> None:
        if should_stop is not None and should_stop():
            raise EvaluationCancelled('evaluation cancelled')
        if on_samples is not None:
            on_samples(rec)
        records.append(rec)

    def report(stage: str, fraction: float) -> None:
        if progress is not None:
            progress(stage, float(min(1.0, max(0.0, fraction))))

    def states(latents: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """(trajectories or None, end states), float32, in generation_batch chunks."""
        trajs, ends = [], []
        for s in range(0, latents.shape[0], settings.generation_batch):
            lat = latents[s:s + settings.generation_batch]
            if should_stop is not None and should_stop():
                raise EvaluationCancelled('evaluation cancelled')
            if end_states_of is not None:
                es = np.asarray(end_states_of(lat))
            else:
                tr = contracts.check_trajectories(generate(lat))
                es = np.asarray(execute(tr))
                trajs.append(tr)
            if es.shape != (lat.shape[0], contracts.END_STATE_DIM):
                raise ValueError(f'end states must be ({lat.shape[0]}, '
                                 f'{contracts.END_STATE_DIM}); got {es.shape}')
            ends.append(es.astype(np.float32))
        return (np.concatenate(trajs) if trajs else None), np.concatenate(ends)

    n = settings.samples_per_intervention
    if MEASURE_DIP_DIR in measures:
        # Phase 1 of Appendix A: D interventions per latent dim on n prior samples each, and
        # p resampled training sets S_r per intervention.
        values = intervention_values(settings.interventions,
                                     settings.resolved_intervention_range(prior))
        total = latent_dim * settings.interventions
        for li in range(latent_dim):
            for d in range(settings.interventions):
                lat = contracts.sample_prior(prior, n, latent_dim,
                                             rng_for(settings.seed, 'dip_latents', li, d))
                lat[:, li] = np.float32(values[d])
                traj, es = states(lat)
                emit(SampleRecord(KIND_INTERVENTION, latent_index=li, intervention_index=d,
                                  intervention_value=float(values[d]), latents=lat,
                                  end_states=es, trajectories=traj))
                for r in range(settings.resamples):
                    idx = rng_for(settings.seed, 'dip_training', li, d, r).choice(
                        train_es.shape[0], n, replace=False)
                    emit(SampleRecord(KIND_TRAINING_RESAMPLE, latent_index=li,
                                      intervention_index=d, resample_index=r,
                                      end_states=train_es[idx].astype(np.float32),
                                      training_indices=idx))
                report(STAGE_DIP_SAMPLING, (li * settings.interventions + d + 1) / total)

    if MEASURE_L3 in measures:
        anchors = contracts.sample_prior(prior, settings.l3_anchors, latent_dim,
                                         rng_for(settings.seed, 'l3_anchors'))
        for i in range(settings.l3_anchors):
            pts = sample_ball(anchors[i], settings.l3_epsilon, settings.l3_points,
                              rng_for(settings.seed, 'l3_ball', i)).astype(np.float32)
            traj, es = states(pts)
            emit(SampleRecord(KIND_L3, latent_index=i, latents=pts, end_states=es,
                              trajectories=traj))
            report(STAGE_L3_SAMPLING, (i + 1) / settings.l3_anchors)

    if MEASURE_PRECISION_RECALL in measures:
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
            emit(SampleRecord(KIND_PR_REFERENCE, batch_index=b,
                              trajectories=training_trajectories[idx], training_indices=idx))
            done += 1
            report(STAGE_PR_SAMPLING, done / total)
        for b in range(n_batches_gen):
            size = min(batch, settings.pr_samples - b * batch)
            lat = contracts.sample_prior(prior, size, latent_dim,
                                         rng_for(settings.seed, 'pr_latents', b))
            if should_stop is not None and should_stop():
                raise EvaluationCancelled('evaluation cancelled')
            traj = contracts.check_trajectories(generate(lat))
            if traj.shape[0] != size:
                raise ValueError(f'generate returned {traj.shape[0]} trajectories for '
                                 f'{size} latents')
            emit(SampleRecord(KIND_PR_GENERATED, batch_index=b, latents=lat,
                              trajectories=traj))
            done += 1
            report(STAGE_PR_SAMPLING, done / total)

    t_sampling = time.monotonic() - t0
    result = recompute_from_samples(records, settings, progress=progress,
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


def recompute_from_samples(records: Iterable[SampleRecord | Mapping[str, Any]],
                           settings: EvaluationSettings,
                           progress: ProgressFn | None = None,
                           should_stop: Callable[[], bool] | None = None) -> EvaluationResult:
    """The measures from recorded samples only (no generator, no simulator), in any order.

    ``records``: SampleRecords or mappings with their fields (as a bag reader yields them).
    Raises ValueError when the records do not match the settings (missing or duplicated batches,
    wrong sizes).
    """
    from latent_policy_common.files import package_versions

    t0 = time.monotonic()
    by_kind: dict[str, dict[tuple[int, ...], SampleRecord]] = defaultdict(dict)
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

    def stage(name: str) -> Callable[[float], None] | None:
        return None if progress is None else (lambda f: progress(name, f))

    result = EvaluationResult(settings=settings, latent_dim=latent_dim)
    n = settings.samples_per_intervention
    if MEASURE_DIP_DIR in settings.measures:
        check_stop()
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
        result.disentanglement = disentanglement(
            {k: r.end_states for k, r in gen.items()},
            {k: r.end_states for k, r in res.items()}, values, settings,
            progress=stage(STAGE_DIP), check_cancel=check_stop)
    if MEASURE_L3 in settings.measures:
        check_stop()
        hood = {}
        for (i,), rec in by_kind[KIND_L3].items():
            if rec.latents is None or rec.end_states is None:
                raise ValueError(f'l3_neighbourhood record {i} lacks latents or end states')
            hood[i] = (rec.latents, rec.end_states)
        result.linearity = local_linearity(hood, settings)
        if progress is not None:
            progress(STAGE_L3, 1.0)
    if MEASURE_PRECISION_RECALL in settings.measures:
        check_stop()
        ref = _concat_batches(by_kind[KIND_PR_REFERENCE], 'pr_reference')
        gen_t = _concat_batches(by_kind[KIND_PR_GENERATED], 'pr_generated')
        if gen_t.shape[0] != settings.pr_samples:
            raise ValueError(f'pr_generated records hold {gen_t.shape[0]} trajectories, '
                             f'settings.pr_samples={settings.pr_samples}')
        result.precision, result.recall = precision_recall(
            ref, gen_t, k=settings.pr_k, row_batch=settings.pr_row_batch,
            col_batch=settings.pr_col_batch, check_cancel=check_stop)
        result.pr_counts = {'generated': int(gen_t.shape[0]), 'reference': int(ref.shape[0])}
        if progress is not None:
            progress(STAGE_PR, 1.0)
    result.metadata.update({
        'compute_s': time.monotonic() - t0,
        'record_counts': {k: len(v) for k, v in sorted(by_kind.items())},
        'versions': package_versions('numpy', 'scipy', 'scikit-learn'),
    })
    return result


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
