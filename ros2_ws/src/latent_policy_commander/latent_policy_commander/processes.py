"""Start graph nodes exactly as ``ros2 run <pkg> <exe>`` does, and stop them by PID.

``ros2 run`` executes ``<prefix>/lib/<pkg>/<exe>`` of the colcon install; this module runs the
same file, with ``--ros-args`` for parameters and remappings.  Processes are stopped with SIGINT,
then SIGKILL after a timeout; FastDDS shared-memory leftovers are cleaned after a hard kill.
Used by the commander's graphs (the campaign's jobs, deploy) and by the graph tests.

Every process started here (nodes and CLI children: each in a process group of its own, with
PR_SET_PDEATHSIG) is registered, so one SIGINT or SIGTERM to the campaign reaches all of them
by PID (:class:`Stopper`): SIGINT first, SIGKILL after a grace period; a second signal kills
them at once.
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
import signal
import subprocess
import threading
import time
from typing import Any


def install_prefix() -> Path:
    """The colcon install folder this package runs from (ros2_ws/install)."""
    env = os.environ.get('LP_INSTALL')
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if parent.name == 'install' and (parent / 'latent_policy_commander').is_dir():
            return parent
    return here.parents[3] / 'install'


def _load_libc(name: str):
    try:
        return getattr(ctypes.CDLL('libc.so.6', use_errno=True), name)
    except OSError:  # pragma: no cover - not Linux
        return None


# Looked up once here: after fork() in a threaded process the child must not dlopen anything.
_PRCTL = _load_libc('prctl')
_SIGNAL = _load_libc('signal')
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """preexec_fn: the child gets SIGINT when the process that started it dies (Linux
    PR_SET_PDEATHSIG), so a killed campaign or test never leaves orphaned nodes behind; and
    SIGINT is back to its default (a campaign job's worker process ignores it: an ignored
    signal would be inherited, and the child could not be stopped by it)."""
    if _SIGNAL is not None:
        _SIGNAL(signal.SIGINT, 0)  # SIG_DFL
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGINT)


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
                 namespace: str | None = None, pass_fds: tuple[int, ...] = ()):
        self.pass_fds = tuple(pass_fds)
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
        self.proc = start_child(self.cmd, dds=True, env=self.env, stdout=self._log,
                                stderr=subprocess.STDOUT, pass_fds=self.pass_fds)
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


# --- every process started here, and one stop for all of them ------------------------------
class Interrupted(Exception):
    """Work stopped because SIGINT or SIGTERM asked the whole job to stop."""


_STARTED: dict[int, subprocess.Popen] = {}
_DDS: set[int] = set()  # PIDs of DDS participants (nodes): a SIGKILL leaves shm segments
_STARTED_LOCK = threading.RLock()  # the signal handler may run inside start_child


def start_child(cmd: list[str], dds: bool = False, **popen_kw) -> subprocess.Popen:
    """Popen in a process group of its own (a terminal's Ctrl-C reaches only the campaign,
    which stops its children in order) that gets SIGINT when its parent dies; registered so
    that a stop reaches it."""
    popen_kw.setdefault('stdin', subprocess.DEVNULL)
    proc = subprocess.Popen(cmd, start_new_session=True, preexec_fn=_die_with_parent,
                            **popen_kw)
    with _STARTED_LOCK:
        for pid in [pid for pid, p in _STARTED.items() if p.returncode is not None]:
            del _STARTED[pid]
        _STARTED[proc.pid] = proc
        if dds:
            _DDS.add(proc.pid)
    return proc


def started() -> list[subprocess.Popen]:
    """The registered processes that have not been seen to exit."""
    with _STARTED_LOCK:
        return [p for p in _STARTED.values() if p.returncode is None]


def signal_child(proc: subprocess.Popen, sig: int) -> None:
    """``sig`` to the child's process group (its PID: start_child made it the leader)."""
    if proc.returncode is not None:
        return
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop_children(procs: list[subprocess.Popen], grace: float) -> list[int]:
    """SIGINT to each, SIGKILL to those still running after ``grace`` s; returns the PIDs
    that had to be killed."""
    for p in procs:
        signal_child(p, signal.SIGINT)
    end = time.monotonic() + grace
    left = list(procs)
    while left and time.monotonic() < end:
        left = [p for p in left if _running(p)]
        if left:
            time.sleep(0.05)
    for p in left:
        signal_child(p, signal.SIGKILL)
    for p in left:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:  # pragma: no cover - an unkillable process
            pass
    if any(p.pid in _DDS for p in left):
        clean_fastdds_shm()
    return [p.pid for p in left]


