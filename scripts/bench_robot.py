"""Benchmarks of the robot surface and collision set (run: ``python scripts/bench_robot.py [what ...]``).

* ``surface``: time of :func:`robot_surface` at N = 4096 per robot, exterior / raw area.
* ``coverage``: FPS coverage with N x 8, N x 32 (the default) and N x 96 (the reference's count)
  candidates on the exterior faces: distance from a dense exterior sample to the nearest of the
  N points (max / 99th percentile / mean).
* ``collision``: per-frame cost of floor + self distances on G1 (hulls vs raw meshes) and the
  hull approximation error against the raw meshes over random configurations.
"""

from __future__ import annotations

import logging
import sys
import time

import numpy as np

log = logging.getLogger("bench_robot")


def bench_surface(robot_ids=("g1", "talos", "gr1t2"), n_points: int = 4096) -> dict:
    """Seconds to build each robot's surface (cold: no cache; robot load and T-pose excluded)."""
    from umr_pin.robot import RobotModel
    from umr_pin.robot.surface import robot_surface

    out = {}
    for rid in robot_ids:
        robot = RobotModel.load(rid)
        robot.tpose  # noqa: B018  (T-pose solve is not part of the surface cost)
        t = time.perf_counter()
        s = robot_surface(robot, n_points=n_points)
        dt = time.perf_counter() - t
        t = time.perf_counter()
        robot_surface(robot, n_points=n_points)
        cached = time.perf_counter() - t
        out[rid] = {"seconds": dt, "cached_seconds": cached, "exterior_over_raw_area": s.exterior_area / s.raw_area,
                        "exterior_faces": len(s.mesh_faces)}
        print(f"surface {rid}: {dt:.2f} s (cached {cached * 1e6:.0f} us), exterior/raw area "
              f"{s.exterior_area / s.raw_area:.3f}, {len(s.mesh_faces)} exterior faces")
    return out


def bench_coverage(robot_id: str = "g1", n_points: int = 4096, oversamples=(8, 32, 96)) -> dict:
    """Covering radius (m) of the FPS points over 200k exterior samples, per candidate oversampling."""
    from scipy.spatial import cKDTree

    from umr_pin.sampling import sample_surface
    from umr_pin.robot import RobotModel
    from umr_pin.robot.surface import robot_surface

    robot = RobotModel.load(robot_id)
    out = {}
    for m in oversamples:
        t = time.perf_counter()
        s = robot_surface(robot, n_points=n_points, oversample=m)
        dt = time.perf_counter() - t
        dense = sample_surface(s.mesh_vertices, s.mesh_faces, 200_000, np.random.default_rng(123)).points
        d, _ = cKDTree(s.points).query(dense)
        out[m] = {"max": float(d.max()), "p99": float(np.percentile(d, 99)), "mean": float(d.mean()), "seconds": dt}
        print(f"coverage {robot_id} oversample {m}: max {d.max() * 1e3:.1f} mm, p99 {np.percentile(d, 99) * 1e3:.1f} mm, "
              f"mean {d.mean() * 1e3:.2f} mm ({dt:.2f} s)")
    return out


def _raw_geometry_model(cs):
    """Copy of the collision set's geometry model with every hull replaced by its raw BVH mesh."""
    import coal
    import pinocchio as pin


    parts = cs.robot.link_geometry.parts(("collision", "visual"))
    meshes = {}
    for ps in parts.values():
        for p in ps:
            gm = cs.robot.collision_model if p.source == "collision" else cs.robot.visual_model
            if p.source != "skeleton":
                meshes[f"{p.source}:{gm.geometryObjects[p.geometry_index].name}"] = p.mesh
    raw = pin.GeometryModel()
    for k, g in enumerate(cs.geometry_model.geometryObjects):
        geom = g.geometry
        if k < cs.n_objects and cs.objects[k].kind == "hull":
            m = meshes[g.name]
            bvh = coal.BVHModelOBBRSS()
            bvh.beginModel(len(m.faces), len(m.vertices))
            bvh.addVertices(np.ascontiguousarray(m.vertices, dtype=float))
            bvh.addTriangles(np.ascontiguousarray(m.faces, dtype=np.int64))
            bvh.endModel()
            geom = bvh
        raw.addGeometryObject(pin.GeometryObject(g.name, g.parentJoint, g.parentFrame, g.placement, geom))
    for cp in cs.geometry_model.collisionPairs:
        raw.addCollisionPair(pin.CollisionPair(cp.first, cp.second))
    return raw, meshes


