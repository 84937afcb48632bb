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
                                                positions integrated from the velocities
  scene_outcome (sub)                           latent_policy_msgs/SceneOutcome of yumi_sim (or
                                                any evaluator of the real scene)
Clients: reset_scene (yumi_sim), generate_trajectories (trajectory_generator; parameter
``generator:=bundle`` runs the bundle's generator in this process instead).

Parameters: ``bundle`` (export_policy folder) or ``policy_run`` (+ ``iteration``, ``model``,
``models_dir``: exported to a temporary bundle at configure), ``generator``, ``pick_timeout``,
``peer_timeout``, ``threads``.  Managed node: configure loads the bundle, activate serves picks,
deactivate refuses them (kept loaded), cleanup frees; a goal in any state but active is answered
STATUS_NOT_ACTIVE with the reason.  Diagnostics on /diagnostics at 1 Hz (model id, last
latencies, picks served / refused, last refusal).
"""
from __future__ import annotations

import shutil
import tempfile
import threading
import time

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from trajectory_msgs.msg import JointTrajectory

from latent_policy_common import conversions as cv
from latent_policy_common.managed import ManagedNode, run_managed_node
from latent_policy_common.node_runtime import declare
from latent_policy_common.peers import (
    GeneratorPeer,
    PeerError,
    PeerUnavailableError,
    SimulatorPeer,
)
from latent_policy_msgs.action import PickObject
from latent_policy_msgs.msg import SceneOutcome

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
ENCODINGS = ('rgb8', 'bgr8')
R = PickObject.Result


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
        self.pick_timeout = float(declare(self, 'pick_timeout', 30.0,
                                          'Default time limit of one pick (s)'))
        peer_timeout = float(declare(self, 'peer_timeout', 10.0,
                                     'Time limit of a reset / generate call (s)'))
        threads = int(declare(self, 'threads', 1, 'Torch CPU threads', read_only=True))
        import torch
        torch.set_num_threads(max(1, threads))
        self.bundle = None
        self._tmp_bundle = None
        self.cond = threading.Condition()
        self.latest = None        # (image, stamp key, header stamp) of the latest good image
        self.latest_error = ''    # why the latest image was refused ('' when it was good)
        self.outcomes: dict[tuple[int, int], SceneOutcome] = {}
        self.busy = threading.Lock()
        sensors = ReentrantCallbackGroup()
        self.traj_pub = self.create_publisher(JointTrajectory,
                                              'right_arm_controller/joint_trajectory', RELIABLE)
        self.create_subscription(Image, 'camera/image_raw', self.on_image, RELIABLE,
                                 callback_group=sensors)
        self.create_subscription(SceneOutcome, 'scene_outcome', self.on_outcome, RELIABLE,
                                 callback_group=sensors)
        self.simulator = SimulatorPeer(self, peer_timeout, calls=('reset_scene',))
        self.generator = GeneratorPeer(self, peer_timeout, calls=('generate_trajectories',))
        self.health.stale_reason = 'no camera image received yet'
        ActionServer(self, PickObject, 'pick', self.execute,
                     goal_callback=lambda _g: GoalResponse.ACCEPT,
                     cancel_callback=lambda _g: CancelResponse.ACCEPT,
                     callback_group=ReentrantCallbackGroup())

    # --- lifecycle ------------------------------------------------------------------------
    def load(self) -> None:
        from latent_deploy.bundle import PolicyBundle, export_bundle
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
            import traceback
            self.get_logger().error(f'pick failed: {e!r}\n{traceback.format_exc()}')
            result.status, result.message = R.STATUS_INTERNAL_ERROR, f'internal error: {e!r}'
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
            if result.status == R.STATUS_CANCELLED:
                goal_handle.canceled()
            else:
                goal_handle.abort()
            self.get_logger().warning(f'pick refused/failed ({result.status}): '
                                      f'{result.message}')
        return result

    def feedback(self, goal_handle, phase: str, start: float) -> None:
        goal_handle.publish_feedback(PickObject.Feedback(phase=phase,
                                                         elapsed=time.monotonic() - start))

    def pick(self, goal, goal_handle, result, start: float) -> None:
        timeout = float(goal.timeout) or self.pick_timeout
        if not np.isfinite(timeout) or timeout < 0:
            raise PickError(R.STATUS_INVALID_GOAL, f'timeout must be >= 0 s; got {goal.timeout}')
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
            after = stamp_key(scene.stamp)

            def fresh():
                if self.latest is not None and self.latest[1] >= after:
                    return self.latest
                return None
            if self.wait_for(fresh, deadline, goal_handle) is None:
                raise PickError(R.STATUS_TIMEOUT, self.latest_error or 'no camera image '
                                'arrived after reset_scene')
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
        from yumi_sim_bridge.kinematics import joint_path
        stamp = self.get_clock().now().to_msg()
        msg = cv.trajectory_to_controller_msg(traj, joint_path(traj), stamp)
        t_gen = time.monotonic()
        self.traj_pub.publish(msg)
        t_sent = time.monotonic()
        result.latency_policy, result.latency_generate = t_alpha - t_image, t_gen - t_alpha
        result.latency_sent = t_sent - t_image
        result.alpha = cv.to_float32_list(alpha)
        result.trajectory = msg
        self.feedback(goal_handle, PickObject.Feedback.PHASE_EXECUTING, start)
        key = stamp_key(stamp)
        outcome = self.wait_for(lambda: self.outcomes.pop(key, None), deadline, goal_handle)
        if outcome is None:
            raise PickError(R.STATUS_TIMEOUT, f'no scene outcome for the trajectory within '
                            f'{timeout:.1f} s (is yumi_sim active on '
                            f'{self.resolve_topic_name("scene_outcome")}?)')
        result.latency_execute = time.monotonic() - t_sent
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
            raise PickError(R.STATUS_TIMEOUT, f'pick timeout before calling {service}')
        try:
            return send(min(left, peer.timeout))
        except PeerUnavailableError as e:
            raise PickError(R.STATUS_PEER_UNAVAILABLE, str(e)) from None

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
