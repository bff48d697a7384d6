"""``Arm``: the I-TECH arm built from its description file, with its kinematics (and, in later layers, dynamics).

Small verbs over explicit state, in the style of Pinocchio and the Modern Robotics library::

    arm = Arm.default()
    T = arm.fk(q)               # tool pose in frame 0 (Eq. 1-4)
    Q = arm.ik_all(T)           # all 8 closed-form branches (Eq. 5-24)
    q = arm.ik(T, q_near=q0)    # the paper's choice: within limits, least joint motion
    J = arm.jacobian(q)         # geometric Jacobian of the tool point, rows [v; omega], frame 0

Frames: frame 0 is the shoulder centre (x0 down, y0 forward, z0 outward for the shipped right arm; see the
description file), metres and radians throughout.
"""

from __future__ import annotations

import math
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from itech_arm.checks import joint_vector
from itech_arm.kinematics import euler
from itech_arm.kinematics.chain import build_model
from itech_arm.kinematics.forward import fk_frames as _fk_frames
from itech_arm.kinematics.inverse import LimitViolation, check_pose, ik_all_batch, ik_rows, limit_violations, select
from itech_arm.kinematics.jacobian import SingularityReport, jacobian_from_frames, singularity_report
from itech_arm.kinematics.numeric import ik_dls
from itech_arm.model.description import ArmDescription, load_description

if TYPE_CHECKING:
    import pinocchio as pin
    from numpy.typing import ArrayLike, NDArray

    from itech_arm.dynamics.model import Dynamics

    FloatArray = NDArray[np.float64]


_q6 = joint_vector


