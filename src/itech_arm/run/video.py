"""Pictures of runs: PNG frames and an MP4 rendered offscreen from a run's log, and a still of the arm
writing with the pen's trace."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.run.loop import Log

FloatArray = NDArray[np.float64]


def _model(arm: Arm, scene: Any) -> tuple[Any, Any]:
    import mujoco

    from itech_arm.sim.scene import build_mjcf

    m = mujoco.MjModel.from_xml_string(build_mjcf(arm.description, scene))
    return m, mujoco.MjData(m)


def _pose(model: Any, data: Any, q: FloatArray, plate_y: float) -> None:
    import mujoco

    data.qpos[:6] = q
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "plate_drive")
    if jid >= 0:
        data.qpos[model.jnt_qposadr[jid]] = plate_y
    mujoco.mj_forward(model, data)  # kinematics and the camera and light poses the renderer needs


def render_video(
    arm: Arm,
    scene: Any,
    log: Log,
    out: str | Path,
    *,
    fps: float = 30.0,
    camera: str = "overview",
    size: tuple[int, int] = (640, 480),
    frames_dir: bool = False,
    trace: FloatArray | None = None,
) -> dict[str, Any]:
    """Render the logged run at ``fps`` into ``out/run.mp4`` (and PNG frames in ``out/frames`` if asked).

    ``trace`` (N, 3): tool positions in frame 0, drawn up to the current time (the pen's ink)."""
    from itech_arm.sim.render import FrameRenderer, save_png, write_mp4

    o = Path(out)
    m, d = _model(arm, scene)
    n = log.n
    if n == 0:
        raise ValueError("nothing to render: the run logged no ticks")
    dt = float(log.t[1] - log.t[0]) if n > 1 else 1.0
    every = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, n, every)
    R, p0 = arm.description.mounting.rotation, np.asarray(arm.description.mounting.position)
    world_trace = None if trace is None else (p0 + trace @ R.T)
    frames = []
    files: list[str] = []
    with FrameRenderer(m, *size) as r:
        for k, i in enumerate(idx):
            _pose(m, d, log.q[i], float(log.plate_y[i]))
            traces = []
            if world_trace is not None:
                traces.append((world_trace[: i + 1 : 5], (0.05, 0.1, 0.7, 1.0)))
            img = r.render(d, camera=camera, traces=traces)
            frames.append(img)
            if frames_dir:
                files.append(str(save_png(o / "frames" / f"frame_{k:05d}.png", img)))
    mp4 = write_mp4(o / "run.mp4", frames, fps=1.0 / (every * dt))
    return {"video": str(mp4), "frames": len(frames), "frame_files": files[:3] + (["..."] if len(files) > 3 else [])}


def render_still(
    arm: Arm,
    scene: Any,
    q: FloatArray,
    out: str | Path,
    *,
    plate_y: float = 0.0,
    trace: FloatArray | None = None,
    camera: str = "overview",
    size: tuple[int, int] = (800, 600),
) -> Path:
    """One PNG of the arm at ``q``, with an optional ink ``trace`` (N, 3) in frame 0."""
    from itech_arm.sim.render import FrameRenderer, save_png

    m, d = _model(arm, scene)
    _pose(m, d, q, plate_y)
    R, p0 = arm.description.mounting.rotation, np.asarray(arm.description.mounting.position)
    traces = [] if trace is None else [(p0 + trace @ R.T, (0.0, 0.05, 0.55, 1.0))]
    with FrameRenderer(m, *size, max_trace=0 if trace is None else len(trace)) as r:
        img = r.render(d, camera=camera, traces=traces, radius=0.0016)
    return save_png(out, img)


def export_mjcf(arm: Arm, out: str | Path | None, plate: bool = True) -> str:
    """The scene's MJCF text; written atomically to ``out`` when given."""
    from itech_arm.files import write_text
    from itech_arm.sim.scene import SceneConfig, build_mjcf

    text = build_mjcf(arm.description, SceneConfig() if plate else SceneConfig(plate=None))
    if out is not None:
        write_text(out, text)
    return text
