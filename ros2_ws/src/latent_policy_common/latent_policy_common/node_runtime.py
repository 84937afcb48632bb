"""rclpy plumbing shared by the node modules (never imported by cores).

- ``run_node(factory)``: the Jazzy shutdown idiom (demos@jazzy talker.py) with a
  multi-threaded executor, so a node can call other nodes' services from its own callbacks;
- ``ServiceCaller``: a blocking service call with a timeout that gives a clear error instead of a
  hang when a peer stops answering;
- ``declare(node, name, default, description, read_only)``: parameter with a descriptor;
- ``OneGoalAtATime``: an action server that runs one goal at a time (others are rejected),
  accepts cancels, and ``finish_goal`` that ends a goal with a status and a logged message;
- ``guarded(node)``: wraps a service callback so that an unexpected exception is logged with
  its traceback and answered with STATUS_INTERNAL_ERROR instead of killing the node.
"""
from __future__ import annotations

import functools
import threading
import time
import traceback
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node


class PeerUnavailableError(RuntimeError):
    """A service another node should provide is not there or did not answer in time."""


def declare(node: Node, name: str, default: Any, description: str, read_only: bool = False):
    node.declare_parameter(name, default, ParameterDescriptor(description=description,
                                                              read_only=read_only))
    return node.get_parameter(name).value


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
    """An ActionServer whose goals run one at a time in ``execute(goal_handle)``."""

    def __init__(self, node: Node, action_type, name: str, execute: Callable, what: str):
        from rclpy.action import ActionServer, CancelResponse, GoalResponse
        from rclpy.callback_groups import ReentrantCallbackGroup
        self.node, self.what = node, what
        self.lock = threading.Lock()

        def on_goal(_goal):
            if self.lock.locked():
                node.get_logger().warning(f'rejecting goal: {what} is already running')
                return GoalResponse.REJECT
            return GoalResponse.ACCEPT

        def run(goal_handle):
            with self.lock:
                return execute(goal_handle)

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
    processes, latent_campaign.processes): once the parent is gone, give the node ``grace``
    seconds to shut down on that SIGINT, then end the process.  A SIGINT that lands while a node
    is still starting up can leave it waiting forever on a thread that never finishes; this
    makes sure no orphan outlives its campaign."""
    import ctypes
    import os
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


def run_node(factory: Callable[[], Node], args=None, num_threads: int = 4) -> None:
    _exit_when_orphaned()
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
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


class ServiceCaller:
    """Blocking calls to a service from inside another callback (needs a multi-threaded
    executor and a reentrant callback group, which this sets up)."""

    def __init__(self, node: Node, srv_type, name: str, timeout: float = 120.0):
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
        self.node, self.name, self.timeout = node, name, timeout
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
        done = threading.Event()
        future = self.client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        start = time.monotonic()
        if not done.wait(t):
            self.client.remove_pending_request(future)
            raise PeerUnavailableError(f'service {self.resolved_name} did not answer within '
                                       f'{t:.0f} s')
        if future.exception() is not None:
            raise PeerUnavailableError(f'service {self.resolved_name} failed: '
                                       f'{future.exception()}')
        self.last_latency = time.monotonic() - start
        return future.result()
