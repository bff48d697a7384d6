"""``python -m itech_arm.dynamics.native [--force]``: build the native RNEA library now (``scripts/setup`` does),
print its path; exit status 0 when it was built or already there, 1 (with the reason) when it cannot be."""

from __future__ import annotations

import argparse
import sys
import time

from itech_arm.dynamics.native import NativeUnavailableError, build


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m itech_arm.dynamics.native", description=__doc__.split("\n")[0])
    ap.add_argument("--force", action="store_true", help="build again even if the library is there")
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    try:
        path = build(force=args.force)
    except NativeUnavailableError as e:
        print(f"itech-arm: the native RNEA cannot be built here ({e}); pin.rnea is used instead", file=sys.stderr)
        return 1
    print(f"{path} ({time.monotonic() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
