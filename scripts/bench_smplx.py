"""Speed of the SMPL-X source on a full-size random model (10,475 vertices, 400 shape/expression
columns, 486 pose blend shapes, 4 bones per vertex), so no licensed file is needed.

Run ``OPENBLAS_NUM_THREADS=1 python scripts/bench_smplx.py [frames]`` (default 600).  Wall and CPU
seconds are both reported: on the shared 2-core machine the wall time swings with the other jobs.  Reports model load time, posing cost
per frame (``SmplxModel.pose``), the time of :func:`smplx_surface_motion` (dominated by its
grounding pass, which poses every frame once) and of reading all frames back in 256-frame chunks.
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
import time
from pathlib import Path


@contextlib.contextmanager
def _timed(out: dict[str, float], key: str, per: int = 1):
    wall, cpu = time.perf_counter(), time.process_time()
    yield
    out[key + "_wall"] = (time.perf_counter() - wall) / per
    out[key + "_cpu"] = (time.process_time() - cpu) / per


def _full_size_model(path: Path, seed: int = 0) -> None:
    import numpy as np

    from umr_pin.sources.smplx import N_JOINTS, PARENTS

    rng = np.random.default_rng(seed)
    n_v, n_f = 10475, 20908
    v = rng.normal(0.0, 0.3, (n_v, 3)) + np.array([0.0, 0.3, 0.0])
    weights = np.zeros((n_v, N_JOINTS))
    for k in range(4):
        weights[np.arange(n_v), rng.integers(0, N_JOINTS, n_v)] += rng.uniform(0.1, 1.0, n_v)
    weights /= weights.sum(1, keepdims=True)
    jreg = np.zeros((N_JOINTS, n_v))
    jreg[np.arange(n_v) % N_JOINTS, np.arange(n_v)] = 1.0
    jreg /= jreg.sum(1, keepdims=True)
    np.savez(path, v_template=v, f=rng.integers(0, n_v, (n_f, 3)).astype(np.uint32),
             shapedirs=rng.normal(0, 1e-3, (n_v, 3, 400)), posedirs=rng.normal(0, 1e-4, (n_v, 3, 486)),
             J_regressor=jreg, weights=weights, kintree_table=np.stack([np.array(PARENTS), np.arange(N_JOINTS)]))


def bench_smplx(n_frames: int = 600) -> dict[str, float]:
    """Seconds for loading, posing and building a surface motion of ``n_frames`` frames."""
    import numpy as np

    from umr_pin.sources.smplx import SmplxModel, smplx_surface_motion

    rng = np.random.default_rng(1)
    out: dict[str, float] = {"frames": float(n_frames)}
    with tempfile.TemporaryDirectory() as tmp:
        model_file = Path(tmp) / "SMPLX_NEUTRAL.npz"
        _full_size_model(model_file)
        with _timed(out, "load_model_s"):
            model = SmplxModel.load(model_file)
        poses = rng.normal(0, 0.2, (n_frames, 165))
        poses[:, :3] = [np.pi / 2, 0.0, 0.0]
        motion = Path(tmp) / "clip.npz"
        np.savez(motion, poses=poses, trans=rng.normal(0, 0.01, (n_frames, 3)), betas=rng.normal(size=16),
                 mocap_frame_rate=np.array(120.0))
        v_shaped, joints = model.shape(np.zeros(16))
        full = poses.reshape(n_frames, 55, 3)[:256]
        model.pose(full[:8], v_shaped, joints)
        with _timed(out, "pose_s_per_frame", len(full)):
            model.pose(full, v_shaped, joints)
        with _timed(out, "heights_s_per_frame", len(full)):
            model.heights(full, v_shaped, joints, None, np.array([0.0, 0.0, 1.0]))
        with _timed(out, "surface_motion_s"):
            sm = smplx_surface_motion(motion, model_file)
        with _timed(out, "read_all_chunks_s"):
            for _ in sm.chunks(chunk_size=256):
                pass
    return out


if __name__ == "__main__":
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 600
    for key, value in bench_smplx(frames).items():
        print(f"{key:>26}: {value:.4f}")
