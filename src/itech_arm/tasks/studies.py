"""Studies across the application stage: shapes of several sizes in several regions of the workspace (Section
5.1.4), and an unknown surface normal (beyond the paper)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from itech_arm.arm import Arm
from itech_arm.model.description import ArmDescription
from itech_arm.run.cases import Case, StudyInterrupted, arm_of, run_study
from itech_arm.run.demo_file import Recording
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.sim.plate import Still
from itech_arm.tasks.apply import ApplySetup, apply
from itech_arm.tasks.demonstrations import Demonstration, star, word
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

REGIONS = {"centre": (0.0, 0.0), "upper left": (-0.07, 0.07), "lower right": (0.07, -0.07)}


def study_regions(
    arm: Arm,
    *,
    out: str | Path,
    sizes: tuple[str, ...] = ("small", "large"),
    regions: tuple[str, ...] = tuple(REGIONS),
    shapes: tuple[str, ...] = ("word", "star"),
    progress: bool = False,
    workers: int | None = 1,
    cluster: str | None = None,
) -> dict[str, Any]:
    """Teach, learn (K = 1) and write on the moving plate (probe 5 s) every shape x size x region; the paper
    reports that learning and application stayed at the same level across them. One case per shape x size x
    region (:func:`~itech_arm.run.cases.run_cases`: ``workers`` processes or a Dask ``cluster``)."""
    o = prepare_out(out)
    cases = []
    for shape in shapes:
        for size in sizes:
            for region in regions:
                if region not in REGIONS:
                    raise ValueError(f"unknown region {region!r}; choose among {', '.join(REGIONS)}")
                demo = _shape(shape, size).placed(REGIONS[region])
                tag = f"{shape}_{size}_{region.replace(' ', '_')}"
                cases.append(Case(tag, region_case, (arm.description, demo, shape, size, region), out=o / tag))

    def summarize(done: dict[str, Any], stop: StudyInterrupted | None) -> dict[str, Any]:
        summary: dict[str, Any] = {"rows": [done[c.key] for c in cases if c.key in done]}
        if stop is not None:
            summary["interrupted"] = {"cases_done": len(done), "cases": len(cases)}
            stop.summary = o / "study_regions.json"
        write_json(o / "study_regions.json", {**summary, "run": run_info("study regions")})
        return summary

    where = {"workers": workers, "cluster": cluster, "progress": progress, "preload": ("scipy.signal",)}
    return run_study(cases, summarize, label="study regions", **where)


def region_case(
    description: ArmDescription, demo: Demonstration, shape: str, size: str, region: str, *, out: Path
) -> dict[str, Any]:
    """One shape x size x region: taught, learned (K = 1) and written on the moving plate; its row."""
    arm = arm_of(description)
    rec, _ = teach(arm, TeachSetup(demo))
    learned, m2 = learn(arm, rec, LearnSetup(K=1.0), out=out / "learn")
    m3 = apply(arm, learned, ApplySetup(probe=5.0), out=out / "apply")
    return {
        "shape": shape,
        "size": size,
        "region": region,
        "learned_error_pct": 100 * m2["mean_relative_error"],
        "inplane_rms_mm": m3["inplane_rms_mm"],
        "force_rms_error_pct": m3["force_rms_error_pct"],
        "recontact_peak_ratio": m3["recontact_peak_ratio"],
    }


def _shape(shape: str, size: str) -> Demonstration:
    big = size == "large"
    if shape == "word":
        return word("ITECH", height=0.045 if big else 0.02)
    if shape == "star":
        return star(radius=0.08 if big else 0.035)
    raise ValueError(f"unknown shape {shape!r}; choose word or star")


def study_normal(
    arm: Arm,
    learned: Recording,
    *,
    out: str | Path,
    progress: bool = False,
    workers: int | None = 1,
    cluster: str | None = None,
) -> dict[str, Any]:
    """Beyond the paper: an unknown surface normal. The known-normal controller (told the taught normal) against
    the estimating one, on a plate tilted by 20 deg and on one tilting slowly (0.6 deg/s up to 20 deg) during the
    task; ``study_normal.json`` and one run directory per case (the cases in ``workers`` processes or on a Dask
    ``cluster``)."""
    o = prepare_out(out)
    plates = [
        ("tilted 20 deg", math.radians(20.0), 0.0),
        ("tilting 0.6 deg/s", 0.0, math.radians(0.6)),
    ]
    cases = []
    for name, tilt, rate in plates:
        for est in (False, True):
            tag = f"{'tilt' if rate == 0 else 'tilting'}_{'estimated' if est else 'known'}"
            cases.append(Case(tag, normal_case, (arm.description, learned, name, tilt, rate, est), out=o / tag))

    def summarize(done: dict[str, Any], stop: StudyInterrupted | None) -> dict[str, Any]:
        summary: dict[str, Any] = {
            "rows": [done[c.key] for c in cases if c.key in done],
            "targets": {"inplane_rms_mm": 1.0, "force_rms_error_pct": 10.0, "recontact_peak_ratio": 2.0},
        }
        if stop is not None:
            summary["interrupted"] = {"cases_done": len(done), "cases": len(cases)}
            stop.summary = o / "study_normal.json"
        write_json(o / "study_normal.json", {**summary, "run": run_info("study normal")})
        return summary

    where = {"workers": workers, "cluster": cluster, "progress": progress}
    return run_study(cases, summarize, label="study normal", **where)


def normal_case(
    description: ArmDescription,
    learned: Recording,
    name: str,
    tilt: float,
    rate: float,
    estimate: bool,
    *,
    out: Path,
) -> dict[str, Any]:
    """One plate (tilted by ``tilt`` rad, or tilting at ``rate`` rad/s), the normal known or estimated; its row."""
    setup = ApplySetup(Still(), probe=5.0, tilt=tilt, tilt_rate=rate, estimate_normal=estimate)
    m = apply(arm_of(description), learned, setup, out=out)
    return {
        "case": name,
        "normal": "estimated" if estimate else "known (taught)",
        "inplane_rms_mm": m["inplane_rms_mm"],
        "force_rms_error_pct": m["force_rms_error_pct"],
        "recontact_peak_ratio": m["recontact_peak_ratio"],
        "out_of_contact_pct": m["out_of_contact_pct"],
        "normal_error_deg_final": m["normal_error_deg_final"],
    }
