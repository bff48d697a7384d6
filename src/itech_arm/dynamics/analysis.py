"""Design analyses on the dynamic model (Section 2.1 of the paper, done there in ANSYS): the torque a trajectory
needs at each joint against the actuator's ratings, the largest payload within them, and holding torques.

Two torques are kept apart, because the motor and the gear are rated differently:

* the **joint torque** ``tau`` (Nm): what the motor must deliver, referred to the joint (motor torque x ratio).
  It is Eq. 27 with each rotor's inertia reflected through its gear (armature ``J_rotor ratio^2``), plus the
  description's friction when asked. It is compared with the motor's torque times the ratio (the paper's 71 Nm
  on joints 1-2), and with what the Keler driver's 5 A can give;
* the **gear torque** ``tau_gear = tau - armature qdd - friction`` (Nm): the part carried through the Harmonic
  Drive's output to the links (the rotor's own inertia and the friction are on the motor side of the teeth).
  It is compared with the gear's rated, repeated-peak and momentary-peak torques.

The mechanical power at a joint is ``P = tau qd`` (W), positive while the motor drives the load.

A payload is a point mass (kg) at the tool point E (Eq. 3) or at the wrist point (the origin of frames 5 and 6);
the paper does not say where its payload sits. :class:`LoadModel` changes it in place, so a bisection over
payloads does not rebuild the model. Everything is in frame 0 of the description (SI units).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.dynamics.model import friction_torque
from itech_arm.kinematics.chain import build_model
from itech_arm.model.description import ArmDescription
from itech_arm.trajectory.profiles import JointPath, Trajectory

FloatArray = NDArray[np.float64]
PayloadPoint = Literal["tool", "wrist"]
PAYLOAD_POINTS: tuple[PayloadPoint, ...] = ("tool", "wrist")
LimitKind = Literal["torque_limit", "driver", "gear_repeated_peak", "gear_momentary_peak"]
LIMIT_KINDS: tuple[LimitKind, ...] = ("torque_limit", "driver", "gear_repeated_peak", "gear_momentary_peak")

PAPER_MAX_TORQUE = 71.0
"""Nm: the maximum torque of motor + Harmonic Drive on shoulder joints 1-2 (paper, Section 2.1)."""
PAPER_TOTAL_MASS = 7.2
"""kg: the first prototype's mass without the end effector (paper, Section 2.2); the modules add up to 8.43."""


# --- where the payload sits, and the mass readings ------------------------------------------------------------
def payload_position(desc: ArmDescription, point: PayloadPoint) -> FloatArray:
    """The payload's position in link frame 6 (m): ``tool`` is the tool point E (the translation of ``T_E^6``,
    Eq. 3); ``wrist`` is the wrist point, the common origin of frames 5 and 6.

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> payload_position(d, "tool").tolist(), payload_position(d, "wrist").tolist()
    ([0.0, -0.16631, 0.0], [0.0, 0.0, 0.0])
    """
    if point == "tool":
        return np.asarray(desc.tool_transform()[:3, 3], dtype=np.float64).copy()
    if point == "wrist":
        return np.zeros(3)
    raise ValueError(f"unknown payload point {point!r}; choose one of {', '.join(PAYLOAD_POINTS)}")


def with_link_mass_total(desc: ArmDescription, total_kg: float) -> ArmDescription:
    """The description with every link's mass and inertia scaled by ``total_kg / sum(link masses)``.

    The centres of mass stay where they are (inside their links), and the tool (sensor, pen) is not scaled: the
    paper's 7.2 kg excludes the end effector. This is the reading "masses consistent with 7.2 kg" of the
    paper's mass figures (SPEC.md 9.2), not a tuning of the model.

    >>> from itech_arm.model import load_description
    >>> d = with_link_mass_total(load_description(), 7.2)
    >>> round(sum(link.mass for link in d.links), 12), d.links[2].com
    (7.2, (0.0, 0.0, -0.12))
    """
    if not (math.isfinite(total_kg) and total_kg > 0):
        raise ValueError(f"total link mass must be a positive number of kg, got {total_kg!r}")
    k = total_kg / sum(link.mass for link in desc.links)
    links = []
    for link in desc.links:
        ixx, iyy, izz, ixy, ixz, iyz = (k * v for v in link.inertia)
        links.append(dataclasses.replace(link, mass=link.mass * k, inertia=(ixx, iyy, izz, ixy, ixz, iyz)))
    return dataclasses.replace(desc, links=tuple(links))


