"""Two-stage kinesthetic teaching: Eq. 29 and Eq. 30-33 in closed loop on the simulator, the learned-force
error the paper reports, and the demonstration file's crash safety."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.control.compensation import ToolCompensation
from itech_arm.control.teaching import Stage1, Stage1Gains
from itech_arm.robot import State
from itech_arm.run import demo_file as recording
from itech_arm.run.backend import Backend
from itech_arm.sim import PlateConfig
from itech_arm.sim.bus import BusTiming
from itech_arm.tasks.demonstrations import from_csv, from_svg, star, word
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

ARM = Arm.default()
EXACT = Backend(ideal=True)  # exact sensing, where a test says so


@pytest.fixture(scope="module")
def demo_I(tmp_path_factory: pytest.TempPathFactory) -> tuple[recording.Recording, dict, Path]:  # type: ignore[type-arg]
    out = tmp_path_factory.mktemp("teach_I")
    rec, m = teach(ARM, TeachSetup(word("IT")), out=out)
    return rec, m, out


def test_stage1_operator_writes_with_contact(demo_I) -> None:  # type: ignore[no-untyped-def]
    _, m, out = demo_I
    assert m["strokes"] == 2
    assert m["contact_fraction_in_strokes"] > 0.95  # the pen stays on the plate while the operator presses
    assert m["mean_force_in_strokes"] == pytest.approx(2.5, rel=0.15)
    assert m["hand_path_lag_rms_mm"] < 3.0  # the arm follows the hand
    assert m["hand_force_peak"] < 15.0  # the operator never needs the 10-15 N of passive back-driving
    assert (out / "demo.npz").exists() and not recording.journal_path(out / "demo.npz").exists()
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("t", "q1", "qd6", "tau1", "x", "y", "z", "x_ref", "fx", "tz", "f_contact", "plate_y"):
        assert col in header


def test_eq29_torques_follow_the_sensed_wrench() -> None:
    """tau = K J_s^T F_k + g when still and with no integral: check J_s^T by finite differences of the
    sensor frame's pose (virtual work), and that the pen's own weight is not taken for a push."""
    g = Stage1Gains(K=np.full(6, 3.0), Kv=np.zeros(6), friction=0.0, Ki=None)
    ctrl = Stage1(ARM, g)
    q = ARM.home + np.array([0.1, -0.2, 0.15, -0.1, 0.2, 0.1])
    Ts = ARM.frame_pose(q, "ft_sensor")
    comp = ToolCompensation(ARM)
    weight = comp.weight_wrench(Ts[:3, :3])
    tau0 = ctrl.update(State(0.0, q, np.zeros(6), weight)).value
    np.testing.assert_allclose(tau0, ARM.gravity_torque(q), atol=1e-9)  # the weight alone: no motion asked
    f0 = np.array([1.0, -2.0, 0.5])  # push in frame 0 at the sensor origin, plus a moment
    m0 = np.array([0.05, 0.0, -0.1])
    w = weight + np.concatenate([Ts[:3, :3].T @ f0, Ts[:3, :3].T @ m0])
    tau = ctrl.update(State(0.0, q, np.zeros(6), w)).value - ARM.gravity_torque(q)
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = ARM.frame_pose(q + dq, "ft_sensor"), ARM.frame_pose(q - dq, "ft_sensor")
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        Rd = Tp[:3, :3] @ Tm[:3, :3].T
        om = np.array([Rd[2, 1] - Rd[1, 2], Rd[0, 2] - Rd[2, 0], Rd[1, 0] - Rd[0, 1]]) / (4 * h)
        assert tau[i] == pytest.approx(3.0 * (f0 @ v + m0 @ om), abs=1e-5)


def test_stage2_learns_the_force_and_stiffer_is_better(demo_I) -> None:  # type: ignore[no-untyped-def]
    rec, _, _ = demo_I
    errs = {}
    for K in (0.1, 1.0):
        _, m = learn(ARM, rec, LearnSetup(K=K))
        errs[K] = m["mean_relative_error"]
        assert sum(m["torque_saturated_ticks"]) == 0
    assert errs[1.0] <= 0.04  # the paper's 4%
    assert errs[1.0] < errs[0.1]


def test_stage2_acts_on_the_state_its_delayed_command_will_meet(demo_I, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Commands 4 ms on their way to the drives: stage 2 told the delay (its Smith predictor: the encoders' state
    rolled forward over the commands in flight) learns the force better than the same law acting on the state it
    reads, which the delay turns into phase lag (exact sensing, so that the figure is the loop's, not the
    sensor's; the ITECH word: 1.41% without the delay, 2.08% delayed, 1.02% told)."""
    from itech_arm.sim.bus import BusTiming
    from itech_arm.tasks import two_stage

    rec, _, _ = demo_I
    delayed = LearnSetup(K=1.0, bus=BusTiming(command_delay=0.004))
    _, told = learn(ARM, rec, delayed, backend=EXACT)
    real_stage2 = two_stage.Stage2
    # blind: the law on the state it reads, its friction compensated at the rate it reads too (told, the friction
    # is at the recording's rate: blind with that, 0.79% against told's 0.61%)
    blind_stage2 = {"command_delay": 0.0, "recorded_rate_friction": False}
    monkeypatch.setattr(two_stage, "Stage2", lambda *a, **kw: real_stage2(*a, **{**kw, **blind_stage2}))
    _, blind = learn(ARM, rec, delayed, backend=EXACT)
    assert told["mean_relative_error"] < blind["mean_relative_error"] - 0.002
    assert told["mean_relative_error"] <= 0.02


