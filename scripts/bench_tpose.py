"""Speed and quality of the automatic T-pose on every registry robot.

    python scripts/bench_tpose.py [ROBOT ...]

Prints, per robot: load time, first and second solve time (the first includes reading the meshes
for the floor and clearance checks), solver, steps, residual, the worst arm elevation and the
worst leg angle, for both placo and the DLS fallback.
"""

from __future__ import annotations

import sys
import time


def bench_tpose(ids: list[str] | None = None) -> list[dict]:
    """One row per robot and solver: timings (s) and the main report numbers (deg, m)."""
    from umr_pin.robot import RobotModel, list_ids
    from umr_pin.robot.tpose import TPoseSettings, solve_tpose

    rows = []
    for rid in ids or list_ids():
        t0 = time.perf_counter()
        robot = RobotModel.load(rid)
        load = time.perf_counter() - t0
        for solver in ("placo", "dls"):
            t1 = time.perf_counter()
            solve_tpose(robot, TPoseSettings(solver=solver))
            first = time.perf_counter() - t1
            t2 = time.perf_counter()
            res = solve_tpose(robot, TPoseSettings(solver=solver))
            second = time.perf_counter() - t2
            rep = res.report
            arms = [rep[a][k] for a in ("left_arm", "right_arm") for k in ("upper_elevation_deg", "fore_elevation_deg")]
            legs = [rep[g][k] for g in ("left_leg", "right_leg") for k in ("thigh_deg", "shin_deg")]
            rows.append({"id": rid, "solver": solver, "load_s": round(load, 2), "first_s": round(first, 3),
                         "second_s": round(second, 3), "steps": rep["steps"], "residual": round(rep["residual"], 4),
                         "arm_deg": round(max(abs(a) for a in arms), 2), "leg_deg": round(max(legs), 2),
                         "height_m": round(rep["height_m"], 3)})
    return rows


if __name__ == "__main__":
    rows = bench_tpose(sys.argv[1:] or None)
    cols = list(rows[0])
    print("  ".join(f"{c:>9s}" for c in cols))
    for r in rows:
        print("  ".join(f"{r[c]!s:>9s}" for c in cols))