def most_extended_pose(desc: ArmDescription, *, within_limits: bool = True) -> FloatArray:
    """The arm stretched straight out (rad): q = 0, along +z0, horizontal with the shipped mounting (gravity
    along +x0), so that shoulder 2 carries the whole arm on the longest lever.

    q = 0 is singular (theta2 = theta4 = 0) and outside the default limits, which keep theta2 and theta4 at
    5 deg or more; ``within_limits`` clips every joint into its limits, giving (0, 5, 0, 5, 0, 0) deg.

    >>> from itech_arm.model import load_description
    >>> np.round(np.degrees(most_extended_pose(load_description())), 3) + 0.0
    array([0.   , 5.002, 0.   , 5.002, 0.   , 0.   ])
    """
    q = np.zeros(6)
    return np.clip(q, desc.lower, desc.upper) if within_limits else q


def extended_starts(desc: ArmDescription) -> list[FloatArray]:
    """Two starts for the payload analyses, both the most extended pose within the limits (rad): A with
    theta1 = 0, and B turned about the arm's own axis by theta1 as far as its limits allow (175 deg here).

    Stretched along z0, theta1 spins the arm about its own axis without moving it, but flips the sense in which
    shoulder 2 and the elbow swing it: from A a positive theta2 lowers the arm (gravity helps at the start),
    from B it raises it (the motor lifts the payload from the horizontal at full acceleration).

    >>> from itech_arm.model import load_description
    >>> [np.round(np.degrees(q), 1).tolist()[:2] for q in extended_starts(load_description())]
    [[0.0, 5.0], [175.0, 5.0]]
    """
    a = most_extended_pose(desc)
    b = a.copy()
    lo, hi = desc.lower[0], desc.upper[0]
    b[0] = hi if abs(hi) >= abs(lo) else lo
    return [a, b]


