"""PNG plots of runs (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from itech_arm.run.rundir import save_figure

# Six markers, so curves stay apart where they coincide (joints that move alike); line styles stay free for meaning.
MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*")
_MARK_EVERY = 0.12  # marker spacing along a curve, as a fraction of the axes' diagonal


def curve_style(k: int, n: int = 6) -> dict[str, Any]:
    """Colour, marker and staggered marker positions of curve ``k`` of ``n`` drawn in one panel: curve k's markers
    sit ``k / n`` of a marker spacing further along than curve 0's, so identical curves still show every one.

    >>> s = curve_style(1)
    >>> s["color"], s["marker"], s["markevery"][1]
    ('C1', 's', 0.12)
    """
    return {
        "color": f"C{k % 10}",
        "marker": MARKERS[k % len(MARKERS)],
        "markersize": 4,
        "markevery": (_MARK_EVERY * (k % max(n, 1)) / max(n, 1), _MARK_EVERY),
    }


def equal_axes(ax: Any, min_span: float) -> None:
    """Equal scales on both axes of a path plot, each spanning at least ``min_span`` (data units), centred on what
    is drawn, the view widened along one axis to the panel's own proportions: the panel keeps its size, so a
    path that is a line or a point (the letter I) no longer shrinks it to nothing. Keeps an inverted axis
    inverted. (``adjustable="box"``: if the layout changes later, the panel shrinks a little rather than the
    view cutting off data.)

    >>> fig, ax = figure()
    >>> _ = ax[0, 0].plot([0.0, 0.0], [0.0, 30.0])  # a vertical stroke: zero width
    >>> equal_axes(ax[0, 0], 20.0)
    >>> x0, x1 = ax[0, 0].get_xlim()
    >>> bool(x1 - x0 >= 20.0)
    True
    """
    lim = ax.dataLim
    if not (np.isfinite([lim.x0, lim.x1, lim.y0, lim.y1]).all() and lim.x1 >= lim.x0 and lim.y1 >= lim.y0):
        return
    pos = ax.get_position()
    ratio = (pos.width * ax.figure.get_figwidth()) / max(pos.height * ax.figure.get_figheight(), 1e-9)  # W / H
    sx, sy = max(1.05 * (lim.x1 - lim.x0), min_span), max(1.05 * (lim.y1 - lim.y0), min_span)
    if sx / sy < ratio:
        sx = sy * ratio
    else:
        sy = sx / ratio
    for c, half, setter, inverted in (
        ((lim.x0 + lim.x1) / 2, sx / 2, ax.set_xlim, ax.xaxis_inverted()),
        ((lim.y0 + lim.y1) / 2, sy / 2, ax.set_ylim, ax.yaxis_inverted()),
    ):
        setter((c + half, c - half) if inverted else (c - half, c + half))
    ax.set_aspect("equal", adjustable="box")


def figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (9.0, 6.0)) -> tuple[Any, Any]:
    """A new figure and its axes."""
    return plt.subplots(rows, cols, figsize=size, squeeze=False)


def joint_plot(
    path: str | Path,
    t: NDArray[np.float64],
    series: list[tuple[str, str, NDArray[np.float64]]],
    title: str,
    limits: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] | None = None,
) -> Path:
    """One panel per series ``(label, unit, values (N, 6))``, six joint lines each, optional limit bands."""
    fig, axes = figure(len(series), 1, (9.0, 2.6 * len(series) + 0.6))
    for k, (label, unit, values) in enumerate(series):
        ax = axes[k, 0]
        for j in range(values.shape[1]):
            (line,) = ax.plot(t, values[:, j], label=f"joint {j + 1}", **curve_style(j, values.shape[1]))
            if limits and limits[k] is not None:
                lo, hi = limits[k]  # type: ignore[misc]
                ax.axhline(hi[j], color=line.get_color(), ls=":", lw=0.8)
                ax.axhline(lo[j], color=line.get_color(), ls=":", lw=0.8)
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].legend(ncol=6, fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)
