"""Speed of Stage I on this machine: sampling, geodesic graph, training at N = 4096.

Run: ``python scripts/bench_correspondence.py [--steps 500] [--threads 1] [--quick]``. Prints one line
per measurement (wall and CPU seconds). The clouds are synthetic stick figures (capsules and boxes in
a T-pose), so nothing outside the package is read; ``--only real`` uses the Anny body and the G1 surface.

Measured on 2026-12-12 (2 shared cores, load average 5-7, so wall time is about 3x CPU time):

* sampling: 32,768 area-weighted candidates 10 ms; FPS to 4096 0.17-0.19 s CPU.
* geodesic k = 32, N = 4096: 14.4k-vertex capsule 1.16 s CPU (full Dijkstra rows 16.0 s, same answer);
  Anny body (13.7k vertices) 0.61-0.70 s CPU.
* training step, N = 4096, one thread: 112-114 ms CPU (dense max-pool backward 226 ms); 2 threads under
  this load are slower (1041 ms wall).
* Anny -> G1 (normalised Chamfer, left hand / forearm / foot slots on the matching links): untrained
  template 0.0353, 1.00 / 1.00 / 0.01, coverage 47 %; 500 steps at 1e-3 0.00681, 1.00 / 0.91 / 0.42 (55 s
  CPU); 150 at 2e-3 0.00665, 1.00 / 0.90 / 0.56 (17 s); 100 at 3e-3 0.00655, 1.00 / 0.83 / 0.60 (11 s);
  60 at 5e-3 0.00969, feet 0.11. Coverage 100 % for all trained runs.
* build_correspondence Anny -> G1 with TrainSettings.fast(): 20.7 s CPU (49 s wall); cache hit 0.1 s.

Stage I end to end, ``--only stage1`` (:func:`bench_stage1`: ``build_correspondence(robot, AnnyBody)``,
N = 4096, the default TrainSettings.fast() = 150 steps at lr 2e-3, one thread), 2026-12-12:

* G1, load average 2.3: 25.7 s wall / 23.4 s CPU in all: sampling 4.35 s (the robot exterior
  surface ~4 s, human FPS 0.2 s), geodesic 0.77 s, training 19.1 s (127 ms a step), binding 1.30 s
  (exact closest point over 184k exterior faces + joint frames); cache hit 0.07 s. Under load 5-6
  (other engineers' tests) the same build took 30.1 s (training 21.8 s).
  Quality: Chamfer 0.00384 of the height, coverage 1.00, semantic (95 % rule) 1.00 for both hands,
  both feet and the head, no uncovered link; feet beyond the ankle 0.59 / 0.63.
* Same settings, load 4-6: Talos 37.6 s (training 31.1 s), Chamfer 0.00503; iCub 32.1 s, Chamfer
  0.00440; GR1T2 89.6 s (load ~6; sampling 15.8 s, training 69.6 s), Chamfer 0.00394. All: coverage
  1.00, semantic 1.00 for every checked segment, no uncovered link.
* Centring and schedule variants (feet beyond the ankle, head): see :mod:`umr_pin.correspondence.build`.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np
import trimesh

from umr_pin.correspondence import (
    CanonicalFrame,
    TrainSettings,
    coverage,
    farthest_point_sampling,
    geodesic_knn,
    normalized_chamfer,
    sample_even,
    sample_surface,
    train_correspondence,
)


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
    (out, hist), w, c = _timed(lambda settings=settings: train_correspondence(hp, rp, nb, settings, progress=False))
    return {"steps": steps, "threads": threads, "train_human": train_human, "lr": lr, "wall": w, "cpu": c,
            "ms_per_step": 1e3 * w / steps, "chamfer_start": float(hist["chamfer"][0]),
            "chamfer_end": float(hist["chamfer"][-1]),
            "chamfer_at": {s: float(hist["chamfer"][s - 1]) for s in (50, 100, 200, 300, 500) if s <= steps},
            "normalized_chamfer": normalized_chamfer(out, rp, 1.0), "coverage": coverage(rp, out, 1.0)}


def bench_step(n: int = 4096, steps: int = 20, threads: int = 1) -> dict:
    """CPU time per training step, exact sparse max-pool backward against the dense one (same answer)."""
    human = stick_figure()
    hs = sample_even(human.vertices, human.faces, n, 1000)
    rs = sample_even(human.vertices * [0.8, 0.8, 0.75], human.faces, n, 9000)
    nb = geodesic_knn(human.vertices, human.faces, hs.points, hs.face_ids)
    out = {}
    train_correspondence(hs.points, rs.points, nb, TrainSettings(num_points=n, steps=2, num_threads=threads), progress=False)
    for sparse in (True, False):
        settings = TrainSettings(num_points=n, steps=steps, num_threads=threads, sparse_backward=sparse)
        _, w, c = _timed(lambda settings=settings: train_correspondence(hs.points, rs.points, nb, settings,
                                                                             progress=False))
        out["sparse" if sparse else "dense"] = {"wall_ms": round(1e3 * w / steps, 1), "cpu_ms": round(1e3 * c / steps, 1)}
    return out


def _real_pair(n: int = 4096):
    """Anny's default T-pose body and the G1 exterior surface (both need their caches/packages)."""
    from umr_pin.correspondence import (
        CanonicalFrame,
        pelvis_center_from_segments,
        point_labels,
    )
    from umr_pin.robot.model import RobotModel
    from umr_pin.robot.surface import robot_surface
    from umr_pin.sources.anny_body import AnnyBody

    body = AnnyBody.load()
    labels = body.segment_labels()
    hs = sample_even(body.template, body.faces, n, 1000)
    hf = CanonicalFrame.from_mesh(body.template, pelvis_center_from_segments(body.template, labels), name="anny")
    robot = RobotModel.load("g1")
    surf = robot_surface(robot, n_points=n, seed=9000)
    pelvis = robot.forward(robot.tpose).oMi[1].translation.copy()  # the free-flyer (pelvis) joint
    rf = CanonicalFrame.from_mesh(surf.mesh_vertices, pelvis, name="g1")
    slot_labels = point_labels(body.faces, hs.face_ids, hs.barycentric, labels)
    return body, hs, hf, slot_labels, robot, surf, rf


