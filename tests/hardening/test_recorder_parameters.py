"""bag_recorder: ``split_seconds`` set at run time is applied (splits close
at the new pace), a value outside its range (nan, inf, 0, negative) is refused, and the
read-only parameters stay read-only."""
from __future__ import annotations

import math
import time

from hardening_tools import STARTUP, set_parameter
import yaml


def _closed_splits(bag) -> int:
    meta = bag / 'metadata.yaml'
    if not meta.is_file():
        return 0
    return len(yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']['files'])


def test_item5_split_seconds_is_live_and_ranged(launch, ros_client, tmp_path):
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    bag = tmp_path / 'bag'
    rec = launch('latent_policy_commander', 'bag_recorder',
                 params={'bag_path': str(bag), 'topics': ['/h25b/chatter']}, namespace='/h25b')
    flush = ros_client.node.create_client(Trigger, '/h25b/bag_recorder/flush')
    ros_client.wait_for_service(flush, STARTUP, rec)
    for bad in (math.nan, math.inf, -1.0, 0.0, 0.01, 1e6):
        r = set_parameter(ros_client, '/h25b/bag_recorder', 'split_seconds', bad)
        assert not r.successful, bad
    for name, value in (('bag_path', str(tmp_path / 'elsewhere')), ('topics', ['/x'])):
        assert not set_parameter(ros_client, '/h25b/bag_recorder', name, value).successful
    pub = ros_client.node.create_publisher(String, '/h25b/chatter', 10)
    # wait until the recorder records the topic (its flush message counts it)
    assert ros_client.spin_until(lambda: pub.get_subscription_count() > 0, 30.0)
    r = set_parameter(ros_client, '/h25b/bag_recorder', 'split_seconds', 0.25)
    assert r.successful, r.reason
    before = _closed_splits(bag)
    t0 = time.monotonic()
    i = 0
    while time.monotonic() - t0 < 3.0:  # a message every 20 ms for 3 s
        pub.publish(String(data=f'm{i}'))
        i += 1
        ros_client.spin_until(lambda: False, 0.02)
    ros_client.spin_until(lambda: False, 0.5)
    made = _closed_splits(bag) - before
    print(f'{made} splits closed in 3.5 s at split_seconds 0.25 ({i} messages)')
    # 14 at 0.25 s; the default 2 s would give 1 or 2 (a loaded machine delays some timers)
    assert made >= 6, made
    assert rec.stop() == 0, rec.output()
    assert 'parameter split_seconds = 0.25 applied' in rec.output()
