"""The wrist sensor's reading with the tool's weight removed: what the world applies to the pen.

The pen (and any payload) hangs on the wrist F/T sensor, so at rest the sensor reads the tool's weight. Every
controller that feeds the measured contact back (stage 1, stage 2, hybrid, impedance, the collision monitor)
removes it first, with the sensor's orientation from the encoders.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.compiled import kernel
from itech_arm.kinematics.chain import tool_inertias

FloatArray = NDArray[np.float64]


@kernel
def external_frame0(wrench: FloatArray, R_s: FloatArray, tool: FloatArray, out: FloatArray) -> None:
    """The sensor's reading with the pen's weight removed, in frame 0 with moments about the sensor origin:
    ``f = R_s f_s - m g``, ``t = R_s t_s - (R_s c) x m g`` (``tool`` = ``[m g; c]``: the weight in frame 0, N,
    and the centre of mass in the sensor frame, m; :attr:`ToolCompensation.packed`)."""
    gx, gy, gz, cx, cy, cz = tool[0], tool[1], tool[2], tool[3], tool[4], tool[5]
    px = R_s[0, 0] * cx + R_s[0, 1] * cy + R_s[0, 2] * cz
    py = R_s[1, 0] * cx + R_s[1, 1] * cy + R_s[1, 2] * cz
    pz = R_s[2, 0] * cx + R_s[2, 1] * cy + R_s[2, 2] * cz
    f0, f1, f2, t0, t1, t2 = wrench[0], wrench[1], wrench[2], wrench[3], wrench[4], wrench[5]
    out[0] = R_s[0, 0] * f0 + R_s[0, 1] * f1 + R_s[0, 2] * f2 - gx
    out[1] = R_s[1, 0] * f0 + R_s[1, 1] * f1 + R_s[1, 2] * f2 - gy
    out[2] = R_s[2, 0] * f0 + R_s[2, 1] * f1 + R_s[2, 2] * f2 - gz
    out[3] = R_s[0, 0] * t0 + R_s[0, 1] * t1 + R_s[0, 2] * t2 - (py * gz - pz * gy)
    out[4] = R_s[1, 0] * t0 + R_s[1, 1] * t1 + R_s[1, 2] * t2 - (pz * gx - px * gz)
    out[5] = R_s[2, 0] * t0 + R_s[2, 1] * t1 + R_s[2, 2] * t2 - (px * gy - py * gx)


class ToolCompensation:
    """The pen's weight as the wrist sensor sees it, to subtract from readings (sensor frame, N and Nm).

    The pen (mass m, centre of mass c in the sensor frame) hangs on the sensor: at rest the sensor reads
    ``f = R_s^T m g`` and ``t = c x f``, with ``R_s`` the sensor's orientation in frame 0 from the encoders.

    >>> arm = Arm.default()
    >>> comp = ToolCompensation(arm)
    >>> w = comp.weight_wrench(arm.frame_pose(arm.home, "ft_sensor")[:3, :3])
    >>> round(float(np.linalg.norm(w[:3])), 4)  # 30 g of pen
    0.2943
    """

    def __init__(self, arm: Arm, extra_mass: float = 0.0) -> None:
        d = arm.description
        (_, _, _), (mp, cp, _) = tool_inertias(d)
        from itech_arm.kinematics.chain import sensor_placement

        Ts = sensor_placement(d)
        self.mass = mp + extra_mass
        self.com = Ts[:3, :3].T @ (cp - Ts[:3, 3])  # in the sensor frame
        self.gravity = arm.gravity
        self.packed = np.r_[self.mass * self.gravity, self.com]  # for the kernels: [m g (frame 0); c (sensor)]

    def weight_wrench(self, R_s: FloatArray) -> FloatArray:
        """The reading the pen's weight alone produces, sensor frame (6,)."""
        f = R_s.T @ (self.mass * self.gravity)
        return np.concatenate([f, np.cross(self.com, f)])

    def external(self, wrench: FloatArray, R_s: FloatArray) -> FloatArray:
        """The reading with the pen's weight removed: what the world applies to the pen (sensor frame)."""
        return np.asarray(wrench - self.weight_wrench(R_s), dtype=np.float64)

    def external_frame0(self, wrench: FloatArray, R_s: FloatArray) -> FloatArray:
        """:meth:`external` expressed in frame 0 (moments about the sensor origin), in one compiled pass
        (:func:`external_frame0`): ``f = R_s f_s - m g``, ``t = R_s t_s - (R_s c) x m g``."""
        out = np.empty(6)
        external_frame0(wrench, R_s, self.packed, out)
        return out

    def external_frame0_plain(self, wrench: FloatArray, R_s: FloatArray) -> FloatArray:
        """:meth:`external_frame0` in numpy: the reference the kernel is tested against."""
        mg = self.mass * self.gravity
        return np.concatenate([R_s @ wrench[:3] - mg, R_s @ wrench[3:] - np.cross(R_s @ self.com, mg)])


