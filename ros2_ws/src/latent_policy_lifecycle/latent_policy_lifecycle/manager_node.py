"""lifecycle_manager node: brings a list of managed nodes up in order and down in reverse order
(the role of nav2_lifecycle_manager), and reports a dead or unresponsive one on /diagnostics.

Parameters (read-only):
  node_names          string[]  the managed nodes in start-up order, relative to the manager's
                                namespace (or absolute); required
  autostart           bool      true: STARTUP as soon as the manager runs (default true, as
                                nav2 bringup sets it); false: wait for a command on manage_nodes
  heartbeat_timeout   float     s without a /diagnostics status from a node the manager reached
                                before it is reported dead or unresponsive (default 4.0, nav2's
                                bond_timeout; 0 turns the heartbeat off)
  service_timeout     float     s to wait for a node's lifecycle services to appear (120)
  transition_timeout  float     s one transition may take (configure loads models) (120)
  diagnostics_rate    float     Hz of the manager's own /diagnostics statuses (1.0)
  hardware_id         string    hardware_id of those statuses (default: the node name)
Services (private):
  ~/manage_nodes      latent_policy_msgs/ManageLifecycleNodes: STARTUP, PAUSE, RESUME, RESET,
                      SHUTDOWN (latent_policy_lifecycle.lifecycle); the answer lists the
                      transitions made and, when one was refused, the node and its reason
  ~/is_active         std_srvs/Trigger: success when every node is active and heard
Topics:
  /diagnostics (sub)  each managed node's status ``<node's full name>: <task>``: the heartbeat,
                      and a refusing node's reason (its transition error)
  /diagnostics (pub)  ``<manager>: lifecycle manager`` (ERROR when a node is missing or the last
                      command was refused, WARN while not all are active) and one
                      ``<manager>: <node>`` per managed node (state, heartbeat age)

The manager itself is a plain node (as nav2's): it has no lifecycle of its own.  It never
restarts or tears down nodes on its own when one goes missing; it reports, and the graph's owner
(deploy, the campaign, an operator) decides.
"""
from __future__ import annotations

import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from latent_policy_common import graph_contract as gc
from latent_policy_common.node_runtime import (
    RESEND_AFTER_S,
    PeerUnavailableError,
    call_service,
    declare,
    qos_profile,
    run_node,
)
from latent_policy_lifecycle import lifecycle as lc
from latent_policy_msgs.srv import ManageLifecycleNodes

TASK = 'lifecycle manager'  # the "<node>: <task>" of its own diagnostic status
STATE_CALL_TIMEOUT_S = 10.0  # a get_state of a node reached before (a dead one: this long)
REASON_WAIT_S = 2.0  # how long a refusal waits for the node's next diagnostic status


