"""Demonstrations for kinesthetic teaching: what the operator writes, and when.

A :class:`Demonstration` is a sequence of strokes on the plate, each a polyline in plate coordinates (u to the
right along z0, v up along -x0 for the shipped plate; metres) with the force the operator presses with. Shipped:
any text in a Hershey single-stroke face, letter by letter (strokes in contact, moves in the air between them),
and a star (Fig. 9); a user's own path from CSV or SVG. :func:`schedule` turns one into the operator's plan over
time: where the hand pulls the pen, and how hard it presses.
"""

from __future__ import annotations

import csv
import functools
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.sim.scene import PlateConfig
from itech_arm.trajectory.profiles import quintic

FloatArray = NDArray[np.float64]

# Text is written in the Hershey fonts (A. V. Hershey, U.S. National Bureau of Standards, 1967; the .jhf format
# by James Hurt), single-stroke engraving faces, as shipped by the PyPI package Hershey-Fonts.
DEFAULT_FONT = "futural"  # Hershey's simplex roman: one line per stroke, the plainest hand
_JOIN_TOL = 0.5  # font units (a letter is 21 tall): a stroke's end this close to another stroke touches it


def fonts() -> tuple[str, ...]:
    """The Hershey faces ``word`` and ``--font`` choose among (``futural`` first, the default).

    >>> fonts()[0], "scripts" in fonts(), len(fonts())
    ('futural', True, 32)
    """
    from HersheyFonts import HersheyFonts

    return tuple(HersheyFonts().default_font_names)


@functools.lru_cache(maxsize=4)
def _font(name: str) -> Any:
    from HersheyFonts import HersheyFonts

    if name not in fonts():
        raise ValueError(f"font {name!r} is not a Hershey face; choose one of: {', '.join(fonts())}")
    f = HersheyFonts()
    f.load_default_font(name)
    return f