def _segment_shares(slot_labels, robot, surf, points_world) -> dict:
    """Share of each limb segment's slots bound to a robot link of the same side and limb (G1 names)."""
    from umr_pin.correspondence import bind_to_mesh

    b = bind_to_mesh(points_world, surf.mesh_vertices, surf.mesh_faces)
    names = np.array(robot.model.names)[surf.mesh_joint_ids[b.face_ids]]
    rules = {"Hand": ("wrist",), "ForeArm": ("elbow", "wrist"), "Arm": ("shoulder", "elbow"),
             "UpLeg": ("hip",), "Leg": ("knee",), "Foot": ("ankle",)}
    out = {}
    for side in ("left", "right"):
        for part, keys in rules.items():
            from umr_pin.sources.segments import INDEX
            mine = slot_labels == INDEX[side + part]
            ok = np.array([n.startswith(side) and any(k in n for k in keys) for n in names[mine]])
            out[side + part] = round(float(ok.mean()), 3) if ok.size else float("nan")
    left = np.isin(slot_labels, [INDEX[s] for s in INDEX if s.startswith("left")])
    out["left_on_left_links"] = round(float(np.mean([n.startswith("left") for n in names[left]])), 3)
    out["bind_distance_mm_p95"] = round(1e3 * float(np.percentile(b.distance, 95)), 2)
    return out