@pytest.fixture(scope="module")
def demo_I_100() -> recording.Recording:
    """The word I taught at 100 Hz (as the hil stack's FC23 cycle carries it)."""
    return teach(ARM, TeachSetup(word("I"), rate=100.0))[0]


@pytest.mark.parametrize(("rate", "delay_ms"), [(100.0, 10.0), (125.0, 8.0)])
def test_stage2_at_the_buss_rate_with_a_period_of_command_delay_learns_within_target(
    demo_I_100: recording.Recording, rate: float, delay_ms: float
) -> None:
    """The hil stack's FC23 cycle: the command acts a control period after the state it was computed from, and
    the wrist sensor's reading is 3 ms old. Stage 2 told that delay predicts across it (the commands in flight
    over the delay alone, then half the hold, against the reference interpolated: ``Stage2(hold=)``) and keeps
    the paper's 2% at K = 1 (the word I: 1.75% at 100 Hz, 1.34% at 125 Hz). Before, at 100 Hz, 3.79%: the bus
    model around a simulator stepping at 100 Hz had made the 3 ms sensor delay 10 ms, and with that mended the
    predictor rolled a command that had already acted and asked the reference half a period off its samples
    (3.05%). (At 125 Hz the old code's 8 ms sensor delay happened to give 1.11%; mended alone, 2.12%.) The
    recording taught at 100 Hz is replayed at 125 Hz here (its reference interpolated between its samples).
    The simulator's seed (the sensor's noise, offset and drift) moved the 100 Hz figure: seeds 1-3 1.75, 3.36,
    2.04% (the second had two 0.25 N steps of stage 2's true force lasting ~0.25 s, rejected by the integral), at
    125 Hz 1.34, 1.32, 1.82%; with the friction at the recording's rate 1.39, 1.50, 1.23% and 1.34, 1.25, 1.21%
    (the next test)."""
    bus = BusTiming(rate=rate, ft_delay=0.003, command_delay=delay_ms * 1e-3)
    _, m = learn(ARM, demo_I_100, LearnSetup(K=1.0, bus=bus))
    assert sum(m["torque_saturated_ticks"]) == 0
    assert m["mean_relative_error"] <= 0.02, m["mean_relative_error"]


@pytest.mark.parametrize("seed", [2, 3])
def test_stage2_at_100_hz_with_a_period_of_delay_keeps_the_target_on_every_seed(
    demo_I_100: recording.Recording, seed: int
) -> None:
    """Behind a bus stage 2 compensates the friction at the recording's joint rate, not at the rate estimated
    from the encoders' counts and predicted across the delay, whose noise flipped the Coulomb term's sign around
    the velocity reversals (seed 2: two 0.25 N steps of the replay's contact force). At 100 Hz with 10 ms of
    command delay and the sensor's 3 ms, seeds 1-3: 1.75, 3.36, 2.04% before, 1.39, 1.50, 1.23% now."""
    bus = BusTiming(rate=100.0, ft_delay=0.003, command_delay=0.010)
    _, m = learn(ARM, demo_I_100, LearnSetup(K=1.0, bus=bus, seed=seed))
    assert m["mean_relative_error"] <= 0.02, m["mean_relative_error"]


