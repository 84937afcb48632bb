"""Every node's parameter file (latent_policy_bringup/config/<node>.yaml) against the node itself.

The real node processes are started (each from its installed executable, with no parameter file
and no override: the defaults of its code) and asked over their parameter services
(``ros2 param list`` / ``get`` / ``describe`` do the same): every parameter a node declares is
in its YAML with the same default value and type, and every YAML entry is a parameter the node
declares.  Each entry carries a comment, which starts with "ro:" exactly when the node declares
the parameter read-only.
"""
from __future__ import annotations

import os
from pathlib import Path
import re

import pytest
import yaml

from latent_policy_bringup.graphs import NODES
from latent_policy_common.dds import discovery_range
import lp_testing

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'ros2_ws' / 'src' / 'latent_policy_bringup' / 'config'
NAMESPACE = '/params'
# Declared by rclpy itself for every node, not by the project's code.
ROS_OWN = {'use_sim_time', 'start_type_description_service'}
# Started with these (visuomotor_policy exits when it cannot configure at start-up, and it has
# no bundle here; lifecycle_manager refuses to start without node_names, and is not to drive the
# test's nodes): their value is checked for its type only.
STARTED_WITH = {'visuomotor_policy': {'autostart': False},
                'lifecycle_manager': {'node_names': ['yumi_sim'], 'autostart': False}}


def yaml_parameters(name: str) -> dict:
    doc = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    assert list(doc) == [f'/**/{name}'], (
        f'{name}.yaml: one key /**/{name} (the node in any namespace), got {list(doc)}')
    return doc[f'/**/{name}']['ros__parameters']


def yaml_comments(name: str) -> dict[str, str]:
    """{parameter: its comment} (on the entry's line, else the comment line just above it)."""
    lines = (CONFIG / f'{name}.yaml').read_text().splitlines()
    out = {}
    for key in yaml_parameters(name):
        i = next(i for i, line in enumerate(lines) if re.match(rf'\s+{key}:', line))
        here, above = lines[i].partition('#')[2], lines[i - 1].strip() if i else ''
        out[key] = (here or (above[1:] if above.startswith('#') else '')).strip()
    return out


def node_parameters(client, name: str, proc) -> dict[str, tuple]:
    """{parameter: (value, read_only)} of the running node ``NAMESPACE/name``, as its
    list_parameters, get_parameters and describe_parameters services report."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python
    node = client.node
    srv = {t: node.create_client(t, f'{NAMESPACE}/{name}/{s}') for t, s in (
        (ListParameters, 'list_parameters'), (GetParameters, 'get_parameters'),
        (DescribeParameters, 'describe_parameters'))}
    for c in srv.values():
        client.wait_for_service(c, 120.0, proc=proc)
    names = sorted(set(client.call(srv[ListParameters], ListParameters.Request()).result.names)
                   - ROS_OWN)
    values = client.call(srv[GetParameters], GetParameters.Request(names=names)).values
    desc = client.call(srv[DescribeParameters],
                       DescribeParameters.Request(names=names)).descriptors
    return {n: (parameter_value_to_python(v), d.read_only)
            for n, v, d in zip(names, values, desc)}


def same(a, b) -> bool:
    """Equal values of one ROS type (an integer is not a double; a list compares element-wise)."""
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple))
                and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b)))
    return type(a) is type(b) and a == b


@pytest.fixture(scope='module')
def running(tmp_path_factory):
    """Every node of the table at once on one domain, started as `ros2 run` starts it (no
    parameter file; STARTED_WITH aside, no override)."""
    claim = lp_testing.claim_domain_for_test(90)
    env = {**os.environ, 'ROS_DOMAIN_ID': str(claim.domain_id), 'PYTHONUNBUFFERED': '1'}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range(env)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    logs = tmp_path_factory.mktemp('params')
    procs = {}
    client = lp_testing.RosClient(claim.domain_id)
    cwd = os.getcwd()
    os.chdir(logs)  # relative default paths (the recorder's bag) resolve in the test's folder
    try:
        for name, spec in NODES.items():
            procs[name] = lp_testing.NodeProcess(
                spec.package, spec.executable, env=env, params=STARTED_WITH.get(name),
                namespace=NAMESPACE, log_path=logs / f'{name}.log')
            procs[name].start()
        yield client, procs
    finally:
        os.chdir(cwd)
        client.close()
        for p in procs.values():
            p.stop()
        claim.release()


def test_every_node_has_a_parameter_file():
    assert sorted(p.stem for p in CONFIG.glob('*.yaml')) == sorted(NODES)


@pytest.mark.parametrize('name', sorted(NODES))
def test_each_parameter_has_a_comment(name):
    missing = sorted(k for k, c in yaml_comments(name).items() if len(c) < 8)
    assert not missing, f'{name}.yaml: no comment for {missing}'


@pytest.mark.graph
@pytest.mark.parametrize('name', sorted(NODES))
def test_parameter_file_matches_the_node(running, name):
    client, procs = running
    described = node_parameters(client, name, procs[name])
    declared = {k: v for k, (v, _) in described.items()}
    in_yaml = yaml_parameters(name)
    assert sorted(declared) == sorted(in_yaml), (
        f'{name}: declared but not in its YAML: {sorted(set(declared) - set(in_yaml))}; in its '
        f'YAML but not declared: {sorted(set(in_yaml) - set(declared))}')
    given = STARTED_WITH.get(name, {})
    for k, v in given.items():
        assert declared[k] == v and type(in_yaml[k]) is type(v), (name, k)
    wrong = {k: (in_yaml[k], declared[k]) for k in declared
             if k not in given and not same(in_yaml[k], declared[k])}
    assert not wrong, f"{name}: YAML value != the node's default (yaml, node): {wrong}"
    comments = yaml_comments(name)
    labels = {k for k, (_, ro) in described.items() if ro != comments[k].startswith('ro:')}
    assert not labels, f'{name}.yaml: "ro:" must start the comment of exactly the read-only ' \
        f'parameters; wrong for {sorted(labels)}'
    assert procs[name].alive(), procs[name].output()[-2000:]
