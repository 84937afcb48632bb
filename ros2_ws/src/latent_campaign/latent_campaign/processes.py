"""Start graph nodes exactly as ``ros2 run <pkg> <exe>`` does, and stop them by PID.

``ros2 run`` executes ``<prefix>/lib/<pkg>/<exe>`` of the colcon install; this module runs the
same file, with ``--ros-args`` for parameters and remappings.  Processes are stopped with SIGINT,
then SIGKILL after a timeout; FastDDS shared-memory leftovers are cleaned after a hard kill.
Used by the campaign and by the graph tests.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
from typing import Any


def install_prefix() -> Path:
    """The colcon install folder this package runs from (ros2_ws/install)."""
    env = os.environ.get('LP_INSTALL')
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if parent.name == 'install' and (parent / 'latent_campaign').is_dir():
            return parent
    return here.parents[3] / 'install'


def _die_with_parent() -> None:
    """preexec_fn: the child gets SIGINT when the process that started it dies (Linux
    PR_SET_PDEATHSIG), so a killed campaign or test never leaves orphaned nodes behind."""
    import ctypes
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(1, signal.SIGINT)  # 1 = PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


def fastdds_tool() -> Path | None:
    venv = os.environ.get('VIRTUAL_ENV')
    cand = Path(venv) / 'bin' / 'fastdds' if venv else None
    return cand if cand and cand.exists() else None


def executable_path(package: str, executable: str) -> Path:
    """Where colcon installs an ament_python console script: what `ros2 run` executes."""
    path = install_prefix() / package / 'lib' / package / executable
    if not path.is_file():
        raise FileNotFoundError(f'{path} not found: run scripts/setup.sh (colcon build) first')
    return path


def share_file(package: str, relative: str) -> Path:
    """An installed data file: <install>/<pkg>/share/<pkg>/<relative> (ament's share dir)."""
    path = install_prefix() / package / 'share' / package / relative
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
    tool = fastdds_tool()
    if tool is not None:
        subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, timeout=30)


class NodeProcess:
    """A node started from its installed executable, stopped by PID."""

    def __init__(self, package: str, executable: str, params: dict | None = None,
                 args: list[str] | None = None, env: dict | None = None,
                 log_path: Path | None = None, command: list[str] | None = None,
                 namespace: str | None = None):
        self.package, self.executable = package, executable
        # ``command`` runs a tool script instead of an installed executable (test peers only).
        self.cmd = list(command) if command else [str(executable_path(package, executable))]
        self.cmd += list(args or [])
        ros_args = param_args(params) + (['-r', f'__ns:={namespace}'] if namespace else [])
        if ros_args:
            self.cmd += ['--ros-args'] + ros_args
        self.env = env
        self.log_path = Path(log_path or f'/tmp/{executable}-{os.getpid()}.log')
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None
        self.killed = False

    def start(self) -> 'NodeProcess':
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     preexec_fn=_die_with_parent)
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
