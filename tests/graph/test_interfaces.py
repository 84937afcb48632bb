"""Every custom message, service and action round-trips between two separate processes.

The peer (tests/tools/echo_peer.py) echoes messages and answers services/actions with values
derived from the request contents, so every field of every interface must cross the wire intact.
REQUIRED_FIELDS pins the contract other packages rely on: removing one of these fields from a
.msg/.srv/.action fails this test even though both sides would still agree.
"""
from __future__ import annotations

from pathlib import Path
import sys

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tools'))
from msg_fill import filled, interface_class, interface_names, seed_of  # noqa: E402

pytestmark = pytest.mark.graph  # every test here needs the generated interfaces

REQUIRED_FIELDS = {
    ('msg', 'Float32Tensor'): {'shape', 'data'},
    ('msg', 'Episode'): {'header', 'iteration', 'observation', 'task_state', 'latent_action',
                         'trajectory', 'end_state', 'reward', 'success', 'scene_seed'},
    ('msg', 'EvaluationSamples'): {'evaluation_id', 'kind', 'latent_index', 'batch_index',
                                   'intervention_index', 'intervention_value', 'latents',
                                   'end_states', 'trajectories', 'training_indices'},
    ('msg', 'ModelMetrics'): {'model_id', 'dip', 'dir', 'l3_mse', 'precision', 'recall'},
    ('msg', 'ModelInfo'): {'model_id', 'family', 'latent_dim', 'prior'},
    ('srv', 'ResetScene'): {'Request': {'seed'},
                            'Response': {'status', 'message', 'image', 'task_state',
                                         'object_pose'}},
    ('srv', 'ExecuteTrajectories'): {'Request': {'num_trajectories', 'num_joints',
                                                 'num_steps', 'trajectories', 'mode'},
                                     'Response': {'status', 'message', 'end_states',
                                                  'rewards', 'success', 'item_status'}},
    ('srv', 'GenerateTrajectories'): {'Request': {'num_latents', 'latent_dim', 'latents'},
                                      'Response': {'status', 'message', 'trajectories'}},
    ('srv', 'ManageLifecycleNodes'): {'Request': {'command'},
                                      'Response': {'success', 'message', 'failed_node',
                                                   'transitions', 'node_names',
                                                   'node_states'}},
    ('action', 'TrainPolicy'): {'Goal': {'model_id', 'seed', 'iterations', 'batch_size'},
                                'Result': {'max_average_reward', 'mean_rewards'},
                                'Feedback': {'iteration', 'episodes', 'mean_reward'}},
    ('action', 'EvaluateModel'): {'Goal': {'model_id', 'measures'},
                                  'Result': {'metrics'},
                                  'Feedback': {'progress'}},
    ('msg', 'SceneOutcome'): {'trajectory_stamp', 'status', 'message', 'end_state', 'reward',
                              'success', 'task_state'},
    ('action', 'PickObject'): {'Goal': {'source', 'seed', 'sample', 'timeout'},
                               'Result': {'status', 'message', 'alpha', 'trajectory', 'reward',
                                          'success', 'latency_sent', 'latency_execute'},
                               'Feedback': {'phase', 'elapsed'}},
}


def test_required_fields_present():
    for (kind, name), spec in REQUIRED_FIELDS.items():
        cls = interface_class(kind, name)
        parts = {'': cls} if kind == 'msg' else {p: getattr(cls, p) for p in spec}
        wanted = {'': spec} if kind == 'msg' else spec
        for part, fields in wanted.items():
            have = set(parts[part].get_fields_and_field_types())
            missing = fields - have
            assert not missing, f'{kind}/{name} {part}: missing fields {missing}'


