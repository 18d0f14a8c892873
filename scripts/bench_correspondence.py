"""Speed of Stage I on this machine: sampling, geodesic graph, training at N = 4096.

Run: ``python scripts/bench_correspondence.py [--steps 500] [--threads 1] [--quick]``. Prints one line
per measurement (wall and CPU seconds). The clouds are synthetic stick figures (capsules and boxes in
a T-pose), so nothing outside the package is read.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import trimesh

from umr_pin.correspondence import (CanonicalFrame, TrainSettings, coverage, farthest_point_sampling,
                                    geodesic_knn, normalized_chamfer, sample_even, sample_surface,
                                    train_correspondence)


def stick_figure(height: float = 1.7, arm: float = 0.75, leg: float = 0.47, width: float = 0.16,
                 boxy: bool = False) -> trimesh.Trimesh:
    """A T-pose figure standing on z = 0 facing +x: torso, head, two arms along y, two legs (metres)."""
    parts = []
    limb_r = 0.25 * width
    hip_z = 2.0 * leg + 0.02
    torso_len = 0.3 * height
    shoulder_z = hip_z + torso_len

    def capsule(length: float, radius: float, axis: str, center) -> trimesh.Trimesh:
        m = trimesh.creation.capsule(height=length, radius=radius, count=[24, 24])
        m.apply_translation([0, 0, -length / 2])
        if axis == "y":
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        return m.apply_translation(center)

    if boxy:
        parts.append(trimesh.creation.box([0.6 * width, 2 * width, torso_len],
                                          trimesh.transformations.translation_matrix([0, 0, hip_z + torso_len / 2])))
    else:
        parts.append(capsule(torso_len - 2 * width, width, "z", [0, 0, hip_z + torso_len / 2]))
    head_r = height - shoulder_z - 0.05
    parts.append(trimesh.creation.icosphere(3, radius=head_r / 2).apply_translation([0, 0, shoulder_z + 0.05 + head_r / 2]))
    for side in (1, -1):
        parts.append(capsule(arm, limb_r, "y", [0, side * (width + arm / 2), shoulder_z - limb_r]))
        for k in range(2):
            parts.append(capsule(leg - 2 * limb_r, limb_r * 1.3, "z",
                                 [0, side * 0.5 * width, hip_z - leg / 2 - k * leg]))
    return trimesh.util.concatenate(parts)


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def bench_sampling(n: int = 4096) -> dict:
    """Area-weighted candidates (8 N) and FPS to N on a ~20k-face stick figure."""
    mesh = stick_figure()
    rng = np.random.default_rng(0)
    cand, w1, c1 = _timed(lambda: sample_surface(mesh.vertices, mesh.faces, 8 * n, rng))
    _, w2, c2 = _timed(lambda: farthest_point_sampling(cand.points, n, rng))
    return {"faces": len(mesh.faces), "candidates": 8 * n, "sample_wall": w1, "sample_cpu": c1,
            "fps_wall": w2, "fps_cpu": c2}


def bench_geodesic(n: int = 4096, k: int = 32) -> dict:
    """Geodesic kNN at N samples on a ~14k-vertex subdivided capsule, limited against full Dijkstra."""
    mesh = trimesh.creation.capsule(height=1.0, radius=0.3, count=[60, 60]).subdivide()
    s = sample_even(mesh.vertices, mesh.faces, n, 0)
    nb, w, c = _timed(lambda: geodesic_knn(mesh.vertices, mesh.faces, s.points, s.face_ids, k=k))
    full, wf, cf = _timed(lambda: geodesic_knn(mesh.vertices, mesh.faces, s.points, s.face_ids, k=k,
                                               radius_factor=np.inf))
    return {"vertices": len(mesh.vertices), "limited_wall": w, "limited_cpu": c, "full_wall": wf,
            "full_cpu": cf, "same_answer": bool(np.array_equal(nb, full))}


def bench_training(n: int = 4096, steps: int = 500, threads: int = 1, train_human: bool = False,
                   lr: float = 1e-3) -> dict:
    """Train a human stick figure onto a shorter, boxier robot figure; time and quality."""
    human = stick_figure()
    robot = stick_figure(height=1.3, arm=0.5, leg=0.36, width=0.14, boxy=True)
    hs = sample_even(human.vertices, human.faces, n, 1000)
    rs = sample_even(robot.vertices, robot.faces, n, 9000)
    hf = CanonicalFrame.from_mesh(human.vertices, center=[0, 0, 0.96])
    rf = CanonicalFrame.from_mesh(robot.vertices, center=[0, 0, 0.74])
    hp, rp = hf.to_canonical(hs.points), rf.to_canonical(rs.points)
    nb = geodesic_knn(human.vertices, human.faces, hs.points, hs.face_ids)
    settings = TrainSettings(num_points=n, steps=steps, num_threads=threads, train_human=train_human, lr=lr)
    (out, hist), w, c = _timed(lambda: train_correspondence(hp, rp, nb, settings, progress=False))
    return {"steps": steps, "threads": threads, "train_human": train_human, "lr": lr, "wall": w, "cpu": c,
            "ms_per_step": 1e3 * w / steps, "chamfer_start": float(hist["chamfer"][0]),
            "chamfer_end": float(hist["chamfer"][-1]),
            "chamfer_at": {s: float(hist["chamfer"][s - 1]) for s in (50, 100, 200, 300, 500) if s <= steps},
            "normalized_chamfer": normalized_chamfer(out, rp, 1.0), "coverage": coverage(rp, out, 1.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--human", action="store_true", help="also train the human (reference batch 2)")
    ap.add_argument("--only", choices=["sampling", "geodesic", "training"], default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.only in (None, "sampling"):
        print("sampling", bench_sampling())
    if args.only in (None, "geodesic"):
        print("geodesic", bench_geodesic())
    if args.only in (None, "training"):
        print("training", bench_training(steps=args.steps, threads=args.threads, train_human=args.human, lr=args.lr))


if __name__ == "__main__":
    main()
