"""evaluator node: scores one generative model per EvaluateModel goal over the graph.

It draws latents (evaluator core), asks the trajectory_generator for trajectories
(``generate_trajectories``) and the simulator for end states (``execute_trajectories``) in
batches, computes DiP/DiR, L3 and precision/recall, reports progress as feedback, publishes every
batch of samples on ``evaluation_samples`` (so a bag can recompute the measures) and the metrics
on ``metrics``, and returns (and optionally saves) the result.

Bad goals are answered with STATUS_INVALID_GOAL and the reason; a cancelled goal stops at the
next batch; a peer that stops answering gives STATUS_PEER_UNAVAILABLE, never a hang.
"""
from __future__ import annotations

from dataclasses import replace
import json
import math
from pathlib import Path
import time
import uuid

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from evaluator import metrics as M
from evaluator.samples import SampleRecord
from latent_policy_common import contracts
from latent_policy_common import conversions as cv
from latent_policy_common.dataset import load_dataset
from latent_policy_common.node_runtime import (
    OneGoalAtATime,
    PeerUnavailableError,
    ServiceCaller,
    declare,
    finish_goal,
    run_node,
)
from latent_policy_msgs.action import EvaluateModel
from latent_policy_msgs.msg import EvaluationSamples, ModelMetrics
from latent_policy_msgs.srv import ExecuteTrajectories, GenerateTrajectories, SelectModel

RELIABLE = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def settings_from_goal(goal) -> M.EvaluationSettings:
    """Goal fields -> EvaluationSettings; 0 / '' / empty take the paper's defaults."""
    base = M.EvaluationSettings()
    kw = {'seed': int(goal.seed)}
    if goal.measures:
        kw['measures'] = tuple(goal.measures)
    pairs = (('mmd_gamma', goal.gamma), ('interventions', goal.num_interventions),
             ('samples_per_intervention', goal.samples_per_intervention),
             ('resamples', goal.resamples), ('permutations', goal.permutations),
             ('significance', goal.eta), ('intervention_range', goal.intervention_range),
             ('l3_anchors', goal.l3_anchors), ('l3_points', goal.l3_points),
             ('l3_train', goal.l3_train), ('l3_epsilon', goal.l3_epsilon),
             ('pr_samples', goal.pr_samples), ('pr_k', goal.pr_k))
    for name, value in pairs:
        if value != 0:
            default = getattr(base, name)
            kw[name] = float(value) if default is None else type(default)(value)
    # Out-of-range values reach the settings' own validation, which gives the reason.
    return replace(base, **kw)


def record_to_msg(rec: SampleRecord, evaluation_id: str, model_id: str, stamp):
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


