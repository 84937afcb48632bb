"""Every inet socket of every process of a graph is bound to loopback, and the graph still works.

The sockets of a process are its ``socket:[inode]`` file descriptors (/proc/<pid>/fd) looked up
in /proc/<pid>/net/{udp,udp6,tcp,tcp6}; the bound local address of each must be 127.x or ::1
(0.0.0.0 and :: count as off loopback).  A socket bound to 127.0.0.1 cannot send to a
non-loopback address (the kernel refuses that source address off the loopback interface), so
this also means no datagram leaves loopback.  The graph's processes are the node processes and
this test process (its rclpy client), and they must still discover each other and exchange
topics, services with large requests and responses, and an action.

Under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps adds a UDPv4 transport of its own
whose send sockets are bound to 0.0.0.0 and to the host's address; the project runs under
SYSTEM_DEFAULT with its loopback-only profile (latent_policy_common/dds.py,
config/fastdds_localhost.xml).
"""
from __future__ import annotations

import ipaddress
import os
from pathlib import Path
import re
import struct
import subprocess

import numpy as np
import pytest

from latent_policy_common import dds

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / 'config' / 'fastdds_localhost.xml'
PORT_BASE, DOMAIN_GAIN = 7400, 250  # RTPS 2.x section 9.6.1.1


def _address(table: str, hexaddr: str) -> tuple[str, int]:
    ip, port = hexaddr.split(':')
    raw = bytes.fromhex(ip)
    # the kernel prints the address as 32-bit words in host (little-endian) order
    raw = b''.join(struct.pack('>I', struct.unpack('<I', raw[i:i + 4])[0])
                   for i in range(0, len(raw), 4))
    addr = ipaddress.ip_address(raw)
    return str(addr), int(port, 16)


