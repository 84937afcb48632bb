"""EvaluationSamples / ModelMetrics / the EvaluateModel goal <-> the evaluator core's records,
results and settings.

The conversion pairs of the evaluator's message family, next to each other (round-trip tested
in tests/evaluator/test_evaluator_node.py).  ``msg_to_record`` only reads fields, so it works
on a live message and on one decoded from a bag by rosbags: offline replay
(``evaluator.offline``) imports this module without rclpy or the generated message classes,
which the builders import when called (each import says 'deferred: ROS-free readers'; the
offline replay runs with every message package blocked: tests/common/test_import_graph.py).
"""
from __future__ import annotations

from dataclasses import replace
import json
import math
from typing import Any

import numpy as np

from evaluator.samples import SampleRecord
from evaluator.settings import EvaluationSettings
from latent_policy_common import conversions as cv

# The EvaluationSettings fields an EvaluateModel goal carries besides seed and measures, each
# under its own name (0 there: the default); the other settings keep their defaults.
GOAL_SETTINGS = ('mmd_gamma', 'interventions', 'samples_per_intervention', 'resamples',
                 'permutations', 'significance', 'intervention_range', 'l3_anchors',
                 'l3_points', 'l3_train', 'l3_epsilon', 'pr_samples', 'pr_k')


def settings_to_goal(settings: EvaluationSettings, model_id: str, dataset_path: str,
                     output_dir: str):
    """EvaluationSettings (+ what to score, the data set, where to write) -> an EvaluateModel
    goal.  ValueError for a setting the goal cannot carry that is not its default (the
    evaluator would score with the default)."""
    from latent_policy_msgs.action import EvaluateModel  # deferred: ROS-free readers
    carried = {'seed', 'measures', *GOAL_SETTINGS}
    base = EvaluationSettings()
    lost = [f for f, v in settings.to_dict().items()
            if f not in carried and v != base.to_dict()[f]]
    if lost:
        raise ValueError(f'an EvaluateModel goal cannot carry the settings {lost}')
    goal = EvaluateModel.Goal(model_id=model_id, seed=int(settings.seed),
                              measures=list(settings.measures), dataset_path=dataset_path,
                              output_dir=output_dir)
    for name in GOAL_SETTINGS:
        value = getattr(settings, name)
        setattr(goal, name, type(getattr(goal, name))(
            0 if value is None else value))  # 0: the prior's range (intervention_range)
    return goal


def settings_from_goal(goal) -> EvaluationSettings:
    """EvaluateModel goal -> EvaluationSettings; 0 / '' / empty take the paper's defaults.
    Out-of-range values reach the settings' own validation, which gives the reason."""
    base = EvaluationSettings()
    kw: dict[str, Any] = {'seed': int(goal.seed)}
    if goal.measures:
        kw['measures'] = tuple(goal.measures)
    for name in GOAL_SETTINGS:
        value = getattr(goal, name)
        if value != 0:
            default = getattr(base, name)
            kw[name] = float(value) if default is None else type(default)(value)
    return replace(base, **kw)


def record_to_msg(rec: SampleRecord, evaluation_id: str, model_id: str, stamp):
    """SampleRecord -> latent_policy_msgs/EvaluationSamples."""
    from latent_policy_msgs.msg import EvaluationSamples  # deferred: ROS-free readers
    msg = EvaluationSamples()
    msg.header.stamp = stamp
    msg.evaluation_id, msg.model_id, msg.kind = evaluation_id, model_id, rec.kind
    msg.latent_index, msg.intervention_index = rec.latent_index, rec.intervention_index
    msg.intervention_value = float(rec.intervention_value)
    msg.resample_index, msg.batch_index = rec.resample_index, rec.batch_index
    for name in ('latents', 'end_states', 'trajectories'):
        arr = getattr(rec, name)
        if arr is not None:
            cv.tensor_to_msg(arr, getattr(msg, name))
    if rec.training_indices is not None:
        msg.training_indices = np.asarray(rec.training_indices, np.int64).tolist()
    return msg


def msg_to_record(msg) -> SampleRecord:
    """EvaluationSamples (a live message or one decoded from a bag) -> SampleRecord."""
    def arr(t):
        data = np.asarray(t.data, dtype=np.float32)
        return data.reshape(tuple(int(s) for s in t.shape)) if data.size else None
    idx = np.asarray(msg.training_indices, dtype=np.int64)
    return SampleRecord(kind=msg.kind, latent_index=int(msg.latent_index),
                        intervention_index=int(msg.intervention_index),
                        intervention_value=float(msg.intervention_value),
                        resample_index=int(msg.resample_index),
                        batch_index=int(msg.batch_index),
                        latents=arr(msg.latents), end_states=arr(msg.end_states),
                        trajectories=arr(msg.trajectories),
                        training_indices=idx if idx.size else None)


def metrics_msg(result, model_id: str, family: str, stamp):
    """An EvaluationResult -> latent_policy_msgs/ModelMetrics (NaN for a measure not computed)."""
    from latent_policy_msgs.msg import ModelMetrics  # deferred: ROS-free readers
    m = ModelMetrics()
    m.header.stamp = stamp
    m.model_id, m.family, m.latent_dim = model_id, family, int(result.latent_dim)
    nan = math.nan
    m.dip = float(result.dip if result.dip is not None else nan)
    m.dir = float(result.dir if result.dir is not None else nan)
    m.l3_mse = float(result.l3_mse if result.l3_mse is not None else nan)
    m.l3_rmse_x1000 = float(result.l3_rmse_x1000 if result.l3_rmse_x1000 is not None else nan)
    m.precision = float(result.precision if result.precision is not None else nan)
    m.recall = float(result.recall if result.recall is not None else nan)
    m.result_json = json.dumps(result.to_dict(), default=float)
    return m
