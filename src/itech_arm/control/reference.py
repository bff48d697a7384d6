"""The taught motion as a task-space reference: the pose vector ``x = [p; phi]`` (tool position and ZYX
Euler angles, frame 0), its rates and accelerations, sampled at the control rate (stage 2, hybrid control)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.compiled import kernel
from itech_arm.kinematics import euler

FloatArray = NDArray[np.float64]


@kernel
def sample_between(samples: FloatArray, s: float, last: int, out: FloatArray) -> None:
    """The packed reference rows (``samples``: one row a sample, ``last`` the last row's index) at the fractional
    sample index ``s``, linearly interpolated between the two rows around it and held at the ends, into ``out``:
    the reference between its samples, where a controller that predicts across a delay asks for it (Eq. 30-33
    at the predicted time, :class:`~itech_arm.control.teaching.Stage2`).

    >>> rows = np.array([[0.0, 10.0], [1.0, 30.0], [2.0, 20.0]])
    >>> out = np.empty(2)
    >>> sample_between(rows, 1.25, 2, out); out.tolist()
    [1.25, 27.5]
    >>> sample_between(rows, -0.5, 2, out); out.tolist(), (sample_between(rows, 7.0, 2, out), out.tolist())[1]
    ([0.0, 10.0], [2.0, 20.0])
    """
    if s <= 0.0 or last == 0:
        out[:] = samples[0]
        return
    if s >= last:
        out[:] = samples[last]
        return
    k = int(s)
    f = s - k
    for i in range(out.shape[0]):
        out[i] = samples[k, i] + f * (samples[k + 1, i] - samples[k, i])


@dataclass(frozen=True)
class TaskReference:
    """A task-space reference sampled at the control rate: tool position (m) and ZYX angles (rad), their rates
    and accelerations, frame 0, from the stage-1 recording through forward kinematics."""

    t: FloatArray
    x: FloatArray  # (N, 6): p, phi
    xd: FloatArray  # (N, 6): p_dot, phi_dot
    xdd: FloatArray  # (N, 6)
    q: FloatArray  # (N, 6): the recorded joint angles (a warm start for nothing but plots)

    @staticmethod
    def from_joints(arm: Arm, t: FloatArray, q: FloatArray, qd: FloatArray) -> TaskReference:
        """x = f(q), x_dot = J_A(q) qd, x_ddot by differentiating x_dot (central differences)."""
        n = len(t)
        x = np.empty((n, 6))
        xd = np.empty((n, 6))
        T = arm.fk_batch(q)
        x[:, :3] = T[:, :3, 3]
        x[:, 3:] = np.unwrap(euler.zyx_from_matrix(T[:, :3, :3]), axis=0)
        for k in range(n):
            xd[k] = arm.jacobian_analytic(q[k]) @ qd[k]
        xdd = np.asarray(np.gradient(xd, t, axis=0), dtype=np.float64) if n > 1 else np.zeros_like(xd)
        return TaskReference(t, x, xd, xdd, q)

    def index(self, t: float) -> int:
        """The sample nearest to time ``t`` (s): the reference is sampled at the control rate and held at its
        ends.

        >>> ref = TaskReference(np.arange(4) * 0.001, *(np.zeros((4, 6)),) * 4)
        >>> ref.index(0.0016), ref.index(-1.0), ref.index(9.0)
        (2, 0, 3)
        """
        t0, rate, last = self._index
        k = int((t - t0) * rate + 0.5)
        return 0 if k < 0 else (last if k > last else k)

    def at(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(x, x_dot, x_ddot)`` at the sample nearest to time ``t`` (see :meth:`index`)."""
        k = self.index(t)
        return self.x[k], self.xd[k], self.xdd[k]

    def between(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(x, x_dot, x_ddot)`` at time ``t`` (s) linearly interpolated between the samples around it, held at
        the ends (:func:`sample_between`; :meth:`at` takes the nearest sample).

        >>> z = np.zeros((3, 6))
        >>> ref = TaskReference(np.arange(3) * 0.01, np.arange(18.0).reshape(3, 6), z, z, z)
        >>> float(ref.between(0.0125)[0][0]), float(ref.at(0.0125)[0][0])
        (7.5, 6.0)
        """
        t0, rate, last = self._index
        row = np.empty(18)
        sample_between(self.samples, (t - t0) * rate, last, row)
        return row[:6], row[6:12], row[12:]

    @property
    def samples(self) -> FloatArray:
        """``[x, x_dot, x_ddot]`` packed per sample (N, 18), made once: what a compiled tick looks up."""
        packed = self.__dict__.get("_samples")
        if packed is None:
            packed = np.ascontiguousarray(np.hstack([self.x, self.xd, self.xdd]), dtype=np.float64)
            object.__setattr__(self, "_samples", packed)
        return packed

    @property
    def _index(self) -> tuple[float, float, int]:
        """``(t0, rate, last)``, computed once."""
        idx = self.__dict__.get("_idx")
        if idx is None:
            rate = 1.0 / float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1.0
            idx = (float(self.t[0]), rate, len(self.t) - 1)
            object.__setattr__(self, "_idx", idx)
        return idx
