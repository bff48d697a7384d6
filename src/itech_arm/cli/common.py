"""Shared command-line plumbing: options, output (text or ``--json``), exit codes."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

# Exit codes: 0 success; 1 the run finished but missed a target or failed at run time; 2 bad input or usage;
# 3 a pose or path is unreachable; 130 interrupted (Ctrl-C).
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_UNREACHABLE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def add_arm(p: argparse.ArgumentParser) -> None:
    """``--arm FILE``: a description file instead of the shipped I-TECH arm."""
    p.add_argument("--arm", metavar="FILE", help="arm description file (TOML); default: the shipped I-TECH arm")


def add_json(p: argparse.ArgumentParser) -> None:
    """``--json``: machine-readable output on stdout."""
    p.add_argument("--json", action="store_true", help="print machine-readable JSON instead of text")


def load_arm(args: argparse.Namespace) -> Any:
    """The arm named by ``--arm`` (or the default)."""
    from itech_arm.arm import Arm

    return Arm.from_file(args.arm) if getattr(args, "arm", None) else Arm.default()


def angles(values: Sequence[float] | None, deg: bool, what: str = "q") -> list[float] | None:
    """Six joint angles from the command line, converted from degrees when ``--deg``."""
    if values is None:
        return None
    if len(values) != 6:
        raise ValueError(f"{what} needs 6 joint values, got {len(values)}")
    return [math.radians(v) for v in values] if deg else list(values)


def emit(args: argparse.Namespace, data: Any, text: Callable[[Any], str]) -> None:
    """Print ``data`` as JSON with ``--json``, else as ``text(data)``."""
    if getattr(args, "json", False):
        from itech_arm.run.rundir import to_jsonable

        print(json.dumps(to_jsonable(data), indent=2))
    else:
        print(text(data))


def table(header: Sequence[str], rows: Sequence[Sequence[Any]], fmt: str = "{:>10.4f}") -> str:
    """A plain text table with right-aligned numeric cells."""

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return fmt.format(v)
        return f"{v!s:>10}"

    widths = [max(10, len(h)) for h in header]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))]
    for r in rows:
        lines.append("  ".join(cell(v).rjust(w) for v, w in zip(r, widths, strict=True)))
    return "\n".join(lines)


def wrote(d: dict[str, Any]) -> list[str]:
    """The "wrote FILES" line of a run's text output (none if the run wrote nothing)."""
    return ["wrote " + ", ".join(d["files"])] if d.get("files") else []


def fail(msg: str) -> None:
    """Print one error line to stderr."""
    print(f"itech-arm: error: {msg}", file=sys.stderr)
