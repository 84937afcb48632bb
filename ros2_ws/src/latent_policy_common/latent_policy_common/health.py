"""A node's health as diagnostics report it: counters, latencies and a level (ROS-free core).

The managed nodes (:mod:`latent_policy_common.managed`) publish one
diagnostic_msgs/DiagnosticStatus per node at 1 Hz from a :class:`Health`.  The level follows the
diagnostic_msgs convention (OK=0, WARN=1, ERROR=2, STALE=3):

* ERROR: the last lifecycle transition failed, or an internal error (a bug, a dead peer)
  happened within the last ``window`` seconds;
* WARN: the node is not active (unconfigured / inactive: it refuses work), or it refused a
  request (bad input: a wrong image, a malformed goal) within the last ``window`` seconds;
* STALE: active, but an input the node needs has not arrived (``stale_reason``);
* OK otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import threading
import time
from typing import Callable

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


@dataclass
class Health:
    """Thread-safe counters of one node (requests served / refused / failed, latencies)."""

    window: float = 5.0
    """Seconds a refusal or an error keeps the level at WARN / ERROR."""
    clock: Callable[[], float] = time.monotonic
    served: int = 0
    refused: int = 0
    errors: int = 0
    last_refusal: str = ''
    last_error: str = ''
    transition_error: str = ''
    stale_reason: str = ''
    latencies: dict[str, float] = field(default_factory=dict)
    _refused_at: float = float('-inf')
    _error_at: float = float('-inf')
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def record_served(self, **latencies: float) -> None:
        with self._lock:
            self.served += 1
            self.latencies.update({k: float(v) for k, v in latencies.items()})

    def record_refused(self, reason: str) -> None:
        with self._lock:
            self.refused += 1
            self.last_refusal, self._refused_at = str(reason), self.clock()

    def record_error(self, reason: str) -> None:
        with self._lock:
            self.errors += 1
            self.last_error, self._error_at = str(reason), self.clock()

    def level(self, state: str) -> tuple[int, str]:
        """(level, message) for the lifecycle state label ('unconfigured', 'active', ...)."""
        now = self.clock()
        with self._lock:
            if self.transition_error and state != 'active':
                return ERROR, f'{state}: {self.transition_error}'
            if now - self._error_at <= self.window:
                return ERROR, f'error: {self.last_error}'
            if state != 'active':
                return WARN, f'{state}: not serving (activate through ~/change_state)'
            if now - self._refused_at <= self.window:
                return WARN, f'refused: {self.last_refusal}'
            if self.stale_reason:
                return STALE, self.stale_reason
            return OK, 'active'

    def values(self) -> dict[str, str]:
        """Key/values of the diagnostic status (strings, as DiagnosticStatus holds them)."""
        with self._lock:
            out = {'requests_served': str(self.served), 'requests_refused': str(self.refused),
                   'errors': str(self.errors), 'last_refusal': self.last_refusal,
                   'last_error': self.last_error}
            out.update({f'latency_{k}_s': f'{v:.6f}' for k, v in sorted(self.latencies.items())})
        return out
