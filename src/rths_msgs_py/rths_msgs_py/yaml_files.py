"""YAML as people write numbers: ``1e-3``, ``1.5e4`` and ``1.6e6`` are floats.

PyYAML follows YAML 1.1, whose float pattern needs a dot and a signed exponent (``1.0e-3``,
``1.5e+4``), so ``1e-3`` and ``1.5e4`` load as strings and a typed check refuses them as
"must be float". YAML 1.2's core schema (and ROS 2's parameter files, parsed by rcl with
strtod) reads them as numbers; :func:`load_yaml` does too. Everything else is PyYAML's safe
loader, unchanged (``.inf`` and ``.nan`` still load as floats, for the checks at the edge to
refuse)."""
from __future__ import annotations

import re
from typing import Any

import yaml


class NumberLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2's float pattern added."""


_FLOAT_1_2 = re.compile(r'''^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)$''')
NumberLoader.add_implicit_resolver('tag:yaml.org,2002:float', _FLOAT_1_2,
                                   list('-+0123456789.'))


def load_yaml(text: str) -> Any:
    """Parse ``text`` like ``yaml.safe_load``, with ``1e-3``-style numbers as floats."""
    return yaml.load(text, Loader=NumberLoader)  # noqa: S506 (a SafeLoader subclass)
