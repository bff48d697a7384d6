"""Plots that work for every shape (issue 14, item 6): path panels keep their size and equal scales whatever the
path (a single vertical stroke included), coinciding curves stay visible, and the workspace's side view draws
x0 (down) downwards."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from itech_arm import Arm
from itech_arm.run import plots


def _pixels(fig: Any) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)


@pytest.mark.parametrize(
    ("x", "y"),
    [([0.0, 0.0], [0.0, 30.0]), ([-70.0, 70.0], [5.0, 5.0]), ([3.0, 3.0], [4.0, 4.0]), ([0.0, 140.0], [0.0, 30.0])],
    ids=["vertical stroke", "horizontal stroke", "a point", "a word"],
)
def test_path_panels_keep_their_size_and_equal_scales(
    x: list[float], y: list[float], caplog: pytest.LogCaptureFixture
) -> None:
    fig, ax = plots.figure(1, 2, (12.0, 4.8))
    a = ax[0, 0]
    a.plot(np.array(x), np.array(y), "b")
    a.plot([np.nan], [np.nan])  # masked samples (out of contact) count for nothing
    plots.equal_axes(a, min_span=20.0)
    ax[0, 1].plot([0, 1], [0, 1])
    fig.tight_layout()  # as the plots do after drawing
    fig.canvas.draw()
    assert not caplog.records  # matplotlib had nothing to warn about (fixed limits against the aspect)
    box = a.get_window_extent()
    assert box.width > 0.3 * fig.bbox.width and box.height > 0.6 * fig.bbox.height  # the panel keeps its place
    (x0, x1), (y0, y1) = a.get_xlim(), a.get_ylim()
    assert min(x1 - x0, y1 - y0) >= 20.0  # at least the minimum span, on both axes
    assert (x1 - x0) / box.width == pytest.approx((y1 - y0) / box.height, rel=1e-6)  # mm per pixel alike
    assert x0 <= min(x) and x1 >= max(x) and y0 <= min(y) and y1 >= max(y)  # everything drawn is in view
    plots.plt.close(fig)


def test_equal_axes_keeps_an_inverted_axis() -> None:
    fig, ax = plots.figure()
    a = ax[0, 0]
    a.plot([0.0, 10.0], [100.0, 130.0])
    a.invert_yaxis()
    plots.equal_axes(a, min_span=20.0)
    fig.canvas.draw()
    assert a.yaxis_inverted() and not a.xaxis_inverted()
    plots.plt.close(fig)


def test_curves_that_coincide_stay_distinguishable() -> None:
    """Six joints moving identically: with plain lines only the last colour shows; with the staggered markers of
    curve_style every joint's colour is on the picture."""
    import matplotlib.colors as mcolors

    t = np.linspace(0.0, 1.0, 500)
    seen = {}
    for styled in (False, True):
        fig, ax = plots.figure(1, 1, (6.0, 4.0))
        for j in range(6):
            ax[0, 0].plot(t, np.sin(3 * t), **(plots.curve_style(j) if styled else {"color": f"C{j}"}))
        img = _pixels(fig)
        plots.plt.close(fig)
        rgb = [np.array(mcolors.to_rgb(f"C{j}")) * 255 for j in range(6)]
        seen[styled] = [int((np.abs(img - c).sum(axis=2) < 12).sum()) for c in rgb]
    assert sum(n > 0 for n in seen[False]) == 1  # only joint 6 is visible
    assert all(n > 20 for n in seen[True])  # all six are


def test_joint_plot_marks_every_joint(tmp_path: Path) -> None:
    t = np.linspace(0.0, 1.0, 200)
    q = np.repeat(np.sin(t)[:, None], 6, axis=1)
    captured: dict[str, Any] = {}

    def keep(fig: Any, path: Path) -> Path:
        captured["fig"] = fig
        return path

    orig = plots.save_figure
    plots.save_figure = keep  # type: ignore[assignment]
    try:
        plots.joint_plot(tmp_path / "p.png", t, [("q", "rad", q)], "identical joints")
    finally:
        plots.save_figure = orig  # type: ignore[assignment]
    lines = captured["fig"].axes[0].get_lines()
    assert len({line.get_marker() for line in lines}) == 6 and len({str(line.get_markevery()) for line in lines}) == 6


def test_workspace_side_view_draws_x0_downwards(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from itech_arm.tasks import analyze

    captured: dict[str, Any] = {}
    monkeypatch.setattr(analyze, "save_figure", lambda fig, path: captured.setdefault("fig", fig))
    analyze.workspace_run(Arm.default(), samples=3000, voxel=0.06, out=tmp_path)
    side = captured["fig"].axes[0]
    assert side.get_ylabel().startswith("x0") and "down" in side.get_title()
    assert side.yaxis_inverted()  # x0 grows downwards on the page, as it points down on the robot
    top = captured["fig"].axes[1]
    assert not top.yaxis_inverted()