def normal_forces(arm: Arm, q: FloatArray, wrench: FloatArray, normal: FloatArray) -> FloatArray:
    """The normal contact force (N, compression positive) the wrist sensor measured at every sample: the pen's
    weight removed, the force the plate applies to the pen projected on ``-normal`` (frame 0).

    ``q`` (N, 6) rad are the encoders, ``wrench`` (N, 6) the sensor's readings (sensor frame), ``normal`` (3,)
    the plate's normal, away from the robot.

    >>> arm = Arm.default()
    >>> R_s = arm.frame_pose(arm.home, "ft_sensor")[:3, :3]
    >>> push = ToolCompensation(arm).weight_wrench(R_s) + np.r_[R_s.T @ [0.0, -2.0, 0.0], 0, 0, 0]
    >>> normal_forces(arm, arm.home[None], push[None], np.array([0.0, 1.0, 0.0])).round(9).tolist()
    [2.0]
    """
    comp = ToolCompensation(arm)
    out = np.empty(len(q))
    for k in range(len(q)):
        R_s = arm.frame_pose(q[k], "ft_sensor")[:3, :3]
        out[k] = -normal @ (R_s @ comp.external(wrench[k], R_s)[:3])
    return out


def rebiased(
    t: FloatArray, f: FloatArray, *, free_below: float = 0.4, min_free: float = 0.1, trim: float = 0.03
) -> tuple[FloatArray, FloatArray, int]:
    """A force record (N) with the wrist sensor's drift since its tare removed, measured at every time the pen
    hung free (beyond the paper: re-biasing the sensor whenever it is unloaded, as ATI advises for any F/T).

    A tare leaves the sensor right at its time only: the Mini45's zero drifts by some 0.05 N over the next
    minute (:data:`itech_arm.sim.robot.DRIFT_FORCE` in the simulator), 2% of a 2.5 N writing force. Each stretch
    of at least ``min_free`` s (``t``, s) in which ``|f|`` stays below ``free_below`` N is a moment the pen
    touches nothing (the lifts between letters); its median, ``trim`` s in from either end (the filter's and the
    pen's settling), is the offset then. The offset is interpolated linearly between those moments and held
    before the first and after the last; a record without any such moment is returned as it is.

    Returns the corrected force, the offset removed at each sample (N) and the number of free moments used.

    >>> t = np.arange(0.0, 3.0, 0.001)
    >>> pressing = (t > 0.5) & (t < 2.5)
    >>> f = 2.0 * pressing + 0.02 * t  # 2 N while pressing, 20 mN/s of drift
    >>> g, offset, n = rebiased(t, f)
    >>> n, round(float(offset[-1]), 3)
    (2, 0.055)
    >>> round(float(np.abs(f[pressing] - 2.0).max()), 3), round(float(np.abs(g[pressing] - 2.0).max()), 6)
    (0.05, 0.0)
    """
    t = np.asarray(t, dtype=np.float64)
    f = np.asarray(f, dtype=np.float64)
    free = np.abs(f) < free_below
    edges = np.flatnonzero(np.diff(np.r_[0, free.astype(np.int8), 0]))
    at: list[float] = []
    level: list[float] = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if t[b - 1] - t[a] < min_free:
            continue
        inner = slice(int(np.searchsorted(t, t[a] + trim)), int(np.searchsorted(t, t[b - 1] - trim, side="right")))
        if inner.stop <= inner.start:
            continue
        at.append(float(t[inner].mean()))
        level.append(float(np.median(f[inner])))
    if not at:
        return f.copy(), np.zeros_like(f), 0
    offset = np.interp(t, np.array(at), np.array(level))
    return f - offset, offset, len(at)


