"""Shared fixtures."""

from __future__ import annotations

import os

# Run directories written by tests skip their Rerun recording (Rerun's import and the writing cost seconds per run);
# tests/test_recording.py turns it on where it is what the test checks. Set before itech_arm is imported.
os.environ.setdefault("ITECH_ARM_RRD", "0")

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from itech_arm import Arm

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
    from itech_arm.run.warmup import load_kernels

    load_kernels(Arm.default())


@pytest.fixture
def block_ticks(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The ticks each call of the simulator's compiled block of ticks (``stepping.ticks_from``) did, in order, for
    the test's runs: a controller's native tick inside the block fills it, one that ticks in Python leaves it."""
    from itech_arm.sim import stepping

    blocks: list[int] = []
    typed = stepping.typed_ticks_from()

    def counted(*args: object) -> int:
        done = int(typed(*args))
        blocks.append(done)
        return done

    monkeypatch.setattr(stepping, "typed_ticks_from", lambda: counted)
    return blocks


LINE_MODULES = ("test_hardware_", "test_hil_", "test_backends_wired")


def _module_fixtures(item: pytest.Item) -> bool:
    """Whether the test uses a module-scoped fixture (a run taught, learned or identified once for its module)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs and defs[-1].scope == "module" for defs in info.name2fixturedefs.values())


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The tests that run an emulated RS485 line (socat, driver-sim, mdport as processes) share one xdist worker
    (``--dist loadgroup``, scripts/test): one line at a time on the machine, as one arm has one bus, so two
    emulated lines never starve each other's drives.

    The tests of a module that share a module-scoped fixture (a taught and learned task, an identification run,
    an installed wheel) run on one worker too: spread over both, each worker made that run again (seen as two
    setups of the same fixture in ``--durations``)."""
    for item in items:
        if item.path.name.startswith(LINE_MODULES):
            item.add_marker(pytest.mark.xdist_group("line"))
        elif _module_fixtures(item):
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
