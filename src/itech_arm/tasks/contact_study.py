"""``itech-arm study contact``: the contact controller across plates it knows nothing about, and across delays.

The study is a list of independent cases (:class:`ContactCase`, plain frozen dataclasses: picklable, every seed
explicit) and one function that runs a case and returns its metrics (:func:`run_case`), so that the cases can
run in parallel processes (``--workers``). Each case replays a learned task (taught and learned once per shape,
K = 1, on a still plate, and stored under the study's directory) with :func:`~itech_arm.tasks.apply.apply`.

Sweeps:

* ``plates``: sinusoidal plates of 10-40 mm amplitude at 0.5-4 rad/s with normal speeds up to 60 mm/s, at four
  phases, from the word and the star, without a probe (the first touch is the first stroke's);
* ``delays``: the default moving plate with the F/T reading or the command delayed by 0-8 ms at 1 kHz, the
  control rate lowered to 500 and 250 Hz, and the bus-like case (250 Hz, 2 ms + 2 ms, 1 ms jitter);
* ``plates-extra``: a sum of two sinusoids, a recorded motion, the tilted (20 deg) and tilting plates with the
  normal estimated.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from itech_arm.arm import Arm
from itech_arm.run.cases import Case, StudyInterrupted, run_study
from itech_arm.run.demo_file import load
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.sim.bus import BusTiming
from itech_arm.sim.plate import PlateMotion, Sine, SumOfSines
from itech_arm.tasks.apply import ApplySetup, apply, missed_targets
from itech_arm.tasks.demonstrations import star, word
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

SHAPES = ("word", "star")
SWEEPS = ("plates", "delays", "plates-extra")


@dataclass(frozen=True)
class ContactCase:
    """One run of the study: the shape, the plate (``sine``: amplitude (m), frequency (rad/s) and phase (rad);
    ``sines``: two sinusoids, the second half as large at 2.3 times the frequency), the probe (s), the bus (Hz,
    s), the plate's tilt (rad, rad/s) and whether the normal is estimated, and the seed."""

    name: str
    shape: str = "word"
    plate: str = "sine"
    amplitude: float = 0.030
    omega: float = 2.0
    phase: float = 0.0
    probe: float = 0.0
    rate: float = 1000.0
    ft_delay: float = 0.0
    command_delay: float = 0.0
    jitter: float = 0.0
    tilt: float = 0.0
    tilt_rate: float = 0.0
    estimate_normal: bool = False
    seed: int = 2

    def motion(self) -> PlateMotion:
        """The plate's motion."""
        if self.plate == "sines":
            return SumOfSines((self.amplitude, self.amplitude / 2), (self.omega, 2.3 * self.omega), (self.phase, 0.0))
        return Sine(amplitude=self.amplitude, omega=self.omega, phase=self.phase)

    def bus(self) -> BusTiming:
        """The loop's timing."""
        return BusTiming(self.rate, self.ft_delay, self.command_delay, self.jitter, seed=self.seed)

    def setup(self) -> ApplySetup:
        """The application run of this case."""
        return ApplySetup(
            self.motion(),
            probe=self.probe,
            tilt=self.tilt,
            tilt_rate=self.tilt_rate,
            estimate_normal=self.estimate_normal,
            bus=self.bus(),
            seed=self.seed,
        )


