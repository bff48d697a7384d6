"""The hardware-in-the-loop plant: the whole MuJoCo scene (arm, pen, plate and its motion, contact, the virtual
operator while teaching) behind the six emulated Keler drives (``itech-arm driver-sim --plant scene``).

The drive emulation (:mod:`itech_arm.hardware.firmware`) computes each joint's motor torque every loop period
from what its registers say; :class:`ScenePlant` applies those torques to the simulated arm (torque mode: the
drives' own loops are the firmware's, not MuJoCo's), steps the scene one period, and hands the drives the true
joint angles to count. The wrist sensor is the simulator's (its offset, drift, noise and the Net F/T filter, or
exact with the scenario's ``ideal``), served by the emulator as a Net F/T RDT stream over UDP. The plant
implements :class:`~itech_arm.hardware.plant.WorldPlant`; it lives above the backends (it needs the simulator and
the virtual operator), the drive emulation below knows only the protocol.

A task configures the plant through the emulator's scenario socket (JSON datagrams, answered). The virtual
operator is the tasks' (:mod:`itech_arm.tasks.hil` builds the plant with it: this module stays below the tasks):

* ``{"cmd": "load", "plate": {...} | null, "motion": {...}, "q0": [...], "seed": n, "sensing": "realistic" |
  "ideal", "operator": {"plan": FILE, "hand": {...}} | null, "truth": FILE}``: build the scene with the arm at
  ``q0`` (the emulator may place it there), the plate at rest until the scenario starts;
* ``{"cmd": "start"}``: the scenario's clock starts (the plate begins its motion, the operator takes the pen);
  the answer carries the drives' time at that instant, so the task's clock and the plant's agree exactly;
* ``{"cmd": "stop"}``: write the truth log (``truth`` file, atomically) and answer with its path;
* ``{"cmd": "status"}``: the plant's time, lag behind the wall clock, and how far the log has got.

The truth log (simulator truth, for the task's evaluation only; on the plant's clock, the drives' time): per
loop period ``t`` (drives' time, s), ``t_scenario`` (s since start; negative before), the true contact force
(N), the plate's displacement (m), the true tool position (m, frame 0), the true joint angles (rad) and the
operator's wrench on the pen (frame 0; zeros when no operator), and ``host_t``, the machine's ``time.monotonic()``
when the plant computed the row (the emulated drives' time leaves out the emulator's stalls, and the plant lags
when the machine falls behind: a task lines the truth up with its own clock on this one).
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.files import atomic_open
from itech_arm.robot import Command, Mode, State
from itech_arm.sim import PlateConfig, PlateMotion, SceneConfig, Sensing, SimRobot, Still
from itech_arm.sim.plate import Ramp, Sine, SumOfSines

FloatArray = NDArray[np.float64]
_TORQUE = Mode.TORQUE
TRUTH_COLUMNS = (
    "t", "t_scenario", "f_contact", "plate_y", "x", "y", "z", "q1", "q2", "q3", "q4", "q5", "q6",
    "hand_fx", "hand_fy", "hand_fz", "hand_tx", "hand_ty", "hand_tz", "host_t",
)  # fmt: skip


def motion_from_description(d: dict[str, Any] | None) -> PlateMotion:
    """A plate motion from its :meth:`~itech_arm.sim.plate.PlateMotion.describe` record (still, sine, ramp,
    sum of sines: the motions a scenario can carry).

    >>> m = motion_from_description(Sine(amplitude=0.02).describe())
    >>> m == Sine(amplitude=0.02), motion_from_description(None)
    (True, Still())
    """
    if not d or d.get("kind") == "still":
        return Still()
    kind = d["kind"]
    given = {k: v for k, v in d.items() if k != "kind"}
    if kind == "sine":
        return Sine(**given)
    if kind == "ramp":
        return Ramp(**given)
    if kind == "sum_of_sines":
        return SumOfSines(**{k: tuple(v) for k, v in given.items()})
    raise ValueError(f"a hardware-in-the-loop scenario cannot carry a {kind!r} plate motion")


def plate_from_dict(d: dict[str, Any] | None) -> PlateConfig | None:
    """A :class:`~itech_arm.sim.scene.PlateConfig` from its fields (None: no plate)."""
    if d is None:
        return None
    names = {f.name for f in fields(PlateConfig)}
    given: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
    return PlateConfig(**given)


class Operator(Protocol):
    """The virtual operator as the plant drives it: called every period with the scenario's tick and the arm's
    state (it applies its hand to the simulator), its applied wrench per tick in ``wrench`` (frame 0)."""

    wrench: FloatArray

    def __call__(self, k: int, state: State) -> None: ...


# builds the operator of a scenario's ``operator`` entry on the plant's simulator: (operator, its period in s)
OperatorFactory = Callable[[dict[str, Any], Arm, SimRobot], tuple[Operator, float]]


class _Scenario(PlateMotion):
    """The scenario's plate motion on the plant's clock: at rest until the scenario starts at ``t0``."""

    def __init__(self, motion: PlateMotion) -> None:
        self.motion = motion
        self.t0 = math.inf

    def state(self, t: float) -> tuple[float, float]:
        return self.motion.state(t - self.t0) if t >= self.t0 else self.motion.state(0.0)

    def states(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        # in arrays, as the motion does it: the simulator draws its plate ahead in blocks, at the scenario's start
        # too, while the drives run (one state at a time took 50-90 ms, a stall of the line)
        return self.motion.states(np.maximum(np.asarray(t, dtype=np.float64) - self.t0, 0.0))

    def describe(self) -> dict[str, object]:
        return self.motion.describe()


class ScenePlant:
    """The scene behind the drives (see the module docstring): ``arm`` is the simulated arm (its true
    description), ``dt`` the drives' loop period (s)."""

    def __init__(self, arm: Arm, dt: float = 1e-3, operator: OperatorFactory | None = None) -> None:
        self.arm = arm
        self.dt = dt
        self._make_operator = operator
        self.generation = 0
        self.q = np.zeros(6)
        self.qd = np.zeros(6)
        self._t = 0.0  # the plant's clock: the drives' time
        self._tool_site = 0
        self._R_B0T = np.eye(3)
        self._p_B0 = np.zeros(3)
        self._last_rows = 0
        self._brake = np.zeros(6)
        self._brake_bytes = self._brake.tobytes()
        self._coulomb = np.zeros(6)
        self._plan_dt = dt
        self._wrench = np.zeros(6)
        self._no_hand = np.zeros(6)
        self._truth_path: Path | None = None
        self._log: list[FloatArray] = []
        self._chunk = np.zeros((0, len(TRUTH_COLUMNS)))
        self._rows = 0
        self._load({"plate": None, "q0": list(arm.home)})

    # --- the Plant protocol -----------------------------------------------------------------------------
    def step(self, tau: FloatArray, dt: float, brake: FloatArray | None = None) -> None:
        sim = self.sim
        if brake is not None and brake.tobytes() != self._brake_bytes:
            self._brake = np.array(brake, dtype=np.float64)
            self._brake_bytes = self._brake.tobytes()
            sim.model.dof_frictionloss[sim._ids.qvel] = self._coulomb + self._brake
        t_scn = sim.t - self.motion.t0  # the simulator's clock: it restarts at 0 with every scenario
        if self.operator is not None and t_scn >= 0.0:
            k = int(t_scn / self._plan_dt)
            self.operator(k, State(t_scn, self.q.copy(), self.qd.copy(), self._wrench.copy()))
            hand = self.operator.wrench[min(k, len(self.operator.wrench) - 1)]
        else:
            hand = self._no_hand
        # write, step and read in one compiled call (SimRobot.tick); the wrench is the sample the step drew
        state = sim.tick(Command(_TORQUE, tau if type(tau) is np.ndarray else np.asarray(tau, dtype=np.float64)))
        self._t += dt
        d = sim.data
        self.q[:] = d.qpos[:6]
        self.qd[:] = d.qvel[:6]
        self._wrench[:] = state.wrench  # (a view of the simulator's record: copied, the sensor thread reads it)
        if self._truth_path is not None:
            p = self._R_B0T @ (d.site_xpos[self._tool_site] - self._p_B0)
            self._record(self._t, t_scn + dt, sim.contact_force(), sim.plate_displacement(), p, hand)

    def wrench(self) -> FloatArray:
        return np.asarray(self._wrench, dtype=np.float64).copy()

    def command(self, message: dict[str, object], t: float) -> dict[str, object]:
        cmd = message.get("cmd")
        if cmd == "load":
            self._flush()
            self._load(message)
            return {"ok": True, "t": self._t}
        if cmd == "start":
            self.motion.t0 = self.sim.t
            self.sim.plate_motion_changed()  # (its states are drawn ahead: from now on, moving)
            return {"ok": True, "t": self._t, "drive_time": t}
        if cmd == "stop":
            path = self._flush()
            return {"ok": True, "truth": str(path) if path else None, "samples": self._last_rows, "t": self._t}
        if cmd == "status":
            return {"ok": True, "t": self._t, "rows": self._rows, "started": math.isfinite(self.motion.t0)}
        raise ValueError(f"unknown scenario command {cmd!r} (load, start, stop, status)")

    def close(self) -> None:
        self._flush()

    # --- internals ----------------------------------------------------------------------------------------
    def _load(self, m: dict[str, Any]) -> None:
        plate = plate_from_dict(m.get("plate"))
        if plate is not None and plate.tilt_rate:
            raise ValueError("a hardware-in-the-loop scenario's plate does not tilt while it runs")
        self.motion = _Scenario(motion_from_description(m.get("motion")))
        q0 = np.asarray(m.get("q0", self.arm.home), dtype=np.float64)
        sensing = Sensing.ideal() if m.get("sensing") == "ideal" else Sensing()
        self.sim = SimRobot(
            self.arm,
            SceneConfig(plate=plate),
            control_rate=1.0 / self.dt,
            plate_motion=self.motion,
            q0=q0,
            seed=int(m.get("seed", 0)),
            sensing=sensing,
        )
        sim = self.sim
        # a fresh process compiles (or loads) the simulator's kernels on their first calls: pay that here, before
        # a client runs its loop, not as a stall of the drives' time in the middle of it
        for _ in range(3):
            sim.write(Command.torque(np.zeros(6)))
            sim.step()
            sim.read()
            sim.tick(Command(_TORQUE, np.zeros(6)))  # (the fused tick :meth:`step` runs: its kernels too)
        sim.contact_force()
        sim.plate_displacement()
        sim.plate_motion_changed()
        sim.reset(q0)
        self._coulomb = sim.model.dof_frictionloss[sim._ids.qvel].copy()
        self._brake = np.zeros(6)
        self._brake_bytes = self._brake.tobytes()
        self._tool_site = sim._ids.tool_site
        self._R_B0T = sim._R_B0.T.copy()
        self._p_B0 = sim._p_B0.copy()
        self.q[:] = q0
        self.qd[:] = 0.0
        self._wrench = np.array(sim.read().wrench, dtype=np.float64)
        self._no_hand = np.zeros(6)
        self.operator: Operator | None = None
        op = m.get("operator")
        if op:
            if self._make_operator is None:
                raise ValueError("this plant has no virtual operator (a scenario without one only)")
            self.operator, self._plan_dt = self._make_operator(op, self.arm, sim)
        t = m.get("truth")
        self._truth_path = Path(str(t)) if t else None
        self.generation += 1

    def _record(self, t: float, t_scn: float, f: float, y: float, p: FloatArray, hand: FloatArray) -> None:
        if self._truth_path is None:
            return
        i = self._rows % 4096
        if i == 0:
            self._chunk = np.zeros((4096, len(TRUTH_COLUMNS)))
            self._log.append(self._chunk)
        row = self._chunk[i]
        row[0], row[1], row[2], row[3] = t, t_scn, f, y
        row[4:7] = p
        row[7:13] = self.q
        row[13:19] = hand
        row[19] = time.monotonic()  # the machine's clock when the drives could first report this state
        self._rows += 1

    def _flush(self) -> Path | None:
        """Write the truth log so far (atomically) and start a new one; returns the file written."""
        self._last_rows = self._rows
        path, n = self._truth_path, self._rows
        if path is None or n == 0:
            return None
        data = np.concatenate(self._log)[:n]
        buf = io.BytesIO()
        np.savez_compressed(buf, data=data, columns=np.array(json.dumps(TRUTH_COLUMNS)))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "wb") as f:
            f.write(buf.getvalue())
        self._log, self._rows, self._truth_path = [], 0, None
        return path


def load_truth(path: str | Path) -> dict[str, FloatArray]:
    """A plant's truth log (:meth:`ScenePlant.command` ``stop``) as columns."""
    with np.load(path, allow_pickle=False) as z:
        cols = json.loads(str(z["columns"]))
        data = np.asarray(z["data"], dtype=np.float64)
    return {c: data[:, i] for i, c in enumerate(cols)}