def _join(strokes: list[FloatArray], tol: float = _JOIN_TOL) -> list[FloatArray]:
    """The font's strokes of one glyph as few continuous pen paths: strokes that touch or cross (within
    ``tol``, font units) become one path. Each path begins where a person begins a letter, at its topmost end
    (the leftmost of equals; a closed shape where the font's stroke does), and retraces the least length from
    there (an open route inspection: the other odd nodes, all but the path's far end, paired along shortest
    routes; then an Euler path). Strokes that do not touch stay separate.

    >>> paths = _join([np.array([[0.0, 0.0], [0.0, 21.0]]), np.array([[-7.0, 21.0], [7.0, 21.0]])])  # a T
    >>> len(paths), float(np.linalg.norm(np.diff(paths[0], axis=0), axis=1).sum())  # one path, 7 retraced
    (1, 42.0)
    """
    import networkx as nx

    segs = [(a, b) for s in strokes for a, b in itertools.pairwise(s) if np.linalg.norm(b - a) > 1e-9]
    if not segs:
        return [s[:1].copy() for s in strokes[:1]] if strokes else []
    A = np.array([a for a, _ in segs])
    D = np.array([b for _, b in segs]) - A
    eps = 1e-9
    # a stroke's end on (or within tol of) another segment: a T-junction, cut there (and bridged if off it)
    P = np.vstack([A, A + D])
    T = np.einsum("ijk,ik->ij", P[None, :, :] - A[:, None, :], D) / np.einsum("ik,ik->i", D, D)[:, None]
    feet = A[:, None, :] + T[..., None] * D[:, None, :]
    off = np.linalg.norm(P[None, :, :] - feet, axis=2)
    touch = (T > eps) & (T < 1 - eps) & (off <= tol)
    # proper crossings of two segments: cut both
    cross = D[:, None, 0] * D[None, :, 1] - D[:, None, 1] * D[None, :, 0]
    W = A[None, :, :] - A[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        Tc = (W[..., 0] * D[None, :, 1] - W[..., 1] * D[None, :, 0]) / cross
        Uc = (W[..., 0] * D[:, None, 1] - W[..., 1] * D[:, None, 0]) / cross
    crossing = (np.abs(cross) > 1e-12) & (Tc > eps) & (Tc < 1 - eps) & (Uc > eps) & (Uc < 1 - eps)
    nodes: list[FloatArray] = []
    index: dict[tuple[float, float], int] = {}

    def node(p: FloatArray) -> int:
        key = (round(float(p[0]), 6) + 0.0, round(float(p[1]), 6) + 0.0)
        if key not in index:
            index[key] = len(nodes)
            nodes.append(np.asarray(p, dtype=np.float64))
        return index[key]

    G = nx.MultiGraph()

    def edge(m: int, n: int) -> None:
        if m != n:
            G.add_edge(m, n, length=float(np.linalg.norm(nodes[m] - nodes[n])))

    for i in range(len(segs)):
        ts = sorted({0.0, 1.0, *T[i, touch[i]].tolist(), *Tc[i, crossing[i]].tolist()})
        for m, n in itertools.pairwise([node(A[i] + t * D[i]) for t in ts]):
            edge(m, n)
        for k in np.flatnonzero(touch[i] & (off[i] > 1e-6)):
            edge(node(P[k]), node(feet[i, k]))
    first = [node(a) for a, _ in segs]  # where the font's strokes start, in its order
    paths: list[tuple[int, FloatArray]] = []
    for comp in nx.connected_components(G):
        H = nx.MultiGraph(G.subgraph(comp))
        origin = min((k for k, n in enumerate(first) if n in comp), default=0)
        start = first[origin]
        odd = [n for n in H if H.degree(n) % 2]
        if odd:  # begin where a person does: the topmost end, the leftmost of equals
            start = min(odd, key=lambda n: (-round(float(nodes[n][1]), 6), float(nodes[n][0])))
        rest = [n for n in odd if n != start]
        if len(rest) > 1:  # pair all but one of the others (the path's far end) along shortest routes
            K = nx.Graph()
            dist = {n: nx.single_source_dijkstra(H, n, weight="length") for n in rest}
            for m, n in itertools.combinations(rest, 2):
                K.add_edge(m, n, weight=dist[m][0][n])
            for n in rest:
                K.add_edge(n, "end", weight=0.0)
            for m, n in nx.min_weight_matching(K):
                if "end" in (m, n):
                    continue
                for x, y in itertools.pairwise(dist[m][1][n]):
                    H.add_edge(x, y, length=float(np.linalg.norm(nodes[x] - nodes[y])))
        walk = [start] + [v for _, v in nx.eulerian_path(H, source=start)]
        paths.append((origin, np.array([nodes[n] for n in walk])))
    return [p for _, p in sorted(paths, key=lambda x: x[0])]


def lettering(text: str, font: str = DEFAULT_FONT, spacing: float = 0.3) -> tuple[list[list[FloatArray]], float]:
    """Pen paths of ``text`` in a Hershey face, per character (spaces give none), in font units with y up and
    the baseline at 0, ``spacing`` cap heights of extra space after each character; and the cap height.

    >>> letters, cap = lettering("IT")
    >>> [len(p) for p in letters], cap
    ([1, 1], 21.0)
    """
    f = _font(font)
    glyphs = f.all_glyphs
    missing = sorted(
        {c for c in text if c != " " and (c not in glyphs or not any(len(s) >= 2 for s in glyphs[c].strokes))}
    )
    if missing:
        raise ValueError(
            f"word: {', '.join(map(repr, missing))} not in font {font!r} (most faces have printable ASCII)"
        )
    out: list[list[FloatArray]] = []
    x = 0.0
    cap = None
    for c in text:
        g = glyphs[c]
        cap = cap or float(g.base_line - g.cap_line)
        strokes = [np.array([(x - g.left_offset + px, -py) for px, py in s], dtype=np.float64) for s in g.strokes]
        out.append(_join([s for s in strokes if len(s)]) if c != " " else [])
        x += g.char_width + spacing * (cap or 21.0)
    return out, cap or 21.0


@dataclass(frozen=True)
class Stroke:
    """One stroke in contact: a polyline ``points (N, 2)`` in plate coordinates (m) and the press force (N)."""

    points: FloatArray
    force: float

    @property
    def length(self) -> float:
        """Path length (m)."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


@dataclass(frozen=True)
class Demonstration:
    """Strokes to write, in plate coordinates centred on the plate's centre."""

    name: str
    strokes: tuple[Stroke, ...]

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` corners of the strokes (m)."""
        P = np.vstack([s.points for s in self.strokes])
        return P.min(axis=0), P.max(axis=0)

    def placed(self, center: tuple[float, float] = (0.0, 0.0)) -> Demonstration:
        """Moved so that its bounding box is centred on ``center`` (plate coordinates, m)."""
        lo, hi = self.bounds()
        shift = np.asarray(center) - (lo + hi) / 2
        return Demonstration(self.name, tuple(Stroke(s.points + shift, s.force) for s in self.strokes))


def word(
    text: str = "ITECH",
    height: float = 0.03,
    force: float = 2.5,
    spacing: float = 0.3,
    font: str = DEFAULT_FONT,
) -> Demonstration:
    """A word (any printable ASCII text) in a Hershey face, capitals ``height`` (m) tall, each letter's strokes
    joined into as few continuous pen paths as touch (a T, an E, an H: one each; an i: two), the letters
    advanced by the font's widths plus ``spacing * height``, pressed with ``force`` (N), centred on the plate.

    >>> d = word("IT")
    >>> len(d.strokes), round(d.strokes[0].length, 3)
    (2, 0.03)
    >>> len(word("ITECH").strokes), len(word("Hi!").strokes)
    (5, 5)
    """
    if not (0.005 <= height <= 0.2):
        raise ValueError(f"word: height must be 5-200 mm, got {height * 1000:g} mm")
    if not (0 < force <= 30):
        raise ValueError(f"word: force must be above 0 and at most 30 N, got {force:g} N")
    if not text.strip():
        raise ValueError(f"word: nothing to write in {text!r}")
    letters, cap = lettering(text, font, spacing)
    s = height / cap
    strokes = [Stroke(_densify(p * s, height / 20), force) for paths in letters for p in paths if len(p) >= 2]
    return Demonstration(f"word {text}" + ("" if font == DEFAULT_FONT else f" ({font})"), tuple(strokes)).placed()


def star(radius: float = 0.06, force: float = 2.5, center: tuple[float, float] = (0.0, 0.0)) -> Demonstration:
    """A five-pointed star (Fig. 9) drawn as one continuous stroke through its points, ``radius`` (m).

    >>> d = star(0.05)
    >>> len(d.strokes), d.strokes[0].points.shape[1]
    (1, 2)
    """
    if not (0.005 <= radius <= 0.25) or not (0 < force <= 30):
        raise ValueError("star: radius must be 5-250 mm and force 0-30 N")
    angles = math.pi / 2 + np.arange(6) * 4 * math.pi / 5
    pts = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1) + np.asarray(center)
    return Demonstration(f"star r={radius * 1000:.0f} mm", (Stroke(_densify(pts, radius / 20), force),))


def from_csv(path: str | Path, force: float = 2.5) -> Demonstration:
    """Strokes from a CSV with columns ``u, v`` (m) and optionally ``stroke`` (an id; a new id starts a new
    stroke) and ``force`` (N, per stroke: the first row of each stroke counts)."""
    p = Path(path)
    try:
        with p.open(encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ValueError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not rows or not {"u", "v"} <= set(rows[0]):
        raise ValueError(f"{p}: needs a header with columns u, v (and optionally stroke, force)")
    strokes: list[Stroke] = []
    cur: list[tuple[float, float]] = []
    cur_id, cur_force = None, force
    for i, r in enumerate(rows, start=2):
        try:
            u, v = float(r["u"]), float(r["v"])
            sid = r.get("stroke") or "0"
            fz = float(r["force"]) if r.get("force") else force
        except (TypeError, ValueError):
            raise ValueError(f"{p}: line {i}: u, v and force must be numbers") from None
        if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(fz)):
            raise ValueError(f"{p}: line {i}: values must be finite")
        if sid != cur_id and cur:
            strokes.append(Stroke(np.array(cur), cur_force))
            cur = []
        if not cur:
            cur_force = fz
        cur_id = sid
        cur.append((u, v))
    if cur:
        strokes.append(Stroke(np.array(cur), cur_force))
    strokes = [s for s in strokes if len(s.points) >= 2]
    if not strokes:
        raise ValueError(f"{p}: no stroke with at least 2 points")
    return Demonstration(p.stem, tuple(Stroke(_densify(s.points, 0.002), s.force) for s in strokes))


def from_svg(path: str | Path, height: float = 0.05, force: float = 2.5) -> Demonstration:
    """Strokes from the ``<path d=...>`` elements of an SVG (every subpath a stroke), scaled so the drawing is
    ``height`` (m) tall (SVG's y axis points down; the drawing is flipped to stand upright)."""
    import xml.etree.ElementTree as ET

    from svg.path import Move, parse_path

    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ValueError(f"{p}: not a readable SVG: {exc}") from None
    ds = [el.get("d", "") for el in root.iter() if el.tag.split("}")[-1] == "path"]
    polylines: list[FloatArray] = []
    for d in ds:
        try:
            path_obj = parse_path(d)
        except Exception as exc:  # svg.path raises several types on malformed data
            raise ValueError(f"{p}: malformed path data: {exc}") from None
        cur: list[complex] = []
        for seg in path_obj:
            if isinstance(seg, Move):
                if len(cur) >= 2:
                    polylines.append(np.array([[z.real, z.imag] for z in cur]))
                cur = [seg.end]
                continue
            n = max(2, int(seg.length() / 1.0) + 1) if seg.length() > 0 else 2
            cur.extend(seg.point(s) for s in np.linspace(0, 1, n)[1:])
        if len(cur) >= 2:
            polylines.append(np.array([[z.real, z.imag] for z in cur]))
    if not polylines:
        raise ValueError(f"{p}: no <path> with drawable segments")
    P = np.vstack(polylines)
    span = float(P[:, 1].max() - P[:, 1].min()) or float(P[:, 0].max() - P[:, 0].min()) or 1.0
    s = height / span
    strokes = tuple(Stroke(_densify(pl * [s, -s], height / 40), force) for pl in polylines)
    return Demonstration(p.stem, strokes).placed()


def _densify(points: FloatArray, step: float) -> FloatArray:
    """Resample a polyline so that no segment is longer than ``step`` (keeps every corner)."""
    out = [points[0]]
    for a, b in itertools.pairwise(points):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        for k in range(1, n + 1):
            out.append(a + (b - a) * k / n)
    return np.array(out)


@dataclass(frozen=True)
class Timing:
    """How the virtual operator writes: speeds (m/s), hover height (m), times (s)."""

    write_speed: float = 0.04
    travel_speed: float = 0.08
    hover: float = 0.004
    approach_time: float = 1.0
    press_ramp: float = 0.15
    release_ramp: float = 0.12
    lift_time: float = 0.35
    start_hold: float = 0.3
    end_hold: float = 0.3


@dataclass(frozen=True)
class HandPlan:
    """The operator's plan at the control rate, frame 0: where the hand pulls the tool point (``p``, ``v``),
    the normal-force blend ``w`` (0: the hand holds the pen's height; 1: it presses with ``force``), the
    stroke index (-1 in the air), and the surface points the strokes lie on."""

    t: FloatArray
    p: FloatArray
    v: FloatArray
    w: FloatArray
    force: FloatArray
    stroke: NDArray[np.int64]
    normal: FloatArray
    R: FloatArray = field(repr=False)  # the pen orientation the hand holds (tool frame in frame 0)

    @property
    def duration(self) -> float:
        """Length of the plan (s)."""
        return float(self.t[-1])


def plate_point(plate: PlateConfig, uv: FloatArray, offset: float = 0.0) -> FloatArray:
    """Points ``(N, 2)`` in plate coordinates, ``offset`` (m) along the normal from the surface, in frame 0."""
    R = plate.rotation()
    right, up, n = R[:, 2], -R[:, 0], R[:, 1]
    return np.asarray(np.asarray(plate.center) + uv[..., :1] * right + uv[..., 1:2] * up + offset * n, dtype=np.float64)


def schedule(
    demo: Demonstration,
    plate: PlateConfig,
    start: FloatArray,
    R_tool: FloatArray,
    rate: float = 1000.0,
    timing: Timing | None = None,
) -> HandPlan:
    """The operator's plan: from the tool's ``start`` position, travel above each stroke, approach, press,
    write it at ``write_speed``, release, lift, and so on; smooth (quintic) everywhere."""
    tm = timing or Timing()
    n = plate.normal()
    dt = 1.0 / rate
    segs_p: list[FloatArray] = []
    segs_w: list[FloatArray] = []
    segs_f: list[FloatArray] = []
    segs_s: list[FloatArray] = []

    def hold(p: FloatArray, duration: float, w: float, f: float, s: int) -> None:
        k = max(1, int(round(duration * rate)))
        segs_p.append(np.repeat(p[None], k, axis=0))
        segs_w.append(np.full(k, w))
        segs_f.append(np.full(k, f))
        segs_s.append(np.full(k, s))

    def move(a: FloatArray, b: FloatArray, duration: float, w0: float, w1: float, f: float, s: int) -> None:
        k = max(1, int(round(duration * rate)))
        tt = np.arange(1, k + 1) * dt
        x, _, _ = quintic(0.0, 1.0, k * dt, tt)
        segs_p.append(a + np.outer(x, b - a))
        segs_w.append(w0 + (w1 - w0) * x)
        segs_f.append(np.full(k, f))
        segs_s.append(np.full(k, s))

    def travel_time(a: FloatArray, b: FloatArray, speed: float) -> float:
        return max(0.2, 1.875 * float(np.linalg.norm(b - a)) / speed)

    pos = np.asarray(start, dtype=np.float64)
    hold(pos, tm.start_hold, 0.0, 0.0, -1)
    for i, s in enumerate(demo.strokes):
        surf = plate_point(plate, s.points)
        above = surf[0] - tm.hover * n
        move(pos, above, travel_time(pos, above, tm.travel_speed), 0.0, 0.0, 0.0, -1)
        move(above, surf[0], tm.approach_time, 0.0, 0.0, s.force, -1)
        move(surf[0], surf[0], tm.press_ramp, 0.0, 1.0, s.force, i)
        # along the stroke: arc length timed by one quintic over the whole stroke
        L = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(surf, axis=0), axis=1))])
        T = max(0.3, 1.875 * L[-1] / tm.write_speed)
        k = int(round(T * rate))
        sx, _, _ = quintic(0.0, L[-1], k * dt, np.arange(1, k + 1) * dt)
        path = np.stack([np.interp(sx, L, surf[:, j]) for j in range(3)], axis=1)
        segs_p.append(path)
        segs_w.append(np.ones(k))
        segs_f.append(np.full(k, s.force))
        segs_s.append(np.full(k, i))
        move(surf[-1], surf[-1], tm.release_ramp, 1.0, 0.0, s.force, i)
        pos = surf[-1] - tm.hover * n
        move(surf[-1], pos, tm.lift_time, 0.0, 0.0, 0.0, -1)
    hold(pos, tm.end_hold, 0.0, 0.0, -1)
    P = np.vstack(segs_p)
    t = np.arange(len(P), dtype=np.float64) * dt
    V = np.asarray(np.gradient(P, t, axis=0), dtype=np.float64)
    return HandPlan(
        t=t,
        p=P,
        v=V,
        w=np.concatenate(segs_w),
        force=np.concatenate(segs_f),
        stroke=np.concatenate(segs_s).astype(np.int64),
        normal=n,
        R=np.asarray(R_tool, dtype=np.float64),
    )


def shipped(
    name: str, size: float | None = None, force: float = 2.5, text: str = "ITECH", font: str = DEFAULT_FONT
) -> Demonstration:
    """A shipped demonstration by name: ``word`` (letter height ``size``, default 30 mm, in Hershey face
    ``font``) or ``star`` (radius ``size``, default 60 mm)."""
    if name == "word":
        return word(text, height=size or 0.03, force=force, font=font)
    if name == "star":
        return star(radius=size or 0.06, force=force)
    raise ValueError(f"unknown demonstration {name!r}; choose word or star, or give a CSV or SVG file")


def resolve(
    spec: str, *, text: str = "ITECH", size: float | None = None, force: float = 2.5, font: str = DEFAULT_FONT
) -> Demonstration:
    """A demonstration from the command line: ``word`` (``text`` in Hershey face ``font``), ``star``, or a
    ``.csv`` / ``.svg`` file."""
    if spec in ("word", "star"):
        return shipped(spec, size=size, force=force, text=text, font=font)
    p = Path(spec)
    if p.suffix.lower() == ".csv":
        return from_csv(p, force=force)
    if p.suffix.lower() == ".svg":
        return from_svg(p, height=size or 0.05, force=force)
    raise ValueError(f"--demo {spec!r}: give word, star, or a .csv or .svg file")
