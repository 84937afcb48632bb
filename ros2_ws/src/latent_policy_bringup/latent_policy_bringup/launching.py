"""A graph of :mod:`latent_policy_bringup.graphs` as a launch description (launch / launch_ros).

Used by ``launch/<graph>.launch.py``; runs where ``launch`` and ``launch_ros`` are installed
(a full ROS 2 Jazzy install, the docker image): the project's development set-up runs from
wheels that have neither, so tests/latent_policy_bringup checks the launch files against the
table instead of running them.

Each node of the graph becomes ``Node(package, executable, name, namespace,
parameters=[<share>/config/<node>.yaml, overrides], remappings)``; the graph's launch
arguments (plus ``namespace``) become ``DeclareLaunchArgument``s, and an :class:`Arg` of a node
takes the argument's value (parsed as YAML, as ``-p name:=value`` would; an empty one leaves
the parameter file's value), or ``derive``'s.
"""
from __future__ import annotations

import os
from typing import Any, Callable, Mapping

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
import yaml

from latent_policy_bringup.graphs import GRAPHS, PACKAGE, GraphSpec

Derive = Callable[[Mapping[str, Any]], Mapping[str, Any]]


def argument_values(graph: GraphSpec, context: LaunchContext) -> dict[str, Any]:
    """The graph's launch arguments, each parsed as YAML; an empty one is left out (the
    parameter file's value holds)."""
    out: dict[str, Any] = {}
    for name in graph.arguments:
        text = LaunchConfiguration(name).perform(context)
        if text:
            out[name] = yaml.safe_load(text)
    return out


def graph_nodes(graph: GraphSpec, values: Mapping[str, Any]) -> list[Node]:
    share = get_package_share_directory(PACKAGE)
    nodes = []
    for spec in graph.nodes:
        ns = values['namespace'].rstrip('/') + ('/' + spec.namespace if spec.namespace else '')
        nodes.append(Node(package=spec.package, executable=spec.executable, name=spec.name,
                          namespace=ns or '/',
                          parameters=[os.path.join(share, spec.params_file),
                                      spec.overrides(values)],
                          remappings=list(spec.remappings), output='screen'))
    return nodes


def launch_description(graph_name: str, derive: Derive | None = None) -> LaunchDescription:
    """The launch description of graph ``graph_name``; ``derive(values)`` adds values the
    launch arguments imply (deploy: the bundle's generator)."""
    graph = GRAPHS[graph_name]

    def nodes(context: LaunchContext) -> list[Node]:
        values = argument_values(graph, context)
        values['namespace'] = LaunchConfiguration('namespace').perform(context)
        if derive is not None:
            values.update(derive(values))
        return graph_nodes(graph, values)

    args = [DeclareLaunchArgument('namespace', default_value=graph.namespace,
                                  description='namespace of every node of the graph')]
    args += [DeclareLaunchArgument(name, default_value=default, description=text)
             for name, (default, text) in graph.arguments.items()]
    return LaunchDescription([*args, OpaqueFunction(function=nodes)])