class Arm:
    """The arm: description, kinematics and (through :mod:`itech_arm.dynamics`) dynamics.

    >>> arm = Arm.default()
    >>> np.round(arm.fk(np.zeros(6))[:3, 3], 5) + 0.0
    array([0.     , 0.     , 0.60531])
    """

    def __init__(self, description: ArmDescription) -> None:
        self.description = description
        self._T_tool = description.tool_transform()
        self._lo = description.lower
        self._hi = description.upper
        self._names = tuple(j.name for j in description.joints)
        self.LA, self.LF, self.LE = description.LA, description.LF, description.LE
        self._closed_form = self._has_itech_structure()

    # --- the Pinocchio model, built on first use (the closed forms below need only numpy) ------------
    @cached_property
    def model(self) -> pin.Model:
        """The kinematic and inertial Pinocchio model (frames ``frame0``, ``link1``..``link6``, ``ft_sensor``,
        ``tool``), built on first use so that commands needing only the closed forms start quickly."""
        return build_model(self.description)

    @cached_property
    def data(self) -> pin.Data:
        """Pinocchio's workspace for :attr:`model`."""
        return self.model.createData()

    @cached_property
    def tool_frame(self) -> int:
        """Id of the tool frame E in :attr:`model`."""
        return int(self.model.getFrameId("tool"))

    @cached_property
    def sensor_frame(self) -> int:
        """Id of the wrist sensor's frame in :attr:`model`."""
        return int(self.model.getFrameId("ft_sensor"))

    # --- construction -------------------------------------------------------------------------------
    @classmethod
    def default(cls) -> Arm:
        """The I-TECH arm as shipped (``itech_arm/model/itech_arm.toml``)."""
        return cls(load_description())

    @classmethod
    def from_file(cls, path: str | Path) -> Arm:
        """An arm from a user's description file; a missing or invalid field raises ``DescriptionError``."""
        return cls(load_description(path))

    def _has_itech_structure(self) -> bool:
        half = math.pi / 2
        want = [
            (0.0, 0.0, 0.0),
            (-half, 0.0, 0.0),
            (half, 0.0, self.LA),
            (-half, 0.0, 0.0),
            (half, 0.0, self.LF),
            (-half, 0.0, 0.0),
        ]
        rows = [(r.alpha, r.a, r.d) for r in self.description.dh]
        same = all(np.allclose(r, w, atol=1e-12) for r, w in zip(rows, want, strict=True))
        return bool(same and np.allclose(self._T_tool, _tool_ref(self.LE), atol=1e-12))

    # --- properties ---------------------------------------------------------------------------------
    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` joint limits (rad), arrays of 6."""
        return self._lo.copy(), self._hi.copy()

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names from the description file."""
        return self._names

    @property
    def home(self) -> FloatArray:
        """The home configuration (rad)."""
        return np.array(self.description.home)

    @property
    def gravity(self) -> FloatArray:
        """Gravity in frame 0 (m/s^2)."""
        return self.description.mounting.gravity

    def check_limits(self, q: ArrayLike, tol: float = 0.0) -> list[LimitViolation]:
        """The joints of ``q`` (rad) outside their limits (beyond ``tol``), each with its value, limits and how far
        past them it is (``excess``, rad; positive above the upper limit); empty when every joint fits.

        >>> arm = Arm.default()
        >>> arm.check_limits(arm.home)
        []
        >>> [(v.name, round(v.excess, 4)) for v in arm.check_limits([0, 0, 0, 1.5708, 0, 0])]  # theta2 = 0
        [('shoulder2', -0.0873)]
        """
        return limit_violations(_q6(q), self._lo, self._hi, self._names, tol)

    # --- forward kinematics -------------------------------------------------------------------------
    def fk(self, q: ArrayLike) -> FloatArray:
        """Tool pose ``T_E^0`` (4x4, frame 0, metres) at joint angles ``q`` (rad), Eq. 1-4.

        >>> T = Arm.default().fk([0, np.pi / 2, 0, 0, 0, 0])
        >>> np.round(T[:3, 3], 5) + 0.0  # stretched along +x0: LA + LF + LE
        array([0.60531, 0.     , 0.     ])
        """
        import pinocchio as pin

        qa = _q6(q)
        pin.framesForwardKinematics(self.model, self.data, qa)
        return np.asarray(self.data.oMf[self.tool_frame].homogeneous)

    def fk_frames(self, q: ArrayLike) -> FloatArray:
        """Every frame in frame 0, ``(8, 4, 4)``: frame 0, link frames 1..6, then the tool frame E."""
        return _fk_frames(self.description.dh, self._T_tool, _q6(q))

    def fk_batch(self, Q: ArrayLike) -> FloatArray:
        """Tool poses for many configurations, ``(N, 6) -> (N, 4, 4)``, vectorised in numpy."""
        Qa = np.asarray(Q, dtype=np.float64)
        if Qa.ndim != 2 or Qa.shape[1] != 6:
            raise ValueError(f"configurations must have shape (N, 6), got {Qa.shape}")
        return _fk_frames(self.description.dh, self._T_tool, Qa)[:, 7]

    def frame_pose(self, q: ArrayLike, frame: str) -> FloatArray:
        """Pose (4x4, frame 0) of a named Pinocchio frame: ``frame0``, ``link1``..``link6``, ``ft_sensor``, ``tool``."""
        import pinocchio as pin

        qa = _q6(q)
        fid = self.model.getFrameId(frame)
        if fid >= len(self.model.frames):
            raise ValueError(f"unknown frame {frame!r}")
        pin.framesForwardKinematics(self.model, self.data, qa)
        return np.asarray(self.data.oMf[fid].homogeneous)

    # --- inverse kinematics -------------------------------------------------------------------------
    def _require_closed_form(self) -> None:
        if not self._closed_form:
            raise ValueError(
                f"{self.description.source}: the closed-form IK needs the I-TECH DH structure "
                "(Table 1 with d3 = LA, d5 = LF and the Eq. 3 tool); use ik_numeric for this arm"
            )

    def ik_all(self, T: ArrayLike) -> FloatArray:
        """All 8 closed-form branches for tool pose ``T`` (Eq. 5-24): ``(8, 6)``, NaN rows where none exists.

        Joint limits are not applied; theta6 is wrapped into [0, 2 pi) as the paper's ``wtopi`` does. Branch
        ``b = 4 [sin q4 < 0] + 2 [cos q5 < 0] + [sin q2 < 0]``.
        """
        self._require_closed_form()
        A = check_pose(T)
        return np.array(ik_rows(A.tolist(), self.LA, self.LF, self.LE))

    def ik_all_batch(self, Ts: ArrayLike) -> FloatArray:
        """:meth:`ik_all` over many poses, ``(N, 4, 4) -> (N, 8, 6)``, vectorised in numpy."""
        self._require_closed_form()
        return ik_all_batch(Ts, self.LA, self.LF, self.LE)

    def ik(self, T: ArrayLike, q_near: ArrayLike | None = None) -> FloatArray:
        """The paper's IK choice (Section 4.1): among the branches within the joint limits, the one with the
        least joint motion ``sum |q - q_near|`` from ``q_near`` (the home pose if None), angles shifted by
        2 pi into the limits.

        Raises:
            UnreachableError: out of reach, reachable only outside the joint limits, or singular (``reason``).
            ValueError: ``T`` or ``q_near`` is malformed.

        >>> arm = Arm.default()
        >>> q = arm.ik(arm.fk(arm.home))
        >>> bool(np.allclose(q, arm.home, atol=1e-9))
        True
        """
        self._require_closed_form()
        A = check_pose(T)
        qn = self.home if q_near is None else _q6(q_near, "q_near")
        Q = np.array(ik_rows(A.tolist(), self.LA, self.LF, self.LE))
        R, P = A[:3, :3], A[:3, 3]
        p = R.T @ P
        reach = float(math.hypot(p[0], p[1] + self.LE, p[2]))
        return select(Q, self._lo, self._hi, qn, self._names, self.LA, self.LF, reach)

    def ik_numeric(self, T: ArrayLike, q0: ArrayLike | None = None, **kwargs: Any) -> FloatArray:
        """Damped-least-squares IK from ``q0`` (home if None) within the joint limits; any DH structure."""
        A = check_pose(T)
        q_start = self.home if q0 is None else _q6(q0, "q0")
        return ik_dls(self.model, self.data, self.tool_frame, A, q_start, self._lo, self._hi, **kwargs)

    # --- differential kinematics --------------------------------------------------------------------
    def jacobian(self, q: ArrayLike) -> FloatArray:
        """Geometric Jacobian (6x6) of the tool point, expressed in frame 0: ``[v; omega] = J(q) qd``.

        >>> J = Arm.default().jacobian([0, np.pi / 2, 0, np.pi / 2, 0, 0])
        >>> np.round(J[3:, 0], 3) + 0.0  # joint 1 turns about z0
        array([0., 0., 1.])
        """
        import pinocchio as pin

        frame = pin.LOCAL_WORLD_ALIGNED
        J: FloatArray = pin.computeFrameJacobian(self.model, self.data, _q6(q), self.tool_frame, frame)
        return J

    def jacobian_analytic(self, q: ArrayLike) -> FloatArray:
        """Analytic Jacobian for ``x = [p; phi]`` with ZYX Euler angles: ``x_dot = J_A(q) qd``.

        ``J_A = H(phi)^-1 blockdiag(I, R^T) J`` with H and T of Eq. 30-31 (T maps Euler rates to the angular
        velocity in the tool frame). Singular where cos(beta) = 0.
        """
        qa = _q6(q)
        J = self.jacobian(qa)
        R = self.data.oMf[self.tool_frame].rotation
        phi = euler.zyx_from_matrix(R)
        JA = np.empty((6, 6))
        JA[:3] = J[:3]
        JA[3:] = euler.euler_rate_matrix_inv(phi) @ (R.T @ J[3:])
        return JA

    def pose_vector(self, q: ArrayLike) -> FloatArray:
        """``x = f(q) = [p; alpha, beta, gamma]``: tool position (m) and ZYX Euler angles (rad), frame 0."""
        T = self.fk(q)
        return np.concatenate([T[:3, 3], euler.zyx_from_matrix(T[:3, :3])])

    def singularity(self, q: ArrayLike, threshold: float = 0.05) -> SingularityReport:
        """Which of shoulder (theta2), elbow (theta4) and wrist (theta5) is near-singular at ``q``, with the
        manipulability |det J| and the condition number of J. ``threshold`` applies to |sin|, |sin|, |cos|."""
        qa = _q6(q)
        J = jacobian_from_frames(self.fk_frames(qa))  # the closed form: no Pinocchio model needed
        return singularity_report(qa, J, self.LA, self.LF, threshold)

    # --- dynamics (Eq. 27; itech_arm.dynamics wraps Pinocchio) ----------------------------------------
    @cached_property
    def dynamics(self) -> Dynamics:
        """The :class:`itech_arm.dynamics.Dynamics` of this arm, built on first use."""
        from itech_arm.dynamics.model import Dynamics

        return Dynamics(self.description)

    def mass_matrix(self, q: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """D(q) (kg m^2) of Eq. 27, armature included."""
        return self.dynamics.mass_matrix(q, payload_kg)

    def coriolis_matrix(self, q: ArrayLike, qd: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """C(q, qd) of Eq. 27, with ``dD/dt - 2C`` skew-symmetric."""
        return self.dynamics.coriolis_matrix(q, qd, payload_kg)

    def gravity_torque(self, q: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """g(q) (Nm) of Eq. 27."""
        return self.dynamics.gravity_torque(q, payload_kg)

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """Eq. 27: ``tau = D qdd + C qd + g`` (Nm)."""
        return self.dynamics.inverse_dynamics(q, qd, qdd, payload_kg)

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """Joint accelerations (rad/s^2) under joint torques ``tau`` (Nm), no friction."""
        return self.dynamics.forward_dynamics(q, qd, tau, payload_kg)


def _tool_ref(LE: float) -> FloatArray:
    T = np.eye(4)
    T[1, 3] = -LE
    return T
