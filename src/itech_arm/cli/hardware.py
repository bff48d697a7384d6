"""``itech-arm driver registers | driver status | driver-sim | mdport [stats] | ft-sim | ft read``."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from itech_arm.cli import common


def _announce(line: str) -> None:
    print(line, flush=True)


def _logging() -> None:
    import logging

    logging.basicConfig(format="%(name)s: %(message)s", level=logging.INFO, stream=sys.stderr)
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def _ids(text: str) -> list[int]:
    out: list[int] = []
    try:
        for part in text.split(","):
            a, sep, b = part.partition("-")
            out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ids like 1-6 or 1,3,5, got {text!r}") from None
    if not out or any(not 1 <= i <= 247 for i in out):
        raise argparse.ArgumentTypeError(f"device ids must be 1..247, got {text!r}")
    return out


def _add_mdport(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mdport", metavar="ENDPOINT", help="mdport's endpoint (default: $ITECH_ARM_MDPORT or the per-user ipc socket)"
    )


def register(sub: Any) -> None:
    """Add this group's subcommands."""
    # --- driver ---------------------------------------------------------------------------------------------
    p = sub.add_parser(
        "driver",
        help="the Keler drive protocol: register map, drive status",
        description="The Keler motor driver's Modbus register map and live drive status through mdport.",
    )
    dsub = p.add_subparsers(dest="driver_command", metavar="COMMAND", required=True)
    pr = dsub.add_parser(
        "registers",
        help="print the register map (name, address, access, type, scale, unit)",
        description="The Keler register map (CiA 402 shaped): 0-based addresses, value = raw x scale in unit; "
        "32-bit values high word first.",
    )
    pr.add_argument("--group", help="only this group (identity, config, gains, mode, flash, command, state)")
    common.add_json(pr)
    pr.set_defaults(func=cmd_driver_registers)
    ps = dsub.add_parser(
        "status",
        help="read every drive's identity, state and measurements through mdport",
        description="Identity, CiA 402 state, mode, faults and position/velocity/current of each drive, in "
        "joint units from the drive's own scaling registers.",
    )
    _add_mdport(ps)
    ps.add_argument("--devices", type=_ids, default=[1, 2, 3, 4, 5, 6], metavar="IDS", help="default 1-6")
    ps.add_argument("--wait", type=float, default=3.0, help="give up after this long (s, default 3)")
    common.add_json(ps)
    ps.set_defaults(func=cmd_driver_status)

    # --- driver-sim -----------------------------------------------------------------------------------------
    p = sub.add_parser(
        "driver-sim",
        help="emulate the six Keler drives on a serial port (or RTU over TCP)",
        description="Drives 1..6 on one Modbus RTU line, moving an emulated arm in real time; silent for ids "
        "it does not have. Faults per drive: --fault ID:gone, ID:drop[:PER_MILLE], ID:late:MS, "
        "ID:crc[:PER_MILLE], or at run time through the control device (id 247). Stops on SIGINT/SIGTERM.",
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--serial", metavar="PORT", help="serial port, e.g. one end of a socat pty pair")
    g.add_argument("--tcp", type=_host_port, metavar="HOST:PORT", help="serve RTU frames over TCP instead")
    p.add_argument("--baud", type=int, default=1_000_000, help="baud rate (default 1000000)")
    p.add_argument(
        "--plant",
        choices=("joints", "arm", "scene"),
        default="joints",
        help="independent joints, the arm with gravity and coupling, or the whole MuJoCo scene (pen, plate, "
        "contact, virtual operator; its wrist sensor a Net F/T stream, its scenario on a UDP socket) "
        "(default joints)",
    )
    p.add_argument(
        "--ft-port", type=int, default=0, metavar="PORT",
        help="--plant scene: the wrist sensor's Net F/T port on 127.0.0.1 (default 0: any free one, announced)",
    )  # fmt: skip
    p.add_argument(
        "--scenario-port", type=int, default=0, metavar="PORT",
        help="--plant scene: the scenario socket's UDP port on 127.0.0.1 (default 0: any free one, announced)",
    )  # fmt: skip
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help="a line fault (repeatable)")
    p.add_argument("--flash", metavar="FILE", help="JSON file holding the drives' saved parameters")
    p.add_argument("--control-id", type=int, default=247, help="the control device's id, 0 for none (default 247)")
    p.add_argument("--rate", type=float, default=1000.0, help="the drives' loop rate (Hz, default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random faults")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--paced",
        dest="paced",
        action="store_true",
        default=True,
        help="pace the line as a real one at --baud: every frame takes its character times (11 bits) and ends "
        "with the silent gap t3.5 (the default)",
    )
    pace.add_argument("--instant", dest="paced", action="store_false", help="pass frames at once (a pty's speed)")
    p.add_argument(
        "--gap-ms", type=float, help="the silent gap when paced (ms; default the spec's t3.5, 1.75 ms above 19200 baud)"
    )
    common.add_arm(p)
    p.set_defaults(func=cmd_driver_sim)

    # --- mdport ---------------------------------------------------------------------------------------------
    p = sub.add_parser(
        "mdport",
        help="the gatekeeper daemon: owns the serial port, serves clients over ZeroMQ (or: mdport stats | keys)",
        description="Own the RS485 line and serve Modbus transactions to any number of clients over ZeroMQ, "
        "fairly, with a priority lane for real-time streams. Refuses broadcasts and writes to the drives' guarded "
        "registers (limits, watchdog, scalings, flash) unless --maintenance. ipc:// peers must run as this user "
        "(or --allow-uid); tcp:// needs CURVE keys (--curve-secret, --curve-clients) and, off loopback, "
        "--allow-remote. Stops on SIGINT/SIGTERM. `itech-arm mdport stats` queries a running one, "
        "`itech-arm mdport keys DIR` makes CURVE certificates.",
    )
    p.add_argument("--serial", metavar="PORT", help="the serial port (or a pyserial URL such as socket://H:P)")
    p.add_argument("--baud", type=int, default=1_000_000, help="baud rate (default 1000000)")
    p.add_argument("--parity", choices=("N", "E", "O"), default="N", help="parity (default N)")
    p.add_argument("--bind", metavar="ENDPOINT", help="ZeroMQ endpoint (default: $ITECH_ARM_MDPORT or ipc)")
    p.add_argument(
        "--maintenance",
        action="store_true",
        help="commissioning: allow broadcasts and writes to guarded registers and the emulator's control device",
    )
    p.add_argument(
        "--allow-uid",
        type=int,
        action="append",
        default=[],
        metavar="UID",
        help="another user allowed to connect over ipc (repeatable)",
    )
    p.add_argument("--curve-secret", metavar="FILE", help="the server's CURVE certificate (*.key_secret), for tcp")
    p.add_argument("--curve-clients", metavar="DIR", help="directory of the authorised clients' public certificates")
    p.add_argument("--allow-remote", action="store_true", help="allow binding a non-loopback interface (with CURVE)")
    p.add_argument(
        "--timeout",
        type=float,
        default=0.02,
        help="one try on the bus beyond the frames' own time (s, default 0.02, at most 0.25)",
    )
    p.add_argument(
        "--device-timeout",
        action="append",
        default=[],
        metavar="ID=S",
        help="another timeout for one device (repeatable)",
    )
    p.add_argument("--retries", type=int, default=1, help="further tries after a timeout (default 1, at most 3)")
    p.add_argument("--quiet", type=float, help="silence required after a failed try (s, default: the timeout)")
    p.add_argument(
        "--max-request", type=float, default=5.0, help="the longest deadline a request may have (s, default 5)"
    )
    p.add_argument("--wait-for-port", action="store_true", help="start even if the port is not there (or busy) yet")
    msub = p.add_subparsers(dest="mdport_command", metavar="[stats | keys]")
    pst = msub.add_parser(
        "stats",
        help="statistics of a running mdport",
        description="Uptime, port state, write policy, counts by outcome, bus-time percentiles, per device and "
        "per client.",
    )
    _add_mdport(pst)
    common.add_json(pst)
    pk = msub.add_parser(
        "keys",
        help="make CURVE certificates for a tcp endpoint",
        description="Write a server and a client certificate pair into DIR (0700) and DIR/clients/ holding the "
        "client's public key: mdport --curve-secret DIR/server.key_secret --curve-clients DIR/clients; clients: "
        "ITECH_ARM_MDPORT_CURVE=DIR/client.key_secret:DIR/server.key",
    )
    pk.add_argument("directory", metavar="DIR", help="where the certificates go (created, mode 0700)")
    p.set_defaults(func=cmd_mdport)

    # --- Net F/T --------------------------------------------------------------------------------------------
    p = sub.add_parser(
        "ft-sim",
        help="emulate an ATI Net F/T sensor (RDT over UDP)",
        description="Answer RDT requests on UDP: stream 36-byte records at --rate, with optional lost and "
        "reordered packets. The wrench is constant plus noise (N, Nm). Stops on SIGINT/SIGTERM.",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=49152, help="UDP port (default 49152; 0: any free one, announced)")
    p.add_argument("--rate", type=float, default=1000.0, help="records per second (default 1000)")
    p.add_argument("--wrench", type=float, nargs=6, default=[0.0] * 6, metavar="W", help="fx fy fz tx ty tz")
    p.add_argument("--noise", action="store_true", help="add the sensor noise of the description")
    p.add_argument("--drop", type=float, default=0.0, help="probability of losing a record (0..1)")
    p.add_argument("--reorder", type=float, default=0.0, help="probability of swapping a record with the next")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise, losses and swaps")
    common.add_arm(p)
    p.set_defaults(func=cmd_ft_sim)

    p = sub.add_parser(
        "ft",
        help="read an ATI Net F/T sensor",
        description="Read the wrist F/T sensor over RDT/UDP.",
    )
    fsub = p.add_subparsers(dest="ft_command", metavar="COMMAND", required=True)
    pf = fsub.add_parser(
        "read",
        help="stream a number of records and print their mean (N, Nm) and the packet accounting",
        description="Start streaming, collect --samples records, stop; print the mean wrench, lost and "
        "reordered packets.",
    )
    pf.add_argument("--host", default="127.0.0.1", help="the sensor's address (default 127.0.0.1)")
    pf.add_argument("--port", type=int, default=49152, help="UDP port (default 49152)")
    pf.add_argument("--samples", type=int, default=100, help="records to collect (default 100)")
    pf.add_argument("--bias", action="store_true", help="take the first --samples as bias, then read again")
    pf.add_argument("--timeout", type=float, default=1.0, help="give up after this long without data (s)")
    common.add_arm(pf)
    common.add_json(pf)
    pf.set_defaults(func=cmd_ft_read)