def bench_collision(robot_id: str = "g1", n_configs: int = 30, seed: int = 0) -> dict:
    """Per-frame floor + self cost (hulls vs raw meshes) and hull error vs raw meshes on random poses."""
    import pinocchio as pin

    from umr_pin.robot import RobotModel
    from umr_pin.robot.collision import CollisionSet

    robot = RobotModel.load(robot_id)
    t = time.perf_counter()
    cs = CollisionSet(robot)
    build = time.perf_counter() - t
    rng = np.random.default_rng(seed)
    # a smooth random walk (what a per-frame retarget sees) and independent random poses (for the error)
    walk, q = [], robot.tpose.copy()
    for _ in range(300):
        q = q.copy()
        q[7:] = np.clip(q[7:] + rng.normal(0.0, 0.02, robot.n_joints), robot.lower, robot.upper)
        walk.append(q)
    for q in walk[:20]:  # warm-up
        cs.floor_distances(q)
        cs.self_distances(q, update=False)
    t = time.perf_counter()
    active = 0
    for q in walk:
        cs.floor_distances(q)
        active += len(cs.self_distances(q, update=False).phi)
    per_frame = (time.perf_counter() - t) / len(walk)
    # the C++ part alone: placements + coal distances for the floor and the active self pairs
    gm, gd = cs.geometry_model, cs.geometry_data
    for k in range(cs.n_objects):
        gd.activateCollisionPair(k)
    t = time.perf_counter()
    for q in walk:
        cs.update(q)
        pin.computeDistances(gm, gd)
    cpp = (time.perf_counter() - t) / len(walk)
    for k in range(cs.n_objects):
        gd.deactivateCollisionPair(k)

    raw, meshes = _raw_geometry_model(cs)
    raw_data = pin.GeometryData(raw)
    raw_data.deactivateAllCollisionPairs()
    index = {(cp.first, cp.second): i for i, cp in enumerate(cs.geometry_model.collisionPairs)}
    # raw-mesh cost of the same work: floor vertex scan + the same self pairs with BVH meshes
    sample = walk[::10]
    t = time.perf_counter()
    for q in sample:
        s = cs.self_distances(q)
        pin.updateGeometryPlacements(robot.model, cs._pin_data, raw, raw_data, q)
        for k in range(cs.n_objects):
            pin.computeDistance(raw, raw_data, k)  # BVH vs half-space (coal)
        for a, b in s.pairs:
            pin.computeDistance(raw, raw_data, index[(int(a), int(b))])
    raw_self = (time.perf_counter() - t) / len(sample)

    floor_err, pair_err, pair_raw = [], [], []
    for _ in range(n_configs):
        q = robot.tpose.copy()
        q[7:] = np.clip(q[7:] + rng.normal(0.0, 0.6, robot.n_joints), robot.lower, robot.upper)
        f = cs.floor_distances(q)
        pin.updateGeometryPlacements(robot.model, cs._pin_data, raw, raw_data, q)
        for k, obj in enumerate(cs.objects):
            if obj.kind != "hull":
                continue
            M = raw_data.oMg[k]
            z = (np.asarray(meshes[obj.name].vertices) @ M.rotation.T + M.translation)[:, 2].min()
            floor_err.append(abs(z - f.phi[k]))
        s = cs.self_distances(q, threshold=0.1, update=False)
        for (a, b), d in zip(s.pairs, s.phi):
            if cs.objects[a].kind != "hull" and cs.objects[b].kind != "hull":
                continue
            r = pin.computeDistance(raw, raw_data, index[(int(a), int(b))]).min_distance
            if r > 1e-6 and d > 0:  # raw BVH distances are unsigned: compare separated pairs
                pair_err.append(r - d)
                pair_raw.append(r)
    floor_err, pair_err, pair_raw = np.array(floor_err), np.array(pair_err), np.array(pair_raw)
    near = pair_raw < 0.02
    res = {"build_seconds": build, "per_frame_ms": per_frame * 1e3, "cpp_per_frame_ms": cpp * 1e3,
               "mean_active_pairs": active / len(walk), "raw_self_ms": raw_self * 1e3,
               "floor_err_max_mm": float(floor_err.max() * 1e3),
               "pair_err_max_mm": float(pair_err.max() * 1e3), "pair_err_p95_mm": float(np.percentile(pair_err, 95) * 1e3),
               "pair_err_min_mm": float(pair_err.min() * 1e3), "n_pairs_compared": len(pair_err),
               "pair_err_near_max_mm": float(pair_err[near].max() * 1e3) if near.any() else float("nan"),
               "pair_err_near_median_mm": float(np.median(pair_err[near]) * 1e3) if near.any() else float("nan")}
    print(f"collision {robot_id}: build {build:.2f} s, {cs.n_objects} objects, {len(cs.pairs)} self pairs; "
          f"floor+self per frame {per_frame * 1e3:.3f} ms (C++ placements+distances {cpp * 1e3:.3f} ms, "
          f"{active / len(walk):.0f} active self pairs); floor + the same self pairs on raw meshes "
          f"{raw_self * 1e3:.1f} ms")
    print(f"hull error vs raw meshes over {n_configs} poses: floor max {floor_err.max() * 1e3:.4f} mm; "
          f"pair (raw - hull) max {pair_err.max() * 1e3:.2f} mm, p95 {np.percentile(pair_err, 95) * 1e3:.2f} mm, "
          f"min {pair_err.min() * 1e3:.4f} mm over {len(pair_err)} separated pairs; pairs closer than 2 cm "
          f"({near.sum()}): max {res['pair_err_near_max_mm']:.2f} mm, median {res['pair_err_near_median_mm']:.2f} mm")
    return res


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING)
    what = sys.argv[1:] or ["surface", "coverage", "collision"]
    if "surface" in what:
        bench_surface()
    if "coverage" in what:
        bench_coverage()
    if "collision" in what:
        bench_collision()