class SensorRebias:
    """Online :func:`rebiased`: the wrist sensor's offset since its tare (sensor frame, N and Nm), re-measured
    each time the pen hangs free, for a controller that runs for longer than the sensor's zero stays put.

    Every tick the controller says whether the pen is free (nothing touching it: no contact expected and none
    felt) and gives the reading with the pen's weight and the present :attr:`offset` removed. A free stretch's
    readings from ``trim`` s after its start to ``trim`` s before its end (the filter's and the pen's settling:
    a contact that ends a stretch is in its last readings) are averaged; when the stretch ends, if it lasted at
    least ``min_free`` s, that mean becomes the offset. ``dt``: the control period (s).

    >>> rb = SensorRebias(dt=0.01, min_free=0.1, trim=0.02)
    >>> drifted = np.array([0.05, 0.0, -0.02, 0.0, 0.001, 0.0])
    >>> for _ in range(30):  # 0.3 s free, the sensor 50 mN off in x
    ...     rb.observe(True, drifted - rb.offset)
    >>> rb.observe(False, np.zeros(6)).round(6).tolist()  # the next stroke: the stretch ends, its mean is the offset
    [0.05, 0.0, -0.02, 0.0, 0.001, 0.0]
    >>> rb.offset.round(6).tolist(), rb.moments
    ([0.05, 0.0, -0.02, 0.0, 0.001, 0.0], 1)
    """

    def __init__(self, dt: float, *, min_free: float = 0.1, trim: float = 0.03) -> None:
        self.dt = float(dt)
        self.min_free = float(min_free)
        self.offset = np.zeros(6)
        self.moments = 0  # free stretches measured
        self._skip = max(int(round(trim / self.dt)), 0)
        self._recent: deque[FloatArray] = deque(maxlen=max(self._skip, 1))
        self._since = 0  # ticks of the present free stretch
        self._sum = np.zeros(6)
        self._count = 0

    def observe(self, free: bool, external: FloatArray) -> FloatArray | None:
        """One tick: ``free`` whether the pen touches nothing; ``external`` the reading with the weight and the
        present offset removed (sensor frame, (6,)). Returns the offset's change when this tick set a new one
        (sensor frame), else None."""
        if free:
            self._since += 1
            if self._since <= self._skip:
                return None  # the stretch's first readings: still settling
            sample = external + self.offset
            if self._skip == 0:
                self._sum += sample
                self._count += 1
                return None
            if len(self._recent) == self._recent.maxlen:  # a reading trim s old: counted
                self._sum += self._recent[0]
                self._count += 1
            self._recent.append(sample)
            return None
        if not self._since:  # not free, nor at the previous tick: nothing gathered (the sums are zero already)
            return None
        change = None
        if self._since and self._since * self.dt >= self.min_free and self._count:
            new = self._sum / self._count
            change = new - self.offset
            self.offset = new
            self.moments += 1
        self._since = 0
        self._count = 0
        self._sum[:] = 0.0
        self._recent.clear()
        return change