def plate_cases(shapes: Sequence[str] = SHAPES, phases: int = 4) -> list[ContactCase]:
    """Sinusoidal plates, 10-40 mm and 0.5-4 rad/s with normal speed a w up to 60 mm/s, at ``phases`` phases."""
    # the fastest (60 mm/s) first, so that a limited run (--limit) covers the hardest; three slow plates, whose
    # first stroke sees about a fifth of the period (20 mm at 0.5 rad/s: where the word's sinusoid was not trusted
    # until its third stroke before the fit's own uncertainty counted, SurfaceObserver's trust_std)
    plates = [
        (0.040, 1.5),
        (0.030, 2.0),
        (0.015, 4.0),
        (0.020, 3.0),
        (0.010, 4.0),
        (0.040, 0.5),
        (0.020, 0.5),
        (0.010, 0.5),
    ]
    out = []
    for shape in shapes:
        for a, w in plates:
            for i in range(phases):
                ph = 2.0 * math.pi * i / phases
                out.append(
                    ContactCase(
                        f"{shape} {a * 1e3:g} mm {w:g} rad/s phase {math.degrees(ph):.0f}", shape, "sine", a, w, ph
                    )
                )
    return out


def delay_cases(shape: str = "word") -> list[ContactCase]:
    """The default moving plate (30 mm, 2 rad/s, probe 5 s) with each path delayed, the rate lowered, and the
    bus-like case."""
    out = [ContactCase("no delay", shape, probe=5.0)]
    for ms in (1, 2, 4, 6, 8):
        out.append(ContactCase(f"F/T {ms} ms", shape, probe=5.0, ft_delay=ms * 1e-3))
        out.append(ContactCase(f"command {ms} ms", shape, probe=5.0, command_delay=ms * 1e-3))
    for hz in (500.0, 250.0):
        out.append(ContactCase(f"{hz:g} Hz", shape, probe=5.0, rate=hz))
    out.append(
        ContactCase(
            "250 Hz, 2 + 2 ms, jitter 1 ms",
            shape,
            probe=5.0,
            rate=250.0,
            ft_delay=0.002,
            command_delay=0.002,
            jitter=0.001,
        )
    )
    out.append(
        ContactCase(
            "250 Hz, 4 + 4 ms, jitter 2 ms",
            shape,
            probe=5.0,
            rate=250.0,
            ft_delay=0.004,
            command_delay=0.004,
            jitter=0.002,
        )
    )
    return out


def extra_plate_cases(shape: str = "word") -> list[ContactCase]:
    """Plates that are not one sinusoid, and tilted ones with the normal estimated."""
    return [
        ContactCase("two sinusoids 20+10 mm, 1.3 + 3.0 rad/s", shape, "sines", 0.020, 1.3, probe=5.0),
        ContactCase("two sinusoids 15+7.5 mm, 2 + 4.6 rad/s", shape, "sines", 0.015, 2.0, probe=5.0),
        ContactCase("tilted 20 deg, 30 mm 2 rad/s", shape, probe=5.0, tilt=math.radians(20.0), estimate_normal=True),
        ContactCase(
            "tilting 0.6 deg/s, still",
            shape,
            "sine",
            0.0,
            2.0,
            probe=5.0,
            tilt_rate=math.radians(0.6),
            estimate_normal=True,
        ),
    ]


def cases_for(sweep: str, shapes: Sequence[str] = SHAPES) -> list[ContactCase]:
    """The cases of one sweep (see the module docstring)."""
    if sweep == "plates":
        return plate_cases(shapes)
    if sweep == "delays":
        return delay_cases(shapes[0])
    if sweep == "plates-extra":
        return extra_plate_cases(shapes[0])
    raise ValueError(f"unknown sweep {sweep!r}; choose among {', '.join(SWEEPS)}")


def learned_path(root: str | Path, shape: str) -> Path:
    """Where the study keeps the learned task of ``shape``."""
    return Path(root) / f"learned_{shape}" / "learned.npz"


def prepare_learned(arm: Arm, root: str | Path, shapes: Sequence[str], progress: bool = False) -> None:
    """Teach and learn (K = 1, still plate) every shape not already under ``root``."""
    for shape in shapes:
        if learned_path(root, shape).exists():
            continue
        demo = word("ITECH") if shape == "word" else star()
        rec, _ = teach(arm, TeachSetup(demo), progress=progress)
        learn(arm, rec, LearnSetup(K=1.0), out=learned_path(root, shape).parent, progress=progress)


