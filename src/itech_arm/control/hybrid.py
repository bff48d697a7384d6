"""Adaptive hybrid force/position control (Section 5.1.2, Fig. 7; Eq. 34-38).

Surface friction is neglected, so the contact force is normal to the plate: force control is needed only along
the plate normal (the task frame's y axis); x, z and the orientation track the taught positions and velocities
(Eq. 34-35, :func:`selection_matrices`). Which law runs along y switches with the learned reference force f_r and
the measured force f_s (Eq. 36-37, :func:`unit_step`):

    S'22 = u(f_r) OR u(f_s)      (force control)
    S22  = NOR(u(f_r), u(f_s))   (position control)

so letters are written under force control, moves between letters happen under position control, a receding
plate is approached under force control and a plate that hits the pen between letters is pushed off under
force control with f_r = 0 (the paper's case analysis). Between letters, the taught height above the plate is
kept relative to where the plate is: the reference update of Eq. 38 (:class:`ReferenceUpdate`, the paper's
integral form), or by default the surface observer's prediction (:mod:`itech_arm.control.surface`).

**The force law** (:meth:`Hybrid.force_law`) runs while the pen touches. The contact is the identified
spring-damper ``f = k delta + c delta_dot``, so a force is a penetration; the law is a PD on the penetration
that places the contact's closed loop at ``omega`` rad/s (critically damped), plus a slow integral of the force
error, with the plate's acceleration as feedforward once the observer has a model of it:

    a_n = s_ddot + omega^2 (delta_cmd - delta_p) + 2 zeta omega (delta_dot_cmd - delta_dot_p),
    delta_cmd = (f_cmd - c delta_dot_cmd) / k,   delta_dot_cmd = f_r_dot / k

The penetration and its rate are not taken from the latest force reading alone: the observer carries the
measured ones across the sensor's delay with what the encoders saw the pen do and what the surface did, and the
law rolls them forward over the command's delay with the accelerations already sent (``delta_p``,
``delta_dot_p``): a Smith-predictor structure whose model is the identified contact and the surface observer.
At a first touch at closing speed v the rate term asks for more than the motors have, and the joint torques
saturate: the pen brakes with all the authority it has, which is what bounds the impact (docs/contact.md).
While the law presses, the joints' friction feedforward is taken at the rate the command will meet (the measured
rate plus the law's normal acceleration over the loop's reaction): on the measured rate alone it pushed the old
way while the joints reversed, and a pen stopped against a plate coming at it kept pressing (docs/contact.md).
Its Coulomb sign is smoothed over a few counts of the drives' rate estimate (:func:`friction_smoothing`): over
one count it jumped by several Nm whenever the estimate stepped, and a touch-down on a slowly moving plate was
late and shaken by it (docs/contact.md).

**The position law** (:meth:`Hybrid.position_law`) is the task-space PID of stage 2 (computed torque), on the
in-plane coordinates and the orientation always, and along the normal between letters.

**The gains and the loop's rate.** The gains are ours (the paper's were found by trial and error and are not
given), tuned at 1 kHz. A PD placed at ``omega`` on a double integrator behind a zero-order hold of period T is
stable only for ``omega T < 1`` (critically damped), and with one period of command delay not predicted only up to
``omega T = 0.42``: at the rates a slow bus carries (50 Hz: 60 rad/s x 20 ms = 1.2) the force law and the position
law diverge. So the controller keeps each law's natural frequency within its loop's reach
(:func:`rate_limited`): the force law's ``omega`` within ``FORCE_REACH / T`` and ``FORCE_DELAY_REACH / (T / 2 +
command delay + sensor delay)`` (it predicts across the delays, but its prediction is only as good as what the
sensors give it: the Net F/T's filter, its noise and the drives' rate estimate are not in the model), the position
law's within ``POSITION_REACH / (T / 2 + command delay)`` and ``POSITION_HOLD / T`` (it does not predict; its dead
time is the delay and half the hold). The laws are the same; only a frequency the loop cannot hold is lowered: at
1 kHz, and at 250 Hz with the bus's 2 ms + 2 ms (+ 1 ms of jitter), nothing changes; at 100 Hz with a period of
command delay and the sensor's 3 ms the force law runs at 36 rad/s and the position law at 30 (docs/contact.md,
"The hybrid loop at 100-125 Hz").

**Before the plate is known** nothing is assumed about where it is: the normal axis is compliant (a soft
spring to the taught height, so that the pen is never a stiff obstacle in a moving plate's way), and at the
first touch-down point of the task the task's clock stops while the pen creeps towards the plate at
``creep_speed`` until it feels it (:class:`Phase`). Once touched, the pen keeps a light contact until the first
stroke begins.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.addressed import Block, block_at, floats, fmatrix, ints, rows
from itech_arm.arm import Arm
from itech_arm.compiled import array, entry, kernel, vector
from itech_arm.control import lapack, task_space
from itech_arm.control.actuation import (
    ACTUATION,
    FC,
    INV_EPS,
    TAU_MAX,
    V_EPS,
    B,
    FrictionCompensation,
    TorqueLimits,
    actuation_parameters,
)
from itech_arm.control.compensation import SensorRebias, ToolCompensation, external_frame0
from itech_arm.control.reference import TaskReference
from itech_arm.control.surface import (
    OB_CONFIDENT,
    OB_CONTACT_SINCE,
    OB_EVER_TOUCHED,
    OB_PEN,
    OB_PEN_RATE,
    OB_T_NOW,
    OBS_FIT,
    OBS_ROOM,
    ContactModel,
    ForceLine,
    SurfaceObserver,
    observer_observe,
    observer_predict,
    observer_stale,
)
from itech_arm.control.task_space import Stage2Gains, TaskSpace
from itech_arm.dynamics.native import NativeRnea, call_forward_kinematics, call_rnea, native_rnea
from itech_arm.kinematics.encoders import rate_resolution
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_LWA = pin.LOCAL_WORLD_ALIGNED

FORCE_REACH = 0.6  # the force law's omega x control period at most (a ZOH PD is stable below 1; spectral radius 0.65)
# The force law's omega x (half the period + the command's and the sensor's delays) at most. The law predicts across
# the delays, so with exact sensing it held 60 rad/s at 100 Hz with a period of command delay and 3 ms on the sensor
# (8.1%); with the realistic sensor's 52 Hz filter, its noise or the drives' 4 ms rate estimate (each alone) it
# chattered off the plate (106%). Measured over seven seeds (docs/contact.md): at 0.65 (36 rad/s there) 10.4-13.1%
# where 60 rad/s gave 55-94%, and 125 Hz with 8 ms 6.5-7.6% where 60 gave 6.5-107%. At 1 kHz and on the bus-like
# loop the bound is above 60 rad/s: nothing changes there.
FORCE_DELAY_REACH = 0.65
# The position law's omega x (half the period + the command delay) at most: the hold's half period and the delay
# are the loop's dead time, and a critically damped PD's delay margin is 0.647 / omega (whole periods of delay,
# discrete: one 0.63, two 0.625). At 0.6 (40 rad/s x 15 ms at 100 Hz with a period of delay) the in-plane axes rang
# at 12.5 Hz with joint 1 saturating (0.38-0.50 mm in-plane); at 0.45 (30 rad/s) 0.07-0.09 mm. Without delay, omega
# x period at most POSITION_HOLD (stable below 1).
POSITION_REACH = 0.45
POSITION_HOLD = 0.8


def unit_step(f: float, threshold: float = 0.0) -> int:
    """u(f) of Eq. 36-37: 1 if ``f > threshold`` else 0 (u(0) = 0, so zero force selects position control).

    >>> unit_step(0.0), unit_step(2.0), unit_step(0.1, threshold=0.15)
    (0, 1, 0)
    """
    return 1 if f > threshold else 0


def force_selected(f_r: float, f_s: float, threshold: float = 0.0) -> int:
    """Eq. 37: ``S'22 = u(f_r) OR u(f_s)``, the normal under force control (1) or position control (0).

    >>> force_selected(2.5, 0.0), force_selected(0.0, 3.0), force_selected(0.0, 0.0)
    (1, 1, 0)
    """
    return unit_step(f_r, threshold) | unit_step(f_s, threshold)


def selection_matrices(f_r: float, f_s: float, threshold: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Eq. 34-37: ``S = diag(1, S22, 1, 1, 1, 1)`` (position control) and ``S' = diag(0, S'22, 0, 0, 0, 0)``
    (force control), ``S'22 = u(f_r) OR u(f_s)``, ``S22 = NOR(u(f_r), u(f_s))``; ``S + S' = I``.

    >>> S, Sf = selection_matrices(2.5, 0.0)   # contact expected, the plate has receded: force control
    >>> np.diag(S).tolist(), np.diag(Sf).tolist()
    ([1.0, 0.0, 1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    >>> np.diag(selection_matrices(0.0, 0.0)[0]).tolist()  # free motion between letters: position control
    [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    """
    S = np.eye(6)
    S[1, 1] = float(1 - force_selected(f_r, f_s, threshold))  # Eq. 36: NOR
    return S, np.eye(6) - S  # Eq. 35: S' = I - S


FAST_LOOP = 0.008  # s: the control periods (125 Hz and faster) the friction smoothing and the room brake hold at
FRICTION_COUNTS = 2.5  # the smooth Coulomb sign spans this many counts of the coarsest joint's rate estimate


def friction_smoothing(arm: Arm, counts: float = FRICTION_COUNTS) -> float:
    """The Coulomb sign's smoothing ``v_eps`` (rad/s) of the hybrid's friction feedforward (beyond the paper):
    ``counts`` steps of the drives' velocity estimate on the coarsest joint
    (:func:`itech_arm.kinematics.encoders.rate_resolution`), and never less than :class:`FrictionCompensation`'s
    default. A rate that moves by one count then moves ``fc tanh(qd / v_eps)`` by at most ``fc / counts``, where
    over the default 2 mrad/s, about one count, a count across zero moved it by 0.58 fc on joints 1-2 (2.9 Nm of
    their 5 Nm) and 0.89 fc on joints 3-6.

    >>> round(friction_smoothing(Arm.default()) * 1e3, 2)  # mrad/s: 2.5 x 1.92 mrad/s (joints 3-6, 4 ms window)
    4.79
    """
    return max(V_EPS, counts * float(np.max(rate_resolution(arm.description))))


class ReferenceUpdate:
    """Eq. 38: ``x_r <- x_r - int e_y u(f_s) u(|e_y| - eps) dt`` with ``e = x_r - x``: while in contact and the
    normal position error exceeds the dead band ``eps`` (m), the reference follows the plate, so that moves
    between letters keep their clearance. Returns the accumulated offset (m) along the normal.

    >>> r = ReferenceUpdate(eps=0.001, dt=0.001)
    >>> for _ in range(100):
    ...     off = r.update(e_y=0.005, f_s=2.0)
    >>> round(off, 6)  # 0.1 s at 5 mm error: the reference moved back by 0.5 mm
    -0.0005
    """

    def __init__(self, eps: float, dt: float, f_threshold: float = 0.0) -> None:
        self.eps = eps
        self.dt = dt
        self.f_threshold = f_threshold
        self.state = np.zeros(1)  # the offset (m), where the compiled tick (hybrid_normal_at) takes it

    @property
    def offset(self) -> float:
        """The accumulated offset (m) along the normal."""
        return float(self.state[0])

    @offset.setter
    def offset(self, value: float) -> None:
        self.state[0] = value

    def update(self, e_y: float, f_s: float, dt: float | None = None) -> float:
        """One tick (of ``dt`` s, the nominal period if None) with the normal position error ``e_y`` (m) and the
        measured force ``f_s`` (N)."""
        h = self.dt if dt is None else dt
        self.offset -= e_y * unit_step(f_s, self.f_threshold) * unit_step(abs(e_y), self.eps) * h
        return self.offset


@dataclass(frozen=True)
class ForceGains:
    """The normal axis: the force law (``omega`` rad/s, damping ratio ``zeta``, integral ``ki`` 1/s up to
    ``integral_limit`` N), the switching threshold of Eq. 36-37 (N), and the approach to a plate about which
    nothing is known yet: a compliant normal axis (``hover_omega`` rad/s), a creep at ``creep_speed`` (m/s) at the
    first touch-down point, at most ``approach_timeout`` s, and the least force held for ``touch_hold`` s after
    the first touch (N), whose first ``brake_time`` s leave the force integral alone and keep the task's clock
    where the pen found the plate (the stroke begins on a braked contact, not inside the impact); in the first
    ``brake_time`` s of every contact the penetration rate beyond the commanded one is braked with
    ``touch_damping`` (1/s) more (one-sided: a closing pen is stopped with the authority the motors have, and let
    go once stopped), as far as the loop allows: the whole rate gain times the loop's reaction time (control
    period plus delays) stays within 1, so that with a slow or delayed loop the extra braking fades out rather
    than chatter; where it fades, the closing is braked instead by the room left before the force aimed at (the
    deceleration ``v^2 / (2 room)`` that stops it there, at most ``stop_deceleration`` m/s^2, on the state
    predicted across the delays). ``approach_speed`` (m/s): how fast the pen looks beyond the predicted surface
    when a stroke's contact is expected and not felt (``search_speed`` where the surface observer has no
    model). ``touch_release``: after the first touch the force aimed at comes down from the touch's peak to the
    touch force with this time constant, in loop reactions (control period plus delays), on loops slower than
    ``FAST_LOOP``: a slow loop that aimed at the touch force at once pushed the pen off the plate it had just
    met (100 Hz, 7.5 ms of command delay and 5 ms of jitter: from 13 N the law drove the pen away at 50 mm/s from
    a plate moving at 23 mm/s, the light contact lost in 0.12 s, and the plate, its motion not known yet, met
    again at 30 N; docs/contact.md section 2)."""

    omega: float = 60.0
    zeta: float = 1.0
    ki: float = 15.0
    integral_limit: float = 5.0
    threshold: float = 0.15
    hover_omega: float = 4.0
    creep_speed: float = 0.008
    approach_timeout: float = 12.0
    touch_force: float = 1.5
    touch_hold: float = 0.3
    brake_time: float = 0.1
    touch_damping: float = 300.0
    stop_deceleration: float = 2.0
    approach_speed: float = 0.008
    search_speed: float = 0.02
    touch_release: float = 6.0