def inet_sockets(pid: int) -> list[tuple[str, str, int]]:
    """(protocol, bound local address, port) of every inet socket the process holds."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            m = re.fullmatch(r'socket:\[(\d+)\]', os.readlink(f'/proc/{pid}/fd/{fd}'))
        except OSError:
            continue
        if m:
            inodes.add(m.group(1))
    out = []
    for table in ('udp', 'udp6', 'tcp', 'tcp6'):
        for line in Path(f'/proc/{pid}/net/{table}').read_text().splitlines()[1:]:
            f = line.split()
            if f[9] in inodes:
                out.append((table, *_address(table, f[1])))
    return sorted(out)


def is_loopback(address: str) -> bool:
    addr = ipaddress.ip_address(address)
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        addr = addr.ipv4_mapped
    return addr.is_loopback


def test_inet_socket_table_parsing():
    assert _address('udp', '0100007F:1CE8') == ('127.0.0.1', 7400)
    assert _address('udp', '020200C0:0050') == ('192.0.2.2', 80)
    assert _address('udp6', '00000000000000000000000001000000:1CE8') == ('::1', 7400)
    mapped, port = _address('tcp6', '0000000000000000FFFF00000100007F:0016')
    assert ipaddress.ip_address(mapped) == ipaddress.ip_address('::ffff:127.0.0.1') and port == 22
    assert is_loopback('127.0.0.1') and is_loopback('::1') and is_loopback(mapped)
    assert not any(map(is_loopback, ('0.0.0.0', '::', '192.0.2.2', 'fd00::2')))


def test_discovery_range_needs_the_loopback_profile(tmp_path):
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp', dds.PROFILE_ENV: str(PROFILE)}
    assert dds.loopback_profile_problems(PROFILE) == []
    assert dds.discovery_range(env) == 'SYSTEM_DEFAULT'
    # scripts/env.sh makes the same choice
    out = subprocess.run(['bash', '-c', 'source scripts/env.sh; echo '
                          '"$ROS_AUTOMATIC_DISCOVERY_RANGE $FASTRTPS_DEFAULT_PROFILES_FILE"'],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    assert out == ['SYSTEM_DEFAULT', str(PROFILE)]

    text = PROFILE.read_text()
    mutants = {
        'no allowlist': re.sub(r'<interfaceWhiteList>.*?</interfaceWhiteList>', '', text,
                               flags=re.S),
        'allowlist off loopback': text.replace('<address>127.0.0.1</address>\n      </inter',
                                               '<address>192.0.2.2</address>\n      </inter'),
        'builtin transports': text.replace('<useBuiltinTransports>false',
                                           '<useBuiltinTransports>true'),
        'no initial peers': re.sub(r'<initialPeersList>.*?</initialPeersList>', '', text,
                                   flags=re.S),
        'multicast discovery': text.replace(
            '</metatrafficUnicastLocatorList>', '</metatrafficUnicastLocatorList>'
            '<metatrafficMulticastLocatorList><locator><udpv4><address>239.255.0.1</address>'
            '</udpv4></locator></metatrafficMulticastLocatorList>'),
        'not xml': text[:200],
    }
    for name, mutant in mutants.items():
        assert mutant != text, name
        path = tmp_path / f'{name}.xml'
        path.write_text(mutant)
        assert dds.loopback_profile_problems(path), name
        assert dds.discovery_range({**env, dds.PROFILE_ENV: str(path)}) == 'LOCALHOST', name
    assert dds.discovery_range({**env, dds.PROFILE_ENV: str(tmp_path / 'missing.xml')}) == \
        'LOCALHOST'
    assert dds.discovery_range({'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}) == 'LOCALHOST'
    assert dds.discovery_range({**env, 'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}) == \
        'LOCALHOST'


@pytest.mark.graph
def test_a_node_never_starts_with_fast_dds_defaults(monkeypatch, tmp_path):
    """run_node re-derives the range from the environment the node really has: SYSTEM_DEFAULT
    without the loopback profile (or no range at all: Jazzy's default is SUBNET) becomes
    LOCALHOST before rclpy.init; an explicit choice of the user is kept."""
    from latent_policy_common import node_runtime
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    cases = [('SYSTEM_DEFAULT', None, 'LOCALHOST'), ('', None, 'LOCALHOST'),
             ('SYSTEM_DEFAULT', str(PROFILE), 'SYSTEM_DEFAULT'),
             ('', str(PROFILE), 'SYSTEM_DEFAULT'),
             ('SYSTEM_DEFAULT', str(tmp_path / 'missing.xml'), 'LOCALHOST'),
             ('SUBNET', None, 'SUBNET'), ('LOCALHOST', str(PROFILE), 'LOCALHOST')]
    for requested, profile, want in cases:
        for name, value in (('ROS_AUTOMATIC_DISCOVERY_RANGE', requested),
                            (dds.PROFILE_ENV, profile)):
            if value:
                monkeypatch.setenv(name, value)
            else:
                monkeypatch.delenv(name, raising=False)
        node_runtime.host_only_discovery()
        assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == want, (requested, profile)


def test_every_socket_of_the_graph_is_on_loopback_and_the_graph_works(
        launch, ros_client, node_env, ros_domain_id, tiny_models, tmp_path):
    from rclpy.action import ActionClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from latent_policy_common import conversions as cv
    from latent_policy_msgs.action import TrainPolicy
    from latent_policy_msgs.msg import Episode
    from latent_policy_msgs.srv import ExecuteTrajectories, ResetScene
    assert node_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT', \
        'run under scripts/env.sh (the loopback-only FastDDS profile)'
    procs = {
        'yumi_sim': launch('yumi_sim_bridge', 'yumi_sim', params={'motion_realtime': False},
                           namespace='/net'),
        'trajectory_generator': launch('generative_models', 'trajectory_generator',
                                       params={'models_dir': str(tiny_models)},
                                       namespace='/net'),
        'evaluator': launch('evaluator', 'evaluator', namespace='/net'),
        'em_trainer': launch('em_trainer', 'em_trainer', namespace='/net'),
        'bag_recorder': launch('latent_policy_commander', 'bag_recorder',
                               params={'bag_path': str(tmp_path / 'bag'),
                                       'topics': '[joint_states]'}, namespace='/net'),
    }
    node = ros_client.node
    reset = node.create_client(ResetScene, '/net/reset_scene')
    execute = node.create_client(ExecuteTrajectories, '/net/execute_trajectories')
    for c in (reset, execute):
        ros_client.wait_for_service(c, 180.0, proc=procs['yumi_sim'])

    # a service with a large response (a 640x480 rgb8 image: 921,600 bytes) ...
    resp = ros_client.call(reset, ResetScene.Request(seed=3, image_width=640, image_height=480))
    assert resp.status == ResetScene.Response.STATUS_OK, resp.message
    assert len(resp.image.data) == 640 * 480 * 3 and cv.msg_to_image(resp.image).std() > 5
    # ... and one with a large request (500 trajectories: 1.1 MB of float32)
    n = 500
    req = ExecuteTrajectories.Request(
        num_trajectories=n, num_joints=7, num_steps=79,
        trajectories=cv.to_float32_list(np.zeros((n, 7, 79), np.float32)))
    resp = ros_client.call(execute, req, timeout=120.0)
    assert resp.status == ExecuteTrajectories.Response.STATUS_OK, resp.message
    assert len(resp.rewards) == n

    # an action through the graph (em_trainer -> generator and simulator), its episodes topic
    episodes: list = []
    node.create_subscription(Episode, '/net/episodes', episodes.append,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    train = ActionClient(node, TrainPolicy, '/net/train_policy')
    assert train.wait_for_server(timeout_sec=180.0), procs['em_trainer'].output()[-2000:]
    feedback: list = []
    handle = ros_client.wait_future(train.send_goal_async(
        TrainPolicy.Goal(method='latent', model_id='VAE1', seed=2, iterations=2, batch_size=4,
                         reward_target=0.05, output_dir=str(tmp_path / 'run')),
        feedback_callback=feedback.append), 60.0)
    assert handle.accepted
    result = ros_client.wait_future(handle.get_result_async(), 300.0).result
    assert result.status == TrainPolicy.Result.STATUS_OK, result.message
    assert list(result.episodes) == [4, 8] and len(feedback) == 2
    assert ros_client.spin_until(lambda: len(episodes) >= 8, 20.0), len(episodes)

    rtps = range(PORT_BASE + DOMAIN_GAIN * ros_domain_id,
                 PORT_BASE + DOMAIN_GAIN * (ros_domain_id + 1))
    pids = {name: proc.pid for name, proc in procs.items()} | {'test client': os.getpid()}
    problems = []
    for name, pid in pids.items():
        socks = inet_sockets(pid)
        print(f'{name} (pid {pid}): ' + ', '.join(f'{t} {a}:{p}' for t, a, p in socks))
        if not any(t == 'udp' and p in rtps for t, _, p in socks):
            problems.append(f'{name}: no RTPS receive socket of domain {ros_domain_id}')
        problems += [f'{name}: {t} socket bound to {a}:{p}'
                     for t, a, p in socks if not is_loopback(a)]
    for name, proc in procs.items():
        assert proc.alive(), f'{name} exited:\n{proc.output()[-2000:]}'
    assert not problems, problems
