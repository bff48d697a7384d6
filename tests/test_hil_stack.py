"""The hardware-in-the-loop backend (issue 12, point 3): the stack a task starts itself (a socat pty, driver-sim
with the MuJoCo scene behind six emulated drives on a paced line, mdport, the plant's Net F/T stream), the
plant's truth read back on the task's clock, a task through it, and the refusal of a rate the line cannot
carry."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import pytest

from hw_fixtures import needs_socat, skip_if_starved
from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.hardware.robot import HardwareError
from itech_arm.robot import Command, Controller, State
from itech_arm.run.backend import Backend, open_robot
from itech_arm.run.hil_stack import HilLine, HilStack
from itech_arm.run.loop import Log, run
from itech_arm.sim import PlateConfig, SceneConfig, Sine

ARM = Arm.default()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie has ended
        return f.read().rsplit(")", 1)[1].split()[0] != "Z"


def test_the_backend_and_the_line_are_checked_before_anything_starts() -> None:
    with pytest.raises(ValueError, match="needs its stack"):
        Backend("hil")
    with pytest.raises(ValueError, match="for the hil backend"):
        Backend("sim", hil=HilStack())
    with pytest.raises(ValueError, match="its own mdport"):
        Backend("hil", hil=HilStack(), mdport="ipc:///tmp/x")
    with pytest.raises(ValueError, match="baud"):
        HilLine(baud=10)
    with pytest.raises(ValueError, match="silent gap"):
        HilLine(gap_ms=-1.0)
    assert main(["impedance", "--backend", "hil", "--mdport", "ipc:///tmp/x", "--out", "/tmp/never"]) == 2
    assert main(["impedance", "--line-gap", "0.5", "--out", "/tmp/never"]) == 2  # a line option without the line


def test_the_stacks_drives_are_commissioned_for_the_tasks_rate() -> None:
    """A task accepts a drive watchdog of at most 50 control periods: the stack's 500 ms serves up to 100 Hz, so
    above it the command line commissions the drives for the task's rate, and the demo (its rate chosen after
    the stack is up) stays within what its stack serves. (On a quiet machine the line carried 161-177 cycles/s;
    the demo then chose 125 Hz and every stage was refused: watchdog 500 ms, accepted 400 ms.)"""
    from itech_arm.cli.common import backend
    from itech_arm.tasks.demo import hil_rate

    def watchdog(rate: float | None) -> int:
        args = argparse.Namespace(backend="hil", baud=1_000_000, line_gap=0.0385, rate=rate)
        b = backend(args)
        assert b.hil is not None and not b.hil.running  # (nothing started)
        return b.hil.line.watchdog_ms

    assert watchdog(None) == 500 and watchdog(100.0) == 500 and watchdog(125.0) == 400 and watchdog(200.0) == 250
    assert hil_rate(170.0, watchdog_s=0.5) == 100.0 and hil_rate(170.0, watchdog_s=0.4) == 125.0
    assert hil_rate(170.0) == 125.0 and hil_rate(90.0, watchdog_s=0.5) == 50.0


@needs_socat
def test_the_stack_stops_every_process_it_started(tmp_path: Path) -> None:
    stack = HilStack(directory=tmp_path / "hil").start()
    pids = [d.proc.pid for d in stack._daemons.values()]
    assert stack.endpoint.startswith("ipc://") and stack.ft.startswith("udp://127.0.0.1:")
    assert all(_alive(p) for p in pids)
    assert stack.ask({"cmd": "status"})["ok"]
    with pytest.raises(ValueError, match="refused 'dance'"):
        stack.ask({"cmd": "dance"})
    stack.close()
    assert not any(_alive(p) for p in pids)
    stack.close()  # idempotent


class _Hold(Controller):
    """Holds the joints where they are (a position command each tick)."""

    def update(self, s: State) -> Command:
        return Command.position(s.q)


@needs_socat
def test_the_plants_truth_is_lined_up_with_the_task_clock(tmp_path: Path) -> None:
    """The plate moves from the scenario's start, which is the task's t = 0: the truth the task reads back at
    its ticks is the motion at those times, to within the plate's travel in a few milliseconds."""
    motion = Sine(amplitude=0.02, omega=4.0)  # 80 mm/s at its fastest
    with HilStack(HilLine(), directory=tmp_path / "hil") as stack:
        opened = open_robot(
            Backend("hil", hil=stack), ARM, SceneConfig(plate=PlateConfig()), rate=20.0, q0=ARM.home,
            plate_motion=motion, sense_wrench=False, label="hold",
        )  # fmt: skip
        log = Log.allocate(30)
        try:
            with opened:
                run(opened.robot, _Hold(), 30, log=log)
        except HardwareError as exc:
            skip_if_starved(str(exc))
            raise
        opened.sensed_truth(ARM, log, PlateConfig().normal())
        line = opened.line_figures()
    assert opened.hil is not None and opened.missing("contact_force", "plate") == {}
    t = log.t[: log.n]
    assert log.n == 30 and t[-1] > 1.0  # 30 ticks at 20 Hz or slower
    expected = np.array([motion.state(x)[0] for x in t])
    assert np.ptp(expected) > 0.02  # the plate swung through most of its travel
    assert np.abs(log.plate_y[: log.n] - expected).max() < 0.08 * 0.01  # within 10 ms of its travel
    assert line is not None and line["cycles"] >= 30 and line["exchange_ms_median"] > 1.0


@needs_socat
@pytest.mark.xfail(
    reason="known intermittent failure, diagnosed: stage 1 at the 20 Hz this machine's emulated line carries (the "
    "gains are tuned for 1 kHz; the bus model at 25 Hz keeps the pen in contact 19% of the strokes) is at the edge "
    "of stability, and on some runs the robot's speed check stops it (joint 6 over 1.5x its limit), as it should "
    "(issue 12 note)",
    strict=False,
)
def test_teaching_runs_through_the_hil_stack(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Stage 1 with the virtual operator in the plant: the recording's contact force and the operator's hand
    are the plant's truth, and the line's figures are reported."""
    out = tmp_path / "teach"
    code = main(["teach", "--backend", "hil", "--text", "I", "--rate", "20", "--out", str(out), "--json"])
    cap = capsys.readouterr()
    if code == 1:
        skip_if_starved(cap.err)
    assert cap.out, cap.err  # a run that failed says why on stderr
    m = json.loads(cap.out)
    assert code == 0, m
    assert m["backend"]["kind"] == "hil" and m["truth_missing"] == {}
    assert m["hand_force_peak"] > 1.0  # the operator's hand acted in the plant, and its wrench came back
    assert m["peak_force"] > 0.5  # the pen touched the plate: the plant's true contact force
    line = m["line"]
    assert line["asked_hz"] == 20.0 and line["cycles"] > 50 and line["exchange_ms_median"] > 1.0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "f_contact" in header and (out / "stage1.png").stat().st_size > 0


@needs_socat
def test_a_rate_the_line_cannot_carry_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["impedance", "--backend", "hil", "--rate", "100", "--duration", "2", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 1
    assert "the bus carried" in err and "this task runs at 100 Hz" in err and "Traceback" not in err
