"""Rerun recordings of runs (``run.rrd``) and the live view of a run (``--view``).

A finished run directory's ``timeseries.csv`` becomes one Rerun recording, ``run.rrd`` beside it, on one
timeline, ``sim_time`` (the simulated time of each logged tick, s):

* ``world/...``: the MuJoCo scene's geometry (every geom of every link, the pen, the plate), loaded from the
  scene's MJCF by Rerun's own MJCF loader and posed at every tick: the joints' transforms from the encoders
  (``world/joints/joint1..6``), the plate's from the simulator's truth (``world/truth/plate_drive``);
  the tool path and its reference (``world/tool/path``, ``world/tool/reference``, frame 0), the pen tip
  (``world/tool/tip``), the wrist sensor's force and torque as arrows at the pen (``world/sensed/wrench/*``:
  what the controller saw), the true contact force as an arrow along the true plate normal
  (``world/truth/contact_force``) and the controller's estimate of the surface (``world/controller/surface``);
* ``signals/...``: every column the controller saw, sent or aimed at as time series (joint families as one
  entity with six series: ``signals/joints/q``, ``signals/joints/tau``, ...); ``truth/...``: the simulator's
  truth (``truth/f_contact``, ``truth/plate_y`` and the run's columns documented as true).

Everything is sent in column batches (``send_columns``): a few calls per entity for the whole run, whatever its
length. Arrow scale: 1 N is 1 cm (:data:`FORCE_SCALE`), 1 Nm is 10 cm (:data:`TORQUE_SCALE`).

Run directories get their recording when they are finished (:func:`finished`, called by
:func:`itech_arm.run.rundir.write_json` for ``metrics.json``), from the scene of the last run of the loop in
this thread (:func:`note_run`). The command line's ``--no-rrd`` and ``--view`` set :func:`session`. Within a
session the recordings are written by a process of their own, started with the session: it imports Rerun (seconds)
while the run goes, and writes each finished directory's recording while the command carries on; the session
ends once every recording is written. Outside a session they are written in the calling process.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.files import atomic_path

FloatArray = NDArray[np.float64]

TIMELINE = "sim_time"
APPLICATION = "itech-arm"
RRD = "run.rrd"
FORCE_SCALE = 0.01  # m per N of the force arrows
TORQUE_SCALE = 0.1  # m per Nm of the torque arrows
TRUTH_COLUMNS = ("f_contact", "plate_y")  # the standard columns that are simulator truth
_TRUE_WORDS = re.compile(r"\b(true|truth|simulator)\b", re.IGNORECASE)
# the families of six (joint) columns, by base name, and their entity
_FAMILIES = {"q": "joints/q", "qd": "joints/qd", "tau": "joints/tau", "q_ref": "joints/q_ref"}
_TRIPLES = {
    ("x", "y", "z"): "tool/position",
    ("x_ref", "y_ref", "z_ref"): "tool/reference",
    ("fx", "fy", "fz"): "wrench/force",
    ("tx", "ty", "tz"): "wrench/torque",
}


# --- what a run is recorded with ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Scene:
    """What poses the geometry: the arm, the MuJoCo scene's configuration (``SceneConfig``; None: the default
    scene, its plate included) and the plate's tilt about its vertical axis at time ``t`` (rad; None: fixed)."""

    arm: Arm
    config: Any = None
    tilt: Callable[[float], float] | None = None

    @staticmethod
    def of_robot(robot: Any) -> Scene:
        """The scene of a backend: a simulator's own (through wrappers such as the bus model), else the arm's
        default scene (the plate where the simulator would put it)."""
        inner = robot
        for _ in range(8):
            if hasattr(inner, "scene") and hasattr(inner, "arm"):
                plate_tilt = getattr(inner, "plate_tilt", None)
                tilt = None
                pc = getattr(inner.scene, "plate", None)
                if plate_tilt is not None and pc is not None and getattr(pc, "tilt_rate", 0.0) != 0.0:
                    tilt = _first(plate_tilt)
                return Scene(inner.arm, inner.scene, tilt)
            nxt = getattr(inner, "inner", None) or getattr(inner, "robot", None)
            if nxt is None:
                break
            inner = nxt
        arm = getattr(robot, "arm", None)
        return Scene(arm if isinstance(arm, Arm) else Arm.default())


def _first(f: Callable[[float], tuple[float, float]]) -> Callable[[float], float]:
    return lambda t: float(f(t)[0])


@dataclasses.dataclass
class _State:
    """The process's recording settings (:func:`session`; recordings are on unless ``$ITECH_ARM_RRD`` is ``0``)
    and, per thread, the last run's scene."""

    rrd: bool = dataclasses.field(default_factory=lambda: _allowed())
    view: _Viewer | None = None
    background: _Background | None = None
    local: threading.local = dataclasses.field(default_factory=threading.local)


def _allowed() -> bool:
    """Recordings are on unless ``$ITECH_ARM_RRD`` is ``0`` (for the whole process, sessions included)."""
    return os.environ.get("ITECH_ARM_RRD", "1") != "0"


_STATE = _State()


@contextlib.contextmanager
def session(rrd: bool = True, view: str | None = None, background: bool | None = None) -> Iterator[str | None]:
    """Within the block, finished run directories get ``run.rrd`` unless ``rrd`` is False (or
    ``$ITECH_ARM_RRD`` is ``0``), and with ``view`` every run of the loop streams live to a viewer: ``"auto"``
    (the native viewer where there is a display, else Rerun's web viewer on a loopback port; the web viewer too,
    with a warning that says why, where the native viewer cannot open its window), ``"web"``,
    ``"native"``, or the gRPC address of a running viewer (``rerun+http://127.0.0.1:9876/proxy``). Yields the
    address to open (None without a view).

    With ``background`` (None: ``$ITECH_ARM_RRD_PROCESS`` 1 or 0, else where a core is free, :func:`core_free`)
    the recordings are written by a process
    of the session's own (:class:`_Background`), started here so that its import of Rerun (seconds) runs on
    that core beside the run; leaving the block waits until every recording is written (each atomically), so
    run directories are complete when the session ends, as without it. Without a free core that process would
    only take the run's CPU time (it imports what this process already has): the recordings are then written
    here, when each run directory is finished."""
    old = _STATE.rrd, _STATE.view, _STATE.background
    rrd = rrd and _allowed()
    viewer = _Viewer.start(view) if view else None
    if background is None:  # $ITECH_ARM_RRD_PROCESS: 1 always, 0 never, unset where a core is free
        chosen = os.environ.get("ITECH_ARM_RRD_PROCESS", "")
        background = chosen != "0" if chosen in ("0", "1") else core_free()
    writer = _Background.start() if rrd and background else None
    _STATE.rrd, _STATE.view, _STATE.background = rrd, viewer, writer
    try:
        yield viewer.address if viewer is not None else None
    finally:
        _STATE.rrd, _STATE.view, _STATE.background = old
        try:
            if writer is not None:
                writer.close()
        finally:
            if viewer is not None:
                viewer.close()


