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
