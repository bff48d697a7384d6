"""Shared command-line plumbing: the parser (one-line errors, defaults in every help), options checked before
any work starts (numbers within their range, joint counts, writable output folders), output (text or
``--json``) and exit codes.

Every command's handler parses, checks, calls one task and ends with :func:`finish`: the text or JSON, and
the exit code its targets give. Messages here phrase the flags; the tasks below speak in domain words.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from itech_arm.bounds import Range

# Exit codes: 0 success; 1 the run finished but missed a target or failed at run time; 2 bad input or usage;
# 3 a pose or path is unreachable; 130 interrupted (Ctrl-C).
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_UNREACHABLE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, as shell tools exit when their reader closes the pipe


class UsageError(ValueError):
    """A command line that cannot run (exit code 2); the message is one line."""


def fixed(value: float, digits: int = 6, width: int = 0) -> str:
    """``value`` in fixed point, never as ``-0.000000``: a value that rounds to zero prints as zero.

    >>> fixed(-4e-9), fixed(-0.0), fixed(-1.5e-3, 2), fixed(0.25, 3, 8)
    ('0.000000', '0.000000', '0.00', '   0.250')
    """
    v = round(float(value), digits) + 0.0  # + 0.0 turns -0.0 into 0.0
    return f"{v:{width}.{digits}f}"


def terminal_columns() -> int:
    """The terminal's width in columns, as argparse's help takes it from ``shutil.get_terminal_size()``:
    ``COLUMNS`` when it is a positive whole number, else the width of the terminal on ``sys.__stdout__``, else
    80. Here so that a parser is built without importing shutil (and zlib, bz2 and lzma with it), which argparse
    does for its first help formatter (it makes one for every option it adds): 3-4 ms of every start, for
    commands that write no file."""
    try:
        columns = int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        columns = 0
    if columns > 0:
        return columns
    stdout = sys.__stdout__
    if stdout is None:
        return 80
    try:
        return os.get_terminal_size(stdout.fileno()).columns or 80
    except (AttributeError, ValueError, OSError):
        return 80


class HelpFormatter(argparse.HelpFormatter):
    """Help with every option's default, unless its help text already gives it (the width as argparse's own,
    :func:`terminal_columns` less 2)."""

    def __init__(self, prog: str, *args: Any, **kwargs: Any) -> None:
        if len(args) < 3 and kwargs.get("width") is None:  # (indent_increment, max_help_position, width, ...)
            kwargs["width"] = terminal_columns() - 2
        super().__init__(prog, *args, **kwargs)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default is None
            or isinstance(default, bool)  # a switch: its help says what it does
            or (isinstance(default, list | tuple) and not default)  # repeatable, none given
            or default is argparse.SUPPRESS
            or action.option_strings == []
            or isinstance(action, argparse._HelpAction | argparse._VersionAction)
        ):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, list | tuple) else default
        return f"{text} (default: {shown})" if text else f"default: {shown}"


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (a :class:`UsageError`, exit code 2) instead of the usage
    text, and whose help shows defaults; its subcommands' parsers are of the same kind."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        if kwargs.get("formatter_class") in (None, argparse.HelpFormatter):
            kwargs["formatter_class"] = HelpFormatter
        elif kwargs.get("formatter_class") is argparse.RawDescriptionHelpFormatter:
            kwargs["formatter_class"] = RawDescriptionHelpFormatter
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message} (see --help)")


class RawDescriptionHelpFormatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written, defaults shown."""


# --- options --------------------------------------------------------------------------------------------------
def add_arm(p: argparse.ArgumentParser, what: str = "arm description file (TOML)") -> None:
    """``--arm FILE``: a description file instead of the shipped I-TECH arm."""
    p.add_argument("--arm", metavar="FILE", help=f"{what}; default: the shipped I-TECH arm")


def add_json(p: argparse.ArgumentParser) -> None:
    """``--json``: machine-readable output on stdout."""
    p.add_argument("--json", action="store_true", help="print machine-readable JSON (SI units) instead of text")


def add_out(p: argparse.ArgumentParser, default: str | None, writes: str = "the run's files") -> None:
    """``--out DIR``: the run directory (checked for writability before the run starts)."""
    where = f"default {default}" if default else "default: none written"
    p.add_argument("--out", metavar="DIR", default=default, help=f"run directory for {writes} ({where})")


