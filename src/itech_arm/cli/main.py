"""``itech-arm``: entry point. Each command group lives in its own module and registers its subcommands."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from itech_arm.cli import analyze as analyze_cli
from itech_arm.cli import apply as apply_cli
from itech_arm.cli import arm as arm_cli
from itech_arm.cli import common
from itech_arm.cli import hardware as hardware_cli
from itech_arm.cli import identify as identify_cli
from itech_arm.cli import sim as sim_cli
from itech_arm.cli import teach as teach_cli

GROUPS = (arm_cli, analyze_cli, sim_cli, teach_cli, apply_cli, hardware_cli, identify_cli)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser."""
    from itech_arm import __version__

    p = argparse.ArgumentParser(
        prog="itech-arm",
        description="The I-TECH 6-DOF humanoid arm: kinematics, dynamics, simulation, kinesthetic teaching, "
        "force control and the hardware path.",
    )
    p.add_argument("--version", action="version", version=f"itech-arm {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for group in GROUPS:
        group.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (see :mod:`itech_arm.cli.common`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from itech_arm.kinematics.inverse import UnreachableError

    try:
        code = args.func(args)
    except UnreachableError as exc:
        common.fail(str(exc))
        return common.EXIT_UNREACHABLE
    except (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        common.fail(str(exc))
        return common.EXIT_USAGE
    except KeyboardInterrupt:
        common.fail("interrupted")
        return common.EXIT_INTERRUPTED
    except OSError as exc:
        common.fail(str(exc))
        return common.EXIT_FAILED
    except Exception as exc:  # a bug: one line for the user, the traceback with ITECH_ARM_DEBUG=1
        if os.environ.get("ITECH_ARM_DEBUG"):
            raise
        common.fail(f"internal error: {type(exc).__name__}: {exc} (set ITECH_ARM_DEBUG=1 for the traceback)")
        return common.EXIT_FAILED
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
