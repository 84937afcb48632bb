"""node_runtime.call_service, the one blocking service call: a request left unanswered (as when
rmw_fastrtps drops a response sent before the server matched the client) is re-sent and the
first answer wins; without resending it times out with a clear error; an answered call goes out
once.  Real rclpy client and server over DDS in one process."""
from __future__ import annotations

import threading
import time

import pytest

pytestmark = pytest.mark.graph
node_runtime = pytest.importorskip('latent_policy_common.node_runtime', exc_type=ImportError)


@pytest.fixture
def pair(ros_domain_id):
    """(client, calls, release): a Trigger server whose calls listed in ``hold`` never answer
    until ``release`` is set, and a client of it, both spun by a background executor."""
    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from std_srvs.srv import Trigger

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    server = rclpy.create_node('call_service_server', context=ctx)
    caller = rclpy.create_node('call_service_client', context=ctx)
    calls: list[float] = []
    hold: set[int] = set()
    release = threading.Event()

    def on_trigger(_req, resp):
        calls.append(time.monotonic())
        if len(calls) in hold:
            release.wait(30.0)
        resp.success, resp.message = True, f'call {len(calls)}'
        return resp

    server.create_service(Trigger, 'trigger', on_trigger, callback_group=ReentrantCallbackGroup())
    client = caller.create_client(Trigger, 'trigger')
    executor = MultiThreadedExecutor(num_threads=4, context=ctx)
    executor.add_node(server)
    executor.add_node(caller)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    assert client.wait_for_service(timeout_sec=20.0)
    yield client, calls, hold, release
    release.set()
    time.sleep(0.3)  # the held callbacks answer before the server goes
    executor.shutdown()
    server.destroy_node()
    caller.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spin.join(5.0)


def test_unanswered_request_is_resent_and_the_first_answer_wins(pair):
    from std_srvs.srv import Trigger
    client, calls, hold, _release = pair
    hold.add(1)  # the first request's response never comes (a lost response)
    t0 = time.monotonic()
    resp = node_runtime.call_service(client, Trigger.Request(), timeout=20.0, resend_after=0.5)
    assert resp.message == 'call 2'
    assert len(calls) == 2 and calls[1] - calls[0] >= 0.45
    assert time.monotonic() - t0 < 10.0


def test_without_resending_an_unanswered_call_times_out_clearly(pair):
    from std_srvs.srv import Trigger
    client, calls, hold, _release = pair
    hold.update({1, 2})
    t0 = time.monotonic()
    with pytest.raises(node_runtime.PeerUnavailableError, match='did not answer within 1 s'):
        node_runtime.call_service(client, Trigger.Request(), timeout=1.0, resend_after=None)
    assert 0.9 < time.monotonic() - t0 < 5.0
    assert len(calls) == 1


def test_an_answered_call_goes_out_once_and_polls_while_waiting(pair):
    from std_srvs.srv import Trigger
    client, calls, _hold, _release = pair
    resp = node_runtime.call_service(client, Trigger.Request(), timeout=20.0, resend_after=0.5)
    assert resp.message == 'call 1' and len(calls) == 1
    time.sleep(1.0)
    assert len(calls) == 1  # nothing re-sent after the answer

    class Stop(Exception):
        pass

    def poll():
        raise Stop
    _hold.add(2)
    with pytest.raises(Stop):  # poll() runs while waiting and may abandon the call
        node_runtime.call_service(client, Trigger.Request(), timeout=20.0, poll=poll)
