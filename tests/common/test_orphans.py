"""No node outlives the process that started it, even when that process dies while the node is
still starting up (a SIGINT from the parent-death signal in a node's first seconds could leave
it waiting forever; node_runtime's orphan watchdog ends it)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# Starts node processes (graph); node_runtime imports rclpy, so a ROS-free run skips this module.
pytestmark = pytest.mark.graph
ORPHAN_GRACE_S = pytest.importorskip('latent_policy_common.node_runtime',
                                     exc_type=ImportError).ORPHAN_GRACE_S

PARENT = textwrap.dedent("""
    import sys, time
    from latent_policy_commander.processes import NodeProcess
    p = NodeProcess('yumi_sim_bridge', 'yumi_sim', log_path=sys.argv[1]).start()
    print(p.pid, flush=True)
    time.sleep(600)
""")


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split()[2] != 'Z'
    except FileNotFoundError:
        return False


@pytest.mark.parametrize('delay', [1.0, 3.0])  # importing; building the scene / rclpy init
def test_node_killed_parent_mid_startup_leaves_no_orphan(tmp_path, node_env, delay):
    parent = subprocess.Popen([sys.executable, '-c', PARENT, str(tmp_path / 'sim.log')],
                              env=node_env, stdout=subprocess.PIPE, text=True)
    pid = int(parent.stdout.readline())
    time.sleep(delay)
    parent.send_signal(signal.SIGKILL)
    parent.wait(10)
    deadline = time.monotonic() + ORPHAN_GRACE_S + 20
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.5)
    alive = _alive(pid)
    if alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, (tmp_path / 'sim.log').read_text()[-2000:]
