"""Every DDS receive socket of every node type is on 127.0.0.1.

The UDP sockets of a process are its ``socket:[inode]`` file descriptors (/proc/<pid>/fd)
looked up in /proc/<pid>/net/udp and udp6.  Receive sockets are the ones bound to the RTPS
ports of the domain (RTPS 2.x section 9.6.1.1: 7400 + 250 domain + {0, 1, 10 + 2p, 11 + 2p});
they must all be bound to 127.0.0.1.  Any other socket bound off loopback must be an ephemeral
send socket (kernel ip_local_port_range): rmw_fastrtps adds one when
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (see config/fastdds_localhost.xml for the evidence);
the test prints the whole inventory.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import socket
import struct
import time

PORT_BASE, DOMAIN_GAIN = 7400, 250


def udp_sockets(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of every UDP socket the process holds."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            m = re.fullmatch(r'socket:\[(\d+)\]', os.readlink(f'/proc/{pid}/fd/{fd}'))
        except OSError:
            continue
        if m:
            inodes.add(m.group(1))
    out = []
    for table in ('udp', 'udp6'):
        for line in Path(f'/proc/{pid}/net/{table}').read_text().splitlines()[1:]:
            f = line.split()
            if f[9] not in inodes:
                continue
            ip, port = f[1].split(':')
            # udp: little-endian IPv4 hex; udp6 is kept as the kernel's hex (never loopback-v4)
            addr = socket.inet_ntoa(struct.pack('<I', int(ip, 16))) if table == 'udp' else ip
            out.append((addr, int(port, 16)))
    return out


def test_dds_receive_sockets_are_on_loopback_only(launch, ros_domain_id, tiny_models, tmp_path):
    procs = {
        'yumi_sim': launch('yumi_sim_bridge', 'yumi_sim', namespace='/net'),
        'trajectory_generator': launch('generative_models', 'trajectory_generator',
                                       params={'models_dir': str(tiny_models)},
                                       namespace='/net'),
        'evaluator': launch('evaluator', 'evaluator', namespace='/net'),
        'em_trainer': launch('em_trainer', 'em_trainer', namespace='/net'),
        'bag_recorder': launch('latent_campaign', 'bag_recorder',
                               params={'bag_path': str(tmp_path / 'bag'),
                                       'topics': '[joint_states]'}, namespace='/net'),
    }
    lo, hi = (int(v) for v in Path('/proc/sys/net/ipv4/ip_local_port_range').read_text().split())
    rtps = range(PORT_BASE + DOMAIN_GAIN * ros_domain_id,
                 PORT_BASE + DOMAIN_GAIN * (ros_domain_id + 1))
    problems = []
    for name, proc in procs.items():
        end = time.monotonic() + 180.0  # a node may take long to come up on a loaded machine
        while time.monotonic() < end and not any(p in rtps for _, p in udp_sockets(proc.pid)):
            assert proc.alive(), proc.output()[-2000:]
            time.sleep(1.0)
        time.sleep(2.0)  # its send sockets follow the participant
        socks = udp_sockets(proc.pid)
        print(f'UDP {name} (pid {proc.pid}): {sorted(socks)}')
        assert any(port in rtps for _, port in socks), f'{name}: no RTPS receive socket'
        for addr, port in socks:
            if addr == '127.0.0.1':
                continue
            if port in rtps:
                problems.append(f'{name}: receive socket {addr}:{port} is off loopback')
            elif not lo <= port <= hi:
                problems.append(f'{name}: socket {addr}:{port} off loopback on a fixed port')
    assert not problems, problems
