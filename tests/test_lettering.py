"""Any text, in the Hershey fonts: every printable character, its strokes joined into pen paths without losing or
inventing ink, and the operator's plan over them (issue 14, item 4)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.sim import PlateConfig
from itech_arm.tasks.demonstrations import DEFAULT_FONT, _font, _join, fonts, lettering, schedule, word

PRINTABLE = "".join(chr(c) for c in range(33, 127))


def _distance_to_polylines(points: np.ndarray, lines: list[np.ndarray]) -> np.ndarray:
    """Distance from each point to the nearest segment of the polylines."""
    best = np.full(len(points), np.inf)
    for line in lines:
        if len(line) == 1:
            best = np.minimum(best, np.linalg.norm(points - line[0], axis=1))
        for a, b in itertools.pairwise(line):
            d = b - a
            t = np.clip(((points - a) @ d) / max(float(d @ d), 1e-300), 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * d), axis=1))
    return best


def _samples(lines: list[np.ndarray], n: int = 8) -> np.ndarray:
    pts = [a + (b - a) * s for line in lines for a, b in itertools.pairwise(line) for s in np.linspace(0, 1, n)]
    return np.array(pts) if pts else np.zeros((0, 2))


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(fonts()), st.sampled_from(PRINTABLE))
def test_joined_paths_draw_exactly_the_fonts_ink(font: str, char: str) -> None:
    g = _font(font).all_glyphs[char]
    strokes = [np.array(s, dtype=np.float64) for s in g.strokes if len(s)]
    paths = _join(strokes)
    ink = [s for s in strokes if len(s) >= 2]
    if not ink:
        return
    # nothing lost: every point of the font's lines lies on a path
    assert _distance_to_polylines(_samples(ink), paths).max() < 1e-6
    # nothing invented: every point of the paths lies on the font's lines, or on a bridge shorter than 0.5 units
    assert _distance_to_polylines(_samples(paths), ink).max() <= 0.5 + 1e-9
    # no more paths than the font has strokes, and at least as long as its ink
    assert 1 <= len(paths) <= len(strokes)
    length = sum(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in paths)
    assert length >= sum(float(np.linalg.norm(np.diff(s, axis=0), axis=1).sum()) for s in ink) - 1e-9


@pytest.mark.parametrize(
    ("char", "paths"),
    [("I", 1), ("T", 1), ("E", 1), ("H", 1), ("A", 1), ("K", 1), ("X", 1), ("#", 1), ("i", 2), ("!", 2), ("%", 2)],
)
def test_parts_that_touch_are_one_pen_path(char: str, paths: int) -> None:
    letters, _ = lettering(char)
    assert len(letters[0]) == paths


def test_every_printable_character_is_written_in_every_face() -> None:
    letters, cap = lettering(PRINTABLE)
    assert cap == 21.0 and all(len(p) >= 1 for p in letters)
    partial = set()
    for font in fonts():
        try:
            d = word("Az09!?", font=font)
        except ValueError as exc:  # a face without some of them says which
            assert f"not in font {font!r}" in str(exc)
            partial.add(font)
            continue
        P = np.vstack([s.points for s in d.strokes])
        assert np.isfinite(P).all() and len(d.strokes) >= 6
    assert partial == {"greekc", "greeks", "markers"}  # Z/z missing; markers has 35 symbols


def test_word_size_placement_and_spaces() -> None:
    d = word("ITECH", height=0.03)
    lo, hi = d.bounds()
    assert hi[1] - lo[1] == pytest.approx(0.03, abs=1e-12)  # capitals exactly the letter height
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-12)
    assert 0.12 < hi[0] - lo[0] < 0.16  # about as wide as the hand-made letters were (142.5 mm)
    one, two = word("IT"), word("I  T")
    assert len(one.strokes) == len(two.strokes) == 2
    assert np.ptp(two.strokes[1].points[:, 0] - two.strokes[0].points[0, 0]) == pytest.approx(
        np.ptp(one.strokes[1].points[:, 0] - one.strokes[0].points[0, 0])
    )
    assert two.bounds()[1][0] - two.bounds()[0][0] > one.bounds()[1][0] - one.bounds()[0][0]
    assert word("g").bounds()[0][1] < word("a").bounds()[0][1]  # a descender reaches below the baseline


def test_bad_text_and_faces_are_named() -> None:
    with pytest.raises(ValueError, match="'é' not in font 'futural'"):
        word("caf\u00e9")
    with pytest.raises(ValueError, match="nothing to write"):
        word("   ")
    with pytest.raises(ValueError, match="not a Hershey face; choose one of: futural, "):
        word("ITECH", font="comic")
    with pytest.raises(ValueError, match="height must be 5-200 mm, got 1 mm"):
        word("I", height=0.001)
    with pytest.raises(ValueError, match="force must be above 0 and at most 30 N, got -1 N"):
        word("I", force=-1.0)


def test_the_operator_plans_any_text() -> None:
    """The hand plan over a text with digits, signs and lower case: one contact phase per pen path, in order,
    pressing on the plate along the path."""
    arm = Arm.default()
    d = word("R2-d!", height=0.02)
    plate = PlateConfig()
    plan = schedule(d, plate, arm.fk(arm.home)[:3, 3], np.eye(3), rate=200.0)
    ids = [k for k, _ in itertools.groupby(plan.stroke[plan.stroke >= 0])]
    assert ids == list(range(len(d.strokes)))
    assert np.isfinite(plan.p).all() and plan.duration > 0
    pressing = plan.w > 0.999
    off = (plan.p[pressing] - np.asarray(plate.center)) @ plate.normal()
    assert np.abs(off).max() < 1e-12  # writing happens on the surface


def test_teach_font_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["teach", "--text", "ROBOT", "--font", "comic", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a Hershey face" in err
    assert DEFAULT_FONT == "futural" and DEFAULT_FONT in fonts()
