"""Rerun's web viewer draws a run's recording in headless Chromium (software WebGL, no GPU): the screenshot of
its 3D view shows the arm posed through its whole joint chain (the pen at its end, blue, is drawn)."""

from __future__ import annotations

import contextlib
import functools
import http.server
import os
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from itech_arm.arm import Arm
from itech_arm.run import recording
from itech_arm.run.rundir import write_csv
from itech_arm.sim.scene import SceneConfig

pytest.importorskip("rerun")
sync_api = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium (Debian package chromium)")
ARM = Arm.default()


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Files(http.server.SimpleHTTPRequestHandler):
    """Static files with the CORS header the web viewer (another port) needs to fetch them."""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args: object) -> None:
        pass


@contextlib.contextmanager
def served(directory: Path) -> Iterator[str]:
    """``directory`` over HTTP on a loopback port: its base URL."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", _port()), functools.partial(_Files, directory=directory))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def web_viewer() -> Iterator[str]:
    """Rerun's web viewer (the SDK's own ``rerun --web-viewer``) on loopback ports: its address."""
    web, grpc = _port(), _port()
    cmd = [recording._rerun_cli(), "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web)]
    proc = subprocess.Popen(
        [*cmd, "--port", str(grpc), "--renderer", "webgl"],
        env={**os.environ, "RUST_LOG": "warn", "BROWSER": "true"},  # serve only, open no browser
        stdin=subprocess.DEVNULL,
    )
    try:
        for _ in range(300):
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", web)) == 0:
                    break
            time.sleep(0.1)
        yield f"http://127.0.0.1:{web}"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def pen_pixels(png: bytes) -> int:
    """Pixels of the pen's blue (its MJCF material, shaded) in the 3D view: from 15% to 58% of the page's width
    (clear of the side panels, whose selection is blue too, and of the plots, whose series colours vary),
    between the top bar and the time panel."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)
    h, w, _ = img.shape
    view = img[int(0.06 * h) : int(0.72 * h), int(0.15 * w) : int(0.58 * w)]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    return int(np.sum((b > 110) & (b - r > 70) & (b - g > 50)))


def test_the_web_viewer_draws_the_arm(tmp_path: Path) -> None:
    n = 300  # 0.3 s of the arm at home: a small file the software renderer loads quickly
    t = np.arange(n) * 1e-3
    q = np.tile(ARM.home, (n, 1))
    p = ARM.fk_batch(q)[:, :3, 3]
    cols = ["t", *[f"q{i}" for i in range(1, 7)], "x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz", "plate_y"]
    wrench = np.zeros((n, 6))
    write_csv(tmp_path / "timeseries.csv", cols, np.column_stack([t, q, p, wrench, np.zeros(n)]))
    rrd = recording.write_recording(tmp_path, recording.Scene(ARM, SceneConfig()))
    with served(tmp_path) as files, web_viewer() as viewer, sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
        )
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(f"{viewer}/?url={files}/{rrd.name}&renderer=webgl")
            shot, found = b"", 0
            deadline = time.monotonic() + 240.0  # the wasm viewer compiles and draws in software here
            while time.monotonic() < deadline:
                page.wait_for_timeout(3000)
                shot = page.screenshot(timeout=120_000)
                found = pen_pixels(shot)
                if found > 50:
                    break
            (tmp_path / "web_viewer.png").write_bytes(shot)
        finally:
            browser.close()
    assert found > 50, f"no arm drawn (see {tmp_path / 'web_viewer.png'})"