def rate_limited(
    force: ForceGains, gains: Stage2Gains, dt: float, command_delay: float, sensor_delay: float = 0.0
) -> tuple[ForceGains, Stage2Gains]:
    """The force law's and the position law's gains a loop of period ``dt`` (s) with ``command_delay`` (s) and the
    wrist sensor's reading ``sensor_delay`` (s) older than the encoders' can hold: each natural frequency (rad/s)
    lowered to its loop's reach where it is beyond it (see the module docstring), the damping ratios and the
    integral corners kept. Unchanged at 1 kHz, and at 250 Hz with the bus's delays.

    >>> f, g = rate_limited(ForceGains(), Stage2Gains(), 0.001, 0.0)
    >>> f.omega, g.omega_p, g.omega_o
    (60.0, 40.0, 30.0)
    >>> f, g = rate_limited(ForceGains(), Stage2Gains(), 0.004, 0.0025, 0.0025)  # 250 Hz, the bus-like delays
    >>> f.omega, g.omega_p, g.omega_o
    (60.0, 40.0, 30.0)
    >>> f, g = rate_limited(ForceGains(), Stage2Gains(), 0.01, 0.01, 0.003)  # 100 Hz, a period, the sensor's 3 ms
    >>> round(f.omega, 3), round(g.omega_p, 3), round(g.omega_o, 3)
    (36.111, 30.0, 30.0)
    >>> f, g = rate_limited(ForceGains(), Stage2Gains(), 0.02, 0.02)  # 50 Hz, a period of delay
    >>> round(f.omega, 3), round(g.omega_p, 3), round(g.omega_o, 3)
    (21.667, 15.0, 15.0)
    """
    if not (dt > 0.0 and command_delay >= 0.0 and sensor_delay >= 0.0):
        raise ValueError(
            f"the loop's period must be positive and its delays not negative, got {dt} s, {command_delay} s, "
            f"{sensor_delay} s"
        )
    w_force = min(FORCE_REACH / dt, FORCE_DELAY_REACH / (0.5 * dt + command_delay + sensor_delay))
    w_position = min(POSITION_HOLD / dt, POSITION_REACH / (0.5 * dt + command_delay))
    f = force if force.omega <= w_force else replace(force, omega=w_force)
    g = replace(gains, omega_p=min(gains.omega_p, w_position), omega_o=min(gains.omega_o, w_position))
    return f, g


@dataclass(frozen=True)
class Delays:
    """What the controller assumes of its loop's delays (s): how much older the wrist sensor's reading is than
    the encoders', and how long a command takes to reach the drives."""

    sensor: float = 0.0
    command: float = 0.0


class Phase(enum.IntEnum):
    """Where the task is: the plate never touched (hover, approach) or found (contact)."""

    HOVER = 0  # the surface is unknown: the taught motion with a compliant normal axis
    APPROACH = 1  # at the first touch-down point, the task's clock stopped: creeping towards the plate
    CONTACT = 2  # the plate has been touched: hybrid control, Eq. 34-38


PHASE_HOVER, PHASE_APPROACH, PHASE_CONTACT = int(Phase.HOVER), int(Phase.APPROACH), int(Phase.CONTACT)


# --- the compiled tick ------------------------------------------------------------------------------------
# Hybrid's buffer: the clipped contact wrench F (frame 0, 6) and in the sensor frame (6), the reading less the
# sensor's offset (6), f_s, y, yd (3), the in-plane integral (6), qdd (6), the torque wanted (6), the command (6);
# then the kernels' scratch space (nothing allocated in a tick): a linear solve's status (lapack.solve6: 0, or why
# numba's np.linalg.solve would have raised) and working space, the position law's error, its rate and the task
# acceleration (6 each), Eq. 31's right-hand side (6), the friction rate's task and joint rates (6 each), J_s^T F
# (6), the rate friction is taken at (6)
HB_F, HB_FS, HB_W, HB_SCALARS, HB_INTEGRAL, HB_QDD, HB_WANTED, HB_OUT = 0, 6, 12, 18, 21, 27, 33, 39
HB_STATUS, HB_SOLVE = 45, 46
HB_E = HB_SOLVE + lapack.SCRATCH
HB_ED, HB_A, HB_RHS, HB_DX, HB_DQ, HB_JSF, HB_V = (HB_E + 6 * i for i in range(1, 8))
HB_BUFFER = HB_V + 6
# Hybrid's parameters: K_P, K_D, K_I (6 each), the wrench limit (6), the tool's weight ([m g; c], 6), the pivot
# (3), its height n . pivot, the loop's reaction time (s), the actuation (friction model and torque limits)
HP_KP, HP_KD, HP_KI, HP_WLIM, HP_TOOL, HP_PIVOT, HP_PIVOT_Y, HP_REACTION, HP_ACT = 0, 6, 12, 18, 24, 30, 33, 34, 35
HP_PARAMETERS = HP_ACT + ACTUATION
# Hybrid's diagnostics record, as floats (the order of its fields)
HD_INDEX, HD_PHASE, HD_FORCE_MODE, HD_F_MEASURED, HD_F_COMMAND, HD_SURFACE, HD_Y_COMMAND, HD_NORMAL = range(8)
HD_MODEL = HD_NORMAL + 3
HD_RECORD = HD_MODEL + 1


@kernel
def hybrid_sensed(
    J: FloatArray,
    qd: FloatArray,
    phi_near: FloatArray,
    wrench: FloatArray,
    offset: FloatArray,
    use_offset: bool,
    n: FloatArray,
    ts_buf: FloatArray,
    p: FloatArray,
    R: FloatArray,
    R_s: FloatArray,
    par: FloatArray,
    buf: FloatArray,
) -> None:
    """What :meth:`Hybrid.update` measures before its laws, in one pass: the task state ``x``, ``x_dot`` (Eq. 30,
    33: :func:`~itech_arm.control.task_space.task_state`), the contact wrench ``F`` in frame 0 (the reading less
    the sensor's re-measured ``offset`` if ``use_offset``, the pen's weight removed, clipped at the wrench limit)
    and in the sensor frame (``R_s^T F``, for the re-bias), the normal force ``f_s = -n . f`` (compression
    positive), the tool's normal position about the pivot ``y = n . (p - pivot) + n . pivot`` and its rate
    ``yd = n . p_dot`` (``buf[HB_SCALARS:]``)."""
    task_space.task_state(J, p, R, qd, phi_near, True, ts_buf)
    w = buf[HB_W : HB_W + 6]
    for i in range(6):
        w[i] = wrench[i] - offset[i] if use_offset else wrench[i]
    F = buf[HB_F : HB_F + 6]
    external_frame0(w, R_s, par[HP_TOOL : HP_TOOL + 6], F)
    for i in range(6):  # np.clip
        lim = par[HP_WLIM + i]
        F[i] = min(max(F[i], -lim), lim)
    RT = R_s.T
    np.dot(RT, F[0:3], buf[HB_FS : HB_FS + 3])  # (BLAS, as numpy's R_s.T @ f; into the buffer: no allocation)
    np.dot(RT, F[3:6], buf[HB_FS + 3 : HB_FS + 6])
    f = n[0] * F[0]
    f += n[1] * F[1]
    f += n[2] * F[2]
    y = n[0] * (ts_buf[task_space.X] - par[HP_PIVOT])
    y += n[1] * (ts_buf[task_space.X + 1] - par[HP_PIVOT + 1])
    y += n[2] * (ts_buf[task_space.X + 2] - par[HP_PIVOT + 2])
    yd = n[0] * ts_buf[task_space.XD]
    yd += n[1] * ts_buf[task_space.XD + 1]
    yd += n[2] * ts_buf[task_space.XD + 2]
    buf[HB_SCALARS], buf[HB_SCALARS + 1], buf[HB_SCALARS + 2] = -f, y + par[HP_PIVOT_Y], yd


@kernel
def hybrid_sensed_at(
    J: FloatArray, qd: FloatArray, k: int, wrench: FloatArray, offset: FloatArray, use_offset: bool,
    n: FloatArray, own: int,
) -> None:  # fmt: skip
    """:func:`hybrid_sensed` at reference sample ``k`` (its Euler angles the branch's guide) on the controller's
    own arrays found by address (``own``: the task-space buffer, the tool's position and rotation and the
    sensor's rotation, views of its Pinocchio data, the reference's samples, the parameters, the buffer)."""
    b = block_at(own, 8)
    samples = rows(b, 4, 18)
    hybrid_sensed(
        J, qd, samples[k, 3:6], wrench, offset, use_offset, n, floats(b, 0), floats(b, 1), fmatrix(b, 2, 3),
        fmatrix(b, 3, 3), floats(b, 5), floats(b, 6),
    )  # fmt: skip


@kernel
def hybrid_acceleration(
    x_ref: FloatArray,
    xd_ref: FloatArray,
    xdd_ref: FloatArray,
    h: float,
    a_n: float,
    n: FloatArray,
    bias: FloatArray,
    J: FloatArray,
    ts_buf: FloatArray,
    R: FloatArray,
    par: FloatArray,
    buf: FloatArray,
) -> None:
    """The task acceleration of Eq. 34-35 and its joint acceleration: the position law (:meth:`Hybrid.position_law`:
    the stage-2 PID on the error with its normal component removed, ``S``), plus ``n a_n`` (the normal's own law,
    ``S'``), then ``qdd = J^-1 ([p_ddot; R T(phi) phi_ddot] - Jdot qd)`` (Eq. 31,
    :func:`~itech_arm.control.task_space.joint_acceleration`'s arithmetic, :func:`hybrid_joint_acceleration`) into
    ``buf[HB_QDD:]`` (its scratch in ``buf`` too; a failed solve in ``buf[HB_STATUS]``)."""
    e = buf[HB_E : HB_E + 6]
    ed = buf[HB_ED : HB_ED + 6]
    a = buf[HB_A : HB_A + 6]
    for i in range(6):
        e[i] = x_ref[i] - ts_buf[task_space.X + i]
        ed[i] = xd_ref[i] - ts_buf[task_space.XD + i]
        a[i] = xdd_ref[i]
    pe = n[0] * e[0]
    pe += n[1] * e[1]
    pe += n[2] * e[2]
    ped = n[0] * ed[0]
    ped += n[1] * ed[1]
    ped += n[2] * ed[2]
    pa = n[0] * a[0]
    pa += n[1] * a[1]
    pa += n[2] * a[2]
    for i in range(3):  # the normal component off (S)
        e[i] -= n[i] * pe
        ed[i] -= n[i] * ped
        a[i] -= n[i] * pa
    integral = buf[HB_INTEGRAL : HB_INTEGRAL + 6]
    for i in range(6):
        integral[i] += e[i] * h
        a[i] = a[i] + par[HP_KP + i] * e[i] + par[HP_KD + i] * ed[i] + par[HP_KI + i] * integral[i]
    for i in range(3):  # the normal from its own law (S')
        a[i] += n[i] * a_n
    hybrid_joint_acceleration(a, ts_buf, R, bias, J, buf)


@kernel
def hybrid_joint_acceleration(
    a_euler: FloatArray, ts_buf: FloatArray, R: FloatArray, bias: FloatArray, J: FloatArray, buf: FloatArray
) -> None:
    """Eq. 31: ``qdd = J^-1 ([p_ddot; R T(phi) phi_ddot] - Jdot qd)`` into ``buf[HB_QDD:]``:
    :func:`~itech_arm.control.task_space.joint_acceleration`'s arithmetic (the ``T(phi)`` of ``ts_buf[TRIG:]``,
    ``T_dot phi_dot`` left out as the paper does; ``bias`` the tool's ``Jdot qd``) on the buffer's scratch, the
    solve :func:`~itech_arm.control.lapack.solve6` (numba's ``np.linalg.solve``'s LAPACK call, without its
    allocations; a failure in ``buf[HB_STATUS]``)."""
    sb, cb, sg, cg = (
        ts_buf[task_space.TRIG],
        ts_buf[task_space.TRIG + 1],
        ts_buf[task_space.TRIG + 2],
        ts_buf[task_space.TRIG + 3],
    )
    ea, eb, eg = a_euler[3], a_euler[4], a_euler[5]
    ox = -sb * ea + eg
    oy = sg * cb * ea + cg * eb
    oz = cg * cb * ea - sg * eb
    a = buf[HB_RHS : HB_RHS + 6]
    for i in range(3):
        a[i] = a_euler[i] - bias[i]
        a[3 + i] = R[i, 0] * ox + R[i, 1] * oy + R[i, 2] * oz - bias[3 + i]
    lapack.solve6(
        J, a, buf[HB_QDD : HB_QDD + 6], buf[HB_SOLVE : HB_SOLVE + lapack.SCRATCH], buf[HB_STATUS : HB_STATUS + 1]
    )


@kernel
def hybrid_acceleration_at(
    k: int, h: float, a_n: float, n: FloatArray, bias: FloatArray, J: FloatArray, own: int
) -> None:
    """:func:`hybrid_acceleration` at reference sample ``k`` on the controller's own arrays found by address
    (``own``: as for :func:`hybrid_sensed_at`)."""
    b = block_at(own, 8)
    s = rows(b, 4, 18)[k]
    hybrid_acceleration(
        s[0:6], s[6:12], s[12:18], h, a_n, n, bias, J, floats(b, 0), fmatrix(b, 2, 3), floats(b, 5), floats(b, 6)
    )


@kernel
def friction_rate(
    qd: FloatArray, J: FloatArray, n: FloatArray, a_n: float, reaction: float, out: FloatArray, buf: FloatArray
) -> None:
    """:meth:`Hybrid._friction_rate` while the force law presses: ``qd + J^-1 [n a_n reaction; 0]``, the joint
    rate the command will meet (beyond the paper), into ``out``; its scratch (and a failed solve's status,
    :func:`~itech_arm.control.lapack.solve6`) in the hybrid's buffer ``buf`` (``HB_*``)."""
    dx = buf[HB_DX : HB_DX + 6]
    dx[:] = 0.0
    s = a_n * reaction
    for i in range(3):
        dx[i] = n[i] * s
    dq = buf[HB_DQ : HB_DQ + 6]
    lapack.solve6(J, dx, dq, buf[HB_SOLVE : HB_SOLVE + lapack.SCRATCH], buf[HB_STATUS : HB_STATUS + 1])
    for i in range(6):
        out[i] = qd[i] + dq[i]


