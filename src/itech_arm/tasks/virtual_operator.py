"""The virtual operator: a hand that holds the pen through a spring-damper, pulls it along the demonstration's
path and presses it on the plate with the demonstration's force.

The hand's wrench acts on the pen (the tool side of the wrist sensor), so the sensor measures the operator's
force and the contact force together, exactly as on the real arm; that is why teaching takes two stages. The
hand sees the pen as a person would (its true pose); it never reads the robot's sensor.

Along the plate normal the hand blends two behaviours with the plan's weight ``w``: holding the pen's height
(a spring-damper to the planned point, ``w = 0``) and pressing with the planned force (``w = 1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.robot import State
from itech_arm.tasks.demonstrations import HandPlan

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HandGains:
    """The hand's impedance: in-plane stiffness (N/m) and damping (N s/m), the same along the normal when
    holding height, damping while pressing, and the grip's rotational stiffness (Nm/rad) and damping."""

    k_plane: float = 400.0
    d_plane: float = 40.0
    k_normal: float = 400.0
    d_normal: float = 40.0
    d_press: float = 40.0
    k_rot: float = 3.0
    d_rot: float = 0.3
    grip: float = 0.02  # m behind the pen tip, where the fingers hold it


class VirtualOperator:
    """Computes the hand's wrench each tick and applies it to the simulated pen (``robot.apply_hand_wrench``)."""

    def __init__(self, arm: Arm, plan: HandPlan, robot: object, gains: HandGains | None = None) -> None:
        self.arm = arm
        self.plan = plan
        self.robot = robot
        self.gains = gains or HandGains()
        self.n = plan.normal
        self.Pt = np.eye(3) - np.outer(self.n, self.n)
        self.model = arm.model
        self.data = self.model.createData()
        self.tool = self.model.getFrameId("tool")
        self.wrench = np.zeros((len(plan.t), 6))

    def __call__(self, k: int, state: State) -> None:
        """The ``before`` hook of :func:`itech_arm.run.loop.run`: apply the hand's wrench for tick ``k``."""
        g, plan, n = self.gains, self.plan, self.n
        i = min(k, len(plan.t) - 1)
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, state.q, state.qd)
        pin.updateFramePlacement(m, d, self.tool)
        oMt = d.oMf[self.tool]
        p, R = oMt.translation, oMt.rotation
        vel = pin.getFrameVelocity(m, d, self.tool, pin.LOCAL_WORLD_ALIGNED).vector
        v = vel[:3]
        ep, ev = plan.p[i] - p, plan.v[i] - v
        f = self.Pt @ (g.k_plane * ep + g.d_plane * ev)
        w = float(plan.w[i])
        hold = g.k_normal * float(n @ ep) + g.d_normal * float(n @ ev)
        press = float(plan.force[i]) - g.d_press * float(n @ v)
        f += n * ((1.0 - w) * hold + w * press)
        torque = g.k_rot * pin.log3(plan.R @ R.T) - g.d_rot * vel[3:]
        point = p + g.grip * R[:, 1]  # the pen points along -y of the tool frame (Eq. 3): grip behind the tip
        self.wrench[i, :3] = f
        self.wrench[i, 3:] = torque
        self.robot.apply_hand_wrench(f, torque, point)  # type: ignore[attr-defined]

    def release(self) -> None:
        """Let go of the pen."""
        self.robot.apply_hand_wrench(np.zeros(3))  # type: ignore[attr-defined]
