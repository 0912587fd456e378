"""Progress on stderr for long jobs (reading bags, sweeps)."""
from __future__ import annotations

import sys
from collections.abc import Callable


def progress_bar(label: str) -> Callable[[float], None]:
    """A progress bar on stderr for long bags: redrawn in place on a terminal, one line per
    10 % in a log."""
    tty = sys.stderr.isatty()
    shown = {'last': -1}

    def show(fraction: float) -> None:
        percent = int(100 * fraction)
        step = 1 if tty else 10
        if percent // step == shown['last']:
            return
        shown['last'] = percent // step
        filled = int(30 * fraction)
        bar = f'{label} [{"#" * filled}{"." * (30 - filled)}] {percent:3d} %'
        sys.stderr.write(f'\r{bar}' if tty else f'{bar}\n')
        if tty and percent >= 100:
            sys.stderr.write('\n')
        sys.stderr.flush()
    return show
