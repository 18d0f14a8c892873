"""Speed of the evaluator, the comparison, the renders and the MuJoCo check on the G1.

Run: ``python scripts/bench_evaluate.py [--frames T]``; prints one line per step (seconds).
The clip is the shared GMR clip when ``../shared/data`` exists, else a synthetic swaying clip.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _clip(robot, frames: int):
    from umr_pin.io.readers import Trajectory, read_trajectory

    shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "gmr" / "cmu_131_01_g1_h1.75.npz"
    if shared.is_file():
        tr = read_trajectory(shared).to_model_order(robot.joint_names)
        q = tr.qpos()
        reps = int(np.ceil(frames / len(q)))
        return Trajectory.from_qpos(np.concatenate([q] * reps)[:frames], robot.joint_names, tr.fps, "gmr")
    rng = np.random.default_rng(0)
    q = np.repeat(robot.set_root_on_floor(robot.neutral())[None], frames, axis=0)
    t = np.arange(frames) / 30.0
    q[:, 7:] += 0.3 * np.sin(np.outer(t, rng.uniform(0.5, 2, robot.n_joints)))
    return Trajectory.from_qpos(robot.clip_joints(q), robot.joint_names, 30.0, "synthetic")


def bench_evaluate(frames: int = 600) -> dict[str, float]:
    """Seconds per step on a G1 clip of ``frames`` frames."""
    from umr_pin.evaluate.compare import compare
    from umr_pin.evaluate.report import EvalSettings, RobotEvaluator
    from umr_pin.robot.model import RobotModel
    from umr_pin.viz.render import contact_sheet, render_robot, robot_render_mesh

    times: dict[str, float] = {}
    t0 = time.perf_counter()
    robot = RobotModel.load("g1")
    times["load g1"] = time.perf_counter() - t0
    traj = _clip(robot, frames)
    t0 = time.perf_counter()
    ev = RobotEvaluator(robot, EvalSettings())
    times["evaluator (hulls, feet)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    _ = ev.checker
    times["collision set (first use)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ev.evaluate(traj)
    times[f"evaluate {frames} frames, self-collision on"] = time.perf_counter() - t0
    ev_fast = RobotEvaluator(robot, EvalSettings(self_collision=False))
    t0 = time.perf_counter()
    ev_fast.evaluate(traj)
    times[f"evaluate {frames} frames, self-collision off"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    compare(traj, traj, robot, ev_fast)
    times[f"compare {frames} frames (metrics of both, no self)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rmesh = robot_render_mesh(robot)
    times[f"render mesh ({len(rmesh.faces)} triangles)"] = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        q = traj.qpos()
        render_robot(robot, q[0], Path(tmp) / "warm.png", rmesh=rmesh)
        t0 = time.perf_counter()
        for k in range(5):
            render_robot(robot, q[k], Path(tmp) / f"{k}.png", rmesh=rmesh)
        times["render one frame (mean of 5)"] = (time.perf_counter() - t0) / 5
        t0 = time.perf_counter()
        contact_sheet(robot, q, Path(tmp) / "sheet.png", rmesh=rmesh)
        times["contact sheet, 6 frames"] = time.perf_counter() - t0
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=600)
    args = ap.parse_args()
    for name, sec in bench_evaluate(args.frames).items():
        print(f"{name:<50} {sec:8.3f} s")


if __name__ == "__main__":
    main()
