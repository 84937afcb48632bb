"""A client of a running lifecycle_manager, for the programs that own a graph (deploy, the
campaign's job graphs): ``startup()`` / ``shutdown()`` / ... answer in plain Python
(:class:`~latent_policy_lifecycle.lifecycle.Outcome`) and raise :class:`LifecycleError` naming
the node that refused; callers never build a request.  The client's node must be spun by
another thread (the campaign's Graph spins its own)."""
from __future__ import annotations

import time
from typing import Callable

from std_srvs.srv import Trigger

from latent_policy_common import graph_contract as gc
from latent_policy_common.node_runtime import RESEND_AFTER_S, call_service
from latent_policy_lifecycle import lifecycle as lc
from latent_policy_msgs.srv import ManageLifecycleNodes

# A command is re-sent when unanswered this long (a response rmw_fastrtps dropped, docs/nodes.md):
# longer than call_service's 10 s, as a STARTUP waits for the nodes' processes to come up and
# for their configure (16-90 s seen in a campaign job on a loaded 2-core machine).
COMMAND_RESEND_AFTER_S = 60.0


class LifecycleError(RuntimeError):
    """A command the manager could not complete: ``outcome`` (``failed_node``: who refused)."""

    def __init__(self, outcome: lc.Outcome):
        super().__init__(outcome.message)
        self.outcome = outcome


class LifecycleManagerClient:
    """Commands to the manager ``manager`` (a name relative to ``node``'s namespace)."""

    def __init__(self, node, manager: str = lc.MANAGER):
        self.node, self.manager = node, manager
        self._manage = node.create_client(ManageLifecycleNodes,
                                          gc.private(manager, gc.MANAGE_NODES))
        self._is_active = node.create_client(Trigger, gc.private(manager, gc.IS_ACTIVE))

    def wait_for_manager(self, timeout: float = 60.0,
                         poll: Callable[[], None] | None = None) -> None:
        """Until the manager's services are up (TimeoutError); ``poll()`` between tries (raise
        from it to give up, e.g. when a node of the graph exited)."""
        end = time.monotonic() + timeout
        for client in (self._manage, self._is_active):
            while not client.wait_for_service(timeout_sec=0.5):
                if poll is not None:
                    poll()
                if time.monotonic() > end:
                    raise TimeoutError(f'{client.srv_name} did not appear within '
                                       f'{timeout:.0f} s')

    def command(self, command: int, timeout: float = 600.0,
                poll: Callable[[], None] | None = None) -> lc.Outcome:
        """Send one ManageLifecycleNodes command and return its outcome (not raising on a
        refusal).  Commands skip what is done, so a re-sent one does no harm (it answers
        'nothing to do'; the first answer wins)."""
        res = call_service(self._manage, ManageLifecycleNodes.Request(command=command),
                           timeout, COMMAND_RESEND_AFTER_S, poll=poll)
        return lc.Outcome(command, bool(res.success), res.message, res.failed_node,
                          list(res.transitions), dict(zip(res.node_names, res.node_states)))

    def _checked(self, command: int, timeout: float, poll) -> lc.Outcome:
        out = self.command(command, timeout, poll)
        if not out.success:
            raise LifecycleError(out)
        return out

    def startup(self, timeout: float = 600.0, poll=None) -> lc.Outcome:
        """Configure, then activate, every managed node in order (LifecycleError on a
        refusal)."""
        return self._checked(lc.STARTUP, timeout, poll)

    def shutdown(self, timeout: float = 120.0, poll=None) -> lc.Outcome:
        """Deactivate, clean up and shut down every managed node in reverse order."""
        return self._checked(lc.SHUTDOWN, timeout, poll)

    def reset(self, timeout: float = 120.0, poll=None) -> lc.Outcome:
        """Deactivate and clean up in reverse order (back to unconfigured)."""
        return self._checked(lc.RESET, timeout, poll)

    def pause(self, timeout: float = 120.0, poll=None) -> lc.Outcome:
        return self._checked(lc.PAUSE, timeout, poll)

    def resume(self, timeout: float = 120.0, poll=None) -> lc.Outcome:
        return self._checked(lc.RESUME, timeout, poll)

    def is_active(self, timeout: float = 30.0) -> tuple[bool, str]:
        """(every node active and heard, the manager's status message)."""
        res = call_service(self._is_active, Trigger.Request(), timeout, RESEND_AFTER_S)
        return bool(res.success), res.message
