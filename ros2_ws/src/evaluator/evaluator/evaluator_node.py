"""evaluator node: scores one generative model per EvaluateModel goal over the graph.

It draws latents (evaluator core), asks the trajectory_generator for trajectories
(``generate_trajectories``) and the simulator for end states (``execute_trajectories``) in
batches, computes DiP/DiR, L3 and precision/recall, reports progress as feedback, publishes every
batch of samples on ``evaluation_samples`` (so a bag can recompute the measures) and the metrics
on ``metrics``, and returns (and optionally saves) the result.

Bad goals are answered with STATUS_INVALID_GOAL and the reason; a cancelled goal stops at the
next batch (sampling) or the next distance block / chunk of permutation tests (computing), well
within a second; a peer that stops answering gives STATUS_PEER_UNAVAILABLE, never a hang.

Limits (read-only parameters; docs/design.md "Limits"), checked before anything is allocated
and answered with STATUS_INVALID_GOAL naming the limit: ``max_interventions`` 100 (D),
``max_samples_per_intervention`` 400 (n; one chunk of kernels is 64 (2n)^2 float64, 330 MB at
the limit), ``max_resamples`` 1000 (p), ``max_permutations`` 1000, ``max_permutation_work``
(2n)^2 (permutations + 1) <= 64640000 per MMD test (4x the paper's 400^2 x 101: the time of one
chunk of tests, which is how often a cancel is looked at), ``max_l3_anchors`` 10000,
``max_l3_points`` 20000,
``max_pr_samples`` 100000, ``max_pr_k`` 100, and ``max_trajectories`` 200000 trajectories
sampled by one goal in all (N_alpha D n + anchors x points + pr_samples; the paper's settings
need about 50000).  Results: ``output_dir`` (or the ``results_dir`` parameter) must lie inside
``results_root`` when that is set (a relative output_dir is taken from it); an existing
``<model>.json`` is never replaced unless ``overwrite_results`` is true; names too long for the
file system, folders in which no file can be created (a probe file at the goal: /proc is
refused) and paths outside the root are refused before any work.  The result is written through
the folder opened again at write time one component at a time without following links
(files.write_in_folder): a component swapped for a symbolic link during the evaluation is
refused (STATUS_INVALID_GOAL, nothing written).
Writable parameters (applied at run time): batch_size, peer_timeout; the others are read-only.

Managed node (latent_policy_common.managed): configure checks ``results_root`` / ``results_dir``
(a folder that cannot be written fails it, naming the parameter), activate serves goals, a goal
sent while the node is not active is rejected (the reason is logged and on /diagnostics), a goal
running when the node is deactivated runs to its end; ``autostart`` (default true) configures and
activates at start-up, ``autostart:=false`` leaves that to a lifecycle_manager.
"""
from __future__ import annotations

from pathlib import Path
import time
import uuid

import numpy as np

from evaluator import metrics as M
from evaluator.ros_conversions import metrics_msg, record_to_msg, settings_from_goal
from latent_policy_common import graph_contract as gc
from latent_policy_common.dataset import load_dataset
from latent_policy_common.files import UnsafeFolderError, json_bytes, write_in_folder
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import (
    OneGoalAtATime,
    check_writable_dir,
    confined_path,
    declare,
    finish_goal,
    live_parameters,
    qos_profile,
)
from latent_policy_common.peers import (
    GeneratorPeer,
    PeerError,
    PeerUnavailableError,
    SimulatorPeer,
)
from latent_policy_msgs.action import EvaluateModel
from latent_policy_msgs.msg import EvaluationSamples, ModelMetrics

# Per-goal limits: (parameter, settings field, default, description).  See the module docstring.
GOAL_LIMITS = (
    ('max_interventions', 'interventions', 100, 'Most interventions D per latent dim'),
    ('max_samples_per_intervention', 'samples_per_intervention', 400,
     'Most samples n per intervention (kernel memory grows as n^2)'),
    ('max_resamples', 'resamples', 1000, 'Most resampled training sets p'),
    ('max_permutations', 'permutations', 1000, 'Most permutations per MMD test'),
    ('max_l3_anchors', 'l3_anchors', 10000, 'Most L3 anchors'),
    ('max_l3_points', 'l3_points', 20000, 'Most points per L3 neighbourhood'),
    ('max_pr_samples', 'pr_samples', 100000, 'Most precision/recall samples'),
    ('max_pr_k', 'pr_k', 100, 'Largest precision/recall k'),
)


