"""The architecture's one rule: data flows one way, and a lower layer never imports a higher one.

Layers, bottom to top (README, "Layout"): the description file (``model``) and plain helpers; pure computation
(``kinematics``, the joint profiles of ``trajectory``, ``dynamics``); the ``Arm`` facade, and Cartesian paths,
which use its IK; the ``Robot`` interface; controllers (``control``) beside the backends (``sim``,
``hardware``), which never import each other; run infrastructure (``run``); ``tasks``; ``cli``. Imports inside
functions count as much as those at the top of a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "itech_arm"

# rank of each top-level part of the package; a module may import only parts of a lower rank, or its own part
RANK = {
    "model": 0, "files": 0, "checks": 0, "bounds": 0, "compiled": 0, "addressed": 0,
    "kinematics": 1, "trajectory": 1, "dynamics": 2, "arm": 3, "trajectory.cartesian": 4,
    "robot": 4,
    "control": 5, "sim": 5, "hardware": 5,
    "run": 6, "tasks": 7, "cli": 8,
}  # fmt: skip
SIBLINGS = {"control", "sim", "hardware"}  # same rank, and none of them may import another


def _part(module: str) -> str | None:
    """The layer's key for a module name: its most specific entry in RANK (``trajectory.cartesian`` before
    ``trajectory``), or None outside the package."""
    parts = module.split(".")
    if parts[0] != "itech_arm" or len(parts) < 2:
        return None
    two = ".".join(parts[1:3])
    return two if two in RANK else parts[1]


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__main__.py")


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_imports_a_higher_layer(path: Path) -> None:
    rel = path.relative_to(PACKAGE)
    if rel.parts[0] == "__init__.py":
        return  # the package's own facade re-exports the public API
    own = _part("itech_arm." + ".".join(rel.with_suffix("").parts))
    assert own in RANK, f"{rel}: no layer; add it to RANK"
    for line, module in _imports(path):
        other = _part(module)
        if other is None or other == own or module == "itech_arm":
            continue
        assert other in RANK, f"{rel}:{line} imports {module}, which has no layer"
        where = f"{rel}:{line}: {own} (layer {RANK[own]}) imports {module} (layer {RANK[other]})"
        assert RANK[other] <= RANK[own], where
        assert not (own in SIBLINGS and other in SIBLINGS), where + ": siblings never import each other"


def test_the_rule_catches_an_upward_import(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from itech_arm.tasks.apply import apply\n")
    assert _imports(bad) == [(2, "itech_arm.tasks.apply")]
    assert RANK[_part("itech_arm.tasks.apply") or ""] > RANK["control"]