def core_free() -> bool:
    """Whether this machine has capacity to spare for the recording process: the 1-minute load average is below
    the cores this process may use. (Until stop 23: at most the cores less one. But the average trails the
    machine by a minute, and at a load of 1.0-1.2 on 2 cores `sim track` paid +0.04 s (1%) with the process
    against +0.95 s (28%) in-process, Rerun's import most of it; at loads of 1.3-7.9 both ways cost the same.)"""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - no affinity outside Linux
        cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:  # pragma: no cover - no load average
        return cores > 1
    return load < cores


def note_run(robot: Any, controller: Any, dt: float, label: str) -> _Live | None:
    """Called by the control loop when a run starts: remembers the run's scene for the run directory's
    recording and, with a live view, returns the stream the loop feeds each tick (None otherwise)."""
    _STATE.local.robot = robot
    viewer = _STATE.view
    if viewer is None:
        return None
    return _Live(viewer, Scene.of_robot(robot), robot, controller, dt, label)


def last_scene() -> Scene | None:
    """The scene of the last run of the loop in this thread (None if none ran)."""
    robot = getattr(_STATE.local, "robot", None)
    return Scene.of_robot(robot) if robot is not None else None


def enabled() -> bool:
    """Whether a run directory finished now, in this thread, gets its recording: the session's setting
    (:func:`session`, ``$ITECH_ARM_RRD``), or within :func:`recordings` the setting it was given."""
    chosen: bool | None = getattr(_STATE.local, "rrd", None)
    return _STATE.rrd if chosen is None else chosen


@contextlib.contextmanager
def recordings(on: bool) -> Iterator[None]:
    """Within the block, in this thread, run directories get their recording only if ``on``. How a study's
    setting (its command's ``--no-rrd`` and its own ``$ITECH_ARM_RRD``) reaches the process that runs a case, a
    worker of this machine or of a cluster (:mod:`itech_arm.run.cases`), whatever that process's own session and
    environment (a forkserver's workers carry the environment the server started with, not the study's)."""
    old = getattr(_STATE.local, "rrd", None)
    _STATE.local.rrd = on
    try:
        yield
    finally:
        _STATE.local.rrd = old


def finished(run_dir: str | Path, record: Any = None) -> Path | None:
    """The run directory hook: a directory whose ``timeseries.csv`` is written gets ``run.rrd`` (unless the
    session turned recordings off, :func:`enabled`); the demo's directory gets one recording of its stages.
    Returns the path written (None: nothing to record)."""
    if not enabled():
        return None
    d = Path(run_dir)
    command = record.get("run", {}).get("command") if isinstance(record, dict) else None
    if (d / "timeseries.csv").is_file():
        kind, scene = "run", last_scene()
    elif command == "demo":
        kind, scene = "demo", None
    else:
        return None
    background = _STATE.background
    if background is not None and background.submit(kind, d, scene):
        return d / RRD  # written by the session's recording process before the session ends
    try:
        return _write(kind, d, scene, record)
    except (ValueError, OSError, RuntimeError) as exc:  # the run's own files are written: say so, carry on
        warnings.warn(f"{d / RRD} not written: {exc}", RuntimeWarning, stacklevel=2)
    return None


def _write(kind: str, d: Path, scene: Scene | None, record: Any = None, geometry: Geometry | None = None) -> Path:
    """One run directory's recording (``kind`` ``"run"``), or the demo's file of its stages (``"demo"``)."""
    if kind == "demo":
        return write_demo_recording(d)
    return write_recording(d, scene, record=record, geometry=geometry)


