"""Speed of the Anny body sources: cached body load, numpy skinning, the demo clip, BVH driving.

Run ``python scripts/bench_sources.py [path/to/clip.bvh]`` (the BVH part is skipped without a path).
The one-time Anny build (about a minute) is not timed: run the tests or ``AnnyBody.load()`` once first.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def _timed(fn, repeat: int = 3) -> float:
    """Best wall time of ``repeat`` calls, seconds."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_sources(bvh_path: str | Path | None = None) -> dict[str, float]:
    """Seconds for: a cached body load, posing 1 and 64 frames (numpy LBS), building the demo clip,
    posing all its frames, driving the body from ``bvh_path`` and posing that clip at 30 fps."""
    import numpy as np

    from umr_pin.sources.anny_body import AnnyBody
    from umr_pin.sources.demo import demo_motion

    out: dict[str, float] = {}
    out["load_cached_s"] = _timed(AnnyBody.load)
    body = AnnyBody.load()
    for n in (1, 64):
        L, p = body.rest_local(n)
        G = body.forward_kinematics(L, p)
        out[f"pose_{n}_s"] = _timed(lambda G=G: body.pose(G))
    out["demo_build_s"] = _timed(lambda: demo_motion(body), repeat=1)
    demo = demo_motion(body)
    out["demo_pose_all_s"] = _timed(lambda: [v for _, v in demo.chunks()], repeat=1)
    out["demo_frames"] = float(demo.n_frames)
    if bvh_path is not None:
        from umr_pin.sources.bvh_drive import bvh_surface_motion

        out["bvh_drive_s"] = _timed(lambda: bvh_surface_motion(bvh_path), repeat=1)
        motion = bvh_surface_motion(bvh_path)
        ids = np.arange(0, motion.n_frames, max(1, round(motion.fps / 30)))
        out["bvh_pose_30fps_s"] = _timed(lambda: [v for _, v in motion.chunks(ids)], repeat=1)
        out["bvh_frames_posed"] = float(len(ids))
    return out


def bench_long_bvh(bvh_path: str | Path, repeat: int = 12) -> dict[str, float]:
    """Seconds to drive the body from a clip made of ``repeat`` copies of ``bvh_path``'s motion (the
    floor search poses it at 30 fps) and to pose one 256-frame chunk; peak memory in MB
    (:func:`bench_retarget.peak_rss_mb`)."""
    import tempfile
    from dataclasses import replace

    import numpy as np

    from umr_pin.sources.bvh import read_bvh, write_bvh
    from umr_pin.sources.bvh_drive import bvh_surface_motion

    base = read_bvh(bvh_path)
    long = replace(base, motion=np.tile(base.motion, (repeat, 1)))
    out: dict[str, float] = {"frames": float(long.n_frames), "seconds_of_motion": long.n_frames / long.fps}
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "long.bvh"
        write_bvh(long, file, digits=4)
        t = time.perf_counter()
        motion = bvh_surface_motion(file)
        out["drive_s"] = time.perf_counter() - t
        t = time.perf_counter()
        motion.vertices(np.arange(256))
        out["pose_256_s"] = time.perf_counter() - t
    from bench_retarget import peak_rss_mb

    out["peak_rss_mb"] = peak_rss_mb()
    return out


if __name__ == "__main__":
    path = sys.argv[1] if len(sys.argv) > 1 else None
    result = bench_sources(path)
    if path is not None:
        result["long"] = bench_long_bvh(path)
    print(json.dumps(result, indent=2))
