"""ROS 2 parameter files of the compensator: read one into flat parameter names.

A file looks like (``/**`` or the node's name as the top key)::

    /**:
      ros__parameters:
        algorithm: feedforward
        model:
          actuator_1: {b0: 2.9e6, a: [2.9e6, 7.5e4, 300.0]}
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import yaml

from rths_msgs_py.yaml_files import load_yaml


class ParameterFileError(ValueError):
    """A parameter file is missing or malformed; the message names the file."""


def flatten(tree: dict, prefix: str = '') -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def nest(flat: dict[str, object]) -> dict:
    """Flat dotted names -> nested mapping, as ROS 2 parameter files write them (the inverse
    of :func:`flatten`)."""
    tree: dict = {}
    for key, value in flat.items():
        node = tree
        *parents, leaf = key.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def builtin_parameter_file(name: str) -> Path:
    """Path of a parameter file shipped in rths_compensator/config."""
    ref = resources.files('rths_compensator') / 'config' / name
    if not ref.is_file():
        shipped = sorted(p.name for p in (resources.files('rths_compensator') / 'config').iterdir())
        raise ParameterFileError(f'no built-in compensator parameter file {name!r}; shipped: '
                                 f'{shipped}')
    return Path(str(ref))


def resolve_parameter_file(name_or_path: str) -> Path:
    path = Path(name_or_path)
    return path if path.is_file() else builtin_parameter_file(name_or_path)


def read_parameter_file(path: Path | str) -> dict[str, object]:
    """Flat parameters (``model.actuator_1.b0``) of the first node section of a file."""
    path = Path(path)
    try:
        tree = load_yaml(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterFileError(f'{path}: cannot read the parameter file: {exc}') from exc
    if not isinstance(tree, dict) or not tree:
        raise ParameterFileError(f'{path}: expected a mapping of node name to ros__parameters')
    section = next(iter(tree.values()))
    if not isinstance(section, dict) or 'ros__parameters' not in section:
        raise ParameterFileError(f'{path}: the node section has no ros__parameters')
    return flatten(section['ros__parameters'] or {})
