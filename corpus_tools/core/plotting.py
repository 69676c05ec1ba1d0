"""One plotting style for every PNG a stage writes.

matplotlib's object API on an Agg canvas (no pyplot state, so nothing leaks between plots or
threads), a constrained layout, one resolution, and PNG bytes without a timestamp, so the same
data give the same bytes (same seed, same outputs).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from corpus_tools.core.tables import atomic_write_bytes

DPI = 110


def new_figure(width: float, height: float) -> Figure:
    """A figure of `width` x `height` inches on its own Agg canvas."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (no software / date metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight", metadata={"Software": None})
    return buf.getvalue()


def save_png(fig: Figure, path: str | Path) -> None:
    """Write the figure as a PNG file, atomically."""
    atomic_write_bytes(png_bytes(fig), path)


def twin_plot(ax: Any, x: list, left: tuple[str, list], right: tuple[str, list], xlabel: str) -> None:
    """Two series on twin y axes of `ax` (None values skipped): left in blue, right in orange."""
    for axis, (label, values), color in ((ax, left, "tab:blue"), (ax.twinx(), right, "tab:orange")):
        pts = [(a, b) for a, b in zip(x, values, strict=True) if b is not None]
        axis.plot([p[0] for p in pts], [p[1] for p in pts], color=color, marker=".", label=label)
        axis.set_ylabel(label, color=color)
    ax.set_xlabel(xlabel)