def bench_real(schedules: tuple[tuple[int, float], ...] = ((500, 1e-3), (100, 3e-3)), threads: int = 1,
               train_human: bool = False) -> list[dict]:
    """Anny -> G1 at N = 4096: geodesic time on the 13.7k-vertex body, training time and quality per
    schedule ``(steps, lr)`` (all schedules in one process, on the same samples; 0 steps = the untrained
    template, a baseline)."""
    body, hs, hf, slot_labels, robot, surf, rf = _real_pair()
    nb, wg, cg = _timed(lambda: geodesic_knn(body.template, body.faces, hs.points, hs.face_ids))
    hp, rp = hf.to_canonical(hs.points), rf.to_canonical(surf.points)
    rows = [{"geodesic_vertices": len(body.template), "geodesic_wall": wg, "geodesic_cpu": cg}]
    for st, lr in schedules:
        if st == 0:  # baseline: no training, the template itself (recon = template at initialisation)
            out, hist, w, c = hp, {"chamfer": np.full(1, np.nan)}, 0.0, 0.0
        else:
            settings = TrainSettings(steps=st, num_threads=threads, lr=lr, train_human=train_human)
            (out, hist), w, c = _timed(lambda settings=settings: train_correspondence(hp, rp, nb, settings,
                                                                                      progress=False))
        world = rf.from_canonical(out)
        rows.append({"steps": st, "lr": lr, "threads": threads, "train_human": train_human, "wall": round(w, 1), "cpu": round(c, 1),
                     "ms_per_step_cpu": round(1e3 * c / max(st, 1), 1),
                     "chamfer_start": float(hist["chamfer"][0]), "chamfer_end": float(hist["chamfer"][-1]),
                     "normalized_chamfer": round(normalized_chamfer(out, rp, 1.0), 5),
                     "coverage_3pct": coverage(rp, out, 1.0),
                     **_segment_shares(slot_labels, robot, surf, world)})
        print(rows[-1], flush=True)
    return rows


def bench_stage1(robot_id: str = "g1", n: int = 4096, steps: int | None = None, lr: float | None = None) -> dict:
    """``build_correspondence`` end to end (Anny template -> robot, N points, a fresh cache folder):
    seconds per part (sampling includes the robot surface), wall and CPU totals, the cache-hit time
    and the quality report (Chamfer, coverage, semantic shares)."""
    import tempfile

    from umr_pin.correspondence import build_correspondence
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.anny_body import AnnyBody

    over = {"num_points": n, **({"steps": steps} if steps else {}), **({"lr": lr} if lr else {})}
    settings = TrainSettings.fast(**over)
    robot = RobotModel.load(robot_id)
    robot.tpose  # noqa: B018  (the T-pose solve is not part of Stage I)
    body = AnnyBody.load()
    with tempfile.TemporaryDirectory() as folder:
        corr, w, c = _timed(lambda: build_correspondence(robot, body, settings, cache_dir=folder, progress=False))
        _, w_hit, _ = _timed(lambda: build_correspondence(robot, body, settings, cache_dir=folder, progress=False))
    qual = corr.quality
    return {"robot": robot_id, "n": n, "steps": settings.steps, "lr": settings.lr, "wall": round(w, 1),
            "cpu": round(c, 1), "cache_hit_wall": round(w_hit, 2), "seconds": qual["seconds"],
            "chamfer": qual["chamfer"], "coverage": qual["coverage"], "semantic": qual["semantic"],
            "semantic_distal": qual["semantic_distal"], "uncovered_links": qual["uncovered_links"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--human", action="store_true", help="also train the human (reference batch 2)")
    ap.add_argument("--only", choices=["sampling", "geodesic", "training", "step", "real", "stage1"], default=None)
    ap.add_argument("--robot", default="g1", help="robot of --only stage1 (its steps: --steps, default fast's 150)")
    ap.add_argument("--real", default="500@1e-3,100@3e-3", help="schedules steps@lr for --only real")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.only in (None, "sampling"):
        print("sampling", bench_sampling())
    if args.only in (None, "geodesic"):
        print("geodesic", bench_geodesic())
    if args.only in (None, "training"):
        print("training", bench_training(steps=args.steps, threads=args.threads, train_human=args.human, lr=args.lr))
    if args.only in (None, "step"):
        print("step", bench_step(threads=args.threads))
    if args.only == "stage1":
        print("stage1", bench_stage1(args.robot, steps=args.steps if args.steps != 500 else None), flush=True)
    if args.only == "real":
        schedules = tuple((int(a), float(b)) for a, b in (x.split("@") for x in args.real.split(",")))
        print("real", bench_real(schedules, args.threads, args.human))


if __name__ == "__main__":
    main()