# --- driver ---------------------------------------------------------------------------------------------------


def cmd_driver_registers(args: argparse.Namespace) -> int:
    from itech_arm.hardware.registers import table

    rows = table()
    if args.group:
        groups = sorted({r["group"] for r in rows})
        if args.group not in groups:
            raise ValueError(f"unknown group {args.group!r} (groups: {', '.join(groups)})")
        rows = [r for r in rows if r["group"] == args.group]

    def text(rs: list[dict[str, Any]]) -> str:
        lines = [f"{'address':>8}  {'name':<27}{'access':<7}{'type':<6}{'scale':>8}  {'unit':<10}description"]
        for r in rs:
            addr = f"{r['address']:#06x}" + ("+1" if r["words"] == 2 else "  ")
            lines.append(
                f"{addr:>8}  {r['name']:<27}{r['access']:<7}{r['type']:<6}{r['scale']:>8g}  {r['unit']:<10}"
                f"{r['description']}{' [saved]' if r['persistent'] else ''}{' [guarded]' if r['guarded'] else ''}"
            )
        return "\n".join(lines)

    common.emit(args, rows, text)
    return common.EXIT_OK


def cmd_driver_status(args: argparse.Namespace) -> int:
    import time

    from itech_arm.hardware.client import MdportClient
    from itech_arm.hardware.errors import MdportError, MdportPermissionError, MdportUnavailableError
    from itech_arm.hardware.robot import drive_status

    if not 0 < args.wait <= 60:
        raise ValueError(f"--wait must be in (0, 60] s, got {args.wait:g}")
    t_end = time.monotonic() + args.wait
    with MdportClient(args.mdport, reply_timeout=args.wait) as c:
        try:
            try:
                c.ping(reply_timeout=min(0.3, args.wait))
            except MdportUnavailableError as exc:
                if "no reply within" not in str(exc):
                    raise
                print(f"driver status: waiting for mdport at {c.endpoint} (up to {args.wait:g} s)", file=sys.stderr)
                c.ping(reply_timeout=max(0.05, t_end - time.monotonic()))
            data = drive_status(c, args.devices, wait=max(0.1, t_end - time.monotonic()))
        except MdportPermissionError:
            raise  # not to be trusted, or refused: exit code 2
        except MdportUnavailableError as exc:
            common.fail(str(exc))
            return common.EXIT_UNREACHABLE
        except MdportError as exc:
            common.fail(str(exc))
            return common.EXIT_FAILED

    def text(rows: list[dict[str, Any]]) -> str:
        out = [
            f"{'id':>3}  {'firmware':<9}{'state':<23}{'mode':>5}  {'q [rad]':>10}  {'qd [rad/s]':>10}  "
            f"{'I [A]':>7}  faults"
        ]
        for r in rows:
            if "error" in r:
                out.append(f"{r['device']:>3}  (no status: see the error below)")
                continue
            out.append(
                f"{r['device']:>3}  {r['firmware']:<9}{r['state']:<23}{r['mode']:>5}  {r['q']:>10.5f}  "
                f"{r['qd']:>10.5f}  {r['current']:>7.3f}  {r['faults']}"
            )
        return "\n".join(out)

    common.emit(args, data, text)
    for err in dict.fromkeys(r["error"] for r in data if "error" in r):  # each distinct error once
        common.fail(err)
    return common.EXIT_OK if all("error" not in r for r in data) else common.EXIT_FAILED