def add_parallel(p: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--cluster ADDRESS``: where a study's cases run (:mod:`itech_arm.run.cases`)."""
    from itech_arm.run.cases import default_workers
    from itech_arm.tasks.ranges import WORKERS

    g = p.add_argument_group("where the cases run (the results are the same)")
    g.add_argument(
        "--workers", type=number(WORKERS, "worker processes"), default=None, metavar="N",
        help=f"cases in N parallel processes (default: every core, {default_workers()} here; 1: one after another)",
    )  # fmt: skip
    g.add_argument(
        "--cluster", metavar="ADDRESS", default=None,
        help="run the cases on a Dask cluster, its scheduler's address (e.g. tcp://10.0.0.5:8786; default: this "
        "machine); docs/speed.md says how",
    )  # fmt: skip


def run_study(study: Callable[[], Any]) -> Any:
    """Call a study; a cluster that does not answer is one line and exit code 3 (see :func:`finish`)."""
    from itech_arm.run.cases import ClusterUnreachableError

    try:
        return study()
    except ClusterUnreachableError as exc:
        raise ServiceUnreachableError(str(exc)) from None


class ServiceUnreachableError(Exception):
    """A cluster (or another service a command needs) does not answer: exit code 3."""


def add_realtime(p: argparse.ArgumentParser) -> None:
    """``--realtime``: pace the simulation to the wall clock."""
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")


def add_view(p: argparse.ArgumentParser, live: bool = True, background: bool | None = None) -> None:
    """``--no-rrd`` (no ``run.rrd``, the run's Rerun recording) and, with ``live``, ``--view [WHERE]`` (stream
    the run to a Rerun viewer while it goes). Call it after ``set_defaults(func=...)``: the command's handler
    then runs inside :func:`itech_arm.run.recording.session` (``background`` is its own: False for a study,
    whose cases record their run directories where they run, and whose worker processes are forked from a
    process without the recording process's thread)."""
    import functools

    p.add_argument("--no-rrd", action="store_true", help="write no run.rrd (the run's Rerun recording)")
    if live:
        p.add_argument(
            "--view", nargs="?", const="auto", metavar="WHERE",
            help="stream the run live to Rerun: the native viewer with a display, else the web viewer on a "
            "loopback port (its address is printed); WHERE: auto, native, web, or a viewer's address "
            "rerun+http://HOST:PORT/proxy",
        )  # fmt: skip
    handler = p.get_default("func")
    if handler is None:
        raise RuntimeError("add_view comes after the parser's set_defaults(func=...)")

    def recorded(args: argparse.Namespace) -> int:
        from itech_arm.run import recording

        view = getattr(args, "view", None)
        if view is not None and "://" in view and not view.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise UsageError(f"--view {view}: a viewer's address is rerun+http://HOST:PORT/proxy")
        with recording.session(rrd=not args.no_rrd, view=view, background=background) as address:
            if address is not None:
                note(f"live view: {address}")
            return int(handler(args) or 0)

    p.set_defaults(func=functools.update_wrapper(recorded, handler))


def add_bus(p: argparse.ArgumentParser, rate: bool = True) -> None:
    """``--rate --ft-delay --command-delay --jitter``: the control loop as the bus and the sensor stream make it
    (``rate=False``: the delays alone, for a command with a ``--rate`` of its own)."""
    from itech_arm.tasks.ranges import BUS_DELAY, BUS_RATE

    g = p.add_argument_group("bus and sensor timing (the physics keeps its own 1 ms step)")
    if rate:
        g.add_argument(
            "--rate", type=number(BUS_RATE, "control rate"), default=1000.0, metavar="HZ",
            help="control rate, a divisor of 1000 Hz (1000, 500, 250, 200, ...)",
        )  # fmt: skip
    for flag, what in (
        ("--ft-delay", "wrist-sensor reading delay"),
        ("--command-delay", "command delivery delay"),
        ("--jitter", "each cycle's delays up to this much more"),
    ):
        g.add_argument(flag, type=number(BUS_DELAY, what), default=0.0, metavar="MS", help=f"{what} (ms)")


def bus_timing(args: argparse.Namespace, seed: int = 0) -> Any:
    """The :class:`~itech_arm.sim.bus.BusTiming` of the options of :func:`add_bus` (bad values: one line)."""
    from itech_arm.sim.bus import BusTiming

    if abs(1000.0 / args.rate - round(1000.0 / args.rate)) > 1e-9:
        raise UsageError(f"--rate {args.rate:g} Hz must divide the 1 kHz physics rate (1000, 500, 250, 200, ... Hz)")
    return BusTiming(
        rate=args.rate,
        ft_delay=args.ft_delay * 1e-3,
        command_delay=args.command_delay * 1e-3,
        jitter=args.jitter * 1e-3,
        seed=seed,
    )


def number(allowed: Range, what: str) -> Callable[[str], float]:
    """An argparse ``type``: a number within ``allowed``; the error names the value, the range and the unit.

    >>> number(Range(0.0, 30.0, "N", lo_open=True), "press force")("-1")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: press force must be above 0 and at most 30 N, got -1 N
    """

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number ({allowed.describe()}), got {text!r}") from None
        try:
            allowed.check(int(x) if allowed.integer and x.is_integer() else x, what)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return int(x) if allowed.integer else x

    parse.__name__ = what  # argparse names the type in some messages
    return parse


class _Values(argparse.Action):
    """``nargs="+"`` with an exact count: the error says how many values were given and how many are needed."""

    def __init__(self, *args: Any, count: int = 6, what: str = "joint angles", **kwargs: Any) -> None:
        self.count, self.what = count, what
        super().__init__(*args, **kwargs)

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: str | None = None) -> None:
        vals = list(values)
        if len(vals) != self.count:
            name = option_string or self.metavar or self.dest
            raise UsageError(f"{parser.prog}: {name} needs {self.count} {self.what}, got {len(vals)}")
        setattr(namespace, self.dest, vals)


