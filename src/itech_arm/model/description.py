"""The arm as data: the description file and its validation.

The description file (TOML, ``itech_arm.toml`` shipped in this package) is the single source of truth for
every model built by this package: the closed-form kinematics, the URDF export, the Pinocchio dynamics, the
MuJoCo scene and the limits the hardware backend enforces. This module only reads and checks it; the
models are built by the layers above.

Every problem in a file is reported as one :class:`DescriptionError` line naming the file and the field, for
example ``arm.toml: joint[2].limits.lower: expected a number, got 'abc'``.

>>> d = load_description()
>>> d.name
'I-TECH 6-DOF humanoid arm (right arm)'
>>> round(d.LA + d.LF + d.LE, 5)
0.60531
>>> [j.name for j in d.joints][:2]
['shoulder1', 'shoulder2']
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1
DEFAULT_FILE = "itech_arm.toml"


class DescriptionError(ValueError):
    """A description file is missing a field or holds an invalid value (one line: file, field, problem)."""


@dataclass(frozen=True)
class DHRow:
    """One row of Craig's modified DH table: ``alpha_{i-1}`` (rad), ``a_{i-1}`` (m), ``d_i`` (m)."""

    alpha: float
    a: float
    d: float


@dataclass(frozen=True)
class Actuator:
    """A joint's motor and Harmonic Drive gear. Torques in Nm, inertia in kg m^2, speeds in rad/s."""

    key: str
    motor: str
    gear: str
    ratio: float
    motor_continuous_torque: float
    motor_peak_torque: float
    torque_constant: float
    rotor_inertia: float
    gear_rated_torque: float
    gear_repeated_peak_torque: float
    gear_momentary_peak_torque: float
    torque_limit: float
    velocity_limit: float
    acceleration_limit: float
    encoder_counts: int

    @property
    def armature(self) -> float:
        """Rotor inertia reflected through the gear, ``J_rotor * ratio**2`` (kg m^2 at the joint)."""
        return self.rotor_inertia * self.ratio**2

    @property
    def motor_torque_at_joint(self) -> float:
        """The motor's continuous torque times the gear ratio (Nm at the joint)."""
        return self.motor_continuous_torque * self.ratio


@dataclass(frozen=True)
class Joint:
    """A revolute joint: its DH row, limits (rad), actuator and friction (Coulomb Nm, viscous Nm s/rad)."""

    name: str
    dh: DHRow
    lower: float
    upper: float
    actuator: Actuator
    coulomb: float
    viscous: float


@dataclass(frozen=True)
class Link:
    """The body moved by a joint: mass (kg), centre of mass (m, link frame), inertia about it (kg m^2)."""

    name: str
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # Ixx, Iyy, Izz, Ixy, Ixz, Iyz

    def inertia_matrix(self) -> FloatArray:
        """The 3x3 inertia tensor about the centre of mass, in the link frame."""
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class Sensor:
    """The wrist force/torque sensor (ATI Mini45 by default). Offset in m along -y6 from the wrist point."""

    model: str
    offset: float
    mass: float
    diameter: float
    height: float
    force_range: tuple[float, float, float]
    torque_range: tuple[float, float, float]
    force_noise: float
    torque_noise: float
    counts_per_force: float
    counts_per_torque: float


@dataclass(frozen=True)
class Pen:
    """The pen: from the sensor's tool-side face to the tool point E. Mass in kg, radius in m."""

    mass: float
    radius: float


@dataclass(frozen=True)
class Mounting:
    """Where frame 0 sits on the body: position (m) and rotation (columns x0, y0, z0 in the body frame)."""

    position: tuple[float, float, float]
    rotation: FloatArray
    gravity_body: tuple[float, float, float]

    @property
    def gravity(self) -> FloatArray:
        """Gravity expressed in frame 0 (m/s^2)."""
        return np.asarray(self.rotation.T @ np.asarray(self.gravity_body), dtype=np.float64)


@dataclass(frozen=True)
class Driver:
    """The Keler motor driver's electrical limits."""

    supply_voltage: float
    max_current: float


