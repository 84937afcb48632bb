"""The import graph: packages import only packages on a lower floor (docs/design.md
"Packages"; deploy never imports the campaign), the ROS-free cores never import rclpy or a node
module, and the offline replay (evaluator/offline.py) imports and runs with rclpy and every
message package blocked."""
from __future__ import annotations

import ast
from pathlib import Path
import re
import subprocess
import sys
import textwrap

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / 'ros2_ws' / 'src'
# Modules allowed to import rclpy: the nodes, their rclpy plumbing, the console entry point
# that brings a graph up (deploy), the commander (the node graph and the tasks over it) and the
# lifecycle manager's client (package/module, as the names are common ones).
ROS_MODULES = {'node_runtime.py', 'managed.py', 'peers.py', 'deploy.py'}
ROS_PACKAGE_MODULES = {'latent_policy_commander/graph.py', 'latent_policy_commander/commander.py',
                       'latent_policy_lifecycle/manager_client.py'}
NODE_PLUMBING = ('node_runtime', 'managed', 'peers')
SKIP_PACKAGES = {'latent_policy_msgs'}
# The package floors (docs/design.md "Packages"): a package imports only packages on a lower
# floor, so nothing runs back up and the two orchestrators (campaign, deploy) share the
# commander without depending on each other.
FLOORS = {
    'latent_policy_msgs': 0,
    'latent_policy_common': 1,
    'yumi_sim_bridge': 2, 'generative_models': 2, 'evaluator': 2, 'latent_policy_bringup': 2,
    'latent_policy_lifecycle': 2,
    'em_trainer': 3, 'latent_policy_commander': 3,
    'latent_campaign': 4, 'latent_deploy': 4,
}
# The campaign's orchestration: it runs graphs only through the commander, so it never
# imports rclpy or a message or service package itself (not even inside a function).
CAMPAIGN_CORE = ('jobs.py', 'campaign.py', 'executor.py', 'report.py', 'findings.py',
                 'progress.py', 'manifest.py', 'stages.py', 'profiles.py', 'prediction.py',
                 'replay.py')


def _is_ros_module(path: Path) -> bool:
    return (path.name.endswith('_node.py') or path.name in ROS_MODULES
            or '/'.join(path.parts[-2:]) in ROS_PACKAGE_MODULES)


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f'{node.module}.{a.name}' for a in node.names)
    return names


def _core_modules() -> list[Path]:
    return [p for p in sorted(SRC.glob('*/*/*.py'))
            if p.parts[-3] not in SKIP_PACKAGES and not _is_ros_module(p)]


def test_every_package_has_a_floor():
    packages = {p.parent.name for p in SRC.glob('*/package.xml')}
    assert packages == set(FLOORS), (
        f'packages without a floor: {sorted(packages - set(FLOORS))}; floors of no package: '
        f'{sorted(set(FLOORS) - packages)} (tests/common/test_import_graph.py FLOORS)')


@pytest.mark.parametrize('package', sorted(set(FLOORS) - SKIP_PACKAGES))
def test_packages_import_only_lower_floors(package):
    bad = sorted({f'{p.relative_to(SRC)} imports {m}'
                  for p in sorted((SRC / package / package).glob('*.py'))
                  for m in _imports(p)
                  if m.split('.')[0] in FLOORS and m.split('.')[0] != package
                  and FLOORS[m.split('.')[0]] >= FLOORS[package]})
    assert not bad, bad


def test_deploy_never_depends_on_the_campaign():
    """deploy and the campaign share the commander; deploy imports no campaign module (not
    even inside a function) and does not depend on the package."""
    imports = {m for p in (SRC / 'latent_deploy' / 'latent_deploy').glob('*.py')
               for m in _imports(p)}
    assert 'latent_policy_commander.commander' in imports
    assert not sorted(m for m in imports if m.split('.')[0] == 'latent_campaign')
    depends = re.findall(r'<(?:\w+_)?depend>([^<]+)</', (SRC / 'latent_deploy' /
                                                         'package.xml').read_text())
    assert 'latent_policy_commander' in depends and 'latent_campaign' not in depends


