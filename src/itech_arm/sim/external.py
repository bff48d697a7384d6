"""Simulator truth about external forces on the arm, and pushes on its links (evaluation and world only).

:class:`ExternalTorque` is what the momentum observer estimates: the joint torques of every force the world
applies to the arm, from MuJoCo's contact constraint forces (pen on plate, links on an obstacle) and the
applied body wrenches (``xfrc_applied``: the virtual operator's hand, test pushes). Joint friction and joint
limits are constraints too in MuJoCo; they are internal to the arm and left out. Never for control.

:func:`push_link` applies a force at a point of a link (frame 0), as a person or an obstacle would; it stays
until changed. :func:`link_body` names the MuJoCo body of link i.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.sim.robot import SimRobot

FloatArray = NDArray[np.float64]
_FIRST_CONTACT = int(mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS)  # contact types are the last three
assert (
    _FIRST_CONTACT
    < int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL)
    < int(mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC)
)


def link_body(sim: SimRobot, link: int | str) -> int:
    """The MuJoCo body id of link ``1..6`` (or a body name such as ``pen``)."""
    name = f"link{link}" if isinstance(link, int) else link
    b = int(mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, name))
    if b < 0:
        raise ValueError(f"the scene has no body {name!r}")
    return b


class ExternalTorque:
    """The true external joint torques of a :class:`SimRobot` (see the module docstring).

    ``__call__`` returns (2, 6): row 0 every external force's joint torques (Nm), row 1 the part acting on the
    pen (its contact with the plate and a hand on it), which the wrist sensor measures; row 0 - row 1 acts
    elsewhere on the arm. ``obstacle_force`` is the magnitude (N) of the obstacle's contact force on the arm.
    """

    def __init__(self, sim: SimRobot) -> None:
        self.sim = sim
        self.pen = link_body(sim, "pen")
        self.obstacle = int(mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle"))
        self._q = np.zeros(sim.model.nv)
        self._f6 = np.zeros(6)

    def __call__(self) -> FloatArray:
        m, d = self.sim.model, self.sim.data
        out = np.zeros((2, 6))
        n = d.nefc
        if n:
            types = d.efc_type[:n]
            rows = np.nonzero(types >= _FIRST_CONTACT)[0]
            if len(rows):
                J = d.efc_J[: n * m.nv].reshape(n, m.nv)
                tau_rows = J[rows, :6] * d.efc_force[rows, None]
                out[0] = tau_rows.sum(axis=0)
                bodies = m.geom_bodyid
                ids = d.efc_id
                for k, row in enumerate(rows.tolist()):
                    c = d.contact[int(ids[row])]
                    if bodies[c.geom1] == self.pen or bodies[c.geom2] == self.pen:
                        out[1] += tau_rows[k]
        xf = d.xfrc_applied
        if xf.any():
            for b in np.nonzero(np.any(xf != 0, axis=1))[0].tolist():
                q = self._q
                q[:] = 0.0
                mujoco.mj_applyFT(m, d, xf[b, :3], xf[b, 3:], d.xipos[b], b, q)
                out[0] += q[:6]
                if b == self.pen:
                    out[1] += q[:6]
        return out

    def obstacle_force(self) -> float:
        """The magnitude (N) of the obstacle's contact force on the arm at the last physics step (0 without)."""
        m, d = self.sim.model, self.sim.data
        g = self.obstacle
        if g < 0 or d.ncon == 0:
            return 0.0
        total = np.zeros(3)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 == g or c.geom2 == g:
                mujoco.mj_contactForce(m, d, i, self._f6)
                total += c.frame.reshape(3, 3).T @ self._f6[:3]
        return float(np.linalg.norm(total))


def external_joint_torque(sim: SimRobot, *, split: bool = False) -> FloatArray:
    """:class:`ExternalTorque` once: the total (6,), or with ``split`` the (2, 6) total and pen part."""
    out = ExternalTorque(sim)()
    return out if split else out[0]


def push_link(sim: SimRobot, link: int | str, force: ArrayLike, point: ArrayLike | None = None) -> None:
    """Apply ``force`` (N, frame 0) at ``point`` (m, frame 0; default: the link's centre of mass) to a link's
    body, replacing any wrench applied to it before. Zero force releases it."""
    b = link_body(sim, link)
    d = sim.data
    R, p0 = sim.arm.description.mounting.rotation, np.asarray(sim.arm.description.mounting.position)
    f = R @ np.asarray(force, dtype=np.float64)
    tw = np.zeros(3)
    if point is not None:
        pw = p0 + R @ np.asarray(point, dtype=np.float64)
        tw = np.cross(pw - d.xipos[b], f)
    d.xfrc_applied[b, :3] = f
    d.xfrc_applied[b, 3:] = tw


def link_point(sim: SimRobot, link: int, local: ArrayLike) -> FloatArray:
    """A point given in link frame ``link`` (m) expressed in frame 0 at the current state."""
    b = link_body(sim, link)
    d = sim.data
    R, p0 = sim.arm.description.mounting.rotation, np.asarray(sim.arm.description.mounting.position)
    pw = d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.asarray(local, dtype=np.float64)
    return np.asarray(R.T @ (pw - p0), dtype=np.float64)