def run_case(case: ContactCase, root: str | Path, arm_file: str | None = None) -> dict[str, Any]:
    """Run one case on the learned task under ``root``; returns its figures and targets (a picklable dict)."""
    arm = Arm.from_file(arm_file) if arm_file else Arm.default()
    learned = load(learned_path(root, case.shape))
    m = apply(arm, learned, case.setup())
    ft = m["first_touch"]
    return {
        "case": asdict(case),
        "inplane_rms_mm": m["inplane_rms_mm"],
        "force_rms_error_pct": m["force_rms_error_pct"],
        "recontact_peak_ratio": m["recontact_peak_ratio"],
        "later_contact_peak_ratio": m["later_contact_peak_ratio"],
        "peak_force_N": m["peak_force_N"],
        "first_touch_peak_N": ft.get("peak_N", float("inf")),
        "first_touch_closing_mm_s": ft.get("closing_speed_mm_s", float("nan")),
        "first_touch_bound_N": ft.get("bound_N", float("nan")),
        "first_touch_bound_ratio": ft.get("bound_ratio", float("inf")),
        "first_touch_bound_at_delay_N": ft.get("bound_at_delay_N", ft.get("bound_N", float("nan"))),
        "approach_s": ft.get("approach_s", float("inf")),
        "out_of_contact_s": m["out_of_contact_s"],
        "torque_saturation_s": m["torque_saturation_s"],
        "observer_mode": m["surface_observer"]["mode"],
        "missed": missed_targets(m),
    }


def study_contact(
    arm: Arm,
    *,
    out: str | Path,
    sweep: str = "plates",
    shapes: Sequence[str] = SHAPES,
    cases: Sequence[ContactCase] | None = None,
    workers: int = 1,
    arm_file: str | None = None,
    progress: bool = False,
    on_case: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run a sweep's cases (``workers`` processes, :func:`~itech_arm.run.cases.run_study`: a worker that dies
    and Ctrl-C are handled as in every study, the partial summary written); ``study_contact_SWEEP.json`` holds
    every row and the worst of each figure. ``on_case`` sees each row, in the cases' order, once all ran."""
    o = prepare_out(out)
    todo = list(cases) if cases is not None else cases_for(sweep, shapes)
    prepare_learned(arm, o, sorted({c.shape for c in todo}), progress=progress)
    jobs = [Case(c.name, run_case, (c, o, arm_file)) for c in todo]

    def summarize(done: dict[str, Any], stop: StudyInterrupted | None) -> dict[str, Any]:
        rows = [done[j.key] for j in jobs if j.key in done]
        if on_case:
            for r in rows:
                on_case(r)
        summary = _summary(sweep, rows)
        if stop is not None:
            summary["interrupted"] = {"cases_done": len(done), "cases": len(jobs)}
            stop.summary = o / f"study_contact_{sweep}.json"
        write_json(o / f"study_contact_{sweep}.json", {**summary, "run": run_info("study contact", sweep=sweep)})
        return summary

    return run_study(jobs, summarize, workers=workers, progress=progress, label="study contact")


def _summary(sweep: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The rows, the worst of each figure and how many cases met every target."""
    keys = (
        "inplane_rms_mm",
        "force_rms_error_pct",
        "recontact_peak_ratio",
        "later_contact_peak_ratio",
        "peak_force_N",
        "first_touch_peak_N",
        "first_touch_bound_ratio",
        "approach_s",
    )
    worst = {}
    for key in keys:
        vals = [r[key] for r in rows]
        i = int(np.nanargmax(vals)) if rows else 0
        worst[key] = {"value": vals[i], "case": rows[i]["case"]["name"]} if rows else None
    return {
        "sweep": sweep,
        "rows": rows,
        "worst": worst,
        "cases": len(rows),
        "cases_meeting_every_target": sum(1 for r in rows if not r["missed"]),
    }