def test_there_are_cores_to_check():
    names = {p.name for p in _core_modules()}
    assert {'em.py', 'pipeline.py', 'training.py', 'simulator.py', 'offline.py',
            'lifecycle.py'} <= names


@pytest.mark.parametrize('path', _core_modules(), ids=lambda p: f'{p.parts[-2]}/{p.name}')
def test_core_never_imports_rclpy_or_a_node(path):
    bad = sorted(m for m in _imports(path)
                 if m.split('.')[0] == 'rclpy' or m.split('.')[-1].endswith('_node')
                 or m.split('.')[-1] in NODE_PLUMBING)
    assert not bad, f'{path.relative_to(ROOT)} imports {bad}'


@pytest.mark.parametrize('name', CAMPAIGN_CORE)
def test_campaign_never_imports_rclpy_or_an_interface_package(name):
    path = SRC / 'latent_campaign' / 'latent_campaign' / name
    bad = sorted(m for m in _imports(path) if m.split('.')[0] == 'rclpy'
                 or m.split('.')[0].endswith('_msgs') or m.split('.')[0] == 'std_srvs')
    assert not bad, f'{path.relative_to(ROOT)} imports {bad}'


BLOCKED_RUN = textwrap.dedent("""
    import sys
    BLOCKED = ('rclpy', 'rosidl_runtime_py', 'latent_policy_msgs', 'sensor_msgs', 'std_msgs',
               'trajectory_msgs', 'geometry_msgs', 'builtin_interfaces', 'lifecycle_msgs')

    class Blocker:
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in BLOCKED:
                raise ImportError('blocked: ' + name)

    sys.meta_path.insert(0, Blocker())
    from evaluator import offline
    sys.exit(offline.main(sys.argv[1:]))
""")


@pytest.mark.graph  # builds the bag with rclpy's serialisation; the replay itself runs ROS-free
def test_offline_replay_runs_without_rclpy(tmp_path):
    import numpy as np
    from rclpy.serialization import serialize_message

    sys.path.insert(0, str(ROOT / 'tests' / 'evaluator'))
    from evaluator_synthetic import disentangled_end_states, execute_disentangled, generate

    from evaluator import metrics as M
    from evaluator.ros_conversions import metrics_msg, record_to_msg
    from latent_policy_common import contracts
    from latent_policy_common.bags import SplitBagWriter

    settings = M.EvaluationSettings(samples_per_intervention=30, resamples=2, interventions=3,
                                    permutations=20, l3_anchors=2, l3_points=60, l3_train=40,
                                    pr_samples=100, generation_batch=128, seed=3)
    lat = contracts.sample_prior(contracts.PRIOR_UNIFORM, 300, 3, np.random.default_rng(0))
    records = []
    res = M.evaluate_model(generate=generate, execute=execute_disentangled,
                           prior=contracts.PRIOR_UNIFORM, latent_dim=3,
                           training_end_states=disentangled_end_states(lat),
                           training_trajectories=generate(lat), settings=settings,
                           on_samples=records.append,
                           metadata={'model_id': 'M1', 'evaluation_id': 'e1'})
    bag = tmp_path / 'bag'
    with SplitBagWriter(bag) as w:
        w.add_topic('/evaluation_samples', 'latent_policy_msgs/msg/EvaluationSamples')
        w.add_topic('/metrics', 'latent_policy_msgs/msg/ModelMetrics')
        t = 1
        for rec in records:
            w.write('/evaluation_samples', t, serialize_message(record_to_msg(rec, 'e1', 'M1',
                                                                              _stamp())))
            t += 1
        w.write('/metrics', t, serialize_message(metrics_msg(res, 'M1', 'infogan', _stamp())))
    out = tmp_path / 'replay.json'
    proc = subprocess.run([sys.executable, '-c', BLOCKED_RUN, str(bag), '--json', str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'blocked' not in proc.stderr
    assert out.is_file() and '"identical": true' in out.read_text()


def _stamp():
    from builtin_interfaces.msg import Time
    return Time(sec=1, nanosec=0)
