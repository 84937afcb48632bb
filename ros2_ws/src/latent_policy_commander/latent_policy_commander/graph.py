"""A running node graph: node processes started from their installed executables in one
namespace and domain, and an rclpy client node for the action and service clients of the
:class:`~latent_policy_commander.commander.Commander` (spun by a background executor thread)."""
from __future__ import annotations

import logging
import os
from pathlib import Path
import signal
import subprocess
import threading
import time

import rclpy
from rclpy.action import ActionClient
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor

from latent_policy_bringup.graphs import PACKAGE, GraphSpec, ros_value
from latent_policy_commander.processes import STOP, NodeProcess, share_file
from latent_policy_common.dds import discovery_range
from latent_policy_common.node_runtime import RESEND_AFTER_S, call_service, run_goal

log = logging.getLogger(__name__)


class Graph:
    """Start nodes with ``add()``; talk to them through ``client``; ``close()`` stops all."""

    def __init__(self, namespace: str, domain_id: int, log_dir: Path, stop=STOP,
                 pass_fds: tuple[int, ...] = ()):
        self.namespace = '/' + namespace.strip('/')
        self.stop_request = stop  # .check() raises Interrupted: ends every wait on the graph
        self.pass_fds = tuple(pass_fds)  # e.g. the domain id's lock (latent_campaign.jobs)
        self.domain_id = domain_id
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ)
        self.env.update(ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
                        ROS_AUTOMATIC_DISCOVERY_RANGE=discovery_range(self.env))
        self.env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
        self.procs: dict[str, NodeProcess] = {}
        self.rclpy = rclpy
        self.context = Context()
        # This process's client joins its children on the same loopback-only range (rcl reads
        # the variable at init).
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = self.env['ROS_AUTOMATIC_DISCOVERY_RANGE']
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('commander', namespace=self.namespace,
                                      context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.node)
        self._spin = threading.Thread(target=self.executor.spin, daemon=True)
        self._spin.start()

    def add(self, name: str, package: str, executable: str, params: dict | None = None,
            params_file: Path | None = None, sub_namespace: str = '',
            remappings: tuple[tuple[str, str], ...] = ()) -> NodeProcess:
        """Start a node; ``params_file`` (a ROS params YAML) is loaded first, ``params``
        override it.  ``sub_namespace`` puts the node under ``<namespace>/<sub_namespace>``
        (a second copy of a node, e.g. a parallel policy worker)."""
        if name in self.procs and self.procs[name].alive():
            return self.procs[name]
        ns = f'{self.namespace}/{sub_namespace}' if sub_namespace else self.namespace
        args = ['--params-file', str(params_file)] if params_file else []
        args += [a for src, dst in remappings for a in ('-r', f'{src}:={dst}')]
        proc = NodeProcess(package, executable, params=params, env=self.env,
                           args=['--ros-args', *args] if args else None,
                           log_path=self.log_dir / f'{name}.log', namespace=ns,
                           pass_fds=self.pass_fds)
        proc.start()
        self.procs[name] = proc
        log.info('started %s (pid %d): %s', name, proc.pid, ' '.join(proc.cmd))
        return proc

    def add_graph(self, graph: GraphSpec, values: dict) -> None:
        """Start every node of ``graph`` (latent_policy_bringup.graphs) in its order, each with
        its installed parameter file and the graph's overrides (``values`` for their Args)."""
        for n in graph.nodes:
            self.add(n.name, n.package, n.executable,
                     {k: ros_value(v) for k, v in n.overrides(values).items()},
                     params_file=share_file(PACKAGE, n.params_file), sub_namespace=n.namespace,
                     remappings=n.remappings)

    def stop(self, name: str) -> int | None:
        proc = self.procs.pop(name, None)
        return proc.stop() if proc else None

    def check_alive(self) -> None:
        self.stop_request.check()  # a stop request ends every wait on the graph
        for name, p in self.procs.items():
            if not p.alive():
                rc = p.proc.returncode if p.proc is not None else None
                raise RuntimeError(f'node {name} exited with {rc}; last output:\n'
                                   f'{p.output()[-2000:]}')

    def action_client(self, action_type, name: str):
        """An action client of the client node that goals may be sent to from any thread
        (see :func:`_thread_safe_action_client`)."""
        return _thread_safe_action_client()(self.node, action_type, name)

    def wait_for_service(self, client, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if client.wait_for_service(timeout_sec=0.5):
                return
            self.check_alive()
        raise TimeoutError(f'service {client.srv_name} did not appear within {timeout:.0f} s')

    def wait_for_action(self, client, timeout: float = 60.0) -> None:
        """Until the server of ``client`` (one of :meth:`action_client`) is up."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if client.wait_for_server(timeout_sec=0.5):
                return
            self.check_alive()
        raise TimeoutError(f'action server {client.action_name} did not appear within '
                           f'{timeout:.0f} s')

    def call(self, client, request, timeout: float = 120.0,
             resend_after: float | None = RESEND_AFTER_S):
        """The response to ``request`` (``node_runtime.call_service``: the request is re-sent
        when unanswered after ``resend_after`` s; None for one that must go out once)."""
        return call_service(client, request, timeout, resend_after, log=log)

    def run_action(self, client, goal, feedback=None, timeout: float = 3600.0):
        """Send a goal, forward feedback, and return the result (``node_runtime.run_goal``: a
        goal or result response lost to discovery is recovered; raises on rejection)."""
        return run_goal(client, goal, timeout, feedback=feedback, poll=self.check_alive, log=log)

    def close(self, timeout: float = 10.0) -> None:
        """Stop every node at once (SIGINT to all, then SIGKILL to those still running after
        ``timeout``): a graph's nodes shut down side by side, not one after the other."""
        procs = [p.proc for p in self.procs.values() if p.proc is not None and p.alive()]
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        end = time.monotonic() + timeout
        for proc in procs:
            try:
                proc.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for name in list(self.procs)[::-1]:
            rc = self.stop(name)  # the exit code; SIGKILL (and shm clean-up) if still running
            log.info('stopped %s (exit %s)', name, rc)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _thread_safe_action_client():
    """rclpy's ActionClient with a race of rclpy 7.1 closed.

    ``send_goal_async`` / ``get_result_async`` register the request's future with the client
    (``add_future``) only after the request went out.  When the server answers first (a fast
    server, the executor in another thread), the future is already done when
    ``add_done_callback`` runs, so its clean-up callback runs at once and ``remove_future``
    raises ``ValueError: list.remove(x): x not in list`` in the sending thread, losing the goal
    handle of a goal the server accepted.  Seen with two policy workers: a done future is
    never added, and removing one that is not there is a no-op.

    And ros2/rclpy#1123 (fixed upstream with a lock, not in this Jazzy wheel): a goal, cancel
    or result response that the executor thread takes before the sending thread registered its
    sequence number is dropped ('Ignoring unexpected goal response') and its future never
    completes (seen under load: a goal accepted, its response lost, the campaign timed out).
    Sending and handling responses hold one lock.
    """
    class ThreadSafeActionClient(ActionClient):
        def __init__(self, node, action_type, action_name: str, **kwargs):
            super().__init__(node, action_type, action_name, **kwargs)
            self.action_name = action_name  # for messages (rclpy keeps it private)
            self._requests = threading.RLock()

        def send_goal_async(self, *args, **kwargs):
            with self._requests:
                return super().send_goal_async(*args, **kwargs)

        def _cancel_goal_async(self, goal_handle):
            with self._requests:
                return super()._cancel_goal_async(goal_handle)

        def _get_result_async(self, goal_handle):
            with self._requests:
                return super()._get_result_async(goal_handle)

        async def execute(self, taken_data):
            with self._requests:
                return await super().execute(taken_data)

        def add_future(self, future):
            if not future.done():
                super().add_future(future)

        def remove_future(self, future):
            try:
                super().remove_future(future)
            except ValueError:
                pass

    return ThreadSafeActionClient