def test_item_status_bits_have_one_home():
    """ItemStatus holds the item status bits (no other interface defines ITEM_* constants) and
    they are the simulator core's."""
    from latent_policy_msgs.msg import ItemStatus
    from yumi_sim_bridge import kinematics
    assert (ItemStatus.OK, ItemStatus.CLIPPED, ItemStatus.BELOW_TABLE) == (
        0, kinematics.STATUS_JOINT_LIMIT, kinematics.STATUS_BELOW_TABLE)
    defs = Path(__file__).resolve().parents[2] / 'ros2_ws' / 'src' / 'latent_policy_msgs'
    for f in defs.glob('*/*.*'):
        if f.suffix in ('.msg', '.srv', '.action'):
            assert 'ITEM_' not in f.read_text(), f


def test_every_interface_is_tested():
    names = {(k, n) for k in ('msg', 'srv', 'action') for n in interface_names(k)}
    assert {'Float32Tensor', 'Episode'} <= {n for k, n in names if k == 'msg'}
    assert len(names) >= 12


def test_round_trip_between_processes(launch, ros_client):
    from rclpy.action import ActionClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    peer = launch(None, 'echo_peer', name='echo_peer',
                  command=[sys.executable, str(Path(__file__).resolve().parents[1] / 'tools'
                                               / 'echo_peer.py')])
    node = ros_client.node
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

    # Services first: waiting for them also waits for the peer's discovery.
    for i, name in enumerate(interface_names('srv')):
        srv = interface_class('srv', name)
        cli = node.create_client(srv, f'echo/{name}')
        ros_client.wait_for_service(cli, 30.0, proc=peer)
        req = filled(srv.Request, 1000 + i)
        resp = ros_client.call(cli, req, timeout=20.0)
        assert resp == filled(srv.Response, seed_of(repr(req).encode())), name

    for i, name in enumerate(interface_names('msg')):
        cls = interface_class('msg', name)
        got = []
        node.create_subscription(cls, f'echo_out/{name}', got.append, qos)
        pub = node.create_publisher(cls, f'echo_in/{name}', qos)
        assert ros_client.spin_until(
            lambda: pub.get_subscription_count() > 0 and
            node.count_publishers(f'echo_out/{name}') > 0, 20.0), name
        sent = filled(cls, 2000 + i)
        # Discovery of the return path can lag: republish until the echo arrives.
        for _ in range(50):
            pub.publish(sent)
            if ros_client.spin_until(lambda: bool(got), 0.2):
                break
        assert got, f'msg {name} did not come back'
        assert got[0] == sent, name

    for i, name in enumerate(interface_names('action')):
        act = interface_class('action', name)
        cli = ActionClient(node, act, f'echo/{name}')
        assert cli.wait_for_server(timeout_sec=20.0), name
        goal = filled(act.Goal, 3000 + i)
        feedback = []
        # The feedback topic's match can lag the server's services (discovery): a goal whose
        # feedback went out before it matched is sent again, as the messages are above.
        for _ in range(5):
            goal_future = cli.send_goal_async(
                goal, feedback_callback=lambda f: feedback.append(f.feedback))
            handle = ros_client.wait_future(goal_future, 20.0)
            assert handle.accepted
            result = ros_client.wait_future(handle.get_result_async(), 20.0)
            seed = seed_of(repr(goal).encode())
            assert result.result == filled(act.Result, seed), name
            if ros_client.spin_until(lambda: bool(feedback), 5.0):
                break
        assert feedback and feedback[0] == filled(act.Feedback, seed + 1), name
    assert peer.alive()
    assert peer.stop() == 0, peer.output()  # SIGINT: a clean shutdown


@pytest.mark.parametrize('kind', ['msg', 'srv', 'action'])
def test_filler_covers_every_field(kind):
    """The filler itself must set non-default values, or the round trip proves nothing."""
    for name in interface_names(kind):
        cls = interface_class(kind, name)
        parts = [cls] if kind == 'msg' else [getattr(cls, p) for p in (
            ('Request', 'Response') if kind == 'srv' else ('Goal', 'Result', 'Feedback'))]
        for part in parts:
            a, b = filled(part, 1), filled(part, 2)
            assert a != b or not part.get_fields_and_field_types(), f'{kind}/{name}'
