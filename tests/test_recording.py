"""Rerun recordings of runs (run.rrd) read back with Rerun's own reader and its dataframe API (DataFusion), and
the live view streamed to a viewer endpoint the test starts (``rerun --save``: Rerun's own gRPC receiver)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from itech_arm.arm import Arm
from itech_arm.cli.main import main
from itech_arm.run import recording
from itech_arm.run.rundir import read_csv
from itech_arm.sim.scene import SceneConfig, build_mjcf
from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run

rr = pytest.importorskip("rerun")
pytest.importorskip("datafusion")
from rerun.chunk import RrdReader  # noqa: E402

ARM = Arm.default()
SHORT = CircleSetup(plate="sine", duration=2.5, plate_start=0.5, plate_stop=2.0)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An impedance run of 2.5 s on the moving plate: its directory, with run.rrd written when it finished."""
    out = tmp_path_factory.mktemp("impedance")
    with pytest.MonkeyPatch.context() as mp:  # (the test suite turns recordings off elsewhere: conftest.py)
        mp.setenv("ITECH_ARM_RRD", "1")
        with recording.session(rrd=True, background=True):  # by the session's recording process
            impedance_run(ARM, SHORT, out=out)
    return out


def frame(path: Path, index: str | None = recording.TIMELINE) -> Any:
    """The recording's table on its timeline (or its static part), through Rerun's dataframe API."""
    store = RrdReader(path).stream().collect()
    return store.reader(index=index).to_arrow_table()


def column(table: Any, entity: str, component: str = "Scalars:scalars") -> np.ndarray:
    """One component column of an entity as an (N, k) float array (None rows dropped)."""
    values = table.column(f"/{entity}:{component}").to_pylist()
    return np.array([v for v in values if v is not None], dtype=np.float64)


def test_every_column_of_timeseries_csv_is_a_time_series_of_the_recording(run_dir: Path) -> None:
    cols, data = read_csv(run_dir / "timeseries.csv")
    table = frame(run_dir / "run.rrd")
    t = np.asarray(table.column(recording.TIMELINE).cast("int64").to_numpy(), dtype=np.float64) * 1e-9
    assert t[0] == pytest.approx(data[0, 0], abs=1e-9) and t[-1] == pytest.approx(data[-1, 0], abs=1e-9)
    assert len(np.unique(t)) == len(data)  # one row per logged tick, none lost
    groups = recording.group_columns(cols, recording.truth_columns(cols))
    seen = {c for _, members in groups for c in members}
    assert seen == set(cols) - {"t"}
    for entity, members in groups:
        got = column(table, entity)
        want = data[:, [cols.index(c) for c in members]]
        assert got.shape == (len(data), len(members)), entity
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=entity)


def test_simulator_truth_is_kept_apart_from_what_the_controller_saw(run_dir: Path) -> None:
    table = frame(run_dir / "run.rrd")
    names = set(table.column_names)
    for truth in ("truth/f_contact", "truth/plate_y", "world/truth/contact_force", "world/truth/plate_drive"):
        assert any(n.startswith(f"/{truth}:") for n in names), truth
    assert not any(n.startswith(("/signals/f_contact:", "/signals/plate_y:")) for n in names)
    for seen in ("signals/joints/q", "signals/wrench/force", "world/sensed/wrench/force", "world/joints/joint1"):
        assert any(n.startswith(f"/{seen}:") for n in names), seen
    # the contact arrow is the true force along the true normal: its length is f_contact at the force scale
    cols, data = read_csv(run_dir / "timeseries.csv")
    vec = column(table, "world/truth/contact_force", "Arrows3D:vectors").reshape(-1, 3)
    f = data[:, cols.index("f_contact")]
    np.testing.assert_allclose(np.linalg.norm(vec, axis=1), f * recording.FORCE_SCALE, rtol=1e-5, atol=1e-9)


