"""Shared pytest fixtures: real node processes from the installed executables, and an rclpy
client in the test process, each test on its own ROS_DOMAIN_ID.

Nodes are started exactly as ``ros2 run <pkg> <exe>`` would start them:
``ros2_ws/install/<pkg>/lib/<pkg>/<exe> --ros-args ...``.  They are stopped by PID (SIGINT, then
SIGKILL) and FastDDS shared-memory leftovers are cleaned after a hard kill.
"""
from __future__ import annotations

import itertools
import os
from pathlib import Path
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from latent_policy_common.dds import discovery_range  # noqa: E402
from lp_testing import NodeProcess, RosClient, built_once, claim_domain_for_test  # noqa: E402,E501

# Never let any process of the suite send traffic beyond loopback: SYSTEM_DEFAULT with the
# project's loopback-only FastDDS profile, LOCALHOST without it (latent_policy_common.dds).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range()
# No test's campaign writes the user's rates file (latent_campaign.progress.rates_file): the
# suite's tiny campaigns, measured while two workers share the machine, would project the
# user's next real campaign.  One file per run, shared by the workers; a test that checks the
# file sets its own.
if 'LP_RATES_FILE' not in os.environ:
    os.environ['LP_RATES_FILE'] = str(Path(os.environ.get('TMPDIR', '/tmp')) / (
        f'lp-test-rates-{os.environ.get("PYTEST_XDIST_TESTRUNUID", os.getpid())}.json'))

# A test that uses one of these fixtures starts node processes or an rclpy client: marked
# `graph`, so `pytest -m "not graph"` is the ROS-free part of the suite.  Tests that need ROS
# without these fixtures carry an explicit @pytest.mark.graph.
GRAPH_FIXTURES = frozenset({'launch', 'ros_client', 'node_env', 'ros_domain_id'})
# LP_BLOCK_ROS=1 (with -m "not graph") proves that run ROS-free: importing rclpy fails.
ROS_MODULES = ('rclpy', 'rosidl_runtime_py', 'latent_policy_msgs', 'sensor_msgs', 'std_msgs',
               'std_srvs', 'trajectory_msgs', 'geometry_msgs', 'diagnostic_msgs', 'lifecycle_msgs',
               'builtin_interfaces', 'action_msgs')


class _RosBlocker:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ROS_MODULES:
            raise ImportError(f'{name} blocked (LP_BLOCK_ROS=1: a ROS-free run)')
        return None


if os.environ.get('LP_BLOCK_ROS') == '1':
    sys.meta_path.insert(0, _RosBlocker())


# The tests that start from the session's reference campaign (tests/latent_campaign/conftest.py)
# share one xdist group: under `--dist loadgroup` (scripts/test.sh) they run one after the other
# on one worker, which builds the reference once, while the other worker runs the rest of the
# suite; two tiny campaigns at once on the 2 cores would only slow each other (docs/testing.md).
REFERENCE_GROUP = 'reference_campaign'


@pytest.hookimpl(tryfirst=True)  # before xdist reads the xdist_group marks
def pytest_collection_modifyitems(config, items):
    for item in items:
        names = getattr(item, 'fixturenames', ())
        if GRAPH_FIXTURES.intersection(names):
            item.add_marker(pytest.mark.graph)
        if 'reference_tiny' in names:
            item.add_marker(pytest.mark.xdist_group(REFERENCE_GROUP))


_counter = itertools.count()


@pytest.fixture
def ros_domain_id():
    """A ROS_DOMAIN_ID no other test (of this run or a concurrent one) uses."""
    claim = claim_domain_for_test(next(_counter))
    yield claim.domain_id
    claim.release()


@pytest.fixture
def node_env(ros_domain_id, tmp_path):
    """Environment for child node processes (inherits scripts/env.sh's settings)."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range(env)
    env['PYTHONUNBUFFERED'] = '1'
    # The ros-wheels bootstrapper's guard must not leak into children (notes: ros2-from-wheels).
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    return env


@pytest.fixture
def launch(node_env, tmp_path):
    """Factory: ``launch(pkg, exe, params={...}, args=[...])`` -> running NodeProcess."""
    procs: list[NodeProcess] = []

    def _launch(package: str, executable: str, params: dict | None = None,
                args: list[str] | None = None, name: str | None = None,
                env: dict | None = None, command: list[str] | None = None,
                namespace: str | None = None) -> NodeProcess:
        proc = NodeProcess(package, executable, params=params, args=args, command=command,
                           namespace=namespace,
                           env={**node_env, **(env or {})},
                           log_path=tmp_path / f'{name or executable}-{len(procs)}.log')
        procs.append(proc)
        proc.start()
        return proc

    yield _launch
    for p in reversed(procs):
        p.stop()


@pytest.fixture
def ros_client(ros_domain_id):
    """An rclpy context + node in the test process on the test's domain."""
    client = RosClient(ros_domain_id)
    yield client
    client.close()


@pytest.fixture(scope='session')
def demo_dataset(tmp_path_factory):
    """A small real demonstration data set (yumi_sim_bridge planner), built once per run."""
    from latent_policy_common.dataset import save_dataset
    from yumi_sim_bridge.demonstrations import build_dataset

    def build(folder: Path) -> None:
        save_dataset(folder / 'dataset', build_dataset(400, seed=0))

    return built_once(tmp_path_factory, 'data', build)[0] / 'dataset'


@pytest.fixture(scope='session')
def tiny_models(demo_dataset, tmp_path_factory):
    """A models/ folder with one briefly trained beta-VAE and InfoGAN (N_alpha = 2)."""
    from generative_models.grid import get_spec, profile_config
    from generative_models.training import train

    def build(models: Path) -> None:
        for model_id in ('VAE1', 'GAN1'):
            spec = get_spec(model_id)
            cfg = profile_config('quick', spec.family).replace(epochs=4)
            train(spec, demo_dataset, models / model_id, config=cfg, seed=0, device='cpu',
                  threads=1)

    return built_once(tmp_path_factory, 'models', build)[0]


@pytest.fixture(scope='module')
def one_torch_thread_module():
    """torch at one thread for a module's tests: the 2 shared cores stall when oversubscribed,
    and one thread keeps float results independent of the machine's core count."""
    import torch
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
