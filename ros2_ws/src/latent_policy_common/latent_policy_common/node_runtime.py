"""rclpy plumbing shared by the node modules (never imported by cores).

- ``run_node(factory)``: the Jazzy shutdown idiom (demos@jazzy talker.py) with a
  multi-threaded executor, so a node can call other nodes' services from its own callbacks;
- ``call_service(client, request, timeout, resend_after)``: the one blocking service call with a
  timeout (the client's node spun by another thread), which re-sends an idempotent request
  whose response was lost; ``ServiceCaller`` wraps it for a node's calls to its peers, with a
  clear error instead of a hang when a peer stops answering;
- ``run_goal(client, goal, timeout, ...)``: the same for an action goal and its result (one goal
  id, re-sent while unanswered; the result re-requested while the goal runs);
- ``declare(node, name, default, description, read_only, ...)``: parameter with a descriptor
  (and an integer / floating-point range that rclpy enforces);
- ``live_parameters(node, {name: apply})``: writable parameters applied at run time by on-set
  callbacks that validate first (every other parameter of a node is declared read_only);
- ``confined_path(path, root, what)``: a request's path resolved and confined to a root folder;
- ``forward_logging(node, name)``: a core's stdlib logger into the node's log (run_node does
  it for the node's own package and latent_policy_common);
- ``OneGoalAtATime``: an action server that runs one goal at a time (others are rejected, and
  every goal while a managed node is not active),
  accepts cancels, ends a goal whose callback raised with STATUS_INTERNAL_ERROR and the reason
  (never the silent abort rclpy would report as status 0), and ``finish_goal`` that ends a
  goal with a status and a logged message;
- ``guarded(node)``: wraps a service callback so that an unexpected exception is logged with
  its traceback and answered with STATUS_INTERNAL_ERROR instead of killing the node.
"""
from __future__ import annotations

import ctypes
import functools
import logging
import os
from pathlib import Path
import threading
import time
import traceback
from typing import Any, Callable
import uuid

from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from unique_identifier_msgs.msg import UUID

from latent_policy_common.dds import discovery_range
from latent_policy_common.files import probe_writable
from latent_policy_common.graph_contract import QoS, Topic


def qos_profile(qos: QoS | Topic) -> QoSProfile:
    """The rclpy profile of a contract QoS (or of a contract topic's QoS)."""
    q = qos.qos if isinstance(qos, Topic) else qos
    return QoSProfile(depth=q.depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if q.latched
                                  else DurabilityPolicy.VOLATILE))


class PeerUnavailableError(RuntimeError):
    """A service another node should provide is not there or did not answer in time."""


# File-system limits (Linux): one path component, and a whole path.
NAME_MAX = 255
PATH_MAX = 4095


