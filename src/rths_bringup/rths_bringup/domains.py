"""One ROS domain per run on this machine, so that two runs never meet.

Every loop topic of a run has one fixed name (``/rths/desired``, ...), so two graphs in one
DDS domain hear each other: one recording took another run's commands and measurements.
A run therefore holds its domain for as long as it runs, by an exclusive ``flock`` on
``<tmp>/rths-ros-domains/<id>.lock`` (released by the kernel when the run's processes end,
however they end). Without a domain asked for, a run takes the lowest free one from 0, so a
single run is on the default domain where ``ros2 topic echo`` looks; a domain asked for
(``--domain-id``, ``ROS_DOMAIN_ID``) that another run holds is refused, naming that run.

This covers the runs of one machine (DDS discovery is kept to it, ROS_AUTOMATIC_DISCOVERY_RANGE
LOCALHOST). Across machines, and for graphs that are not ``rths`` runs, the numerical
substructure still refuses to start, or stops, when a loop topic has a second publisher.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import tempfile
from pathlib import Path

#: Fast DDS derives its ports from the domain id and refuses ids above 232
MAX_DOMAIN_ID = 232
LOCK_DIR = Path(tempfile.gettempdir()) / 'rths-ros-domains'


class DomainInUse(RuntimeError):
    """The domain asked for is held by another run on this machine."""


class DomainLease:
    """An open, locked lock file: the domain is this run's until :meth:`release` (or the
    end of every process that holds ``fd``, which a graph's nodes inherit)."""

    def __init__(self, domain_id: int, fd: int) -> None:
        self.domain_id, self.fd = domain_id, fd

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _lock_path(domain_id: int) -> Path:
    return LOCK_DIR / f'{domain_id}.lock'


def _try_lock(domain_id: int, owner: str) -> DomainLease | None:
    if not LOCK_DIR.is_dir():
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):  # another user's runs lock here too
            LOCK_DIR.chmod(0o1777)
    fd = os.open(_lock_path(domain_id), os.O_RDWR | os.O_CREAT, 0o666)
    with contextlib.suppress(OSError):
        os.fchmod(fd, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EACCES):
            return None
        raise
    os.ftruncate(fd, 0)
    os.write(fd, f'{owner} (pid {os.getpid()})\n'.encode())
    return DomainLease(domain_id, fd)


def holder(domain_id: int) -> str:
    """Who holds ``domain_id`` (the run folder and pid it wrote), or '' if nobody says."""
    try:
        return _lock_path(domain_id).read_text().strip()
    except OSError:
        return ''


def lease_domain(asked: int | None, owner: str) -> DomainLease:
    """Hold ``asked`` for ``owner`` (a run folder), or the lowest free domain if None."""
    if asked is not None:
        if not 0 <= asked <= MAX_DOMAIN_ID:
            raise ValueError(f'a ROS domain id is 0-{MAX_DOMAIN_ID}, got {asked}')
        lease = _try_lock(asked, owner)
        if lease is None:
            raise DomainInUse(
                f'ROS domain {asked} is in use by another RTHS run on this machine: '
                f'{holder(asked) or "see " + str(_lock_path(asked))}; wait for it, or run '
                'on another domain (--domain-id N, or leave ROS_DOMAIN_ID unset and a free '
                'one is chosen)')
        return lease
    for domain_id in range(MAX_DOMAIN_ID + 1):
        lease = _try_lock(domain_id, owner)
        if lease is not None:
            return lease
    raise DomainInUse(f'every ROS domain 0-{MAX_DOMAIN_ID} is held by an RTHS run on this '
                      f'machine (lock files in {LOCK_DIR})')


def asked_domain(given: int | None, environ: dict[str, str]) -> int | None:
    """The domain a run was asked to use: ``given``, else ROS_DOMAIN_ID if set, else None."""
    if given is not None:
        return given
    text = environ.get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return None
    try:
        return int(text)
    except ValueError:
        raise ValueError(f'ROS_DOMAIN_ID must be an integer 0-{MAX_DOMAIN_ID}, got '
                         f'{text!r}') from None