class _Background:
    """The session's recording process: ``python -c`` of :func:`_serve`, fed the finished run directories
    (with the scene each run's loop drove) on its standard input; it writes their recordings in order and
    answers one line each on its standard output, which a thread here reads as they come. It ignores Ctrl-C
    (the session, which waits for it, decides) and removes its temporary file when terminated."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdin is not None and proc.stdout is not None
        self.proc, self.jobs, self.answers = proc, proc.stdin, proc.stdout
        self.pid = os.getpid()
        self.lock = threading.Lock()
        self.sent: list[Path] = []
        self.answered: list[str] = []
        self.reader = threading.Thread(target=self._read, name="itech-arm-recordings", daemon=True)
        self.reader.start()

    @staticmethod
    def start() -> _Background | None:
        """The process, started now (None if it cannot be: the recordings are then written in this one)."""
        try:
            proc = subprocess.Popen(
                [sys.executable, "-c", "from itech_arm.run.recording import _serve; _serve()"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env={**_quiet_env(), "MUJOCO_GL": "disable"},  # it compiles models, never renders
            )
        except OSError:  # pragma: no cover - no interpreter to start
            return None
        return _Background(proc)

    def _read(self) -> None:
        for line in self.answers:
            self.answered.append(line.decode("utf-8", "replace").rstrip("\n"))

    def submit(self, kind: str, d: Path, scene: Scene | None) -> bool:
        """Hand a finished run directory to the process; False where this process must write it itself: a
        scene that does not travel (a tilting plate's tilt is a function of the run's robot), another process
        (one forked from the session's), or a recording process that has ended."""
        if os.getpid() != self.pid or self.proc.poll() is not None:
            return False
        if scene is not None and scene.tilt is not None:
            return False
        described = None
        if scene is not None:  # the geometry made here where the simulator is loaded (a run's own scene)
            simulated = scene.config is not None or "itech_arm.sim.scene" in sys.modules
            described = scene.arm.description, Geometry.of(scene) if simulated else None
        try:
            payload = pickle.dumps((kind, str(d.resolve()), described))
        except (pickle.PicklingError, TypeError, AttributeError):
            return False
        with self.lock:
            try:
                self.jobs.write(len(payload).to_bytes(8, "little") + payload)
                self.jobs.flush()
            except OSError:
                return False
            self.sent.append(d)
        return True

    def close(self) -> None:
        """Wait until every recording handed over is written (the process ends when its input does); a
        warning for each that could not be. Interrupted while waiting (a second Ctrl-C), the process is
        stopped: what it had written stays, the recording it was writing is not left half-written. Handed
        nothing (a command that stopped before its run finished), it is stopped at once, not waited for."""
        try:
            if not self.sent:
                self.proc.terminate()
            with contextlib.suppress(OSError):
                self.jobs.close()
            code = self.proc.wait()
            self.reader.join()
        except BaseException:
            self.proc.terminate()
            self.proc.wait()
            raise
        finally:
            self.answers.close()
        for k, d in enumerate(self.sent):
            answer = self.answered[k] if k < len(self.answered) else None
            if answer is None:
                problem = f"the recording process ended (exit code {code}) before writing it"
            elif answer.startswith("error\t"):
                problem = answer.partition("\t")[2]
            else:
                continue
            warnings.warn(f"{d / RRD} not written: {problem}", RuntimeWarning, stacklevel=3)

    def forget(self) -> None:
        """In a process forked from the session's: close its copies of the pipes (the recording process sees
        the end of its input when the session's own copy closes, not when every fork has exited)."""
        for f in (self.jobs, self.answers):
            with contextlib.suppress(OSError, ValueError):
                os.close(f.fileno())


def _forked() -> None:
    background, _STATE.background = _STATE.background, None
    if background is not None:
        background.forget()


os.register_at_fork(after_in_child=_forked)


def _serve() -> None:
    """The body of :class:`_Background`'s process: Rerun, MuJoCo and the scene builder imported at once (the
    seconds this process exists to spend beside the run), then each run directory it is sent recorded, in
    order, one answer line each (``ok`` or ``error`` and the message), until its input ends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the session decides
    signal.signal(signal.SIGTERM, _terminated)
    answers = os.fdopen(os.dup(1), "w", buffering=1, encoding="utf-8")
    os.dup2(2, 1)  # anything else printed goes to stderr, not into the answers
    failed: str | None = None
    try:
        import mujoco  # noqa: F401  (without its renderers: MUJOCO_GL=disable, see _Background.start)
        import rerun  # noqa: F401
        from pyarrow import csv  # noqa: F401
    except ImportError as exc:  # each run directory is answered with it
        failed = str(exc)
    if failed is None:
        _warm_up()
    jobs = sys.stdin.buffer
    while len(head := jobs.read(8)) == 8:
        kind, d, described = pickle.loads(jobs.read(int.from_bytes(head, "little")))
        try:
            if failed is not None:
                raise RuntimeError(failed)
            scene, geometry = (None, None) if described is None else (Scene(Arm(described[0])), described[1])
            _write(kind, Path(d), scene, geometry=geometry)
            answers.write("ok\n")
        except Exception as exc:  # the next run directory may still be written
            answers.write("error\t" + (" ".join(str(exc).split()) or type(exc).__name__) + "\n")
    answers.close()
    os._exit(0)  # every recording is flushed, closed and renamed: skip the interpreter's shutdown (Rerun's: 0.4 s)


def _warm_up() -> None:
    """A recording of two ticks of the default scene, written and thrown away: what the first recording of a
    process pays besides the imports (pandas, which pyarrow imports at its first conversion of a numpy array;
    Rerun's MJCF loader and file sink, MuJoCo's compiler), paid while the run still goes."""
    from itech_arm.run.rundir import write_csv

    with tempfile.TemporaryDirectory(prefix="itech-arm-warm-up.") as tmp:
        cols = ["t", "q1", "x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz", "f_contact", "surface_estimate"]
        data = np.zeros((2, len(cols)))
        data[1, 0] = 0.001
        write_csv(Path(tmp) / "timeseries.csv", cols, data)
        plate = Plate((0.0, 0.4, 0.0), np.eye(3), (0.2, 0.2))
        with contextlib.suppress(Exception):  # a real run's recording says what fails
            write_recording(tmp, Scene(Arm.default()), geometry=Geometry(_WARM_UP_XML, plate))


_WARM_UP_XML = """<mujoco><worldbody><body name="link1"><joint name="joint1"/><geom size="0.01"/>
<site name="ft_sensor"/><site name="tool" pos="0 0 0.1"/></body></worldbody></mujoco>"""


def _terminated(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)  # unwinds through atomic_path, which removes its temporary file


# --- the scene in Rerun ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Plate:
    """The writing plate as the recording draws it: centre (m, frame 0), the plate frame's rotation in frame 0
    (columns x, normal, z) and half size (m, along x and z), with :class:`~itech_arm.sim.scene.PlateConfig`'s
    ``rotation()`` and ``normal()``, in plain data."""

    center: tuple[float, float, float]
    rotation_matrix: FloatArray
    half_size: tuple[float, float]

    def rotation(self) -> FloatArray:
        return self.rotation_matrix

    def normal(self) -> FloatArray:
        return np.asarray(self.rotation_matrix[:, 1], dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class Geometry:
    """What a recording takes from a scene: its MJCF and the plate (None: no plate), plain data that travels
    to the recording process without the simulator (whose import, numba's and MuJoCo's rendering with it,
    costs that process about a second)."""

    xml: str
    plate: Plate | None

    @staticmethod
    def of(scene: Scene) -> Geometry:
        """The geometry of ``scene`` (its ``SceneConfig``, or the default scene)."""
        from itech_arm.sim.scene import SceneConfig, build_mjcf

        config = scene.config if scene.config is not None else SceneConfig()
        pc = getattr(config, "plate", None)
        plate = None
        if pc is not None:
            plate = Plate(tuple(pc.center), np.asarray(pc.rotation(), dtype=np.float64), tuple(pc.half_size))
        return Geometry(build_mjcf(scene.arm.description, config), plate)


class _Posed:
    """The scene's MJCF (Rerun's loader for the geometry and frames) and its joints' parameters (MuJoCo's
    model, for the transforms at every tick)."""

    def __init__(self, scene: Scene, geometry: Geometry | None = None) -> None:
        import mujoco

        self.scene = scene
        geometry = geometry if geometry is not None else Geometry.of(scene)
        xml = geometry.xml
        self.model = m = mujoco.MjModel.from_xml_string(xml)
        self.xml = xml
        self.joints: list[tuple[str, str, str, int]] = []  # (joint, parent body, body, type) of moving bodies
        for j in range(m.njnt):
            b = int(m.jnt_bodyid[j])
            self.joints.append(
                (m.joint(j).name, m.body(int(m.body_parentid[b])).name, m.body(b).name, int(m.jnt_type[j]))
            )
        self.plate = geometry.plate
        site = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft_sensor"))
        tool = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool"))
        self.sensor_body = m.body(int(m.site_bodyid[site])).name
        self.sensor_rotation = _rotation_wxyz(m.site_quat[site])
        if int(m.site_bodyid[tool]) == int(m.site_bodyid[site]):
            self.tip_in_sensor_body = np.asarray(m.site_pos[tool], dtype=np.float64)
        else:  # pragma: no cover - the shipped scene has both sites on the pen
            self.tip_in_sensor_body = np.asarray(m.site_pos[site], dtype=np.float64)

    def eye(self, camera: str = "overview") -> tuple[FloatArray, FloatArray] | None:
        """The scene camera's position and a point 1 m ahead of it (world frame; None without the camera)."""
        import mujoco

        m = self.model
        c = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, camera))
        if c < 0 or int(m.cam_bodyid[c]) != 0:
            return None
        pos = np.asarray(m.cam_pos[c], dtype=np.float64)
        ahead = -_rotation_wxyz(m.cam_quat[c])[:, 2]  # a camera looks along its -z
        return pos, pos + ahead

    def log_static(self, rec: Any, prefix: str = "world") -> None:
        """The geometry and the static frames (Rerun's MJCF loader), frame 0's name for our own entities."""
        import rerun as rr

        with tempfile.TemporaryDirectory(prefix="itech-arm-scene.") as tmp:
            path = Path(tmp) / "scene.xml"
            path.write_text(self.xml, encoding="utf-8")
            tree = rr.mjcf.MjcfTree.from_file_path(path, entity_path_prefix=prefix)
            tree.log_to_recording(rec)
        rec.log(prefix, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def joint_transforms(self, values: dict[str, FloatArray]) -> list[tuple[str, str, str, FloatArray, FloatArray]]:
        """``(joint, parent frame, child frame, translation (N, 3), quaternion xyzw (N, 4))`` of each moving
        body in its parent, posed by the joint ``values`` (rad or m per tick) as MuJoCo poses it: the body's
        pose in its parent (``body_pos``, ``body_quat``), then the joint's motion about (along) its axis through
        its anchor, from the joint's ``qpos0``."""
        m = self.model
        out = []
        for j, (name, parent, child, jtype) in enumerate(self.joints):
            if name not in values or jtype not in (2, 3):  # ball and free joints do not occur in the scene
                continue
            v = np.asarray(values[name], dtype=np.float64) - float(m.qpos0[m.jnt_qposadr[j]])
            b = int(m.jnt_bodyid[j])
            p0 = np.asarray(m.body_pos[b], dtype=np.float64)
            q0 = _xyzw(m.body_quat[b])
            R0 = _rotation_wxyz(m.body_quat[b])
            axis = np.asarray(m.jnt_axis[j], dtype=np.float64)
            anchor = np.asarray(m.jnt_pos[j], dtype=np.float64)
            if jtype == 3:  # hinge: q0 * (axis, v), the anchor kept in place
                half = 0.5 * v
                qj = np.column_stack([np.sin(half)[:, None] * axis[None, :], np.cos(half)])
                local = anchor[None, :] - _rotate(qj, anchor)
                quat = _quat_mul(q0, qj)
            else:  # slide
                local = v[:, None] * axis[None, :]
                quat = np.broadcast_to(q0, (len(v), 4))
            out.append((name, parent, child, p0[None, :] + local @ R0.T, np.ascontiguousarray(quat)))
        return out


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton products of xyzw quaternions ``a`` (4,) and ``b`` (N, 4).

    >>> _quat_mul(np.array([0.0, 0.0, 0.0, 1.0]), np.array([[1.0, 0.0, 0.0, 0.0]]))
    array([[1., 0., 0., 0.]])
    """
    ax, ay, az, aw = a
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.column_stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _rotate(q: FloatArray, v: FloatArray) -> FloatArray:
    """The vector ``v`` (3,) rotated by each xyzw quaternion of ``q`` (N, 4)."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v[None, :])
    return np.asarray(v[None, :] + w * t + np.cross(u, t), dtype=np.float64)


def _xyzw(wxyz: Any) -> FloatArray:
    w, x, y, z = (float(c) for c in wxyz)
    return np.array([x, y, z, w])


def _rotation_wxyz(wxyz: Any) -> FloatArray:
    """The rotation matrix of a MuJoCo (w, x, y, z) quaternion."""
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(wxyz, dtype=np.float64))
    return R.reshape(3, 3)