class _AppendValues(_Values):
    """:class:`_Values`, repeatable: a list of lists."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: str | None = None) -> None:
        vals = list(values)
        if len(vals) != self.count:
            name = option_string or self.dest
            raise UsageError(f"{parser.prog}: {name} needs {self.count} {self.what}, got {len(vals)}")
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest, None) or []), vals])


def add_values(
    p: Any, *flags: str, count: int = 6, what: str = "joint angles", append: bool = False, **kwargs: Any
) -> None:
    """An option (or positional) of exactly ``count`` numbers; a wrong count is one line saying how many were
    given and how many are needed. ``append`` makes it repeatable (a list of lists)."""
    kwargs.setdefault("type", float)
    kwargs.setdefault("metavar", "Q")
    p.add_argument(*flags, nargs="+", action=_AppendValues if append else _Values, count=count, what=what, **kwargs)


def angles(values: Sequence[float] | None, deg: bool, what: str = "q") -> list[float] | None:
    """Six joint angles from the command line, converted from degrees when ``--deg``."""
    if values is None:
        return None
    if len(values) != 6:
        raise ValueError(f"{what} needs 6 joint values, got {len(values)}")
    return [math.radians(v) for v in values] if deg else list(values)


def check_writable(out: str | Path, flag: str = "--out") -> None:
    """Make sure a run directory can be written before the run starts: it is created (with its parents) and a
    file is made and removed in it; a one-line ``UsageError`` says why not."""
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{flag} {p}: exists and is not a directory")
    import tempfile

    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".itech-arm-write-test.", dir=p)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise UsageError(f"{flag} {p}: cannot write there ({exc.strerror or exc})") from None


def load_arm(args: argparse.Namespace) -> Any:
    """The arm named by ``--arm`` (or the default)."""
    from itech_arm.arm import Arm

    return Arm.from_file(args.arm) if getattr(args, "arm", None) else Arm.default()


# --- output ---------------------------------------------------------------------------------------------------
def emit(args: argparse.Namespace, data: Any, text: Callable[[Any], str]) -> None:
    """Print ``data`` as JSON with ``--json``, else as ``text(data)``."""
    if getattr(args, "json", False):
        import json

        from itech_arm.run.rundir import to_jsonable

        print(json.dumps(to_jsonable(data), indent=2))
    else:
        print(text(data))


def finish(
    args: argparse.Namespace, data: dict[str, Any], lines: Callable[[dict[str, Any]], list[str]], ok: bool = True
) -> int:
    """The end of every command: print ``data`` (JSON, or ``lines(data)`` then the "wrote FILES" line) and
    return the exit code, :data:`EXIT_FAILED` when a target was missed (``ok`` False)."""
    emit(args, data, lambda d: "\n".join([*lines(d), *wrote(d)]))
    return EXIT_OK if ok else EXIT_FAILED


def targets(rows: Sequence[tuple[str, float, float | None]]) -> tuple[str, bool]:
    """A "metric / ours / target" table of figures that must stay at or below their targets (None: no target),
    and whether every target is met (a NaN never meets one)."""
    table_rows = [[name, value, "-" if bound is None else bound] for name, value, bound in rows]
    ok = all(bound is None or (math.isfinite(value) and value <= bound) for _, value, bound in rows)
    return table(["metric", "ours", "target"], table_rows), ok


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


def plural(n: int, word: str) -> str:
    """``1 stroke``, ``2 strokes``.

    >>> plural(1, "stroke"), plural(0, "stroke")
    ('1 stroke', '0 strokes')
    """
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def wrote(d: dict[str, Any]) -> list[str]:
    """The "wrote FILES" line of a run's text output (none if the run wrote nothing)."""
    return ["wrote " + ", ".join(d["files"])] if d.get("files") else []