def _running(proc: subprocess.Popen) -> bool:
    try:
        return proc.poll() is None
    except OSError:  # pragma: no cover
        return False


class Stopper:
    """One SIGINT or SIGTERM: stop starting work and stop every started process (SIGINT, then
    SIGKILL after ``grace`` s); while :meth:`raising` is active the main thread also gets
    :class:`Interrupted` at once, wherever it waits.  A second signal kills everything started
    at once and exits with 130 (after ``on_hard_stop``)."""

    def __init__(self):
        self.event = threading.Event()
        self.signal_name = ''
        self.count = 0
        self.grace = 5.0
        self.on_hard_stop = None
        self.on_request: list = []  # called on the stop thread first (e.g. tell the jobs)
        self._raise = False
        self._thread: threading.Thread | None = None

    @property
    def requested(self) -> bool:
        return self.event.is_set()

    def install(self, grace: float = 5.0, on_hard_stop=None) -> None:
        self.grace, self.on_hard_stop = grace, on_hard_stop
        # The stop runs on a thread started now: a signal handler must not start threads or
        # take locks the interrupted main thread may hold.
        self._thread = threading.Thread(target=self._stop_on_request, name='stop-children',
                                        daemon=True)
        self._thread.start()
        for sig in (signal.SIGINT, signal.SIGTERM):
            # A shell starting a background job without job control ignores SIGINT for it.
            if not (sig == signal.SIGINT and signal.getsignal(sig) is signal.SIG_IGN):
                signal.signal(sig, self._handle)

    def _stop_on_request(self) -> None:
        self.event.wait()
        for cb in list(self.on_request):
            try:
                cb()
            except Exception as e:  # noqa: BLE001 - stopping anyway; say why
                os.write(2, f'[campaign] stop notice failed: {e}\n'.encode())
        procs = started()
        killed = stop_children(procs, self.grace)
        os.write(2, f'[campaign] stopped {len(procs)} processes'.encode() + (
            f'; {len(killed)} needed SIGKILL after {self.grace:g} s: PIDs {killed}'
            if killed else '').encode() + b'\n')

    def check(self) -> None:
        """Raise Interrupted when a stop was requested (a point where work may stop)."""
        if self.event.is_set():
            raise Interrupted(self.signal_name)

    class _Raising:
        def __init__(self, stopper):
            self.stopper = stopper

        def __enter__(self):
            self.stopper._raise = True
            self.stopper.check()

        def __exit__(self, *exc):
            self.stopper._raise = False
            return False

    def raising(self) -> 'Stopper._Raising':
        """Context: a signal raises Interrupted in the main thread while inside."""
        return Stopper._Raising(self)

    def _handle(self, signum, _frame) -> None:
        self.count += 1
        name = signal.Signals(signum).name
        if self.count > 1:
            self.hard_stop(name)
        self.signal_name = name
        self.event.set()
        # os.write: the main thread may be inside a buffered write to stderr (the bars).
        os.write(2, f'\n[campaign] {name}: stopping the running work (finished work is kept '
                    f'for the resume); Ctrl-C again kills everything at once\n'.encode())
        if self._raise:
            self._raise = False
            raise Interrupted(name)

    def wait_stopped(self) -> None:
        """Until every process started so far has exited."""
        if self._thread is not None:
            self._thread.join(self.grace + 30.0)
        stop_children(started(), self.grace)  # any started while the stop was under way

    def hard_stop(self, name: str) -> None:
        for p in started():
            signal_child(p, signal.SIGKILL)
        if self.on_hard_stop is not None:
            try:
                self.on_hard_stop(name)
            except Exception as e:  # noqa: BLE001 - exiting anyway; say why the note failed
                os.write(2, f'[campaign] could not record the stop: {e}\n'.encode())
        for p in started():
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:  # pragma: no cover
                pass
        clean_fastdds_shm()
        os._exit(130)


STOP = Stopper()
