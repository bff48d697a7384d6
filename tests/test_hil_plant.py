"""The hardware-in-the-loop scene plant (issue 12, point 2): the MuJoCo scene stepped under the drives' torques,
its scenario commands, and the truth log a task's evaluation reads."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from hw_fixtures import needs_socat
from itech_arm import Arm
from itech_arm.run.hil_plant import load_truth, motion_from_description
from itech_arm.sim import PlateConfig, Sine
from itech_arm.tasks.hil import scene_plant

ARM = Arm.default()


def test_the_scene_plant_runs_a_scenario_and_logs_its_truth(tmp_path: Path) -> None:
    plant = scene_plant(ARM)
    truth = tmp_path / "truth.npz"
    motion = Sine(amplitude=0.01, omega=4.0)
    reply = plant.command(
        {"cmd": "load", "plate": asdict(PlateConfig()), "motion": motion.describe(), "q0": list(ARM.home),
         "truth": str(truth), "sensing": "ideal"},
        0.0,
    )  # fmt: skip
    assert reply["ok"] and plant.generation == 2  # the drives restart their velocity estimate
    hold = 150
    for _ in range(hold):  # before the start: the plate at rest
        plant.step(ARM.gravity_torque(plant.q), 1e-3)
    assert plant.command({"cmd": "start"}, 0.15)["ok"]
    for _ in range(300):
        plant.step(ARM.gravity_torque(plant.q), 1e-3)
    w = plant.wrench()
    assert w.shape == (6,) and np.linalg.norm(w[:3]) > 0.1  # the pen's weight on the wrist sensor
    stop = plant.command({"cmd": "stop"}, 0.45)
    assert stop["truth"] == str(truth) and stop["samples"] == hold + 300
    log = load_truth(truth)
    assert (log["t_scenario"][:hold] < 0).all() and (log["t_scenario"][hold:] >= 0).all()
    assert np.allclose(log["plate_y"][:hold], 0.0)
    t_s = log["t_scenario"][hold:]
    # the plate's true displacement, to within its travel in one physics step (4e-5 m at 40 mm/s)
    assert np.allclose(log["plate_y"][hold:], [motion.state(t)[0] for t in t_s], atol=5e-5)
    assert log["plate_y"][-1] == pytest.approx(motion.state(t_s[-1])[0], abs=5e-5) and np.ptp(log["plate_y"]) > 5e-3
    assert np.allclose([log[f"q{j + 1}"][-1] for j in range(6)], plant.q)
    assert np.abs(log["q2"] - ARM.home[1]).max() < 0.05  # held by gravity compensation (friction does the rest)
    with pytest.raises(ValueError, match="unknown scenario command"):
        plant.command({"cmd": "dance"}, 0.5)


def test_a_scenario_carries_only_the_motions_it_can_rebuild() -> None:
    assert motion_from_description(Sine(amplitude=0.02).describe()) == Sine(amplitude=0.02)
    with pytest.raises(ValueError, match="cannot carry"):
        motion_from_description({"kind": "recorded"})


@needs_socat
def test_driver_sim_serves_the_scene_behind_the_drives(tmp_path: Path) -> None:
    """``driver-sim --plant scene``: the drives on a pty, the wrist sensor as Net F/T RDT over UDP, the scenario
    socket answering, and a truth log written when the scenario stops."""
    import json
    import re
    import socket

    from hw_fixtures import line
    from itech_arm.hardware.netft import NetFT

    with line(tmp_path / "line", sim_args=("--plant", "scene")) as ln:
        announce = ln.sim.lines[0]
        ft_port = int(re.search(r"wrist sensor udp://127\.0\.0\.1:(\d+)", announce).group(1))  # type: ignore[union-attr]
        sc_port = int(re.search(r"scenario udp://127\.0\.0\.1:(\d+)", announce).group(1))  # type: ignore[union-attr]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(5.0)

            def ask(msg: dict[str, object]) -> dict[str, object]:
                s.sendto(json.dumps(msg).encode(), ("127.0.0.1", sc_port))
                return json.loads(s.recv(65536).decode())  # type: ignore[no-any-return]

            truth = tmp_path / "truth.npz"
            load = {"cmd": "load", "plate": asdict(PlateConfig()), "motion": Sine(amplitude=0.01).describe(),
                    "q0": list(ARM.home), "truth": str(truth)}  # fmt: skip
            assert ask(load)["ok"]
            assert ask({"cmd": "start"})["ok"]
            with NetFT("127.0.0.1", ft_port) as ft:
                ft.start()
                w = np.mean([r.wrench for r in ft.collect(50, timeout=5.0)], axis=0)
            status = ask({"cmd": "status"})
            assert status["ok"] and status["started"] and int(status["rows"]) > 0  # type: ignore[call-overload]
            assert ask({"cmd": "stop"})["truth"] == str(truth)
            assert not ask({"cmd": "dance"})["ok"]  # a bad command is answered, never the end of the emulator
        assert ln.sim.alive()
    # the pen's weight (about 0.3 N with its holder) seen by the Mini45 with its offset, as a user meets it
    assert 0.05 < np.linalg.norm(w[:3]) < 20.0
    log = load_truth(truth)
    assert len(log["t"]) > 10 and np.ptp(log["plate_y"]) > 0.0
