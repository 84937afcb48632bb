"""Imports sit at the top of their module (issue 26): an import inside a function or method of a
package under ros2_ws/src says why it is deferred, with a comment starting ``# deferred:`` and a
reason (start-up time measured, an optional dependency, a circular import), on its line or in
the comment lines right above it.  An import that directly follows a deferred one in the same
block shares its reason.  ROS-free and fast: the sources are parsed with ast, nothing is
imported."""
from __future__ import annotations

import ast
from pathlib import Path
import re
import textwrap

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / 'ros2_ws' / 'src'
REASON = re.compile(r'#\s*deferred:\s*\S')
FUNCTIONS = (ast.FunctionDef, ast.AsyncFunctionDef)
IMPORTS = (ast.Import, ast.ImportFrom)


def _has_reason(lines: list[str], node: ast.stmt) -> bool:
    """The import's own lines, or the comment lines right above it, give a reason."""
    end = node.end_lineno or node.lineno
    if any(REASON.search(line) for line in lines[node.lineno - 1:end]):
        return True
    i = node.lineno - 2
    while i >= 0 and lines[i].lstrip().startswith('#'):
        if REASON.search(lines[i]):
            return True
        i -= 1
    return False


def _body_blocks(node: ast.AST):
    """Every statement list directly inside ``node`` (bodies of if/try/with/for... too), not
    those of nested functions or classes (visited on their own)."""
    for name in ('body', 'orelse', 'finalbody'):
        block = getattr(node, name, None)
        if isinstance(block, list) and block and isinstance(block[0], ast.stmt):
            yield block
    for handler in getattr(node, 'handlers', ()):
        yield handler.body
    for case in getattr(node, 'cases', ()):
        yield case.body


def undeferred_imports(source: str, name: str = '<string>') -> list[tuple[int, str]]:
    """(line, statement) of each import inside a function without a ``# deferred:`` reason."""
    lines = source.splitlines()
    bad: list[tuple[int, str]] = []

    def visit_block(block: list[ast.stmt], in_function: bool) -> None:
        excused_before = False
        for stmt in block:
            if isinstance(stmt, IMPORTS):
                if in_function:
                    ok = excused_before or _has_reason(lines, stmt)
                    if not ok:
                        bad.append((stmt.lineno, lines[stmt.lineno - 1].strip()))
                    excused_before = ok
                continue
            excused_before = False
            if isinstance(stmt, FUNCTIONS):
                visit_block(stmt.body, True)
            elif isinstance(stmt, ast.ClassDef):
                visit_block(stmt.body, False)
            else:
                for inner in _body_blocks(stmt):
                    visit_block(inner, in_function)

    visit_block(ast.parse(source, name).body, False)
    return bad


def _sources() -> list[Path]:
    return sorted(p for p in SRC.glob('*/**/*.py') if p.name != 'setup.py')


def test_the_sources_are_found():
    names = {p.relative_to(SRC).as_posix() for p in _sources()}
    assert {'latent_campaign/latent_campaign/campaign.py', 'evaluator/evaluator/correlation.py',
            'latent_policy_common/latent_policy_common/conversions.py'} <= names


def test_every_function_level_import_says_why_it_is_deferred():
    bad = [f'{p.relative_to(ROOT)}:{line}: {text}' for p in _sources()
           for line, text in undeferred_imports(p.read_text(), str(p))]
    assert not bad, ('imports inside functions without a "# deferred: <reason>" comment (move '
                     'them to the top of the module, or say why they stay):\n' + '\n'.join(bad))


def test_the_check_finds_what_it_must():
    src = textwrap.dedent("""
        import os

        def a():
            import json
            return json

        def b():
            # deferred: torch costs 3 s of start-up here
            import torch
            from torch import nn
            x = 1
            import numpy
            return torch, nn, x, numpy

        def c():
            import pickle  # deferred: optional dependency
            return pickle

        def d():
            import csv  # deferred:
            return csv

        class K:
            import re

            def m(self):
                try:
                    from yaml import safe_load
                except ImportError:
                    def inner():
                        import math  # deferred: circular import (an example)
                        import cmath
                        return math, cmath
                    return inner
                return safe_load
        """)
    found = [text for _, text in undeferred_imports(src)]
    assert found == ['import json', 'import numpy', 'import csv  # deferred:',
                     'from yaml import safe_load']