def cmd_driver_sim(args: argparse.Namespace) -> int:
    from itech_arm.hardware.emulator import LineFault, run_driver_sim

    if args.baud <= 0:
        raise ValueError(f"--baud must be positive, got {args.baud}")
    if not 10.0 <= args.rate <= 20000.0:
        raise ValueError(f"--rate must be within 10..20000 Hz, got {args.rate:g}")
    if not 0 <= args.control_id <= 247:
        raise ValueError(f"--control-id must be 0..247, got {args.control_id}")
    faults = dict(LineFault.parse(f) for f in args.fault)
    arm = common.load_arm(args)
    plant: Any = args.plant
    world: dict[str, Any] = {}
    if plant == "scene":  # the scene plant lives above the backends: the command line puts it together
        from itech_arm.tasks.hil import scene_plant

        for flag, port in (("--ft-port", args.ft_port), ("--scenario-port", args.scenario_port)):
            if not 0 <= port <= 65535:
                raise ValueError(f"{flag} must be 0..65535, got {port}")
        plant = scene_plant(arm, dt=1.0 / args.rate)
        # a machine too slow for real time slows the emulated world rather than the line (10 periods a request)
        world = {"ft": ("127.0.0.1", args.ft_port), "scenario": ("127.0.0.1", args.scenario_port), "max_catch_up": 10}
    _logging()
    run_driver_sim(
        arm.description,
        serial=args.serial,
        baud=args.baud,
        tcp=args.tcp,
        announce=_announce,
        plant=plant,
        dt=1.0 / args.rate,
        flash_file=args.flash,
        faults=faults,
        control_id=args.control_id,
        seed=args.seed,
        paced=args.paced,
        gap=None if args.gap_ms is None else args.gap_ms / 1000.0,
        **world,
    )
    return common.EXIT_OK