def test_the_geometry_is_every_geom_of_the_scene_posed_as_mujoco_poses_it(run_dir: Path) -> None:
    path = run_dir / "run.rrd"
    static = frame(path, None)
    m = mujoco.MjModel.from_xml_string(build_mjcf(ARM.description, SceneConfig()))
    geoms = {c.split(":")[0] for c in static.column_names if "/visual_geometries/" in c}
    for g in range(m.ngeom):
        body = m.body(int(m.geom_bodyid[g])).name
        assert f"/world/itech_arm/visual_geometries/{body}/{m.geom(g).name}" in geoms
    # compose the recorded joint transforms from frame0 to the pen's body and compare with mj_kinematics
    table = frame(path)
    cols, data = read_csv(run_dir / "timeseries.csv")
    tr = {i: column(table, f"world/joints/joint{i}", "Transform3D:translation").reshape(-1, 3) for i in range(1, 7)}
    qt = {i: column(table, f"world/joints/joint{i}", "Transform3D:quaternion").reshape(-1, 4) for i in range(1, 7)}
    d = mujoco.MjData(m)
    for k in (0, len(data) // 2, len(data) - 1):
        T = np.eye(4)
        for i in range(1, 7):
            R = np.zeros(9)
            x, y, z, w = qt[i][k]
            mujoco.mju_quat2Mat(R, np.array([w, x, y, z]))
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = R.reshape(3, 3), tr[i][k]
            T = T @ step
        d.qpos[:6] = data[k, [cols.index(f"q{i}") for i in range(1, 7)]]
        mujoco.mj_kinematics(m, d)
        f0, l6 = m.body("frame0").id, m.body("link6").id
        R0 = d.xmat[f0].reshape(3, 3)
        want_p = R0.T @ (d.xpos[l6] - d.xpos[f0])
        want_R = R0.T @ d.xmat[l6].reshape(3, 3)
        np.testing.assert_allclose(T[:3, 3], want_p, atol=2e-6)  # float32 in the recording
        np.testing.assert_allclose(T[:3, :3], want_R, atol=2e-6)


def test_the_demo_file_holds_every_stage_as_a_recording_of_its_own(run_dir: Path, tmp_path: Path) -> None:
    for stage in ("teach", "apply"):
        recording.write_recording(run_dir, out=tmp_path / stage / "run.rrd")  # a recording of its own each
    out = recording.write_demo_recording(tmp_path)
    assert out == tmp_path / "run.rrd"
    assert len(RrdReader(out).recordings()) == 2
    names = [n for n in os.listdir(tmp_path) if n.startswith(".")]
    assert names == []  # no temporary file left behind
    with pytest.raises(ValueError, match=r"need their run\.rrd"):
        recording.write_demo_recording(tmp_path, stages=["teach", "learn"])


def test_a_failed_recording_leaves_no_file(run_dir: Path, tmp_path: Path) -> None:
    (tmp_path / "timeseries.csv").write_text("q1,q2\n0,1\n", encoding="utf-8")
    with pytest.raises(ValueError, match="time column t"):
        recording.write_recording(tmp_path)
    assert sorted(os.listdir(tmp_path)) == ["timeseries.csv"]


def test_a_session_writes_its_recordings_in_a_process_of_its_own(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from itech_arm.run.rundir import write_csv, write_json

    cols, data = read_csv(run_dir / "timeseries.csv")
    good, bad = tmp_path / "good", tmp_path / "bad"
    write_csv(good / "timeseries.csv", cols, data[:300])
    write_csv(bad / "timeseries.csv", ["q1", "q2"], np.zeros((2, 2)))  # no time column
    monkeypatch.setenv("ITECH_ARM_RRD", "1")
    failed = r"bad/run\.rrd not written: a run's table needs its time column t"
    with pytest.warns(RuntimeWarning, match=failed), recording.session(rrd=True, background=True):
        background = recording._STATE.background
        assert background is not None and background.proc.poll() is None  # started with the session
        for d in (good, bad):
            write_json(d / "metrics.json", {"run": {"command": "test"}})  # finishes the directory
        assert background.sent == [good, bad]  # handed over, not written here
    assert background.proc.returncode == 0 and recording._STATE.background is None
    assert sorted(os.listdir(good)) == ["metrics.json", "run.rrd", "timeseries.csv"]
    assert sorted(os.listdir(bad)) == ["metrics.json", "timeseries.csv"]  # no file, no temporary left behind
    # the same recording as one written here (the arm's default scene: no run's loop in this test)
    here = recording.write_recording(good, out=tmp_path / "here.rrd")
    got, want = frame(good / "run.rrd"), frame(here)
    assert sorted(got.column_names) == sorted(want.column_names)
    for name in ("/signals/joints/q:Scalars:scalars", "/world/joints/joint3:Transform3D:quaternion"):
        assert got.column(name).to_pylist() == want.column(name).to_pylist(), name


def test_sessions_without_recordings_end_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ITECH_ARM_RRD", "0")
    with recording.session(rrd=True):
        assert not recording._STATE.rrd and recording._STATE.background is None
    monkeypatch.setenv("ITECH_ARM_RRD", "1")
    with recording.session(rrd=False):
        assert not recording._STATE.rrd and recording._STATE.background is None
    with recording.session(rrd=True, background=True):  # a session that finishes no run directory
        background = recording._STATE.background
        assert background is not None
    assert background.proc.returncode in (-signal.SIGTERM, 128 + signal.SIGTERM)  # stopped, not waited for
    with recording.session(rrd=True, background=False):  # recordings written in this process
        assert recording._STATE.rrd and recording._STATE.background is None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def viewer_endpoint(save: Path) -> Iterator[str]:
    """Rerun's own gRPC receiver on a loopback port, saving what it receives to ``save`` (stopped by SIGINT)."""
    port = _free_port()
    exe = recording._rerun_cli()
    env = {**os.environ, "RUST_LOG": "warn"}
    proc = subprocess.Popen([exe, "--port", str(port), "--save", str(save)], env=env, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30.0
        while True:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the Rerun receiver did not start")
            time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy"
    finally:
        time.sleep(0.5)  # let the last batch arrive
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # rerun --save streams without a footer
def test_view_streams_the_run_live_to_a_viewer(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    live = tmp_path / "live.rrd"
    out = tmp_path / "run"
    with viewer_endpoint(live) as url:
        code = main(["impedance", "--duration", "2", "--out", str(out), "--view", url, "--no-rrd", "--json"])
    assert code in (0, 1)
    assert url in capsys.readouterr().err
    assert not (out / "run.rrd").exists()  # --no-rrd
    table = RrdReader(live).stream().collect().reader(index=recording.TIMELINE).to_arrow_table()
    names = {c.split(":")[0] for c in table.column_names}
    for entity in ("/signals/joints/q", "/signals/wrench/force", "/truth/f_contact", "/world/joints/joint1"):
        assert entity in names, entity
    _, data = read_csv(out / "timeseries.csv")
    t = np.asarray(table.column(recording.TIMELINE).cast("int64").to_numpy(), dtype=np.float64) * 1e-9
    q = column(table, "signals/joints/q")
    assert len(q) == len(data)  # every tick streamed
    order = np.argsort(t[[v is not None for v in table.column("/signals/joints/q:Scalars:scalars").to_pylist()]])
    np.testing.assert_allclose(q[order], data[:, 1:7], atol=1e-12)


def test_bad_view_addresses_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["impedance", "--duration", "2", "--out", str(tmp_path), "--view", "http://127.0.0.1:1/x"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rerun+http://HOST:PORT/proxy" in err[0]


def test_the_surface_estimate_is_drawn_only_where_there_is_one(tmp_path: Path) -> None:
    n = 200
    t = np.arange(n) * 1e-3
    q = np.tile(ARM.home, (n, 1))
    p = ARM.fk_batch(q)[:, :3, 3]
    surface = np.where(t < 0.1, np.nan, 0.002 * np.sin(t))  # no estimate before the first touch
    cols = ["t", *[f"q{i}" for i in range(1, 7)], "x", "y", "z", "f_contact", "plate_y", "surface_estimate"]
    data = np.column_stack([t, q, p, np.full(n, 1.5), 0.001 * t, surface])
    from itech_arm.run.rundir import write_csv

    write_csv(tmp_path / "timeseries.csv", cols, data)
    out = recording.write_recording(tmp_path, recording.Scene(ARM, SceneConfig()))
    table = frame(out)
    centers = column(table, "world/controller/surface", "Boxes3D:centers").reshape(-1, 3)
    assert len(centers) == int(np.isfinite(surface).sum())
    sizes = column(table, "world/controller/surface", "Boxes3D:half_sizes").reshape(-1, 3)
    assert len(sizes) == len(centers)  # the box's size only where there is an estimate: no box before it
    assert not any(c.startswith("/world/controller/surface:Boxes3D:half_sizes") for c in frame(out, None).column_names)
    normal = SceneConfig().plate.normal()  # type: ignore[union-attr]
    offsets = (centers - np.asarray(SceneConfig().plate.center)) @ normal  # type: ignore[union-attr]
    np.testing.assert_allclose(offsets, surface[np.isfinite(surface)], atol=1e-6)
    assert column(table, "signals/surface_estimate").shape == (n, 1)  # the series keeps its gaps (NaN)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_demo_view_streams_every_stage_live(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    live = tmp_path / "live.rrd"
    out = tmp_path / "demo"
    with viewer_endpoint(live) as url:
        code = main(["demo", "--text", "I", "--no-render", "--out", str(out), "--view", url, "--no-rrd", "--json"])
    assert code in (0, 1)
    assert url in capsys.readouterr().err
    reader = RrdReader(live)
    streamed = []  # each recording's joint angles in time order
    for entry in reader.recordings():
        table = reader.stream(store=entry).collect().reader(index=recording.TIMELINE).to_arrow_table()
        values = table.column("/signals/joints/q:Scalars:scalars").to_pylist()
        t = np.asarray(table.column(recording.TIMELINE).cast("int64").to_numpy())[[v is not None for v in values]]
        streamed.append(column(table, "signals/joints/q")[np.argsort(t)])
    assert len(streamed) == len(recording.DEMO_STAGES)  # one live recording per stage
    matched = set()
    for stage in recording.DEMO_STAGES:
        _, data = read_csv(out / stage / "timeseries.csv")
        same = [
            i
            for i, q in enumerate(streamed)
            if q.shape == data[:, 1:7].shape and np.allclose(q, data[:, 1:7], rtol=0, atol=1e-8)
        ]
        assert len(same) == 1, stage  # every tick of the stage streamed (to the CSV's 9 digits), in its own recording
        matched.add(same[0])
    assert len(matched) == len(recording.DEMO_STAGES)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_live_sends_run_beside_the_loop_and_their_failure_ends_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading

    threads: list[str] = []

    def failing(self: Any, *args: Any) -> None:
        threads.append(threading.current_thread().name)
        raise RuntimeError("the viewer's end of the stream broke")

    monkeypatch.setattr(recording._Writer, "signals", failing)
    with (
        viewer_endpoint(tmp_path / "live.rrd") as url,
        recording.session(rrd=False, view=url),
        pytest.raises(RuntimeError, match="stream broke"),  # raised in the loop, not left hanging
    ):
        impedance_run(ARM, CircleSetup(duration=2.0))
    assert threads and all(t.startswith("itech-arm-live-") for t in threads)  # sent by the sender thread
    assert threading.current_thread().name not in threads
