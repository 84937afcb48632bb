"""visuomotor_policy node: a trained pi_theta(alpha | s) driving the arm from camera images.

Action (relative names):
  pick                  latent_policy_msgs/PickObject: act on the latest camera image (or reset
                        a seeded scene first), alpha = pi's mean or a seeded sample, g(alpha),
                        publish it to the controller, wait for the scene's outcome; feedback is
                        the phase; the result holds alpha, the trajectory sent, reward, success,
                        end state and the latency of every phase
Topics:
  camera/image_raw (sub)                        sensor_msgs/Image rgb8 / bgr8, any size of the
                                                training aspect ratio (area-resized as in
                                                training); a wrong encoding, size or an empty
                                                image is refused (diagnostics WARN)
  right_arm_controller/joint_trajectory (pub)   trajectory_msgs/JointTrajectory: the ros2_control
                                                joint_trajectory_controller convention, 79 points
                                                at time_from_start 0.1 s .. 7.9 s with the
                                                positions integrated from the velocities;
                                                the joint names and no points to stop it
  scene_outcome (sub)                           latent_policy_msgs/SceneOutcome of yumi_sim (or
                                                any evaluator of the real scene)
Clients: reset_scene (yumi_sim), generate_trajectories (trajectory_generator; parameter
``generator:=bundle`` runs the bundle's generator in this process instead).

Parameters: ``bundle`` (export_policy folder) or ``policy_run`` (+ ``iteration``, ``model``,
``models_dir``: exported to a temporary bundle at configure), ``generator``, ``threads``
(read-only), and two writable ones, applied from the next pick on: ``pick_timeout`` (s, in
[0.001, 3600]: the time limit of a goal whose ``timeout`` is 0; a goal's own ``timeout`` > 0 is
used instead, larger or smaller) and ``peer_timeout`` (s, in [0.001, 600]: the most one
reset_scene / generate_trajectories call waits; a pick whose own time left is shorter waits only
that).  A value outside its range (nan, inf, negative) is refused with the reason.

Cancel and stop, as a robot integrator expects: once a cancel is accepted nothing more is
published on the controller topic (the check and the publication share a lock with the cancel
callback); a cancel accepted after the trajectory was published stops the motion at once, from
the cancel callback, the way a joint_trajectory_controller is stopped (a JointTrajectory with the
joint names and no points), and the result (CANCELLED) carries the trajectory sent and, when the
scene reports it within 1 s, where the arm halted.  A pick that fails after publishing (TIMEOUT,
an error) stops its motion the same way.  Statuses: TIMEOUT when the pick's own time ran out
(also during a reset_scene / generate call it limited), PEER_UNAVAILABLE when a peer did not
answer within ``peer_timeout`` or is not there, INTERRUPTED when the scene stopped or replaced
the motion (another trajectory, an empty one, a reset).

Managed node: configure loads the bundle, activate serves picks, deactivate refuses them (kept
loaded), cleanup frees; a goal in any state but active is answered STATUS_NOT_ACTIVE with the
reason.  Diagnostics on /diagnostics at 1 Hz (model id, last
latencies, picks served / refused, last refusal).
"""
from __future__ import annotations

import shutil
import tempfile
import threading
import time
import traceback

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from sensor_msgs.msg import Image
import torch
from trajectory_msgs.msg import JointTrajectory

from latent_deploy.bundle import PolicyBundle, export_bundle
from latent_policy_common import contracts
from latent_policy_common import conversions as cv
from latent_policy_common import graph_contract as gc
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import declare, live_parameters, qos_profile
from latent_policy_common.peers import (
    GeneratorPeer,
    PeerError,
    PeerUnavailableError,
    SimulatorPeer,
)
from latent_policy_msgs.action import PickObject
from latent_policy_msgs.msg import SceneOutcome
from yumi_sim_bridge.kinematics import joint_path

