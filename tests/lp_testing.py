"""Helpers for graph tests (imported by conftest.py and by bench scripts)."""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'ros2_ws' / 'install'
VENV = ROOT / '.venv'


def domain_id_for_test(index: int) -> int:
    """Distinct domain ids per test (and per concurrent pytest process): 1..200."""
    return 1 + (os.getpid() * 7 + index) % 200


def executable_path(package: str, executable: str) -> Path:
    """Where colcon installs an ament_python console script: what `ros2 run` executes."""
    path = INSTALL / package / 'lib' / package / executable
    if not path.is_file():
        raise FileNotFoundError(f'{path} not found: run scripts/setup.sh (colcon build) first')
    return path


def param_args(params: dict[str, Any] | None) -> list[str]:
    out: list[str] = []
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        out += ['-p', f'{k}:={v}']
    return out


def clean_fastdds_shm() -> None:
    tool = VENV / 'bin' / 'fastdds'
    if tool.exists():
        subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, timeout=30)


class NodeProcess:
    """A node started from its installed executable, stopped by PID."""

    def __init__(self, package: str, executable: str, params: dict | None = None,
                 args: list[str] | None = None, env: dict | None = None,
                 log_path: Path | None = None, command: list[str] | None = None):
        self.package, self.executable = package, executable
        # ``command`` runs a tool script instead of an installed executable (test peers only).
        self.cmd = list(command) if command else [str(executable_path(package, executable))]
        self.cmd += list(args or [])
        ros_args = param_args(params)
        if ros_args:
            self.cmd += ['--ros-args'] + ros_args
        self.env = env
        self.log_path = log_path or Path(f'/tmp/{executable}-{os.getpid()}.log')
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None
        self.killed = False

    def start(self) -> 'NodeProcess':
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        return self

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors='replace')
        except FileNotFoundError:
            return ''

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
                self.killed = True
        self.returncode = self.proc.returncode
        self._log.close()
        if self.killed:
            clean_fastdds_shm()
        return self.returncode

    def kill(self) -> None:
        """Hard kill (for crash tests)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
            self.killed = True
            clean_fastdds_shm()


class RosClient:
    """An rclpy node in its own Context, for talking to node processes from a test."""

    def __init__(self, domain_id: int, name: str = 'test_client'):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def wait_for_service(self, client, timeout: float = 30.0, proc: NodeProcess | None = None):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if client.wait_for_service(timeout_sec=0.2):
                return
            if proc is not None and not proc.alive():
                raise RuntimeError(f'{proc.executable} exited ({proc.proc.returncode}) before '
                                   f'serving {client.srv_name}:\n{proc.output()[-3000:]}')
        raise TimeoutError(f'service {client.srv_name} not available after {timeout} s' +
                           (f'\n{proc.output()[-3000:]}' if proc else ''))

    def call(self, client, request, timeout: float = 60.0):
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout):
            client.remove_pending_request(future)
            raise TimeoutError(f'no response from {client.srv_name} within {timeout} s')
        return future.result()

    def wait_future(self, future, timeout: float):
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'future not done within {timeout} s')
        return future.result()

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)
