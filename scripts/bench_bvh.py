"""Speed of the BVH source: parsing, forward kinematics and unit detection on a long clip.

Run ``python scripts/bench_bvh.py [path/to/clip.bvh] [repeat]``: the clip's motion lines are repeated
``repeat`` times (default 72, i.e. ten minutes at 120 fps from a 994-frame clip) into a temporary file.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def bench_bvh(path: str | Path, repeat: int = 72, chunk: int = 4096) -> dict[str, float]:
    """Seconds to read, run FK over (in chunks of ``chunk`` frames), map and detect units of a long clip."""
    from dataclasses import replace

    import numpy as np

    from umr_pin.sources.bvh import detect_units, read_bvh, write_bvh
    from umr_pin.sources.skeleton_map import map_skeleton

    base = read_bvh(path)
    long = replace(base, motion=np.tile(base.motion, (repeat, 1)))
    out: dict[str, float] = {"frames": float(long.n_frames), "joints": float(long.n_joints)}
    with tempfile.TemporaryDirectory() as tmp:
        file = Path(tmp) / "long.bvh"
        write_bvh(long, file, digits=4)
        out["file_mb"] = file.stat().st_size / 1e6
        t = time.perf_counter()
        clip = read_bvh(file)
        out["read_s"] = time.perf_counter() - t
    t = time.perf_counter()
    for s in range(0, clip.n_frames, chunk):
        clip.fk(slice(s, s + chunk))
    out["fk_s"] = time.perf_counter() - t
    t = time.perf_counter()
    m = map_skeleton(clip.names)
    detect_units(clip, m)
    out["map_and_units_s"] = time.perf_counter() - t
    t = time.perf_counter()
    base.fk()
    out["fk_base_clip_s"] = time.perf_counter() - t
    return out


if __name__ == "__main__":
    src = sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).resolve().parents[2] / "shared/data/bvh/cmu_131_01.bvh")
    rep = int(sys.argv[2]) if len(sys.argv) > 2 else 72
    for key, value in bench_bvh(src, rep).items():
        print(f"{key:>16}: {value:.3f}")