class LifecycleManagerNode(Node):

    def __init__(self):
        super().__init__(lc.MANAGER)
        self.declare_parameter('node_names', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            description='Managed nodes in start-up order (relative to this namespace)',
            read_only=True))
        try:
            names = self.get_parameter('node_names').value
        except ParameterUninitializedException:
            names = None
        self.node_names = lc.check_node_names(names or ())
        self.autostart = bool(declare(self, 'autostart', True,
                                      'STARTUP when the manager runs (false: wait for '
                                      '~/manage_nodes)', read_only=True))
        heartbeat = float(declare(self, 'heartbeat_timeout', 4.0,
                                  's without a /diagnostics status before a node is reported '
                                  'dead (0: off)', read_only=True, float_range=(0.0, 3600.0)))
        self.service_timeout = float(declare(self, 'service_timeout', 120.0,
                                             "s to wait for a node's lifecycle services",
                                             read_only=True, float_range=(0.1, 3600.0)))
        self.transition_timeout = float(declare(self, 'transition_timeout', 120.0,
                                                's one transition may take', read_only=True,
                                                float_range=(0.1, 3600.0)))
        rate = float(declare(self, 'diagnostics_rate', 1.0, 'Diagnostics rate (Hz)',
                             read_only=True, float_range=(0.0, 100.0)))
        self.hardware_id = declare(self, 'hardware_id', self.get_name(),
                                   'hardware_id of the diagnostic statuses', read_only=True)
        ns = self.get_namespace().rstrip('/')
        self.full_names = {n: n if n.startswith('/') else f'{ns}/{n}' for n in self.node_names}
        self._by_full = {f: n for n, f in self.full_names.items()}
        group = ReentrantCallbackGroup()
        self.change_clients = {n: self.create_client(ChangeState, gc.change_state(f),
                                                     callback_group=group)
                               for n, f in self.full_names.items()}
        self.state_clients = {n: self.create_client(GetState, gc.get_state(f),
                                                    callback_group=group)
                              for n, f in self.full_names.items()}
        self.reached: set[str] = set()
        self.beats = lc.Heartbeats(self.node_names, heartbeat)
        self.seq = lc.Sequencer(self.node_names, self.get_state, self.held_change,
                                reason=lambda n, since: self.beats.message_after(
                                    n, since, REASON_WAIT_S),
                                log=self._log_outcome)
        self._missing: set[str] = set()
        diagnostics = qos_profile(gc.DIAGNOSTICS)
        self.diag_pub = self.create_publisher(DiagnosticArray, gc.DIAGNOSTICS.name, diagnostics)
        self.create_subscription(DiagnosticArray, gc.DIAGNOSTICS.name, self.on_diagnostics,
                                 diagnostics, callback_group=group)
        self.create_service(ManageLifecycleNodes, gc.MANAGE_NODES, self.on_manage,
                            callback_group=group)
        self.create_service(Trigger, gc.IS_ACTIVE, self.on_is_active, callback_group=group)
        if rate > 0:
            self.create_timer(1.0 / rate, self.publish_diagnostics, callback_group=group)
        self.get_logger().info(f'managing {", ".join(self.node_names)} (autostart '
                               f'{str(self.autostart).lower()}, heartbeat timeout '
                               f'{heartbeat:g} s)')
        if self.autostart:  # waits for the nodes' services; the executor spins meanwhile
            threading.Thread(target=self.seq.run, args=(lc.STARTUP,), name='autostart',
                             daemon=True).start()

    def _log_outcome(self, line: str, error: bool) -> None:
        if error:  # (two call sites: rclpy fixes a call site's severity at its first call)
            self.get_logger().error(line)
        else:
            self.get_logger().info(line)

    # --- the two lifecycle calls the core makes -----------------------------------------
    def get_state(self, node: str) -> str:
        """The node's state label; lc.UNKNOWN when it did not answer."""
        client = self.state_clients[node]
        wait = self.service_timeout if node not in self.reached else STATE_CALL_TIMEOUT_S
        if not client.wait_for_service(timeout_sec=wait):
            return lc.UNKNOWN
        try:
            label = call_service(client, GetState.Request(), STATE_CALL_TIMEOUT_S
                                 if node in self.reached else self.service_timeout,
                                 RESEND_AFTER_S).current_state.label
        except PeerUnavailableError:
            return lc.UNKNOWN
        if node not in self.reached:
            self.reached.add(node)
            self.beats.expect(node)
        return label

    def held_change(self, node: str, label: str) -> bool:
        with self.beats.hold(node):  # its heartbeat may pause during a long transition
            return self.change(node, label)

    def change(self, node: str, label: str) -> bool:
        """Trigger ``label`` on ``node``; True when it answered success.

        A transition is not idempotent, so it goes out once and its answer is awaited for up to
        ``transition_timeout`` s.  An answer can be lost (rmw_fastrtps drops a first response
        after discovery, docs/nodes.md), so every RESEND_AFTER_S s without one the node is asked
        for its state (rclpy answers get_state only between transitions: the lifecycle services
        share one mutually exclusive group): the target state means it succeeded; the state it
        started from means the request or its answer was lost, and it is sent again (a refusal
        would be refused again); no answer means the transition is still running."""
        client = self.change_clients[node]
        if not client.wait_for_service(timeout_sec=self.service_timeout):
            return False
        start = self.seq.states.get(node, lc.UNKNOWN)
        request = ChangeState.Request(transition=Transition(label=label))
        end = time.monotonic() + self.transition_timeout
        done = threading.Event()
        sent: list = []  # every request sent: a late answer to an earlier one counts too
        try:
            while time.monotonic() < end:
                future = client.call_async(request)
                future.add_done_callback(lambda _f: done.set())
                sent.append(future)
                while time.monotonic() < end:
                    if done.wait(min(RESEND_AFTER_S, max(0.0, end - time.monotonic()))):
                        answered = next(f for f in sent if f.done())
                        return answered.exception() is None and bool(answered.result().success)
                    state = self.get_state(node)
                    if done.is_set():
                        continue
                    if state == lc.TARGET[label]:
                        return True
                    if state == start:
                        break  # lost: send it again
                else:
                    return False
                self.get_logger().warning(f'{node}: no answer to {label} within '
                                          f'{RESEND_AFTER_S:g} s and still {start}; sending it '
                                          'again')
            return False
        finally:
            for f in sent:
                if not f.done():
                    client.remove_pending_request(f)

    # --- services -----------------------------------------------------------------------
    def on_manage(self, request, response):
        out = self.seq.run(int(request.command))
        response.success, response.message = out.success, out.message
        response.failed_node = out.failed_node
        response.transitions = list(out.transitions)
        response.node_names = list(self.node_names)
        response.node_states = [out.states.get(n, lc.UNKNOWN) for n in self.node_names]
        return response

    def on_is_active(self, _request, response):
        _, response.message, response.success = lc.manager_status(self.seq, self.beats)
        return response

    # --- heartbeat and diagnostics ------------------------------------------------------
    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            node = self._by_full.get(status.name.partition(': ')[0])
            if node is not None:
                self.beats.beat(node, status.level[0] if status.level else 0, status.message)

    def publish_diagnostics(self) -> None:
        level, message, active = lc.manager_status(self.seq, self.beats)
        missing = self.beats.missing()
        for node in set(missing) - self._missing:
            self.get_logger().error(f'{node}: no heartbeat for {missing[node]:.1f} s (dead or '
                                    'unresponsive)')
        for node in self._missing - set(missing):
            self.get_logger().info(f'{node}: heard again')
        self._missing = set(missing)
        me = self.get_fully_qualified_name()
        statuses = [self._status(f'{me}: {TASK}', level, message, {
            'is_active': str(active).lower(), 'busy': self.seq.busy,
            'node_names': ','.join(self.node_names),
            'last_command': lc.COMMAND_NAMES.get(self.seq.last.command, '')
            if self.seq.last else '',
            'missing': ','.join(missing)})]
        for node in self.node_names:
            nlevel, nmessage = lc.node_status(self.seq, self.beats, node)
            age = self.beats.age(node)
            statuses.append(self._status(f'{me}: {node}', nlevel, nmessage, {
                'node': self.full_names[node],
                'lifecycle_state': self.seq.states.get(node, lc.UNKNOWN),
                'heartbeat_age_s': f'{age:.3f}' if age != float('inf') else 'never'}))
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _status(self, name: str, level: int, message: str, values: dict[str, str]):
        return DiagnosticStatus(level=bytes([level]), name=name, message=message,
                                hardware_id=self.hardware_id,
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])


def main(args=None) -> None:
    run_node(LifecycleManagerNode, args=args)


if __name__ == '__main__':
    main()
