"""Helpers of the hardening suite: process memory, goal runs, hostile inputs."""
from __future__ import annotations

from pathlib import Path
import shutil
import time

from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st

# Bounded example counts: the whole fuzz suite stays under about two minutes.  No shrinking:
# against live processes a failing example is reported as drawn (shrinking a hang would retry
# it for minutes).
FUZZ = settings(deadline=None, database=None, derandomize=True, print_blob=False,
                suppress_health_check=list(HealthCheck),
                phases=[Phase.explicit, Phase.generate])

# Seconds a node may take to come up: generous, the 2-core machine is shared with long runs.
STARTUP = 180.0

# Strings a hostile peer sends where a model id, a path or a measure name is expected.
HOSTILE_STRINGS = st.one_of(
    st.sampled_from(['', '.', '..', '/', '/etc/passwd', '../VAE1', './././VAE1', 'VAE1/',
                     'VAE1/../GAN1', '~', '$HOME', '*', 'VAE1\n', ' VAE1', 'x' * 300,
                     '/'.join(['a' * 200] * 30), 'é' * 200, '%s%n', '\\\\', 'con:']),
    st.text(max_size=40))

# Numbers: non-finite, extreme, subnormal, negative zero and ordinary.
FLOATS = st.one_of(st.sampled_from([float('nan'), float('inf'), -float('inf'), 3.4e38, -3.4e38,
                                    1e308, 1e-320, -0.0, 0.0]),
                   st.floats(allow_nan=True, allow_infinity=True, width=32))
UINT32 = st.one_of(st.sampled_from([0, 1, 2, 3, 4294967295, 2 ** 31, 65536]),
                   st.integers(0, 4294967295))


def rss_mb(pid: int) -> float:
    """Resident memory of a process (MB), from /proc/<pid>/status."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f'no VmRSS for pid {pid}')


def copy_models(src: Path, dst: Path) -> Path:
    """A writable copy of a models folder (tests poison it)."""
    shutil.copytree(src, dst)
    return dst


def send_until_answered(ros_client, client, goal, timeout: float = STARTUP):
    """The goal handle of a server that was just restarted after a kill -9.  The dead
    server's discovery entry lingers for its lease, so wait_for_server succeeds at once and a
    goal sent before the new server is matched is lost: resend until one is answered."""
    end = time.monotonic() + timeout
    while True:
        fut = client.send_goal_async(goal)
        if ros_client.spin_until(fut.done, 5.0):
            return fut.result()
        assert time.monotonic() < end, f'no goal answered in {timeout} s'


def run_goal(ros_client, client, goal, timeout: float = 60.0, cancel_after_s: float | None = None,
             restarted: bool = False):
    """(result, seconds from sending to result, seconds from cancel to result or None).
    ``restarted``: the server was just restarted (see ``send_until_answered``)."""
    t0 = time.monotonic()
    handle = (send_until_answered(ros_client, client, goal) if restarted else
              ros_client.wait_future(client.send_goal_async(goal), 30.0))
    assert handle.accepted
    cancel_dt = None
    fut = handle.get_result_async()
    if cancel_after_s is not None:
        ros_client.spin_until(fut.done, cancel_after_s)
        if not fut.done():
            t_cancel = time.monotonic()
            handle.cancel_goal_async()
            res = ros_client.wait_future(fut, timeout).result
            cancel_dt = time.monotonic() - t_cancel
            return res, time.monotonic() - t0, cancel_dt
    res = ros_client.wait_future(fut, timeout).result
    return res, time.monotonic() - t0, cancel_dt


def set_parameter(ros_client, node_name, name, value):
    """SetParameters on a node process; returns its SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    cl = ros_client.node.create_client(SetParameters, f'{node_name}/set_parameters')
    ros_client.wait_for_service(cl, 30.0)
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return ros_client.call(cl, req).results[0]
