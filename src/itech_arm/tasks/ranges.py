"""The allowed ranges of the numbers several tasks take, each once: the task setups check their fields with
them (in domain words), and the command line checks its flags with the same ranges before any work starts;
and the joint-limit check of configurations a task is given."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from itech_arm.bounds import Range

if TYPE_CHECKING:  # (numpy only where a limit is checked: the command line's parser imports this module)
    import numpy as np
    from numpy.typing import NDArray

    from itech_arm.arm import Arm

RATE = Range(20.0, 20_000.0, "Hz")  # control rate (below 100 Hz for slow buses: the gains are tuned for 1 kHz)
BUS_RATE = Range(0.0, 1000.0, "Hz", lo_open=True)  # a control rate behind the bus model (the physics runs at 1 kHz)
BUS_DELAY = Range(0.0, 500.0, "ms")  # a delay of the sensor stream or of the commands, or their jitter
SEED = Range(0, 2**32 - 1, "", integer=True)  # the simulator's random seed
CONTACT_STIFFNESS = Range(0.0, 1e7, "N/m", lo_open=True)  # the pen-plate spring
CONTACT_DAMPING = Range(0.0, 1e5, "N s/m")
PRESS_FORCE = Range(0.0, 30.0, "N", lo_open=True)  # the operator's press force (the sensor's range is 145 N)
STIFFNESS_SCALE = Range(0.0, 100.0, "", lo_open=True)  # stage 2's K (dimensionless)
FILTER = Range(0.0, 10_000.0, "Hz", lo_open=True)  # a zero-phase low-pass
CURRENT_NOISE = Range(0.0, 1000.0, "mA")  # the drivers' current sensing noise
RATE_PLAN = Range(1.0, 100_000.0, "Hz")  # a planned path's sample rate
DURATION_PLAN = Range(0.0, 3600.0, "s", lo_open=True)  # a planned segment's duration
# the plate's sine (apply, study contact; the same ranges as sim.plate's SINE_AMPLITUDE/FREQUENCY/PHASE, which
# check the motion itself: the command line checks its flags here without loading the simulator)
PLATE_AMPLITUDE = Range(0.0, 0.1, "m")
PLATE_FREQUENCY = Range(0.0, 20.0, "rad/s", lo_open=True)
PLATE_PHASE = Range(unit="rad")
# the application stage (apply, study contact, study normal, demo)
PROBE = Range(0.0, 60.0, "s")  # how long the probe follows the plate before the first stroke
PROBE_FORCE = Range(0.0, 10.0, "N", lo_open=True)  # the probe's press
REFERENCE_RATE = Range(0.0, 1000.0, "N/s", lo_open=True)  # the learned reference's rate of change, clipped
TILT = Range(-90.0, 90.0, "deg", lo_open=True, hi_open=True)  # the plate turned about its vertical axis
TILT_RATE = Range(-10.0, 10.0, "deg/s")  # the plate turning during the task (up to 20 deg)
# the impedance study (impedance, demo)
CIRCLE_RADIUS = Range(0.005, 0.15, "m")
CIRCLE_PERIOD = Range(0.5, 60.0, "s")
IMPEDANCE_DURATION = Range(1.0, 600.0, "s", lo_open=True)
DESIRED_STIFFNESS = Range(0.0, 1e6, "N/m", lo_open=True)
DESIRED_DAMPING = Range(0.0, 1e5, "N s/m")
WORKERS = Range(1, 4096, "", integer=True)  # a study's worker processes


def check_in_limits(arm: Arm, qs: Sequence[NDArray[np.float64]], what: str = "waypoint") -> None:
    """Raise a one-line ValueError if a configuration is outside the joint limits."""
    import numpy as np

    lo, hi = arm.joint_limits
    for k, w in enumerate(qs):
        bad = (w < lo - 1e-12) | (w > hi + 1e-12)
        if bad.any():
            j = int(np.argmax(bad))
            raise ValueError(
                f"{what} {k + 1}: {arm.joint_names[j]} = {w[j]:.6f} rad ({math.degrees(w[j]):.4f} deg) is outside "
                f"[{lo[j]:.6f}, {hi[j]:.6f}] rad"
            )
