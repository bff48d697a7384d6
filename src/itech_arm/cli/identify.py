"""``itech-arm identify``: the arm's dynamics identified from an excitation run (docs/observer.md)."""

from __future__ import annotations

import argparse
from typing import Any

from itech_arm.bounds import Range
from itech_arm.cli import common

CUTOFF = Range(0.5, 200.0, "Hz")
DECIMATE = Range(1, 10_000, "", integer=True)

WORKFLOW = """Workflow in simulation:
  itech-arm sim excite --out runs/excite            # excite the (perturbed) simulated arm, log q, qd, currents
  itech-arm identify runs/excite                    # -> runs/excite/identified.toml, validation error
  itech-arm sim collide --truth runs/excite/truth.toml --model runs/excite/identified.toml
  itech-arm teach --one-stage --truth runs/excite/truth.toml --model runs/excite/identified.toml --compare"""


def register(sub: Any) -> None:
    """Add ``itech-arm identify``."""
    p = sub.add_parser(
        "identify",
        help="identify the arm's dynamics from an excitation run (base parameters and friction)",
        description="Least-squares identification of the base inertial parameters and the viscous and Coulomb "
        "friction per joint from RUN_DIR/excitation.npz (made by `itech-arm sim excite`, or logged on the arm: "
        "time, encoders and motor-current torques). Writes RUN_DIR/identified.toml (a description file "
        "`--arm` and `Arm.from_file` read) next to RUN_DIR/nominal.toml, and RUN_DIR/identify/ (metrics.json, "
        "timeseries.csv, validation.png, parameters.png): the torque prediction error on RUN_DIR/validation.npz, "
        "a trajectory the fit never saw (target below 5%), and with RUN_DIR/truth.toml each parameter's distance "
        "from the simulator's truth. Exit code 1 when the 5% target is missed.\n\n" + WORKFLOW,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="an excitation run directory")
    p.add_argument(
        "--cutoff", type=common.number(CUTOFF, "low-pass"), default=5.0, metavar="HZ", help="zero-phase low-pass (Hz)"
    )
    p.add_argument(
        "--decimate", type=common.number(DECIMATE, "decimation"), default=10, metavar="N",
        help="keep every N-th sample",
    )  # fmt: skip
    p.add_argument("--out", metavar="DIR", help="results directory (default RUN_DIR/identify)")
    common.add_arm(p, "the nominal description the fit starts from (default: RUN_DIR/nominal.toml)")
    common.add_json(p)
    p.set_defaults(func=cmd_identify)
    common.add_view(p, live=False)  # --no-rrd


def cmd_identify(args: argparse.Namespace) -> int:
    from itech_arm.model import load_description
    from itech_arm.tasks.identify import identify_run

    nominal = load_description(args.arm) if args.arm else None
    data = identify_run(args.run_dir, cutoff=args.cutoff, decimate=args.decimate, out=args.out, nominal=nominal)

    def lines(d: dict[str, Any]) -> list[str]:
        e, n = d["validation_error_identified"], d["validation_error_nominal"]
        rows = [
            [f"joint {j + 1}", 100 * e["relative"][j], 100 * n["relative"][j], e["rms_Nm"][j], e["measured_rms_Nm"][j]]
            for j in range(6)
        ]
        out = [
            f"identified {d['base_parameters']} base parameters from {d['samples']} samples (condition "
            f"{d['condition_number']:.1f}); validation torque error {100 * e['overall_relative']:.2f}% of the "
            f"measured torque (nominal file {100 * n['overall_relative']:.2f}%; target < 5%: "
            f"{'met' if d['meets_target'] else 'MISSED'})",
            common.table(["", "identified [%]", "nominal [%]", "RMS err [Nm]", "RMS tau [Nm]"], rows),
        ]
        p = d["parameters"]
        if "median_relative_error" in p:
            out.append(
                f"distance from the simulator's truth: median {100 * p['median_relative_error']:.2f}% over the base "
                f"parameters; the worst error is worth {100 * p['max_torque_share']:.2f}% of the measured torque "
                f"(nominal file {100 * p['nominal_max_torque_share']:.2f}%); friction within "
                f"{100 * max(p['friction_relative_error']):.2f}%"
            )
        return out

    return common.finish(args, data, lines, ok=data["meets_target"])
