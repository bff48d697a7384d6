"""The loop's delays through the hardware-in-the-loop stack (issue 12, points 3 and 6): a real pty, the emulated
drives on a paced line, mdport, the plant's truth read back; nothing mocked.

A torque square wave on the wrist joint, held by a joint PD: the plant's true joint-6 acceleration against the
wave (on the plant's own clock) gives when a command acts, the true angle against the encoders when the state
was taken; their sum, the delay from the state a controller read to its command acting, is independent of how
the two clocks are lined up. The read-write cycle (the command sent as soon as it is computed from the state just
read) must cut that delay by most of a period against the fc23 cycle (the command written with the next tick's
read), and the robot's own measure of it (what the tasks tell their controllers) must follow."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hw_fixtures import needs_socat, skip_if_starved
from itech_arm import Arm
from itech_arm.hardware.robot import HardwareError
from itech_arm.robot import Command, Controller, State
from itech_arm.run.backend import Backend, BusTooSlowError, open_robot
from itech_arm.run.hil_stack import HilLine, HilStack
from itech_arm.run.loop import Log, run
from itech_arm.sim import SceneConfig

ARM = Arm.default()
RATE = 50.0  # Hz: both cycles fit its period on a loaded 2-core machine
TOGGLE = 0.06  # s: the wave's half period
AMP = 3.0  # Nm on joint 6
KP = np.array([600.0, 600.0, 200.0, 100.0, 40.0, 0.0])  # Nm/rad: a soft hold (joint 6 free but damped)
KD = np.array([30.0, 30.0, 10.0, 5.0, 2.0, 3.0])  # Nm s/rad


class _Wave(Controller):
    """Gravity and a joint PD hold at ``q0``; joint 6 gets a square wave of +-AMP (Nm) flipping every TOGGLE s."""

    def __init__(self, q0: np.ndarray) -> None:
        self.q0 = np.asarray(q0, dtype=np.float64)

    def update(self, s: State) -> Command:
        tau = ARM.gravity_torque(s.q) + KP * (self.q0 - s.q) - KD * s.qd
        tau[5] += wave(np.array([s.t]))[0]
        return Command.torque(tau)


def wave(t: np.ndarray) -> np.ndarray:
    """The square wave (Nm) the controller computed at its read times ``t`` (s)."""
    return np.where(np.floor(t / TOGGLE).astype(int) % 2 == 0, AMP, -AMP)


def _delay_through_the_stack(stack: HilStack, cycle: str, seconds: float = 3.0) -> dict[str, Any]:
    """Run the wave for ``seconds`` in ``cycle``; the true state-to-command delay (s) of joint 6 and the robot's
    own figures."""
    q0 = ARM.home
    try:
        opened = open_robot(
            Backend("hil", hil=stack, cycle=cycle), ARM, SceneConfig(plate=None), rate=RATE, q0=q0,
            sense_wrench=False, label=f"timing-{cycle}",
        )  # fmt: skip
    except (HardwareError, BusTooSlowError) as exc:  # (a bus this machine starves is refused before the loop)
        skip_if_starved(str(exc))
        raise
    n = int(seconds * RATE)
    log = Log.allocate(n)
    try:
        with opened:
            run(opened.robot, _Wave(q0), n, log=log)
    except HardwareError as exc:
        skip_if_starved(str(exc))
        raise
    line = opened.line_figures()
    hil = opened.hil
    assert hil is not None and line is not None
    hil.collect()
    cols = hil.columns
    assert cols is not None
    # the truth on the task's clock by the plant's own time (its rows are computed in bursts at bus accesses, so
    # their host stamps are when, not the time they stand for), stretched by the lag the plant gathered
    pt = cols["t"] - hil.plant_start
    ht = hil.start + pt * (1.0 + hil.drift_ms * 1e-3 / max(float(pt[-1]), 1e-3)) - hil.origin
    t, q6 = log.t[: log.n], log.q[: log.n, 5]
    ages = np.arange(-0.03, 0.04, 2e-4)
    age = ages[int(np.argmin([np.mean((q6[5:] - np.interp(t[5:] - a, ht, cols["q6"])) ** 2) for a in ages]))]
    acc = np.gradient(np.gradient(cols["q6"], ht), ht)
    sel = (ht > t[0] + 0.3) & (ht < t[-1] - 0.05)

    def fit(d: float) -> float:  # the wave, each tick's acting from d s after its read, against the acceleration
        tick = np.clip(np.searchsorted(t, ht[sel] - d, side="right") - 1, 0, None)
        return float(np.corrcoef(wave(t[tick]), acc[sel])[0, 1])

    delays = np.arange(-0.02, 0.06, 2e-4)
    corr = [fit(d) for d in delays]
    act = delays[int(np.argmax(corr))]
    return {"total": float(age + act), "corr": max(corr), "line": line}


@needs_socat
def test_the_read_write_cycle_cuts_the_command_delay_and_the_robot_measures_it(tmp_path: Any) -> None:
    with HilStack(HilLine(gap_ms=0.0385), directory=tmp_path / "hil") as stack:
        fc23 = _delay_through_the_stack(stack, "fc23")
        rw = _delay_through_the_stack(stack, "read-write")
    dt = 1.0 / RATE
    for name, r in (("fc23", fc23), ("read-write", rw)):  # (shown with -s)
        tm = r["line"]["timing"]
        print(
            f"{name} at {RATE:g} Hz: true state-to-command delay of joint 6 {r['total'] * 1e3:.1f} ms (fit "
            f"{r['corr']:.2f}); the robot's: encoders {tm['encoder_delay_ms']:.1f} + command "
            f"{tm['command_delay_ms']:.1f} ms, jitter {tm['jitter_ms']:.1f} ms; exchange "
            f"{r['line']['exchange_ms_median']:.1f} ms, {r['line']['overruns']} overruns"
        )
    for r in (fc23, rw):
        line = r["line"]
        if line["exchange_ms_median"] > 0.75e3 * dt or line["overruns"] > 0.2 * line["cycles"]:
            # the machine did not let the line keep its period (31.5 ms exchanges in read-write beside the other
            # test worker at load 5): the environment, not the cycle under test
            pytest.skip(f"this machine could not keep the emulated line's period here: {line}")
    for r in (fc23, rw):
        assert r["corr"] > 0.7, r  # the wave is seen in the plant: the fit means something
        # (a few failed cycles on a loaded machine leave the measure alone; many would be a line in trouble)
        assert r["line"]["missed_cycles"] <= 0.05 * r["line"]["cycles"], r["line"]
    # fc23: about a period from the state to its command (the fit's spread here: 14-18 ms at 50 Hz); read-write:
    # a read's tail, the controller and a write, a few ms (4.4-6.2 ms here; 2.6-3.2 ms at 100 Hz against 9.0)
    assert 0.6 * dt < fc23["total"] < dt + 0.006, fc23
    assert rw["total"] < fc23["total"] - 0.3 * dt, (rw, fc23)
    # the robot's own figure of the same delay (the encoders' age and the command's, what the tasks tell their
    # controllers) follows the cut; it counts a real drive's sampling and loop (2 ms) that the emulation does
    # not have, so it may tell a few ms more than the truth (0.8-7.8 ms more here), never much less
    told = {c: r["line"]["timing"]["encoder_delay_ms"] / 1e3 + r["line"]["timing"]["command_delay_ms"] / 1e3
            for c, r in (("fc23", fc23), ("read-write", rw))}  # fmt: skip
    assert told["read-write"] < told["fc23"] - 0.5 * dt, told
    for c, r in (("fc23", fc23), ("read-write", rw)):
        assert r["total"] - 0.002 < told[c] < r["total"] + 0.012, (c, told[c], r["total"])
