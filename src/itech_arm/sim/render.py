"""Offscreen rendering of the scene (MuJoCo's Renderer through OSMesa or EGL; no display needed): PNG frames,
an MP4 of a run (the ffmpeg binary of imageio-ffmpeg), and the interactive viewer where a display exists.

Set ``MUJOCO_GL=osmesa`` (the set-up installs Debian's libosmesa6) or ``egl`` before importing mujoco.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from itech_arm.files import atomic_open

FloatArray = NDArray[np.float64]
ImageArray = NDArray[np.uint8]


def _add_trace(scene: mujoco.MjvScene, points_world: FloatArray, rgba: Sequence[float], radius: float) -> None:
    for p in points_world:
        if scene.ngeom >= scene.maxgeom:
            break
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([radius, 0.0, 0.0]),
            np.asarray(p, dtype=np.float64),
            np.eye(3).ravel(),
            np.asarray(rgba, dtype=np.float32),
        )
        scene.ngeom += 1


class FrameRenderer:
    """Renders frames of a model; optional traces (points in the world frame) are drawn as small spheres."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, max_trace: int = 3000) -> None:
        self.model = model
        self.renderer = mujoco.Renderer(model, height, width, max_geom=10000 + max_trace)

    def render(
        self,
        data: mujoco.MjData,
        camera: str = "overview",
        traces: Sequence[tuple[FloatArray, Sequence[float]]] = (),
        radius: float = 0.0012,
    ) -> ImageArray:
        """One RGB frame ``(height, width, 3)``."""
        self.renderer.update_scene(data, camera=camera)
        for pts, rgba in traces:
            _add_trace(self.renderer.scene, pts, rgba, radius)
        return np.asarray(self.renderer.render(), dtype=np.uint8)

    def close(self) -> None:
        """Free the OpenGL context (do this before the interpreter exits)."""
        self.renderer.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def save_png(path: str | Path, image: ImageArray) -> Path:
    """Write an RGB image as PNG, atomically."""
    from PIL import Image

    with atomic_open(path, "wb") as f:
        Image.fromarray(image).save(f, format="PNG")
    return Path(path)


def write_mp4(path: str | Path, frames: Sequence[ImageArray], fps: float) -> Path:
    """Encode RGB frames as an H.264 MP4 with imageio-ffmpeg's ffmpeg binary, written to a temporary name
    and renamed when complete."""
    import imageio_ffmpeg

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp.mp4")
    h, w = frames[0].shape[:2]
    cmd = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w}x{h}",
        "-r",
        f"{fps:g}",
        "-i",
        "-",
        "-an",
        "-vcodec",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-vf",
        "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        str(tmp),
    ]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    assert proc.stdin is not None
    try:
        for f in frames:
            proc.stdin.write(np.ascontiguousarray(f).tobytes())
    finally:
        proc.stdin.close()
        rc = proc.wait()
    if rc != 0:
        tmp.unlink(missing_ok=True)
        raise OSError(f"ffmpeg failed with exit code {rc} writing {p}")
    os.replace(tmp, p)
    return p


def view(model: mujoco.MjModel, data: mujoco.MjData) -> None:  # pragma: no cover - needs a display
    """The interactive MuJoCo viewer (needs a display)."""
    import mujoco.viewer

    mujoco.viewer.launch(model, data)
