"""Speed of the result file, the exporters and the readers on a 10-minute G1-sized clip.

Run: ``python scripts/bench_io.py [--minutes M] [--fps F]``; prints one line per step (seconds).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def bench_io(minutes: float = 10.0, fps: float = 120.0, n_joints: int = 29) -> dict[str, float]:
    """Seconds per step for a synthetic clip of ``minutes`` at ``fps`` with ``n_joints`` joints."""
    from umr_pin.io.exporters import FORMATS, export
    from umr_pin.io.readers import read_trajectory
    from umr_pin.io.resample import resample_qpos
    from umr_pin.io.result import RetargetResult

    rng = np.random.default_rng(0)
    T = int(minutes * 60 * fps)
    t = np.arange(T) / fps
    q = np.zeros((T, 7 + n_joints))
    q[:, :3] = np.cumsum(rng.normal(scale=1e-3, size=(T, 3)), axis=0)
    q[:, 3:7] = Rotation.from_rotvec(np.outer(np.sin(0.3 * t), [0.1, 0.2, 1.0])).as_quat()
    q[:, 7:] = np.sin(np.outer(t, rng.uniform(0.5, 3, n_joints)))
    names = tuple(f"joint_{i}" for i in range(n_joints))
    result = RetargetResult(qpos=q, joint_names=names, fps=fps, robot_id="bench")
    times: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        result.save(tmp / "r.npz")
        times["result.save"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        RetargetResult.load(tmp / "r.npz")
        times["result.load"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        resample_qpos(q, fps, 30.0)
        times[f"resample {fps:g}->30"] = time.perf_counter() - t0
        order = names[::-1]
        for fmt in FORMATS:
            t0 = time.perf_counter()
            path = export(result, fmt, tmp / f"out_{fmt}", joint_order=order)
            times[f"export {fmt}"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            read_trajectory(path)
            times[f"read {fmt}"] = time.perf_counter() - t0
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0, help="clip length in minutes")
    ap.add_argument("--fps", type=float, default=120.0, help="frame rate of the synthetic result")
    args = ap.parse_args()
    for step, sec in bench_io(args.minutes, args.fps).items():
        print(f"{step:28s} {sec:8.3f} s")


if __name__ == "__main__":
    main()
