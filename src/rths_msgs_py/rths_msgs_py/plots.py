"""What the packages' figures share (matplotlib is imported by the caller first)."""
from __future__ import annotations


def plain_log_yscale(ax: object) -> None:
    """Put a matplotlib axes' y axis on a log scale labelled in plain numbers (0.3, 3, 30;
    1.05 where less than a decade is spanned), not 3 x 10^0: the ticks matplotlib's log
    formatter chooses to label, written as people write them."""
    from matplotlib.ticker import LogFormatter

    class PlainLog(LogFormatter):
        def __call__(self, x: float, pos: int | None = None) -> str:
            return f'{x:g}' if super().__call__(x, pos) else ''

    ax.set_yscale('log')
    ax.yaxis.set_major_formatter(PlainLog())
    ax.yaxis.set_minor_formatter(PlainLog(labelOnlyBase=False))
