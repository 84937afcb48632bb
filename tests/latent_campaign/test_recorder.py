"""bag_recorder records real DDS traffic into MCAP bags that rosbags and the independent
mcap + mcap-ros2-support reader both decode; a killed recorder leaves a bag that opens."""
from __future__ import annotations

import time

import numpy as np

from latent_policy_common import conversions as cv
from latent_policy_common.bags import bag_summary, read_bag


def _publish_some(ros_client, n_joint=20, n_ep=5):
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    from latent_policy_msgs.msg import Episode
    node = ros_client.node
    js_pub = node.create_publisher(JointState, '/rec/joint_states', qos_profile_sensor_data)
    ep_pub = node.create_publisher(Episode, '/rec/episodes',
                                   QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    assert ros_client.spin_until(lambda: js_pub.get_subscription_count() > 0 and
                                 ep_pub.get_subscription_count() > 0, 20.0), 'no recorder'
    time.sleep(0.3)
    for i in range(n_joint):
        js_pub.publish(cv.joint_state_msg(np.full(7, i * 0.1)))
        ros_client.spin_until(lambda: False, 0.01)
    for i in range(n_ep):
        ep = Episode(iteration=1, index=i, reward=i / 10)
        ep.trajectory = cv.tensor_to_msg(np.full((7, 79), i, np.float32))
        ep_pub.publish(ep)
    ros_client.spin_until(lambda: False, 0.5)


def test_records_and_decodes_with_two_readers(launch, ros_client, tmp_path):
    bag = tmp_path / 'bag'
    rec = launch('latent_policy_commander', 'bag_recorder',
                 params={'bag_path': str(bag), 'split_seconds': 1.0},
                 namespace='/rec')
    _publish_some(ros_client)
    assert rec.stop() == 0, rec.output()
    summary = bag_summary(bag)
    assert summary['topics']['/rec/episodes']['count'] == 5
    assert summary['topics']['/rec/joint_states']['count'] >= 15  # best effort on loopback
    eps = [m.msg for m in read_bag(bag, ['/rec/episodes'])]
    assert [e.index for e in eps] == list(range(5))
    assert np.array_equal(eps[3].trajectory.data.reshape(7, 79), np.full((7, 79), 3.0))
    # The independent reader: mcap + mcap-ros2-support, file by file.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    rewards = []
    for f in sorted(bag.glob('*.mcap')):
        with open(f, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _schema, channel, _m, decoded in reader.iter_decoded_messages():
                if channel.topic == '/rec/episodes':
                    rewards.append(decoded.reward)
    assert sorted(rewards) == [i / 10 for i in range(5)]


def test_killed_recorder_leaves_an_openable_bag(launch, ros_client, tmp_path):
    bag = tmp_path / 'bag'
    rec = launch('latent_policy_commander', 'bag_recorder',
                 params={'bag_path': str(bag), 'split_seconds': 0.5},
                 namespace='/rec')
    _publish_some(ros_client, n_joint=5, n_ep=5)
    time.sleep(1.5)  # > split_seconds: the episodes are in a closed split
    rec.kill()
    eps = [m.msg for m in read_bag(bag, ['/rec/episodes'])]
    assert [e.index for e in eps] == list(range(5))
