"""Managed (lifecycle) nodes with diagnostics, for the nodes of the deployed graph.

:class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` (the standard ``~/change_state``,
``~/get_state``, ... services; lifecycle_msgs) with this project's conventions:

* ``load()`` runs in ``on_configure`` (models, scene), ``unload()`` in ``on_cleanup`` /
  ``on_shutdown`` / ``on_error``; activate starts serving, deactivate stops without unloading.
  A transition that raises is logged and answered FAILURE (the node stays where it was).
* Services, subscriptions and timers created through ``create_service`` /
  ``create_subscription`` / ``create_timer`` only work while the node is **active**: a service
  called in another state answers its error status with the reason (the state, and how to
  activate), a message or timer tick is dropped.  Publishers are lifecycle publishers (silent
  while inactive).  Service answers are counted: status 0 served, another status refused,
  STATUS_INTERNAL_ERROR an error.
* Parameter ``autostart`` (default true): configure and activate at start-up, so a node that
  was a plain node before behaves exactly as before (the campaign starts nodes and expects them
  serving).  A failed autostart configure raises, so the process exits with the reason, as a
  bad start-up configuration always did.  ``autostart:=false`` leaves the node unconfigured for
  a ``lifecycle_manager`` (latent_policy_lifecycle; deploy and the campaign's job graphs start
  one) to drive through ``~/change_state``.
* Diagnostics: one diagnostic_msgs/DiagnosticStatus on ``/diagnostics`` at ``diagnostics_rate``
  (1 Hz), in every state and during transitions (a callback group of its own: it is the
  heartbeat the lifecycle_manager listens to, latent_policy_lifecycle), named
  ``<node>: <task>``, with ``hardware_id``, the level of
  :class:`latent_policy_common.health.Health` and key/values (lifecycle state, counters,
  latencies, and ``diagnostic_values()`` of the node).
"""
from __future__ import annotations

import functools
import traceback
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node

from latent_policy_common import graph_contract as gc
from latent_policy_common.health import Health
from latent_policy_common.node_runtime import declare, qos_profile, run_node

ACTIVE = 'active'


def refuse(response, reason: str):
    """Fill a service response with a refusal: its error status (or success=False) + reason."""
    for const in ('STATUS_NOT_ACTIVE', 'STATUS_INVALID_REQUEST', 'STATUS_INTERNAL_ERROR'):
        if hasattr(response, const):
            response.status = getattr(response, const)
            break
    if hasattr(response, 'success') and not hasattr(response, 'status'):
        response.success = False
    if hasattr(response, 'message'):
        response.message = reason
    return response