# --- mdport ---------------------------------------------------------------------------------------------------


def _device_timeouts(items: list[str]) -> dict[int, float]:
    out: dict[int, float] = {}
    for item in items:
        dev, sep, val = item.partition("=")
        try:
            out[int(dev)] = float(val)
        except ValueError:
            raise ValueError(f"--device-timeout expects ID=SECONDS, got {item!r}") from None
        if not sep:
            raise ValueError(f"--device-timeout expects ID=SECONDS, got {item!r}")
    return out


def cmd_mdport(args: argparse.Namespace) -> int:
    from itech_arm.hardware.endpoint import default_endpoint

    if args.mdport_command == "stats":
        return _mdport_stats(args)
    if args.mdport_command == "keys":
        from itech_arm.hardware.access import make_keys

        files = make_keys(args.directory)
        for k, v in files.items():
            print(f"{k}: {v}")
        return common.EXIT_OK
    from itech_arm.hardware.mdport import MdportConfig, run_mdport

    if not args.serial:
        raise ValueError("mdport needs --serial PORT (or `itech-arm mdport stats` to query a running one)")
    cfg = MdportConfig(
        serial=args.serial,
        bind=args.bind or default_endpoint(),
        baud=args.baud,
        parity=args.parity,
        allow_remote=args.allow_remote,
        timeout=args.timeout,
        retries=args.retries,
        quiet=args.quiet,
        device_timeouts=_device_timeouts(args.device_timeout),
        max_request=args.max_request,
        maintenance=args.maintenance,
        allow_uids=tuple(args.allow_uid),
        curve_secret=args.curve_secret,
        curve_clients=args.curve_clients,
        wait_for_port=args.wait_for_port,
    )
    try:
        cfg.validate()
    except ValueError as exc:
        hint = ""
        text = str(exc)
        if "CURVE" in text:
            hint = " (--curve-secret FILE --curve-clients DIR; `itech-arm mdport keys DIR` makes them)"
        elif "remote binding" in text:
            hint = " (--allow-remote)"
        raise ValueError(text + hint) from None
    if "://" not in args.serial:
        import os

        if not os.path.exists(args.serial) and not args.wait_for_port:
            raise FileNotFoundError(f"serial port {args.serial} does not exist (pass --wait-for-port to wait)")
    _logging()
    try:
        run_mdport(cfg, announce=_announce)
    except OSError as exc:
        from itech_arm.hardware.serial_line import PortBusyError

        if isinstance(exc, PortBusyError) or "can wait for it" in str(exc):
            raise OSError(f"{exc}; --wait-for-port waits for it") from None
        raise
    return common.EXIT_OK


