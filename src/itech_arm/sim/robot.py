"""``SimRobot``: the :class:`~itech_arm.robot.Robot` interface on MuJoCo.

What a controller may read (:meth:`SimRobot.read`): time, the encoders (q, qd) and the wrist F/T sensor
(in its own frame, ATI sign convention, with configurable bias, noise and range). What only the simulator knows
(:meth:`SimRobot.truth`): the true normal contact force between the pen and the plate, the plate's motion and the
tool's true pose; it is for evaluation and plots, never for control.

Commands follow the Keler driver's modes: torque, closed-loop position (with velocity feedforward),
closed-loop speed and open-loop speed. The driver loops run inside MuJoCo at the physics rate as actuator
gain/bias terms (implicit in velocity, hence stable), with the torque clamped at each actuator's limit. As on
the drives, the integral terms are clamped (their torque never exceeds the actuator's limit) and the position
and speed modes fault on following error (|reference - measured| beyond ``following_error_window`` rad; in
speed mode the reference integrated to a position): the drive then holds where it is, and ``write`` raises
:class:`DriveFaultError` until :meth:`SimRobot.reset_fault`.

Timing: ``read()`` at tick k returns the encoders at t_k and the sensor values MuJoCo computed during the last
physics step (one physics step old, like a sensor sampled before the servo update).

Data path: the robot keeps its tick in one record (:attr:`SimRobot.record`, :data:`~itech_arm.robot.TICK`) that
``read`` returns views of, ``write`` fills with the command and ``step`` refills in one compiled call
(:mod:`itech_arm.sim.stepping`: the physics steps, the plate's prescribed motion, the sensor model, and the
realistic sensing stage), so the loop logs a tick with one copy. The plate's
motion and the sensor noise are drawn ahead in blocks. ``compiled=False`` runs the same path in numpy, with the
sensing stage's numpy reference (``SimRobot._measure``).

Sensing as on the real arm, by default (:class:`Sensing`; :meth:`Sensing.ideal` switches all of it off):

* encoder positions rounded to whole counts of each joint's motor encoder (``encoder_counts`` per motor
  revolution times the gear ratio: 4.8 urad on joints 1-2, 7.7 urad on joints 3-6);
* joint rates estimated from those counts as the drive does (:class:`~itech_arm.kinematics.encoders.
  VelocityEstimator`, the same windowed difference the drive emulation of :mod:`itech_arm.hardware.firmware`
  uses: 4 ms, sampled every control period; 1.2-1.9 mrad/s resolution, 2 ms lag);
* the wrist sensor with a zero offset (bias) of an unbiased sensor, a slow drift and white noise
  (:meth:`SensorConfig.mini45`): a task must tare it before it relies on it;
* the drive loops inside MuJoCo act on the true joint state (their own quantisation, 5-8 urad, is below
  anything those loops resolve); motor-current noise is :mod:`itech_arm.sim.current`'s, applied where a task
  reads currents.

The clock may start before zero (``start < 0``): time before zero is a pre-roll (taring the sensor) in which the
plate stays at its rest position; the plate's motion and the task begin at t = 0.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.kinematics.encoders import VELOCITY_WINDOW, VelocityEstimator, counts_per_radian
from itech_arm.robot import TICK, Command, Mode, Robot, Saturation, State
from itech_arm.sim import stepping
from itech_arm.sim.plate import PlateMotion, Still
from itech_arm.sim.scene import SceneConfig, build_mjcf

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_TORQUE = Mode.TORQUE
_state = tuple.__new__
_ndarray = np.ndarray
_F64 = np.dtype(np.float64)
FOLLOWING_ERROR_WINDOW = 0.2  # rad at the joint, as the drives' factory following_error_window


def _floats(dtype: np.dtype[np.void]) -> bool:
    """Whether a structured dtype is float64 fields only, packed (a record a kernel copies as floats)."""
    fields = dtype.fields
    if not fields:
        return False
    return (
        dtype.itemsize % 8 == 0
        and all(f[0].base == np.float64 for f in fields.values())
        and sum(f[0].itemsize for f in fields.values()) == dtype.itemsize
    )


class DriveFaultError(OSError):
    """A simulated drive faulted (following error); it holds position until the fault is reset."""


# The wrist sensor's zero offset before taring and its slow drift [ASSUMED: ATI gives neither for the Mini45; an
# unbiased silicon strain-gauge sensor reads an offset of about 1% of its range, and its zero wanders with
# temperature over minutes, which is why ATI asks users to re-bias before each task]
BIAS_FORCE, BIAS_TORQUE = 2.0, 0.05  # N, Nm: one standard deviation of the zero offset per axis
DRIFT_FORCE, DRIFT_TORQUE = 0.05, 0.002  # N, Nm: one standard deviation of the drift per axis
DRIFT_PERIODS = (60.0, 170.0, 470.0)  # s: the drift is a sum of slow sinusoids with these periods
RECORD_RATE = 7000.0  # Hz: the Net F/T's internal sample rate [DATASHEET: ATI Net F/T, up to 7000 records/s]
FILTER_HZ = 52.0  # Hz: the Net F/T low-pass setting the realistic sensor uses [ASSUMED: a user's choice]


@dataclass(frozen=True)
class SensorConfig:
    """The simulated wrist sensor: bias (added to every reading), noise (std per axis), range (clipping) and
    a slow drift (std per axis; a sum of sinusoids with periods of minutes, random phases by the seed), and the
    Net F/T's own low-pass filter (``filter_hz``; None: off, the reading is the newest record with its noise).

    ``None`` for noise and range take the description file's values (ATI Mini45 SI-290-10 by default). The noise
    is per record of the Net F/T's internal :data:`RECORD_RATE` stream; with the filter on, a reading is the
    filtered stream (the true wrench through a first-order low-pass at ``filter_hz``, and the records' noise
    through the same filter), so its noise is smaller and it lags by about ``1 / (2 pi filter_hz)``.
    :meth:`mini45` is the sensor as delivered: a zero offset, drift and noise (the default of :class:`Sensing`).
    """

    bias: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    force_noise: float | None = None  # N
    torque_noise: float | None = None  # Nm
    force_range: tuple[float, float, float] | None = None
    torque_range: tuple[float, float, float] | None = None
    force_drift: float = 0.0  # N
    torque_drift: float = 0.0  # Nm
    filter_hz: float | None = None  # the Net F/T's own low-pass filter (Hz); None: off

    @staticmethod
    def mini45(seed: int = 0) -> SensorConfig:
        """An unbiased Mini45 as a task meets it: a zero offset drawn per axis (std :data:`BIAS_FORCE` N,
        :data:`BIAS_TORQUE` Nm), a slow drift (std :data:`DRIFT_FORCE` N, :data:`DRIFT_TORQUE` Nm) and the
        description's noise [ASSUMED offset and drift, see above].

        >>> b = SensorConfig.mini45(seed=1).bias
        >>> len(b), SensorConfig.mini45(seed=1).bias == b, SensorConfig.mini45(seed=2).bias == b
        (6, True, False)
        """
        rng = np.random.default_rng([seed, 0x4D3435])
        sd = np.array([BIAS_FORCE] * 3 + [BIAS_TORQUE] * 3)
        b = rng.standard_normal(6) * sd
        return SensorConfig(
            bias=tuple(float(x) for x in b),  # type: ignore[arg-type]
            force_drift=DRIFT_FORCE,
            torque_drift=DRIFT_TORQUE,
            filter_hz=FILTER_HZ,
        )


@dataclass(frozen=True)
class Sensing:
    """What the simulated arm's sensors report besides the truth (see the module docstring): encoder
    quantisation, the drive's velocity estimate over ``velocity_window`` s (0: MuJoCo's exact rate) and the
    wrist sensor (None: :meth:`SensorConfig.mini45` with the robot's seed). :meth:`ideal` is exact sensing.

    >>> Sensing.ideal().exact, Sensing().exact
    (True, False)
    """

    encoders: bool = True
    velocity_window: float = VELOCITY_WINDOW
    sensor: SensorConfig | None = None

    @staticmethod
    def ideal() -> Sensing:
        """Exact sensing, for comparison: true joint angles and rates, a wrist sensor without offset, drift or
        noise."""
        return Sensing(encoders=False, velocity_window=0.0, sensor=SensorConfig(force_noise=0.0, torque_noise=0.0))

    @property
    def exact(self) -> bool:
        """No quantisation, no estimate, and a sensor without offset, drift or noise."""
        s = self.sensor
        return (
            not self.encoders
            and self.velocity_window == 0.0
            and s is not None
            and not any(s.bias)
            and s.force_noise == 0.0
            and s.torque_noise == 0.0
            and s.force_drift == 0.0
            and s.torque_drift == 0.0
        )


@dataclass(frozen=True)
class DriverGains:
    """The emulated Keler driver loops, per joint: position PID (kp Nm/rad, kv Nm s/rad, ki Nm/(rad s)),
    closed-loop speed PI (kv Nm s/rad, ki Nm/rad) and open-loop speed (the motor's back-EMF damping, Nm s/rad
    at the joint).

    Defaults: a 40 rad/s critically damped position loop with an integral corner at 5 rad/s, a 40 rad/s speed
    loop on each joint's reflected rotor inertia; open-loop damping ``kt^2 N^2 / R`` with an assumed winding
    resistance of 0.5 ohm. The integral terms run at the control rate.
    """

    position_kp: FloatArray
    position_kv: FloatArray
    position_ki: FloatArray
    velocity_kv: FloatArray
    velocity_ki: FloatArray
    open_loop_kv: FloatArray

    @staticmethod
    def default(arm: Arm, bandwidth: float = 40.0, resistance: float = 0.5) -> DriverGains:
        J = arm.description.armature + 0.1
        kt = np.array([j.actuator.torque_constant for j in arm.description.joints])
        N = np.array([j.actuator.ratio for j in arm.description.joints])
        return DriverGains(
            position_kp=J * bandwidth**2,
            position_kv=2.0 * J * bandwidth,
            position_ki=J * bandwidth**2 * bandwidth / 8.0,
            velocity_kv=J * bandwidth,
            velocity_ki=J * bandwidth * bandwidth / 4.0,
            open_loop_kv=kt * kt * N * N / resistance,
        )


@dataclass(frozen=True)
class Truth:
    """Simulator ground truth at the current tick (frame 0, SI): for evaluation only."""

    t: float
    contact_force: float  # N, normal force between pen tip and plate (>= 0)
    plate_y: float  # m, prescribed displacement of the plate along its normal
    plate_yd: float  # m/s
    surface_y: float  # m, the surface's displacement (plate_y plus the spring's deflection)
    tool_position: FloatArray  # m, frame 0
    penetration: float  # m, tool point beyond the surface's rest plane (positive when pressing)


@dataclass
class _Ids:
    qpos: NDArray[np.int64]
    qvel: NDArray[np.int64]
    drive_qpos: int
    drive_qvel: int
    spring_qpos: int
    tool_site: int
    frame0_site: int
    pen_body: int
    plate_geom: int
    tip_geom: int
    touch: int


@dataclass
class SimOptions:
    """Run options: control rate (Hz), physics steps per control period, initial state, seed."""

    control_rate: float = 1000.0
    substeps: int = 1
    q0: FloatArray | None = None
    seed: int = 0
    plate: PlateMotion = field(default_factory=Still)


class _Loop:
    """What :attr:`SimRobot.tick` reads and writes each period, in a small object of its own (see there): the
    robot's time, whether the record's sample is still to be read, the command last tested (see
    ``SimRobot._typed_path``) and the typed path (``SimRobot._path``)."""

    __slots__ = ("command", "fresh", "path", "robot", "t")

    def __init__(self, robot: SimRobot) -> None:
        self.robot = robot
        self.t = 0.0
        self.fresh = False
        self.command: Command | None = None
        self.path: tuple[Callable[..., float], int, FloatArray, FloatArray, FloatArray, IntArray] | None = None

    def tick(self, command: Command) -> State:
        """:attr:`SimRobot.tick`."""
        if command is self.command or self.robot._typed_path(command):
            typed, where, q, qd, w, _ = self.path or self.robot._path()
            t = typed(self.t, where)  # (stepping.tick_from: the clock one period on, the arrays by address)
            if t == t:
                self.t = t
                self.fresh = False  # this tick's sample is the one returned
                return _state(State, (t, q, qd, w))
            robot = self.robot
            refill = int(robot._where[stepping.STATUS])  # (NaN: the blocks to refill, or the command refused)
            if refill >= 0:
                self.t = t = float(robot._buf[stepping.T])
                self.fresh = False
                robot._refill(refill)
                return _state(State, (t, q, qd, w))
        robot = self.robot
        robot.write(command)  # (a refused command: write says why; another dtype: the step-by-step path)
        robot.step()
        return robot.read()


class SimRobot(Robot):
    """The arm on MuJoCo, with a wrist F/T sensor, a pen and a moving writing plate.

    >>> from itech_arm import Arm
    >>> arm = Arm.default()
    >>> sim = SimRobot(arm)
    >>> s = sim.read()
    >>> s.q.shape, round(s.t, 3)
    ((6,), 0.0)
    >>> sim.write(Command.torque(arm.gravity_torque(s.q)))
    >>> for _ in range(10):
    ...     sim.step()
    >>> round(sim.read().t, 3)
    0.01

    ``compiled=False`` runs the same data path through MuJoCo's Python bindings and numpy (slower; the reference
    the compiled kernels of :mod:`itech_arm.sim.stepping` are tested against).
    """

    def __init__(
        self,
        arm: Arm | None = None,
        scene: SceneConfig | None = None,
        *,
        control_rate: float = 1000.0,
        substeps: int | None = None,
        plate_motion: PlateMotion | None = None,
        sensor: SensorConfig | None = None,
        gains: DriverGains | None = None,
        q0: ArrayLike | None = None,
        seed: int = 0,
        following_error_window: float = FOLLOWING_ERROR_WINDOW,
        compiled: bool = True,
        sensing: Sensing | None = None,
        start: float = 0.0,
    ) -> None:
        self._loop = _Loop(self)  # the tick's own state: the clock, the command last tested, the typed path
        self.arm = arm or Arm.default()
        self.following_error_window = following_error_window
        self.fault: str | None = None
        self.scene = scene or SceneConfig()
        if not control_rate > 0 or not math.isfinite(control_rate):
            raise ValueError(f"control rate must be a positive number of Hz, got {control_rate}")
        self.dt = 1.0 / control_rate
        if substeps is None:
            substeps = max(1, round(self.dt / self.scene.timestep))
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.substeps = int(substeps)
        h = self.dt / self.substeps
        self.xml = build_mjcf(self.arm.description, SceneConfig(**{**self.scene.__dict__, "timestep": h}))
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.plate_motion = plate_motion or Still()
        self._moving_plate = self.scene.plate is not None  # the base is driven (held, when still) every step
        self.gains = gains or DriverGains.default(self.arm)
        self.saturation = Saturation()
        self._tau_max = self.arm.description.torque_limits
        self._rng = np.random.default_rng(seed)
        d = self.arm.description
        self.sensing = sensing or Sensing()
        # an explicit sensor wins over the sensing's; the sensing's default is a Mini45 as delivered
        sc = sensor or self.sensing.sensor or SensorConfig.mini45(seed)
        self.sensor_config = sc
        fn = d.sensor.force_noise if sc.force_noise is None else sc.force_noise
        tn = d.sensor.torque_noise if sc.torque_noise is None else sc.torque_noise
        self._noise_std = np.array([fn, fn, fn, tn, tn, tn])
        fr = d.sensor.force_range if sc.force_range is None else sc.force_range
        tr = d.sensor.torque_range if sc.torque_range is None else sc.torque_range
        self._range = np.array([*fr, *tr])
        self._bias = np.asarray(sc.bias, dtype=np.float64)
        self._software_bias = np.zeros(6)  # subtracted inside the sensor (set_software_bias)
        self._zero = self._bias.copy()  # what a reading adds to the true wrench: the offset, less a software bias
        self._nrange = -self._range
        drift = np.array([sc.force_drift] * 3 + [sc.torque_drift] * 3)
        self._drift_on = bool(drift.any())
        nper = len(DRIFT_PERIODS)
        drng = np.random.default_rng([seed, 0x6472])
        self._drift_w = (2.0 * math.pi / np.array(DRIFT_PERIODS))[:, None]
        self._drift_phase = drng.uniform(0.0, 2.0 * math.pi, (nper, 6))
        self._drift_amp = np.broadcast_to(drift * math.sqrt(2.0 / nper), (nper, 6)).copy()  # sum's std = drift
        # the encoders: counts, and the drive's velocity estimate from them, sampled every control period
        self._cpr = counts_per_radian(d)
        self._quantise = self.sensing.encoders
        vw = self.sensing.velocity_window
        self._estimator = VelocityEstimator(self._cpr, self.dt, vw) if vw > 0 else None
        self._measured = self._quantise or self._estimator is not None
        # the Net F/T's low-pass: the true wrench and the records' noise through a first-order filter
        fc = sc.filter_hz
        self._ft_filter = fc is not None and fc > 0
        self._ft_std = np.zeros(6)
        self._ft_a = self._ft_b = self._ft_alpha = 0.0
        if self._ft_filter:
            assert fc is not None
            h = self.dt  # sampled once per control period
            a1 = math.exp(-2.0 * math.pi * fc / RECORD_RATE)
            self._ft_std = self._noise_std * math.sqrt((1.0 - a1) / (1.0 + a1))  # the filtered records' noise
            self._ft_a = math.exp(-2.0 * math.pi * fc * h)
            self._ft_b = math.sqrt(1.0 - self._ft_a**2)
            self._ft_alpha = 1.0 - self._ft_a
        self._ft_rng = np.random.default_rng([seed, 0x4E4654])  # the filtered records' noise
        self._realistic = self._measured or self._ft_filter or self._drift_on  # else: the compiled path's sample
        self._lo, self._hi = self.arm.joint_limits
        self._vmax = d.velocity_limits
        self._kv_over_kp = self.gains.position_kv / self.gains.position_kp
        self._ki_over_kp = self.gains.position_ki / self.gains.position_kp
        self._kiv_over_kv = self.gains.velocity_ki / self.gains.velocity_kv
        self._integral = np.zeros(6)
        self._q_dem = np.zeros(6)  # speed mode: the position its references integrate to
        # integral clamps: the integral term's torque never exceeds the actuator's limit
        with np.errstate(divide="ignore"):
            self._int_lim_p = np.where(self.gains.position_ki > 0, self._tau_max / self.gains.position_ki, np.inf)
            self._int_lim_v = np.where(self.gains.velocity_ki > 0, self._tau_max / self.gains.velocity_ki, np.inf)
        self._R_B0 = d.mounting.rotation.copy()
        self._p_B0 = np.asarray(d.mounting.position, dtype=np.float64)
        self._ids = self._find_ids()
        self._drive_q, self._drive_v = self._ids.drive_qpos, self._ids.drive_qvel
        tid = int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "plate_tilt"))
        self._tilt_q = int(self.model.jnt_qposadr[tid]) if tid >= 0 else -1
        self._tilt_v = int(self.model.jnt_dofadr[tid]) if tid >= 0 else -1
        self._mode: Mode | None = None
        self._torque_compiled = False  # in torque mode on the compiled data path (_set_mode keeps it)
        self._logging: tuple[NDArray[np.void], NDArray[np.void] | None, NDArray[np.void] | None] | None = None
        self._hand = np.zeros(6)
        # the data path: the tick record and its float64 view, MuJoCo's arrays and addresses, blocks drawn ahead
        self.compiled = compiled  # False: the same path through the Python bindings (what the kernels are tested on)
        periods = self._estimator.periods if self._estimator is not None else 0
        block = stepping.sensing_block_size(periods)
        self._buf = np.zeros(stepping.buffer_size(self.substeps, block))  # the data path's one buffer (stepping.py)
        self._buf[stepping.RANGE : stepping.RANGE + 6] = self._range
        self._buf[stepping.TAU_MAX : stepping.TAU_MAX + 6] = self._tau_max
        self._buf[stepping.DT] = self.dt
        self.record = self._buf[: stepping.RANGE].view(TICK).reshape(())  # this tick, as read and commanded
        self.last_tick = self._buf[stepping.LAST : stepping.LAST + stepping.RANGE].view(TICK).reshape(())
        self._q = self._buf[stepping.Q : stepping.Q + 6]
        self._qd = self._buf[stepping.QD : stepping.QD + 6]
        self._w = self._buf[stepping.W : stepping.W + 6]
        self._loop.fresh = False  # the record's wrench was sampled by the last step and not read yet
        drive = (self._drive_q, self._drive_v) if self._moving_plate else (-1, -1)
        tilt = (self._tilt_q, self._tilt_v)
        self._where = w = stepping.where(
            self.model, self.data, drive, tilt, self.substeps, compiled and self._realistic
        )
        self._plate = self._buf[w[stepping.PLATE] : w[stepping.NOISE]].reshape(stepping.PLATE_TICKS, self.substeps, 4)
        self._noise = self._buf[w[stepping.NOISE] : w[stepping.NOISE] + 6 * stepping.NOISE_ROWS].reshape(-1, 6)
        self._sensing_block(self._buf[self._buf.size - block :], periods)
        self._refill_noise()
        self.t = 0.0
        self.reset(q0, start=start)

    # --- set-up ---------------------------------------------------------------------------------------
    def _sensing_block(self, s: FloatArray, periods: int) -> None:
        """The sensing stage's constants and states in its block ``s`` (the layout in :mod:`itech_arm.sim.stepping`),
        the states as views of it: the compiled stage and the numpy reference (:meth:`_measure`) share them."""
        S = stepping
        self._sense = s
        s[S.S_QUANTISE], s[S.S_PERIODS], s[S.S_FILTER], s[S.S_DRIFT_ON] = (
            self._quantise,
            periods,
            self._ft_filter,
            self._drift_on,
        )
        s[S.S_FT_A], s[S.S_FT_B], s[S.S_FT_ALPHA] = self._ft_a, self._ft_b, self._ft_alpha
        s[S.S_CPR : S.S_CPR + 6] = self._cpr
        if self._estimator is not None:  # the estimator's own numbers, so that both paths agree exactly
            s[S.S_SCALE : S.S_SCALE + 6] = self._estimator._scale
        s[S.S_FT_STD : S.S_FT_STD + 6] = self._ft_std
        s[S.S_RANGE : S.S_RANGE + 6] = self._range
        s[S.S_DRIFT_W : S.S_DRIFT_W + 3] = self._drift_w[:, 0]
        s[S.S_DRIFT_PHASE : S.S_DRIFT_PHASE + 18] = self._drift_phase.ravel()
        s[S.S_DRIFT_AMP : S.S_DRIFT_AMP + 18] = self._drift_amp.ravel()
        s[S.S_ZERO : S.S_ZERO + 6] = self._zero
        self._zero = s[S.S_ZERO : S.S_ZERO + 6]
        self._ft_sig = s[S.S_FT_SIG : S.S_FT_SIG + 6]
        self._ft_noise = s[S.S_FT_NOISE : S.S_FT_NOISE + 6]
        self._drift = s[S.S_DRIFT : S.S_DRIFT + 6]
        self._ft_block = s[S.S_FT : S.S_RING].reshape(S.FT_ROWS, 6)
        self._ring = s[S.S_RING :].reshape(periods + 1, 6)
        s[S.S_DRIFT_NEXT] = -math.inf
        if self.compiled and self._ft_filter:  # (the numpy reference draws six numbers a period instead)
            self._refill_ft()

    @property
    def _drift_next(self) -> float:
        """When the drift is evaluated again (s; in the sensing block, shared by both paths)."""
        return float(self._sense[stepping.S_DRIFT_NEXT])

    @_drift_next.setter
    def _drift_next(self, t: float) -> None:
        self._sense[stepping.S_DRIFT_NEXT] = t

    def _find_ids(self) -> _Ids:
        m = self.model

        def jid(name: str) -> int:
            return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name))

        arm_j = [jid(f"joint{i}") for i in range(1, 7)]
        has_plate = self.scene.plate is not None
        drive = jid("plate_drive") if has_plate else -1
        spring = jid("plate_spring") if has_plate else -1  # absent with the direct contact
        tip = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pen_tip"))
        return _Ids(
            qpos=np.array([m.jnt_qposadr[j] for j in arm_j]),
            qvel=np.array([m.jnt_dofadr[j] for j in arm_j]),
            drive_qpos=int(m.jnt_qposadr[drive]) if has_plate else -1,
            drive_qvel=int(m.jnt_dofadr[drive]) if has_plate else -1,
            spring_qpos=int(m.jnt_qposadr[spring]) if spring >= 0 else -1,
            tool_site=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")),
            frame0_site=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "frame0")),
            pen_body=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pen")),
            plate_geom=int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "plate")) if has_plate else -1,
            tip_geom=tip,
            touch=-1,
        )

    def reset(self, q0: ArrayLike | None = None, qd0: ArrayLike | None = None, start: float = 0.0) -> None:
        """Back to t = ``start`` (s; below 0: a pre-roll before the task's t = 0, the plate at rest) at ``q0``
        (home if None), moving at ``qd0`` (at rest if None), with no command (zero torque)."""
        if not (math.isfinite(start) and start <= 0.0):
            raise ValueError(f"the clock must start at or before 0 s, got {start}")
        mujoco.mj_resetData(self.model, self.data)
        q = self.arm.home if q0 is None else np.asarray(q0, dtype=np.float64)
        lo, hi = self.arm.joint_limits
        if q.shape != (6,) or not np.isfinite(q).all():
            raise ValueError("q0 must be 6 finite joint angles")
        if ((q < lo - 1e-9) | (q > hi + 1e-9)).any():
            raise ValueError("q0 is outside the joint limits")
        self.data.qpos[self._ids.qpos] = q
        if qd0 is not None:
            qd = np.asarray(qd0, dtype=np.float64)
            if qd.shape != (6,) or not np.isfinite(qd).all():
                raise ValueError("qd0 must be 6 finite joint rates")
            self.data.qvel[self._ids.qvel] = qd
        self.t = float(start)
        self.fault = None
        self._set_plate(0.0)
        self._mode = None
        self._torque_compiled = False
        self._loop.command = None
        self._set_mode(Mode.TORQUE)
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._buf[: stepping.RANGE] = 0.0
        self._buf[stepping.FC] = self.contact_force()
        self._buf[stepping.PY] = self.plate_displacement()
        self._loop.fresh = False
        self._draw_plate()  # the plate's motion drawn ahead again from t = 0
        self._drift_next = -math.inf
        if self._ft_filter:
            self._ft_sig[:] = -self.data.sensordata[:6]
            self._ft_noise[:] = self._rng.standard_normal(6) * self._ft_std
        est = self._estimator
        if est is not None:
            c = self.data.qpos[:6] * self._cpr
            cq = np.round(c) if self._quantise else c
            est.reset(cq, self.data.qvel[:6] * self._cpr * self.dt)
            self._ring[:] = est._ring  # the compiled stage's ring as the estimator's (its private state: read once)
            self._sense[stepping.S_EST_I] = est._i
            self._sense[stepping.S_VALUE : stepping.S_VALUE + 6] = est.value
        if self._realistic:
            self._buf[stepping.T] = self.t
            self._w[:] = -self.data.sensordata[:6] + self._zero
            self._measure(sample=False)
            self._loop.fresh = True  # the first read returns the measured record

    # --- Robot interface --------------------------------------------------------------------------------
    def read(self) -> State:
        """Time (s), encoders (rad, rad/s) and the wrist wrench (N, Nm; sensor frame; bias, noise, range).

        The arrays are the caller's (copies of :attr:`record`; :meth:`tick`, the loop's path, returns views of
        it, valid until the next period). With exact sensing each read
        samples the sensor once (the first read after a step takes the sample the step drew, a second one samples
        again); with realistic sensing the sensors are sampled once per control period, after the physics."""
        if self._loop.fresh or self._ft_filter:  # (the Net F/T's filtered stream: one value per control period)
            self._loop.fresh = False
            return _state(State, (self.t, self._q.copy(), self._qd.copy(), self._w.copy()))
        d = self.data
        self._buf[stepping.T] = self.t
        if not self._measured:  # (realistic encoders: as sampled after the last period)
            self._q[:] = d.qpos[:6]
            self._qd[:] = d.qvel[:6]
        # MuJoCo's sensor gives the force of the parent on the child; ATI's the tool side's on the sensor.
        sense = (
            stepping.sense(self._where, self._buf) if self.compiled else stepping.sense_plain(d, self._where, self._buf)
        )
        if sense:
            self._refill_noise()
        if self._drift_on:
            self._w += self._drift_now()
            np.minimum(self._w, self._range, out=self._w)
            np.maximum(self._w, self._nrange, out=self._w)
        return _state(State, (self.t, self._q.copy(), self._qd.copy(), self._w.copy()))

    def _refill_noise(self) -> None:
        """4096 rows of sensor noise with the bias already added."""
        self._noise[:] = self._rng.standard_normal((stepping.NOISE_ROWS, 6)) * self._noise_std + self._zero
        self._buf[stepping.NOISE_ROW] = 0

    def write(self, command: Command) -> None:
        """Apply ``command`` during the coming control period (torques clamped at the actuator limits)."""
        mode, v = command.mode, command.value
        if self._fast_path(command) and stepping.write_torque(v, self._where, self._buf, self.saturation.torque):
            return  # the tick's path: one compiled call
        if v.shape != (6,):
            raise ValueError(f"{mode.value} command must have 6 values, got shape {v.shape}")
        if mode is Mode.TORQUE and self._mode is Mode.TORQUE and not self.compiled:
            if not stepping.write_torque_plain(v, self.data, self._buf, self.saturation.torque):
                raise ValueError("torque command contains NaN or infinite values")
            return
        n2 = float(v @ v)
        if not math.isfinite(n2):
            raise ValueError(f"{mode.value} command contains NaN or infinite values")
        if self.fault is not None:
            raise DriveFaultError(self.fault)
        if mode is not self._mode:
            self._set_mode(mode)
        d = self.data
        self._buf[stepping.CMD : stepping.CMD + 6] = v
        if mode is Mode.TORQUE:
            stepping.write_torque_plain(v, d, self._buf, self.saturation.torque)
        elif mode is Mode.POSITION:
            lo, hi = self._lo, self._hi
            q_ref = np.clip(v, lo, hi)
            self.saturation.position += q_ref != v
            e = q_ref - d.qpos[:6]
            self._following(e)
            # the driver's integral term, at the control rate: removes the static error of gravity and friction
            self._integral = np.clip(self._integral + e * self.dt, -self._int_lim_p, self._int_lim_p)
            ctrl = q_ref + self._ki_over_kp * self._integral
            if command.qd_ref is not None:
                ctrl += self._kv_over_kp * command.qd_ref
            d.ctrl[:6] = ctrl
        else:
            vmax = self._vmax
            qd_ref = np.clip(v, -vmax, vmax)
            self.saturation.velocity += qd_ref != v
            if mode is Mode.VELOCITY:  # the closed speed loop is PI; open loop has no feedback at all
                self._q_dem += qd_ref * self.dt
                self._following(self._q_dem - d.qpos[:6])
                lim = self._int_lim_v
                self._integral = np.clip(self._integral + (qd_ref - d.qvel[:6]) * self.dt, -lim, lim)
                qd_ref = qd_ref + self._kiv_over_kv * self._integral
            d.ctrl[:6] = qd_ref

    def step(self) -> None:
        """Advance one control period (``substeps`` physics steps), moving the plate as prescribed, and sample the
        sensors."""
        self.t = self._clock_after()
        if self.compiled:  # (with realistic sensing, its stage too: stepping.measure)
            refill = stepping.advance(self._where, self._buf)
        else:
            refill = stepping.advance_plain(self.model, self.data, self._where, self._buf)
        self._loop.fresh = True
        if refill:
            self._refill(refill)
        if self._realistic and not self.compiled:
            self._measure()
        if self._logging is not None and not self.compiled:  # (compiled: advance logged it)
            stepping.log_tick_plain(self._where, self._buf, *self._logging)

    @property
    def tick(self) -> Callable[[Command], State]:
        """:meth:`write`, :meth:`step`, :meth:`read`: one control period in one call (a torque command: one
        compiled call), the tick just done kept in :attr:`last_tick` for the loop to log.

        The loop's path: the Python around the physics is what costs here (the interpreter's work between two
        ``mj_step`` s also evicts MuJoCo's from the caches), so it is short: the command's test done once per
        command object (:meth:`_typed_path`, which also gives the kernel the command's address), the robot's
        arrays read from one tuple, and :func:`~itech_arm.sim.stepping.tick_from`'s compiled code called with the
        robot's time and its ``where`` block's address only (:func:`~itech_arm.sim.stepping.typed_tick_from`,
        without numba's dispatch): the kernel takes the clock one period on (:meth:`_clock_after`'s arithmetic),
        writes, steps, samples, logs (:meth:`logging_ticks`) and returns the new time. What the tick reads
        and writes on the Python side lives in a small object of its own (the robot's time among it: :attr:`t`),
        whose method this is: looked up on the robot itself, an object of some 80 attributes, the same five names
        cost 0.6-0.9 us a tick between two physics steps (measured), ten times what they cost there."""
        return self._loop.tick

    def run_ticks(self, update: Callable[[State], Command], state: State, n: int) -> State:
        """``n`` periods of ``state = self.tick(update(state))``, the tick's typed path written out in this loop
        (``run()``'s common path, a block of ticks per call): between two physics steps only the controller's
        ``update``, the command's identity test, the compiled call and the state's tuple. A command the typed
        path does not take (another command object, a refill of the blocks drawn ahead, a refused command) goes
        through :attr:`tick` as it would; the robot's clock is kept in step however the loop ends. A controller
        whose whole tick is compiled (``compiled_tick``: :class:`~itech_arm.control.ComputedTorque` on Pinocchio's
        C++ RNEA, :class:`~itech_arm.control.hybrid.Hybrid` on its C++ kinematics and RNEA) runs, after its first
        :meth:`update` on the robot's arrays, inside the compiled loop of :func:`~itech_arm.sim.stepping.ticks_from`
        over the rest of the block: no Python between two steps. A tick whose rest the controller's compiled tick
        leaves to its Python (:data:`~itech_arm.sim.stepping.CONTROL`: the hybrid's refits, say) is finished by the
        fourth element of ``compiled_tick``'s tuple, then stepped as any other, and the block goes on. Returns the
        last state."""
        loop = self._loop
        t = loop.t
        # a controller whose whole tick is compiled code (ComputedTorque.compiled_tick) runs with the physics in
        # one compiled call per block of ticks (stepping.ticks_from), once its first update set that tick up
        compiled_tick = getattr(getattr(update, "__self__", None), "compiled_tick", None)
        pending: Command | None = None  # (a tick the controller's compiled tick left to its Python to finish)
        try:
            while n > 0:
                typed, where, q, qd, w, _ = loop.path or self._path()
                typed_command = loop.command
                while n > 0:
                    if pending is None:
                        command = update(state)
                    else:
                        command, pending = pending, None
                    n -= 1
                    if command is typed_command:
                        t1 = typed(t, where)  # (stepping.tick_from, as in tick)
                        if t1 == t1:
                            t = t1
                            state = _state(State, (t, q, qd, w))
                            if compiled_tick is not None and n > 0:
                                block = compiled_tick(q, qd)
                                if block is None or block[2] is not command:
                                    compiled_tick = None  # (the controller's update each tick, as before)
                                    continue
                                done = stepping.typed_ticks_from()(t, where, block[0], block[1], n)
                                n -= done
                                status = int(self._where[stepping.STATUS])
                                if done:
                                    t = float(self._buf[stepping.T])
                                    state = _state(State, (t, q, qd, w))
                                if status == stepping.CONTROL:  # (the controller's Python finishes that tick)
                                    assert block[3] is not None
                                    pending = block[3]()
                                elif status > 0:  # (the last tick done wants the blocks drawn ahead refilled)
                                    loop.t = t
                                    self._refill(status)
                                elif status < 0:  # (the command of the tick after them refused: tick says why)
                                    n -= 1
                                    loop.t, loop.fresh = t, False
                                    state = loop.tick(command)
                                    t = loop.t
                                    break
                            continue
                        refill = int(self._where[stepping.STATUS])  # (NaN: the blocks to refill, or refused)
                        if refill >= 0:  # (the tick was done)
                            loop.t = t = float(self._buf[stepping.T])  # (the plate's draw starts from it)
                            self._refill(refill)
                            state = _state(State, (t, q, qd, w))
                            continue
                    loop.t, loop.fresh = t, False  # (another command, or a refused one: tick says why)
                    state = loop.tick(command)
                    t = loop.t
                    break  # (the typed path may have changed: read it again)
        finally:
            loop.t, loop.fresh = t, False
        return state

    @property
    def t(self) -> float:
        """The robot's clock (s): the time of the tick the record holds."""
        return self._loop.t

    @t.setter
    def t(self, value: float) -> None:
        self._loop.t = value

    @staticmethod
    def can_log_ticks(
        rows: NDArray[np.void], diagnostics: NDArray[np.void] | None = None, record: NDArray[np.void] | None = None
    ) -> bool:
        """Whether :meth:`logging_ticks` takes these arrays: ``rows`` a writeable C-contiguous 1-D
        :data:`~itech_arm.robot.TICK` array; ``diagnostics`` None, or as many writeable C-contiguous rows of
        ``record``'s dtype, float64 fields only (as :func:`~itech_arm.robot.diagnostics` makes them), ``record`` a
        contiguous 0-d record."""
        if rows.dtype != TICK or rows.ndim != 1 or not rows.flags.c_contiguous or not rows.flags.writeable:
            return False
        if diagnostics is None:
            return True
        return (
            record is not None and record.dtype == diagnostics.dtype and record.shape == () and _floats(record.dtype)
            and diagnostics.ndim == 1 and len(diagnostics) >= len(rows) and diagnostics.flags.c_contiguous
            and diagnostics.flags.writeable and record.flags.c_contiguous and record.ctypes.data % 8 == 0
        )  # fmt: skip

    @contextlib.contextmanager
    def logging_ticks(
        self,
        rows: NDArray[np.void],
        diagnostics: NDArray[np.void] | None = None,
        record: NDArray[np.void] | None = None,
    ) -> Iterator[Callable[[], int]]:
        """Within the ``with`` block, each period this robot steps logs itself (:func:`~itech_arm.sim.stepping.
        log_tick`, in the data path's compiled call): the tick as read and commanded (:attr:`last_tick`) into
        ``rows[k]`` and the controller's diagnostics ``record`` as it stands into ``diagnostics[k]``, ``k`` from 0
        (a full log takes no more); what ``run()``'s loop did with two numpy copies a tick. Gives the number of
        rows logged so far. The arrays as :meth:`can_log_ticks` takes them (ValueError otherwise); they are kept
        until the block ends."""
        if not self.can_log_ticks(rows, diagnostics, record):
            raise ValueError("the log's rows or the diagnostics' are not arrays the robot can log into")
        if self._logging is not None:
            raise RuntimeError("this robot is already logging its ticks")
        nd = record.dtype.itemsize // 8 if diagnostics is not None and record is not None else 0
        w = self._where
        self._logging = (rows, diagnostics, record)
        w[stepping.LOG_N], w[stepping.LOG_K], w[stepping.DIAG_N] = len(rows), 0, nd
        w[stepping.DIAG] = record.ctypes.data if nd and record is not None else 0
        w[stepping.DIAG_ROWS] = diagnostics.ctypes.data if nd and diagnostics is not None else 0
        w[stepping.LOG] = rows.ctypes.data
        try:
            yield lambda: int(w[stepping.LOG_K])
        finally:
            w[stepping.LOG] = w[stepping.DIAG] = w[stepping.DIAG_ROWS] = w[stepping.DIAG_N] = 0
            self._logging = None

    def _typed_path(self, command: Command) -> bool:
        """Whether :meth:`tick` may give ``command`` to the typed kernel: :meth:`_fast_path`'s test, and six
        float64s at a positive stride (a strided view too), whose address and stride go into the ``where`` block
        for the kernel. A command that passes is remembered (a controller returns the same one every tick, its
        own buffer: the test is done once; the command, a tuple, keeps its array and so the address) until the
        drive mode changes or another command passes."""
        v = command.value
        if self._fast_path(command) and v.dtype is _F64 and v.shape == (6,) and v.strides[0] > 0:
            stride, off = divmod(v.strides[0], 8)
            if off == 0 and v.ctypes.data % 8 == 0:
                self._where[stepping.TAU], self._where[stepping.TAU_STRIDE] = v.ctypes.data, stride
                self._loop.command = command  # (keeps the command's array alive while its address is used)
                return True
        return False

    def _path(self) -> tuple[Callable[..., float], int, FloatArray, FloatArray, FloatArray, IntArray]:
        """What :meth:`tick` uses: the typed kernel (looked up at the first tick: numba's work is done then, not
        when the robot is made), the address of the robot's ``where`` block (which now also gives the kernel
        the buffer's and the saturation counts' addresses), the arrays it returns, and the counts (kept here
        with the addresses: alive while the kernel may write to them)."""
        sat = self.saturation.torque
        if type(sat) is not np.ndarray or sat.dtype != np.int64 or sat.shape != (6,) or not sat.flags.c_contiguous:
            raise TypeError(f"the saturation counts must be 6 contiguous int64s, got {sat!r}")
        w, buf = self._where, self._buf
        w[stepping.BUF], w[stepping.NBUF], w[stepping.SATURATED] = buf.ctypes.data, buf.size, sat.ctypes.data
        self._loop.path = (stepping.typed_tick_from(), int(w.ctypes.data), self._q, self._qd, self._w, sat)
        return self._loop.path

    @property
    def saturation(self) -> Saturation:
        """Commands clipped at a limit, per joint, since the robot was made (count them in place; replacing
        the record is taken up at the next tick)."""
        return self._saturation

    @saturation.setter
    def saturation(self, value: Saturation) -> None:
        self._saturation = value
        self._loop.path = None  # (the loop's path takes the new counts' address at the next tick)

    def _fast_path(self, command: Command) -> bool:
        """A torque command, in torque mode, as a 1-D array: the compiled kernels take it as it is."""
        v = command.value
        return self._torque_compiled and command.mode is _TORQUE and type(v) is _ndarray and v.ndim == 1

    def _refill(self, which: int) -> None:
        if which & stepping.REFILL_PLATE:
            self._draw_plate()
        if which & stepping.REFILL_NOISE:
            self._refill_noise()
        if which & stepping.REFILL_SENSING:
            self._refill_ft()

    def _refill_ft(self) -> None:
        """The compiled stage's block of the filtered records' noise, drawn ahead: the very numbers the numpy
        reference draws six at a time from the same generator."""
        self._ft_block[:] = self._ft_rng.standard_normal((stepping.FT_ROWS, 6))
        self._sense[stepping.S_FT_ROW] = 0

    def plate_motion_changed(self) -> None:
        """Tell the simulator that :attr:`plate_motion` changed (replaced, or a scenario's start time set): its
        prescribed states are drawn ahead in blocks, so the block is drawn again from the current time."""
        self._draw_plate()

    def _draw_plate(self) -> None:
        """The plate's joints at every physics step of the next ticks, from the current time: ``(y, y_dot, tilt,
        tilt_rate)`` per step (the tick times summed period by period, as the clock is)."""
        ticks, n, h = stepping.PLATE_TICKS, self.substeps, self.dt / self.substeps
        starts = np.add.accumulate(np.r_[self.t, np.full(ticks - 1, self.dt)])
        times = np.maximum(starts[:, None] + np.arange(n) * h, 0.0)  # a pre-roll (t < 0): the plate at rest
        block = self._plate
        if self._moving_plate:
            block[:, :, 0], block[:, :, 1] = self.plate_motion.states(times)
        if self._tilt_q >= 0:
            block[:, :, 2:] = np.array([self.plate_tilt(float(x)) for x in times.ravel()]).reshape(ticks, n, 2)
        self._buf[stepping.PLATE_ROW] = 0

    def _clock_after(self) -> float:
        """The time one control period on, also where the data path takes the record's time from
        (``stepping.CLOCK``); a pre-roll ends exactly at the task's t = 0."""
        t = self.t + self.dt
        t = 0.0 if abs(t) < 1e-9 else t
        self._buf[stepping.CLOCK] = t
        return t

    def _measure(self, sample: bool = True) -> None:
        """Realistic sensing (the module docstring), once per control period after the physics (``sample``;
        False: the sensors as they stand, at reset): the record's encoders become whole counts, its rates the
        drive's estimate from them, its wrench the Net F/T's filtered stream (the true wrench and the records'
        noise through its low-pass) plus the zero offset and the drift, clipped at the range. The true values
        stay in MuJoCo's data (and the truth methods).

        This numpy stage is the reference: ``compiled=False`` runs it after each period; the compiled data path
        runs :func:`itech_arm.sim.stepping.measure` inside its own call instead (tested equal), and both use it
        at reset."""
        d = self.data
        if self._measured:
            c = d.qpos[:6] * self._cpr
            if self._quantise:
                c = np.round(c)
            self._q[:] = c / self._cpr
            est = self._estimator
            if est is not None:
                if sample:
                    est.update(c)
                self._qd[:] = est.value
            else:
                self._qd[:] = d.qvel[:6]
        else:  # exact encoders beside a realistic wrist sensor: the true joint state
            self._q[:] = d.qpos[:6]
            self._qd[:] = d.qvel[:6]
        if self._ft_filter:
            if sample:
                self._ft_sig += self._ft_alpha * (-d.sensordata[:6] - self._ft_sig)
                self._ft_noise *= self._ft_a
                self._ft_noise += self._ft_b * self._ft_std * self._ft_rng.standard_normal(6)
            w = self._ft_sig + self._ft_noise + self._zero
        else:
            w = self._w.copy()  # the compiled path's sample: the true wrench, its noise and offset
        if self._drift_on:
            w += self._drift_now()
        np.minimum(w, self._range, out=w)
        np.maximum(w, self._nrange, out=w)
        self._w[:] = w

    def _drift_now(self) -> FloatArray:
        """The wrist sensor's zero drift at the current time (N, Nm; slow: evaluated every 10 ms)."""
        t = self.t
        if t >= self._drift_next:
            self._drift[:] = (self._drift_amp * np.sin(self._drift_w * t + self._drift_phase)).sum(axis=0)
            self._drift_next = t + stepping.DRIFT_EVERY
        return self._drift

    def _following(self, e: FloatArray) -> None:
        """Fault like a drive on following error: hold where the arm is, and raise."""
        w = self.following_error_window
        if not w or float(np.max(np.abs(e))) <= w:
            return
        k = int(np.argmax(np.abs(e)))
        self.fault = (
            f"joint {k + 1} drive faulted: following error {abs(float(e[k])):.3f} rad exceeds the {w:g} rad window "
            f"in {self._mode.value if self._mode else 'position'} mode (the drive holds; reset the fault to go on)"
        )
        self._hold()
        raise DriveFaultError(self.fault)

    def _hold(self) -> None:
        """The faulted drives hold the present position (position loop, no integral, no feedforward)."""
        self._set_mode(Mode.POSITION)
        self.data.ctrl[:6] = self.data.qpos[:6]

    def reset_fault(self) -> None:
        """Clear a drive fault (the drives go on holding until the next command)."""
        self.fault = None
        self._integral = np.zeros(6)

    # --- simulator only -----------------------------------------------------------------------------
    def truth(self) -> Truth:
        """Ground truth for evaluation: contact force, plate motion, true tool position (frame 0)."""
        d = self.data
        y, yd = self.plate_motion.state(max(self.t, 0.0))
        fc = self.contact_force()
        p_tool = self._R_B0.T @ (d.site_xpos[self._ids.tool_site] - self._p_B0)
        pen = 0.0
        if self.scene.plate is not None:
            n = self.scene.plate.normal()
            pen = float(n @ (p_tool - np.asarray(self.scene.plate.center))) - y
        if self._ids.spring_qpos >= 0:  # a surface body: where its spring holds it
            surface = y + float(d.qpos[self._ids.spring_qpos])
        else:  # the direct contact: the surface gives way by the penetration while pressed
            surface = y + max(pen, 0.0) if fc > 0.0 else y
        return Truth(self.t, fc, y, yd, surface, p_tool, pen)

    def set_software_bias(self, offset: ArrayLike) -> None:
        """Subtract ``offset`` (sensor frame, N and Nm) from every wrist-sensor reading from now on, as the Net
        F/T's software bias does inside the sensor (:func:`~itech_arm.run.tare.tare` sets it): the record, the
        compiled data path and the log then carry the tared reading. The sensor's true offset
        (:meth:`sensor_offset`) is unchanged."""
        o = np.asarray(offset, dtype=np.float64)
        if o.shape != (6,) or not np.isfinite(o).all():
            raise ValueError(f"the software bias must be 6 finite numbers, got {o!r}")
        delta = o - self._software_bias
        self._software_bias = o.copy()
        self._zero[:] = self._bias - o
        k = int(self._buf[stepping.NOISE_ROW])
        self._noise[k:] -= delta  # the noise rows drawn ahead (offset included), not read yet
        self._w -= delta  # the reading in the record

    def sensor_offset(self) -> FloatArray:
        """The wrist sensor's true zero offset now, its bias plus its drift (sensor frame, N and Nm): what a tare
        should find (for evaluation)."""
        drift = (self._drift_amp * np.sin(self._drift_w * self.t + self._drift_phase)).sum(axis=0)
        return np.asarray(self._bias + drift, dtype=np.float64)

    def contact_force(self) -> float:
        """The normal force (N) between the pen tip and the plate, from the ``tip_touch`` sensor (computed in
        the last physics step, like the wrist sensor)."""
        return float(self.data.sensordata[6])

    def plate_displacement(self) -> float:
        """The plate's prescribed displacement along its normal (m) at the last physics step."""
        i = self._ids.drive_qpos
        return float(self.data.qpos[i]) if i >= 0 else 0.0

    def apply_hand_wrench(
        self, force: ArrayLike, torque: ArrayLike | None = None, point: ArrayLike | None = None
    ) -> None:
        """An external wrench on the pen (the operator's hand), frame 0: ``force`` (N) at ``point`` (m,
        default: the pen's centre of mass) plus ``torque`` (Nm). Stays applied until changed; zero to release.
        The wrist sensor measures it, as on the real arm."""
        f = np.asarray(force, dtype=np.float64)
        d = self.data
        fw = self._R_B0 @ f
        tw = np.zeros(3) if torque is None else self._R_B0 @ np.asarray(torque, dtype=np.float64)
        if point is not None:
            pw = self._p_B0 + self._R_B0 @ np.asarray(point, dtype=np.float64)
            rx, ry, rz = (pw - d.xipos[self._ids.pen_body]).tolist()
            fx, fy, fz = fw.tolist()
            tw += (ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)  # (p - com) x f, without np.cross
        d.xfrc_applied[self._ids.pen_body, :3] = fw
        d.xfrc_applied[self._ids.pen_body, 3:] = tw

    def tool_pose(self) -> FloatArray:
        """The tool site's true pose in frame 0 (4x4)."""
        d = self.data
        T = np.eye(4)
        T[:3, :3] = self._R_B0.T @ d.site_xmat[self._ids.tool_site].reshape(3, 3)
        T[:3, 3] = self._R_B0.T @ (d.site_xpos[self._ids.tool_site] - self._p_B0)
        return T

    def plate_tilt(self, t: float) -> tuple[float, float]:
        """The tilting plate's extra rotation about its vertical axis (rad) and its rate (rad/s) at ``t``."""
        pc = self.scene.plate
        if pc is None or pc.tilt_rate == 0.0:
            return 0.0, 0.0
        a = pc.tilt_rate * t
        if abs(a) >= pc.tilt_max:
            return math.copysign(pc.tilt_max, a), 0.0
        return a, pc.tilt_rate

    def plate_normal(self) -> FloatArray:
        """The plate's true normal in frame 0 (for evaluation)."""
        pc = self.scene.plate
        if pc is None:
            return np.array([0.0, 1.0, 0.0])
        a = self.plate_tilt(max(self.t, 0.0))[0]
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)], [0.0, math.sin(a), math.cos(a)]])
        return np.asarray(pc.rotation() @ Rx @ np.array([0.0, 1.0, 0.0]), dtype=np.float64)

    # --- internals ----------------------------------------------------------------------------------
    def _set_plate(self, t: float) -> None:
        if self._ids.drive_qpos >= 0:
            y, yd = self.plate_motion.state(t)
            self.data.qpos[self._ids.drive_qpos] = y
            self.data.qvel[self._ids.drive_qvel] = yd

    def _set_mode(self, mode: Mode) -> None:
        if mode is self._mode:
            return
        self._integral = np.zeros(6)
        self._q_dem = self.data.qpos[:6].copy()
        m = self.model
        g = self.gains
        gain = m.actuator_gainprm
        bias = m.actuator_biasprm
        bias[:6, :3] = 0.0
        if mode is Mode.TORQUE:
            gain[:6, 0] = 1.0
        elif mode is Mode.POSITION:
            gain[:6, 0] = g.position_kp
            bias[:6, 1] = -g.position_kp
            bias[:6, 2] = -g.position_kv
        elif mode is Mode.VELOCITY:
            gain[:6, 0] = g.velocity_kv
            bias[:6, 2] = -g.velocity_kv
        else:
            gain[:6, 0] = g.open_loop_kv
            bias[:6, 2] = -g.open_loop_kv
        m.actuator_biastype[:6] = 1 if mode is not Mode.TORQUE else 0
        self._mode = mode
        self._torque_compiled = mode is Mode.TORQUE and self.compiled
        self._loop.command = None  # (tick tests its next command again)
