"""The allowed ranges of the numbers several tasks take, each once: the task setups check their fields with
them (in domain words), and the command line checks its flags with the same ranges before any work starts."""

from __future__ import annotations

from itech_arm.checks import Range

RATE = Range(100.0, 20_000.0, "Hz")  # control rate
SEED = Range(0, 2**32 - 1, "", integer=True)  # the simulator's random seed
CONTACT_STIFFNESS = Range(0.0, 1e7, "N/m", lo_open=True)  # the pen-plate spring
CONTACT_DAMPING = Range(0.0, 1e5, "N s/m")
PRESS_FORCE = Range(0.0, 30.0, "N", lo_open=True)  # the operator's press force (the sensor's range is 145 N)
STIFFNESS_SCALE = Range(0.0, 100.0, "", lo_open=True)  # stage 2's K (dimensionless)
FILTER = Range(0.0, 10_000.0, "Hz", lo_open=True)  # a zero-phase low-pass
CURRENT_NOISE = Range(0.0, 1000.0, "mA")  # the drivers' current sensing noise