def declare(node: Node, name: str, default: Any, description: str, read_only: bool = False,
            integer_range: tuple[int, int] | None = None,
            float_range: tuple[float, float] | None = None):
    """Declare a parameter with its descriptor; a range is enforced by rclpy (start-up value
    included) and shown by ``ros2 param describe``."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if integer_range is not None:
        desc.integer_range = [IntegerRange(from_value=int(integer_range[0]),
                                           to_value=int(integer_range[1]), step=0)]
    if float_range is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                        to_value=float(float_range[1]),
                                                        step=0.0)]
    node.declare_parameter(name, default, desc)
    return node.get_parameter(name).value


def live_parameters(node: Node, live: dict[str, tuple[Callable[[Any], None] | None,
                                                     Callable[[Any], None]]]) -> None:
    """Apply changes of the named writable parameters at run time.

    ``live[name] = (check, apply)``: ``check(value)`` (may be None) raises ValueError with the
    reason before rclpy accepts a value (type, range and read_only are rclpy's own checks);
    ``apply(value)`` runs after it was accepted.  A SetParameters naming any other parameter
    that is not read_only is refused, so no writable parameter is silently ignored.
    """
    def on_set(params):
        for p in params:
            if p.name not in live:
                if node.has_parameter(p.name) and not node.describe_parameter(
                        p.name).read_only:  # (a parameter being declared is not refused)
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} cannot change at run time')
                continue
            check = live[p.name][0]
            try:
                if check is not None:
                    check(p.value)
            except ValueError as e:
                return SetParametersResult(successful=False, reason=f'{p.name}: {e}')
        return SetParametersResult(successful=True)

    def after_set(params):
        for p in params:
            if p.name in live:
                live[p.name][1](p.value)
                node.get_logger().info(f'parameter {p.name} = {p.value!r} applied')

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)


def confined_path(path: str, root: str | os.PathLike | None, what: str) -> Path:
    """``path`` from a request, resolved (symlinks followed, '..' folded) and checked.

    Refuses (ValueError with the reason) an empty path, a NUL byte, a component over NAME_MAX
    bytes or a path over PATH_MAX bytes, and, when ``root`` is given, anything that does not lie
    in ``root`` (a relative path is taken relative to ``root``).
    """
    if not isinstance(path, str) or not path:
        raise ValueError(f'{what} is empty')
    if '\x00' in path:
        raise ValueError(f'{what} contains a NUL byte')
    if len(path.encode()) > PATH_MAX:
        raise ValueError(f'{what} is {len(path.encode())} bytes long (the limit is {PATH_MAX})')
    long = [c for c in Path(path).parts if len(c.encode()) > NAME_MAX]
    if long:
        raise ValueError(f'{what} has a name of {len(long[0].encode())} bytes (the file-system '
                         f'limit is {NAME_MAX}): {long[0][:40]}...')
    p = Path(path)
    if root:
        base = Path(os.path.realpath(root))
        resolved = Path(os.path.realpath(base / p))
        if resolved != base and base not in resolved.parents:
            raise ValueError(f"{what} {path!r} lies outside {base} (the node's root for it)")
        return resolved
    return Path(os.path.realpath(p))


def check_writable_dir(path: Path, what: str) -> None:
    """ValueError unless ``path`` is a folder that can be written, or can be created (its
    nearest existing parent is a folder in which a file can really be created: a probe file
    is made and removed, since os.access says yes to root on read-only trees such as /proc)."""
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe == path and not path.is_dir():
        raise ValueError(f'{what} {path} exists and is not a folder')
    if not probe.is_dir():
        raise ValueError(f'{what} {path} cannot be written ({probe} is not a folder)')
    try:
        probe_writable(probe)
    except (OSError, ValueError) as e:
        reason = getattr(e, 'strerror', None) or str(e)
        raise ValueError(f'{what} {path} cannot be written (no file can be created in '
                         f'{probe}: {reason})') from None


class _NodeLogHandler(logging.Handler):
    def __init__(self, node: Node):
        super().__init__()
        self.node = node

    def emit(self, record: logging.LogRecord) -> None:
        log = self.node.get_logger()
        msg = self.format(record)
        if record.levelno >= logging.ERROR:
            log.error(msg)
        elif record.levelno >= logging.WARNING:
            log.warning(msg)
        elif record.levelno >= logging.INFO:
            log.info(msg)
        else:
            log.debug(msg)


def forward_logging(node: Node, name: str, level: int = logging.INFO) -> None:
    """Send the stdlib logger ``name`` of a core (e.g. 'em_trainer') to the node's log, as
    pyrobosim's set_global_logger does: core messages appear in the node logs."""
    logger = logging.getLogger(name)
    logger.setLevel(level)
    if not any(isinstance(h, _NodeLogHandler) for h in logger.handlers):
        logger.addHandler(_NodeLogHandler(node))
    logger.propagate = False  # once, in the node log (not again by logging's last resort)


def guarded(node: Node, handler: Callable) -> Callable:
    """A service callback that never raises: the node keeps serving after any bug."""
    @functools.wraps(handler)
    def wrapper(request, response):
        try:
            return handler(request, response)
        except Exception as e:  # noqa: BLE001 - reported to the caller and logged, not hidden
            node.get_logger().error(f'{handler.__name__} failed: {e!r}\n'
                                    f'{traceback.format_exc()}')
            response.status = response.STATUS_INTERNAL_ERROR
            response.message = f'internal error: {e!r}'
            return response
    return wrapper


class OneGoalAtATime:
    """An ActionServer whose goals run one at a time in ``execute(goal_handle)``; on a managed
    node (latent_policy_common.managed) a goal is rejected, with the reason logged and counted,
    unless the node is active (as nav2's servers reject goals while inactive)."""

    def __init__(self, node: Node, action_type, name: str, execute: Callable, what: str):
        self.node, self.what = node, what
        self.lock = threading.Lock()

        def on_goal(_goal):
            if not getattr(node, 'active', True):  # a managed node that is not active
                reason = node.not_active_reason()  # type: ignore[attr-defined]
                node.health.record_refused(reason)  # type: ignore[attr-defined]
                node.get_logger().warning(f'rejecting goal: {reason}')
                return GoalResponse.REJECT
            if self.lock.locked():
                node.get_logger().warning(f'rejecting goal: {what} is already running')
                return GoalResponse.REJECT
            return GoalResponse.ACCEPT

        def run(goal_handle):
            with self.lock:
                try:
                    return execute(goal_handle)
                except Exception as e:  # noqa: BLE001 - reported to the caller and logged
                    node.get_logger().error(f'{what} failed: {e!r}\n{traceback.format_exc()}')
                    result = action_type.Result()
                    if not goal_handle.is_active:
                        return result
                    return finish_goal(node, goal_handle, result,
                                       action_type.Result.STATUS_INTERNAL_ERROR,
                                       f'internal error: {type(e).__name__}: {e}', what)

        self.server = ActionServer(node, action_type, name, run, goal_callback=on_goal,
                                   cancel_callback=lambda _g: CancelResponse.ACCEPT,
                                   callback_group=ReentrantCallbackGroup())


def finish_goal(node: Node, goal_handle, result, status: int, message: str, label: str):
    """End a goal: succeed on result.STATUS_OK, canceled on STATUS_CANCELLED, else abort; the
    status and message go into ``result`` (which is returned) and the node's log."""
    result.status, result.message = status, message
    if status == result.STATUS_OK:
        goal_handle.succeed()
        node.get_logger().info(f'{label}: {message}')
        return result
    if status == result.STATUS_CANCELLED:
        goal_handle.canceled()
    else:
        goal_handle.abort()
    node.get_logger().error(f'{label}: {message}')
    return result


ORPHAN_GRACE_S = 15.0


def _exit_when_orphaned(grace: float = ORPHAN_GRACE_S) -> None:
    """For a node started with a parent-death signal (the campaign's and the tests' node
    processes, latent_policy_commander.processes): once the parent is gone, give the node ``grace``
    seconds to shut down on that SIGINT, then end the process.  A SIGINT that lands while a node
    is still starting up can leave it waiting forever on a thread that never finishes; this
    makes sure no orphan outlives its campaign."""
    try:
        sig = ctypes.c_int(0)
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(2, ctypes.byref(sig))  # PR_GET_PDEATHSIG
    except OSError:  # not Linux
        return
    if sig.value == 0:
        return  # started by hand, a launch file or a container: no parent to outlive
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        time.sleep(grace)
        os._exit(1)
    threading.Thread(target=watch, name='orphan_watchdog', daemon=True).start()


def host_only_discovery() -> None:
    """A node never runs Fast DDS's defaults (multicast discovery on every interface): an unset
    ROS_AUTOMATIC_DISCOVERY_RANGE, or SYSTEM_DEFAULT without the loopback-only profile in this
    process's environment, becomes the project's range (latent_policy_common.dds).  An explicit
    LOCALHOST, SUBNET or OFF is the user's choice and kept."""
    requested = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')
    if requested in ('', 'SYSTEM_DEFAULT'):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range()


def run_node(factory: Callable[[], Node], args=None, num_threads: int = 4) -> None:
    _exit_when_orphaned()
    host_only_discovery()
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        # The node's own core (its package's stdlib loggers, e.g. em_trainer's per-iteration
        # line) and the shared helpers log into the node's log.
        for name in {type(node).__module__.split('.')[0], 'latent_policy_common'}:
            forward_logging(node, name)
        executor = MultiThreadedExecutor(num_threads=num_threads)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()


# rmw_fastrtps drops a service response ("client will not receive response") when the server
# has not matched the client's response reader within its writer's max_blocking_time (100 ms).
# On a loaded machine that happens to a first call after discovery, and DDS never resends it:
# a call that stays unanswered this long is sent again (the window doubles each time).
RESEND_AFTER_S = 10.0


def call_service(client, request, timeout: float, resend_after: float | None = None,
                 poll: Callable[[], None] | None = None, log: logging.Logger | None = None):
    """Send ``request`` on ``client`` and block until its response; the client's node must be
    spun by another thread (a multi-threaded executor, or the campaign's spin thread).

    ``resend_after``: the service is idempotent (its answer depends on the request only), so a
    request unanswered after that many seconds is sent again (then after twice as long, ...);
    the first response wins and the others are dropped.  ``poll()`` runs about once a second
    while waiting (raise from it to give up).  Raises ``PeerUnavailableError`` after
    ``timeout`` s or when the call fails."""
    name = client.srv_name
    end = time.monotonic() + timeout
    done = threading.Event()
    pending: list = []
    window = resend_after
    try:
        while True:
            future = client.call_async(request)
            future.add_done_callback(lambda _f: done.set())
            pending.append(future)
            attempt_end = end if window is None else min(end, time.monotonic() + window)
            while time.monotonic() < attempt_end:
                if done.wait(min(1.0, max(0.0, attempt_end - time.monotonic()))):
                    answered = next(f for f in pending if f.done())
                    if answered.exception() is not None:
                        raise PeerUnavailableError(f'service {name} failed: '
                                                   f'{answered.exception()}')
                    return answered.result()
                if poll is not None:
                    poll()
            if window is None or time.monotonic() >= end:
                raise PeerUnavailableError(f'service {name} did not answer within '
                                           f'{timeout:.0f} s')
            (log or logging.getLogger(__name__)).warning(
                'service %s: no answer in %.0f s; sending the request again (a response '
                'lost while discovery completes)', name, window)
            window *= 2
    finally:
        for f in pending:
            if not f.done():
                client.remove_pending_request(f)


class GoalRejectedError(RuntimeError):
    """The action server rejected the goal (its log says why)."""


RESULT_RESEND_MAX_S = 60.0  # the longest wait between two result requests of a running goal


def run_goal(client, goal, timeout: float, feedback: Callable[[Any], None] | None = None,
             poll: Callable[[], None] | None = None,
             resend_after: float | None = RESEND_AFTER_S, accept_timeout: float = 60.0,
             log: logging.Logger | None = None):
    """Send ``goal`` on the action ``client`` and block until its result message (the client's
    node spun by another thread); ``feedback(msg)`` gets each feedback message, ``poll()`` runs
    about once a second (raise from it to give up; the goal is left to the caller).

    A response rmw_fastrtps drops (as ``call_service`` describes) is recovered: the goal goes out
    with one goal id, and a goal request unanswered after ``resend_after`` s (then twice as
    long, ...) is sent again with that id.  rclpy's server answers a goal id it already tracks
    with a rejection, so a rejected re-send is followed by a result request for the id: the
    result of the goal the first send started, or STATUS_UNKNOWN if the server never took one.
    The result request is repeated every ``resend_after`` s doubling up to
    RESULT_RESEND_MAX_S while the goal runs (the server answers each one when the goal ends), so
    a lost result response costs at most that long.  ``resend_after`` None: each request goes
    out once.  Raises GoalRejectedError, PeerUnavailableError (no answer to the goal within
    ``accept_timeout`` s) or TimeoutError (no result within ``timeout`` s; the goal is then
    cancelled)."""
    name = getattr(client, 'action_name', None) or getattr(client, '_action_name', 'action')
    logger = log or logging.getLogger(__name__)
    goal_id = UUID(uuid=list(uuid.uuid4().bytes))
    on_feedback = (lambda msg: feedback(msg.feedback)) if feedback is not None else None
    done = threading.Event()

    def send(request):
        future = request()
        future.add_done_callback(lambda _f: done.set())
        return future

    def wait(futures, until):
        """The first done future of ``futures`` before ``until``, else None (polls)."""
        while True:
            ready = next((f for f in futures if f.done()), None)
            left = until - time.monotonic()
            if ready is not None or left <= 0:
                return ready
            done.wait(min(1.0, left))
            done.clear()  # the futures themselves are checked above: no wake-up is lost
            if poll is not None:
                poll()

    # 1. The goal, with one id, re-sent while unanswered.
    sends: list = []
    window, end = resend_after, time.monotonic() + accept_timeout
    while True:
        sends.append(send(lambda: client.send_goal_async(goal, feedback_callback=on_feedback,
                                                         goal_uuid=goal_id)))
        answered = wait(sends, end if window is None else min(end, time.monotonic() + window))
        if answered is not None:
            break
        if window is None or time.monotonic() >= end:
            raise PeerUnavailableError(f'action server {name} did not answer the goal within '
                                       f'{accept_timeout:.0f} s')
        logger.warning('action %s: no answer to the goal in %.0f s; sending it again with the '
                       'same goal id (a response lost while discovery completes)', name, window)
        window *= 2
    # (a send still unanswered may be answered later: rclpy completes its future, unused)
    handle = answered.result()
    # rejected: by the server's choice when it answered the first send; a re-send's rejection
    # may be the duplicate id of a goal the server runs (its handle has the same id)
    probing = not handle.accepted and answered is not sends[0]
    if not handle.accepted and not probing:
        raise GoalRejectedError(f'action server {name} rejected the goal (see its log)')

    # 2. The result, re-requested while the goal runs.
    results: list = []
    window, end = resend_after, time.monotonic() + timeout
    while True:
        results.append(send(handle.get_result_async))
        answered = wait(results, end if window is None else min(end, time.monotonic() + window))
        if answered is not None:
            break
        if window is None or time.monotonic() >= end:
            handle.cancel_goal_async()
            raise TimeoutError(f'goal on {name} did not finish within {timeout:.0f} s')
        window = min(2 * window, RESULT_RESEND_MAX_S)
    response = answered.result()  # (the other result requests are answered too, unused)
    if probing and response.status == GoalStatus.STATUS_UNKNOWN:
        raise GoalRejectedError(f'action server {name} rejected the goal (see its log)')
    if probing:
        logger.warning('action %s: the goal whose answer was lost ran; its result arrived', name)
    return response.result


class ServiceCaller:
    """Blocking calls to a peer's service from inside another callback (needs a multi-threaded
    executor; the client gets its own callback group).  The services called this way are
    idempotent (generate, execute, reset with a seed, select a model), so an unanswered request
    is re-sent after ``resend_after`` s (see ``call_service``)."""

    def __init__(self, node: Node, srv_type, name: str, timeout: float = 120.0,
                 resend_after: float | None = RESEND_AFTER_S):
        self.node, self.name, self.timeout = node, name, timeout
        self.resend_after = resend_after
        self.client = node.create_client(srv_type, name,
                                         callback_group=MutuallyExclusiveCallbackGroup())

    @property
    def resolved_name(self) -> str:
        return self.client.srv_name

    def wait(self, timeout: float | None = None) -> None:
        t = self.timeout if timeout is None else timeout
        if not self.client.wait_for_service(timeout_sec=t):
            raise PeerUnavailableError(f'service {self.resolved_name} is not available '
                                       f'(waited {t:.0f} s); is its node running?')

    def __call__(self, request, timeout: float | None = None):
        t = self.timeout if timeout is None else timeout
        if not self.client.service_is_ready():
            self.wait(min(t, 30.0))
        start = time.monotonic()
        response = call_service(self.client, request, t, self.resend_after)
        self.last_latency = time.monotonic() - start
        return response