@dataclass(frozen=True)
class ArmDescription:
    """Everything the description file says about the arm. See ``itech_arm.toml`` for the sources."""

    name: str
    source: str
    LA: float
    LF: float
    LE: float
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    tool_translation: tuple[float, float, float]
    tool_rpy: tuple[float, float, float]
    sensor: Sensor
    pen: Pen
    mounting: Mounting
    home: tuple[float, ...]
    driver: Driver

    @property
    def dh(self) -> tuple[DHRow, ...]:
        """The modified DH table (Table 1), one row per joint."""
        return tuple(j.dh for j in self.joints)

    @property
    def lower(self) -> FloatArray:
        """Lower joint limits (rad)."""
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> FloatArray:
        """Upper joint limits (rad)."""
        return np.array([j.upper for j in self.joints])

    @property
    def velocity_limits(self) -> FloatArray:
        """Joint velocity limits (rad/s)."""
        return np.array([j.actuator.velocity_limit for j in self.joints])

    @property
    def acceleration_limits(self) -> FloatArray:
        """Joint acceleration limits (rad/s^2) used by trajectory planning."""
        return np.array([j.actuator.acceleration_limit for j in self.joints])

    @property
    def torque_limits(self) -> FloatArray:
        """Joint torque limits (Nm)."""
        return np.array([j.actuator.torque_limit for j in self.joints])

    @property
    def armature(self) -> FloatArray:
        """Reflected rotor inertias, ``J_rotor * ratio**2`` (kg m^2)."""
        return np.array([j.actuator.armature for j in self.joints])

    @property
    def pen_length(self) -> float:
        """Length of the pen from the sensor's tool face to the tool point (m)."""
        return self.LE - self.sensor.offset - self.sensor.height

    def tool_transform(self) -> FloatArray:
        """``T_E^6`` (Eq. 3): the tool frame in link frame 6, a 4x4 homogeneous transform."""
        r, p, y = self.tool_rpy
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        T = np.eye(4)
        T[:3, :3] = [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
        T[:3, 3] = self.tool_translation
        return T


@dataclass(frozen=True)
class Bound:
    """The allowed values of a numeric field: ``lo`` to ``hi`` in ``unit`` (``lo`` itself excluded when
    ``lo_open``), whole numbers only when ``integer``. Wide: they catch typos and sign slips, not design choices."""

    unit: str
    lo: float
    hi: float
    lo_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        """The range in words, e.g. ``positive and at most 5 m``.

        >>> Bound("m", 0.0, 5.0, lo_open=True).describe(), Bound("Nm", 0.0, 1e4).describe()
        ('positive and at most 5 m', 'between 0 and 10,000 Nm')
        """
        u = f" {self.unit}" if self.unit else ""
        if self.lo == 0 and self.lo_open:
            text = f"positive and at most {_num(self.hi)}{u}"
        else:
            text = f"between {_num(self.lo)} and {_num(self.hi)}{u}"
        return ("a whole number, " if self.integer else "") + text

    def __contains__(self, x: float) -> bool:
        above = x > self.lo if self.lo_open else x >= self.lo
        return above and x <= self.hi and (not self.integer or float(x).is_integer())


def _num(x: float) -> str:
    return f"{x:,.0f}" if float(x).is_integer() and abs(x) >= 1e4 else f"{x:.6g}"


_TURN = 2 * math.pi
LENGTH = Bound("m", 0.0, 5.0, lo_open=True)  # LA, LF, LE
POSITION = Bound("m", -5.0, 5.0)  # DH a and d, centres of mass, tool translation, mounting position
ANGLE = Bound("rad", -_TURN, _TURN)  # DH alpha, joint limits, tool rpy, home pose
LINK_MASS = Bound("kg", 0.0, 1000.0, lo_open=True)
PART_MASS = Bound("kg", 0.0, 100.0)  # sensor, pen (0: massless)
INERTIA = Bound("kg m^2", -100.0, 100.0)  # products may be negative; the tensor is checked as a whole
COULOMB = Bound("Nm", 0.0, 10_000.0)
VISCOUS = Bound("Nm s/rad", 0.0, 10_000.0)
RATIO = Bound("motor turns per joint turn", 0.0, 100_000.0, lo_open=True)
TORQUE = Bound("Nm", 0.0, 100_000.0, lo_open=True)
TORQUE_CONSTANT = Bound("Nm/A", 0.0, 100.0, lo_open=True)
ROTOR_INERTIA = Bound("kg m^2", 0.0, 10.0)
VELOCITY = Bound("rad/s", 0.0, 1000.0, lo_open=True)
ACCELERATION = Bound("rad/s^2", 0.0, 100_000.0, lo_open=True)
ENCODER = Bound("counts per motor turn", 0.0, 2.0**31, lo_open=True, integer=True)
SENSOR_OFFSET = Bound("m", 0.0, 1.0)
SENSOR_SIZE = Bound("m", 0.0, 1.0, lo_open=True)
FORCE_RANGE = Bound("N", 0.0, 100_000.0, lo_open=True)
TORQUE_RANGE = Bound("Nm", 0.0, 10_000.0, lo_open=True)
FORCE_NOISE = Bound("N", 0.0, 100.0)
TORQUE_NOISE = Bound("Nm", 0.0, 10.0)
COUNTS_PER_FORCE = Bound("counts/N", 0.0, 1e12, lo_open=True)
COUNTS_PER_TORQUE = Bound("counts/Nm", 0.0, 1e12, lo_open=True)
PEN_RADIUS = Bound("m", 0.0, 0.1, lo_open=True)
ROTATION_ENTRY = Bound("", -1.0 - 1e-9, 1.0 + 1e-9)
GRAVITY = Bound("m/s^2", -100.0, 100.0)
VOLTAGE = Bound("V", 0.0, 1000.0, lo_open=True)
CURRENT = Bound("A", 0.0, 1000.0, lo_open=True)

# The keys each table may hold: anything else is a typo (or a field this version does not know) and is refused.
_KEYS: dict[str, tuple[str, ...]] = {
    "": ("format", "name", "geometry", "actuator", "joint", "link", "tool", "sensor", "pen", "mounting", "home",
         "driver"),
    "geometry": ("LA", "LF", "LE"),
    "actuator": tuple(f.name for f in fields(Actuator) if f.name != "key"),
    "joint": ("name", "dh", "limits", "actuator", "friction"),
    "dh": ("alpha", "a", "d"),
    "limits": ("lower", "upper"),
    "friction": ("coulomb", "viscous"),
    "link": tuple(f.name for f in fields(Link)),
    "tool": ("translation", "rpy"),
    "sensor": tuple(f.name for f in fields(Sensor)),
    "pen": tuple(f.name for f in fields(Pen)),
    "mounting": tuple(f.name for f in fields(Mounting)),
    "home": ("q",),
    "driver": tuple(f.name for f in fields(Driver)),
}  # fmt: skip


class _Reader:
    """Typed access to a parsed TOML document with errors that name the file and the field."""

    def __init__(self, source: str, lengths: dict[str, float] | None = None) -> None:
        self.source = source
        self.lengths = lengths or {}

    def fail(self, field: str, problem: str) -> DescriptionError:
        return DescriptionError(f"{self.source}: {field}: {problem}" if field else f"{self.source}: {problem}")

    def keys(self, table: Any, field: str, kind: str) -> None:
        """Refuse keys that ``kind`` tables do not have, naming the closest known one."""
        if not isinstance(table, dict):
            raise self.fail(field, "expected a table")
        known = _KEYS[kind]
        for key in table:
            if key not in known:
                import difflib  # a typo's hint only: not loaded for a valid file

                close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
                hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
                raise self.fail(field, f"unknown key {key!r} ({hint})")

    def get(self, table: dict[str, Any], key: str, field: str) -> Any:
        if not isinstance(table, dict):
            raise self.fail(field, "expected a table")
        if key not in table:
            raise self.fail(f"{field}.{key}" if field else key, "missing")
        return table[key]

    def number(self, table: dict[str, Any], key: str, field: str, bound: Bound, *, allow_length: bool = False) -> float:
        name = f"{field}.{key}" if field else key
        value = self.get(table, key, field)
        return self.as_number(value, name, bound, allow_length=allow_length)

    def as_number(self, value: Any, name: str, bound: Bound, *, allow_length: bool = False) -> float:
        unit = f" {bound.unit}" if bound.unit else ""
        if allow_length and isinstance(value, str):
            sign, key = 1.0, value.strip()
            if key.startswith("-"):
                sign, key = -1.0, key[1:].strip()
            if key not in self.lengths:
                raise self.fail(name, f"unknown length {value!r} (known: {', '.join(sorted(self.lengths))})")
            x = sign * self.lengths[key]
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"expected a number in{unit or ' plain units'}, got {value!r}")
        else:
            x = float(value)
        if not math.isfinite(x):
            raise self.fail(name, f"must be a finite number{unit}, got {value!r}")
        if x not in bound:
            raise self.fail(name, f"must be {bound.describe()}, got {value!r}{unit}")
        return x

    def vector(
        self, table: dict[str, Any], key: str, field: str, n: int, bound: Bound, *, allow_length: bool = False
    ) -> tuple[float, ...]:
        name = f"{field}.{key}" if field else key
        value = self.get(table, key, field)
        if not isinstance(value, list) or len(value) != n:
            unit = f" ({bound.unit})" if bound.unit else ""
            raise self.fail(name, f"expected a list of {n} numbers{unit}, got {value!r}")
        return tuple(self.as_number(v, f"{name}[{i}]", bound, allow_length=allow_length) for i, v in enumerate(value))

    def string(self, table: dict[str, Any], key: str, field: str) -> str:
        value = self.get(table, key, field)
        if not isinstance(value, str) or not value:
            raise self.fail(f"{field}.{key}" if field else key, f"expected a non-empty string, got {value!r}")
        return value

    def table(self, table: dict[str, Any], key: str, field: str = "", kind: str | None = None) -> dict[str, Any]:
        value = self.get(table, key, field)
        name = f"{field}.{key}" if field else key
        if not isinstance(value, dict):
            raise self.fail(name, "expected a table")
        self.keys(value, name, kind or key)
        return value