def test_stage2_removes_the_sensors_drift_since_its_tare_at_the_lifts(demo_I) -> None:  # type: ignore[no-untyped-def]
    """On realistic sensing the Mini45's zero drifts after the tare (tens of mN in the word's 11 s, about 2% of
    its 2.5 N): the learned force re-biased at each lift of the pen meets the paper's 2% at K = 1, the force
    with the drift left in it does not (the IT word, seeds 1-3: 1.41-1.48% against 1.87-2.05%; the ITECH word
    1.73% against 2.52%)."""
    rec, _, _ = demo_I
    _, on = learn(ARM, rec, LearnSetup(K=1.0))
    _, off = learn(ARM, rec, LearnSetup(K=1.0, rebias=False))
    assert on["sensor_rebias"]["free_moments"] >= 3  # the start, the lift between I and T, the end
    assert on["sensor_rebias"]["drift_removed_N"]["max_abs"] > 0.01
    assert off["sensor_rebias"]["free_moments"] == 0
    assert on["mean_relative_error"] <= 0.02
    assert on["mean_relative_error"] < off["mean_relative_error"] - 0.003


def test_a_recording_on_the_ticks_a_bus_allowed_is_replayed_at_its_rate(demo_I) -> None:  # type: ignore[no-untyped-def]
    """On hardware the ticks come when the bus and the controller allow: the hil stack's first tick of stage 1
    came 0.83 s after the clock started (the first update loading its kernels, the robot holding the arm), and
    stage 2 indexes a recording by its rate, taken from its first interval: it replayed the word's first
    samples over the whole run (learned-force error 99.6%, the arm 89 mm off its path). The recording is put on
    its rate's ticks (``evenly_sampled``), where learn and apply read it."""
    rec, _, _ = demo_I
    keep = np.r_[0, np.arange(300, rec.n)]  # a 0.3 s stall after the first tick (the arm still: it starts at rest)
    rng = np.random.default_rng(1)
    t = rec["t"][keep] + np.r_[0.0, rng.uniform(-2e-4, 2e-4, len(keep) - 1)]  # and each tick a little off
    ticks = recording.Recording(rec.kind, rec.rate, {k: v[keep] for k, v in rec.arrays.items()}, rec.parameters)
    ticks.arrays["t"] = t
    even = recording.evenly_sampled(ticks)
    assert even.n == rec.n - 1 or even.n == rec.n
    np.testing.assert_allclose(np.diff(even["t"]), 1.0 / rec.rate, atol=1e-9)
    np.testing.assert_allclose(even["q"][400:], rec["q"][400 : even.n], atol=5e-4)  # past the stall: the motion
    assert even["stroke"].dtype == rec["stroke"].dtype and set(even["stroke"]) <= set(rec["stroke"])
    assert recording.evenly_sampled(rec) is rec  # the simulator's ticks are already even
    _, m = learn(ARM, ticks, LearnSetup(K=1.0))
    assert m["position_tracking_rms_mm"] < 1.0 and m["mean_relative_error"] <= 0.04