def move_target(q0: ArrayLike, stroke: float, lower: ArrayLike, upper: ArrayLike, joints: ArrayLike) -> FloatArray:
    """Where a move of ``stroke`` rad on the selected ``joints`` (indices) ends, starting at ``q0``.

    Each selected joint goes in the direction with more room before its limit (positive on a tie), as far as
    ``stroke`` or that limit; the other joints stay.

    >>> lo, hi = np.full(6, -1.0), np.full(6, 2.0)
    >>> move_target(np.zeros(6), 1.5, lo, hi, [0, 1]).tolist()
    [1.5, 1.5, 0.0, 0.0, 0.0, 0.0]
    >>> move_target(np.full(6, 1.8), 1.5, lo, hi, [2]).tolist()  # little room above: go down
    [1.8, 1.8, 0.30000000000000004, 1.8, 1.8, 1.8]
    """
    q = np.array(q0, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if not (math.isfinite(stroke) and stroke > 0):
        raise ValueError(f"stroke must be a positive angle, got {stroke!r}")
    for j in np.atleast_1d(np.asarray(joints, dtype=int)).tolist():
        up, down = hi[j] - q[j], q[j] - lo[j]
        q[j] = q[j] + min(stroke, up) if up >= down else q[j] - min(stroke, down)
    return q


# --- ratings ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Ratings:
    """Each joint's torque ratings, referred to the joint (Nm), and its speed limit (rad/s); arrays of 6.

    * ``torque_limit``: the description's limit, which the planner and the controllers use (71 / 28.9 Nm);
    * ``motor_continuous``: the motor's continuous torque x ratio (thermal; compare with the RMS torque);
    * ``motor_peak``: the motor's stall torque x ratio (far above what the gear survives);
    * ``driver``: the Keler driver's current limit x torque constant x ratio;
    * ``gear_rated``, ``gear_repeated_peak``, ``gear_momentary_peak``: the Harmonic Drive's ratings (compare
      the gear torque: RMS with rated, peak with repeated peak; momentary peak is for collisions);
    * ``paper``: the paper's 71 Nm on joints 1-2 (None on joints 3-6: the paper gives no figure).
    """

    torque_limit: FloatArray
    motor_continuous: FloatArray
    motor_peak: FloatArray
    driver: FloatArray
    gear_rated: FloatArray
    gear_repeated_peak: FloatArray
    gear_momentary_peak: FloatArray
    velocity_limit: FloatArray
    paper: tuple[float | None, ...]

    @classmethod
    def of(cls, desc: ArmDescription) -> Ratings:
        """The ratings in a description file.

        >>> from itech_arm.model import load_description
        >>> r = Ratings.of(load_description())
        >>> np.round(r.driver, 2).tolist()  # 5 A x 0.0705 Nm/A x 160, 5 A x 0.0534 Nm/A x 100
        [56.4, 56.4, 26.7, 26.7, 26.7, 26.7]
        """
        acts = [j.actuator for j in desc.joints]
        imax = desc.driver.max_current
        return cls(
            torque_limit=np.array([a.torque_limit for a in acts]),
            motor_continuous=np.array([a.motor_continuous_torque * a.ratio for a in acts]),
            motor_peak=np.array([a.motor_peak_torque * a.ratio for a in acts]),
            driver=np.array([imax * a.torque_constant * a.ratio for a in acts]),
            gear_rated=np.array([a.gear_rated_torque for a in acts]),
            gear_repeated_peak=np.array([a.gear_repeated_peak_torque for a in acts]),
            gear_momentary_peak=np.array([a.gear_momentary_peak_torque for a in acts]),
            velocity_limit=np.array([a.velocity_limit for a in acts]),
            paper=(PAPER_MAX_TORQUE, PAPER_MAX_TORQUE, None, None, None, None),
        )

    def limit(self, kind: LimitKind) -> FloatArray:
        """The peak-torque limit of ``kind`` (Nm, 6)."""
        if kind not in LIMIT_KINDS:
            raise ValueError(f"unknown limit {kind!r}; choose one of {', '.join(LIMIT_KINDS)}")
        return np.asarray(getattr(self, kind), dtype=np.float64)

    def joint(self, j: int) -> dict[str, float | None]:
        """Joint ``j``'s ratings as plain numbers (for reports)."""
        out: dict[str, float | None] = {
            f.name: float(getattr(self, f.name)[j]) for f in dataclasses.fields(self) if f.name != "paper"
        }
        out["paper"] = self.paper[j]
        return out


def gear_side(kind: LimitKind) -> bool:
    """True when ``kind`` rates the gear (compare the gear torque), False when it rates the motor side."""
    return kind.startswith("gear_")


# --- the model with a payload -----------------------------------------------------------------------------------
class LoadModel:
    """The arm's Pinocchio model with a payload point mass that can be changed in place.

    Args:
        desc: the arm description.
        point: where the payload sits (``tool`` or ``wrist``, see :func:`payload_position`).
        armature: include the rotor inertias reflected through the gears (``J_rotor ratio^2``).
        friction: add the description's joint friction to the joint torque.
        payload_kg: the initial payload.

    >>> from itech_arm.model import load_description
    >>> load = LoadModel(load_description(), payload_kg=2.0)
    >>> round(float(load.gravity_torque(np.zeros(6))[1]), 2)  # shoulder 2, stretched, 2 kg at the tool point
    -29.18
    """

    def __init__(
        self,
        desc: ArmDescription,
        *,
        point: PayloadPoint = "tool",
        armature: bool = True,
        friction: bool = False,
        payload_kg: float = 0.0,
    ) -> None:
        self.description = desc
        self.point = point
        self.position = payload_position(desc, point)
        self.with_armature = armature
        self.with_friction = friction
        self.model = build_model(desc, armature=armature)
        self.data = self.model.createData()
        self.armature = np.asarray(self.model.armature, dtype=np.float64).copy()
        self._link6 = pin.Inertia(self.model.inertias[6])
        self.payload_kg = 0.0
        self.set_payload(payload_kg)

    def set_payload(self, payload_kg: float) -> None:
        """Carry ``payload_kg`` (kg, finite, >= 0) at the payload point."""
        m = float(payload_kg)
        if not (math.isfinite(m) and m >= 0):
            raise ValueError(f"payload must be a finite number of kg >= 0, got {payload_kg!r}")
        self.model.inertias[6] = self._link6 + pin.Inertia(m, self.position, np.zeros((3, 3)))
        self.payload_kg = m

    def gravity_torque(self, q: ArrayLike) -> FloatArray:
        """g(q) (Nm), the holding torque at rest (Eq. 27 with qd = qdd = 0)."""
        g: FloatArray = pin.computeGeneralizedGravity(self.model, self.data, _config(q))
        return g

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """D(q) (kg m^2), with the armature when the model has it."""
        D: FloatArray = pin.crba(self.model, self.data, _config(q))
        return D

    def torques(self, traj: Trajectory) -> TorqueProfile:
        """The joint and gear torques a sampled trajectory needs (see the module docstring)."""
        q, qd, qdd = traj.q, traj.qd, traj.qdd
        if q.ndim != 2 or q.shape[1] != 6 or not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise ValueError("the trajectory must be (N, 6) finite joint values")
        rigid = np.empty_like(q)
        m, d, rnea = self.model, self.data, pin.rnea
        for k in range(q.shape[0]):
            rigid[k] = rnea(m, d, q[k], qd[k], qdd[k])  # Eq. 27: D qdd + C qd + g, armature included
        tau = rigid + friction_torque(self.description, qd) if self.with_friction else rigid
        gear = rigid - self.armature * qdd
        return TorqueProfile(traj.t, q, qd, qdd, tau, gear)

    def payload_torques(self, traj: Trajectory) -> PayloadTorques:
        """The torques along ``traj`` as an affine function of the payload (two passes of RNEA).

        Eq. 27 is linear in the inertial parameters, and a point mass adds ``m`` times fixed parameters, so
        ``tau(m) = tau(0) + m (tau(1) - tau(0))`` holds exactly (up to rounding); the current payload is kept.
        """
        keep = self.payload_kg
        try:
            self.set_payload(0.0)
            base = self.torques(traj)
            self.set_payload(1.0)
            per_kg = self.torques(traj).tau - base.tau
        finally:
            self.set_payload(keep)
        return PayloadTorques(base, per_kg)


def _config(q: ArrayLike) -> FloatArray:
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (6,) or not np.isfinite(a).all():
        raise ValueError(f"q must be 6 finite joint angles, got {np.asarray(q).tolist()!r}")
    return a


# --- torques along a trajectory ---------------------------------------------------------------------------------
def sample_segments(path: JointPath, rate: float) -> Trajectory:
    """Sample each segment of ``path`` at ``rate`` Hz or finer, both of its ends included.

    Rest-to-rest profiles change their acceleration abruptly at the waypoints (the cubic of Eq. 26 peaks there),
    so a waypoint appears twice, once as the end of a segment and once as the start of the next; the repeated
    time adds nothing to the time integrals (RMS).

    >>> from itech_arm.trajectory.profiles import plan
    >>> p = plan([[0.0] * 6, [0.3] * 6, [0.0] * 6], vmax=[1.0] * 6, amax=[4.0] * 6)
    >>> tr = sample_segments(p, 100.0)
    >>> bool(np.isclose(np.abs(tr.qdd).max(), 6 * 0.3 / p.segments[0].duration ** 2))  # the cubic's end value
    True
    """
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
    ts, qs, qds, qdds = [], [], [], []
    for start, seg in zip(path.starts.tolist(), path.segments, strict=True):
        n = max(2, math.ceil(seg.duration * rate) + 1)
        t = np.linspace(0.0, seg.duration, n)
        q, qd, qdd = seg.evaluate(t)  # at t = duration the profiles give the end (decelerating) values
        ts.append(t + start)
        qs.append(q)
        qds.append(qd)
        qdds.append(qdd)
    return Trajectory(np.concatenate(ts), np.concatenate(qs), np.concatenate(qds), np.concatenate(qdds))


@dataclass(frozen=True)
class TorqueProfile:
    """A sampled trajectory and the torques it needs: ``t (N,)`` s; ``q, qd, qdd (N, 6)``; joint torque
    ``tau`` and gear torque ``tau_gear`` (N, 6) Nm."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    tau: FloatArray
    tau_gear: FloatArray

    @property
    def power(self) -> FloatArray:
        """Mechanical power at each joint, ``tau qd`` (W), (N, 6)."""
        return np.asarray(self.tau * self.qd, dtype=np.float64)


@dataclass(frozen=True)
class PayloadTorques:
    """Torques along a trajectory for any payload: ``base`` (no payload) and ``per_kg`` (N, 6), Nm per kg of
    payload, the same on the joint and the gear side (the payload adds no rotor inertia or friction)."""

    base: TorqueProfile
    per_kg: FloatArray

    def at(self, payload_kg: float) -> TorqueProfile:
        """The :class:`TorqueProfile` with ``payload_kg`` at the payload point."""
        m = float(payload_kg)
        if not (math.isfinite(m) and m >= 0):
            raise ValueError(f"payload must be a finite number of kg >= 0, got {payload_kg!r}")
        b = self.base
        return TorqueProfile(b.t, b.q, b.qd, b.qdd, b.tau + m * self.per_kg, b.tau_gear + m * self.per_kg)


def time_rms(t: ArrayLike, x: ArrayLike) -> FloatArray:
    """Root mean square over time, ``sqrt(integral x^2 dt / T)`` (trapezoidal rule), per column.

    A single sample (T = 0) gives its absolute value.

    >>> t = np.linspace(0.0, 1.0, 100001)
    >>> round(float(time_rms(t, np.column_stack([np.ones_like(t), t]))[1] ** 2), 6)  # mean of t^2 is 1/3
    0.333333
    """
    tt = np.asarray(t, dtype=np.float64)
    xx = np.asarray(x, dtype=np.float64)
    T = float(tt[-1] - tt[0])
    if T <= 0:
        return np.asarray(np.abs(xx[0]), dtype=np.float64)
    return np.asarray(np.sqrt(np.trapezoid(xx * xx, tt, axis=0) / T), dtype=np.float64)


@dataclass(frozen=True)
class TorqueMetrics:
    """Per-joint figures of a :class:`TorqueProfile` (arrays of 6): peak |tau| and RMS tau (Nm), the same for
    the gear torque, peak |qd| (rad/s) and peak |P| (W); ``duration`` in s."""

    peak_torque: FloatArray
    rms_torque: FloatArray
    peak_gear_torque: FloatArray
    rms_gear_torque: FloatArray
    peak_speed: FloatArray
    peak_power: FloatArray
    duration: float

    @classmethod
    def of(cls, p: TorqueProfile) -> TorqueMetrics:
        """The figures of a torque profile."""
        return cls(
            peak_torque=np.abs(p.tau).max(axis=0),
            rms_torque=time_rms(p.t, p.tau),
            peak_gear_torque=np.abs(p.tau_gear).max(axis=0),
            rms_gear_torque=time_rms(p.t, p.tau_gear),
            peak_speed=np.abs(p.qd).max(axis=0),
            peak_power=np.abs(p.power).max(axis=0),
            duration=float(p.t[-1] - p.t[0]),
        )

    def utilisation(self, ratings: Ratings, kind: LimitKind = "torque_limit") -> FloatArray:
        """Peak torque over the limit of ``kind``, per joint (> 1 means over): the gear torque for the gear's
        ratings, the joint torque otherwise."""
        peak = self.peak_gear_torque if gear_side(kind) else self.peak_torque
        return np.asarray(peak / ratings.limit(kind), dtype=np.float64)

    def as_dict(self) -> dict[str, Any]:
        """Plain lists for JSON."""
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in dataclasses.fields(self)}


# --- the largest payload ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PayloadLimit:
    """The result of :func:`largest_payload`.

    ``payload_kg`` passes and ``failing_kg`` (at most ``tol`` above it) does not; ``limiting_joint`` (0-based)
    is the joint furthest over its limit at ``failing_kg``. ``failing_kg`` is None when even the search ceiling
    passes (the payload is at least ``payload_kg``); ``payload_kg`` is 0 and ``failing_kg`` 0 when the arm alone
    is already over a limit.
    """

    payload_kg: float
    failing_kg: float | None
    limiting_joint: int | None
    evaluations: int

    @property
    def unloaded_over(self) -> bool:
        """The arm without payload already exceeds a limit."""
        return self.failing_kg == 0.0

    @property
    def capped(self) -> bool:
        """Even the search ceiling passes."""
        return self.failing_kg is None


def largest_payload(
    utilisation: Callable[[float], FloatArray], *, ceiling_kg: float = 50.0, tol_kg: float = 1e-3
) -> PayloadLimit:
    """Bisection for the largest payload m in [0, ceiling] whose ``utilisation(m)`` (per-joint peak / limit)
    stays at or below 1 on every joint.

    The joint torques are affine in the payload mass, so the payloads that pass form one interval starting at 0
    and bisection finds its end to within ``tol_kg``.

    >>> r = largest_payload(lambda m: np.array([0.2 + m / 10.0, 0.5]))  # joint 0 reaches its limit at 8 kg
    >>> abs(r.payload_kg - 8.0) < 1e-3, r.limiting_joint, r.failing_kg - r.payload_kg <= 1e-3
    (True, 0, True)
    """
    if not (math.isfinite(ceiling_kg) and ceiling_kg > 0 and math.isfinite(tol_kg) and tol_kg > 0):
        raise ValueError("the payload search needs a positive ceiling and tolerance")
    n = 1
    u0 = utilisation(0.0)
    if not np.isfinite(u0).all():
        raise ValueError("the torque check returned NaN or infinite values")
    if u0.max() > 1.0:
        return PayloadLimit(0.0, 0.0, int(np.argmax(u0)), n)
    n += 1
    if utilisation(ceiling_kg).max() <= 1.0:
        return PayloadLimit(ceiling_kg, None, None, n)
    lo, hi = 0.0, ceiling_kg
    while hi - lo > tol_kg:
        mid = 0.5 * (lo + hi)
        n += 1
        if utilisation(mid).max() <= 1.0:
            lo = mid
        else:
            hi = mid
    n += 1
    return PayloadLimit(lo, hi, int(np.argmax(utilisation(hi))), n)


def trajectory_utilisation(
    torques: PayloadTorques, ratings: Ratings, kind: LimitKind, joints: ArrayLike | None = None
) -> Callable[[float], FloatArray]:
    """``m -> per-joint peak / limit`` along a trajectory with payload m (see :meth:`LoadModel.payload_torques`):
    the check :func:`largest_payload` bisects.

    ``joints`` (indices) restricts the check to those joints (the others report 0), e.g. only the joint that
    moves, as the paper's "one joint driven up to 71 Nm" reads; None checks every joint.
    """
    mask = np.ones(6)
    if joints is not None:
        mask = np.zeros(6)
        mask[np.asarray(joints, dtype=int)] = 1.0

    def check(m: float) -> FloatArray:
        return np.asarray(TorqueMetrics.of(torques.at(m)).utilisation(ratings, kind) * mask, dtype=np.float64)

    return check


def accelerating_torque(load: LoadModel, q: ArrayLike, joint: int, qdd: float) -> float:
    """The torque (Nm) joint ``joint`` needs to hold the arm at ``q`` and start accelerating it at ``qdd``
    (rad/s^2) against gravity from rest: ``|g_j(q)| + D_jj(q) |qdd|`` (plus the Coulomb friction when the model
    has friction). A sizing envelope for one joint moving: the largest torque a move from ``q`` can need.
    """
    qa = _config(q)
    g = float(load.gravity_torque(qa)[joint])
    D = float(load.mass_matrix(qa)[joint, joint])
    fc = load.description.joints[joint].coulomb if load.with_friction else 0.0
    return abs(g) + D * abs(qdd) + fc


def accelerating_utilisation(
    load: LoadModel, q: ArrayLike, joint: int, qdd: float, limit_nm: float
) -> Callable[[float], FloatArray]:
    """``m -> utilisation`` of the sizing envelope :func:`accelerating_torque` on ``joint`` against
    ``limit_nm`` (the other joints report 0), for :func:`largest_payload`."""
    qa = _config(q)

    def check(m: float) -> FloatArray:
        load.set_payload(m)
        u = np.zeros(6)
        u[joint] = accelerating_torque(load, qa, joint, qdd) / limit_nm
        return u

    return check
