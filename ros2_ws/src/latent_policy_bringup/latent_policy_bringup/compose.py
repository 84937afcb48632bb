"""docker/compose.yaml's node services, generated from the node table (ROS-free).

    python -m latent_policy_bringup.compose docker/compose.yaml          # rewrite the block
    python -m latent_policy_bringup.compose docker/compose.yaml --check  # exit 1 if stale

Every node of :data:`graphs.NODES` is one service: ``ros2 run <package> <executable>`` in
:data:`graphs.COMPOSE_NAMESPACE` with its installed parameter file and the overrides of
:data:`graphs.COMPOSE_PARAMETERS`.  Only the block between :data:`BEGIN` and :data:`END` is
generated; the rest of the file (the shared service settings, the Dask cluster, the one-shot
deploy) is written by hand.  tests/test_docker_consistency.py checks the committed block.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from latent_policy_bringup.graphs import (
    COMPOSE_NAMESPACE,
    COMPOSE_PARAMETERS,
    COMPOSE_PROFILES,
    COMPOSE_ROOT,
    NODES,
    PACKAGE,
    NodeSpec,
    ros_value,
)

BEGIN = '  # --- BEGIN node services (python -m latent_policy_bringup.compose; do not edit) ---'
END = '  # --- END node services ---'
SHARE = f'{COMPOSE_ROOT}/ros2_ws/install/{PACKAGE}/share/{PACKAGE}'  # colcon in the image
WIDTH = 99


def command(spec: NodeSpec) -> list[str]:
    """The service's command: what `ros2 run` runs, with the node's parameter file first."""
    cmd = ['ros2', 'run', spec.package, spec.executable, '--ros-args']
    if spec.name != spec.executable:
        cmd += ['-r', f'__node:={spec.name}']
    ns = COMPOSE_NAMESPACE + (f'/{spec.namespace}' if spec.namespace else '')
    cmd += ['-r', f'__ns:={ns}']
    for src, dst in spec.remappings:
        cmd += ['-r', f'{src}:={dst}']
    cmd += ['--params-file', f'{SHARE}/{spec.params_file}']
    for key, value in {**spec.overrides({}), **COMPOSE_PARAMETERS.get(spec.name, {})}.items():
        cmd += ['-p', f'{key}:={ros_value(value)}']
    return cmd


def flow_list(prefix: str, items: list[str]) -> list[str]:
    """``prefix[...]`` as a YAML flow list of JSON strings, wrapped at WIDTH columns."""
    lines, line = [], prefix + '['
    indent = ' ' * len(line)
    for i, item in enumerate(items):
        word = json.dumps(item) + (', ' if i < len(items) - 1 else ']')
        if len(line) + len(word.rstrip()) > WIDTH and line.strip() not in ('', prefix + '['):
            lines.append(line.rstrip())
            line = indent
        line += word
    lines.append(line)
    return lines


def services() -> list[str]:
    """The generated block, BEGIN and END lines included."""
    out = [BEGIN]
    for spec in NODES.values():
        out += [f'  {spec.name}:  # {spec.package}/{spec.executable}, {spec.params_file}',
                '    <<: *node']
        out += flow_list('    command: ', command(spec))
        if spec.name in COMPOSE_PROFILES:
            out.append(f'    profiles: ["{COMPOSE_PROFILES[spec.name]}"]')
    return out + [END]


def render(text: str) -> str:
    """``text`` (a compose file) with its generated block replaced by :func:`services`."""
    lines = text.splitlines()
    try:
        begin, end = lines.index(BEGIN), lines.index(END)
    except ValueError:
        raise ValueError(f'no generated block (a line {BEGIN!r} ... {END!r}) in the file') \
            from None
    return '\n'.join(lines[:begin] + services() + lines[end + 1:]) + '\n'


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('compose', type=Path, help='docker/compose.yaml')
    ap.add_argument('--check', action='store_true', help='only check: exit 1 when stale')
    args = ap.parse_args(argv)
    text = args.compose.read_text()
    new = render(text)
    if args.check:
        if new != text:
            print(f'{args.compose} is stale: run python -m latent_policy_bringup.compose '
                  f'{args.compose}', file=sys.stderr)
            return 1
        return 0
    args.compose.write_text(new)
    return 0


if __name__ == '__main__':
    sys.exit(main())
