"""Speed of the scene/interaction pieces on G1 (run with OPENBLAS_NUM_THREADS=1).

    python scripts/bench_interaction.py [--repeat 50]

Measures: the environment contact map (456 source points vs 1024 samples, cKDTree built per frame
for a moving object, reused for a static scene), the contact residual (128 rows), the penetration
rows of G1's collision set against a box (coal), the CoACD split of an L-shaped mesh, and the
step_box demo through the Retargeter with and without the scene (15 fps, no filter).

Measured 2026-12-12 on the shared 2-core machine (other engineers' jobs running), --repeat 30:
contact map 0.29 ms (0.12 ms with the static scene's tree reused), contact residual (128 points)
0.02 ms, penetration rows (G1 feet on a box: 60 rows = witness + 4 plane rows per pair) 2.7 ms,
CoACD on an L-shaped mesh 0.75 s (2 parts), step_box on G1 18.5 ms per frame with the scene and
18.5 ms without (the difference is within the noise of the loaded machine).
Again after the spread choice of plane-row vertices (--repeat 10): penetration rows 2.5 ms (same 60
rows), step_box on G1 15.6 ms per frame with the scene and 10.3 ms without (one run each, loaded machine).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _timeit(fn, repeat: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def bench(repeat: int = 50) -> dict:
    import pinocchio as pin
    import trimesh
    from scipy.spatial import cKDTree

    from umr_pin.retarget.environment import EnvironmentCollision, EnvironmentContact, environment_map
    from umr_pin.retarget.points import BoundPoints
    from umr_pin.robot.collision import CollisionSet
    from umr_pin.robot.model import RobotModel
    from umr_pin.scene import (
        Scene,
        SceneGeometry,
        SceneObject,
        box_mesh,
        convex_parts,
        identity_poses,
        sample_scene,
        with_convex_parts,
    )

    rng = np.random.default_rng(0)
    out: dict = {}
    v, f = box_mesh([0.4, 0.6, 0.2])
    P = identity_poses(1)
    P[0, :3] = [0.3, 0.0, 0.1]
    scene = with_convex_parts(Scene((SceneObject("box", v, f, P),)))
    env = sample_scene(scene).world(0)
    src = rng.uniform([-0.2, -0.4, 0.0], [0.6, 0.4, 1.5], size=(456, 3))
    src[:128, 2] = 0.2 + rng.uniform(0, 0.05, 128)
    tree = cKDTree(env)
    out["contact_map_ms"] = 1e3 * _timeit(lambda: environment_map(src, env), repeat)
    out["contact_map_static_tree_ms"] = 1e3 * _timeit(lambda: environment_map(src, env, tree=tree), repeat)

    g1 = RobotModel.load("g1")
    model, data = g1.model, g1.model.createData()
    n = 456
    pts = BoundPoints(rng.integers(1, model.njoints, n), rng.normal(size=(n, 3)) * 0.05, rng.normal(size=(n, 3)))
    q = g1.tpose.copy()
    blk = EnvironmentContact(pts, np.arange(128), rng.normal(size=(128, 3)), np.zeros((128, 3)), 1.0)
    kin = pts.evaluate(model, data, q)
    out["contact_residual_128_ms"] = 1e3 * _timeit(lambda: blk.residual(model, data, q, kin), repeat)
    cs = CollisionSet(g1)
    P[0, :3] = [0.05, 0.0, -0.09]  # box top 1 cm above the floor: the feet touch it
    geo = SceneGeometry.build(with_convex_parts(Scene((SceneObject("box", v, f, P),))))
    rows = EnvironmentCollision(cs, geo.at(0))
    out["penetration_rows"] = len(rows.rows(model, data, q))
    out["penetration_rows_ms"] = 1e3 * _timeit(lambda: rows.rows(model, data, q), repeat)

    a = trimesh.creation.box(extents=[1.0, 0.4, 0.2], transform=trimesh.transformations.translation_matrix([0.5, 0.2, 0.1]))
    b = trimesh.creation.box(extents=[0.2, 0.4, 1.0], transform=trimesh.transformations.translation_matrix([0.1, 0.2, 0.5]))
    m = trimesh.boolean.union([a, b])
    t0 = time.perf_counter()
    parts = convex_parts(m.vertices, m.faces)
    out["coacd_L_shape_s"] = time.perf_counter() - t0
    out["coacd_L_shape_parts"] = len(parts)

    import dataclasses

    from umr_pin.correspondence.build import build_correspondence
    from umr_pin.correspondence.train import TrainSettings
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.settings import PostprocessSettings, RetargetSettings
    from umr_pin.sources.anny_body import AnnyBody
    from umr_pin.sources.interaction_demo import step_box

    body = AnnyBody.load()
    corr = build_correspondence(g1, body, dataclasses.replace(TrainSettings.fast(), num_points=1024, steps=40),
                                progress=False)
    demo = step_box(body)
    ids = np.arange(0, demo.motion.n_frames, 2)
    for label, sc in (("with_scene", demo.scene), ("without_scene", None)):
        rt = Retargeter(g1, corr, RetargetSettings(postprocess=PostprocessSettings(filter=False, project=False)),
                        collision_set=cs, scene=sc)
        t0 = time.perf_counter()
        rt.run(demo.motion, frames=ids, progress=False)
        out[f"step_box_{label}_ms_per_frame"] = 1e3 * (time.perf_counter() - t0) / len(ids)
    pin.computeJointJacobians(model, data, q)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50)
    print(json.dumps(bench(ap.parse_args().repeat), indent=2))
