"""Each algorithm's insides are its own module's business: no source imports another
module's underscore names or reads another object's underscore attributes (a line marked
``noqa: SLF001`` is a reviewed exception: rclpy's own fields, which have no public API)."""
import ast
from pathlib import Path

import pytest

SOURCES = sorted((Path(__file__).resolve().parents[1] / 'src').glob('*/*/*.py'))
#: a NamedTuple's public methods begin with an underscore
NAMEDTUPLE_API = {'_replace', '_fields', '_asdict', '_make'}


def private(name: str) -> bool:
    return name.startswith('_') and not name.startswith('__')


def crossings(source: str) -> list[str]:
    """Where ``source`` imports another module's private name or reads a private attribute
    of anything but ``self`` or ``cls``."""
    lines = source.splitlines()
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level == 0:
            found += [f'{node.lineno}: from {node.module} import {alias.name}'
                      for alias in node.names if private(alias.name)]
        elif isinstance(node, ast.Attribute) and private(node.attr) and \
                node.attr not in NAMEDTUPLE_API and \
                not (isinstance(node.value, ast.Name) and node.value.id in ('self', 'cls')) \
                and 'noqa: SLF001' not in lines[node.lineno - 1]:
            found.append(f'{node.lineno}: {ast.unparse(node)}')
    return found


def test_the_scan_finds_both_kinds_of_crossing():
    assert crossings('from a.b import _hidden, shown\n') == ['1: from a.b import _hidden']
    assert crossings('def f(comp):\n    return comp._fit\n') == ['2: comp._fit']
    assert crossings('class A:\n    def f(self):\n        return self._fit, s._replace()\n') \
        == []


@pytest.mark.parametrize('path', SOURCES, ids=lambda p: f'{p.parent.name}/{p.name}')
def test_no_module_reaches_into_another(path):
    assert SOURCES, 'no sources found'
    assert crossings(path.read_text()) == []
