"""Batch throughput: 1 vs 2 local workers on 8 fake clips with a CPU-bound per-clip function.

    python scripts/bench_batch.py [--clips 8] [--seconds 1.5] [--repeat 1]

Each clip runs :func:`cpu_clip` (a fixed number of small matrix products, calibrated once to take about
``--seconds`` on one core, then a tiny result file) through the real batch machinery: discovery,
hashing, spawn worker pool, staging, stamping and atomic publishing, summary after every clip.  Wall
times include the worker start-up.  Target on a 2-core machine: speed-up >= 1.8.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from umr_pin.batch import LocalExecutor, plan_batch, run_batch
from umr_pin.io.result import RetargetResult

_TINY_URDF = """<robot name="tiny"><link name="base"/><link name="l1"/>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>
"""


def _burn(iterations: int) -> float:
    rng = np.random.default_rng(0)
    a = rng.standard_normal((64, 64)) / 8.0
    acc = np.eye(64)
    for _ in range(iterations):
        acc = np.tanh(acc @ a)
    return float(acc.sum())


def cpu_clip(input_path, robot, out_path, settings, frames, correspondence) -> dict:
    """CPU-bound per-clip function with the ``retarget_clip`` signature (``settings['iterations']``)."""
    _burn(int(settings["iterations"]))
    q = np.zeros((4, 8))
    q[:, 6] = 1.0
    RetargetResult(qpos=q, joint_names=("j1",), fps=30.0, robot_id=str(robot)).save(out_path)
    return {"frames": 4}


def calibrate(seconds: float, probe: float = 1.0) -> int:
    """Iterations of :func:`_burn` that take about ``seconds`` here (single process, ``probe`` s of probing)."""
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < probe:
        _burn(100)
        n += 100
    per = (time.perf_counter() - t0) / n
    return max(1, int(seconds / per))


def bench_workers(n_clips: int = 8, seconds: float = 1.5, workers: tuple[int, ...] = (1, 2),
                  repeat: int = 1) -> dict:
    """Wall time of one batch of ``n_clips`` CPU-bound clips per worker count; returns times and speed-up."""
    load_before = os.getloadavg()[0]
    iterations = calibrate(seconds)
    times: dict[int, float] = {}
    clip_seconds: dict[int, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        motions = tmp / "motions"
        motions.mkdir()
        for i in range(n_clips):
            (motions / f"clip{i:02d}.bvh").write_text(f"fake clip {i}\n")
        robot = tmp / "tiny.urdf"
        robot.write_text(_TINY_URDF)
        for w in workers:
            best = float("inf")
            for r in range(repeat):
                plan = plan_batch(motions, str(robot), output_root=tmp / f"out_{w}_{r}", settings={"iterations": iterations},
                                  pipeline=f"{__name__}:cpu_clip" if __name__ != "__main__" else "bench_batch:cpu_clip")
                t0 = time.perf_counter()
                report = run_batch(plan, LocalExecutor(workers=w), progress=False)
                wall = time.perf_counter() - t0
                assert report.exit_code == 0, [o.error for o in report.outcomes if o.error]
                if wall < best:
                    best, clip_seconds[w] = wall, sum(o.seconds for o in report.outcomes)
            times[w] = best
    base = times[workers[0]]
    return {"clips": n_clips, "seconds_per_clip_target": seconds, "iterations": iterations,
            "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
            "cpus": len(os.sched_getaffinity(0)),
            "wall_s": {str(w): round(t, 3) for w, t in times.items()},
            "clip_seconds_sum": {str(w): round(t, 3) for w, t in clip_seconds.items()},
            "speedup": {str(w): round(base / t, 3) for w, t in times.items()}}


def bench_summary(n_clips: int = 10_000) -> dict:
    """Seconds of one atomic ``batch_summary.json`` rewrite for a batch of ``n_clips`` clips."""
    from umr_pin.batch.jobs import ClipOutcome
    from umr_pin.batch.summary import BatchSummary

    with tempfile.TemporaryDirectory() as tmp:
        outcomes = [ClipOutcome(f"set/clip_{i:05d}.bvh", f"/data/set/clip_{i:05d}.bvh", f"/out/set__clip_{i:05d}_g1.npz",
                                "ok", seconds=12.5, frames=480) for i in range(n_clips)]
        summary = BatchSummary(Path(tmp) / "batch_summary.json", {"robot": "g1"}, outcomes)
        summary.write()
        t0 = time.perf_counter()
        for _ in range(5):
            summary.write()
        per = (time.perf_counter() - t0) / 5
        size = summary.path.stat().st_size
    return {"clips": n_clips, "summary_bytes": size, "write_s": round(per, 4)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=1.5)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    print(json.dumps({"workers": bench_workers(a.clips, a.seconds, repeat=a.repeat), "summary": bench_summary()},
                     indent=2))