def test_stage2_without_contact_compensation_is_worse(demo_I) -> None:  # type: ignore[no-untyped-def]
    """Eq. 30-33 feed the measured contact force back through J^T; without it the contact pushes the replay off
    the taught motion, and the learned force is further from the true one."""
    rec, _, _ = demo_I
    from itech_arm.control.reference import TaskReference
    from itech_arm.control.teaching import Stage2
    from itech_arm.run.backend import Backend

    # the law's own effect, with exact sensing throughout (taught and replayed): measured 1.16-1.18x (Hershey
    # "IT") to 1.43x (the earlier hand-made letters): worse by a clear margin either way
    exact = Backend(ideal=True)
    rec_exact, _ = teach(ARM, TeachSetup(word("IT")), backend=exact)
    _, with_comp = learn(ARM, rec_exact, LearnSetup(K=0.2), backend=exact)
    _, without = learn(ARM, rec_exact, LearnSetup(K=0.2, compensate_contact=False), backend=exact)
    assert without["normal_tracking_rms_um"] > 1.1 * with_comp["normal_tracking_rms_um"]
    assert without["mean_relative_error"] > with_comp["mean_relative_error"]
    # with the sensors as on the real arm (noise and quantisation fed back through J^T) the compensation no longer
    # helps the normal tracking (measured 17.1 um without against 17.2 um with); the learned force is still
    # closer to the true one with it (measured 4.9% against 4.6%)
    _, with_comp = learn(ARM, rec, LearnSetup(K=0.2))
    _, without = learn(ARM, rec, LearnSetup(K=0.2, compensate_contact=False))
    assert without["mean_relative_error"] > with_comp["mean_relative_error"]
    ref = TaskReference.from_joints(ARM, rec["t"][:10], rec["q"][:10], rec["qd"][:10])
    with pytest.raises(ValueError, match="law"):
        Stage2(ARM, ref, 1.0, law="nope")
    with pytest.raises(ValueError, match="positive"):
        Stage2(ARM, ref, 0.0)


def test_stage1_and_stage2_read_only_what_the_arm_measures(demo_I) -> None:  # type: ignore[no-untyped-def]
    """Replayed offline from the logged measurements alone (time, encoders, wrist sensor), fresh controllers
    give exactly the commands they gave in the closed loop: they read no simulator truth."""
    from itech_arm.control.reference import TaskReference
    from itech_arm.control.teaching import Stage2
    from itech_arm.run.loop import Log, run
    from itech_arm.sim import SceneConfig, SimRobot

    rec, _, _ = demo_I
    n = 400
    ref = TaskReference.from_joints(ARM, rec["t"][:n], rec["q"][:n], rec["qd"][:n])
    for make in (lambda: Stage1(ARM), lambda: Stage2(ARM, ref, 1.0)):
        sim = SimRobot(ARM, SceneConfig(), q0=rec["q"][0])
        log = Log.allocate(n)
        run(sim, make(), n, log=log)
        replay = make()
        for k in range(n):
            cmd = replay.update(State(log.t[k], log.q[k], log.qd[k], log.wrench[k]))
            np.testing.assert_array_equal(cmd.value, log.command[k])


