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
            (line,) = ax.plot(t, values[:, j], label=f"joint {j + 1}")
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