def fail(msg: str) -> None:
    """Print one error line to stderr."""
    print(f"itech-arm: error: {msg}", file=sys.stderr)


def note(msg: str) -> None:
    """Print one line of information to stderr (stdout stays the result)."""
    print(f"itech-arm: {msg}", file=sys.stderr)


# --- where the robot comes from, and what its sensors report ----------------------------------------------------
def add_sensing(p: argparse.ArgumentParser) -> None:
    """``--ideal``: exact sensing in the simulator (for comparison with the realistic default)."""
    p.add_argument(
        "--ideal",
        action="store_true",
        help="exact sensing in the simulator: true joint angles and rates, a wrist sensor without offset, drift "
        "or noise, no motor-current noise (default: as on the real arm: encoder counts, the drive's velocity "
        "estimate, the Mini45's offset, drift and noise, current noise)",
    )


RESOURCES = contextlib.ExitStack()  # what a command started and must stop when it ends (``main`` closes it)


def add_backend(p: argparse.ArgumentParser, *, ft: bool = True) -> None:
    """``--backend sim|hardware --mdport ENDPOINT --ft udp://HOST[:PORT]`` and ``--ideal``: where the robot comes
    from (:func:`backend`). ``ft=False``: the command has its own ``--ft`` (teach's live operator), which on the
    hardware backend is the arm's wrist sensor."""
    g = p.add_argument_group("backend (where the robot comes from)")
    g.add_argument(
        "--backend", choices=("sim", "hardware", "hil"), default="sim",
        help="the simulator; the arm (real or emulated drives) through the mdport gatekeeper; or hil: the whole "
        "hardware path on a simulated arm, started and stopped by the command (a socat pty, driver-sim with the "
        "MuJoCo scene behind six emulated drives on a paced line, mdport, the plant's Net F/T stream)",
    )  # fmt: skip
    g.add_argument("--baud", type=int, default=1_000_000, help="--backend hil: the emulated RS485 line's baud rate")
    g.add_argument(
        "--line-gap", type=float, metavar="MS",
        help="--backend hil: the line's silent gap between frames (ms; default the Modbus spec's t3.5, 1.75 ms "
        "above 19200 baud; 0.0385 is 3.5 characters at 1 Mbaud)",
    )  # fmt: skip
    g.add_argument("--mdport", metavar="ENDPOINT", help="mdport endpoint for --backend hardware (default: per user)")
    g.add_argument(
        "--cycle", choices=("auto", "read-write", "fc23"), default="auto",
        help="--backend hardware or hil: the robot's bus cycle: read-write (the state read, then the command "
        "computed from it sent at once), fc23 (one exchange a tick: the command a period late), or auto "
        "(read-write where its two exchanges fit the control period; default)",
    )  # fmt: skip
    g.add_argument(
        "--delays", choices=("measured", "none"), default="measured",
        help="--backend hardware or hil: tell the controllers the loop's delays the robot measured on its move "
        "to the start pose and the tare (default), or nothing",
    )  # fmt: skip
    if ft:
        g.add_argument(
            "--ft", metavar="URL", help="the wrist sensor for --backend hardware: a Net F/T, udp://HOST[:PORT]"
        )
    if not _has_option(p, "--truth"):
        g.add_argument("--truth", metavar="FILE", help=TRUTH_HELP)
    add_sensing(g)  # type: ignore[arg-type]


TRUTH_HELP = (
    "the simulated arm's description (--backend sim or hil; default: --arm): an arm that is not its model, e.g. "
    "the truth.toml that `sim excite --truth-error 0.2` writes"
)


def _has_option(p: Any, name: str) -> bool:
    """``p`` (a parser or one of its groups, which share the parser's options) already takes ``name``."""
    return name in getattr(p, "_option_string_actions", {})