def _actuator(r: _Reader, key: str, t: dict[str, Any]) -> Actuator:
    f = f"actuator.{key}"
    r.keys(t, f, "actuator")
    a = Actuator(
        key=key,
        motor=r.string(t, "motor", f),
        gear=r.string(t, "gear", f),
        ratio=r.number(t, "ratio", f, RATIO),
        motor_continuous_torque=r.number(t, "motor_continuous_torque", f, TORQUE),
        motor_peak_torque=r.number(t, "motor_peak_torque", f, TORQUE),
        torque_constant=r.number(t, "torque_constant", f, TORQUE_CONSTANT),
        rotor_inertia=r.number(t, "rotor_inertia", f, ROTOR_INERTIA),
        gear_rated_torque=r.number(t, "gear_rated_torque", f, TORQUE),
        gear_repeated_peak_torque=r.number(t, "gear_repeated_peak_torque", f, TORQUE),
        gear_momentary_peak_torque=r.number(t, "gear_momentary_peak_torque", f, TORQUE),
        torque_limit=r.number(t, "torque_limit", f, TORQUE),
        velocity_limit=r.number(t, "velocity_limit", f, VELOCITY),
        acceleration_limit=r.number(t, "acceleration_limit", f, ACCELERATION),
        encoder_counts=int(r.number(t, "encoder_counts", f, ENCODER)),
    )
    if a.torque_limit > a.gear_repeated_peak_torque:
        raise r.fail(
            f"{f}.torque_limit",
            f"{a.torque_limit} Nm exceeds the gear's repeated peak torque {a.gear_repeated_peak_torque} Nm",
        )
    return a