def _mdport_stats(args: argparse.Namespace) -> int:
    from itech_arm.hardware.client import MdportClient

    with MdportClient(args.mdport, reply_timeout=2.0) as c:
        data = c.stats()

    def text(d: dict[str, Any]) -> str:
        tm = d["transaction_ms"]
        lines = [
            f"mdport on {d['bind']}: {d['serial']} at {d['baud']} baud, port {d['port_state'].upper()} "
            f"(lost {d['port_losses']}x, back {d['reconnects']}x), up {d['uptime_s']:.1f} s",
            f"timeout {d['timeout_ms']:g} ms, retries {d['retries']}, quiet {d['quiet_ms']:g} ms "
            f"(one transaction holds the line {d['worst_transaction_ms']:g} ms at most); "
            f"queued {d['queued']} (max {d['queue_max']})",
            f"write policy: {d['write_policy']}; peers: {d['authentication']}, accepted {d['peers']['accepted']}, "
            f"refused {sum(d['peers']['refused'].values())}",
            "counts: " + ", ".join(f"{k} {v}" for k, v in sorted(d["counts"].items())),
            f"transaction time: p50 {tm['p50']} ms, p99 {tm['p99']} ms, max {tm['max']} ms ({tm['samples']} samples)",
            f"{'device':>7}  {'transactions':>12}  {'mean ms':>8}  outcomes",
        ]
        for dev, s in d["devices"].items():
            outcomes = ", ".join(f"{k} {v}" for k, v in sorted(s["by_status"].items()))
            lines.append(f"{dev:>7}  {s['transactions']:>12}  {s['mean_ms'] or 0:>8.3f}  {outcomes}")
        lines.append(f"clients: {len(d['clients'])} ({d['clients_expired']} expired)")
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK


# --- Net F/T --------------------------------------------------------------------------------------------------


def cmd_ft_sim(args: argparse.Namespace) -> int:
    from itech_arm.hardware.netft import run_ft_sim

    _logging()
    run_ft_sim(
        common.load_arm(args).description.sensor,
        host=args.host,
        port=args.port,
        rate=args.rate,
        wrench=args.wrench,
        noise=args.noise,
        drop=args.drop,
        reorder=args.reorder,
        seed=args.seed,
        announce=_announce,
    )
    return common.EXIT_OK


def cmd_ft_read(args: argparse.Namespace) -> int:
    from itech_arm.hardware.netft import read_summary

    data = read_summary(
        common.load_arm(args).description.sensor,
        host=args.host,
        port=args.port,
        samples=args.samples,
        bias=args.bias,
        timeout=args.timeout,
    )

    def text(d: dict[str, Any]) -> str:
        w = "  ".join(f"{v:9.4f}" for v in d["mean"])
        return (
            f"mean wrench (N, Nm): {w}\n"
            f"{d['samples']} records, {d['lost']} lost, {d['reordered']} out of order, status {d['status']:#010x}"
        )

    common.emit(args, data, text)
    return common.EXIT_OK