@kernel
def hybrid_record(
    d: FloatArray, k: int, phase: int, force_mode: int, f_s: float, f_cmd: float, s: float, y_cmd: float,
    n: FloatArray, model: float,
) -> None:  # fmt: skip
    """:meth:`Hybrid._record` into the diagnostics record's floats ``d`` (``HD_*``)."""
    d[HD_INDEX], d[HD_PHASE], d[HD_FORCE_MODE] = k, phase, force_mode
    d[HD_F_MEASURED], d[HD_F_COMMAND], d[HD_SURFACE], d[HD_Y_COMMAND] = f_s, f_cmd, s, y_cmd
    d[HD_NORMAL], d[HD_NORMAL + 1], d[HD_NORMAL + 2] = n[0], n[1], n[2]
    d[HD_MODEL] = model


@kernel
def hybrid_actuate(
    tau: FloatArray,
    J_s: FloatArray,
    qd: FloatArray,
    J: FloatArray,
    pressing: bool,
    a_n: float,
    n: FloatArray,
    par: FloatArray,
    buf: FloatArray,
    saturated: IntArray,
) -> bool:
    """The end of :meth:`Hybrid.update`: ``tau - J_s^T F`` (the contact force acting on the motion compensated),
    plus the friction feedforward ``fc tanh(v / v_eps) + b v`` at the rate ``v`` it is taken at (the measured
    one, or while pressing :func:`friction_rate`'s), into ``buf[HB_WANTED:]``; clipped at the actuators' limits
    (each clipped joint counted) into ``buf[HB_OUT:]``. True if any joint was clipped."""
    wanted = buf[HB_WANTED : HB_WANTED + 6]
    JsF = buf[HB_JSF : HB_JSF + 6]
    np.dot(J_s.T, buf[HB_F : HB_F + 6], JsF)  # (BLAS, as numpy's J_s.T @ F; into the buffer: no allocation)
    v = buf[HB_V : HB_V + 6]
    if pressing:
        friction_rate(qd, J, n, a_n, par[HP_REACTION], v, buf)
    else:
        for i in range(6):
            v[i] = qd[i]
    act = par[HP_ACT : HP_ACT + ACTUATION]
    over = False
    for i in range(6):
        wanted[i] = (tau[i] - JsF[i]) + (act[FC + i] * np.tanh(v[i] * act[INV_EPS]) + act[B + i] * v[i])
        if abs(wanted[i]) > act[TAU_MAX + i]:
            saturated[i] += 1
            over = True
    out = buf[HB_OUT : HB_OUT + 6]
    for i in range(6):
        m = act[TAU_MAX + i]
        out[i] = min(max(wanted[i], -m), m) if over else wanted[i]
    return over


@kernel
def hybrid_actuate_at(
    tau: FloatArray, J_s: FloatArray, qd: FloatArray, J: FloatArray, pressing: bool, a_n: float, n: FloatArray,
    own: int,
) -> bool:  # fmt: skip
    """:func:`hybrid_actuate` on the controller's own arrays found by address (``own``: as for
    :func:`hybrid_sensed_at`, then the saturation counts)."""
    b = block_at(own, 8)
    return hybrid_actuate(tau, J_s, qd, J, pressing, a_n, n, floats(b, 5), floats(b, 6), ints(b, 7))


@kernel
def hybrid_sensed_chain_at(
    qd: FloatArray, k: int, wrench: FloatArray, offset: FloatArray, use_offset: bool, n: FloatArray, own: int,
    tool: int, sensor: int,
) -> None:  # fmt: skip
    """:func:`hybrid_sensed_at` after a single kinematics pass of Pinocchio's (``forwardKinematics`` at ``(q, qd,
    0)``): the tool's and the sensor's placements and Jacobians and the tool's bias acceleration ``Jdot qd``
    (Eq. 31) composed from it (:func:`~itech_arm.control.task_space.frame_kinematics_of_joints`: what
    ``computeJointJacobians``, ``updateFramePlacements``, ``getFrameJacobian`` and
    ``getFrameClassicalAcceleration`` give, to the last bit) into the chains' blocks (``tool``, ``sensor``), then
    Eq. 30, 33 and the contact wrench (``own``: :func:`hybrid_sensed_at`'s block, then the chains' J, bias and
    J_s)."""
    task_space.frame_kinematics_of_joints(tool, 6, True)
    task_space.frame_kinematics_of_joints(sensor, 6, False)
    b = block_at(own, 11)
    hybrid_sensed_at(rows(b, 8, 6), qd, k, wrench, offset, use_offset, n, own)


@kernel
def hybrid_acceleration_chain_at(k: int, h: float, a_n: float, n: FloatArray, own: int) -> None:
    """:func:`hybrid_acceleration_at` (Eq. 34-35, 31) with the chain's Jacobian and bias acceleration (``own``: as
    for :func:`hybrid_sensed_chain_at`)."""
    b = block_at(own, 11)
    hybrid_acceleration_at(k, h, a_n, n, floats(b, 9), rows(b, 8, 6), own)


@kernel
def hybrid_actuate_chain_at(
    tau: FloatArray, qd: FloatArray, pressing: bool, a_n: float, n: FloatArray, own: int
) -> bool:
    """:func:`hybrid_actuate_at` with the chains' Jacobians (``own``: as for :func:`hybrid_sensed_chain_at`)."""
    b = block_at(own, 11)
    return hybrid_actuate_at(tau, rows(b, 10, 6), qd, rows(b, 8, 6), pressing, a_n, n, own)


# --- the whole tick, compiled: the clock, the observer, the normal axis (Eq. 36-38), the laws -----------------------
# Hybrid's per-tick state (``Hybrid._hs``; the attributes of the same names read and write it, :class:`_HSlot`): the
# phase, the task's clock, the time of the previous tick (and whether there was one), the first touch's time, the
# approach's start, the force integral, how far beyond the surface the pen looks, the compliant aim (and whether
# there is one); the tick's own numbers (h, k, touching, S'22, f_cmd, s, y_cmd, a_n, f_s); the first touch's peak
# force (ForceGains.touch_release); the commands on their way
# (a ring of the normal accelerations: start, count, room, then the room's floats)
(
    HS_PHASE, HS_TASK_TIME, HS_T_PREV, HS_T_PREV_SET, HS_FIRST_TOUCH, HS_APPROACH_START, HS_FORCE_INTEGRAL,
    HS_APPROACH_EXTRA, HS_HOVER_Y, HS_HOVER_SET, HS_H, HS_K, HS_TOUCHING, HS_FORCE_MODE, HS_F_CMD, HS_S, HS_Y_CMD,
    HS_A_N, HS_TOUCH_PEAK, HS_INFLIGHT_START, HS_INFLIGHT_COUNT, HS_INFLIGHT_ROOM, HS_INFLIGHT,
) = range(23)  # fmt: skip
# Hybrid's normal-axis parameters (``Hybrid._hn``, taken at the first tick): the control period, the reference's
# index (t0, rate, last), the gains (ForceGains), the touch force and the first press's and touch's indices, the
# contact (k, c, y0), the normal's position gains, the touch's braking as the loop allows it, whether the measured
# rate brakes (FAST_LOOP), the command delay, the reference update (1: predict), Eq. 38's dead band, threshold, period,
# the first touch's release time (s, ForceGains.touch_release)
(
    HN_DT, HN_T0, HN_RATE, HN_LAST, HN_THRESHOLD, HN_BRAKE_TIME, HN_TOUCH_HOLD, HN_KI, HN_INTEGRAL_LIMIT, HN_OMEGA,
    HN_ZETA, HN_TOUCH_DAMPING, HN_TOUCH_DAMPING_LOOP, HN_STOP_DECELERATION, HN_APPROACH_SPEED, HN_SEARCH_SPEED,
    HN_HOVER_OMEGA, HN_CREEP_SPEED, HN_APPROACH_TIMEOUT, HN_TOUCH_FORCE, HN_FIRST_PRESS, HN_FIRST_TOUCH, HN_K, HN_C,
    HN_Y0, HN_KP, HN_KD, HN_MEASURED_RATE, HN_COMMAND_DELAY, HN_PREDICT, HN_EPS, HN_EQ38_THRESHOLD, HN_EQ38_DT,
    HN_RELEASE_TIME, HN_PARAMETERS,
) = range(35)  # fmt: skip
# the own block of the whole tick: hybrid_sensed_at's (0-7), the chains' J, bias and J_s (8-10), then the state,
# the parameters, f_r, its rate, the taught height, the normal, the observer's state, Eq. 38's offset, the record
OWN_TICK = 20


@kernel
def hybrid_observe_at(
    t: float, qd: FloatArray, wrench: FloatArray, offset: FloatArray, use_offset: bool, own: int, tool: int,
    sensor: int, observer: int,
) -> int:  # fmt: skip
    """The first part of :meth:`Hybrid.update`'s compiled tick: the clock (:meth:`Hybrid._clock`: the time elapsed
    ``h``, the task's clock, the reference sample ``k``), the frames' kinematics from one Pinocchio pass and what
    the arm measures (:func:`hybrid_sensed_chain_at`: Eq. 30, 33, the contact wrench, ``f_s``, ``y``, ``yd``), and
    the surface observer's tick on them (:func:`~itech_arm.control.surface.observer_observe`, its arrays at
    ``observer``). Returns the observer's flags (``OBS_*``: what it leaves to Python)."""
    b = block_at(own, OWN_TICK)
    hs, hn = floats(b, 11), floats(b, 12)
    h = hn[HN_DT] if hs[HS_T_PREV_SET] == 0.0 else min(max(t - hs[HS_T_PREV], 1e-6), 0.05)
    since = t - hs[HS_FIRST_TOUCH]
    settling = 0.0 <= since < hn[HN_BRAKE_TIME]  # (the first touch's time: inf before it)
    if hs[HS_T_PREV_SET] != 0.0 and hs[HS_PHASE] != PHASE_APPROACH and not settling:
        hs[HS_TASK_TIME] += h
    hs[HS_T_PREV], hs[HS_T_PREV_SET] = t, 1.0
    hs[HS_H] = h
    k = int((hs[HS_TASK_TIME] - hn[HN_T0]) * hn[HN_RATE] + 0.5)  # TaskReference.index(task_time)
    last = int(hn[HN_LAST])
    k = 0 if k < 0 else (last if k > last else k)
    hs[HS_K] = k
    hybrid_sensed_chain_at(qd, k, wrench, offset, use_offset, floats(b, 16), own, tool, sensor)
    buf = floats(b, 6)
    o = block_at(observer, 8)
    return observer_observe(
        floats(o, 0), rows(o, 1, 3), ints(o, 2), floats(o, 3), rows(o, 4, 2), ints(o, 5), floats(o, 6), floats(o, 7),
        t, buf[HB_SCALARS + 1], buf[HB_SCALARS + 2], buf[HB_SCALARS], floats(b, 0)[task_space.X : task_space.X + 3],
        True,
    )  # fmt: skip


@kernel
def hybrid_normal_reference(n: FloatArray, s: FloatArray, col: int) -> float:
    """``n . v`` for the reference's rate (``col`` 6) or acceleration (12) at a sample ``s``, summed as numpy's."""
    r = n[0] * s[col]
    r += n[1] * s[col + 1]
    r += n[2] * s[col + 2]
    return r  # type: ignore[no-any-return]


@kernel
def hybrid_compliant(
    hs: FloatArray, hn: FloatArray, sample: FloatArray, n: FloatArray, height: float, y: float, yd: float,
    offset: float,
) -> tuple[float, float]:  # fmt: skip
    """:meth:`Hybrid.compliant_law`: the normal acceleration (m/s^2) and the position aimed at (m) while nothing
    is known of the plate (the taught ``height`` above it, or ``offset`` m beyond it)."""
    w = hn[HN_HOVER_OMEGA]
    if hs[HS_PHASE] == PHASE_APPROACH:
        return 2.0 * w * (hn[HN_CREEP_SPEED] - yd), y
    goal = hn[HN_Y0] + height + offset
    if hs[HS_HOVER_SET] == 0.0:
        hs[HS_HOVER_Y], hs[HS_HOVER_SET] = y, 1.0
    h = hn[HN_DT]
    hover = hs[HS_HOVER_Y]
    rate = max(min((goal - hover) / h, hn[HN_CREEP_SPEED]), hybrid_normal_reference(n, sample, 6) - 1.0)
    hover += rate * h
    hs[HS_HOVER_Y] = hover
    return w * w * (hover - y) + 2.0 * w * (rate - yd), hover


@kernel
def hybrid_force_target(hs: FloatArray, hn: FloatArray, t: float, k: int, f_r: float, f_s: float, h: float) -> float:
    """:meth:`Hybrid.force_target`: the force the law aims at (N), the integral of the force error advanced."""
    target = f_r
    since = t - hs[HS_FIRST_TOUCH]
    release = 0.0  # N: what is left of the first touch's peak above the touch force (loops slower than FAST_LOOP)
    if since >= 0.0 and hn[HN_MEASURED_RATE] == 0.0:
        if since < hn[HN_TOUCH_HOLD]:
            hs[HS_TOUCH_PEAK] = max(hs[HS_TOUCH_PEAK], f_s)
        release = max(hs[HS_TOUCH_PEAK] - hn[HN_TOUCH_FORCE], 0.0) * math.exp(-since / hn[HN_RELEASE_TIME])
    if k < hn[HN_FIRST_PRESS] or since < hn[HN_TOUCH_HOLD]:
        target = max(target, hn[HN_TOUCH_FORCE] + release)
    else:
        target = max(target, release)
    if since > hn[HN_BRAKE_TIME]:
        lim = hn[HN_INTEGRAL_LIMIT]
        hs[HS_FORCE_INTEGRAL] = min(max(hs[HS_FORCE_INTEGRAL] + hn[HN_KI] * (target - f_s) * h, -lim), lim)
    return max(target + hs[HS_FORCE_INTEGRAL], 0.0)  # type: ignore[no-any-return]


