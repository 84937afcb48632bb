"""node_runtime.run_goal, the one blocking action call: a goal response or a result response
that never arrives (as when rmw_fastrtps drops a response sent before the server matched the
client) is recovered without running the goal twice; a rejection stays a rejection, also when
its answer was lost; without resending an unanswered goal times out clearly.  Real rclpy action
server and client over DDS in one process; the losses are made on the client's side, by a
client that drops chosen responses before rclpy sees them."""
from __future__ import annotations

import threading
import time

import pytest

pytestmark = pytest.mark.graph
node_runtime = pytest.importorskip('latent_policy_common.node_runtime', exc_type=ImportError)


class _Server:
    """A PickObject action server: counts the goal requests it receives (duplicates too) and
    the goals it runs; each goal publishes one feedback, waits ``hold`` s and succeeds."""

    def __init__(self, node, hold: float = 0.3, reject: bool = False):
        from rclpy.action import ActionServer, GoalResponse
        from rclpy.callback_groups import ReentrantCallbackGroup

        from latent_policy_msgs.action import PickObject
        self.hold, self.reject, self.requests, self.runs = hold, reject, 0, 0
        outer = self

        class Counting(ActionServer):
            async def _execute_goal_request(self, request_header_and_message):
                outer.requests += 1
                return await super()._execute_goal_request(request_header_and_message)

        def execute(goal_handle):
            self.runs += 1
            goal_handle.publish_feedback(PickObject.Feedback(phase='executing', elapsed=0.0))
            time.sleep(self.hold)
            goal_handle.succeed()
            return PickObject.Result(status=0, message=f'goal {self.runs}')

        self.server = Counting(
            node, PickObject, 'pick', execute_callback=execute,
            goal_callback=lambda _g: GoalResponse.REJECT if self.reject else GoalResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup())


@pytest.fixture
def graph(ros_domain_id):
    """(make_client, make_server): a lossy PickObject client and a server, spun in the
    background; the client drops the first ``drop[kind]`` goal / result responses."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor

    from latent_policy_commander.graph import _thread_safe_action_client
    from latent_policy_msgs.action import PickObject

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    server_node = rclpy.create_node('run_goal_server', context=ctx)
    client_node = rclpy.create_node('run_goal_client', context=ctx)
    base = _thread_safe_action_client()

    class Lossy(base):
        def __init__(self, *args, drop=None, **kwargs):
            super().__init__(*args, **kwargs)
            self.drop = dict(drop or {})
            self.dropped = {'goal': 0, 'result': 0}

        async def execute(self, taken_data):
            for kind in ('goal', 'result'):
                if kind in taken_data and self.drop.get(kind, 0) > self.dropped[kind]:
                    self.dropped[kind] += 1
                    del taken_data[kind]  # lost before rclpy saw it
            return await super().execute(taken_data)

    executor = MultiThreadedExecutor(num_threads=4, context=ctx)
    executor.add_node(server_node)
    executor.add_node(client_node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    servers = []

    def make_server(**kwargs):
        servers.append(_Server(server_node, **kwargs))
        return servers[-1]

    def make_client(drop=None):
        client = Lossy(client_node, PickObject, 'pick', drop=drop)
        assert client.wait_for_server(timeout_sec=20.0)
        return client

    yield make_client, make_server
    executor.shutdown()
    server_node.destroy_node()
    client_node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spin.join(5.0)


def _goal():
    from latent_policy_msgs.action import PickObject
    return PickObject.Goal(source=PickObject.Goal.SOURCE_RESET_SCENE, seed=3)


def test_lost_goal_response_is_recovered_without_a_second_goal(graph):
    make_client, make_server = graph
    server = make_server(hold=1.5)
    client = make_client(drop={'goal': 1})
    feedback = []
    t0 = time.monotonic()
    res = node_runtime.run_goal(client, _goal(), timeout=30.0, feedback=feedback.append,
                                resend_after=0.5)
    assert res.status == 0 and res.message == 'goal 1'
    assert client.dropped['goal'] == 1
    assert server.requests == 2 and server.runs == 1  # re-sent once, run once
    assert [f.phase for f in feedback] == ['executing']  # feedback of the goal that ran
    assert time.monotonic() - t0 < 10.0


def test_lost_result_response_is_requested_again(graph):
    make_client, make_server = graph
    server = make_server(hold=0.2)
    client = make_client(drop={'result': 1})
    t0 = time.monotonic()
    res = node_runtime.run_goal(client, _goal(), timeout=30.0, resend_after=0.5)
    assert res.message == 'goal 1' and client.dropped['result'] == 1
    assert server.requests == 1 and server.runs == 1
    assert time.monotonic() - t0 < 10.0


def test_a_rejected_goal_goes_out_once(graph):
    make_client, make_server = graph
    server = make_server(reject=True)
    client = make_client()
    with pytest.raises(node_runtime.GoalRejectedError, match='rejected the goal'):
        node_runtime.run_goal(client, _goal(), timeout=30.0, resend_after=0.5)
    time.sleep(1.0)
    assert server.requests == 1 and server.runs == 0


def test_a_rejection_whose_answer_was_lost_is_still_a_rejection(graph):
    # the re-send is rejected too, but not as a duplicate: the result request for the goal id
    # answers STATUS_UNKNOWN (no such goal), so it is a rejection and nothing ran
    make_client, make_server = graph
    server = make_server(reject=True)
    client = make_client(drop={'goal': 1})
    with pytest.raises(node_runtime.GoalRejectedError, match='rejected the goal'):
        node_runtime.run_goal(client, _goal(), timeout=30.0, resend_after=0.5)
    assert server.requests == 2 and server.runs == 0


def test_without_resending_an_unanswered_goal_times_out_clearly(graph):
    make_client, make_server = graph
    server = make_server()
    client = make_client(drop={'goal': 1})
    t0 = time.monotonic()
    with pytest.raises(node_runtime.PeerUnavailableError,
                       match='did not answer the goal within 1 s'):
        node_runtime.run_goal(client, _goal(), timeout=30.0, resend_after=None,
                              accept_timeout=1.0)
    assert 0.9 < time.monotonic() - t0 < 5.0
    assert server.requests == 1


def test_a_goal_that_does_not_finish_in_time_is_cancelled(graph):
    make_client, make_server = graph
    server = make_server(hold=2.0)
    client = make_client()
    with pytest.raises(TimeoutError, match='did not finish within 1 s'):
        node_runtime.run_goal(client, _goal(), timeout=1.0, resend_after=0.5)
    assert server.runs == 1
    time.sleep(1.5)  # the goal's callback ends before the graph goes