def backend(args: argparse.Namespace) -> Any:
    """The :class:`~itech_arm.run.backend.Backend` of the command line's options (bad combinations: one line)."""
    from itech_arm.run.backend import Backend

    kind = getattr(args, "backend", "sim") or "sim"
    ideal = bool(getattr(args, "ideal", False))
    hil_options = getattr(args, "baud", 1_000_000) != 1_000_000 or getattr(args, "line_gap", None) is not None
    if kind != "hil" and hil_options:
        raise UsageError("--baud and --line-gap are for --backend hil (the emulated line)")
    cycle, delays = getattr(args, "cycle", "auto") or "auto", getattr(args, "delays", "measured") or "measured"
    if kind == "sim" and (cycle != "auto" or delays != "measured"):
        raise UsageError("--cycle and --delays are for --backend hardware or hil (the simulator's: --command-delay)")
    truth = getattr(args, "truth", None)
    if kind == "hardware" and truth:
        raise UsageError("--truth is the simulated arm's (--backend sim or hil); on hardware the arm is what it is")
    if kind == "hil":
        from itech_arm.run.hil_stack import HilLine, HilStack

        if getattr(args, "mdport", None) or getattr(args, "ft", None):
            raise UsageError("--backend hil brings its own mdport and wrist sensor: drop --mdport and --ft")
        if truth:
            from itech_arm.arm import Arm

            Arm.from_file(truth)  # checked here, not by the emulator after the stack came up
        # the drives commissioned with a watchdog the task accepts at its rate (50 periods: 500 ms up to 100 Hz)
        from itech_arm.run.backend import accepted_watchdog

        rate = getattr(args, "rate", None)
        watchdog_ms = HilLine.watchdog_ms
        if rate:
            watchdog_ms = min(watchdog_ms, round(1e3 * accepted_watchdog(rate)))
        stack = HilStack(HilLine(baud=args.baud, gap_ms=args.line_gap, watchdog_ms=watchdog_ms, truth=truth))
        RESOURCES.callback(stack.close)  # stopped when the command ends, also on Ctrl-C and on failure
        return Backend("hil", ideal=ideal, hil=stack, cycle=cycle, delays=delays)
    if kind == "hardware":
        if ideal:
            raise UsageError("--ideal is for the simulator (--backend sim); the hardware's sensors are what they are")
        return Backend(
            "hardware", mdport=getattr(args, "mdport", None), ft=getattr(args, "ft", None), cycle=cycle, delays=delays
        )
    if getattr(args, "mdport", None):
        raise UsageError("--mdport is for --backend hardware")
    if truth:
        from itech_arm.arm import Arm

        return Backend(ideal=ideal, truth=Arm.from_file(truth))
    return Backend(ideal=ideal)


# --- the simulated arm and its model (sim excite, sim collide, teach --one-stage) ---------------------------------
def add_current_noise(p: argparse.ArgumentParser) -> None:
    """``--current-noise MA``: the drivers' current sensing noise."""
    from itech_arm.tasks.ranges import CURRENT_NOISE

    p.add_argument(
        "--current-noise",
        type=number(CURRENT_NOISE, "current noise"),
        default=10.0,
        metavar="MA",
        help="the drivers' current sensing noise (mA)",
    )


def add_truth_model(p: argparse.ArgumentParser) -> None:
    """``--truth FILE`` (the simulated arm) and ``--model FILE`` (the one the controllers and observer use)."""
    if not _has_option(p, "--truth"):
        p.add_argument("--truth", metavar="FILE", help=TRUTH_HELP)
    p.add_argument("--model", metavar="FILE", help="the model's description, e.g. identified.toml (default: --truth)")


def current_sensing(args: argparse.Namespace) -> Any:
    """The drivers' current sensing with ``--current-noise``."""
    from itech_arm.sim.current import CurrentSensing

    return CurrentSensing(noise=args.current_noise * 1e-3)


def truth_and_model(args: argparse.Namespace) -> tuple[Any, Any]:
    """The simulated arm (``--truth``, else ``--arm``, else the shipped arm) and the model (``--model``, else
    the simulated arm)."""
    from itech_arm.arm import Arm

    base = getattr(args, "arm", None)
    truth = Arm.from_file(args.truth) if args.truth else (Arm.from_file(base) if base else Arm.default())
    model = Arm.from_file(args.model) if args.model else truth
    return truth, model
