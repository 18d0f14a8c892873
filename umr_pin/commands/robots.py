"""List the robots of the registry (``robots/*.toml``) with their size, mass and load time.

Any URDF or MJCF path works as ``--robot`` elsewhere without a registry entry; see robots/README.md.
"""

from __future__ import annotations

import argparse
import json
import time

NAME = "robots"
HELP = "list the registry's robots (nq, height, mass)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("ids", nargs="*", metavar="ROBOT",
                   help="registry ids or URDF/MJCF paths to show (default: every registry robot)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--fast", action="store_true",
                   help="skip the T-pose (and so the height) for a quick listing")


def run(args: argparse.Namespace) -> int:
    from umr_pin.robot import RobotModel, list_ids

    rows = []
    for rid in args.ids or list_ids():
        t0 = time.perf_counter()
        robot = RobotModel.load(rid)
        row = {"id": robot.id, "name": robot.spec.name, "nq": robot.nq, "joints": robot.n_joints,
               "mass_kg": round(robot.mass, 2), "format": robot.spec.format}
        if not args.fast:
            row["height_m"] = round(robot.height, 3)
        row["load_s"] = round(time.perf_counter() - t0, 2)
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    cols = ["id", "nq", "joints"] + ([] if args.fast else ["height_m"]) + ["mass_kg", "load_s", "name"]
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols}
    print("  ".join(c.ljust(widths[c]) for c in cols))
    for r in rows:
        print("  ".join(str(r[c]).ljust(widths[c]) for c in cols))
    return 0
