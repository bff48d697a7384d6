"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

# Run directories written by tests skip their Rerun recording (Rerun's import and the writing cost seconds per run);
# tests/test_recording.py turns it on where it is what the test checks. Set before itech_arm is imported.
os.environ.setdefault("ITECH_ARM_RRD", "0")

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from itech_arm import Arm
from shared_runs import shared_run

settings.register_profile("ci", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=60, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def arm() -> Arm:
    return Arm.default()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels_loaded() -> None:
    """Compile (a fresh clone's first run) or load the per-tick kernels once per test process, before any test:
    a test that runs a controller through the emulated drives must not pay numba's compile in its first control
    tick, where the drives' watchdog would trip (seen in CI on a fresh clone)."""
    load_compiled_kernels()


def load_compiled_kernels() -> None:
    """Call every compiled entry of a control tick once: numba compiles them into its cache (``__pycache__``) or
    loads them from it. scripts/test runs this beside mypy, so that on a fresh clone the compile is paid once,
    on the core mypy leaves idle, not by each pytest worker."""
    from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
    from itech_arm.robot import Command, State
    from itech_arm.sim import SceneConfig, Sensing, SimRobot
    from itech_arm.trajectory.profiles import plan

    a = Arm.default()
    path = plan([a.home, a.home + 0.01], vmax=a.description.velocity_limits, amax=a.description.acceleration_limits)
    ct = ComputedTorque(a, reference_from(path), *gains_for_bandwidth([12.0] * 6), friction=True)
    ct.update(State(0.0, a.home.copy(), np.zeros(6), np.zeros(6)))
    hold = Command.torque(a.gravity_torque(a.home))
    # every entry of the simulator's data path (sim/stepping.py): the fused tick, write + step (advance, with the
    # realistic sensing stage inside), and a second read between steps (sense) on exact sensing
    for sensing in (None, Sensing.ideal()):
        sim = SimRobot(a, SceneConfig(plate=None), sensing=sensing)
        sim.tick(hold)
        sim.write(hold)
        sim.step()
        sim.read()
        sim.read()


@pytest.fixture(scope="session")
def taught_IT(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Any], Path]:
    """Stage 1 of the word "IT" (realistic sensing, the still plate), written to its folder: ``(recording,
    metrics, folder)``. tests/test_teaching.py, test_application.py and test_collision.py each used to teach it."""
    from itech_arm.tasks.demonstrations import word
    from itech_arm.tasks.two_stage import TeachSetup, teach

    def make(out: Path) -> tuple[Any, dict[str, Any], Path]:
        rec, m = teach(Arm.default(), TeachSetup(word("IT")), out=out)
        return rec, m, out

    return shared_run(tmp_path_factory, "taught_IT", make)  # type: ignore[no-any-return]


@pytest.fixture(scope="session")
def learned_IT_K1(
    tmp_path_factory: pytest.TempPathFactory, taught_IT: tuple[Any, dict[str, Any], Path]
) -> tuple[Any, dict[str, Any], Path]:
    """Stage 2 of :func:`taught_IT` at K = 1, written to its folder: ``(learned recording, metrics, folder)``."""
    from itech_arm.tasks.two_stage import LearnSetup, learn

    def make(out: Path) -> tuple[Any, dict[str, Any], Path]:
        learned, m = learn(Arm.default(), taught_IT[0], LearnSetup(K=1.0), out=out)
        return learned, m, out

    return shared_run(tmp_path_factory, "learned_IT_K1", make)  # type: ignore[no-any-return]


LINE_MODULES = ("test_hardware_", "test_hil_", "test_backends_wired")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The tests that run an emulated RS485 line (socat, driver-sim, mdport as processes) share one xdist worker
    (``--dist loadgroup``, scripts/test): one line at a time on the machine, as one arm has one bus, so two
    emulated lines never starve each other's drives."""
    for item in items:
        if item.path.name.startswith(LINE_MODULES):
            item.add_marker(pytest.mark.xdist_group("line"))