@kernel
def hybrid_force_law(
    hs: FloatArray, hn: FloatArray, ob: FloatArray, f_cmd: float, f_rate: float, s_ddot: float
) -> float:
    """:meth:`Hybrid.force_law`: the normal acceleration (m/s^2) that brings the force to ``f_cmd`` (N), a PD on
    the observer's penetration rolled forward over the commands on their way (``f_rate``: the reference's rate)."""
    ff = s_ddot
    d, v = ob[OB_PEN], ob[OB_PEN_RATE]
    tau_c = hn[HN_COMMAND_DELAY]
    if tau_c > 0.0:
        dt = hn[HN_DT]
        count, start, room = int(hs[HS_INFLIGHT_COUNT]), int(hs[HS_INFLIGHT_START]), int(hs[HS_INFLIGHT_ROOM])
        first = tau_c - (count - 1) * dt
        for j in range(count):
            a_j = hs[HS_INFLIGHT + (start + j) % room]
            h = dt if j else max(min(first, dt), 0.0)
            d += v * h + 0.5 * (a_j - ff) * h * h
            v += (a_j - ff) * h
    k, c = hn[HN_K], hn[HN_C]
    v_cmd = f_rate / k
    d_cmd = (f_cmd - c * v_cmd) / k
    w = hn[HN_OMEGA]
    a_n = ff + w * w * (d_cmd - d) + 2.0 * hn[HN_ZETA] * w * (v_cmd - v)
    if ob[OB_T_NOW] - ob[OB_CONTACT_SINCE] < hn[HN_BRAKE_TIME] and v > v_cmd:  # a contact begins: brake
        a_n -= hn[HN_TOUCH_DAMPING_LOOP] * (v - v_cmd)
        if hn[HN_TOUCH_DAMPING_LOOP] < hn[HN_TOUCH_DAMPING] and hn[HN_MEASURED_RATE] != 0.0:
            room = max(d_cmd - d, 1e-5)  # m of penetration left before the force aimed at
            a_n = min(a_n, ff - min((v - v_cmd) ** 2 / (2.0 * room), hn[HN_STOP_DECELERATION]))
    return a_n  # type: ignore[no-any-return]


@kernel
def hybrid_normal_at(t: float, own: int) -> int:
    """The second part of :meth:`Hybrid.update`'s compiled tick (:meth:`Hybrid._normal_axis` after the observer's
    tick, less the sensor's re-bias): the phase, Eq. 36-37's selection ``S'22 = u(f_r) OR u(f_s)``, the surface's
    prediction (:func:`~itech_arm.control.surface.observer_predict`), Eq. 38's reference update, the normal axis's
    law (the force law, the approach, the position law or the compliant one), then Eq. 34-35's task acceleration
    and its joint acceleration (:func:`hybrid_acceleration`). Returns ``S'22 | 2 (touching in contact)``."""
    b = block_at(own, OWN_TICK)
    hs, hn, ob, n = floats(b, 11), floats(b, 12), floats(b, 17), floats(b, 16)
    e38 = floats(b, 18)
    buf = floats(b, 6)
    k = int(hs[HS_K])
    h = hs[HS_H]
    sample = rows(b, 4, 18)[k]
    f_s, y, yd = buf[HB_SCALARS], buf[HB_SCALARS + 1], buf[HB_SCALARS + 2]
    thr = hn[HN_THRESHOLD]
    f_r = floats(b, 13)[k]
    touching = f_s > thr  # u(f_s)
    phase = hs[HS_PHASE]  # Hybrid._advance_phase
    if phase == PHASE_HOVER and k >= hn[HN_FIRST_TOUCH]:
        phase = PHASE_APPROACH
        hs[HS_APPROACH_START] = t
    if phase != PHASE_CONTACT and touching:
        phase = PHASE_CONTACT
        hs[HS_FIRST_TOUCH] = t
    elif phase == PHASE_APPROACH and t - hs[HS_APPROACH_START] > hn[HN_APPROACH_TIMEOUT]:
        phase = PHASE_CONTACT  # no plate within reach: carry on
    hs[HS_PHASE] = phase
    contact = phase == PHASE_CONTACT
    if contact and k < hn[HN_FIRST_PRESS]:
        f_r = max(f_r, hn[HN_TOUCH_FORCE])  # once found, the plate is kept in light contact until the first press
    force_mode = f_r > thr or f_s > thr  # Eq. 37
    s, s_dot, s_ddot = observer_predict(ob, t)
    height = floats(b, 15)[k]
    y_taught = hn[HN_Y0] + height
    e_y = y_taught + e38[0] - y  # Eq. 38 (ReferenceUpdate.update) runs while in contact
    u_f = 1.0 if f_s > hn[HN_EQ38_THRESHOLD] else 0.0
    u_e = 1.0 if abs(e_y) > hn[HN_EPS] else 0.0
    e38[0] -= e_y * u_f * u_e * h
    eq38 = e38[0]
    f_cmd = 0.0
    predict = hn[HN_PREDICT] != 0.0
    compliant = not contact or (not touching and not force_mode and predict and observer_stale(ob, t))
    kp, kd = hn[HN_KP], hn[HN_KD]
    if not contact:  # nothing known of the plate: compliant
        a_n, y_cmd = hybrid_compliant(hs, hn, sample, n, height, y, yd, 0.0)
    elif touching:  # S'22 = 1 and the contact felt: the force law
        f_cmd = hybrid_force_target(hs, hn, t, k, f_r, f_s, h)
        a_n = hybrid_force_law(hs, hn, ob, f_cmd, floats(b, 14)[k], s_ddot)
        y_cmd = hn[HN_Y0] + s + f_cmd / hn[HN_K]
    elif force_mode:  # S'22 = 1, contact expected and not felt: towards the predicted surface, and beyond
        speed = hn[HN_APPROACH_SPEED] if ob[OB_CONFIDENT] != 0.0 else hn[HN_SEARCH_SPEED]
        hs[HS_APPROACH_EXTRA] += speed * h
        f_cmd = f_r
        y_cmd = hn[HN_Y0] + s + hs[HS_APPROACH_EXTRA] + f_r / hn[HN_K]
        a_n = s_ddot + kp * (y_cmd - y) + kd * (s_dot - yd)
    else:  # S22 = 1: position control, the taught height above where the plate is (Eq. 38 or predicted)
        hs[HS_APPROACH_EXTRA] = 0.0
        hs[HS_FORCE_INTEGRAL] *= 0.99  # the integral fades between letters
        offset = s if predict else eq38
        if compliant:
            a_n, y_cmd = hybrid_compliant(hs, hn, sample, n, height, y, yd, offset)
        else:
            y_cmd = y_taught + offset
            yd_cmd = hybrid_normal_reference(n, sample, 6) + (s_dot if predict else 0.0)
            ydd_cmd = hybrid_normal_reference(n, sample, 12) + (s_ddot if predict else 0.0)
            a_n = ydd_cmd + kp * (y_cmd - y) + kd * (yd_cmd - yd)
    if touching:
        hs[HS_APPROACH_EXTRA] = 0.0
    if not compliant:  # the compliant law starts afresh from where the pen is, the next time it is used
        hs[HS_HOVER_SET] = 0.0
    hs[HS_TOUCHING], hs[HS_FORCE_MODE] = 1.0 if touching else 0.0, 1.0 if force_mode else 0.0
    hs[HS_F_CMD] = f_cmd
    hs[HS_S], hs[HS_Y_CMD], hs[HS_A_N] = s, y_cmd, a_n
    hybrid_acceleration_chain_at(k, h, a_n, n, own)  # Eq. 34-35 and 31: the task acceleration, qdd
    return (1 if force_mode else 0) | (2 if touching and contact else 0)


@kernel
def hybrid_log_at(a_n: float, own: int) -> None:
    """The end of :meth:`Hybrid.update`'s compiled tick: the normal acceleration the command gives (``a_n``,
    m/s^2) among the commands on their way, and the tick's diagnostics record (:func:`hybrid_record`)."""
    b = block_at(own, OWN_TICK)
    hs, ob = floats(b, 11), floats(b, 17)
    room, count = int(hs[HS_INFLIGHT_ROOM]), int(hs[HS_INFLIGHT_COUNT])
    start = int(hs[HS_INFLIGHT_START])
    if count == room:  # (a deque of that length: the oldest goes)
        start = (start + 1) % room
        count -= 1
    hs[HS_INFLIGHT + (start + count) % room] = a_n
    hs[HS_INFLIGHT_START], hs[HS_INFLIGHT_COUNT] = start, count + 1
    model = 2.0 if ob[OB_CONFIDENT] != 0.0 else (1.0 if ob[OB_EVER_TOUCHED] != 0.0 else 0.0)
    hybrid_record(
        floats(b, 19), int(hs[HS_K]), int(hs[HS_PHASE]), int(hs[HS_FORCE_MODE]), floats(b, 6)[HB_SCALARS],
        hs[HS_F_CMD], hs[HS_S], hs[HS_Y_CMD], floats(b, 16), model,
    )  # fmt: skip


@kernel
def hybrid_finish_at(tau: FloatArray, qd: FloatArray, pressing: bool, own: int) -> bool:
    """The third part of :meth:`Hybrid.update`'s compiled tick: the torque (:func:`hybrid_actuate_chain_at`: the
    contact force compensated, the friction feedforward, the actuators' limits) and, unless a joint was clipped
    (then Python counts what the pen will do, then :func:`hybrid_log_at`), :func:`hybrid_log_at`. True if clipped."""
    b = block_at(own, OWN_TICK)
    a_n = floats(b, 11)[HS_A_N]
    if hybrid_actuate_chain_at(tau, qd, pressing, a_n, floats(b, 16), own):
        return True
    hybrid_log_at(a_n, own)
    return False


@kernel
def hybrid_tick_at(
    t: float, offset: FloatArray, use_offset: bool, own: int, tool: int, sensor: int, observer: int
) -> int:
    """:func:`hybrid_observe_at` then, unless the observer needs Python first (a refit, its ring grown: they change
    what it predicts), :func:`hybrid_normal_at`, on the backend's own joint rates and wrench found by address too
    (``own``'s entries after the whole tick's: the same arrays every tick). Returns 4 times the observer's flags
    plus the normal axis's bits (none with a refit or the ring: then Python calls the normal axis after them)."""
    b = block_at(own, OWN_TICK + 3)
    qd, wrench = floats(b, OWN_TICK), floats(b, OWN_TICK + 1)
    flags = hybrid_observe_at(t, qd, wrench, offset, use_offset, own, tool, sensor, observer)
    if flags & (OBS_FIT | OBS_ROOM):
        return 4 * flags
    return 4 * flags + hybrid_normal_at(t, own)


@kernel
def hybrid_finish_state_at(pressing: bool, own: int) -> bool:
    """:func:`hybrid_finish_at` on RNEA's result as Pinocchio's data holds it (``data.tau``) and the state's joint
    rates, found by address (``own``: as for :func:`hybrid_tick_at`, then ``data.tau``)."""
    b = block_at(own, OWN_TICK + 3)
    return hybrid_finish_at(floats(b, OWN_TICK + 2), floats(b, OWN_TICK), pressing, own)


# --- the whole tick on Pinocchio's C++ (itech_arm.dynamics.native), for the simulator's compiled block of ticks -------
# the native tick's block: its integers (below), the state's q and qd, the joint accelerations (qdd), Pinocchio's
# data.tau, the native forward kinematics' outputs (NativeRnea.outputs of the Python data), the re-bias offset in use,
# the tick's control slots (NT_*), the hybrid's buffer (HB_*)
NI_OWN, NI_TOOL, NI_SENSOR, NI_OBSERVER, NI_KINEMATICS, NI_RNEA, NI_HANDLE, NI_INTS = range(8)
# the control slots: the re-bias offset in use (1) or none (0), a re-bias object (1) or none, its free stretch's
# ticks (SensorRebias._since), then what the tick left to Python: the tick's time, hybrid_tick_at's result, why
NT_USE_OFFSET, NT_REBIAS, NT_REBIAS_SINCE, NT_T, NT_SELECTED, NT_STATUS, NT_SLOTS = range(7)
# why the native tick stopped (its result; 0: the tick is done): the observer needs Python (its lists, a refit, its
# ring: hybrid_tick_at's flags), a joint was clipped (then Python's _achieved and hybrid_log_at), the re-bias is due,
# a linear solve failed (HB_STATUS: Python raises what numba's np.linalg.solve would have)
NATIVE_OBSERVER, NATIVE_CLIPPED, NATIVE_REBIAS, NATIVE_ERROR = 1, 2, 3, 4