def sampled_trajectories(settings: M.EvaluationSettings, latent_dim: int) -> int:
    """Trajectories one goal generates and executes (what max_trajectories bounds)."""
    total = 0
    if M.MEASURE_DIP_DIR in settings.measures:
        total += latent_dim * settings.interventions * settings.samples_per_intervention
    if M.MEASURE_L3 in settings.measures:
        total += settings.l3_anchors * settings.l3_points
    if M.MEASURE_PRECISION_RECALL in settings.measures:
        total += settings.pr_samples
    return total


class EvaluatorNode(ManagedNode):

    task = 'model evaluation'

    def __init__(self):
        super().__init__('evaluator')
        self.batch_size = int(declare(self, 'batch_size', 1000,
                                      'Trajectories per generate/execute request',
                                      integer_range=(1, 16384)))
        timeout = float(declare(self, 'peer_timeout', 120.0,
                                'Seconds to wait for the generator or simulator',
                                float_range=(0.1, 3600.0)))
        self.results_dir = declare(self, 'results_dir', '',
                                   'Default folder for result JSON files ("" = goal decides)',
                                   read_only=True)
        self.results_root = declare(self, 'results_root', '',
                                    'Folder every result must lie in ("" = not confined)',
                                    read_only=True)
        self.overwrite = bool(declare(self, 'overwrite_results', False,
                                      'Replace an existing <model>.json result', read_only=True))
        self.limits = {field: int(declare(self, name, default, desc, read_only=True,
                                          integer_range=(1, 1 << 31)))
                       for name, field, default, desc in GOAL_LIMITS}
        self.limit_names = {field: name for name, field, _, _ in GOAL_LIMITS}
        self.max_work = int(declare(self, 'max_permutation_work', 4 * 400 ** 2 * 101,
                                    'Most (2n)^2 (permutations + 1) per MMD test',
                                    read_only=True, integer_range=(1, 1 << 62)))
        self.max_trajectories = int(declare(self, 'max_trajectories', 200000,
                                            'Most trajectories sampled by one goal',
                                            read_only=True, integer_range=(1, 1 << 31)))
        self.generator = GeneratorPeer(self, timeout)
        self.simulator = SimulatorPeer(self, timeout, calls=(gc.EXECUTE_TRAJECTORIES,))
        self.samples_pub = self.create_publisher(EvaluationSamples, gc.EVALUATION_SAMPLES.name,
                                                 qos_profile(gc.EVALUATION_SAMPLES))
        self.metrics_pub = self.create_publisher(ModelMetrics, gc.METRICS.name,
                                                 qos_profile(gc.METRICS))
        self._datasets: dict[str, object] = {}
        self.server = OneGoalAtATime(self, EvaluateModel, gc.EVALUATE_MODEL, self.execute,
                                     'an evaluation')
        live_parameters(self, {'batch_size': (None, lambda v: setattr(self, 'batch_size', v)),
                               'peer_timeout': (None, self.set_timeout)})
        self.get_logger().info('evaluator ready')

    def set_timeout(self, seconds: float) -> None:
        self.generator.timeout = self.simulator.timeout = float(seconds)

    # --- lifecycle ------------------------------------------------------------------------
    def load(self) -> None:
        """Configure: a results folder given by parameter must be usable (else configure
        fails with the reason)."""
        if self.results_root:
            check_writable_dir(Path(self.results_root), 'results_root')
        if self.results_dir:
            check_writable_dir(confined_path(self.results_dir, self.results_root or None,
                                             'results_dir'), 'results_dir')

    def unload(self) -> None:
        self._datasets = {}

    def diagnostic_values(self) -> dict:
        return {'running': str(self.server.lock.locked()).lower(),
                'results_root': self.results_root, 'results_dir': self.results_dir}

    def check_limits(self, settings: M.EvaluationSettings) -> None:
        """ValueError naming the limit when a goal asks for more than the node allows."""
        for field, top in self.limits.items():
            value = getattr(settings, field)
            if value > top:
                raise ValueError(f'{field}={value} exceeds the limit {top} (parameter '
                                 f'{self.limit_names[field]})')
        if M.MEASURE_DIP_DIR in settings.measures:
            work = (2 * settings.samples_per_intervention) ** 2 * (settings.permutations + 1)
            if work > self.max_work:
                raise ValueError(f'(2n)^2 (permutations + 1) = {work} per MMD test exceeds the '
                                 f'limit {self.max_work} (parameter max_permutation_work); '
                                 'use fewer samples_per_intervention or permutations')

    def result_path(self, goal, model_id: str) -> Path | None:
        """Where the result goes (checked: inside results_root, writable, not replacing an
        existing result unless overwrite_results); None when nothing is written."""
        out_dir = goal.output_dir or self.results_dir
        if not out_dir:
            return None
        folder = confined_path(out_dir, self.results_root or None, 'output_dir')
        check_writable_dir(folder, 'output_dir')
        path = confined_path(f'{model_id}.json', str(folder), 'result file')
        if path.exists() and not self.overwrite:
            raise ValueError(f"{path} exists; results are never replaced unless the node's "
                             'overwrite_results parameter is true (choose another output_dir)')
        return path

    # --- peers (batch_size trajectories per request) --------------------------------------
    def _generate(self, model_id: str, latents: np.ndarray) -> np.ndarray:
        return self.generator.generate(latents, model_id=model_id, chunk=self.batch_size)

    def _execute(self, trajectories: np.ndarray) -> np.ndarray:
        return self.simulator.execute(trajectories, chunk=self.batch_size).end_states

    def _dataset(self, path: str):
        if path not in self._datasets:
            data = load_dataset(path)
            self._datasets = {path: data}  # keep one: a client cannot grow the node
        return self._datasets[path]

    # --- the goal -------------------------------------------------------------------------
    def check_goal(self, goal):
        """(settings, data set, served model's info, result path) of a goal the evaluator can
        run; raises _Refused(status, message) otherwise (the model is selected here)."""
        R = EvaluateModel.Result
        try:
            settings = settings_from_goal(goal)
            self.check_limits(settings)
        except (ValueError, TypeError, OverflowError) as e:
            raise _Refused(R.STATUS_INVALID_GOAL, f'invalid settings: {e}') from e
        if not goal.dataset_path:
            raise _Refused(R.STATUS_INVALID_GOAL, 'dataset_path is required (the training '
                                                  'end states and trajectories)')
        try:
            ds = self._dataset(goal.dataset_path)
        except (OSError, ValueError) as e:
            raise _Refused(R.STATUS_INVALID_GOAL, f'cannot load data set: {e}') from e
        try:
            info = self.generator.select(goal.model_id)
        except PeerUnavailableError as e:
            raise _Refused(R.STATUS_PEER_UNAVAILABLE, str(e)) from e
        except PeerError as e:
            raise _Refused(R.STATUS_INVALID_GOAL,
                           f'unknown model {goal.model_id!r}: {e.reason}') from e
        try:
            settings.check_latent_dim(int(info.latent_dim))
            n_traj = sampled_trajectories(settings, int(info.latent_dim))
            if n_traj > self.max_trajectories:
                raise ValueError(f'these settings sample {n_traj} trajectories; the limit is '
                                 f'{self.max_trajectories} per goal (parameter '
                                 'max_trajectories)')
            path = self.result_path(goal, info.model_id)
        except ValueError as e:
            raise _Refused(R.STATUS_INVALID_GOAL, str(e)) from e
        return settings, ds, info, path

    def execute(self, goal_handle):
        goal = goal_handle.request
        R = EvaluateModel.Result
        result = R()

        def finish(status: int, message: str):
            return finish_goal(self, goal_handle, result, status, message, goal.model_id)

        try:
            settings, ds, info, path = self.check_goal(goal)
        except _Refused as e:
            return finish(e.status, e.message)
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
        except RuntimeError as e:  # PeerError: a peer refused a batch
            return finish(R.STATUS_INTERNAL_ERROR, str(e))
        result.metrics = metrics_msg(res, info.model_id, info.family, stamp())
        self.metrics_pub.publish(result.metrics)
        if path is not None:
            try:
                # The folder checked at the goal is opened again now, component by component
                # without following links: a symlink swapped into it meanwhile is refused.
                write_in_folder(path.parent, path.name, json_bytes(res.to_dict()),
                                overwrite=self.overwrite)
                result.result_path = str(path)
            except UnsafeFolderError as e:
                return finish(R.STATUS_INVALID_GOAL, f'output_dir changed during the '
                                                     f'evaluation: {e}')
            except FileExistsError:
                return finish(R.STATUS_INVALID_GOAL, f'{path} appeared during the evaluation; '
                                                     'results are never replaced unless the '
                                                     "node's overwrite_results parameter is true")
            except OSError as e:
                return finish(R.STATUS_INTERNAL_ERROR, f'cannot write {path}: {e}')
        s = res.summary()
        return finish(R.STATUS_OK, f'done in {time.monotonic() - t0:.1f} s: ' + ', '.join(
            f'{k}={v:.4g}' for k, v in s.items() if v is not None))


class _Refused(Exception):
    """A goal ended before it ran: its result status and message."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message


def main(args=None) -> None:
    run_managed_node(EvaluatorNode, args=args)


if __name__ == '__main__':
    main()
