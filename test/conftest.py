"""Shared fixtures: a short run configuration and a fresh ROS domain per graph test."""
from __future__ import annotations

import itertools
import os
import signal

import pytest
from rths_bringup.config import validate

#: ROS domains 1-100, split between pytest-xdist's workers where the suite runs under it
#: (``-n 2``), each worker's from an offset of its own process, so that two sessions at once
#: seldom meet
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
_SPAN = 100 // int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
_domains = itertools.count(os.getpid() % _SPAN)


def pytest_configure(config) -> None:
    """A suite started in the background (``make test &``) inherits SIGINT ignored, and so
    would every rths run it starts (an ignored signal survives exec): the Ctrl-C tests need
    a terminal's disposition."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def domain_id() -> int:
    """A ROS_DOMAIN_ID no other graph of this test session uses."""
    return 1 + _WORKER * _SPAN + next(_domains) % _SPAN


def short_config(base: str = 'two_story_el_centro', **overrides) -> object:
    """A built-in run (default: the two-story frame) shortened to 0.5 s; ``section__key``
    overrides a key of a section."""
    values = yaml_values(base)
    values.update({'duration': 0.5, 'name': 'short'})
    values['ground_motion'] = {**values['ground_motion'], 'scale': 1.0}
    for key, value in overrides.items():
        section, _, leaf = key.partition('__')
        if leaf:
            values.setdefault(section, {})[leaf] = value
        else:
            values[key] = value
    return validate(values, 'short test config')


def yaml_values(name: str) -> dict:
    import yaml
    from rths_bringup.config import builtin_config_path
    return yaml.safe_load(builtin_config_path(name).read_text())

