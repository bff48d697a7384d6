"""``--view`` where there is a display: the command starts Rerun's native viewer and streams the run to it.

The display is a real X server (Xvfb) started by the test, the viewer draws with Mesa's software Vulkan
(lavapipe): the run's recording arrives in the viewer (its control API, ``rerun.Viewer``, reports the run's
timeline and entities) and the viewer's window on the X server's screen shows the arm down to the pen. Where the
viewer cannot open a window, ``--view`` streams to the web viewer instead and says why; ``--view native`` is an
error there."""

from __future__ import annotations

import contextlib
import glob
import os
import re
import shutil
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from itech_arm.cli.main import main
from itech_arm.run import recording
from itech_arm.run.rundir import read_csv

rr = pytest.importorskip("rerun")
XVFB, XWD = shutil.which("Xvfb"), shutil.which("xwd")
LAVAPIPE = glob.glob("/usr/share/vulkan/icd.d/lvp_icd*.json")
NATIVE = re.compile(r"live view: the native viewer \(pid (\d+), gRPC (rerun\+http://[0-9.:]+/proxy)\)")


def _no_display() -> str:
    """An X display number no server has taken (no socket in /tmp/.X11-unix)."""
    for n in range(190, 290):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return f":{n}"
    raise RuntimeError("no free X display number")  # pragma: no cover


@contextlib.contextmanager
def xvfb() -> Iterator[str]:
    """An X server (Xvfb, 1600x900, 24-bit) on a display number it picks itself: its ``DISPLAY``. Without the
    Composite extension: with it, Xvfb offers 32-bit (ARGB) visuals, the viewer asks for a transparent window, and
    the server composites what it draws there onto the screen as black."""
    assert XVFB is not None
    read, write = os.pipe()
    proc = subprocess.Popen(
        [XVFB, "-displayfd", str(write), "-screen", "0", "1600x900x24", "-nolisten", "tcp", "-extension", "Composite"],
        pass_fds=(write,),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    try:
        with os.fdopen(read) as f:
            number = f.readline().strip()  # written once the server accepts connections
        if not number:
            raise RuntimeError(f"Xvfb did not start (exit {proc.wait()})")
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def xwd_rgb(display: str) -> np.ndarray:
    """The X root window's pixels (``xwd -root``: the screen as the viewer's window left it), as RGB."""
    assert XWD is not None
    raw = subprocess.run([XWD, "-root", "-silent", "-display", display], capture_output=True, check=True).stdout
    head = np.frombuffer(raw[:100], dtype=">u4")
    size, width, height, order, bpp, line, ncolors = (int(head[i]) for i in (0, 4, 5, 7, 11, 12, 19))
    assert bpp == 32, f"xwd: {bpp} bits per pixel"
    pixels = np.frombuffer(raw, dtype=np.uint8, offset=size + 12 * ncolors, count=line * height)
    img = pixels.reshape(height, line)[:, : 4 * width].reshape(height, width, 4)
    return img[..., [2, 1, 0]] if order == 0 else img[..., [1, 2, 3]]  # LSBFirst: B G R x


def pen_pixels(img: np.ndarray) -> int:
    """Pixels of the pen's blue (its MJCF material, shaded) in the 3D view, the left 58% of the window between
    its top bar and its time panel (as in test_recording_web.py)."""
    h, w, _ = img.shape
    view = np.asarray(img[int(0.06 * h) : int(0.72 * h), int(0.01 * w) : int(0.58 * w)], dtype=np.int32)
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    return int(np.sum((b > 110) & (b - r > 70) & (b - g > 50)))


def _spawned(pid: int) -> subprocess.Popen[bytes]:
    """The native viewer the command started (it stays up after the command, as for a user)."""
    (proc,) = [p for p in recording._SPAWNED if p.pid == pid]
    return proc


@pytest.mark.skipif(XVFB is None or XWD is None, reason="no Xvfb or xwd (Debian packages xvfb, x11-apps)")
@pytest.mark.skipif(not LAVAPIPE, reason="no software Vulkan for the viewer (Debian package mesa-vulkan-drivers)")
def test_view_with_a_display_streams_to_the_native_viewer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with xvfb() as display:
        monkeypatch.setenv("DISPLAY", display)
        code = main(["impedance", "--duration", "2", "--out", str(out), "--view", "--no-rrd", "--json"])
        assert code in (0, 1)  # returned: the viewer stays up on its own
        err = capsys.readouterr().err
        found = NATIVE.search(err)
        assert found, err
        proc = _spawned(int(found.group(1)))
        try:
            assert proc.poll() is None
            viewer = rr.Viewer.connect(found.group(2))
            state = viewer.get_state()
            (run,) = state.recordings
            (timeline,) = run.timelines
            _, data = read_csv(out / "timeseries.csv")
            assert timeline.name == recording.TIMELINE
            assert (timeline.start, timeline.end) == (0, round(data[-1, 0] * 1e9))  # up to the run's last tick
            schema = viewer.get_recording_schema(run.store_id, paths_only=True)
            paths = {e.entity_path for e in schema.entities}
            for entity in ("/world/joints/joint6", "/signals/joints/q", "/truth/f_contact", "/world/tool/tip"):
                assert entity in paths, entity
            img, drawn, deadline = xwd_rgb(display), 0, time.monotonic() + 90.0
            while time.monotonic() < deadline:  # the window is drawn in software: a few frames
                img = xwd_rgb(display)
                drawn = pen_pixels(img)
                if drawn > 50:
                    break
                time.sleep(1.0)
            from PIL import Image

            Image.fromarray(np.ascontiguousarray(img)).save(tmp_path / "native_viewer.png")
            assert drawn > 50, f"no arm on the X screen (see {tmp_path / 'native_viewer.png'})"
        finally:
            if proc.poll() is None:  # it closes with its X server; stopped here if it has not yet
                proc.terminate()
            proc.wait(timeout=20)
            recording._SPAWNED.remove(proc)


@pytest.mark.parametrize("display", ["unset", "unreachable"])
def test_view_without_a_usable_display_serves_the_web_viewer(
    display: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if display == "unset":
        monkeypatch.delenv("DISPLAY", raising=False)
    else:  # an X display nobody serves: the native viewer, really started, cannot open its window
        monkeypatch.setenv("DISPLAY", _no_display())
    spawned = len(recording._SPAWNED)
    code = main(["impedance", "--duration", "2", "--out", str(tmp_path), "--view", "--no-rrd", "--json"])
    assert code in (0, 1)
    err = capsys.readouterr().err
    found = re.search(r"live view: (http://127\.0\.0\.1:\d+/\?url=rerun%2Bhttp://127\.0\.0\.1:\d+/proxy)\n", err)
    assert found, err
    with urllib.request.urlopen(found.group(1).split("?")[0], timeout=10) as page:  # the web viewer is served
        assert page.status == 200 and b"<html" in page.read(4096).lower()
    said = "the native viewer did not start (" in err and "streaming to the web viewer instead" in err
    assert said == (display == "unreachable"), err
    if display == "unreachable":
        assert "X server" in err  # the viewer's own last line: why
    assert len(recording._SPAWNED) == spawned  # no viewer left behind


def test_view_native_without_a_display_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("DISPLAY", _no_display())
    code = main(["impedance", "--duration", "2", "--out", str(tmp_path), "--view", "native"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert err[0].startswith("itech-arm: error: the native viewer did not start (") and "X server" in err[0]
    assert not (tmp_path / "timeseries.csv").exists()  # stopped before the run
