"""bag_recorder: records chosen topics of the graph into a crash-safe MCAP bag (rosbags).

Like ``ros2 bag record`` (which is not available from wheels): it discovers the types of the
wanted topics from the graph, subscribes with raw=True (the CDR bytes go to the bag untouched)
and a QoS matching the publishers (reliable when every publisher is reliable, transient-local
when every publisher is), and writes splits every ``split_seconds`` (see bags.py).

Parameters: bag_path and topics (read-only; topic names, relative ones resolved in the node's
namespace; empty = every topic of the namespace); split_seconds (writable, applied at run time,
in [0.1, 3600] s: a value outside, nan or inf is refused by rclpy's range check).
Services: ~/flush (std_srvs/Trigger) closes the current split now; its message is
'<n> messages in <bag>; <topic>=<count> ...' (the counts per topic so far).
"""
from __future__ import annotations

import importlib
import threading

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from latent_policy_common import graph_contract as gc
from latent_policy_common.bags import SplitBagWriter, normalise_type
from latent_policy_common.node_runtime import declare, live_parameters, run_node

# split_seconds: a split per 0.1 s at most (each is a complete MCAP file and a metadata.yaml
# rewrite), one per hour at least.
SPLIT_SECONDS_RANGE = (0.1, 3600.0)
# Topics every graph has that are not worth recording.
IGNORED = ('/rosout', '/parameter_events')


def import_msg_class(msgtype: str):
    pkg, kind, name = normalise_type(msgtype).split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


class BagRecorder(Node):

    def __init__(self):
        super().__init__('bag_recorder')
        self.bag_path = declare(self, 'bag_path', 'bags/graph', 'Bag folder to create',
                                read_only=True)
        topics = declare(self, 'topics', [''], 'Topics to record (empty: all in namespace)',
                         read_only=True)
        self.wanted = {self.resolve_topic_name(t) for t in topics if t}
        split_s = declare(self, 'split_seconds', 2.0,
                          'Close a split (flush to a complete MCAP file) this often (s; '
                          'applied at run time)', float_range=SPLIT_SECONDS_RANGE)
        self.lock = threading.Lock()
        self.writer = SplitBagWriter(self.bag_path)
        self.subs = {}
        self.counts: dict[str, int] = {}
        self.create_timer(0.25, self.discover)
        self.split_timer = self.create_timer(float(split_s), self.flush)
        self.create_service(Trigger, gc.RECORDER_FLUSH, self.on_flush)
        live_parameters(self, {'split_seconds': (None, self.set_split_seconds)})
        self.get_logger().info(f'recording {sorted(self.wanted) or "all topics"} to '
                               f'{self.bag_path}')

    def set_split_seconds(self, seconds: float) -> None:
        """A new split period, from now on (the split being written closes at the new pace)."""
        self.destroy_timer(self.split_timer)
        self.split_timer = self.create_timer(float(seconds), self.flush)

    def discover(self) -> None:
        ns = self.get_namespace().rstrip('/') + '/'
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in IGNORED or len(types) != 1:
                continue
            if self.wanted and topic not in self.wanted:
                continue
            if not self.wanted and not topic.startswith(ns):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            self.subscribe(topic, types[0], infos)

    def subscribe(self, topic: str, msgtype: str, infos) -> None:
        try:
            cls = import_msg_class(msgtype)
            self.writer.add_topic(topic, msgtype)
        except (ImportError, AttributeError, ValueError) as e:
            self.get_logger().error(f'cannot record {topic} ({msgtype}): {e}')
            self.subs[topic] = None
            return
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                      for i in infos)
        known = gc.topic(topic)  # the contract's queue depth where it names the topic
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=max(gc.RECORDER_DEPTH, known.qos.depth if known else 0),
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))
        self.subs[topic] = self.create_subscription(
            cls, topic,
            lambda data, topic=topic: self.on_message(topic, data),  # type: ignore[misc]
            qos, raw=True)
        self.get_logger().info(f'recording {topic} [{msgtype}] '
                               f'{"reliable" if reliable else "best effort"}')

    def on_message(self, topic: str, data: bytes) -> None:
        with self.lock:
            self.writer.write(topic, self.get_clock().now().nanoseconds, data)
            self.counts[topic] = self.counts.get(topic, 0) + 1

    def flush(self) -> None:
        with self.lock:
            self.writer.flush()

    def on_flush(self, request, response):
        self.flush()
        response.success = True
        with self.lock:
            counts = ' '.join(f'{t}={n}' for t, n in sorted(self.counts.items()))
        response.message = f'{self.writer.message_count} messages in {self.bag_path}; {counts}'
        return response

    def close(self) -> None:
        self.flush()
        self.get_logger().info(f'closed {self.bag_path}: {self.writer.message_count} messages, '
                               f'{self.writer.bytes_written / 1e6:.1f} MB')


def main(args=None) -> None:
    run_node(BagRecorder, args=args)


if __name__ == '__main__':
    main()
