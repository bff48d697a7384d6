"""First-order impedance control (Section 5.2, Fig. 10; Eq. 39-41).

The mechanical impedance relates the force on the end effector to its motion (Eq. 39, read as force over
velocity): ``Z_m(s) = F(s) / (s X(s))`` with ``s Z_m(s) = M s^2 + D s + K`` (Eq. 40). The paper's loop shapes
damping and stiffness, not inertia (M = 0, "first-order impedance"): the position and velocity references are
modified by the measured contact wrench,

    X_mod = X_ref - K_F1 F,    X_dot_mod = X_dot_ref - K_F2 F,

and the joint torques come from a task-space PD through the transposed Jacobian (Eq. 41),

    tau = J^T (K_1 dX + K_2 dX_dot) + g(q),    dX = X_mod - X,

with ``X = [p; phi]`` (ZYX Euler angles, the orientation part turned into a moment by T^-T as in Eq. 32).
:func:`modification_gains` picks K_F1, K_F2 for a desired stiffness K_d and damping D_d along each axis.

**At a slow loop** (beyond the paper, whose loop ran fast): the gains are ours, tuned at 1 kHz, and the law has
no inertia compensation, so each task coordinate's PD acts on the arm's own task-space mass (its operational
inertia: 8-160 kg here, the joints' reflected rotor inertia), and along the normal the reference modification
closes a second loop through the stiff contact (stiffness ``K_1 K_F1 k`` with ``K_1 K_F1 = 375``). Behind a
zero-order hold of period T each must stay within its loop's reach, as the hybrid controller's laws do
(:func:`within_reach`: the damping rate ``K_2 / m`` below ``DAMPING_REACH / T``, the natural frequency below
``STIFFNESS_REACH / T``, the contact loop's below ``CONTACT_REACH / T``; the desired impedance ``K_d, D_d``
kept), and a command delay is predicted across (:class:`Impedance` with ``predict``: the joint state rolled
forward over the commands in flight through the model's forward dynamics, :func:`forward_over`, and the
contact force over the same time from the surface the hybrid's :class:`~itech_arm.control.surface.SurfaceObserver`
sees in the encoders and the wrist sensor). Below about 100 Hz the force feedback that hides the arm's own mass
at 1 kHz is out of reach, so the predicted law also feeds that mass forward (the reference's acceleration and,
in contact, the observed surface's, through the model's inertia) and damps the pen's rate relative to the
observed surface (:func:`contact_damping`). A plate that starts or stops leaves the pen for a moment whatever
the law (at 100 Hz it moves a period's 0.6 mm past the pen's 0.56 mm press before the law knows): the observer
then drops a model the contact contradicts (``SurfaceObserver(surprise=)``: on the still plate's trusted model
the law, back on the plate 18 mm on, took the contact for 200 N), and off the plate the normal is a damped spring
of its own mass, towards the surface last touched, whose contact is anticipated, or towards the reference once
the pen has passed it (``FREE_FREQUENCY``). At 1 kHz with no delay nothing changes.

**The impedance the law realizes.** :func:`modification_gains` matches ``Z(s) = (K1 + K2 s) / (1 + K1 K_F1 +
K2 K_F2 s)``, which takes the rate modification on the force's rate; Eq. 41 as written (and coded) modifies the
rate reference by ``K_F2 F`` itself, so on a massless pen ``F = (K1 dX + K2 dX_dot) / (1 + K1 K_F1 + K2 K_F2)``
(:func:`realized_impedance`): with the 1 kHz gains 141 N/m and 9.4 N s/m along the normal, not the 80 and 40
asked (the 1 kHz circle presses the still plate with 5.58 N, 141 N/m x 39.5 mm). The 1 kHz loop is kept as it
is (its figures are the headline's); a slower loop keeps what the 1 kHz loop realizes (:func:`within_reach`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.addressed import Block, block_at, floats, fmatrix, ints, rows
from itech_arm.arm import Arm
from itech_arm.compiled import array, entry, kernel, vector
from itech_arm.control import task_space
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits, actuate, actuation_parameters
from itech_arm.control.compensation import ToolCompensation, external_frame0
from itech_arm.control.surface import ContactModel, SurfaceObserver
from itech_arm.control.task_space import Chain, TaskSpace
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
TaskRef = Callable[[float], tuple[FloatArray, FloatArray]]

DAMPING_REACH = 0.9  # a coordinate's damping rate K_2 / m x period at most (a held rate loop is deadbeat at 1)
STIFFNESS_REACH = 0.8  # its natural frequency sqrt(K_1 / m) x period at most (a held PD is stable below 1)
CONTACT_REACH = 0.35  # the loop through the contact, sqrt(K_1 K_F1 k / m) x period at most (1 kHz: 0.17)
CONTACT_DAMPING_RATIO = 0.7  # the damping ratio of the pen on the contact, given by contact_damping below 1 kHz
TRACKER_REACH = 0.2  # the surface tracker's bandwidth x period at most (its triple pole; 30 rad/s at 1 kHz)
SURPRISE = 1e-3  # m: the observed surface this far from the trusted model's (or the pen pressing no plate) drops it
# Off the plate since a touch, the predicted law's normal (its own mass m, from the model's inertia) is a damped
# spring of its own (beyond the paper; within reach its K_1 K_F1 loop left a 125 kg pen on 537 N/m at 50 Hz, a
# 2 rad/s swing damped 0.07 that came back to a stopped plate after 0.6 s at 55 mm/s, 36 N):
FREE_FREQUENCY = 5.5  # rad/s: towards the reference when no surface is known (the plate receded), m w^2
APPROACH_FREQUENCY = 12.0  # rad/s: towards the surface where it was last touched, while the pen has not passed it
APPROACH_BEYOND = 2e-3  # m: that target beyond the surface (crossing it at about w x this)
FREE_DAMPING_RATIO = 1.0
REFERENCE_STEP = 1e-3  # s, the central difference that gives the reference's acceleration

# Impedance's buffer: F (its diagnostics record), the command; its parameters: K_1, K_2, K_F1, K_F2, the tool,
# the actuation
IM_F, IM_OUT, IM_BUFFER = 0, 6, 12
IM_K1, IM_K2, IM_KF1, IM_KF2, IM_RTS, IM_TOOL, IM_ACT = 0, 6, 12, 18, 24, 33, 39


@kernel
def eq41_torque(
    x_ref: FloatArray, xd_ref: FloatArray, qd: FloatArray, wrench: FloatArray, J: FloatArray, p_tool: FloatArray,
    R: FloatArray, g: FloatArray, p: FloatArray, ts: FloatArray, buf: FloatArray, saturated: IntArray,
) -> None:  # fmt: skip
    """Fig. 10 and Eq. 41: the sensed wrench ``F`` (pen's weight removed, frame 0) into ``buf[IM_F:]``, the
    modified references ``X_mod = X_ref + K_F1 F``, ``X_dot_mod = X_dot_ref + K_F2 F`` (``F`` is what the world
    applies to the pen: the environment's push is ``-F``), ``gamma = K_1 (X_mod - X) + K_2 (X_dot_mod - X_dot)``
    with ``X = [p; phi]`` (:func:`~itech_arm.control.task_space.task_state`, Euler branch nearest ``x_ref``),
    ``tau = J^T w(gamma) + g(q)`` (the orientation part through ``T^-T``, Eq. 32:
    :func:`~itech_arm.control.task_space.euler_wrench`), then friction compensation and the torque limits into
    ``buf[IM_OUT:]``."""
    R_s = np.empty((3, 3))  # the sensor's orientation, from the tool's
    task_space.sensor_rotation(R, p[IM_RTS : IM_RTS + 9].reshape(3, 3), R_s)
    F = buf[IM_F : IM_F + 6]
    external_frame0(wrench, R_s, p[IM_TOOL : IM_TOOL + 6], F)
    task_space.task_state(J, p_tool, R, qd, x_ref[3:6], True, ts)
    gamma = np.empty(6)
    for i in range(6):
        x_mod = x_ref[i] + p[IM_KF1 + i] * F[i]
        xd_mod = xd_ref[i] + p[IM_KF2 + i] * F[i]
        gamma[i] = p[IM_K1 + i] * (x_mod - ts[task_space.X + i]) + p[IM_K2 + i] * (xd_mod - ts[task_space.XD + i])
    w = np.empty(6)
    task_space.euler_wrench(gamma, ts, R, w)
    tau = np.empty(6)
    for j in range(6):
        acc = 0.0
        for i in range(6):
            acc += J[i, j] * w[i]
        tau[j] = acc + g[j]
    actuate(tau, qd, p[IM_ACT:], saturated, buf[IM_OUT : IM_OUT + 6])


@kernel
def eq41_chain_at(
    x_ref: FloatArray, xd_ref: FloatArray, qd: FloatArray, wrench: FloatArray, own: int, chain: int
) -> None:
    """:func:`eq41_torque` after a single Pinocchio pass, the gravity's (``g(q)``; its forward pass leaves the
    joints' local placements): the tool's placement and Jacobian composed from them
    (:func:`~itech_arm.control.task_space.chain_forward`, :func:`~itech_arm.control.task_space.frame_kinematics`:
    what ``computeFrameJacobian`` gives, to the last bit) into the ``chain``'s block, then Fig. 10 and Eq. 41
    (``own``: the :class:`~itech_arm.addressed.Block` of the Jacobian, the tool's position and rotation, ``g``,
    the parameters, the task-space buffer, the buffer, the saturation counts)."""
    task_space.chain_forward(chain, 6)
    task_space.frame_kinematics(chain, 6, False)
    b = block_at(own, 8)
    eq41_torque(
        x_ref, xd_ref, qd, wrench, rows(b, 0, 6), floats(b, 1), fmatrix(b, 2, 3), floats(b, 3), floats(b, 4),
        floats(b, 5), floats(b, 6), ints(b, 7),
    )  # fmt: skip


def modification_gains(K_d: ArrayLike, D_d: ArrayLike, K1: ArrayLike, K2: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """K_F1 (m/N) and K_F2 (m/(N s)) that give the first-order impedance ``F = K_d dx + D_d dx_dot`` (Eq. 40
    with M = 0) at low frequency, for the PD gains K1 (N/m) and K2 (N s/m) of Eq. 41, per axis.

    With the modified references the loop's impedance is ``Z(s) = (K1 + K2 s) / (1 + K1 K_F1 + K2 K_F2 s)``;
    matching its value and slope at s = 0 to ``K_d + D_d s`` gives ``K_F1 = 1/K_d - 1/K1`` and
    ``K_F2 = (K2 (1 + K1 K_F1) - D_d (1 + K1 K_F1)^2) / (K1 K2)``. ``K_d = inf`` keeps an axis stiff (zeros).

    >>> kf1, kf2 = modification_gains([100.0], [50.0], [20000.0], [2000.0])
    >>> round(float(kf1[0]), 5), round(float(kf2[0]), 4)
    (0.00995, -0.04)
    """
    Kd = np.asarray(K_d, dtype=np.float64)
    Dd = np.asarray(D_d, dtype=np.float64)
    k1 = np.asarray(K1, dtype=np.float64)
    k2 = np.asarray(K2, dtype=np.float64)
    stiff = ~np.isfinite(Kd)
    with np.errstate(divide="ignore", invalid="ignore"):
        kf1 = np.where(stiff, 0.0, 1.0 / Kd - 1.0 / k1)
        g = 1.0 + k1 * kf1
        kf2 = np.where(stiff, 0.0, (k2 * g - Dd * g * g) / (k1 * k2))
    return np.asarray(kf1, dtype=np.float64), np.asarray(kf2, dtype=np.float64)


@dataclass(frozen=True)
class ImpedanceGains:
    """Eq. 41's PD gains per task coordinate ([x, y, z] in N/m and N s/m; [alpha, beta, gamma] in Nm/rad and
    Nm s/rad) and the reference modification gains K_F1, K_F2 per coordinate (the contact wrench's
    [f; moment] components act on the same coordinate)."""

    K1: FloatArray
    K2: FloatArray
    KF1: FloatArray
    KF2: FloatArray
    # N s/m along the compliant coordinate, on the pen's rate relative to the observed surface while in contact
    # (the predicted law only; 0: none): :func:`contact_damping`
    contact_damping: float = 0.0

    @staticmethod
    def compliant_along(normal_axis: int = 1, K_d: float = 80.0, D_d: float = 40.0) -> ImpedanceGains:
        """Stiff in the plate's plane and in orientation; along the plate normal (task axis ``normal_axis``)
        the first-order impedance ``K_d`` (N/m), ``D_d`` (N s/m)."""
        K1 = np.array([30_000.0, 30_000.0, 30_000.0, 150.0, 150.0, 150.0])
        K2 = np.array([2_000.0, 2_000.0, 2_000.0, 6.0, 6.0, 6.0])
        Kd = np.full(6, np.inf)
        Dd = np.zeros(6)
        Kd[normal_axis], Dd[normal_axis] = K_d, D_d
        KF1, KF2 = modification_gains(Kd, Dd, K1, K2)
        return ImpedanceGains(K1, K2, KF1, KF2)


def realized_impedance(gains: ImpedanceGains, axis: int) -> tuple[float, float]:
    """The stiffness (N/m) and damping (N s/m) that Eq. 41 with Fig. 10's modified references realizes along the
    task coordinate ``axis`` on a massless pen: at rest against the environment's push, ``0 = K_1 (dX + K_F1 F)
    + K_2 (dX_dot + K_F2 F) + F``, so ``-F = K dX + D dX_dot`` with ``K = K_1 / G``, ``D = K_2 / G`` and ``G = 1 +
    K_1 K_F1 + K_2 K_F2`` (the rate modification acts on ``F``, not on its rate as :func:`modification_gains`
    assumes).

    >>> g = ImpedanceGains.compliant_along(1, 80.0, 40.0)
    >>> [round(v, 1) for v in realized_impedance(g, 1)]  # what the 1 kHz loop presses and yields with
    [141.2, 9.4]
    """
    G = 1.0 + gains.K1[axis] * gains.KF1[axis] + gains.K2[axis] * gains.KF2[axis]
    return float(gains.K1[axis] / G), float(gains.K2[axis] / G)


def within_reach(
    gains: ImpedanceGains, mobility: ArrayLike, dt: float, environment_stiffness: float = 0.0
) -> ImpedanceGains:
    """Eq. 41's gains as a loop of period ``dt`` (s) can hold them, on an arm whose task coordinates have the
    ``mobility``: the inverse operational inertia ``J D^-1 J^T`` (6 x 6, 1/kg, 1/(kg m^2) and 1/(kg m)) or its
    diagonal (6,). Each coordinate's damping rate ``K_2 mu`` within ``DAMPING_REACH / dt`` and natural frequency
    ``sqrt(K_1 mu)`` within ``STIFFNESS_REACH / dt`` (the gain lowered where it is beyond). Along a compliant
    coordinate (``K_F1 > 0``) against an environment of ``environment_stiffness`` (N/m; 0: not known, not
    limited), the loop the modified reference closes through the contact, ``sqrt(G k mu)`` with ``G`` the force
    feedback's factor (:func:`realized_impedance`), within ``CONTACT_REACH / dt``: there ``K_1 = G K``, ``K_2 = G
    D``, ``K_F2 = 0`` and ``K_F1 = (G - 1) / K_1``, so that the stiffness ``K`` and damping ``D`` the asked gains
    realize stay what they were, and the pen on the contact gets :func:`contact_damping`. With the full matrix the
    coordinates' coupling is counted too: the largest damping rate (the eigenvalues of ``mobility diag(K_2)``, the
    contact damping included) and the largest natural frequency are kept within the same reaches by lowering the
    stiff coordinates' ``K_2`` and ``K_1`` by one factor each (beyond the paper; at 50 Hz the x-y and z-rotation
    pairs took the damping to 1.08 a period, and the wrist rang at the Nyquist rate). The gains themselves (the
    same object) where nothing is beyond reach.

    >>> g = ImpedanceGains.compliant_along(1, 80.0, 40.0)
    >>> mu = [0.13, 0.008, 0.105, 0.86, 0.84, 1.66]
    >>> within_reach(g, mu, 0.001, 10_000.0) is g  # 1 kHz: unchanged
    True
    >>> h = within_reach(g, mu, 0.01, 10_000.0)  # 100 Hz
    >>> [round(float(v)) for v in h.K2[:3]], round(float(h.K1[1])), round(h.contact_damping)
    ([692, 144, 857], 2162, 5981)
    >>> [round(v, 1) for v in realized_impedance(h, 1)]  # the 1 kHz loop's stiffness and damping kept
    [141.2, 9.4]
    """
    M = np.asarray(mobility, dtype=np.float64)
    mu = np.diag(M).copy() if M.ndim == 2 else M
    if not (dt > 0.0 and mu.shape == (6,) and np.all(mu > 0.0)):
        raise ValueError(f"expected a positive period and six positive mobilities, got {dt} s, {mu}")
    K1, K2, KF1, KF2 = gains.K1.copy(), gains.K2.copy(), gains.KF1.copy(), gains.KF2.copy()
    damping = gains.contact_damping
    changed = False
    compliant = KF1 > 0.0
    for i in range(6):
        if compliant[i] and environment_stiffness > 0.0:
            Kd, Dd = realized_impedance(gains, i)
            w = CONTACT_REACH / dt
            g_max = w * w / (environment_stiffness * mu[i])  # the force feedback's factor G at most
            if 1.0 + K1[i] * KF1[i] + K2[i] * KF2[i] > g_max:
                K1[i], K2[i], KF2[i] = g_max * Kd, g_max * Dd, 0.0
                KF1[i] = (g_max - 1.0) / K1[i]
                damping = contact_damping(g_max * environment_stiffness, mu[i], K2[i])
                changed = True
            continue
        k2_max = DAMPING_REACH / (dt * mu[i])
        k1_max = (STIFFNESS_REACH / dt) ** 2 / mu[i]
        if K2[i] > k2_max:
            K2[i], changed = k2_max, True
        if K1[i] > k1_max:
            K1[i], changed = k1_max, True
    if M.ndim == 2:  # the coupled loops: one factor on the stiff coordinates' gains, found by bisection
        stiff = ~compliant
        extra = np.where(compliant, damping, 0.0)

        def fastest(K: FloatArray, f: float, add: FloatArray) -> float:
            return float(np.abs(np.linalg.eigvals(M @ np.diag(np.where(stiff, K * f, K) + add))).max())

        for K, reach, power in ((K2, DAMPING_REACH, 1.0), (K1, STIFFNESS_REACH, 0.5)):
            add = extra if K is K2 else np.zeros(6)
            if fastest(K, 1.0, add) ** power * dt > reach:
                lo, hi = 0.0, 1.0
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if fastest(K, mid, add) ** power * dt <= reach else (lo, mid)
                K[stiff] *= lo
                changed = True
    return ImpedanceGains(K1, K2, KF1, KF2, damping) if changed else gains


def contact_damping(stiffness: float, mobility: float, damping: float) -> float:
    """The damping (N s/m) on the pen's normal rate relative to the surface that gives the pen on the contact
    (its normal's mass ``1 / mobility``, kg, on ``stiffness``, N/m: the contact's spring times the force
    feedback's factor) the damping ratio ``CONTACT_DAMPING_RATIO`` together with the law's own ``damping`` (N s/m)
    (beyond the paper). At 1 kHz the force feedback hides all but 0.3 kg of the normal's 125 kg and the contact
    needs none; at 50 Hz it hides three quarters and the pen rang on the plate (damping ratio 0.06) and bounced
    off it at every touch.

    >>> round(contact_damping(3.8 * 10_000.0, 0.008, 36.0))
    3015
    """
    critical = 2.0 * math.sqrt(stiffness / mobility)
    return max(CONTACT_DAMPING_RATIO * critical - damping, 0.0)


def forward_over(
    model: pin.Model, data: pin.Data, q: FloatArray, qd: FloatArray, inflight: Sequence[FloatArray],
    tau_ext: FloatArray, delay: float, dt: float,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Joint positions (rad) and rates (rad/s) ``delay`` s on, when the torques on their way to the drives
    (``inflight``, oldest first, one per control period ``dt``, each without the friction it compensates) act
    with the external joint torques ``tau_ext`` (the sensed wrench through the sensor's Jacobian, held): the
    model's forward dynamics ``qdd = D^-1 (tau + tau_ext - C qd - g)`` (Eq. 27 solved for qdd), each torque for
    a period, the oldest for what remains of the delay (as :func:`~itech_arm.control.teaching.rolled_forward`;
    beyond the paper: a Smith predictor for :class:`Impedance`).

    >>> arm = Arm.default()
    >>> m = arm.dynamics.model_with_payload(0.0)
    >>> q0 = arm.home.copy()
    >>> q, qd = forward_over(m, m.createData(), q0, np.zeros(6), [arm.gravity_torque(q0)], np.zeros(6), 0.01, 0.01)
    >>> float(np.abs(q - q0).max()) < 1e-9, float(np.abs(qd).max()) < 1e-6  # gravity held: the arm stays
    (True, True)
    """
    q, qd = q.copy(), qd.copy()
    first = delay - (len(inflight) - 1) * dt
    for j, tau in enumerate(inflight):
        h = dt if j else max(min(first, dt), 0.0)
        qdd = pin.aba(model, data, q, qd, tau + tau_ext)  # Pinocchio's forward dynamics (armature included)
        q += qd * h + 0.5 * qdd * (h * h)
        qd += qdd * h
    return q, qd


class Impedance(Controller):
    """Eq. 41 with the modified references of Fig. 10: ``tau = J^T (K_1 dX + K_2 dX_dot) + g(q)``, plus the
    description's friction model as compensation (the real arm's harmonic drives would otherwise dominate).

    Diagnostics per tick: ``contact_wrench`` (6,), the sensed wrench F (N, Nm; frame 0, pen's weight removed;
    with ``predict``, the normal force as predicted).

    ``predict`` (beyond the paper): a slow loop's timing, ``(dt, command_delay, sensor_age, hold)`` (s: the
    control period, how long a command takes to reach the drives, how old the sensed wrench is against the
    encoders, how far into its own period the command is aimed), and with ``contact``, ``(normal_axis,
    contact)`` (the task coordinate along the plate normal; the contact as the user knows it: its stiffness and
    damping, N/m and N s/m, and the plate's rest surface along that axis, m, frame 0). The law then acts on the
    state its command will meet: the encoders' state rolled over the torques in flight through the model's
    forward dynamics with the sensed external wrench held (:func:`forward_over`), then the hold at the rate
    reached, against the reference at that time. Along the normal the surface is observed from the encoders
    and the wrist sensor (the hybrid's :class:`~itech_arm.control.surface.SurfaceObserver`: the penetration
    from the force, the surface's position, rate and acceleration from its samples, a sinusoid once one
    predicts them) and, while in contact, predicted to that time: the contact force at the predicted state, the
    pen's rate relative to the surface damped by ``gains.contact_damping``, and the surface's acceleration fed
    forward. The arm's own inertia is fed forward for the reference's acceleration and the surface's,
    ``tau += D(q) J^-1 a`` (``a``: the task acceleration in frame 0; the Coriolis part and ``Jdot qd`` left
    out): the paper's first-order impedance assumes a massless pen, which the force feedback makes of the arm
    at 1 kHz but not within a slow loop's reach. It runs in numpy.

    The circle on the moving plate (16 s, 3 ms of sensor delay, the gains within reach, :func:`within_reach`):
    at 100 Hz with 10 ms of command delay 6.85 mm with 1 kHz's gains and no prediction (in contact 5% of the
    time), 0.81 mm with the joints and a surface rate predicted (98%), 0.16 mm with the observer and the
    feedforwards (99%); at 50 Hz with 20 ms 1.84 mm in contact 24% of the time, 0.56 mm and 97% (those on a
    plate moving from 0 s). On the plate that starts at 4 s and stops at 12 s: at 100 Hz 0.96 mm in contact
    23.5%, 71 N, then 0.22 mm, 97%, 11 N with the surprise and the free normal; 125 Hz 0.20 mm, 97%; 50 Hz 0.77
    mm, 97%, 20 N.
    """

    def __init__(
        self,
        arm: Arm,
        reference: TaskRef,
        gains: ImpedanceGains,
        *,
        friction: float = 1.0,
        compiled: bool = True,
        predict: tuple[float, float, float, float] | None = None,
        contact: tuple[int, ContactModel] | None = None,
    ) -> None:
        self.arm = arm
        self.reference = reference
        self.g = gains
        self.compiled = compiled
        self.predict = predict
        self.contact = contact
        self._inflight: deque[FloatArray] = deque(
            maxlen=max(1, math.ceil(predict[1] / predict[0] - 1e-9)) if predict is not None else 1
        )
        self.observer = self._observer()
        self.ts = TaskSpace(arm, compiled=compiled)
        self._inertia_data = self.ts.model.createData()  # (the feedforward's: ts.data's placements stay put)
        self.comp = ToolCompensation(arm)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self.friction = FrictionCompensation(arm, friction)
        self._buf = np.zeros(IM_BUFFER)
        self.diagnostics = self._buf[IM_F : IM_F + 6].view(diagnostics(contact_wrench=6).dtype).reshape(())
        self._command = Command(Mode.TORQUE, self._buf[IM_OUT : IM_OUT + 6])
        g = gains
        self._p = np.r_[
            g.K1, g.K2, g.KF1, g.KF2, self.ts.R_ts.ravel(), self.comp.packed,
            actuation_parameters(self.friction, self.limits),
        ]  # fmt: skip
        self._g = self.ts.data.g  # a view of Pinocchio's data
        chain = Chain.of(self.ts.model, self.ts.data, self.ts.tool_frame)  # (None: Pinocchio's Jacobian)
        self._chain = chain if chain is not None and chain.n == 6 else None
        self._fast: tuple[Any, ...] | None = None  # the one-pass tick's entry and arrays (its first tick's)
        self._own: Block | None = None

    def _observer(self) -> SurfaceObserver | None:
        """The surface observer of a predicted law with a contact (its tracker's bandwidth within the loop's
        reach, ``TRACKER_REACH``: its triple pole at 1 kHz's 30 rad/s rang at 50 Hz), else None."""
        if self.predict is None or self.contact is None:
            return None
        dt, _, age, _ = self.predict
        return SurfaceObserver(
            self.contact[1], dt, sensor_delay=age, tracker_bandwidth=min(30.0, TRACKER_REACH / dt), surprise=SURPRISE,
            compiled=self.compiled,
        )  # fmt: skip

    def reset(self) -> None:
        self._inflight.clear()
        self.observer = self._observer()

    def update(self, state: State) -> Command:
        if self.predict is not None:
            return self.update_predicted(state)
        if not self.compiled:
            return self.update_plain(state)
        ts = self.ts
        m, d, q = ts.model, ts.data, state.q
        x_ref, xd_ref = self.reference(state.t)
        fast = self._fast
        if fast is not None:  # one Pinocchio pass: g(q), and the tool's placement and J composed from it
            gravity, eq41, own, chain = fast
            gravity(m, d, q)  # pin.computeGeneralizedGravity
            eq41(vector(x_ref), vector(xd_ref), vector(state.qd), vector(state.wrench), own, chain)  # eq41_chain_at
            return self._command
        if self._chain is not None:
            return self._first_chain_tick(state)
        J = pin.computeFrameJacobian(m, d, q, ts.tool_frame, pin.LOCAL_WORLD_ALIGNED)  # (and the tool's placement)
        pin.computeGeneralizedGravity(m, d, q)
        eq41_torque(
            x_ref, xd_ref, state.qd, state.wrench, J, ts.p, ts.R, self._g, self._p, ts._buf, self._buf,
            self.saturation.torque,
        )  # fmt: skip
        return self._command

    def _first_chain_tick(self, state: State) -> Command:
        """The one-pass tick's typed entry (:func:`eq41_chain_at`, compiled for its argument types:
        :func:`~itech_arm.compiled.entry`) and the controller's own arrays packed by address
        (:class:`~itech_arm.addressed.Block`), then the tick."""
        from numba import types

        chain, ts = self._chain, self.ts
        assert chain is not None
        if not ts.R.flags.f_contiguous:  # (Pinocchio's rotations: Eigen's column-major matrices)
            raise TypeError("expected the tool's rotation as a Fortran-ordered view of Pinocchio's data")
        self._own = Block(chain.J, ts.p, ts.R, self._g, self._p, ts._buf, self._buf, self.saturation.torque)
        A1, i64 = array(1), types.int64
        kernel_ = entry(eq41_chain_at, A1, A1, A1, A1, i64, i64)
        self._fast = (pin.computeGeneralizedGravity, kernel_, self._own.address, chain.address)
        return self.update(state)

    def update_plain(self, state: State) -> Command:
        """Eq. 41 in numpy (what the compiled :meth:`update` is tested against)."""
        ts, g = self.ts, self.g
        x_ref, xd_ref = self.reference(state.t)
        ts.update(state.q, state.qd, x_ref[3:])
        F = self.comp.external_frame0_plain(state.wrench, ts.sensor_rotation())  # frame 0, moments about the sensor
        # the sensor reads what the world applies to the pen; the environment pushes back against the motion
        self.diagnostics["contact_wrench"] = F
        x_mod = x_ref + g.KF1 * F  # X_mod = X_ref - K_F1 F_env, with F_env = -F (the pen's push on the plate)
        xd_mod = xd_ref + g.KF2 * F
        gamma = g.K1 * (x_mod - ts.x) + g.K2 * (xd_mod - ts.x_dot)
        tau = ts.euler_force_torque(gamma, np.eye(6))  # Eq. 41 (orientation via T^-T, Eq. 32) + g(q)
        return Command(Mode.TORQUE, self.limits(tau + self.friction.plain(state.qd)))

    def _free_normal(self, ob: SurfaceObserver, cm: ContactModel, D: FloatArray, target: float, rate: float) -> float:
        """What the normal's force (N) gains off the plate since a touch (see ``FREE_FREQUENCY``): a spring of
        the normal's own mass times ``w^2`` towards the reference (``target``, m; the plate receded and nothing
        knows where it is) or towards ``APPROACH_BEYOND`` past the surface last touched (``ob.held``, while the pen
        has not passed it), in place of Eq. 41's ``K_1``, and the damping that gives it ``FREE_DAMPING_RATIO`` on
        the rate relative to the reference's (``rate``, m/s). The current law's own normal terms are taken out of
        the spring (its ``K_1``) and counted in the damping (its ``K_2``)."""
        g, ts = self.g, self.ts
        axis = self.contact[0] if self.contact is not None else 0
        Jn = ts.J[axis]
        mass = 1.0 / float(Jn @ np.linalg.solve(D, Jn))  # the normal's own mass (kg): 1 / (J D^-1 J^T)_nn
        x, x_dot = float(ts.x[axis]), float(ts.x_dot[axis])
        goal, w = target, FREE_FREQUENCY
        if ob.held is not None:
            goal, w = min(target, cm.y0 + ob.held + APPROACH_BEYOND), APPROACH_FREQUENCY
        k = max(mass * w * w, float(g.K1[axis]))
        damping = max(FREE_DAMPING_RATIO * 2.0 * math.sqrt(k * mass) - float(g.K2[axis]), 0.0)
        return k * (goal - x) - float(g.K1[axis]) * (target - x) + damping * (rate - x_dot)

    def update_predicted(self, state: State) -> Command:
        """Eq. 41 on the state the command will meet (``predict``; see the class docstring), in numpy."""
        assert self.predict is not None
        dt, delay, _, hold = self.predict  # (the sensor's age: the observer's)
        ts, g = self.ts, self.g
        m, d = ts.model, ts.data
        ts.update(state.q, state.qd)
        F = self.comp.external_frame0_plain(state.wrench, ts.sensor_rotation())
        tau_ext = ts.sensor_jacobian().T @ F  # what the world's push does to the joints
        ob = self.observer
        axis = self.contact[0] if self.contact is not None else 0
        if ob is not None:  # the normal position and rate from the encoders, the pressing force from the sensor
            ob.observe(state.t, float(ts.p[axis]), float(ts.J[axis] @ state.qd), -float(F[axis]))
        q, qd = (
            forward_over(m, d, state.q, state.qd, self._inflight, tau_ext, delay, dt)
            if delay > 0.0 and self._inflight
            else (state.q.copy(), state.qd.copy())
        )
        q += qd * hold
        t_ahead = state.t + delay + hold
        x_ref, xd_ref = self.reference(t_ahead)
        ts.update(q, qd, x_ref[3:])
        h = REFERENCE_STEP
        a = np.zeros(6)  # the task acceleration fed forward (frame 0): the reference's, then the surface's
        a[:3] = (self.reference(t_ahead + h)[1][:3] - self.reference(t_ahead - h)[1][:3]) / (2.0 * h)
        relative = 0.0
        free = ob is not None and ob.ever_touched  # off the plate since a touch: the normal's own spring, below
        if ob is not None and ob.touching and self.contact is not None:
            free = False
            cm = self.contact[1]
            s, s_dot, s_ddot = ob.predict(t_ahead)  # the surface (m from its rest position), its rate, acceleration
            F = F.copy()
            F[axis] = min(-cm.stiffness * (float(ts.p[axis]) - cm.y0 - s), 0.0)  # the contact force then
            relative = -g.contact_damping * (float(ts.x_dot[axis]) - s_dot)
            a[axis] += s_ddot
        elif ob is not None and ob.held is not None and self.contact is not None:
            cm = self.contact[1]  # off the plate: the surface where it was last touched, until the pen passes it
            depth = float(ts.p[axis]) - cm.y0 - ob.held
            if depth > 0.0:  # the pen will be on it when the command acts: the contact as if touching
                free = False
                F = F.copy()
                F[axis] = -cm.stiffness * depth
                relative = -g.contact_damping * float(ts.x_dot[axis])
        self.diagnostics["contact_wrench"] = F
        x_mod = x_ref + g.KF1 * F  # Fig. 10, as in update_plain
        xd_mod = xd_ref + g.KF2 * F
        gamma = g.K1 * (x_mod - ts.x) + g.K2 * (xd_mod - ts.x_dot)
        gamma[axis] += relative
        D = pin.crba(m, self._inertia_data, q)  # the joint-space inertia (upper triangle)
        D = np.triu(D) + np.triu(D, 1).T
        if free and ob is not None and self.contact is not None:
            gamma[axis] += self._free_normal(ob, self.contact[1], D, float(x_mod[axis]), float(xd_ref[axis]))
        tau = ts.euler_force_torque(gamma, np.eye(6))  # Eq. 41 (orientation via T^-T, Eq. 32) + g(q)
        tau += D @ np.linalg.solve(ts.J, a)  # the arm's own inertia for that acceleration
        friction = self.friction.plain(qd)  # at the rate the command will meet
        out = self.limits(tau + friction)
        if delay > 0.0:
            self._inflight.append(out - friction)  # what moves the arm: the friction it compensates cancels
        return Command(Mode.TORQUE, out)
