"""The lifecycle manager's core (ROS-free): which transitions a command makes, in which order,
and what the manager reports; the node (:mod:`latent_policy_lifecycle.manager_node`) only
answers services and moves messages.

Commands (the values of latent_policy_msgs/ManageLifecycleNodes, as nav2_msgs' one):

=========  ===================================================================================
STARTUP    configure every node in ``node_names`` order, then activate every node in that order
PAUSE      deactivate in reverse order
RESUME     activate in order
RESET      deactivate, then clean up, in reverse order
SHUTDOWN   deactivate, clean up, then shut down (finalized), in reverse order
=========  ===================================================================================

Each phase runs over all the nodes before the next phase begins (nav2's order).  A transition
whose result a node already has is skipped (an ``autostart:=true`` node is already active; a
second STARTUP does nothing), so every command can be sent again.  The first transition a node
refuses (its ``on_configure`` failed on a bad parameter, say) stops the command: the outcome
names the node, the transition, its state and the node's own reason (its diagnostic message).

Heartbeat: every managed node (latent_policy_common.managed) publishes its DiagnosticStatus
``<node's full name>: <task>`` on /diagnostics at 1 Hz; :class:`Heartbeats` holds when each was
last heard, and a node not heard for ``timeout`` s after the manager first reached it is reported
dead or unresponsive (nav2's bond, without the bond package: rclpy has none here).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
import threading
import time
from typing import Callable

from latent_policy_common import graph_contract as gc

# The manager in a graph: its package, and its executable and node name (one word for both;
# the graph contract's).
PACKAGE, MANAGER = 'latent_policy_lifecycle', gc.LIFECYCLE_MANAGER

STARTUP, PAUSE, RESUME, RESET, SHUTDOWN = 0, 1, 2, 3, 4
COMMAND_NAMES = {STARTUP: 'startup', PAUSE: 'pause', RESUME: 'resume', RESET: 'reset',
                 SHUTDOWN: 'shutdown'}

# lifecycle_msgs/State labels of the primary states, and ours for a node that did not answer.
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = 'unconfigured', 'inactive', 'active', 'finalized'
UNKNOWN = 'unknown'
PRIMARY_STATES = (UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED)

# Transition label -> the state it leads to.
TARGET = {'configure': INACTIVE, 'activate': ACTIVE, 'deactivate': INACTIVE,
          'cleanup': UNCONFIGURED, 'shutdown': FINALIZED}
# Transition label -> the states it is made from; the states in which it is already done.
DO_FROM = {'configure': (UNCONFIGURED,), 'activate': (INACTIVE,), 'deactivate': (ACTIVE,),
           'cleanup': (INACTIVE,), 'shutdown': (UNCONFIGURED, INACTIVE, ACTIVE)}
DONE_IN = {'configure': (INACTIVE, ACTIVE), 'activate': (ACTIVE,),
           'deactivate': (INACTIVE, UNCONFIGURED, FINALIZED),
           'cleanup': (UNCONFIGURED, FINALIZED), 'shutdown': (FINALIZED,)}

FORWARD, REVERSE = 1, -1
PHASES: dict[int, tuple[tuple[str, int], ...]] = {
    STARTUP: (('configure', FORWARD), ('activate', FORWARD)),
    PAUSE: (('deactivate', REVERSE),),
    RESUME: (('activate', FORWARD),),
    RESET: (('deactivate', REVERSE), ('cleanup', REVERSE)),
    SHUTDOWN: (('deactivate', REVERSE), ('cleanup', REVERSE), ('shutdown', REVERSE)),
}


def transition_line(node: str, before: str, label: str, after: str) -> str:
    """How a transition is logged and reported: ``<node>: <from> --<label>--> <to>``."""
    return f'{node}: {before} --{label}--> {after}'


def check_node_names(names) -> tuple[str, ...]:
    """The managed nodes as given (ValueError on an empty list, an empty or repeated name)."""
    names = tuple(str(n) for n in names)
    if not names:
        raise ValueError('node_names is empty: give the managed nodes in start-up order')
    bad = [n for n in names if not n.strip('/')]
    if bad:
        raise ValueError(f'node_names holds an empty name: {list(names)}')
    seen = [n for i, n in enumerate(names) if n in names[:i]]
    if seen:
        raise ValueError(f'node_names names {seen[0]!r} twice')
    return names


def manager_parameters(node_names, autostart: bool) -> dict:
    """The manager's parameters for a graph's node process (``-p name:=value`` form)."""
    return {'node_names': '[' + ','.join(check_node_names(node_names)) + ']',
            'autostart': bool(autostart)}


@dataclass
class Outcome:
    """What a command did: ``success``; ``message``; ``failed_node`` ('' on success);
    ``transitions`` made (``transition_line``s, in order); ``states`` of every node after it."""
    command: int
    success: bool = True
    message: str = ''
    failed_node: str = ''
    transitions: list[str] = field(default_factory=list)
    states: dict[str, str] = field(default_factory=dict)


class Sequencer:
    """Runs commands over ``node_names`` through two callables of the node:

    * ``get_state(node) -> str``: the node's lifecycle state label (UNKNOWN when it does not
      answer);
    * ``change(node, label) -> bool``: trigger a transition; True when it succeeded;
    * ``reason(node, since) -> str`` (optional): why the node refused, from what it reported
      after the monotonic time ``since`` ('' when it said nothing);
    * ``log(line, error)`` (optional): each transition made and each command's outcome.

    One command at a time (a second caller waits for the first)."""

    def __init__(self, node_names, get_state: Callable[[str], str],
                 change: Callable[[str, str], bool],
                 reason: Callable[[str, float], str] | None = None,
                 log: Callable[[str, bool], None] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.node_names = check_node_names(node_names)
        self.get_state, self.change = get_state, change
        self.reason = reason or (lambda _node, _since: '')
        self.log = log or (lambda _msg, _error: None)
        self.clock = clock
        self.states: dict[str, str] = {n: UNKNOWN for n in self.node_names}
        self.last: Outcome | None = None
        self.busy = ''  # the command running ('' when none)
        self._lock = threading.Lock()

    def run(self, command: int) -> Outcome:
        if command not in PHASES:
            return Outcome(command, False, f'unknown command {command} (one of '
                           f'{", ".join(f"{v} {k}" for k, v in COMMAND_NAMES.items())})')
        with self._lock:
            self.busy = COMMAND_NAMES[command]
            try:
                out = self._run(command)
            except Exception as e:  # noqa: BLE001 - reported as the outcome; the manager lives
                out = Outcome(command, False, f'{self.busy} failed: {e!r}')
                self.log(out.message, True)
            finally:
                self.busy = ''
            out.states = dict(self.states)
            self.last = out
            return out

    def _run(self, command: int) -> Outcome:
        out = Outcome(command)
        name = COMMAND_NAMES[command]
        for label, order in PHASES[command]:
            for node in self.node_names[::order]:
                refusal = self._step(node, label, out)
                if refusal:
                    out.success, out.failed_node = False, node
                    out.message = f'{name} stopped: {refusal}'
                    self.log(out.message, True)
                    return out
        out.message = f'{name}: ' + (f'{len(out.transitions)} transitions' if out.transitions
                                     else 'nothing to do') + f' ({self.summary()})'
        self.log(out.message, False)
        return out

    def _step(self, node: str, label: str, out: Outcome) -> str:
        """Make the transition ``label`` of ``node`` unless done; the refusal ('' if none)."""
        state = self.states[node] = self.get_state(node)
        if state in DONE_IN[label]:
            return ''
        if state == UNKNOWN:
            return f'{node} did not answer (get_state): is it running?'
        if state not in DO_FROM[label]:
            return f'{node} is {state}: {label} cannot be made from there'
        since = self.clock()
        ok = self.change(node, label)
        after = self.states[node] = self.get_state(node)
        line = transition_line(node, state, label, after)
        if ok and after == TARGET[label]:
            out.transitions.append(line)
            self.log(line, False)
            return ''
        why = self.reason(node, since)
        return (f'{node} refused {label} (in state {state}, now {after})'
                + (f': {why}' if why else ''))

    def summary(self) -> str:
        return ', '.join(f'{n} {s}' for n, s in self.states.items())

    def all_active(self) -> bool:
        return all(s == ACTIVE for s in self.states.values())


NEVER = float('-inf')


@dataclass
class Beat:
    heard: float = NEVER            # monotonic time it was last heard
    expected_since: float = NEVER   # when the manager reached it, or its last transition ended
    held: bool = False              # a transition of it is under way (not judged meanwhile)
    level: int = -1                 # its last DiagnosticStatus level
    message: str = ''               # and message


class Heartbeats:
    """When each managed node was last heard on /diagnostics (thread-safe).

    A node is *missing* once the manager has reached it (``expect``) and nothing came from it
    for ``timeout`` s since the later of that and its last status; ``timeout`` <= 0 turns the
    check off.  While one of its transitions runs (``hold``) a node is not judged: rclpy runs a
    node's transition callbacks in its default callback group, and a long configure (a scene
    loaded under load: 20 s seen) may hold up whatever else shares it."""

    def __init__(self, node_names, timeout: float, clock: Callable[[], float] = time.monotonic):
        self.timeout, self.clock = float(timeout), clock
        self.beats = {n: Beat() for n in node_names}
        self._lock = threading.Lock()
        self._heard = threading.Condition(self._lock)

    def expect(self, node: str) -> None:
        with self._lock:
            b = self.beats[node]
            if b.expected_since == NEVER:
                b.expected_since = self.clock()

    @contextmanager
    def hold(self, node: str):
        """Not judged inside; judged again from the end of it."""
        with self._lock:
            self.beats[node].held = True
        try:
            yield
        finally:
            with self._lock:
                b = self.beats[node]
                b.held, b.expected_since = False, self.clock()

    def beat(self, node: str, level: int, message: str) -> None:
        with self._lock:
            b = self.beats[node]
            b.heard, b.level, b.message = self.clock(), int(level), str(message)
            self._heard.notify_all()

    def age(self, node: str) -> float:
        """Seconds since ``node`` was last heard (inf: never)."""
        with self._lock:
            return self.clock() - self.beats[node].heard

    def missing(self) -> dict[str, float]:
        """{node: seconds without a heartbeat} of the nodes past the timeout (none when it is
        off)."""
        if self.timeout <= 0:
            return {}
        now, out = self.clock(), {}
        with self._lock:
            for n, b in self.beats.items():
                if b.expected_since == NEVER or b.held:
                    continue
                quiet = now - max(b.heard, b.expected_since)
                if quiet > self.timeout:
                    out[n] = quiet
        return out

    def message_after(self, node: str, since: float, wait: float) -> str:
        """The node's diagnostic message heard after ``since``, waiting up to ``wait`` s
        ('' when none came)."""
        end = self.clock() + wait
        with self._lock:
            while self.beats[node].heard < since:
                left = end - self.clock()
                if left <= 0:
                    return ''
                self._heard.wait(min(left, 0.1))
            return self.beats[node].message


# diagnostic_msgs/DiagnosticStatus levels (latent_policy_common.health's).
OK, WARN, ERROR = 0, 1, 2


def manager_status(seq: Sequencer, beats: Heartbeats) -> tuple[int, str, bool]:
    """(level, message, is_active) of the manager as a whole: ERROR when a node is missing
    or the last command failed, WARN while a command runs or the nodes are not all active,
    OK when every node is active and heard."""
    missing = beats.missing()
    if missing:
        names = ', '.join(f'{n} ({s:.1f} s)' for n, s in missing.items())
        return ERROR, f'no heartbeat from {names}: dead or unresponsive', False
    last = seq.last
    if seq.busy:
        return WARN, f'{seq.busy} under way ({seq.summary()})', False
    if last is not None and not last.success:
        return ERROR, last.message, False
    if seq.all_active():
        return OK, f'active: {len(seq.node_names)} nodes active', True
    what = COMMAND_NAMES[last.command] if last is not None else 'no command yet'
    return WARN, f'not active ({what}: {seq.summary()})', False


def node_status(seq: Sequencer, beats: Heartbeats, node: str) -> tuple[int, str]:
    """(level, message) of one managed node as the manager sees it."""
    missing = beats.missing()
    state = seq.states.get(node, UNKNOWN)
    if node in missing:
        s = missing[node]
        return ERROR, (f'{node}: no heartbeat for {s:.1f} s (dead or unresponsive; last '
                       f'state {state})')
    last = seq.last
    if last is not None and last.failed_node == node:
        return ERROR, last.message
    if state == ACTIVE:
        return OK, f'{node}: active'
    return WARN, f'{node}: {state}'