def _quat_xyzw(R: FloatArray) -> FloatArray:
    """The (x, y, z, w) quaternion of a rotation matrix."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return _xyzw(q)


# --- a run's content, columns in, entities out --------------------------------------------------------------------
def _entity(column: str, truth: bool) -> str:
    return f"truth/{column}" if truth else f"signals/{column}"


def group_columns(columns: Sequence[str], truth: set[str]) -> list[tuple[str, list[str]]]:
    """The time-series entities of a table's columns: joint families and xyz triples as one entity each, the
    rest one entity per column; simulator truth under ``truth/``, the rest under ``signals/``.

    >>> group_columns(["t", "q1", "q2", "q3", "q4", "q5", "q6", "fx", "fy", "fz", "f_contact"], {"f_contact"})
    [('signals/joints/q', ['q1', 'q2', 'q3', 'q4', 'q5', 'q6']), ('signals/wrench/force', ['fx', 'fy', 'fz']), \
('truth/f_contact', ['f_contact'])]
    """
    have = set(columns)
    used: set[str] = {"t"}
    out: list[tuple[str, list[str]]] = []
    for c in columns:
        if c in used:
            continue
        m = re.fullmatch(r"(.+?)(\d)", c)
        if m is not None and m.group(2) == "1":
            fam = [f"{m.group(1)}{i}" for i in range(1, 7)]
            if all(f in have for f in fam):
                base = m.group(1)
                path = _FAMILIES.get(base, base)
                out.append((_entity(path, any(f in truth for f in fam)), fam))
                used.update(fam)
                continue
        triple = next((tr for tr in _TRIPLES if c == tr[0] and all(x in have for x in tr)), None)
        if triple is not None:
            out.append((_entity(_TRIPLES[triple], any(x in truth for x in triple)), list(triple)))
            used.update(triple)
            continue
        out.append((_entity(c, c in truth), [c]))
        used.add(c)
    return out


def truth_columns(columns: Sequence[str], described: dict[str, str] | None = None) -> set[str]:
    """The columns that are simulator truth: ``f_contact``, ``plate_y``, and the run's columns whose
    description (metrics.json ``columns``: a name, ``name1..6`` or ``name_*``) says true, truth or simulator.

    >>> sorted(truth_columns(["f_contact", "f_ref", "closing_speed"], {"closing_speed": "true normal speed"}))
    ['closing_speed', 'f_contact']
    """
    out = {c for c in columns if c in TRUTH_COLUMNS}
    for key, text in (described or {}).items():
        if not _TRUE_WORDS.search(str(text)):
            continue
        stem = re.sub(r"(1?\.\.\d|\*)$", "", key)
        for c in columns:
            if c == key or (stem != key and c.startswith(stem) and c != stem + "_"):
                out.add(c)
    return out


class _Writer:
    """Sends a run's columns into one recording stream; the static parts (frames, series names, colours,
    scales) once, the per-tick parts in column batches, as often as batches come (the live view sends many)."""

    def __init__(self, rec: Any, posed: _Posed, *, paths: bool = True) -> None:
        self.rec, self.posed, self.paths = rec, posed, paths
        self.static: set[str] = set()

    def _once(self, path: str, *parts: Any) -> None:
        if path not in self.static:
            self.rec.log(path, *parts, static=True)
            self.static.add(path)

    def signals(self, times: Any, groups: list[tuple[str, list[str]]], table: dict[str, FloatArray]) -> None:
        """Every column as time series (families as one entity of several series)."""
        import rerun as rr

        for path, cols in groups:
            self._once(path, rr.SeriesLines(names=cols))
            values = np.column_stack([table[c] for c in cols]) if len(cols) > 1 else table[cols[0]]
            self.rec.send_columns(path, [times], rr.Scalars.columns(scalars=values))

    def world(self, times: Any, table: dict[str, FloatArray]) -> None:
        """The posed scene, the tool path and tip, the arrows and the surface estimate."""
        import pyarrow as pa
        import rerun as rr

        rec, posed, t = self.rec, self.posed, table["t"]
        n = len(t)
        values = {f"joint{i}": table[f"q{i}"] for i in range(1, 7) if f"q{i}" in table}
        values["plate_drive"] = table.get("plate_y", np.zeros(n))
        tilt = posed.scene.tilt
        if tilt is not None:
            values["plate_tilt"] = np.array([tilt(float(x)) for x in t])
        for name, parent, child, trans, quat in posed.joint_transforms(values):
            path = f"world/{'joints' if name.startswith('joint') else 'truth'}/{name}"
            # the frames in every row, not static: without a time (another timeline) the scene keeps the
            # loader's reference pose instead of an identity between the two frames
            frames = pa.repeat(pa.scalar(parent), n), pa.repeat(pa.scalar(child), n)
            rec.send_columns(
                path,
                [times],
                rr.Transform3D.columns(
                    translation=trans, quaternion=quat, parent_frame=frames[0], child_frame=frames[1]
                ),
            )
        frame0 = rr.CoordinateFrame("frame0")
        pc = posed.plate
        if all(c in table for c in ("x", "y", "z")):
            p = np.column_stack([table["x"], table["y"], table["z"]])
            if self.paths:
                rec.log(
                    "world/tool/path", frame0, rr.LineStrips3D([p], radii=0.0008, colors=[[30, 80, 200]]), static=True
                )
                if all(c in table for c in ("x_ref", "y_ref", "z_ref")):
                    pr = np.column_stack([table["x_ref"], table["y_ref"], table["z_ref"]])
                    rec.log(
                        "world/tool/reference",
                        frame0,
                        rr.LineStrips3D([pr], radii=0.0006, colors=[[150, 150, 150]]),
                        static=True,
                    )
            self._once("world/tool/tip", frame0, rr.Points3D.from_fields(radii=0.003, colors=[[20, 20, 20]]))
            rec.send_columns("world/tool/tip", [times], rr.Points3D.columns(positions=p))
            if "f_contact" in table and pc is not None:
                normal = _normals(pc, t, tilt)
                self._once("world/truth/contact_force", frame0, rr.Arrows3D.from_fields(colors=[[220, 30, 30]]))
                vec = -normal * (table["f_contact"] * FORCE_SCALE)[:, None]  # the plate's push on the pen
                rec.send_columns("world/truth/contact_force", [times], rr.Arrows3D.columns(origins=p, vectors=vec))
        if "surface_estimate" in table and pc is not None:
            self._surface(times, t, pc, table["surface_estimate"], _normals(pc, t, tilt))
        if all(c in table for c in ("fx", "fy", "fz", "tx", "ty", "tz")):
            frame = rr.CoordinateFrame(posed.sensor_body)
            R = posed.sensor_rotation
            tip = np.broadcast_to(posed.tip_in_sensor_body, (n, 3))
            for name, cols, scale, color in (
                ("force", ("fx", "fy", "fz"), FORCE_SCALE, [200, 40, 160]),
                ("torque", ("tx", "ty", "tz"), TORQUE_SCALE, [140, 60, 200]),
            ):
                vec = np.column_stack([table[c] for c in cols]) @ R.T * scale
                path = f"world/sensed/wrench/{name}"
                self._once(path, frame, rr.Arrows3D.from_fields(colors=[color]))
                rec.send_columns(path, [times], rr.Arrows3D.columns(origins=tip, vectors=vec))

    def _surface(self, times: Any, t: FloatArray, pc: Any, s: FloatArray, normal: FloatArray) -> None:
        """The controller's surface estimate: a thin translucent box in the plate's plane, moved along the
        normal by the estimate."""
        import rerun as rr

        quat = _quat_xyzw(np.asarray(pc.rotation(), dtype=np.float64))
        hx, hz = pc.half_size
        self._once(
            "world/controller/surface",
            rr.CoordinateFrame("frame0"),
            rr.Boxes3D.from_fields(quaternions=[quat], colors=[[60, 200, 120, 90]]),
        )
        known = np.isfinite(s)  # no estimate yet (NaN): no box at those ticks
        if not known.any():
            return
        if not known.all():
            times = SimTime(t[known])
        centers = np.asarray(pc.center, dtype=np.float64)[None, :] + normal[known] * s[known, None]
        sizes = np.broadcast_to(np.array([hx, 0.0005, hz]), centers.shape)  # per tick: no box before an estimate
        self.rec.send_columns(
            "world/controller/surface", [times], rr.Boxes3D.columns(centers=centers, half_sizes=sizes)
        )


class SimTime:
    """The ``sim_time`` column of a batch (``t``, s) as Rerun's ``send_columns`` takes an index column (its
    ``TimeColumnLike``): the same nanosecond durations as ``rr.TimeColumn(TIMELINE, duration=t)``, built from
    the array's buffer, where Rerun's own conversion of a ``timedelta64`` array imports pandas (a second).

    >>> column = SimTime(np.array([0.0, 0.001, 2.5])).as_arrow_array()
    >>> str(column.type), np.frombuffer(column.buffers()[1], dtype=np.int64).tolist()
    ('duration[ns]', [0, 1000000, 2500000000])
    """

    def __init__(self, t: FloatArray) -> None:
        import pyarrow as pa

        nanos = np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)
        self.times = pa.Array.from_buffers(pa.duration("ns"), len(nanos), [None, pa.py_buffer(nanos)])

    def timeline_name(self) -> str:
        return TIMELINE

    def as_arrow_array(self) -> Any:
        return self.times


def _normals(pc: Any, t: FloatArray, tilt: Callable[[float], float] | None) -> FloatArray:
    """The true plate normal at each time (frame 0)."""
    n0 = np.asarray(pc.normal(), dtype=np.float64)
    if tilt is None:
        return np.broadcast_to(n0, (len(t), 3)).copy()
    R = np.asarray(pc.rotation(), dtype=np.float64)
    a = np.array([tilt(float(x)) for x in t])
    local = np.column_stack([np.zeros_like(a), np.cos(a), np.sin(a)])  # Rx(a) @ y
    return np.asarray(local @ R.T, dtype=np.float64)


def blueprint(entities: Sequence[str], eye: tuple[FloatArray, FloatArray] | None = None) -> Any:
    """The layout a recording opens with: the 3D scene (seen from ``eye``: position and target, world frame)
    beside the joints, the forces and the plate."""
    import rerun.blueprint as rrb

    have = set(entities)

    def series(name: str, paths: Sequence[str]) -> Any:
        chosen = [p for p in paths if p in have]
        return rrb.TimeSeriesView(name=name, origin="/", contents=chosen) if chosen else None

    views = [
        series("joints q, q_ref (rad)", ["signals/joints/q", "signals/joints/q_ref"]),
        series("joint commands", ["signals/joints/tau"]),
        series(
            "normal force (N)",
            ["signals/f_ref", "signals/f_measured", "signals/f_command", "truth/f_contact", "signals/f_learned"],
        ),
        series("wrist wrench (sensor frame)", ["signals/wrench/force", "signals/wrench/torque"]),
        series("plate (m): truth and estimate", ["truth/plate_y", "signals/surface_estimate"]),
    ]
    plots = [v for v in views if v is not None]
    controls = None
    if eye is not None:
        controls = rrb.EyeControls3D(position=eye[0].tolist(), look_target=eye[1].tolist(), eye_up=[0.0, 0.0, 1.0])
    space = rrb.Spatial3DView(name="arm", origin="/world", contents="/world/**", eye_controls=controls)
    right = rrb.Vertical(*plots) if plots else rrb.TimeSeriesView(origin="/signals")
    return rrb.Blueprint(
        rrb.Horizontal(space, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=True,
    )


def _stream(name: str, recording_id: str | None = None) -> Any:
    import rerun as rr

    rec = rr.RecordingStream(APPLICATION, recording_id=recording_id)
    rec.send_recording_name(name)
    return rec


# --- run directories ---------------------------------------------------------------------------------------------
def read_table(run_dir: str | Path) -> tuple[list[str], FloatArray, dict[str, str]]:
    """A run directory's ``timeseries.csv`` (columns, data; read with Arrow's CSV reader) and its columns'
    descriptions (``metrics.json`` ``columns``, where there is one)."""
    import json

    import pyarrow as pa
    from pyarrow import csv

    d = Path(run_dir)
    path = d / "timeseries.csv"
    with path.open(encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    table = csv.read_csv(path, convert_options=csv.ConvertOptions(column_types=dict.fromkeys(header, pa.float64())))
    cols = [str(c) for c in table.column_names]
    data = np.column_stack([_floats(table.column(i)) for i in range(len(cols))])
    described: dict[str, str] = {}
    mj = d / "metrics.json"
    if mj.is_file():
        with contextlib.suppress(ValueError, OSError, AttributeError):
            got = json.loads(mj.read_text(encoding="utf-8")).get("columns", {})
            if isinstance(got, dict):
                described = {str(k): str(v) for k, v in got.items()}
    return cols, data, described


def _floats(column: Any) -> FloatArray:
    """A float64 Arrow column as a numpy array, read from its buffers (Arrow's own ``to_numpy`` imports pandas,
    a second or more)."""
    parts = []
    for chunk in column.chunks:
        validity, values = chunk.buffers()[:2]
        part = np.frombuffer(values, dtype=np.float64, count=len(chunk), offset=8 * chunk.offset)
        if chunk.null_count:  # an empty cell: NaN, as Arrow's own conversion gives
            bits = np.unpackbits(np.frombuffer(validity, dtype=np.uint8), bitorder="little")
            part = np.where(bits[chunk.offset : chunk.offset + len(chunk)].astype(bool), part, np.nan)
        parts.append(part)
    return parts[0] if len(parts) == 1 else np.concatenate([np.zeros(0), *parts])


def log_run(
    rec: Any,
    scene: Scene,
    columns: Sequence[str],
    data: FloatArray,
    described: dict[str, str],
    geometry: Geometry | None = None,
) -> list[str]:
    """Log one run's table (``timeseries.csv``'s columns and rows) into ``rec``: the posed scene, the paths,
    arrows and surface, every column as a time series, and the layout it opens with. Returns the time-series
    entities."""

    if "t" not in columns:
        raise ValueError("a run's table needs its time column t")
    if len(data) == 0:
        raise ValueError("the run logged no ticks: nothing to record")
    table = {c: np.ascontiguousarray(data[:, i]) for i, c in enumerate(columns)}
    times = SimTime(table["t"])
    posed = _Posed(scene, geometry)
    groups = group_columns(list(columns), truth_columns(list(columns), described))
    rec.send_blueprint(blueprint([path for path, _ in groups], posed.eye()))  # first: a viewer loading the
    posed.log_static(rec)  # file shows the layout at once
    w = _Writer(rec, posed)
    w.world(times, table)
    w.signals(times, groups, table)
    return [path for path, _ in groups]


def write_recording(
    run_dir: str | Path,
    scene: Scene | None = None,
    *,
    out: str | Path | None = None,
    record: Any = None,
    geometry: Geometry | None = None,
) -> Path:
    """Write ``run.rrd`` (or ``out``) for the run directory ``run_dir`` from its ``timeseries.csv``, posed in
    ``scene`` (default: the arm's default scene), atomically (a temporary file renamed). ``record``: the
    run's metrics (their ``columns`` descriptions tell the truth columns); ``geometry``: the scene's, where it
    was made beforehand (default: made from ``scene``). Returns its path."""
    d = Path(run_dir)
    cols, data, described = read_table(d)
    if isinstance(record, dict) and isinstance(record.get("columns"), dict):
        described = {**described, **{str(k): str(v) for k, v in record["columns"].items()}}
    target = Path(out) if out is not None else d / RRD
    with atomic_path(target) as tmp:
        rec = _stream(d.resolve().name or "run")
        rec.save(tmp)
        try:
            log_run(rec, scene or Scene(Arm.default()), cols, data, described, geometry)
        finally:
            rec.flush()
            rec.disconnect()
    return target


DEMO_STAGES = ("teach", "learn", "learn_K0.1", "apply", "impedance")


def write_demo_recording(demo_dir: str | Path, stages: Sequence[str] | None = None) -> Path:
    """The demo's stages in one file, ``demo_dir/run.rrd``: every stage's ``run.rrd`` merged by Rerun's own
    ``rerun rrd merge`` into one file of several recordings (one per stage, named after it, each on its own
    ``sim_time``), written atomically. ``stages``: the stage directories (default: the demo's, in order)."""
    import subprocess

    d = Path(demo_dir)
    names = list(stages) if stages is not None else [n for n in DEMO_STAGES if (d / n / RRD).is_file()]
    parts = [d / n / RRD for n in names]
    if not parts or not all(p.is_file() for p in parts):
        raise ValueError(f"{d}: the stages {', '.join(names) or '(none)'} need their {RRD} to be merged")
    target = d / RRD
    with atomic_path(target) as tmp:
        done = subprocess.run(
            [_rerun_cli(), "rrd", "merge", *map(str, parts), "-o", str(tmp)],
            capture_output=True,
            text=True,
            check=False,
            env=_quiet_env(),
        )
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["no message"])[-1]
            raise OSError(f"rerun rrd merge failed ({done.returncode}): {last}")
    return target


def _rerun_cli() -> str:
    """The ``rerun`` executable of the installed SDK (its ``rerun_cli`` package), else the one on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.is_file():
            return str(exe)
    except ImportError:  # pragma: no cover - the SDK ships it
        pass
    found = shutil.which("rerun")
    if found is None:  # pragma: no cover
        raise FileNotFoundError("the rerun executable is not installed (pip install rerun-sdk)")
    return found


def _quiet_env() -> dict[str, str]:
    """The environment for Rerun's own processes: no log lines but warnings."""
    return {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}


# --- the live view -----------------------------------------------------------------------------------------------
class _Viewer:
    """Where live runs go: a viewer this command started (native, or the web viewer with a gRPC server in this
    process) or a running one's gRPC address."""

    def __init__(self, url: str, address: str, keep: Any = None) -> None:
        self.url, self.address, self._keep = url, address, keep

    @staticmethod
    def start(how: str) -> _Viewer:
        import rerun as rr

        if "://" in how:
            return _Viewer(how, how)
        if how not in ("auto", "web", "native"):
            raise ValueError(
                f"--view must be auto, web, native or a viewer's address rerun+http://HOST:PORT/proxy, got {how!r}"
            )
        display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        if how == "native" or (how == "auto" and display):
            try:
                pid, url = _spawn_native()
                return _Viewer(url, f"the native viewer (pid {pid}, gRPC {url})")
            except OSError as exc:
                if how == "native":
                    raise
                warnings.warn(f"{exc}: streaming to the web viewer instead", UserWarning, stacklevel=2)
        hub = rr.RecordingStream(APPLICATION, recording_id="itech-arm-live-hub")
        url = hub.serve_grpc(grpc_port=_free_port())
        web_port = _free_port()
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
        from urllib.parse import quote

        return _Viewer(url, f"http://127.0.0.1:{web_port}/?url={quote(url, safe=':/')}", keep=hub)

    def close(self) -> None:
        if self._keep is not None and sys.stdin.isatty() and sys.stdout.isatty():
            with contextlib.suppress(EOFError, KeyboardInterrupt):
                input(f"itech-arm: the run has ended; the viewer at {self.address} stays up until Enter ")
        self._keep = None


NATIVE_START_S = 30.0  # how long a native viewer may take to open its window (software rendering: seconds)
_SPAWNED: list[subprocess.Popen[bytes]] = []  # the native viewers started: they outlive the run, by design


def _spawn_native() -> tuple[int, str]:
    """Start the SDK's own native viewer (``rerun --port P``, in a session of its own, so that it stays open
    after the command and its Ctrl-C) and wait until its window is up: it listens on its gRPC port and its
    control API answers (``rerun.Viewer.get_state``), which it does only once its app is running. Returns its
    pid and gRPC address; raises OSError, with the viewer's last line, where it exits instead (no X server or
    Wayland compositor to reach, no graphics adapter it can draw with) or does not answer in
    :data:`NATIVE_START_S`."""
    import socket

    import rerun as rr

    port = _free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    with tempfile.TemporaryFile() as log:  # its output while it starts (why, if it stops); it keeps the file
        try:
            proc = subprocess.Popen(
                [
                    _rerun_cli(),
                    "--port",
                    str(port),
                    "--bind",
                    "127.0.0.1",
                    "--hide-welcome-screen",
                    "--expect-data-soon",
                ],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=log,
                env={**_quiet_env(), "RERUN_APP_ONLY": "true"},  # an app started by an SDK: no analytics prompt
                start_new_session=True,
            )
        except OSError as exc:
            raise OSError(f"the native viewer did not start: {exc}") from exc
        deadline = time.monotonic() + NATIVE_START_S
        while proc.poll() is None and time.monotonic() < deadline:
            with socket.socket() as s:
                listening = s.connect_ex(("127.0.0.1", port)) == 0
            if listening:
                try:
                    rr.Viewer.connect(url).get_state()
                except (ConnectionError, RuntimeError, TimeoutError):
                    pass  # still creating its window, or failing to: asked again
                else:
                    _SPAWNED.append(proc)
                    return proc.pid, url
            time.sleep(0.1)
        if proc.poll() is None:  # neither up nor gone: stopped, not left behind
            proc.kill()
            proc.wait()
            reason = f"no answer in {NATIVE_START_S:.0f} s"
        else:
            log.seek(0)
            lines = [ln.strip() for ln in log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
            reason = _ANSI.sub("", lines[-1]) if lines else f"exit code {proc.returncode}"
    raise OSError(f"the native viewer did not start ({reason})")


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Live:
    """One run streamed while it goes: the loop hands it each tick; the ticks gathered so far are sent in column
    batches, the same entities as the run's recording (the columns the loop knows: encoders, command, wrench,
    truth, the controller's diagnostics), by a thread of their own: the loop only copies the rows gathered and
    carries on, while the thread poses them and sends them (a send took 18 ms of Python and Rerun on average
    here, up to 164 ms under load: in the loop it stalled a paced run for that long). A batch is handed over
    every :attr:`PERIOD_S` of wall time at most, once the last one is sent, and never more often than keeps the
    sending within :attr:`SHARE` of the wall time (a send costs a few ms whatever its length; a free-running
    loop gets longer batches)."""

    PERIOD_S = 0.05
    SHARE = 0.1

    def __init__(self, viewer: _Viewer, scene: Scene, robot: Any, controller: Any, dt: float, label: str) -> None:
        self.rec = _stream(label)
        self.rec.connect_grpc(viewer.url)
        self.posed = _Posed(scene)
        self.posed.log_static(self.rec)
        self.arm = scene.arm
        self.truth = getattr(robot, "contact_force", None), getattr(robot, "plate_displacement", None)
        diag = getattr(controller, "diagnostics", None)
        names = diag.dtype.names if diag is not None and diag.dtype.names else ()
        self.diag = diag if names else None
        self.diag_fields = [
            n for n in names if diag is not None and diag.dtype[n].shape == () and n != "reference_index"
        ]
        self.cols = (
            ["t", *[f"q{i}" for i in range(1, 7)], *[f"qd{i}" for i in range(1, 7)], *[f"tau{i}" for i in range(1, 7)]]
            + ["fx", "fy", "fz", "tx", "ty", "tz"]
            + (["f_contact", "plate_y"] if self.truth[0] is not None else [])
        )
        self.size = 1024
        self.buf = np.zeros((self.size, len(self.cols)))
        self.diag_buf = np.zeros(self.size, dtype=self.diag.dtype) if self.diag is not None else None
        self.k = 0
        self.due = time.perf_counter() + self.PERIOD_S
        names_out = [("surface_estimate" if n == "surface" else n) for n in self.diag_fields]
        cols = [*self.cols, *names_out, "x", "y", "z"]
        self.groups = group_columns(cols, truth_columns(cols))
        self.writer = _Writer(self.rec, self.posed, paths=False)
        self.rec.send_blueprint(blueprint([p for p, _ in self.groups], self.posed.eye()))
        self.batches: list[tuple[FloatArray, Any] | None] = []  # handed to the sender (None: the end)
        self.ready = threading.Condition()
        self.sending = False  # a batch handed over and not yet sent
        self.spent = 0.0  # the last send's duration (s)
        self.failed: BaseException | None = None
        self.sender = threading.Thread(target=self._send_all, name=f"itech-arm-live-{label}", daemon=True)
        self.sender.start()

    def tick(self, s: Any, command: Any) -> None:
        """One tick's state and command (and now and then a batch sent)."""
        k = self.k
        if k == self.size:
            self.size *= 2
            self.buf = np.resize(self.buf, (self.size, len(self.cols)))
            if self.diag_buf is not None:
                self.diag_buf = np.resize(self.diag_buf, self.size)
        row = self.buf[k]
        row[0] = s.t
        row[1:7] = s.q
        row[7:13] = s.qd
        row[13:19] = command.value
        row[19:25] = s.wrench
        fc, py = self.truth
        if fc is not None:
            row[25] = fc()
            row[26] = py() if py is not None else 0.0
        if self.diag_buf is not None:
            self.diag_buf[k] = self.diag
        self.k = k + 1
        if time.perf_counter() >= self.due and not self.sending:
            self.hand_over()

    def hand_over(self, last: bool = False) -> None:
        """Copy the ticks gathered so far to the sender thread (and with ``last``, tell it to finish). Raises
        what a send raised, if one failed (``last``: once the sender is told to finish)."""
        if self.failed is not None and not last:
            raise self.failed
        k, self.k = self.k, 0
        batch = None
        if k > 0:
            batch = self.buf[:k].copy(), self.diag_buf[:k].copy() if self.diag_buf is not None else None
        with self.ready:
            if batch is not None:
                self.batches.append(batch)
                self.sending = True
            if last:
                self.batches.append(None)
            self.ready.notify()
        now = time.perf_counter()
        self.due = now + max(self.PERIOD_S, self.spent * (1.0 - self.SHARE) / self.SHARE)

    def _send_all(self) -> None:
        """The sender thread: each batch handed over, sent, until the end."""
        while True:
            with self.ready:
                while not self.batches:
                    self.ready.wait()
                batch = self.batches.pop(0)
            if batch is None:
                return
            t0 = time.perf_counter()
            try:
                self.send(*batch)
            except BaseException as exc:  # raised in the loop at its next hand-over, or at the end
                self.failed = exc
            self.spent = time.perf_counter() - t0
            with self.ready:
                self.sending = bool(self.batches)

    def send(self, data: FloatArray, diag: Any) -> None:
        """Send a batch of ticks (rows of :attr:`cols`, and the diagnostics' records) as column batches."""
        table = {c: np.ascontiguousarray(data[:, i]) for i, c in enumerate(self.cols)}
        if diag is not None:
            for name in self.diag_fields:
                out = "surface_estimate" if name == "surface" else name
                table[out] = np.asarray(diag[name], dtype=np.float64)
        P = self.arm.fk_batch(data[:, 1:7])[:, :3, 3]
        table["x"], table["y"], table["z"] = P[:, 0].copy(), P[:, 1].copy(), P[:, 2].copy()
        times = SimTime(table["t"])
        self.writer.world(times, table)
        self.writer.signals(times, self.groups, table)

    def end(self) -> None:
        """The last ticks, then the sender is waited for and the stream flushed and closed; raises what a send
        raised, if one failed."""
        try:
            self.hand_over(last=True)
            self.sender.join()
        finally:
            self.rec.flush()
            self.rec.disconnect()
        if self.failed is not None:
            raise self.failed


__all__ = [
    "FORCE_SCALE",
    "RRD",
    "TIMELINE",
    "TORQUE_SCALE",
    "Scene",
    "blueprint",
    "finished",
    "group_columns",
    "log_run",
    "note_run",
    "read_table",
    "session",
    "truth_columns",
    "write_demo_recording",
    "write_recording",
]
