"""The node table (latent_policy_bringup.graphs) against the workspace, and the launch files
against the table.

``launch`` and ``launch_ros`` are not installed on the wheels-only set-up, so the launch files
are read, not run (they run on the docker image / a full Jazzy install): each one builds the
description of its graph through latent_policy_bringup.launching, which makes one
``launch_ros.actions.Node(package, executable, name, namespace, parameters=[<config yaml>,
overrides], remappings)`` per node of the table.  Checked here: every graph has its launch file,
installed; every node's executable and parameter file is installed; the launching module
passes each field of the table to Node; the deploy launch file derives every value of its graph
that is not a launch argument.
"""
from __future__ import annotations

import ast
from pathlib import Path

from latent_policy_bringup.graphs import GRAPHS, NODES, PACKAGE, Arg
from latent_policy_commander.processes import executable_path, install_prefix

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / 'ros2_ws' / 'src' / PACKAGE
SHARE = install_prefix() / PACKAGE / 'share' / PACKAGE


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and (
        getattr(n.func, 'id', None) == name or getattr(n.func, 'attr', None) == name)]


def test_every_node_executable_and_parameter_file_is_installed():
    for spec in NODES.values():
        assert executable_path(spec.package, spec.executable).is_file(), spec
        assert (SHARE / spec.params_file).is_file(), f'{spec.params_file} is not installed'
        assert (PKG / spec.params_file).is_file()
    for graph in GRAPHS.values():
        for spec in graph.nodes:
            assert NODES[spec.name].package == spec.package, (graph.name, spec.name)
            assert NODES[spec.name].executable == spec.executable, (graph.name, spec.name)


def test_graph_overrides_name_declared_parameters():
    """An override (fixed or an Arg) sets a parameter that the node's YAML lists (the YAML is
    checked against the running node in test_parameters.py)."""
    import yaml
    for graph in GRAPHS.values():
        for spec in graph.nodes:
            doc = yaml.safe_load((PKG / spec.params_file).read_text())
            declared = doc[f'/**/{spec.name}']['ros__parameters']
            unknown = set(spec.parameters) - set(declared)
            assert not unknown, f'{graph.name}/{spec.name}: no such parameter {unknown}'


def test_every_graph_has_an_installed_launch_file():
    files = {p.name for p in (PKG / 'launch').glob('*.launch.py')}
    assert files == {f'{g}.launch.py' for g in GRAPHS}
    for graph in GRAPHS.values():
        assert (SHARE / graph.launch_file).is_file(), f'{graph.launch_file} is not installed'


def test_launch_files_describe_their_graph():
    for graph in GRAPHS.values():
        tree = ast.parse((PKG / graph.launch_file).read_text())
        gen = [n for n in tree.body if isinstance(n, ast.FunctionDef)
               and n.name == 'generate_launch_description']
        assert gen, f'{graph.launch_file}: no generate_launch_description()'
        calls = _calls(gen[0], 'launch_description')
        assert calls and isinstance(calls[0].args[0], ast.Constant), graph.launch_file
        assert calls[0].args[0].value == graph.name, graph.launch_file
        imports = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                   for a in n.names}
        assert (f'{PACKAGE}.launching', 'launch_description') in imports


def test_launching_makes_one_node_per_table_entry():
    """launching.graph_nodes: Node(...) with every field of the NodeSpec, the installed
    parameter file first, then the graph's overrides; launch arguments from the table."""
    tree = ast.parse((PKG / PACKAGE / 'launching.py').read_text())
    nodes = _calls(tree, 'Node')
    assert len(nodes) == 1
    kw = {k.arg: ast.unparse(k.value) for k in nodes[0].keywords}
    assert kw['package'] == 'spec.package' and kw['executable'] == 'spec.executable'
    assert kw['name'] == 'spec.name' and 'spec.remappings' in kw['remappings']
    assert 'spec.namespace' in ast.unparse(tree) and kw['namespace'] == "ns or '/'"
    assert kw['parameters'] == ('[os.path.join(share, spec.params_file), '
                                'spec.overrides(values)]')
    loop = [n for n in ast.walk(tree) if isinstance(n, ast.For)
            and ast.unparse(n.iter) == 'graph.nodes']
    assert loop and nodes[0] in list(ast.walk(loop[0])), 'Node(...) is made per graph node'
    declared = [ast.unparse(c.args[0]) for c in _calls(tree, 'DeclareLaunchArgument')]
    assert declared == ["'namespace'", 'name'], declared  # namespace + graph.arguments


def test_every_arg_is_a_launch_argument_or_derived():
    derived = {'deploy': {'models_dir', 'model'}}  # deploy.launch.py: from the bundle
    tree = ast.parse((PKG / GRAPHS['deploy'].launch_file).read_text())
    fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef)
              and n.name == 'bundle_generator')
    ret = next(n for n in ast.walk(fn) if isinstance(n, ast.Return))
    assert isinstance(ret.value, ast.Dict)
    assert {k.value for k in ret.value.keys} == derived['deploy']
    for graph in GRAPHS.values():
        args = {a for n in graph.nodes for a in n.arguments}
        missing = args - set(graph.arguments) - derived.get(graph.name, set())
        assert not missing, f'{graph.name}: Args without a launch argument: {missing}'
        assert not set(graph.arguments) - args, f'{graph.name}: unused launch arguments'


def test_overrides_fill_args_and_leave_out_missing_ones():
    spec = NODES['yumi_sim'].with_parameters(seed=Arg('seed'), gravity=True)
    assert spec.overrides({'seed': 3}) == {'seed': 3, 'gravity': True}
    assert spec.overrides({}) == {'gravity': True}
    assert GRAPHS['evaluation'].node('bag_recorder').overrides({'bag_path': 'b'}) == {
        'bag_path': 'b', 'split_seconds': 2.0,
        'topics': ['evaluation_samples', 'metrics', 'model_info']}


def test_each_graph_has_a_lifecycle_manager_of_its_managed_nodes_in_order():
    """Every graph's managed nodes start with autostart false and its lifecycle_manager (autostart
    false too: the graph's owner sends STARTUP) names exactly them, in the graph's order; the
    compose manager watches node services of a plain `compose up`."""
    from latent_policy_bringup.graphs import COMPOSE_PARAMETERS, COMPOSE_PROFILES
    for graph in GRAPHS.values():
        off = tuple(n.name for n in graph.nodes
                    if n.name != 'lifecycle_manager' and n.parameters.get('autostart') is False)
        assert off and graph.managed == off, (graph.name, graph.managed, off)
        assert graph.node('lifecycle_manager').parameters['autostart'] is False, graph.name
    assert GRAPHS['deploy'].managed == ('yumi_sim', 'trajectory_generator', 'visuomotor_policy')
    watched = COMPOSE_PARAMETERS['lifecycle_manager']['node_names']
    assert watched and all(n in NODES and n not in COMPOSE_PROFILES for n in watched), watched