def test_learn_writes_fig8_and_columns(demo_I, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, _, out = demo_I
    code = main(["learn", str(out), "--k", "1", "--out", str(tmp_path), "--json"])
    assert code == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    fc, fl = data[:, header.index("f_contact")], data[:, header.index("f_learned")]
    above = fc > 1.0  # the paper's metric, written out here: mean |learned - true| / true where true > 1 N
    assert above.sum() == m["samples_above_1N"] > 100
    assert np.mean(np.abs(fl[above] - fc[above]) / fc[above]) == pytest.approx(m["mean_relative_error"], rel=1e-5)
    assert (tmp_path / "learning.png").read_bytes()[:4] == b"\x89PNG"
    learned = recording.load(tmp_path / "learned.npz")
    assert learned.kind == "stage2" and "f_learned" in learned


def test_demo_file_round_trip_and_rejections(demo_I, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rec, _, out = demo_I
    back = recording.load(out)
    np.testing.assert_array_equal(back["q"], rec["q"])
    assert back.parameters["plate"]["stiffness"] == 10_000.0
    bad = tmp_path / "bad.npz"
    bad.write_bytes((out / "demo.npz").read_bytes()[:5000])  # truncated
    with pytest.raises(recording.DemoFileError, match="unreadable or truncated"):
        recording.load(bad)
    other = recording.Recording("stage1", 1000.0, dict(rec.arrays), {})
    other.arrays["q"] = other.arrays["q"][:, :5]
    with pytest.raises(recording.DemoFileError, match="6 columns"):
        recording.save(tmp_path / "x.npz", other)
    v3 = tmp_path / "v3.npz"
    meta = {**rec.meta(), "version": 3}
    np.savez(v3, meta=np.array(json.dumps(meta)), **rec.arrays)
    with pytest.raises(recording.DemoFileError, match="version 3"):
        recording.load(v3)
    code = main(["learn", str(bad), "--out", str(tmp_path / "o")])
    assert code == 2


def test_journal_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "demo.npz"
    j = recording.Journal(path, {"kind": "stage1", "rate": 1000.0, "parameters": {"x": 1}}, interval=1e9)
    n = 3500
    t = np.arange(n) / 1000.0
    for k in range(0, n, 1000):
        s = slice(k, min(k + 1000, n))
        j.append(
            t=t[s],
            q=np.zeros((len(t[s]), 6)),
            qd=np.zeros((len(t[s]), 6)),
            wrench=np.zeros((len(t[s]), 6)),
            f_contact=np.zeros(len(t[s])),
            plate_y=np.zeros(len(t[s])),
        )
        if k + 1000 <= n:
            j.flush()
    # the process dies here: no close(), no final file; and the last write was torn
    j._f.flush()
    with recording.journal_path(path).open("ab") as f:
        f.write(b"ITJ1\xff\xff\x00\x00garbage")
    rec = recording.load(path)
    assert rec.n >= n - 1000 and rec.parameters["recovered_from_journal"]
    np.testing.assert_allclose(rec["t"], t[: rec.n])


def test_ctrl_c_during_teaching_leaves_a_recoverable_journal(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import itech_arm.tasks.teaching_session as teaching_task

    real_run = teaching_task.run

    def interrupted(*a, **kw):  # type: ignore[no-untyped-def]
        after = kw["after"]

        def after2(k, s, c):  # type: ignore[no-untyped-def]
            after(k, s, c)
            if k == 2500:
                raise KeyboardInterrupt

        kw["after"] = after2
        return real_run(*a, **kw)

    monkeypatch.setattr(teaching_task, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        teach(ARM, TeachSetup(word("I")), out=tmp_path)
    assert not (tmp_path / "demo.npz").exists()
    rec = recording.load(tmp_path)
    assert 2000 <= rec.n <= 2501


def test_demonstrations(tmp_path: Path) -> None:
    d = word("ITECH", height=0.03)
    assert len(d.strokes) == 5
    lo, hi = d.bounds()
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-12)
    s = star(0.05)
    r = np.linalg.norm(s.strokes[0].points, axis=1)
    assert r.max() == pytest.approx(0.05, rel=1e-9) and len(s.strokes) == 1
    c = tmp_path / "p.csv"
    c.write_text("u,v,stroke,force\n0,0,a,2\n0.01,0,a,2\n0.01,0.01,b,3\n0.02,0.01,b,3\n")
    dc = from_csv(c)
    assert len(dc.strokes) == 2 and dc.strokes[1].force == 3.0
    svg = tmp_path / "p.svg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg"><path d="M 0 0 L 10 0 M 0 10 C 5 20 10 20 10 10"/></svg>')
    ds = from_svg(svg, height=0.02)
    lo, hi = ds.bounds()
    assert len(ds.strokes) == 2 and hi[1] - lo[1] == pytest.approx(0.02, rel=0.05)
    with pytest.raises(ValueError, match="not in font"):
        word("I€")
    (tmp_path / "e.csv").write_text("x,y\n1,2\n")
    with pytest.raises(ValueError, match="columns u, v"):
        from_csv(tmp_path / "e.csv")


def test_teach_cli_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["teach", "--demo", "circle", "--out", str(tmp_path)]) == 2
    assert main(["teach", "--stiffness", "-5", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "itech-arm: error:" in err


def test_softer_contact_gives_smaller_force_error_for_the_same_tracking(demo_I) -> None:  # type: ignore[no-untyped-def]
    """The learned-force error is about stiffness x normal tracking error: on a 2,000 N/m contact the same
    controller learns the force more accurately."""
    rec, _, _ = demo_I
    soft, _ = teach(ARM, TeachSetup(word("IT"), plate=replace(PlateConfig(), stiffness=2_000.0)))
    _, m_soft = learn(ARM, soft, LearnSetup(K=0.2))
    _, m_hard = learn(ARM, rec, LearnSetup(K=0.2))
    assert m_soft["mean_relative_error"] < m_hard["mean_relative_error"]
    assert math.isfinite(m_soft["normal_tracking_rms_um"])
