"""The hardware-in-the-loop scene with the tasks' virtual operator in it: :func:`scene_plant` is the plant that
``driver-sim --plant scene`` puts behind the six emulated drives (:class:`~itech_arm.run.hil_plant.ScenePlant`),
and the operator's plan travels to it as a file (:func:`save_plan`, :func:`load_plan`).

The task side is the ``hil`` backend (:mod:`itech_arm.run.backend`, :mod:`itech_arm.run.hil_stack`): a teaching
task puts its plan in the stack's directory (:func:`operator_plan`) and names it in the scenario it loads.
"""

from __future__ import annotations

import io
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from itech_arm.arm import Arm
from itech_arm.files import atomic_open
from itech_arm.run.hil_plant import Operator, ScenePlant
from itech_arm.run.hil_stack import HilStack
from itech_arm.sim import SimRobot
from itech_arm.tasks.demonstrations import HandPlan
from itech_arm.tasks.virtual_operator import HandGains, VirtualOperator


def save_plan(path: Path, plan: HandPlan) -> None:
    """The operator's plan, for the plant (:func:`load_plan`), written atomically."""
    buf = io.BytesIO()
    arrays: dict[str, Any] = {f.name: np.asarray(getattr(plan, f.name)) for f in fields(HandPlan)}
    np.savez(buf, **arrays)
    with atomic_open(path, "wb") as f:
        f.write(buf.getvalue())


def operator_plan(stack: HilStack, plan: HandPlan) -> Path:
    """Save the operator's ``plan`` in the hil ``stack``'s directory for its plant; returns the file."""
    path = stack.truth_file("plan").with_name(f"plan-{id(plan):x}.npz")
    save_plan(path, plan)
    return path


def load_plan(path: str | Path) -> HandPlan:
    """The operator's plan saved by :func:`save_plan`."""
    with np.load(path) as z:
        return HandPlan(**{f.name: np.asarray(z[f.name]) for f in fields(HandPlan)})


def virtual_operator(entry: dict[str, Any], arm: Arm, sim: SimRobot) -> tuple[Operator, float]:
    """A scenario's ``operator`` entry (``{"plan": FILE, "hand": {...}}``) as the virtual operator on the plant's
    simulator, and the plan's period (s)."""
    plan = load_plan(entry["plan"])
    period = float(plan.t[1] - plan.t[0]) if len(plan.t) > 1 else sim.dt
    return VirtualOperator(arm, plan, sim, HandGains(**entry.get("hand", {}))), period


def scene_plant(arm: Arm, dt: float = 1e-3) -> ScenePlant:
    """The scene plant of ``arm`` (the simulated arm's true description) at the drives' loop period ``dt`` (s),
    its scenarios able to carry the virtual operator."""
    return ScenePlant(arm, dt, operator=virtual_operator)