ENCODINGS = ('rgb8', 'bgr8')
R = PickObject.Result
PICK_TIMEOUT_RANGE = (0.001, 3600.0)   # s, parameter pick_timeout
PEER_TIMEOUT_RANGE = (0.001, 600.0)    # s, parameter peer_timeout
HALT_REPORT_S = 1.0  # how long a cancelled / failed pick waits for where its motion halted


class PickError(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def image_from_msg(msg: Image) -> np.ndarray:
    """sensor_msgs/Image (rgb8 or bgr8, any step) -> (H, W, 3) uint8 RGB, or ValueError."""
    if msg.encoding not in ENCODINGS:
        raise ValueError(f'encoding {msg.encoding!r} not supported (use {" or ".join(ENCODINGS)})')
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h == 0 or w == 0 or len(msg.data) == 0:
        raise ValueError(f'empty image ({w}x{h}, {len(msg.data)} bytes)')
    if step < 3 * w or len(msg.data) != step * h:
        raise ValueError(f'{len(msg.data)} bytes with step {step} do not make a {w}x{h} '
                         f'{msg.encoding} image')
    img = np.frombuffer(bytes(msg.data), np.uint8).reshape(h, step)[:, :3 * w].reshape(h, w, 3)
    return np.ascontiguousarray(img[:, :, ::-1] if msg.encoding == 'bgr8' else img)


def stamp_key(stamp) -> tuple[int, int]:
    return int(stamp.sec), int(stamp.nanosec)


def check_seconds(value) -> None:
    """ValueError unless a finite number of seconds > 0 (the ranges say how far)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or \
            not np.isfinite(value) or value <= 0:
        raise ValueError(f'must be a finite number of seconds > 0; got {value!r}')


def stop_message() -> JointTrajectory:
    """The joint_trajectory_controller's stop: the joint names and no points (stamp 0: now)."""
    return JointTrajectory(joint_names=list(contracts.JOINT_NAMES))


class VisuomotorPolicyNode(ManagedNode):

    task = 'visuomotor policy'

    def __init__(self):
        super().__init__('visuomotor_policy')
        self.bundle_path = declare(self, 'bundle', '', 'Policy bundle folder (export_policy)',
                                   read_only=True)
        self.policy_run = declare(self, 'policy_run', '',
                                  'EM run folder (used when bundle is empty)', read_only=True)
        self.iteration = int(declare(self, 'iteration', -1,
                                     'Checkpoint of policy_run (-1: latest)', read_only=True))
        self.model = declare(self, 'model', '', 'Model id/folder of policy_run (default: the '
                             "run folder's parent name)", read_only=True)
        self.models_dir = declare(self, 'models_dir', '', "Registry of policy_run's model",
                                  read_only=True)
        self.generator_mode = declare(self, 'generator', 'service',
                                      'service: trajectory_generator; bundle: in this process',
                                      read_only=True)
        if self.generator_mode not in ('service', 'bundle'):
            raise ValueError(f"generator must be 'service' or 'bundle'; got "
                             f'{self.generator_mode!r}')
        self.pick_timeout = float(declare(
            self, 'pick_timeout', 30.0, 'Time limit of a pick whose goal timeout is 0 (s); a '
            'goal timeout > 0 is used instead', float_range=PICK_TIMEOUT_RANGE))
        peer_timeout = float(declare(
            self, 'peer_timeout', 10.0, 'Most seconds one reset_scene / generate_trajectories '
            'call waits', float_range=PEER_TIMEOUT_RANGE))
        threads = int(declare(self, 'threads', 1, 'Torch CPU threads', read_only=True))
        torch.set_num_threads(max(1, threads))
        self.bundle = None
        self._tmp_bundle = None
        self.cond = threading.Condition()
        self.latest = None        # (image, stamp key, header stamp) of the latest good image
        self.latest_error = ''    # why the latest image was refused ('' when it was good)
        self.outcomes: dict[tuple[int, int], SceneOutcome] = {}
        self.busy = threading.Lock()
        # Publishing on the controller topic and accepting a cancel exclude each other:
        # goal id -> stamp key of the trajectory it published (None: not yet).
        self.controller_lock = threading.Lock()
        self.published: dict[bytes, tuple[int, int] | None] = {}
        self.cancelled: set[bytes] = set()
        sensors = ReentrantCallbackGroup()
        self.traj_pub = self.create_publisher(JointTrajectory, gc.CONTROLLER_TRAJECTORY.name,
                                              qos_profile(gc.CONTROLLER_TRAJECTORY))
        self.create_subscription(Image, gc.CAMERA_IMAGE.name, self.on_image,
                                 qos_profile(gc.CAMERA_IMAGE), callback_group=sensors)
        self.create_subscription(SceneOutcome, gc.SCENE_OUTCOME.name, self.on_outcome,
                                 qos_profile(gc.SCENE_OUTCOME), callback_group=sensors)
        self.simulator = SimulatorPeer(self, peer_timeout, calls=(gc.RESET_SCENE,))
        self.generator = GeneratorPeer(self, peer_timeout, calls=(gc.GENERATE_TRAJECTORIES,))
        self.health.stale_reason = 'no camera image received yet'
        ActionServer(self, PickObject, gc.PICK, self.execute,
                     goal_callback=lambda _g: GoalResponse.ACCEPT,
                     cancel_callback=self.on_cancel,
                     callback_group=ReentrantCallbackGroup())
        live_parameters(self, {
            'pick_timeout': (check_seconds, lambda v: setattr(self, 'pick_timeout', float(v))),
            'peer_timeout': (check_seconds, self.set_peer_timeout)})

    def set_peer_timeout(self, seconds: float) -> None:
        self.simulator.timeout = self.generator.timeout = float(seconds)

    # --- the controller topic, and cancel -------------------------------------------------
    def on_cancel(self, goal_handle) -> CancelResponse:
        """Accept; from here on the goal publishes nothing, and a trajectory it published is
        stopped now (module docstring)."""
        gid = bytes(goal_handle.goal_id.uuid)
        with self.controller_lock:
            self.cancelled.add(gid)
            sent = self.published.get(gid) is not None
            if sent:
                self.traj_pub.publish(stop_message())
        self.get_logger().info('pick cancel accepted' + (': motion stopped' if sent else ''))
        return CancelResponse.ACCEPT

    def publish_trajectory(self, goal_handle, msg: JointTrajectory, deadline: float) -> None:
        """Publish the pick's trajectory unless a cancel was accepted or its time ran out."""
        gid = bytes(goal_handle.goal_id.uuid)
        with self.controller_lock:
            if gid in self.cancelled or goal_handle.is_cancel_requested:
                raise PickError(R.STATUS_CANCELLED, 'cancelled before the trajectory was sent '
                                '(nothing was published)')
            if time.monotonic() >= deadline:
                raise PickError(R.STATUS_TIMEOUT, 'the pick timeout ran out before the '
                                'trajectory was sent (nothing was published)')
            self.traj_pub.publish(msg)
            self.published[gid] = stamp_key(msg.header.stamp)

    def stop_published(self, gid: bytes, status: int) -> tuple[int, int] | None:
        """The goal ends with ``status``: unless its motion ended (OK, INTERRUPTED) or a cancel
        stopped it already, stop the motion it published; the stamp key of its trajectory
        (None: it published none)."""
        with self.controller_lock:
            key = self.published.pop(gid, None)
            if key is not None and gid not in self.cancelled and status not in (
                    R.STATUS_OK, R.STATUS_INTERRUPTED):
                self.traj_pub.publish(stop_message())
            self.cancelled.discard(gid)
            return key

    # --- lifecycle ------------------------------------------------------------------------
    def load(self) -> None:
        path = self.bundle_path
        if not path:
            if not self.policy_run:
                raise ValueError('set the parameter bundle (an export_policy folder) or '
                                 'policy_run (an EM run folder)')
            self._tmp_bundle = tempfile.mkdtemp(prefix='visuomotor_policy_')
            path = export_bundle(self.policy_run, f'{self._tmp_bundle}/bundle',
                                 self.models_dir or None, self.model or None, self.iteration)
        self.bundle = PolicyBundle(path)
        if self.generator_mode == 'bundle':
            self.bundle.generator()
        self.get_logger().info(f'visuomotor_policy loaded {self.bundle.model_id} from {path} '
                               f'(generator: {self.generator_mode})')

    def unload(self) -> None:
        self.bundle = None
        if self._tmp_bundle:
            shutil.rmtree(self._tmp_bundle, ignore_errors=True)
            self._tmp_bundle = None

    def diagnostic_values(self) -> dict:
        b = self.bundle
        out = {'model_id': b.model_id if b else '', 'bundle': str(b.path) if b else '',
               'generator': self.generator_mode, 'latest_image_error': self.latest_error}
        if self.latest is not None:
            img = self.latest[0]
            out['latest_image'] = f'{img.shape[1]}x{img.shape[0]}'
        return out

    # --- topics ---------------------------------------------------------------------------
    def on_image(self, msg: Image) -> None:
        try:
            img = image_from_msg(msg)
            if self.bundle is not None:
                self.bundle.check_image(img)
        except ValueError as e:
            with self.cond:
                self.latest, self.latest_error = None, f'camera image refused: {e}'
                self.cond.notify_all()
            self.health.record_refused(self.latest_error)
            self.get_logger().warning(self.latest_error)
            return
        with self.cond:
            self.latest, self.latest_error = (img, stamp_key(msg.header.stamp),
                                              msg.header.stamp), ''
            self.health.stale_reason = ''
            self.cond.notify_all()

    def on_outcome(self, msg: SceneOutcome) -> None:
        with self.cond:
            self.outcomes[stamp_key(msg.trajectory_stamp)] = msg
            while len(self.outcomes) > 100:
                self.outcomes.pop(next(iter(self.outcomes)))
            self.cond.notify_all()

    def wait_for(self, predicate, deadline: float, goal_handle):
        """Wait on the condition until predicate() gives a value; PickError on timeout/cancel."""
        with self.cond:
            while True:
                value = predicate()
                if value is not None:
                    return value
                if goal_handle.is_cancel_requested:
                    raise PickError(R.STATUS_CANCELLED, 'cancelled')
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(min(left, 0.1))

    # --- the pick action --------------------------------------------------------------------
    def execute(self, goal_handle):
        result = R()
        start = time.monotonic()
        goal = goal_handle.request
        gid = bytes(goal_handle.goal_id.uuid)
        with self.controller_lock:
            self.published[gid] = None
        try:
            if not self.active or self.bundle is None:
                raise PickError(R.STATUS_NOT_ACTIVE, self.not_active_reason())
            if not self.busy.acquire(blocking=False):
                raise PickError(R.STATUS_BUSY, 'another pick is running')
            try:
                self.pick(goal, goal_handle, result, start)
            finally:
                self.busy.release()
        except PickError as e:
            result.status, result.message = e.status, str(e)
        except Exception as e:  # noqa: BLE001 - a bug answers the goal and is logged
            self.get_logger().error(f'pick failed: {e!r}\n{traceback.format_exc()}')
            result.status, result.message = R.STATUS_INTERNAL_ERROR, f'internal error: {e!r}'
        key = self.stop_published(gid, result.status)
        if key is not None and result.status == R.STATUS_CANCELLED:
            self.report_halt(key, result)
        elif key is not None and result.status not in (R.STATUS_OK, R.STATUS_INTERRUPTED):
            result.message += '; its motion was stopped'
        result.latency_total = time.monotonic() - start
        if result.status == R.STATUS_OK:
            self.health.record_served(policy=result.latency_policy,
                                      generate=result.latency_generate,
                                      sent=result.latency_sent, execute=result.latency_execute,
                                      total=result.latency_total)
            goal_handle.succeed()
            self.get_logger().info(f'pick: {result.message}')
        else:
            if result.status in (R.STATUS_INTERNAL_ERROR, R.STATUS_PEER_UNAVAILABLE,
                                 R.STATUS_TIMEOUT):
                self.health.record_error(result.message)
            else:
                self.health.record_refused(result.message)
            if result.status == R.STATUS_CANCELLED and goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
            self.get_logger().warning(f'pick refused/failed ({result.status}): '
                                      f'{result.message}')
        return result

    def report_halt(self, key: tuple[int, int], result) -> None:
        """Where the stopped motion halted, if the scene says so within HALT_REPORT_S."""
        def halted():
            o = self.outcomes.get(key)
            return o if o is not None and o.status != SceneOutcome.STATUS_REJECTED else None
        with self.cond:
            self.cond.wait_for(halted, HALT_REPORT_S)
            outcome = self.outcomes.pop(key, None)
        if outcome is None or outcome.status == SceneOutcome.STATUS_REJECTED:
            result.message += '; the motion was stopped (no report of where it halted)'
            return
        result.end_state, result.task_state = outcome.end_state, outcome.task_state
        result.reward, result.success = float(outcome.reward), bool(outcome.success)
        result.message += (f'; the motion was stopped after {outcome.steps_executed} of '
                           f'{contracts.NUM_STEPS} steps' if outcome.status !=
                           SceneOutcome.STATUS_OK else '; the motion had completed')

    def feedback(self, goal_handle, phase: str, start: float) -> None:
        goal_handle.publish_feedback(PickObject.Feedback(phase=phase,
                                                         elapsed=time.monotonic() - start))

    def pick(self, goal, goal_handle, result, start: float) -> None:
        # goal.timeout > 0: the goal's own limit; 0: the pick_timeout parameter (now).
        timeout = float(goal.timeout) or self.pick_timeout
        if not np.isfinite(timeout) or timeout < 0:
            raise PickError(R.STATUS_INVALID_GOAL, f'timeout must be >= 0 s (0: the parameter '
                            f'pick_timeout); got {goal.timeout}')
        if goal.source not in (PickObject.Goal.SOURCE_LATEST_IMAGE,
                               PickObject.Goal.SOURCE_RESET_SCENE):
            raise PickError(R.STATUS_INVALID_GOAL, f'unknown source {goal.source} (0: latest '
                            'image, 1: reset scene)')
        deadline = start + timeout
        bundle = self.bundle
        if goal.source == PickObject.Goal.SOURCE_RESET_SCENE:
            self.feedback(goal_handle, PickObject.Feedback.PHASE_RESETTING, start)
            t0 = time.monotonic()
            try:
                scene = self.call(self.simulator, 'reset_scene', deadline,
                                  lambda t: self.simulator.reset_scene(
                                      int(goal.seed), publish_image=True, timeout=t))
            except PeerError as e:
                raise PickError(R.STATUS_INVALID_GOAL, str(e)) from None
            if goal_handle.is_cancel_requested:
                raise PickError(R.STATUS_CANCELLED, 'cancelled during reset_scene (nothing '
                                'was published)')
            after = stamp_key(scene.stamp)

            def fresh():
                if self.latest is not None and self.latest[1] >= after:
                    return self.latest
                return None
            if self.wait_for(fresh, deadline, goal_handle) is None:
                raise PickError(R.STATUS_TIMEOUT, self.latest_error or 'no camera image '
                                f'arrived after reset_scene within the pick timeout '
                                f'({timeout:g} s)')
            result.latency_reset = time.monotonic() - t0
            result.seed = int(goal.seed)
        self.feedback(goal_handle, PickObject.Feedback.PHASE_PERCEIVING, start)
        with self.cond:
            latest, error = self.latest, self.latest_error
        if latest is None:
            raise PickError(R.STATUS_BAD_IMAGE, error or 'no camera image received yet on '
                            f'{self.resolve_topic_name("camera/image_raw")}')
        t_image = time.monotonic()
        try:
            rng = np.random.default_rng(int(goal.sample_seed)) if goal.sample else None
            alpha = bundle.act(latest[0], sample=bool(goal.sample), rng=rng)
        except ValueError as e:
            raise PickError(R.STATUS_BAD_IMAGE, str(e)) from None
        t_alpha = time.monotonic()
        self.feedback(goal_handle, PickObject.Feedback.PHASE_GENERATING, start)
        traj = self.generate(bundle, alpha, deadline)
        gid = bytes(goal_handle.goal_id.uuid)
        stamp = self.get_clock().now().to_msg()
        msg = cv.trajectory_to_controller_msg(traj, joint_path(traj), stamp)
        t_gen = time.monotonic()
        self.publish_trajectory(goal_handle, msg, deadline)
        t_sent = time.monotonic()
        result.latency_policy, result.latency_generate = t_alpha - t_image, t_gen - t_alpha
        result.latency_sent = t_sent - t_image
        result.alpha = cv.to_float32_list(alpha)
        result.trajectory = msg
        self.feedback(goal_handle, PickObject.Feedback.PHASE_EXECUTING, start)
        key = stamp_key(stamp)
        try:
            outcome = self.wait_for(lambda: self.outcomes.pop(key, None), deadline,
                                    goal_handle)
        except PickError:  # cancelled
            outcome, cancelled = None, True
        else:
            with self.controller_lock:
                cancelled = gid in self.cancelled
        if cancelled:
            if outcome is not None:  # (the stop's outcome came first): report_halt's
                with self.cond:
                    self.outcomes[key] = outcome
            raise PickError(R.STATUS_CANCELLED, 'cancelled after the trajectory was sent')
        if outcome is None:
            raise PickError(R.STATUS_TIMEOUT, f'no scene outcome for the trajectory within '
                            f'the pick timeout ({timeout:g} s; is yumi_sim active on '
                            f'{self.resolve_topic_name("scene_outcome")}?)')
        result.latency_execute = time.monotonic() - t_sent
        if outcome.status in (SceneOutcome.STATUS_STOPPED, SceneOutcome.STATUS_PREEMPTED):
            result.end_state, result.task_state = outcome.end_state, outcome.task_state
            result.reward, result.success = float(outcome.reward), bool(outcome.success)
            raise PickError(R.STATUS_INTERRUPTED, f'the scene did not complete the motion: '
                            f'{outcome.message}')
        if outcome.status != SceneOutcome.STATUS_OK:
            raise PickError(R.STATUS_INVALID_GOAL, f'the scene rejected the trajectory: '
                            f'{outcome.message}')
        result.reward, result.success = float(outcome.reward), bool(outcome.success)
        result.end_state = outcome.end_state
        result.task_state = outcome.task_state
        result.status = R.STATUS_OK
        result.message = (f'{bundle.model_id}: reward {result.reward:.4f}, success '
                          f'{result.success}')

    def call(self, peer, service: str, deadline: float, send):
        """``send(timeout)``: one call to ``peer``, given what is left of the pick's time (at
        most the peer's timeout); PickError when none is left or the peer is not there."""
        left = deadline - time.monotonic()
        if left <= 0:
            raise PickError(R.STATUS_TIMEOUT, f'the pick timeout ran out before calling '
                            f'{service}')
        wait = min(left, peer.timeout)
        try:
            return send(wait)
        except PeerUnavailableError as e:
            if deadline - time.monotonic() < 0.05:  # the pick's own time limited the call
                raise PickError(R.STATUS_TIMEOUT, f'the pick timeout ran out during {service} '
                                f'({e})') from None
            raise PickError(R.STATUS_PEER_UNAVAILABLE, f'{e} (waited at most {wait:g} s: '
                            'parameter peer_timeout)') from None

    def generate(self, bundle, alpha: np.ndarray, deadline: float) -> np.ndarray:
        if self.generator_mode == 'bundle':
            return bundle.generator().generate(alpha[None])[0]
        try:
            return self.call(self.generator, 'generate_trajectories', deadline,
                             lambda t: self.generator.generate(
                                 np.asarray(alpha)[None], model_id=bundle.model_id,
                                 timeout=t))[0]
        except PeerError as e:
            raise PickError(R.STATUS_PEER_UNAVAILABLE, str(e)) from None


def main(args=None) -> None:
    run_managed_node(VisuomotorPolicyNode, args=args)


if __name__ == '__main__':
    main()