class ManagedNode(LifecycleNode):
    """A lifecycle node whose work runs only while active (module docstring)."""

    task = 'serving'  # the "<node>: <task>" of its diagnostic status

    def __init__(self, node_name: str, **kwargs):
        self._managed_ready = False
        super().__init__(node_name, **kwargs)
        self.health = Health()
        self.autostart = bool(declare(
            self, 'autostart', True, 'Configure and activate at start-up (false: wait for '
            '~/change_state)', read_only=True))
        self.hardware_id = declare(self, 'hardware_id', node_name,
                                   'hardware_id of the diagnostic status', read_only=True)
        rate = float(declare(self, 'diagnostics_rate', 1.0, 'Diagnostics rate (Hz)',
                             read_only=True))
        self._diag_pub = Node.create_publisher(self, DiagnosticArray, gc.DIAGNOSTICS.name,
                                               qos_profile(gc.DIAGNOSTICS))
        if rate > 0:  # in a group of its own: the heartbeat goes on during a long transition
            Node.create_timer(self, 1.0 / rate, self.publish_diagnostics,
                              callback_group=MutuallyExclusiveCallbackGroup())
        self._managed_ready = True

    # --- lifecycle --------------------------------------------------------------------------
    @property
    def lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    @property
    def active(self) -> bool:
        return self.lifecycle_state == ACTIVE

    def load(self) -> None:
        """Load models / scene (on_configure).  Raise to fail the transition."""

    def unload(self) -> None:
        """Free what load() made (on_cleanup / on_shutdown / on_error)."""

    def _transition(self, name: str, action: Callable[[], None], state: LifecycleState):
        try:
            action()
        except Exception as e:  # noqa: BLE001 - the transition fails with the reason, logged
            self.health.transition_error = f'{name} failed: {e}'
            self.get_logger().error(f'{name} failed: {e!r}\n{traceback.format_exc()}')
            return TransitionCallbackReturn.FAILURE
        self.health.transition_error = ''
        self.get_logger().info(f'{name}: {state.label} -> {self._next_state(name)}')
        return TransitionCallbackReturn.SUCCESS

    @staticmethod
    def _next_state(name: str) -> str:
        return {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
                'cleanup': 'unconfigured', 'shutdown': 'finalized'}.get(name, '?')

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = self._transition('configure', self.load, state)
        return ret if ret != TransitionCallbackReturn.SUCCESS else super().on_configure(state)

    def activated(self) -> None:
        """Runs once the node is active (e.g. re-publish a latched topic: a lifecycle
        publisher drops what configure published)."""

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # enables the lifecycle publishers
        return ret if ret != TransitionCallbackReturn.SUCCESS else self._transition(
            'activate', self.activated, state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        ret = super().on_deactivate(state)
        return ret if ret != TransitionCallbackReturn.SUCCESS else self._transition(
            'deactivate', lambda: None, state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('cleanup', self.unload, state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition('shutdown', self.unload, state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._transition('error recovery', self.unload, state)
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured

    def start(self) -> 'ManagedNode':
        """Apply ``autostart``: configure + activate now (raises with the reason on failure)."""
        if self.autostart:
            for name, trigger in (('configure', self.trigger_configure),
                                  ('activate', self.trigger_activate)):
                if trigger() != TransitionCallbackReturn.SUCCESS:
                    raise RuntimeError(f'{self.get_name()}: autostart {name} failed: '
                                       f'{self.health.transition_error}')
        return self

    def not_active_reason(self) -> str:
        return (f'{self.get_name()} is {self.lifecycle_state}, not active: configure and '
                f'activate it through {self.get_fully_qualified_name()}/change_state')

    # --- entities that only work while active -----------------------------------------------
    def create_publisher(self, *args, **kwargs):
        if not self._managed_ready:  # Node.__init__'s own publishers (parameter events)
            return Node.create_publisher(self, *args, **kwargs)
        return self.create_lifecycle_publisher(*args, **kwargs)

    def create_service(self, srv_type, srv_name, callback, **kwargs):
        if not self._managed_ready:  # Node.__init__'s parameter services answer in every state
            return Node.create_service(self, srv_type, srv_name, callback, **kwargs)

        @functools.wraps(callback)
        def gated(request, response):
            if not self.active:
                reason = self.not_active_reason()
                self.health.record_refused(reason)
                return refuse(response, reason)
            response = callback(request, response)
            status = getattr(response, 'status', 0 if getattr(response, 'success', True) else 1)
            if status == 0:
                self.health.record_served()
            elif status == getattr(response, 'STATUS_INTERNAL_ERROR', None):
                self.health.record_error(getattr(response, 'message', ''))
            else:
                self.health.record_refused(getattr(response, 'message', ''))
            return response
        return super().create_service(srv_type, srv_name, gated, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        @functools.wraps(callback)
        def gated(msg):
            if not self.active:
                self.health.record_refused(f'{topic} message dropped: '
                                           f'{self.not_active_reason()}')
                return None
            return callback(msg)
        return super().create_subscription(msg_type, topic, gated, qos_profile, **kwargs)

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        @functools.wraps(callback)
        def gated():
            if self.active:
                callback()
        return super().create_timer(timer_period_sec, gated, *args, **kwargs)

    # --- diagnostics ------------------------------------------------------------------------
    def diagnostic_values(self) -> dict[str, str]:
        """Node-specific key/values (model id, mode, ...)."""
        return {}

    def publish_diagnostics(self) -> None:
        state = self.lifecycle_state
        level, message = self.health.level(state)
        values = {'lifecycle_state': state, **self.health.values()}
        try:
            values.update({k: str(v) for k, v in self.diagnostic_values().items()})
        except Exception as e:  # noqa: BLE001 - diagnostics never take the node down
            values['diagnostic_values_error'] = repr(e)
        status = DiagnosticStatus(level=bytes([level]),
                                  name=f'{self.get_fully_qualified_name()}: {self.task}',
                                  message=message, hardware_id=self.hardware_id,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


def run_managed_node(factory: Callable[[], ManagedNode], args=None, num_threads: int = 4):
    """``run_node`` for a ManagedNode: applies its ``autostart`` before spinning."""
    run_node(lambda: factory().start(), args=args, num_threads=num_threads)
