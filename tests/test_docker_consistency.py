"""docker/ stays consistent with the workspace (the image itself is not built in CI: no engine).

- the Dockerfile builds the whole ros2_ws/src with colcon on the official ros:jazzy image and
  resolves system dependencies with rosdep from the package.xml files;
- every pip pin of the image is the project's pin (requirements.txt);
- every compose service runs `ros2 run <pkg> <exe>` for an executable the package declares, and
  the graph's four nodes each have a service;
- the node services are the ones generated from the node table (latent_policy_bringup.graphs:
  every node, its installed parameter file; `python -m latent_policy_bringup.compose
  docker/compose.yaml` rewrites them);
- the Dask services (the campaign's jobs, README "Running on a cluster") run the pinned `dask`
  CLI on loopback: a scheduler, a scalable worker that shares the domain-id locks and the
  campaign folder, and a campaign on it.
"""
from __future__ import annotations

import ast
from pathlib import Path
import re

import yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros2_ws' / 'src'


def console_scripts(pkg: str) -> set[str]:
    tree = ast.parse((SRC / pkg / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == 'console_scripts':
                    return {ast.literal_eval(e).split('=')[0].strip() for e in v.elts}
    return set()


def pins(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split('#')[0].strip()
        if line:
            name, _, version = line.partition('==')
            out[re.sub(r'\[.*\]', '', name).lower()] = version
    return out


def test_dockerfile_builds_the_workspace_on_ros_jazzy():
    text = (ROOT / 'docker' / 'Dockerfile').read_text()
    assert re.search(r'^FROM ros:jazzy', text, re.M)
    assert 'COPY ros2_ws/src ros2_ws/src' in text
    assert 'rosdep install --from-paths ros2_ws/src' in text
    assert 'colcon build' in text
    # loopback only (latent_policy_common/dds.py): SYSTEM_DEFAULT once the project's profile is in
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in text  # while building
    profile = text.index('FASTRTPS_DEFAULT_PROFILES_FILE='
                         '/opt/latent_policy/config/fastdds_localhost.xml')
    assert text.index('COPY config config') < profile < text.index(
        'ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT')
    entry = (ROOT / 'docker' / 'entrypoint.sh').read_text()
    assert 'python3 -m latent_policy_common.dds' in entry
    for pkg in ('latent_policy_msgs', 'latent_policy_common', 'yumi_sim_bridge',
                'generative_models', 'em_trainer', 'evaluator', 'latent_policy_commander',
                'latent_campaign', 'latent_deploy', 'latent_policy_bringup'):
        assert (SRC / pkg / 'package.xml').is_file(), pkg


def test_docker_pip_pins_match_the_project():
    project = pins(ROOT / 'requirements.txt')
    docker = pins(ROOT / 'docker' / 'requirements-docker.txt')
    assert docker, 'requirements-docker.txt is empty'
    for name, version in docker.items():
        assert name in project, f'{name} is pinned for docker but not in requirements.txt'
        assert version == project[name], f'{name}: docker {version} != project {project[name]}'
    # Python dependencies that rosdep is told to skip must come from pip instead.
    skipped = re.findall(r'--skip-keys "([^"]+)"',
                         (ROOT / 'docker' / 'Dockerfile').read_text())
    for key in ' '.join(skipped).split():
        assert key.removeprefix('python3-') in docker, f'{key} skipped but not pip-installed'


def test_compose_services_name_existing_executables():
    compose = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    services = compose['services']
    seen = set()
    for name, svc in services.items():
        cmd = svc['command']
        if cmd[0] == 'dask':
            continue  # test_compose_dask_cluster
        assert cmd[:2] == ['ros2', 'run'], name
        pkg, exe = cmd[2], cmd[3]
        assert exe in console_scripts(pkg), f'{name}: {pkg} has no executable {exe}'
        assert svc.get('network_mode') == 'host', name
        seen.add(exe)
    assert {'yumi_sim', 'trajectory_generator', 'evaluator', 'em_trainer',
            'visuomotor_policy', 'deploy'} <= seen


def test_compose_node_services_are_generated_from_the_table():
    from latent_policy_bringup import compose as gen
    from latent_policy_bringup.graphs import COMPOSE_NAMESPACE, NODES
    text = (ROOT / 'docker' / 'compose.yaml').read_text()
    assert gen.render(text) == text, ('docker/compose.yaml is stale: run python -m '
                                      'latent_policy_bringup.compose docker/compose.yaml')
    services = yaml.safe_load(text)['services']
    workdir = re.search(r'^WORKDIR (\S+)', (ROOT / 'docker' / 'Dockerfile').read_text(), re.M)
    assert workdir and gen.SHARE.startswith(f'{workdir.group(1)}/ros2_ws/install/')
    for name, spec in NODES.items():
        cmd = services[name]['command']
        assert cmd[:4] == ['ros2', 'run', spec.package, spec.executable], name
        assert f'__ns:={COMPOSE_NAMESPACE}' in cmd
        pfile = cmd[cmd.index('--params-file') + 1]
        assert pfile == f'{gen.SHARE}/{spec.params_file}'
        assert (SRC / 'latent_policy_bringup' / spec.params_file).is_file(), pfile


def test_compose_dask_cluster():
    compose = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    services = compose['services']
    sched, worker = services['dask_scheduler'], services['dask_worker']
    assert sched['command'][:2] == ['dask', 'scheduler'] and worker['command'][:2] == [
        'dask', 'worker']
    port = sched['command'][sched['command'].index('--port') + 1]
    for svc in (sched, worker):
        cmd = svc['command']
        assert cmd[cmd.index('--host') + 1] == '127.0.0.1' and '--no-dashboard' in cmd, cmd
        # The HTTP server (health, metrics) runs without the dashboard too: on loopback.
        assert cmd[cmd.index('--dashboard-address') + 1].startswith('127.0.0.1:'), cmd
        assert svc.get('network_mode') == 'host' and svc.get('ipc') == 'host'
    assert f'tcp://127.0.0.1:{port}' in worker['command']
    assert 'container_name' not in worker  # scalable: docker compose up --scale dask_worker=N
    volumes = ' '.join(worker['volumes'])
    assert '../runs:/opt/latent_policy/runs' in volumes and ':/tmp/lp-ros-domains' in volumes
    camp = services['campaign']['command']
    assert camp[:4] == ['ros2', 'run', 'latent_campaign', 'campaign']
    assert camp[camp.index('--scheduler') + 1] == f'tcp://127.0.0.1:{port}'
    assert camp[camp.index('--output') + 1].startswith('/opt/latent_policy/runs/')
    docker = pins(ROOT / 'docker' / 'requirements-docker.txt')
    assert {'dask', 'distributed'} <= set(docker)


# Third-party modules the packages import: (rosdep key, pip name in the image's pins or None).
_THIRD_PARTY = {
    'numpy': ('python3-numpy', None), 'scipy': ('python3-scipy', None),
    'sklearn': ('python3-sklearn', 'scikit-learn'), 'yaml': ('python3-yaml', None),
    'matplotlib': ('python3-matplotlib', None), 'tqdm': ('python3-tqdm', 'tqdm'),
    'cv2': ('python3-opencv', 'opencv-python-headless'), 'torch': ('python3-torch', 'torch'),
    'numba': ('python3-numba', 'numba'), 'pybullet': (None, 'pybullet'),
    'pybullet_utils': (None, 'pybullet'), 'rtbdata': (None, 'rtb-data'),
    'rosbags': (None, 'rosbags'), 'distributed': (None, 'distributed'),
    'threadpoolctl': (None, 'threadpoolctl'), 'mcap': (None, 'mcap'),
}


def _imported_modules(pkg: Path) -> set[str]:
    mods: set[str] = set()
    for f in (pkg / pkg.name).rglob('*.py'):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                mods |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                mods.add(node.module.split('.')[0])
    return mods - set(__import__('sys').stdlib_module_names) - {'__future__', 'setuptools',
                                                                  pkg.name}


def test_every_imported_package_is_declared_for_the_image():
    # The image installs what rosdep finds in the package.xml files plus the pip pins: a module
    # a package imports must come from one of them (ROS and workspace packages: package.xml).
    docker = pins(ROOT / 'docker' / 'requirements-docker.txt')
    skipped = ' '.join(re.findall(r'--skip-keys "([^"]+)"',
                                  (ROOT / 'docker' / 'Dockerfile').read_text())).split()
    for pkg in sorted(p for p in SRC.iterdir() if (p / 'package.xml').is_file()):
        declared = set(re.findall(r'<(?:exec_|build_)?depend>([^<]+)<',
                                  (pkg / 'package.xml').read_text()))
        for mod in sorted(_imported_modules(pkg)):
            if mod not in _THIRD_PARTY:  # a ROS or workspace package
                assert mod in declared, f'{pkg.name} imports {mod}: no <exec_depend> for it'
                continue
            key, pip = _THIRD_PARTY[mod]
            from_rosdep = key in declared and key not in skipped
            assert from_rosdep or pip in docker, (
                f'{pkg.name} imports {mod}: declare <exec_depend>{key}</exec_depend> or pin '
                f'{pip} in docker/requirements-docker.txt')