class EvaluatorNode(Node):

    def __init__(self):
        super().__init__('evaluator')
        self.batch_size = int(declare(self, 'batch_size', 1000,
                                      'Trajectories per generate/execute request'))
        timeout = float(declare(self, 'peer_timeout', 120.0,
                                'Seconds to wait for the generator or simulator'))
        self.results_dir = declare(self, 'results_dir', '',
                                   'Default folder for result JSON files ("" = goal decides)')
        self.generate_srv = ServiceCaller(self, GenerateTrajectories, 'generate_trajectories',
                                          timeout)
        self.execute_srv = ServiceCaller(self, ExecuteTrajectories, 'execute_trajectories',
                                         timeout)
        self.select_srv = ServiceCaller(self, SelectModel, 'select_model', timeout)
        self.samples_pub = self.create_publisher(EvaluationSamples, 'evaluation_samples',
                                                 RELIABLE)
        self.metrics_pub = self.create_publisher(ModelMetrics, 'metrics', RELIABLE)
        self._datasets: dict[str, object] = {}
        self.server = OneGoalAtATime(self, EvaluateModel, 'evaluate_model', self.execute,
                                     'an evaluation')
        self.get_logger().info('evaluator ready')

    # --- peers ----------------------------------------------------------------------------
    def _generate(self, model_id: str, latents: np.ndarray) -> np.ndarray:
        out = []
        for i in range(0, len(latents), self.batch_size):
            chunk = np.ascontiguousarray(latents[i:i + self.batch_size], np.float32)
            req = GenerateTrajectories.Request(model_id=model_id, num_latents=len(chunk),
                                               latent_dim=chunk.shape[1],
                                               latents=cv.to_float32_list(chunk))
            resp = self.generate_srv(req)
            if resp.status != GenerateTrajectories.Response.STATUS_OK:
                raise RuntimeError(f'generator: {resp.message}')
            out.append(cv.trajectories_from_flat(resp.trajectories, resp.num_trajectories,
                                                 resp.num_joints, resp.num_steps))
        return np.concatenate(out)

    def _execute(self, trajectories: np.ndarray) -> np.ndarray:
        out = []
        for i in range(0, len(trajectories), self.batch_size):
            chunk = np.ascontiguousarray(trajectories[i:i + self.batch_size], np.float32)
            req = ExecuteTrajectories.Request(
                num_trajectories=len(chunk), num_joints=contracts.NUM_JOINTS,
                num_steps=contracts.NUM_STEPS, trajectories=cv.to_float32_list(chunk))
            resp = self.execute_srv(req)
            if resp.status != ExecuteTrajectories.Response.STATUS_OK:
                raise RuntimeError(f'simulator: {resp.message}')
            out.append(cv.from_float_field(resp.end_states, np.float64).reshape(
                len(chunk), contracts.END_STATE_DIM))
        return np.concatenate(out)

    def _dataset(self, path: str):
        if path not in self._datasets:
            self._datasets[path] = load_dataset(path)
        return self._datasets[path]

    # --- the goal -------------------------------------------------------------------------
    def execute(self, goal_handle):
        goal = goal_handle.request
        R = EvaluateModel.Result
        result = R()

        def finish(status: int, message: str):
            return finish_goal(self, goal_handle, result, status, message, goal.model_id)

        try:
            settings = settings_from_goal(goal)
        except (ValueError, TypeError) as e:
            return finish(R.STATUS_INVALID_GOAL, f'invalid settings: {e}')
        if not goal.dataset_path:
            return finish(R.STATUS_INVALID_GOAL, 'dataset_path is required (the training '
                                                 'end states and trajectories)')
        try:
            ds = self._dataset(goal.dataset_path)
        except (OSError, ValueError) as e:
            return finish(R.STATUS_INVALID_GOAL, f'cannot load data set: {e}')
        try:
            sel = self.select_srv(SelectModel.Request(model_id=goal.model_id))
        except PeerUnavailableError as e:
            return finish(R.STATUS_PEER_UNAVAILABLE, str(e))
        if sel.status != SelectModel.Response.STATUS_OK:
            return finish(R.STATUS_INVALID_GOAL, f'unknown model {goal.model_id!r}: '
                                                 f'{sel.message}')
        info = sel.info
        evaluation_id = f'{info.model_id}-{settings.seed}-{uuid.uuid4().hex[:8]}'
        stamp = lambda: self.get_clock().now().to_msg()  # noqa: E731

        def on_samples(rec):
            self.samples_pub.publish(record_to_msg(rec, evaluation_id, info.model_id, stamp()))

        last = [0.0]

        def progress(stage, fraction):
            now = time.monotonic()
            if now - last[0] > 0.5 or fraction >= 1.0:
                last[0] = now
                goal_handle.publish_feedback(EvaluateModel.Feedback(
                    stage=stage, progress=float(fraction), message=f'{info.model_id}: {stage}'))

        t0 = time.monotonic()
        try:
            res = M.evaluate_model(
                generate=lambda z: self._generate(info.model_id, z),
                execute=self._execute, prior=info.prior, latent_dim=int(info.latent_dim),
                training_end_states=np.asarray(ds.end_states),
                training_trajectories=np.asarray(ds.trajectories), settings=settings,
                on_samples=on_samples, progress=progress,
                should_stop=lambda: goal_handle.is_cancel_requested,
                metadata={'model_id': info.model_id, 'family': info.family,
                          'prior': info.prior, 'evaluation_id': evaluation_id,
                          'dataset_sha256': ds.sha256})
        except M.EvaluationCancelled:
            return finish(R.STATUS_CANCELLED, 'cancelled')
        except PeerUnavailableError as e:
            return finish(R.STATUS_PEER_UNAVAILABLE, str(e))
        except ValueError as e:
            return finish(R.STATUS_INVALID_GOAL, str(e))
        except RuntimeError as e:
            return finish(R.STATUS_INTERNAL_ERROR, str(e))
        result.metrics = metrics_msg(res, info.model_id, info.family, stamp())
        self.metrics_pub.publish(result.metrics)
        out_dir = goal.output_dir or self.results_dir
        if out_dir:
            path = Path(out_dir) / f'{info.model_id}.json'
            try:
                M.save_result(path, res, overwrite=True)
                result.result_path = str(path)
            except OSError as e:
                return finish(R.STATUS_INTERNAL_ERROR, f'cannot write {path}: {e}')
        s = res.summary()
        return finish(R.STATUS_OK, f'done in {time.monotonic() - t0:.1f} s: ' + ', '.join(
            f'{k}={v:.4g}' for k, v in s.items() if v is not None))


def main(args=None) -> None:
    run_node(EvaluatorNode, args=args)


if __name__ == '__main__':
    main()
