"""What the emulated drives move: the joints' mechanics, integrated at the drives' loop rate.

Two plants, both built from the arm's description:

* :class:`JointPlant`: six independent rigid joints, each with its reflected rotor inertia plus the link inertia
  it sees at the home pose, Coulomb and viscous friction, no gravity. Joints do not disturb each other, which
  makes drive-level behaviour (steps, watchdog, limits) easy to reason about.
* :class:`ArmPlant`: the whole arm by Pinocchio's articulated-body algorithm (gravity, coupling, armature),
  with the same friction. Controllers that compensate gravity (computed torque) need this one.

Coulomb friction is applied as a velocity-limited impulse each step (it removes at most the speed it would
reverse), so sticking is exact and the integration stays stable with the stiff friction of harmonic drives.
A holding brake acts the same way, as extra Coulomb friction while it is engaged. Mechanical end stops sit
:data:`END_STOP_MARGIN` outside the description's joint limits.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from itech_arm.model.description import ArmDescription

FloatArray = NDArray[np.float64]
END_STOP_MARGIN = 0.05  # rad beyond each joint limit
# Where the emulated arm boots with its motors off: hanging down, elbow slightly bent. Gravity there stays below
# every joint's Coulomb friction, so the arm rests (the home pose does not: the forearm would sink).
REST_POSE = (0.0, 1.5708, 0.0, 0.2, 0.0, 0.0)


class Plant(Protocol):
    """Joint positions and rates, advanced by joint torques."""

    q: FloatArray
    qd: FloatArray

    def step(self, tau: FloatArray, dt: float, brake: FloatArray | None = None) -> None:
        """Advance by ``dt`` (s) under joint torques ``tau`` (Nm), with the holding brakes' torques ``brake``."""


class WorldPlant(Plant, Protocol):
    """A plant with a world around the arm (the hardware-in-the-loop scene: pen, plate, contact, an operator),
    defined here and implemented above the backends (:mod:`itech_arm.run.hil`), so that the drive emulation
    never imports a simulator. The emulator serves its wrist sensor as a Net F/T stream and its scenario
    commands on a socket of their own, between bus requests (one thread touches the plant).

    ``generation`` changes whenever the plant's state is set anew (a scenario loaded: the arm placed at its start
    pose), so the drives restart their velocity estimate instead of seeing the jump as motion.
    """

    generation: int

    def wrench(self) -> FloatArray:
        """The wrist sensor's reading now (N, Nm; sensor frame, ATI sign convention)."""

    def command(self, message: dict[str, object], t: float) -> dict[str, object]:
        """Carry out one scenario command (JSON-like) at the drives' time ``t`` (s); returns the answer."""

    def close(self) -> None:
        """Write what the plant still holds (its truth log) and release it."""


def holding_torques(desc: ArmDescription, samples: int = 500) -> FloatArray:
    """The holding brake of each joint (Nm at the joint) [ASSUMED: the description gives none]: a brake rated
    at the joint's torque limit on every joint whose gravity load can exceed its Coulomb friction somewhere in
    its range (the gravity-loaded joints, 1-4 on the I-TECH arm); none where friction alone holds the link.

    >>> from itech_arm.model import load_description
    >>> (holding_torques(load_description()) > 0).tolist()
    [True, True, True, True, False, False]
    """
    from itech_arm.dynamics.model import Dynamics

    dyn = Dynamics(desc)
    rng = np.random.default_rng(0)
    g = np.max([np.abs(dyn.gravity_torque(rng.uniform(desc.lower, desc.upper))) for _ in range(samples)], axis=0)
    fc = np.array([j.coulomb for j in desc.joints])
    return np.where(g > fc, desc.torque_limits, 0.0)


class _FrictionStops:
    def __init__(self, desc: ArmDescription, inertia_diag: FloatArray) -> None:
        self.fc = np.array([j.coulomb for j in desc.joints])
        self.b = np.array([j.viscous for j in desc.joints])
        self.inv_j = 1.0 / inertia_diag
        self.lo = desc.lower - END_STOP_MARGIN
        self.hi = desc.upper + END_STOP_MARGIN

    def finish(
        self, q: FloatArray, v_free: FloatArray, dt: float, brake: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        fc = self.fc if brake is None else self.fc + brake
        dv = fc * dt * self.inv_j
        v = np.sign(v_free) * np.maximum(np.abs(v_free) - dv, 0.0)
        q_new = q + v * dt
        low, high = q_new < self.lo, q_new > self.hi
        if low.any() or high.any():
            q_new = np.clip(q_new, self.lo, self.hi)
            v = np.where(low | high, 0.0, v)
        return q_new, v


class JointPlant:
    """Six independent joints: inertia from the mass matrix's diagonal at ``q0`` (armature included)."""

    def __init__(self, desc: ArmDescription, q0: FloatArray) -> None:
        from itech_arm.dynamics.model import Dynamics

        self.q = np.array(q0, dtype=np.float64)
        self.qd = np.zeros(6)
        self.inertia = np.diag(Dynamics(desc).mass_matrix(self.q)).copy()
        self._f = _FrictionStops(desc, self.inertia)

    def step(self, tau: FloatArray, dt: float, brake: FloatArray | None = None) -> None:
        v_free = self.qd + dt * (tau - self._f.b * self.qd) * self._f.inv_j
        self.q, self.qd = self._f.finish(self.q, v_free, dt, brake)


class ArmPlant:
    """The coupled arm under gravity (Pinocchio ABA, armature included)."""

    def __init__(self, desc: ArmDescription, q0: FloatArray, payload_kg: float = 0.0) -> None:
        import pinocchio as pin

        from itech_arm.kinematics.chain import build_model

        self._pin = pin
        self.model = build_model(desc, payload_kg)
        self.data = self.model.createData()
        self.q = np.array(q0, dtype=np.float64)
        self.qd = np.zeros(6)
        self._f = _FrictionStops(desc, np.diag(pin.crba(self.model, self.data, self.q)).copy())

    def step(self, tau: FloatArray, dt: float, brake: FloatArray | None = None) -> None:
        qdd = self._pin.aba(self.model, self.data, self.q, self.qd, tau - self._f.b * self.qd)
        self.q, self.qd = self._f.finish(self.q, self.qd + dt * np.asarray(qdd), dt, brake)


def default_start(kind: str, desc: ArmDescription) -> FloatArray:
    """Where a plant boots: the home pose for ``joints``, :data:`REST_POSE` for ``arm``."""
    return np.array(REST_POSE if kind == "arm" else desc.home, dtype=np.float64)


def make_plant(kind: str, desc: ArmDescription, q0: FloatArray) -> Plant:
    """``"joints"`` (:class:`JointPlant`) or ``"arm"`` (:class:`ArmPlant`)."""
    if kind == "joints":
        return JointPlant(desc, q0)
    if kind == "arm":
        return ArmPlant(desc, q0)
    raise ValueError(f"unknown plant {kind!r} (choose joints or arm)")