def _inertia_ok(values: tuple[float, ...]) -> bool:
    ixx, iyy, izz, ixy, ixz, iyz = values
    I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    ev = np.linalg.eigvalsh(I)
    if ev[0] < -1e-15:
        return False
    a, b, c = sorted(ev)
    return bool(a + b >= c - 1e-12)  # the triangle inequality of physical inertia tensors


def parse_description(doc: dict[str, Any], source: str) -> ArmDescription:
    """Validate a parsed description document and build an :class:`ArmDescription`.

    Every key must be one the format knows (a typo is named with the closest known key), every number lies in
    its field's range (:class:`Bound`), and the whole is consistent (limits ordered, home within them,
    physical inertias, torque limits within the gears' ratings). The first problem raises
    :class:`DescriptionError` as one line: ``file: field: problem``.
    """
    r = _Reader(source)
    r.keys(doc, "", "")
    fmt = r.get(doc, "format", "")
    if fmt != FORMAT_VERSION:
        raise r.fail("format", f"unsupported format {fmt!r}; this version reads format {FORMAT_VERSION}")
    name = r.string(doc, "name", "")
    geo = r.table(doc, "geometry")
    lengths = {k: r.number(geo, k, "geometry", LENGTH) for k in ("LA", "LF", "LE")}
    r.lengths = lengths

    acts_t = r.get(doc, "actuator", "")
    if not isinstance(acts_t, dict) or not acts_t:
        raise r.fail("actuator", "expected [actuator.NAME] tables, one per kind of drive")
    actuators = {k: _actuator(r, k, v) for k, v in acts_t.items()}

    joints_t = r.get(doc, "joint", "")
    if not isinstance(joints_t, list) or len(joints_t) != 6:
        raise r.fail("joint", f"expected 6 [[joint]] tables, got {len(joints_t) if isinstance(joints_t, list) else 0}")
    joints: list[Joint] = []
    for i, jt in enumerate(joints_t):
        f = f"joint[{i + 1}]"
        r.keys(jt, f, "joint")
        dh_t = r.table(jt, "dh", f)
        dh = DHRow(
            alpha=r.number(dh_t, "alpha", f"{f}.dh", ANGLE),
            a=r.number(dh_t, "a", f"{f}.dh", POSITION, allow_length=True),
            d=r.number(dh_t, "d", f"{f}.dh", POSITION, allow_length=True),
        )
        lim = r.table(jt, "limits", f)
        lo, hi = r.number(lim, "lower", f"{f}.limits", ANGLE), r.number(lim, "upper", f"{f}.limits", ANGLE)
        if not lo < hi:
            raise r.fail(f"{f}.limits", f"lower ({lo}) must be below upper ({hi}) rad")
        if hi - lo > 2 * math.pi + 1e-9:
            raise r.fail(f"{f}.limits", f"range {hi - lo:.4f} rad exceeds one turn ({2 * math.pi:.4f} rad)")
        akey = r.string(jt, "actuator", f)
        if akey not in actuators:
            raise r.fail(f"{f}.actuator", f"unknown actuator {akey!r} (defined: {', '.join(actuators)})")
        fr = r.table(jt, "friction", f)
        joints.append(
            Joint(
                name=r.string(jt, "name", f),
                dh=dh,
                lower=lo,
                upper=hi,
                actuator=actuators[akey],
                coulomb=r.number(fr, "coulomb", f"{f}.friction", COULOMB),
                viscous=r.number(fr, "viscous", f"{f}.friction", VISCOUS),
            )
        )
    if len({j.name for j in joints}) != 6:
        raise r.fail("joint", "joint names must be unique")

    links_t = r.get(doc, "link", "")
    if not isinstance(links_t, list) or len(links_t) != 6:
        raise r.fail("link", "expected 6 [[link]] tables, one per joint")
    links: list[Link] = []
    for i, lt in enumerate(links_t):
        f = f"link[{i + 1}]"
        r.keys(lt, f, "link")
        inertia = r.vector(lt, "inertia", f, 6, INERTIA)
        if not _inertia_ok(inertia):
            raise r.fail(
                f"{f}.inertia",
                f"not a physical inertia tensor (positive semi-definite, triangle rule), got {list(inertia)} kg m^2",
            )
        com = r.vector(lt, "com", f, 3, POSITION)
        links.append(
            Link(
                name=r.string(lt, "name", f),
                mass=r.number(lt, "mass", f, LINK_MASS),
                com=(com[0], com[1], com[2]),
                inertia=(inertia[0], inertia[1], inertia[2], inertia[3], inertia[4], inertia[5]),
            )
        )

    tool = r.table(doc, "tool")
    tt = r.vector(tool, "translation", "tool", 3, POSITION, allow_length=True)
    trpy = r.vector(tool, "rpy", "tool", 3, ANGLE)

    st = r.table(doc, "sensor")
    fr3 = r.vector(st, "force_range", "sensor", 3, FORCE_RANGE)
    tr3 = r.vector(st, "torque_range", "sensor", 3, TORQUE_RANGE)
    sensor = Sensor(
        model=r.string(st, "model", "sensor"),
        offset=r.number(st, "offset", "sensor", SENSOR_OFFSET),
        mass=r.number(st, "mass", "sensor", PART_MASS),
        diameter=r.number(st, "diameter", "sensor", SENSOR_SIZE),
        height=r.number(st, "height", "sensor", SENSOR_SIZE),
        force_range=(fr3[0], fr3[1], fr3[2]),
        torque_range=(tr3[0], tr3[1], tr3[2]),
        force_noise=r.number(st, "force_noise", "sensor", FORCE_NOISE),
        torque_noise=r.number(st, "torque_noise", "sensor", TORQUE_NOISE),
        counts_per_force=r.number(st, "counts_per_force", "sensor", COUNTS_PER_FORCE),
        counts_per_torque=r.number(st, "counts_per_torque", "sensor", COUNTS_PER_TORQUE),
    )
    pt = r.table(doc, "pen")
    pen = Pen(mass=r.number(pt, "mass", "pen", PART_MASS), radius=r.number(pt, "radius", "pen", PEN_RADIUS))

    mt = r.table(doc, "mounting")
    rot_v = r.get(mt, "rotation", "mounting")
    if not (
        isinstance(rot_v, list) and len(rot_v) == 3 and all(isinstance(row, list) and len(row) == 3 for row in rot_v)
    ):
        raise r.fail("mounting.rotation", f"expected a 3x3 list of numbers, got {rot_v!r}")
    rot = np.array(
        [
            [r.as_number(x, f"mounting.rotation[{i}][{k}]", ROTATION_ENTRY) for k, x in enumerate(row)]
            for i, row in enumerate(rot_v)
        ]
    )
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-9) or np.linalg.det(rot) < 0:
        raise r.fail("mounting.rotation", "not a rotation matrix (orthonormal, determinant +1)")
    mpos = r.vector(mt, "position", "mounting", 3, POSITION)
    g = r.vector(mt, "gravity_body", "mounting", 3, GRAVITY)
    mounting = Mounting(position=(mpos[0], mpos[1], mpos[2]), rotation=rot, gravity_body=(g[0], g[1], g[2]))

    home = r.vector(r.table(doc, "home"), "q", "home", 6, ANGLE)
    for i, (qh, j) in enumerate(zip(home, joints, strict=True)):
        if not j.lower <= qh <= j.upper:
            raise r.fail(f"home.q[{i}]", f"{qh} rad is outside joint {j.name}'s limits [{j.lower}, {j.upper}] rad")

    dt = r.table(doc, "driver")
    driver = Driver(
        supply_voltage=r.number(dt, "supply_voltage", "driver", VOLTAGE),
        max_current=r.number(dt, "max_current", "driver", CURRENT),
    )
    desc = ArmDescription(
        name=name,
        source=source,
        LA=lengths["LA"],
        LF=lengths["LF"],
        LE=lengths["LE"],
        joints=tuple(joints),
        links=tuple(links),
        tool_translation=(tt[0], tt[1], tt[2]),
        tool_rpy=(trpy[0], trpy[1], trpy[2]),
        sensor=sensor,
        pen=pen,
        mounting=mounting,
        home=home,
        driver=driver,
    )
    if desc.pen_length <= 0:
        raise r.fail(
            "sensor.offset",
            f"{sensor.offset} m plus the sensor's height {sensor.height} m leaves no room for a pen before the tool "
            f"point (LE = {desc.LE} m)",
        )
    return desc


def load_description(path: str | Path | None = None) -> ArmDescription:
    """Read and validate a description file; ``None`` reads the I-TECH arm shipped with the package.

    Raises :class:`DescriptionError` (a ``ValueError``) naming the file and the field on any problem.
    """
    if path is None:
        # Beside this module (package data, installed as a file): importlib.resources would find the same file
        # but imports tempfile, zipfile and its readers at every start of every command (15-20 ms of CPU here).
        text = Path(__file__).with_name(DEFAULT_FILE).read_text(encoding="utf-8")
        source = DEFAULT_FILE
    else:
        p = Path(path)
        source = str(p)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise DescriptionError(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DescriptionError(f"{source}: not valid TOML: {exc}") from None
    return parse_description(doc, source)
