"""``itech-arm``: entry point. Each command lives in the module named after it and registers its subcommands:
:mod:`.arm` (model, fk, ik, plan, export), :mod:`.analyze`, :mod:`.sim` (track, view, excite, collide),
:mod:`.teach` (teach, learn), :mod:`.study`, :mod:`.apply` (apply, impedance, demo), :mod:`.identify`,
:mod:`.hardware` (driver, driver-sim, mdport, ft-sim, ft).

The exit codes are the README's: 0 ok, 1 a run failed or missed its target, 2 bad input, 3 unreachable,
130 interrupted. Every error is one line on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from itech_arm.cli import common

# The command modules (under itech_arm.cli) in the order of the help, with the commands each registers. Running a
# command imports and registers its own module only, --version none; the top-level help and a command line that
# names no known command build the whole parser (tests/test_cli_startup.py checks this table against the modules).
GROUPS: dict[str, tuple[str, ...]] = {
    "arm": ("model", "fk", "ik", "plan", "export"),
    "analyze": ("analyze",),
    "sim": ("sim",),
    "teach": ("teach", "learn"),
    "study": ("study",),
    "apply": ("apply", "impedance", "demo"),
    "hardware": ("driver", "driver-sim", "mdport", "ft-sim", "ft"),
    "identify": ("identify",),
}


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser: the whole of it, or with ``argv`` that starts with a command, the parser of that
    command's module alone (the same subcommand parser, without importing the other modules)."""
    import importlib

    from itech_arm import __version__

    p = common.Parser(
        prog="itech-arm",
        description="The I-TECH 6-DOF humanoid arm: kinematics, dynamics, simulation, kinesthetic teaching, "
        "force control and the hardware path.",
    )
    p.add_argument("--version", action="version", version=f"itech-arm {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _groups(argv):
        importlib.import_module(f"itech_arm.cli.{name}").register(sub)
    return p


def _groups(argv: Sequence[str] | None) -> list[str]:
    """The modules :func:`build_parser` registers: the named command's, none for ``--version`` first, or (no
    command first, another option before it, an unknown one) every module.

    >>> _groups(["fk", "0", "1"]), _groups(["driver-sim", "--help"]), len(_groups(["--help"])), len(_groups(["x"]))
    (['arm'], ['hardware'], 8, 8)
    >>> _groups(["--version", "fk"]), len(_groups(["--help", "--version"]))
    ([], 8)
    """
    command = next(iter(argv), None) if argv is not None else None
    if command == "--version":  # it prints and exits before any command is looked at
        return []
    owner = [name for name, commands in GROUPS.items() if command in commands]
    return owner or list(GROUPS)


def _warning(message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None) -> None:
    """Warnings (numpy's among them) as one line without a source path."""
    print(f"itech-arm: warning: {message}", file=sys.stderr)


def _interrupted(exc: KeyboardInterrupt) -> None:
    """What Ctrl-C kept, and the command that carries on from it."""
    from itech_arm.run.cases import StudyInterrupted
    from itech_arm.tasks.teaching_session import SessionInterrupted

    if isinstance(exc, StudyInterrupted):
        kept = f"; {exc.summary} sums them up" if exc.summary is not None else ""
        common.fail(
            f"interrupted: {len(exc.done)} of {exc.total} cases finished and their run directories are complete"
            f"{kept}; the others were stopped (run the command again for them)"
        )
    elif isinstance(exc, SessionInterrupted) and exc.journal is not None:
        run_dir = exc.journal.parent
        common.fail(
            f"interrupted after {exc.ran_s:.1f} s of the {exc.planned_s:.1f} s session; the journal {exc.journal} "
            f"keeps {exc.kept_s:.1f} s: `itech-arm learn {run_dir}` learns from it, or run the command again"
        )
    elif getattr(exc, "kept", None):
        common.fail(f"interrupted: the ticks recorded until then are kept in {_kept(exc)}; run the command again")
    else:
        common.fail("interrupted: nothing was kept (a run writes its files when it finishes); run the command again")


def _kept(exc: BaseException) -> str:
    """The files a stopped run kept (:func:`~itech_arm.run.timeseries.kept_on_stop`), for the error line."""
    files = [Path(f) for f in getattr(exc, "kept", ())]
    return f"{files[0].parent}/ ({', '.join(f.name for f in files)})" if files else ""


def _terminated(signum: int, frame: Any) -> None:
    """SIGTERM (a service manager, a container's stop, ``timeout``) taken as Ctrl-C: the robot's context holds the
    arm, a stopped loop keeps its ticks, every process the command started is stopped, exit 130. Python's default
    ends the process at once: no hold, nothing kept, the hil stack's files left behind."""
    raise KeyboardInterrupt


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """:func:`_terminated` as the SIGTERM handler while a command runs (the main thread only), the previous one
    after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (see :mod:`itech_arm.cli.common`)."""
    with _sigterm_as_interrupt():
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    # The arm's matrices are 6x6 and a study's workers are processes: OpenBLAS's thread pool only costs start-up
    # (0.1 s of numpy's 0.3 s import here) and oversubscribes the cores. Set before numpy is first imported; a
    # value the user set wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with warnings.catch_warnings():
        warnings.showwarning = _warning
        try:
            argv = sys.argv[1:] if argv is None else list(argv)
            args = build_parser(argv).parse_args(argv)
            out = getattr(args, "out", None)
            if out is not None and isinstance(out, str | Path) and getattr(args, "checks_out", True):
                common.check_writable(out)
            try:
                code = args.func(args)
            finally:
                common.RESOURCES.close()  # the processes a command started (the hil stack)
        except (_unreachable_error(), common.ServiceUnreachableError) as exc:
            common.fail(str(exc))
            return common.EXIT_UNREACHABLE
        except (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
            common.fail(str(exc))
            return common.EXIT_USAGE
        except KeyboardInterrupt as exc:
            _interrupted(exc)
            return common.EXIT_INTERRUPTED
        except BrokenPipeError:  # the reader left (`itech-arm plan ... | head`): stop quietly, as a shell tool does
            _discard_stdout()
            return common.EXIT_BROKEN_PIPE
        except OSError as exc:  # (an emergency stop's: what the loop recorded until then kept beside it)
            kept = f" (the ticks recorded until then are kept in {_kept(exc)})" if getattr(exc, "kept", None) else ""
            common.fail(f"{exc}{kept}")
            return common.EXIT_FAILED
        except Exception as exc:  # a bug: one line for the user, the traceback with ITECH_ARM_DEBUG=1
            if os.environ.get("ITECH_ARM_DEBUG"):
                raise
            common.fail(f"internal error: {type(exc).__name__}: {exc} (set ITECH_ARM_DEBUG=1 for the traceback)")
            return common.EXIT_FAILED
    return int(code or 0)


def _unreachable_error() -> type[Exception]:
    """The kinematics' UnreachableError (exit code 3), looked up only once the kinematics are loaded: a command
    that never imported them (``--help``, ``--version``, the hardware daemons) cannot have raised it, and
    starts without numpy."""
    inverse = sys.modules.get("itech_arm.kinematics.inverse")
    error: type[Exception] = common.ServiceUnreachableError if inverse is None else inverse.UnreachableError
    return error


def _discard_stdout() -> None:
    """Point stdout at /dev/null so that Python's final flush does not fail again on the closed pipe."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
