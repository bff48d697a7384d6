"""run/warmup.py: every kernel a task's loop calls is compiled (or loaded) before the loop, so that a fresh
install's first run on the arm does not stall a control tick past the drives' watchdog.

On a cold cache, before it: ``apply --backend hil`` stopped with "drive 1 faulted: watchdog" on every first run
from a new checkout (the first tick compiled for 14.9 s, the first contact 0.85 s, the observer's first refit
3.9 s). The test counts compilations, not time: in a fresh process, after :func:`load_kernels`, a short teach,
learn, apply (100 Hz with delays, so the predicting paths run) and impedance circle must add no compiled
overload to any kernel of the package."""

from __future__ import annotations

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import sys
    import numba
    from numba.core.registry import CPUDispatcher

    from itech_arm import Arm
    from itech_arm.run.warmup import load_kernels
    from itech_arm.sim import Sine
    from itech_arm.sim.bus import BusTiming
    from itech_arm.tasks.apply import ApplySetup, apply
    from itech_arm.tasks.demonstrations import word
    from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run
    from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

    def compiled():
        seen = {}
        for name, module in list(sys.modules.items()):
            if name.startswith("itech_arm"):
                for attr, obj in vars(module).items():
                    if isinstance(obj, CPUDispatcher):
                        seen[f"{name}.{attr}"] = len(obj.overloads)
        return seen

    arm = Arm.default()
    load_kernels(arm)
    before = compiled()
    rec, _ = teach(arm, TeachSetup(word("I"), rate=100.0))
    bus = BusTiming(rate=100.0, ft_delay=0.003, command_delay=0.01)
    learned = learn(arm, rec, LearnSetup(K=1.0, bus=bus))[0]
    apply(arm, learned, ApplySetup(plate=Sine(amplitude=0.01, omega=2.0), probe=1.0, bus=bus))
    impedance_run(arm, CircleSetup(plate="sine", duration=2.5, plate_start=1.0, plate_stop=2.0, rate=100.0, bus=bus))
    after = compiled()
    grown = {k: (before.get(k, 0), n) for k, n in after.items() if n > before.get(k, 0)}
    print("kernels", len(after), "grown", grown)
    """
)


def test_every_kernel_a_tasks_loop_calls_is_compiled_before_the_loop() -> None:
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    line = [s for s in out.stdout.splitlines() if s.startswith("kernels")][-1]
    count = int(line.split()[1])
    assert count > 20, line  # (the scan found the package's kernels)
    assert line.endswith("grown {}"), line