@kernel
def hybrid_native_tick_at(t: float, own: int) -> int:
    """:meth:`Hybrid.update`'s whole compiled tick in one call, Pinocchio's C++ included (no Python between):
    ``pinocchio::forwardKinematics(q, qd, 0)`` (:func:`~itech_arm.dynamics.native.call_forward_kinematics`, its
    joints' placements copied into the Python data the chains read), :func:`hybrid_tick_at` (the clock, the frames'
    kinematics, Eq. 30, 33, the contact wrench, the observer's tick, the phase, Eq. 36-38, the normal axis's law,
    Eq. 34-35 and 31's joint acceleration), ``pinocchio::rnea(q, qd, qdd)`` into ``data.tau``
    (:func:`~itech_arm.dynamics.native.call_rnea`: D qdd + C qd + g) and :func:`hybrid_finish_state_at` (the contact
    force compensated, the friction feedforward, the limits, the commands in flight, the record). ``own``: the block
    of ``NI_*`` integers, q, qd, qdd, ``data.tau``, the outputs' addresses, the re-bias offset, the ``NT_*`` slots.

    Returns 0 when the tick is done; else it leaves the rest to :meth:`Hybrid._native_resume` (``NATIVE_*``, also in
    the slots with the tick's time and :func:`hybrid_tick_at`'s result): the observer's Python first (nothing after
    it done), a joint clipped (the torque written; what the pen will do and the record left), or the sensor's
    re-bias (the pen free, or a free stretch's end: everything else done; it changes only the next tick's offset)."""
    b = block_at(own, 9)
    a = ints(b, 0)
    q, qd, qdd, tau, out = floats(b, 1), floats(b, 2), floats(b, 3), floats(b, 4), ints(b, 5)
    offset, slot, hb = floats(b, 6), floats(b, 7), floats(b, 8)
    handle = a[NI_HANDLE]
    call_forward_kinematics(a[NI_KINEMATICS], handle, q.ctypes.data, qd.ctypes.data, out.ctypes.data)
    whole = a[NI_OWN]
    selected = hybrid_tick_at(t, offset, slot[NT_USE_OFFSET] != 0.0, whole, a[NI_TOOL], a[NI_SENSOR], a[NI_OBSERVER])
    slot[NT_T], slot[NT_SELECTED] = t, selected
    status = 0
    if selected > 3:
        status = NATIVE_OBSERVER
    else:
        call_rnea(a[NI_RNEA], handle, q.ctypes.data, qd.ctypes.data, qdd.ctypes.data, tau.ctypes.data)
        clipped = hybrid_finish_state_at(selected > 1, whole)
        if hb[HB_STATUS] != 0.0:  # (a linear solve failed: Python raises numba's error for it)
            status = NATIVE_ERROR
        elif clipped:
            status = NATIVE_CLIPPED
        elif slot[NT_REBIAS] != 0.0 and ((selected & 1) == 0 or slot[NT_REBIAS_SINCE] != 0.0):
            status = NATIVE_REBIAS
    slot[NT_STATUS] = status
    return status


def _hybrid_native_tick_c(t: float, own: int) -> int:
    return hybrid_native_tick_at(t, own)


@functools.cache
def hybrid_native_tick_address() -> int:
    """The address of :func:`hybrid_native_tick_at` compiled as a C function ``int64 (double t, int64 own)``
    (numba's ``cfunc``, cached on disk like the kernels), for the simulator's compiled loop over a block of ticks
    (:func:`~itech_arm.sim.stepping.ticks_from`); 0 under ``NUMBA_DISABLE_JIT=1`` (no compiled code to call)."""
    from numba import cfunc, config, types

    if getattr(config, "DISABLE_JIT", False):
        return 0
    compiled: Any = cfunc(types.int64(types.float64, types.int64), cache=True)(_hybrid_native_tick_c)
    return int(compiled.address)


_PHASES = (Phase.HOVER, Phase.APPROACH, Phase.CONTACT)


class _HSlot:
    """An attribute of a :class:`Hybrid` kept in its state array (``_hs``, at ``index``, ``HS_*``) as a float64:
    what the compiled tick reads and writes, Python's attribute (``optional``: None while ``index + 1`` is 0)."""

    def __init__(self, index: int, optional: bool = False) -> None:
        self.index = index
        self.optional = optional

    def __get__(self, obj: Any, owner: Any = None) -> Any:
        m = obj._hsm
        if self.optional and not m[self.index + 1]:
            return None
        return m[self.index]

    def __set__(self, obj: Any, value: float | None) -> None:
        m = obj._hsm
        if self.optional:
            m[self.index + 1] = 0.0 if value is None else 1.0
        if value is not None:
            m[self.index] = value


class Inflight:
    """The normal accelerations (m/s^2) of the commands on their way to the drives, oldest first: a deque of
    ``room`` at most, kept in the controller's state array (``HS_INFLIGHT*``) where the compiled tick adds to it
    (:func:`hybrid_log_at`) and reads it (:func:`hybrid_force_law`).

    >>> r = Inflight(np.zeros(HS_INFLIGHT + 2), 2)
    >>> for a in (1.0, 2.0, 3.0):
    ...     r.append(a)
    >>> list(r), len(r)
    ([2.0, 3.0], 2)
    """

    def __init__(self, hs: FloatArray, room: int) -> None:
        self._m: Any = hs.data
        self._m[HS_INFLIGHT_ROOM] = room
        self.maxlen = room

    def __len__(self) -> int:
        return int(self._m[HS_INFLIGHT_COUNT])

    def __iter__(self) -> Iterator[float]:
        m = self._m
        start, room = int(m[HS_INFLIGHT_START]), self.maxlen
        return iter([m[HS_INFLIGHT + (start + j) % room] for j in range(int(m[HS_INFLIGHT_COUNT]))])

    def append(self, a: float) -> None:
        m = self._m
        start, count, room = int(m[HS_INFLIGHT_START]), int(m[HS_INFLIGHT_COUNT]), self.maxlen
        if count == room:
            start, count = (start + 1) % room, count - 1
        m[HS_INFLIGHT + (start + count) % room] = a
        m[HS_INFLIGHT_START], m[HS_INFLIGHT_COUNT] = start, count + 1

    def clear(self) -> None:
        self._m[HS_INFLIGHT_START] = self._m[HS_INFLIGHT_COUNT] = 0.0


