"""The graph contract (latent_policy_common/graph_contract.py) is the one home of the graph's
names, QoS and run names: no node, peer, commander or recorder spells a topic, service or action
name or builds a QoS profile of its own; the run-name rule gives the names the campaign's
folders and the trainer's episodes carry; the contract's types are real interfaces."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from latent_policy_common import graph_contract as gc

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / 'ros2_ws' / 'src'
# Calls that take a topic, service or action name among their first three positional arguments
# (after the node and the interface type).
NAMED_CALLS = {'create_publisher', 'create_subscription', 'create_service', 'create_client',
               'action_client', 'ActionServer', 'ActionClient', 'OneGoalAtATime'}


def _modules() -> list[Path]:
    return [p for p in sorted(SRC.glob('*/*/*.py')) if p.name != 'graph_contract.py']


def test_no_module_spells_a_graph_name_or_a_qos_of_its_own():
    bad = []
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, 'id', '')
            # node_runtime.qos_profile builds them; the recorder matches its publishers'
            if name == 'QoSProfile' and path.name not in ('node_runtime.py', 'recorder_node.py'):
                bad.append(f'{path.relative_to(SRC)}:{node.lineno} builds a QoSProfile')
            if name in NAMED_CALLS:
                bad += [f'{path.relative_to(SRC)}:{node.lineno} {name}({a.value!r})'
                        for a in node.args[:3]
                        if isinstance(a, ast.Constant) and isinstance(a.value, str)]
    assert not bad, bad


def test_every_topic_has_one_qos_and_a_unique_name():
    names = [t.name for t in gc.TOPICS]
    assert len(names) == len(set(names))
    # episodes: the trainer publishes, the commander and the recorder subscribe, all at one depth
    assert gc.EPISODES.qos.depth == 5000
    assert gc.topic('/c/evaluation_VAE1/episodes') is gc.EPISODES
    assert gc.topic('/deploy/diagnostics') is None and gc.topic('/diagnostics') is gc.DIAGNOSTICS
    assert gc.topic('/c/job/unknown') is None


@pytest.mark.parametrize('model_id, em_config, seed, run_id', [
    ('VAE5', '', 0, 'VAE5/0'),
    ('VAE5', 'tuned', 1, 'VAE5/1'),              # the default configuration has no suffix
    ('VAE5', 'paper', 0, 'VAE5_paper_em/0'),     # the faithful-EM comparison
    ('GAN2', 'fast', 3, 'GAN2_fast_em/3'),       # emspeed's 'fast' configuration
    ('', '', 2, 'baseline/2'),                  # the trainer's baseline goal names no model
    ('baseline', '', 2, 'baseline/2'),          # the campaign's item of the same run
])
def test_run_name_rule(model_id, em_config, seed, run_id):
    assert gc.run_id(model_id, em_config, seed) == run_id
    assert gc.run_name(model_id, em_config) == run_id.rsplit('/', 1)[0]


@pytest.mark.graph  # imports the generated interfaces
def test_contract_types_are_the_interfaces():
    import importlib

    def cls(type_name: str):
        pkg, kind, name = type_name.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)

    for t in gc.TOPICS:
        assert cls(t.type)
    for table in (gc.SERVICES, gc.ACTIONS):
        for name, type_name in table.items():
            assert cls(type_name), name
