"""The far side of the interface round-trip test (tests/graph/test_interfaces.py).

For every latent_policy_msgs interface:
  msg:    subscribes ``echo_in/<Name>`` and republishes each message on ``echo_out/<Name>``;
  srv:    serves ``echo/<Name>``; the response is filled from crc32(repr(request));
  action: serves ``echo/<Name>``; feedback from crc32(repr(goal)) + 1, result from
          crc32(repr(goal)).
(repr, not the CDR bytes: rclpy's serialisation carries uninitialised padding bytes.)
"""
from __future__ import annotations

from pathlib import Path
import sys

import rclpy
from rclpy.action import ActionServer
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from msg_fill import filled, interface_class, interface_names, seed_of  # noqa: E402

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def main() -> None:
    rclpy.init()
    node = rclpy.create_node('echo_peer')
    keep = []
    for name in interface_names('msg'):
        cls = interface_class('msg', name)
        pub = node.create_publisher(cls, f'echo_out/{name}', QOS)
        keep.append(node.create_subscription(cls, f'echo_in/{name}',
                                             lambda m, pub=pub: pub.publish(m), QOS))
        keep.append(pub)
    for name in interface_names('srv'):
        srv = interface_class('srv', name)

        def handle(req, resp, srv=srv):
            return filled(srv.Response, seed_of(repr(req).encode()))
        keep.append(node.create_service(srv, f'echo/{name}', handle))
    for name in interface_names('action'):
        act = interface_class('action', name)

        def execute(goal_handle, act=act):
            seed = seed_of(repr(goal_handle.request).encode())
            goal_handle.publish_feedback(filled(act.Feedback, seed + 1))
            goal_handle.succeed()
            return filled(act.Result, seed)
        keep.append(ActionServer(node, act, f'echo/{name}', execute))
    node.get_logger().info('echo peer ready')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