class Hybrid(Controller):
    """The application stage: the taught motion and the learned force on a (possibly moving) plate.

    Args:
        arm: the arm.
        reference: the taught motion in task space (from the stage-1 encoders).
        f_ref: the learned force reference, one value per reference sample (N).
        contact: the contact model the controller assumes (identified from the learning run).
        gains: position gains (the stage-2 nominal gains by default) and ``K``, their stiffness scale.
        force: the normal axis's gains.
        (Both as asked, :attr:`gains_asked`; the controller uses them within its loop's reach,
        :func:`rate_limited`: :attr:`gains` and :attr:`position_gains`.)
        reference_update: ``"predict"`` (the surface observer, default) or ``"eq38"`` (the paper's update).
        eps: Eq. 38's dead band (m).
        estimate_normal: follow the measured force direction as the plate's normal (beyond the paper).
        delays: the loop's delays the controller accounts for.
        rebias: re-measure the wrist sensor's offset whenever the pen hangs free (between letters: no force
            expected, none felt), so that its drift since the tare does not become a force error
            (:class:`~itech_arm.control.compensation.SensorRebias`; beyond the paper).
        dt: the nominal control period (s; default: the reference's sampling); the time actually elapsed is used.
        compiled: the tick in compiled kernels: the whole tick (:func:`hybrid_observe_at`, :func:`hybrid_normal_at`,
            :func:`hybrid_finish_at`; on a backend's own arrays :func:`hybrid_tick_at`, :func:`hybrid_finish_state_at`)
            with the frames' kinematics composed from one Pinocchio pass and the surface observer's tick compiled;
            with the normal estimated, the algebra alone (:func:`hybrid_sensed`, :func:`hybrid_acceleration`,
            :func:`hybrid_actuate`). False runs the numpy it is tested against (:meth:`update_plain`).
        native: on a backend's own arrays, the whole tick in one kernel calling Pinocchio's C++ ``forwardKinematics``
            and ``rnea`` (:func:`hybrid_native_tick_at`, :mod:`itech_arm.dynamics.native`), which the simulator
            runs inside its own compiled block of ticks (:meth:`compiled_tick`); where that library cannot be had
            (one warning says why), or False, the same tick with ``pin.forwardKinematics`` and ``pin.rnea``.

    Diagnostics per tick (:attr:`diagnostics`): ``reference_index`` (the reference sample in use), ``phase``
    (:class:`Phase`), ``force_mode`` (S'22 of Eq. 37), ``f_measured`` (the normal force from the wrist sensor, N),
    ``f_command`` (the force the force law aimed at, N; 0 under position control), ``surface`` (the surface
    prediction, m), ``y_command`` (the normal position aimed at, m), ``normal`` (3,) (the normal in use) and
    ``surface_model`` (where the surface prediction comes from: 0 nothing yet, 1 the tracker, 2 the model).
    """

    # the per-tick state, in the state array the compiled tick works on (HS_*)
    task_time = _HSlot(HS_TASK_TIME)
    _t_prev = _HSlot(HS_T_PREV, optional=True)
    first_touch_time = _HSlot(HS_FIRST_TOUCH)
    approach_start = _HSlot(HS_APPROACH_START)
    force_integral = _HSlot(HS_FORCE_INTEGRAL)
    touch_peak = _HSlot(HS_TOUCH_PEAK)  # N, the largest normal force felt in the first touch's hold
    _approach_extra = _HSlot(HS_APPROACH_EXTRA)
    _hover_y = _HSlot(HS_HOVER_Y, optional=True)

    @property
    def phase(self) -> Phase:
        """Where the task is (:class:`Phase`)."""
        return _PHASES[int(self._hsm[HS_PHASE])]

    @phase.setter
    def phase(self, value: Phase) -> None:
        self._hsm[HS_PHASE] = int(value)

    def __init__(
        self,
        arm: Arm,
        reference: TaskReference,
        f_ref: ArrayLike,
        contact: ContactModel,
        *,
        gains: Stage2Gains | None = None,
        K: float = 1.0,
        force: ForceGains | None = None,
        reference_update: str = "predict",
        eps: float = 0.002,
        payload_kg: float = 0.0,
        estimate_normal: bool = False,
        normal_time_constant: float = 0.3,
        delays: Delays | None = None,
        rebias: bool = True,
        dt: float | None = None,
        compiled: bool = True,
        native: bool = True,
    ) -> None:
        if reference_update not in ("predict", "eq38"):
            raise ValueError(f"the reference update must be 'predict' or 'eq38', got {reference_update!r}")
        self.arm = arm
        self.reference = reference
        self.f_ref = np.asarray(f_ref, dtype=np.float64)
        if self.f_ref.shape != reference.t.shape:
            raise ValueError("the force reference must have one value per reference sample")
        self.contact = contact
        self.normal = np.asarray(contact.normal, dtype=np.float64).copy()
        self.taught_normal = self.normal.copy()
        self.plane_projector = np.eye(3) - np.outer(self.normal, self.normal)
        self.reference_update = reference_update
        self.estimate_normal = estimate_normal
        self.delays = delays or Delays()
        self.dt = float(reference.t[1] - reference.t[0]) if dt is None else float(dt)
        room = max(1, int(math.ceil(self.delays.command / self.dt - 1e-9)))  # the commands on their way, at most
        self._hs = np.zeros(HS_INFLIGHT + room)  # the per-tick state (HS_*: the attributes of the class's _HSlot)
        self._hsm: Any = self._hs.data
        self._hn = np.zeros(HN_PARAMETERS)  # the normal axis's parameters (HN_*: at the first compiled tick)
        # the gains as asked, each law's frequency kept within what this loop's period and delay can hold
        self.gains_asked = (force or ForceGains(), gains or Stage2Gains())
        self.gains, self.position_gains = rate_limited(
            *self.gains_asked, self.dt, self.delays.command, self.delays.sensor
        )
        self.kp, self.kd, self.ki = self.position_gains.matrices(K)
        self._normal_gain = 1.0 / max(normal_time_constant, 1e-6)
        self._force_magnitude_prev = 0.0
        self.force_line = ForceLine()  # the sensor's offset across the normal, from the readings (estimate_normal)
        self.task_space = TaskSpace(arm, payload_kg)
        self.tool = ToolCompensation(arm, payload_kg)
        self.rebias = SensorRebias(self.dt) if rebias else None
        # before its model, the observer's contact goes on down to the controller's own threshold (a hysteresis: a
        # contact begins at its 0.3 N); without it the F/T noise on the light contact after a first touch ended it
        # for the observer while the law still pressed, and the pen followed the tracker's extrapolation away. Not
        # with the normal estimated: measured, it cost the tilted still plate 7.6% -> 14.1% (docs/contact.md, 4)
        self.observer = SurfaceObserver(
            contact,
            self.dt,
            sensor_delay=self.delays.sensor,
            f_keep=None if estimate_normal else self.gains.threshold,
            estimated_normal=estimate_normal,  # the plane's slope fitted, the tracker's horizon kept
            compiled=compiled,
        )
        self.eq38 = ReferenceUpdate(eps, self.dt, self.gains.threshold)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        # (the smoothing and the brake by the room below are measured down to 125 Hz; at the 50 Hz of the hil stack
        # they made the first touch harder, 2.6-3.4 -> 9.7-13.8 N in three and six runs, and at 100 Hz with a period
        # of command delay they cost 19-29% force RMS and lost the plate on two seeds of three: a slower loop keeps
        # stop 25's law)
        self._measured_rate = self.dt <= FAST_LOOP + 1e-9
        self.friction = FrictionCompensation(arm, v_eps=friction_smoothing(arm) if self._measured_rate else V_EPS)
        self._dx = np.zeros(6)  # (the task rate's change the friction feedforward is taken at: _friction_rate)
        self.wrench_limit = np.array([30.0, 30.0, 30.0, 3.0, 3.0, 3.0])  # an impact must not become a torque kick
        self.compiled = compiled
        self._hbuf = np.zeros(HB_BUFFER)  # the compiled tick's buffer (HB_*)
        self._hbm: Any = self._hbuf.data  # (its items as Python floats: the solves' status)
        self._plane_integral = self._hbuf[HB_INTEGRAL : HB_INTEGRAL + 6]
        self._F = self._hbuf[HB_F : HB_F + 6]
        self._FS = self._hbuf[HB_FS : HB_FS + 6]
        self._qdd = self._hbuf[HB_QDD : HB_QDD + 6]
        self._wanted = self._hbuf[HB_WANTED : HB_WANTED + 6]
        self._out = self._hbuf[HB_OUT : HB_OUT + 6]
        self._command = Command(Mode.TORQUE, self._out)
        self._no_offset = np.zeros(6)
        self._own: Block | None = None
        self._typed: tuple[Any, ...] = ()  # the kernels' typed entries and arrays by address (the first tick's)
        # the tool's and the sensor's kinematics composed from one Pinocchio pass (None: Pinocchio's calls)
        ts = self.task_space
        tool, sensor = (task_space.Chain.of(ts.model, ts.data, f) for f in (ts.tool_frame, ts.sensor_frame))
        self._chains = (tool, sensor) if tool is not None and sensor is not None and tool.n == sensor.n == 6 else None
        # Pinocchio's C++ on a copy of the task space's model, for the whole tick in one call (None: the binding)
        whole = compiled and native and self._chains is not None and not estimate_normal
        self._native: NativeRnea | None = native_rnea(ts.model) if whole else None
        self._chained: tuple[Any, ...] = ()  # the chained tick's typed entries and addresses (_typed_state)
        self._whole: tuple[Any, ...] = ()  # the whole compiled tick's entries and addresses (_typed_state)
        self._fast: tuple[Any, ...] | None = None  # the whole tick on the backend's own arrays, by address
        self._own_state: Block | None = None
        self._qd_typed: FloatArray | None = None
        self._wrench_typed: FloatArray | None = None
        # the whole tick on Pinocchio's C++ (hybrid_native_tick_at: set up at the backend's first own-array tick)
        self._use_native = self._native is not None
        self._native_tick: tuple[Any, ...] | None = None  # (qd, wrench, q, the kernel's entry, its block's address)
        self._native_block: Block | None = None
        self._native_ints = np.zeros(NI_INTS, dtype=np.int64)
        self._nslot = np.zeros(NT_SLOTS)  # the native tick's control slots (NT_*)
        self._noffset = np.zeros(6)  # the re-bias offset the native tick takes (N, Nm; NT_USE_OFFSET: in use)
        self._offset_seen: FloatArray | None = None  # (the re-bias's offset array _noffset was copied from)
        self._observer_address = 0  # (the observer's block the native tick works on)
        self.force_integral = 0.0  # N
        self._approach_extra = 0.0  # m, how far beyond the predicted surface the pen looks for an unfelt stroke
        self._hover_y = None  # m, the normal position aimed at while the plate is unknown
        # the touch's extra braking, as far as the loop's reaction time allows (see ForceGains)
        reaction = self.dt + self.delays.sensor + self.delays.command
        self._reaction = reaction
        self._release_time = max(self.gains.touch_release * reaction, 1e-9)  # s (ForceGains.touch_release)
        self.touch_peak = 0.0  # N, the largest normal force felt in the first touch's hold
        self._touch_damping = min(
            self.gains.touch_damping, max(1.0 / reaction - 2.0 * self.gains.zeta * self.gains.omega, 0.0)
        )
        self._inflight = Inflight(self._hs, room)
        taught_y = reference.x[:, :3] @ self.normal
        self.taught_height = taught_y - contact.y0  # the taught height above the (still) plate's surface
        self.f_ref_rate = np.gradient(self.f_ref, reference.t)
        above = np.flatnonzero(self.f_ref > self.gains.threshold)
        self.first_touch_index = int(above[0]) if len(above) else len(self.f_ref) - 1
        # positions along the normal are taken about the taught first touch-down point on the plate's rest surface,
        # so that an estimated normal turning by a small angle moves them by that angle times the task's extent
        # (centimetres), not times the tool's distance from the base (half a metre: 1 mm per 0.1 deg)
        x_touch = reference.x[self.first_touch_index, :3]
        self.pivot = x_touch - self.normal * (float(self.normal @ x_touch) - contact.y0)
        self._pivot_y = float(self.normal @ self.pivot)
        self.observer.set_pivot(self.pivot)
        self._hpar = np.r_[
            self.kp, self.kd, self.ki, self.wrench_limit, self.tool.packed, self.pivot, self._pivot_y, reaction,
            actuation_parameters(self.friction, self.limits),
        ]  # fmt: skip
        assert len(self._hpar) == HP_PARAMETERS
        # the light contact kept after the first touch: the touch force, or less if the first stroke asks for less
        stroke = self.f_ref > 0.5
        first = int(np.argmax(stroke)) if stroke.any() else 0
        end = first + (int(np.argmin(stroke[first:])) if not stroke[first:].all() else len(stroke) - first)
        self.touch_force = min(self.gains.touch_force, float(self.f_ref[first:end].mean())) if stroke.any() else 0.0
        pressing = np.flatnonzero(self.f_ref >= self.touch_force)  # the first press at the touch force
        self.first_press_index = int(pressing[0]) if len(pressing) else self.first_touch_index
        # the task's clock and phase
        self.phase = Phase.HOVER
        self.task_time = float(reference.t[0])
        self._t_prev = None
        self.approach_start = math.inf
        self.first_touch_time = math.inf
        # what the controller did, one record per control tick (for plots and metrics)
        record = diagnostics(
            reference_index=1,
            phase=1,
            force_mode=1,
            f_measured=1,
            f_command=1,
            surface=1,
            y_command=1,
            normal=3,
            surface_model=1,
        )
        self._diagnostics = np.zeros(HD_RECORD)  # the record's floats (HD_*), written by the compiled tick
        assert record.dtype.itemsize == 8 * HD_RECORD
        self.diagnostics = self._diagnostics.view(record.dtype).reshape(())
        self._reference_index = reference._index  # (t0, rate, last): TaskReference.index's

    # --- Controller interface ---------------------------------------------------------------------------
    def reset(self) -> None:
        self._plane_integral[:] = 0.0
        self.force_integral = 0.0

    @property
    def finished(self) -> bool:
        """True once the task's clock has reached the end of the reference."""
        return bool(self.task_time >= float(self.reference.t[-1]))

    def update(self, state: State) -> Command:
        nt = self._native_tick
        if nt is not None and state.qd is nt[0] and state.wrench is nt[1] and state.q is nt[2]:  # one call
            rebias = self.rebias
            if rebias is not None and rebias.offset is not self._offset_seen:  # (set from outside the tick)
                self._sync_rebias()
            if self.observer._address != self._observer_address:  # (its arrays packed again: a new normal)
                self._native_ints[NI_OBSERVER] = self._observer_address = self.observer._address
            if nt[3](state.t, nt[4]):  # hybrid_native_tick_at; non-zero: the rest of the tick is Python's
                return self._native_resume()
            return self._command
        fast = self._fast
        if fast is not None and state.qd is fast[0] and state.wrench is fast[1]:  # the loop's path (own arrays)
            _, _, tick, normal, finish, fk, rnea, m, d, zero, qdd, ts, own, tool, sensor = fast
            t, q, qd = state.t, state.q, state.qd
            ts.q, ts.qd = q, qd
            fk(m, d, q, qd, zero)  # the one kinematics pass (pin.forwardKinematics at qdd = 0)
            rebias = self.rebias
            offset = self._no_offset if rebias is None or not rebias.moments else rebias.offset
            ob = self.observer
            # hybrid_tick_at: the clock, the frames, what the arm measures, the observer; Eq. 36-38, 34-35, qdd
            selected = tick(t, offset, offset is not self._no_offset, own, tool, sensor, ob._address)
            if selected > 3:  # (the observer's samples, a dropped model's, a refit for Python)
                flags = selected >> 2
                f_s, y, yd = self._hbuf[HB_SCALARS : HB_SCALARS + 3].tolist()
                ob.after_tick(flags, t, y, yd, f_s, ts.x[:3])
                selected = normal(t, own) if flags & (OBS_FIT | OBS_ROOM) else selected & 3  # (hybrid_normal_at)
            if rebias is not None and (not selected & 1 or rebias._since):
                self._rebias(selected & 1)
            rnea(m, d, q, qd, qdd)  # D qdd + C qd + g: the model's dynamics (pin.rnea)
            clipped = finish(selected > 1, own)  # hybrid_finish_state_at
            if self._hbm[HB_STATUS]:  # (a linear solve failed: numba's error)
                self._solved()
            if clipped:  # what the pen will do along n
                self._whole[3](self._hs[HS_A_N] + self._achieved(self._out - self._wanted, self.normal), own)
            if self._use_native and self._native_tick is None:  # (the next tick on these arrays: one call)
                self._native_setup(q)
            return self._command
        if not self.compiled:
            return self.update_plain(state)
        t, q, qd, wrench = state
        if qd is not self._qd_typed or wrench is not self._wrench_typed:  # (a backend's own arrays: checked once)
            qd, wrench = self._typed_state(qd, wrench)
        sensed, acceleration, actuate, record, own = self._typed
        whole = self._whole
        if whole:  # the whole tick compiled: the clock, the observer, the normal axis, the laws
            observe, normal, finish, log, tool, sensor = whole
            ts = self.task_space
            m, d = ts.model, ts.data
            ts.q, ts.qd, ts.J = q, qd, self._chains[0].J  # type: ignore[index]
            pin.forwardKinematics(m, d, q, qd, ts._zero)  # the one kinematics pass
            rebias = self.rebias
            offset = self._no_offset if rebias is None or not rebias.moments else rebias.offset
            ob = self.observer
            flags = observe(t, qd, wrench, offset, offset is not self._no_offset, own, tool, sensor, ob._address)
            if flags:  # (hybrid_observe_at: the samples, a dropped model's, a refit for Python)
                f_s, y, yd = self._hbuf[HB_SCALARS : HB_SCALARS + 3].tolist()
                ob.after_tick(flags, t, y, yd, f_s, ts.x[:3])
            selected = normal(t, own)  # hybrid_normal_at: Eq. 36-38, the normal axis's law, Eq. 34-35, qdd
            if rebias is not None and (not selected & 1 or rebias._since):
                self._rebias(selected & 1)
            tau = pin.rnea(m, d, q, qd, self._qdd)  # D qdd + C qd + g: the model's dynamics
            clipped = finish(tau, qd, selected > 1, own)  # hybrid_finish_at
            if self._hbm[HB_STATUS]:  # (a linear solve failed: numba's error)
                self._solved()
            if clipped:  # what the pen will do along n
                log(self._hs[HS_A_N] + self._achieved(self._out - self._wanted, self.normal), own)  # hybrid_log_at
            return self._command
        h = self._clock(t)
        t0, rate, last = self._reference_index  # TaskReference.index(self.task_time)
        k = int((self.task_time - t0) * rate + 0.5)
        k = 0 if k < 0 else (last if k > last else k)
        ts = self.task_space
        m, d = ts.model, ts.data
        ts.q, ts.qd = q, qd  # TaskSpace.update's Pinocchio part (TaskSpace.evaluate)
        pin.forwardKinematics(m, d, q, qd, ts._zero)
        rebias = self.rebias
        offset = self._no_offset if rebias is None or not rebias.moments else rebias.offset
        n = self.normal
        chained = self._chained
        if chained:  # the frames' kinematics composed from that pass in the kernel
            J = ts.J = self._chains[0].J  # type: ignore[index]
            chained[0](qd, k, wrench, offset, offset is not self._no_offset, n, own, chained[3], chained[4])
        else:
            pin.computeJointJacobians(m, d)
            pin.updateFramePlacements(m, d)
            J = ts.J = pin.getFrameJacobian(m, d, ts.tool_frame, _LWA)
            sensed(J, qd, k, wrench, offset, offset is not self._no_offset, n, own)  # hybrid_sensed
        F = self._F
        b = self._hbuf
        if self.estimate_normal:
            n = self._update_normal(F, h)
            f_s, y, yd = self._along(n, F)
        else:
            f_s, y, yd = b[HB_SCALARS : HB_SCALARS + 3].tolist()
        touching, force_mode, f_cmd, s, y_cmd, a_n = self._normal_axis(t, h, k, F, self._FS, n, f_s, y, yd)
        pressing = touching and self.phase is Phase.CONTACT
        if chained:
            chained[1](k, h, a_n, n, own)  # hybrid_acceleration_chain_at: the laws' task acceleration, qdd
            tau = pin.rnea(m, d, q, qd, self._qdd)  # D qdd + C qd + g: the model's dynamics
            clipped = chained[2](tau, qd, pressing, a_n, n, own)  # hybrid_actuate_chain_at
        else:
            bias = pin.getFrameClassicalAcceleration(m, d, ts.tool_frame, _LWA).vector  # Jdot qd
            acceleration(k, h, a_n, n, bias, J, own)  # hybrid_acceleration: the laws' task acceleration, qdd
            tau = pin.rnea(m, d, q, qd, self._qdd)  # D qdd + C qd + g: the model's dynamics
            J_s = pin.getFrameJacobian(m, d, ts.sensor_frame, _LWA)  # (a C-ordered array: checked at the first tick)
            clipped = actuate(tau, J_s, qd, J, pressing, a_n, n, own)  # hybrid_actuate
        if self._hbm[HB_STATUS]:  # (a linear solve failed: numba's error)
            self._solved()
        if clipped:
            a_n += self._achieved(self._out - self._wanted, n)  # clipped: what the pen will do along the normal
        self._inflight.append(a_n)
        ob = self.observer
        model = 2.0 if ob.confident else (1.0 if ob.ever_touched else 0.0)
        record(self._diagnostics, k, int(self.phase), force_mode, f_s, f_cmd, s, y_cmd, n, model)  # hybrid_record
        return self._command

    def update_plain(self, state: State) -> Command:
        """:meth:`update` in numpy: what the compiled tick (:func:`hybrid_sensed`, :func:`hybrid_acceleration`,
        :func:`hybrid_actuate`) is tested against."""
        t = state.t
        h = self._clock(t)
        ref = self.reference
        k = ref.index(self.task_time)
        x_ref, xd_ref, xdd_ref = ref.x[k], ref.xd[k], ref.xdd[k]
        ts = self.task_space
        ts.update(state.q, state.qd, x_ref[3:])
        rebias = self.rebias
        wrench = state.wrench if rebias is None or not rebias.moments else state.wrench - rebias.offset
        F = self.tool.external_frame0(wrench, ts.sensor_rotation())
        np.clip(F, -self.wrench_limit, self.wrench_limit, out=F)
        n = self._update_normal(F, h) if self.estimate_normal else self.normal
        f_s, y, yd = self._along(n, F)
        touching, force_mode, f_cmd, s, y_cmd, a_n = self._normal_axis(t, h, k, F, None, n, f_s, y, yd)
        a = self.position_law(x_ref, xd_ref, xdd_ref, n, h)
        a[:3] += n * a_n  # S and S': the normal from its own law, everything else from the position law
        tau = ts.torque(a)
        tau -= ts.sensor_jacobian().T @ F  # compensate the contact force acting on the motion
        wanted = tau + self.friction(self._friction_rate(state.qd, touching, n, a_n))
        tau = self.limits(wanted)
        if tau is not wanted:  # clipped at the actuators' limits: what the pen will actually do along the normal
            a_n += self._achieved(tau - wanted, n)
        self._inflight.append(a_n)
        self._record(k, force_mode, f_s, f_cmd, s, y_cmd, n)
        return Command(Mode.TORQUE, tau)

    def _clock(self, t: float) -> float:
        """The time elapsed since the previous tick (s; the nominal period at the first), the task's clock
        advanced by it (stopped while the pen looks for the plate, and while it brakes)."""
        h = self.dt if self._t_prev is None else min(max(t - self._t_prev, 1e-6), 0.05)
        settling = 0.0 <= t - self.first_touch_time < self.gains.brake_time  # (first_touch_time: inf before it)
        if self._t_prev is not None and self.phase is not Phase.APPROACH and not settling:
            self.task_time += h
        self._t_prev = t
        return h

    def _along(self, n: FloatArray, F: FloatArray) -> tuple[float, float, float]:
        """The normal force (N), the tool's normal position (m) and rate (m/s) along ``n``."""
        ts = self.task_space
        f_s = -float(n @ F[:3])  # the plate pushes the pen towards the robot: compression positive
        y = float(n @ (ts.x[:3] - self.pivot)) + self._pivot_y  # (= n . p for the taught normal)
        return f_s, y, float(n @ ts.x_dot[:3])

    def _normal_axis(
        self,
        t: float,
        h: float,
        k: int,
        F: FloatArray,
        F_sensor: FloatArray | None,
        n: FloatArray,
        f_s: float,
        y: float,
        yd: float,
    ) -> tuple[int, int, float, float, float, float]:
        """The tick's observation, phase, selection (Eq. 36-37), sensor re-bias and the normal axis's law: returns
        whether the contact is felt, S'22, the force aimed at (N), the surface prediction (m), the normal position
        aimed at (m) and the normal acceleration (m/s^2). ``F_sensor``: ``F`` in the sensor frame, if at hand."""
        g = self.gains
        ts = self.task_space
        ref = self.reference
        f_r = float(self.f_ref[k])
        self.observer.observe(t, y, yd, f_s, ts.x[:3])
        touching = unit_step(f_s, g.threshold)
        self._advance_phase(t, k, touching)
        if self.phase is Phase.CONTACT and k < self.first_press_index:
            f_r = max(f_r, self.touch_force)  # once found, the plate is kept in light contact until the first press
        force_mode = force_selected(f_r, f_s, g.threshold)  # Eq. 37
        rebias = self.rebias
        if rebias is not None:  # the pen hangs free (no force expected, none felt): the sensor's zero measured
            free = not force_mode
            R_s = ts.sensor_rotation()
            if not free:
                external = F
            elif F_sensor is not None:
                external = F_sensor
            else:
                external = np.concatenate((R_s.T @ F[:3], R_s.T @ F[3:]))
            change = rebias.observe(free, external)
            if change is not None and self.estimate_normal:  # the readings' line moves with the zero
                self.force_line.shift(R_s @ change[:3])
        s, s_dot, s_ddot = self.observer.predict(t)
        y_taught = self.contact.y0 + float(self.taught_height[k])
        eq38 = self.eq38.update(y_taught + self.eq38.offset - y, f_s, h)  # Eq. 38 runs while in contact
        f_cmd = 0.0
        compliant = self.phase is not Phase.CONTACT or (
            not touching and not force_mode and self.reference_update == "predict" and self.observer.stale(t)
        )
        if self.phase is not Phase.CONTACT:  # nothing known of the plate: compliant
            a_n, y_cmd = self.compliant_law(k, y, yd)
        elif touching:  # S'22 = 1 and the contact felt: the force law
            f_cmd = self.force_target(t, k, f_r, f_s, h)
            a_n = self.force_law(f_cmd, k, s_ddot)
            y_cmd = self.contact.y0 + s + f_cmd / self.contact.stiffness
        elif force_mode:  # S'22 = 1, contact expected and not felt: towards the predicted surface, and beyond
            # (faster where no model predicts the plate: the surface held is only where it was last seen)
            self._approach_extra += (g.approach_speed if self.observer.confident else g.search_speed) * h
            f_cmd = f_r
            y_cmd = self.contact.y0 + s + self._approach_extra + f_r / self.contact.stiffness
            a_n = self.normal_position_law(y_cmd, s_dot, s_ddot, y, yd)
        else:  # S22 = 1: position control, the taught height above where the plate is (Eq. 38 or predicted)
            self._approach_extra = 0.0
            self.force_integral *= 0.99  # the integral fades between letters
            offset = s if self.reference_update == "predict" else eq38
            if compliant:
                # no model, and the tracker's extrapolation has expired: where the plate is now is unknown again,
                # so the normal is compliant again (a pen stopped stiffly where the plate was last seen would be
                # a stiff obstacle in its way), aimed at the taught height above where it was last seen
                a_n, y_cmd = self.compliant_law(k, y, yd, offset)
            else:
                y_cmd = y_taught + offset
                yd_cmd = float(n @ ref.xd[k, :3]) + (s_dot if self.reference_update == "predict" else 0.0)
                ydd_cmd = float(n @ ref.xdd[k, :3]) + (s_ddot if self.reference_update == "predict" else 0.0)
                a_n = self.normal_position_law(y_cmd, yd_cmd, ydd_cmd, y, yd)
        if touching:
            self._approach_extra = 0.0
        if not compliant:  # the compliant law starts afresh from where the pen is, the next time it is used
            self._hover_y = None
        return touching, force_mode, f_cmd, s, y_cmd, a_n

    def _typed_state(self, qd: FloatArray, wrench: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The state's arrays as the kernels' typed entries take them (:func:`~itech_arm.compiled.vector`), kept
        to compare with the next tick's when they are that already (a backend's own buffers); at the first tick,
        :func:`hybrid_sensed_at`, :func:`hybrid_acceleration_at` and :func:`hybrid_actuate_at` compiled for the
        types of their arguments (:func:`~itech_arm.compiled.entry`) and the controller's own arrays packed by
        address (:class:`~itech_arm.addressed.Block`)."""
        if not self._typed:
            from numba import types

            ts = self.task_space
            R_s = ts.sensor_rotation()
            if not (ts.R.flags.f_contiguous and R_s.flags.f_contiguous):  # (Eigen's column-major matrices)
                raise TypeError("expected the tool's and sensor's rotations as Fortran-ordered views of Pinocchio's")
            J_s = pin.getFrameJacobian(ts.model, ts.data, ts.sensor_frame, _LWA)
            if not (J_s.flags.c_contiguous and J_s.dtype == np.float64):  # (J_s^T F through BLAS as numpy does it)
                raise TypeError("expected Pinocchio's frame Jacobians as C-ordered float64 arrays")
            own = [ts._buf, ts.p, ts.R, R_s, self.reference.samples, self._hpar, self._hbuf, self.saturation.torque]
            chains = self._chains
            if chains is not None:  # (then the chains' outputs: J, Jdot qd, J_s)
                own += [chains[0].J, chains[0].bias, chains[1].J]
            ob = self.observer
            whole = chains is not None and not self.estimate_normal and ob.compiled and self.f_ref.flags.c_contiguous
            if whole:  # (then the whole tick's state, parameters, reference, normal, observer, Eq. 38, record)
                self._normal_parameters()
                own += [self._hs, self._hn, self.f_ref, self.f_ref_rate, self.taught_height, self.normal, ob._ob]
                own += [self.eq38.state, self._diagnostics]
            self._own = Block(*own)
            A1, A2, i64, f64, b1 = array(1), array(2), types.int64, types.float64, types.boolean
            if chains is not None:
                self._chained = (
                    entry(hybrid_sensed_chain_at, A1, i64, A1, A1, b1, A1, i64, i64, i64),
                    entry(hybrid_acceleration_chain_at, i64, f64, f64, A1, i64),
                    entry(hybrid_actuate_chain_at, A1, A1, b1, f64, A1, i64),
                    chains[0].address,
                    chains[1].address,
                )
            if whole:
                assert chains is not None
                if ob._observe is None:
                    ob._entry()
                self._whole = (
                    entry(hybrid_observe_at, f64, A1, A1, A1, b1, i64, i64, i64, i64),
                    entry(hybrid_normal_at, f64, i64),
                    entry(hybrid_finish_at, A1, A1, b1, i64),
                    entry(hybrid_log_at, f64, i64),
                    chains[0].address,
                    chains[1].address,
                )
            self._typed = (
                entry(hybrid_sensed_at, A2, A1, i64, A1, A1, b1, A1, i64),
                entry(hybrid_acceleration_at, i64, f64, f64, A1, A1, A2, i64),
                entry(hybrid_actuate_at, A1, array(2, "C"), A1, A2, b1, f64, A1, i64),
                entry(hybrid_record, array(1, "C"), i64, i64, i64, f64, f64, f64, f64, A1, f64),
                self._own.address,
            )
        tqd, tw = vector(qd), vector(wrench)
        if tqd is qd and tw is wrench:
            self._qd_typed, self._wrench_typed = qd, wrench
            if self._whole and qd.flags.c_contiguous and wrench.flags.c_contiguous:  # (the backend's own arrays)
                from numba import types

                assert self._own is not None
                ts, i64, parts = self.task_space, types.int64, self._whole
                self._own_state = Block(*self._own.arrays, qd, wrench, ts.data.tau)  # (keeps them alive)
                self._fast = (
                    qd, wrench, entry(hybrid_tick_at, types.float64, array(1), types.boolean, i64, i64, i64, i64),
                    parts[1], entry(hybrid_finish_state_at, types.boolean, i64), pin.forwardKinematics, pin.rnea,
                    ts.model, ts.data, ts._zero, self._qdd, ts, self._own_state.address, parts[4], parts[5],
                )  # fmt: skip
        return tqd, tw

    def _normal_parameters(self) -> None:
        """The normal axis's parameters as the compiled tick takes them (``_hn``, ``HN_*``)."""
        g, c, p = self.gains, self.contact, self._hn
        t0, rate, last = self._reference_index
        p[HN_DT], p[HN_T0], p[HN_RATE], p[HN_LAST] = self.dt, t0, rate, last
        p[HN_THRESHOLD], p[HN_BRAKE_TIME], p[HN_TOUCH_HOLD] = g.threshold, g.brake_time, g.touch_hold
        p[HN_KI], p[HN_INTEGRAL_LIMIT], p[HN_OMEGA], p[HN_ZETA] = g.ki, g.integral_limit, g.omega, g.zeta
        p[HN_TOUCH_DAMPING], p[HN_TOUCH_DAMPING_LOOP] = g.touch_damping, self._touch_damping
        p[HN_STOP_DECELERATION], p[HN_APPROACH_SPEED] = g.stop_deceleration, g.approach_speed
        p[HN_SEARCH_SPEED], p[HN_HOVER_OMEGA], p[HN_CREEP_SPEED] = g.search_speed, g.hover_omega, g.creep_speed
        p[HN_APPROACH_TIMEOUT], p[HN_TOUCH_FORCE] = g.approach_timeout, self.touch_force
        p[HN_FIRST_PRESS], p[HN_FIRST_TOUCH] = self.first_press_index, self.first_touch_index
        p[HN_K], p[HN_C], p[HN_Y0] = c.stiffness, c.damping, c.y0
        p[HN_KP], p[HN_KD] = float(self.kp[0]), float(self.kd[0])
        p[HN_MEASURED_RATE], p[HN_COMMAND_DELAY] = float(self._measured_rate), self.delays.command
        p[HN_PREDICT] = float(self.reference_update == "predict")
        e = self.eq38
        p[HN_EPS], p[HN_EQ38_THRESHOLD], p[HN_EQ38_DT] = e.eps, e.f_threshold, e.dt
        p[HN_RELEASE_TIME] = self._release_time

    def _rebias(self, force_mode: int) -> None:
        """The sensor's re-bias of :meth:`_normal_axis` (the pen free: no force expected, none felt), after the
        compiled tick's normal axis (it changes nothing that axis reads in the same tick)."""
        rebias = self.rebias
        assert rebias is not None
        free = not force_mode
        change = rebias.observe(free, self._FS if free else self._F)
        if change is not None and self.estimate_normal:  # the readings' line moves with the zero
            self.force_line.shift(self.task_space.sensor_rotation() @ change[:3])
        if self._native_tick is not None:
            self._sync_rebias()

    # --- the whole tick on Pinocchio's C++ ------------------------------------------------------------------
    def compiled_tick(self, q: FloatArray, qd: FloatArray) -> tuple[int, int, Command, Callable[[], Command]] | None:
        """This controller's whole tick as compiled code a backend's own compiled loop may call instead of
        :meth:`update` (``SimRobot.run_ticks``, :func:`~itech_arm.sim.stepping.ticks_from`): ``(function, own,
        command, resume)``, the address of the C function ``int64 (double t, int64 own)``
        (:func:`hybrid_native_tick_address`), its argument (the block of :func:`hybrid_native_tick_at`), the
        command it writes, and what finishes a tick it left to Python (non-zero result: the observer's lists and
        refits, a clipped joint, the re-bias), when the tick on the state arrays ``q`` and ``qd`` (the backend's
        own) is the native one (the first :meth:`update` on those arrays after the loop's path set it up); else
        None. Calling the function at the state's time, then ``resume()`` if it returned non-zero, is
        :meth:`update` on that state, bit for bit."""
        fast = self._fast
        if self._native_tick is None and self._use_native and fast is not None and qd is fast[0]:
            self._native_setup(q)  # (the loop's path set up: the next ticks on these arrays in one call)
        nt = self._native_tick
        if nt is None or qd is not nt[0] or q is not nt[2]:
            return None
        if self.observer._address != self._observer_address:  # (its arrays packed again: a new normal)
            self._native_ints[NI_OBSERVER] = self._observer_address = self.observer._address
        function = hybrid_native_tick_address()
        return (function, nt[4], self._command, self._native_resume) if function else None

    def _native_setup(self, q: FloatArray) -> None:
        """The native tick (:func:`hybrid_native_tick_at`) on the loop's path's arrays and ``q``: Pinocchio's C++
        on a copy of the task space's model (made with the controller, :func:`~itech_arm.dynamics.native.
        native_rnea`; None, one warning: the tick stays on Pinocchio's binding), its block packed by address."""
        fast = self._fast
        assert fast is not None and self._own_state is not None
        if type(q) is not np.ndarray or q.dtype != np.float64 or q.shape != (6,) or not q.flags.c_contiguous:
            self._use_native = False
            return
        ts = self.task_space
        native = self._native
        if native is None:  # (the library could not be had: one warning said why)
            self._use_native = False
            return
        ts.q, ts.qd = q, fast[0]  # (the same arrays every tick: _achieved's q)
        a = self._native_ints
        self._observer_address = self.observer._address
        a[NI_OWN], a[NI_TOOL], a[NI_SENSOR], a[NI_OBSERVER] = fast[12], fast[13], fast[14], self._observer_address
        a[NI_KINEMATICS], a[NI_RNEA], a[NI_HANDLE] = native.kinematics, native.function, native.handle
        self._native_block = Block(
            a, q, fast[0], self._qdd, ts.data.tau, native.outputs(ts.data), self._noffset, self._nslot, self._hbuf
        )
        from numba import types

        tick = entry(hybrid_native_tick_at, types.float64, types.int64)
        self._native_tick = (fast[0], fast[1], q, tick, self._native_block.address)
        self._sync_rebias()

    def _sync_rebias(self) -> None:
        """The re-bias's state as the native tick reads it (``NT_*``, ``_noffset``): whether there is one, its free
        stretch's ticks, its offset (in use once it measured one)."""
        rebias, slot = self.rebias, self._nslot
        if rebias is None:
            slot[NT_REBIAS] = slot[NT_USE_OFFSET] = 0.0
            return
        slot[NT_REBIAS], slot[NT_REBIAS_SINCE] = 1.0, float(rebias._since)
        if rebias.moments:
            self._noffset[:] = rebias.offset
            slot[NT_USE_OFFSET] = 1.0
        else:
            slot[NT_USE_OFFSET] = 0.0
        self._offset_seen = rebias.offset

    def _solved(self) -> None:
        """Raise what numba's ``np.linalg.solve`` would have raised in the tick's kernels, if a solve failed
        (``HB_STATUS``, :func:`~itech_arm.control.lapack.solve6`)."""
        status = self._hbm[HB_STATUS]
        if status:
            self._hbm[HB_STATUS] = 0.0
            raise lapack.error(status)

    def _native_resume(self) -> Command:
        """The rest of a tick :func:`hybrid_native_tick_at` left to Python (``NT_STATUS``), in :meth:`update`'s
        order: the observer's Python (its lists, a refit, its ring) then the normal axis if it needs it, RNEA
        (``pin.rnea``, the same bits as Pinocchio's C++) and the torque; what the pen will do along the normal when
        a joint was clipped, and the record; the sensor's re-bias. Returns the command."""
        slot = self._nslot
        status, t, selected = int(slot[NT_STATUS]), float(slot[NT_T]), int(slot[NT_SELECTED])
        fast = self._fast
        assert fast is not None
        normal, finish, rnea, m, d = fast[3], fast[4], fast[6], fast[7], fast[8]
        qdd, ts, own = fast[10], fast[11], fast[12]
        if status == NATIVE_ERROR:
            self._solved()
        clipped = status == NATIVE_CLIPPED
        if status == NATIVE_OBSERVER:
            flags = selected >> 2
            f_s, y, yd = self._hbuf[HB_SCALARS : HB_SCALARS + 3].tolist()
            ob = self.observer
            ob.after_tick(flags, t, y, yd, f_s, ts.x[:3])
            self._native_ints[NI_OBSERVER] = self._observer_address = ob._address  # (a grown ring: elsewhere)
            selected = normal(t, own) if flags & (OBS_FIT | OBS_ROOM) else selected & 3  # (hybrid_normal_at)
            rnea(m, d, ts.q, ts.qd, qdd)  # D qdd + C qd + g: the model's dynamics (pin.rnea)
            clipped = finish(selected > 1, own)  # hybrid_finish_state_at
            if self._hbm[HB_STATUS]:
                self._solved()
        if clipped:  # what the pen will do along n, then the record (hybrid_log_at)
            self._whole[3](self._hs[HS_A_N] + self._achieved(self._out - self._wanted, self.normal), own)
        rebias = self.rebias
        if rebias is not None and (not selected & 1 or rebias._since):
            self._rebias(selected & 1)
        return self._command

    # --- the laws -----------------------------------------------------------------------------------------
    def position_law(
        self, x_ref: FloatArray, xd_ref: FloatArray, xdd_ref: FloatArray, n: FloatArray, h: float
    ) -> FloatArray:
        """The task acceleration of the position-controlled coordinates (S of Eq. 34): the stage-2 PID on the
        in-plane position and the orientation, the normal component removed (its law adds it)."""
        ts = self.task_space
        e = x_ref - ts.x
        ed = xd_ref - ts.x_dot
        a = xdd_ref.copy()
        e[:3] -= n * float(n @ e[:3])
        ed[:3] -= n * float(n @ ed[:3])
        a[:3] -= n * float(n @ a[:3])
        self._plane_integral += e * h
        return a + self.kp * e + self.kd * ed + self.ki * self._plane_integral

    def normal_position_law(self, y_cmd: float, yd_cmd: float, ydd_cmd: float, y: float, yd: float) -> float:
        """The normal acceleration (m/s^2) under position control (S22 = 1): the stage-2 PD gains."""
        return ydd_cmd + float(self.kp[0]) * (y_cmd - y) + float(self.kd[0]) * (yd_cmd - yd)

    def compliant_law(self, k: int, y: float, yd: float, offset: float = 0.0) -> tuple[float, float]:
        """While nothing is known of the plate: a soft spring (``hover_omega``) to the taught height (above the
        plate at rest, or ``offset`` m beyond it: where the plate was last seen), towards which the aim moves no
        faster than ``creep_speed`` in the plate's direction; at the first touch-down point a creep at
        ``creep_speed`` towards the plate. Returns the normal acceleration and the normal position aimed at."""
        g = self.gains
        w = g.hover_omega
        if self.phase is Phase.APPROACH:
            return 2.0 * w * (g.creep_speed - yd), y
        ref = self.reference
        n = self.normal
        goal = self.contact.y0 + float(self.taught_height[k]) + offset
        # the taught height, but never moving towards the plate faster than the creep
        if self._hover_y is None:
            self._hover_y = y
        h = self.dt
        rate = max(min((goal - self._hover_y) / h, g.creep_speed), float(n @ ref.xd[k, :3]) - 1.0)
        self._hover_y += rate * h
        return w * w * (self._hover_y - y) + 2.0 * w * (rate - yd), self._hover_y

    def force_target(self, t: float, k: int, f_r: float, f_s: float, h: float) -> float:
        """The force the law aims at (N): the reference plus the integral of the force error; right after the
        first touch, and until the first stroke begins, at least ``touch_force`` (a light contact, kept), and
        after the first touch at least what is left of its peak (:attr:`touch_peak`) above the touch force, let
        go with the time constant ``touch_release`` loop reactions (a slow loop let the pen off the plate)."""
        g = self.gains
        target = f_r
        since = t - self.first_touch_time
        release = 0.0  # N: what is left of the first touch's peak above the touch force (loops slower than FAST_LOOP)
        if since >= 0.0 and not self._measured_rate:
            if since < g.touch_hold:
                self.touch_peak = max(self.touch_peak, f_s)
            release = max(self.touch_peak - self.touch_force, 0.0) * math.exp(-since / self._release_time)
        if k < self.first_press_index or since < g.touch_hold:
            target = max(target, self.touch_force + release)
        else:
            target = max(target, release)
        if since > g.brake_time:  # (not while the first touch is braked: its overshoot would wind it up)
            lim = g.integral_limit
            self.force_integral = min(max(self.force_integral + g.ki * (target - f_s) * h, -lim), lim)
        return float(max(target + self.force_integral, 0.0))

    def force_law(self, f_cmd: float, k: int, s_ddot: float) -> float:
        """The normal acceleration (m/s^2) that brings the force to ``f_cmd`` (N): a PD on the penetration,
        predicted across the loop's delays (see the module docstring)."""
        c = self.contact
        g = self.gains
        ob = self.observer
        ff = s_ddot  # the plate's acceleration: from its model, else from the tracker's recent quadratic
        d, v = ob.penetration, ob.penetration_rate
        tau_c = self.delays.command
        if tau_c > 0.0:  # roll forward over the commands already on their way, each for the time it will act
            dt = self.dt
            first = tau_c - (len(self._inflight) - 1) * dt  # the oldest acts for what remains of the delay
            for j, a_j in enumerate(self._inflight):
                h = dt if j else max(min(first, dt), 0.0)
                d += v * h + 0.5 * (a_j - ff) * h * h
                v += (a_j - ff) * h
        v_cmd = float(self.f_ref_rate[k]) / c.stiffness
        d_cmd = (f_cmd - c.damping * v_cmd) / c.stiffness
        w = g.omega
        a_n = ff + w * w * (d_cmd - d) + 2.0 * g.zeta * w * (v_cmd - v)
        if ob.t_now - ob.contact_since < g.brake_time and v > v_cmd:  # a contact begins: brake the closing speed
            a_n -= self._touch_damping * (v - v_cmd)
            if self._touch_damping < g.touch_damping and self._measured_rate:  # no room for the rate gain: brake
                room = max(d_cmd - d, 1e-5)  # m of penetration left before the force aimed at
                a_n = min(a_n, ff - min((v - v_cmd) ** 2 / (2.0 * room), g.stop_deceleration))
        return a_n

    # --- internals ----------------------------------------------------------------------------------
    def _friction_rate(self, qd: FloatArray, touching: int, n: FloatArray, a_n: float) -> FloatArray:
        """The joint rate (rad/s) the friction feedforward is taken at: the measured one, and while the force law
        presses, the measured one with the normal acceleration it asks (``a_n``, m/s^2) over the loop's reaction
        added along the normal: the rate the command will meet (beyond the paper). The compiled tick takes the same
        rate in :func:`friction_rate` (called by :func:`hybrid_actuate`): a change here is a change there too
        (``tests/test_kernels.py::test_friction_rate_kernel_equals_plain`` holds them together)."""
        if not touching or self.phase is not Phase.CONTACT:
            return qd
        dx = self._dx
        dx[:3] = n * (a_n * self._reaction)
        return qd + np.linalg.solve(self.task_space.J, dx)

    def _achieved(self, dtau: FloatArray, n: FloatArray) -> float:
        """The normal acceleration (m/s^2) a torque change ``dtau`` adds: ``n . J D^-1 dtau``."""
        ts = self.task_space
        D = pin.crba(ts.model, ts.data, ts.q)
        return float(n @ (ts.J[:3] @ np.linalg.solve(D, dtau)))

    def _advance_phase(self, t: float, k: int, touching: int) -> None:
        if self.phase is Phase.HOVER and k >= self.first_touch_index:
            self.phase = Phase.APPROACH
            self.approach_start = t
        if self.phase is not Phase.CONTACT and touching:
            self.phase = Phase.CONTACT
            self.first_touch_time = t
        elif self.phase is Phase.APPROACH and t - self.approach_start > self.gains.approach_timeout:
            self.phase = Phase.CONTACT  # no plate within reach: carry on (every stroke will count as missed)

    def _record(self, k: int, force_mode: int, f_s: float, f_cmd: float, s: float, y_cmd: float, n: FloatArray) -> None:
        d = self.diagnostics
        d["reference_index"] = k
        d["phase"] = int(self.phase)
        d["force_mode"] = force_mode
        d["f_measured"] = f_s
        d["f_command"] = f_cmd
        d["surface"] = s
        d["y_command"] = y_cmd
        d["normal"] = n
        d["surface_model"] = 2.0 if self.observer.confident else (1.0 if self.observer.ever_touched else 0.0)

    def _update_normal(self, F: FloatArray, h: float) -> FloatArray:
        """Beyond the paper (its Section 5.1.4 names it future work): with surface friction neglected the contact
        force is normal to the plate, so its measured direction is the plate's normal. While the pen presses
        with more than 1.5 N, the estimate follows that direction through a first-order filter, and the selection
        frame (force control along it, position control across it) turns with it."""
        f = F[:3]
        magnitude = float(np.sqrt(f @ f))
        quiet = abs(magnitude - self._force_magnitude_prev) < 30.0 * h  # impacts carry the pen's inertia: skip
        self._force_magnitude_prev = magnitude
        if magnitude > 1.5 and quiet:
            # the sensor's offset across the normal, taken from the readings' line (ForceLine), comes off first
            self.force_line.add(f, -float(f @ self.normal), h)
            f = f - self.force_line.offset(self.normal)
            magnitude = float(np.sqrt(f @ f))
            n = self.normal + (self._normal_gain * h) * (-f / magnitude - self.normal)
            n = n / float(np.sqrt(n @ n))
            if float(n @ self.taught_normal) > math.cos(math.radians(35.0)):  # within 35 deg of the taught one
                self.normal = n
                self.plane_projector = np.eye(3) - np.outer(n, n)
                self.observer.set_normal(n)
        return self.normal


def condition_reference(f: ArrayLike, rate: float, max_rate: float = 25.0) -> FloatArray:
    """The learned force made usable as a reference: negative values to zero, and its rate of change clipped to
    ``max_rate`` (N/s) forwards and backwards in time (so spikes at touch-down and release are cut symmetrically).

    >>> np.round(condition_reference([0, 0, 5, 5, 0, 0], rate=10.0, max_rate=25.0), 2).tolist()
    [0.0, 0.0, 2.5, 2.5, 0.0, 0.0]
    """
    x = np.maximum(np.asarray(f, dtype=np.float64), 0.0)
    step = max_rate / rate
    out = x.copy()
    for k in range(1, len(out)):  # rising edges: at most `step` above the previous sample
        out[k] = min(out[k], out[k - 1] + step)
    for k in range(len(out) - 2, -1, -1):  # falling edges, in reverse
        out[k] = min(out[k], out[k + 1] + step)
    return out
