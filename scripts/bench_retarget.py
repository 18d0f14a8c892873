"""Speed of Stage II on the Unitree G1 29-dof: the building blocks, and the whole Retargeter.

Run: ``python scripts/bench_retarget.py`` (blocks: one line per measurement, milliseconds, best of
several repeats: the machine is shared) or ``python scripts/bench_retarget.py --stage2 [--memory]``
(end to end on the built-in demo: :func:`bench_targets`, :func:`bench_stage2`, :func:`bench_memory`).
Every function returns its numbers as a dict.

Measured 2026-12-12 on this 2-core machine shared with other sessions (load average 2.5-3.5; the
numbers move by up to 2x between runs), one thread, demo (241 frames, 13.7k vertices), 449
selected points of a 4096-point stand-in correspondence, floor points (correspondence points + link
hull corners) + floor collision + self-collision on, 1.9 Gauss-Newton iterations per frame:

    targets alone (transport, T-pose-offset normals, pelvis, heading)      2900-4200 frames/s
    sequential, whole run incl. filter + projection, without the source    47-74 frames/s
    sequential, including the source's own vertex posing (2.7-6 ms/frame)  42-62 frames/s
    bidirectional, without the source                                      28-54 frames/s
    split, ms per frame (sequential, best run): contacts 2.2, FK+Jacobians 2.0-2.7, residual
        assembly 1.8-1.9, collision (coal on the CollisionSet, once per frame) 1.9-2.0, QP
        (ProxSuite + trust region) 2.2-2.5, targets 0.3, projection 0.4-0.5, filter 0.01,
        other Python 0.4-1.1
    memory: peak RSS unchanged (+0.01 MB per 1000 frames) over a 3000-frame clip (~1.1 GB
        total, mostly the loaded robot meshes and body model): a 10-minute clip stays well
        under 2 GB.

2026-12-17 (quiet machine): the run now poses only the vertices its targets read (the selected,
pelvis and hip triangles and the body's hull vertices, ~4,000 of 13,718): source posing 0.35 ms per
frame (2840 frames/s, was 1.16 ms on the whole mesh), sequential 81-95 frames/s.

2026-12-17, later (load about 1; G1 demo, trained correspondence): ProxSuite's PrimalDualLDLT
backend (81 -> 104 frames/s), the floor broad phases (floor points and the projection's object
distances read only the links near the floor: -> 117), the self-contact map on its allowed entries
(1.4 -> 0.7 ms per frame); the hard no-slip rows then cost about 5 %: ``scripts/bench.py`` measured
98 frames/s sequential, 47 bidirectional.

2026-12-17, evening: the contact lock after the filter (about 15 % of the run) and the QP's
working set (of ~210 rows median 5 active; 79-82 -> 98-100 frames/s without the lock):
``scripts/bench.py`` measured 84 frames/s sequential, 41 bidirectional.

2026-12-17, session 5: point rows factored per joint (normal equations from 6 x 6 sums, formed only
when a step reads them), a distance bound that skips far self pairs, one copy of ``data.oMi`` per
placement read, relaxed QPs through the working set and the bidirectional lock's held sets fixed:
``scripts/bench.py`` measured 91 frames/s sequential, 47 bidirectional (interleaved with the code
before: 92-97 against 83-90 sequential).

2026-12-18 (AMD EPYC): the bidirectional mode forks its backward pass beside the forward one when
two CPUs are free (``Retargeter.run(parallel=None)``, the same bits): 85-87 against 47-50 frames/s
in one process on the G1 demo (alternated runs); ``bench_stage2`` reports both, and times its split
in one process (a forked pass's timers stay in the child).

The issue's targets (>= 600 frames/s sequential, >= 300 bidirectional) are NOT met: the per-frame
work is ~40 numpy / Pinocchio / coal calls from Python per iteration, each 20-200 us here.
:func:`bench_library_time` measures the part a compiled loop would keep, the time inside
Pinocchio, coal and the QP solver (2026-12-18, G1 demo, EPYC): 2.1 ms a frame of ~11 with
ProxSuite (1.3 of it ProxSuite's 4.1 warm solves a frame), 1.0 ms with DAQP, so at most ~480 and
~960 frames/s for a loop that makes the same calls with no Python at all.
"""

from __future__ import annotations

import os

# Small dense products (J^T J of ~3000 x 35) are slower with threaded OpenBLAS on a shared 2-core
# machine (0.9 ms vs 0.2 ms, with spikes over 100 ms under load): the solver is meant to run one
# thread per process (batch = process parallelism), so measure it that way.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import site
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

from umr_pin.retarget.blocks import NormalEquations, stack_residuals
from umr_pin.retarget.collision import floor_distances, self_distances
from umr_pin.retarget.constraints import (
    FloorCollision,
    FloorPoints,
    JointLimits,
    SelfCollision,
)
from umr_pin.retarget.ground import GroundAnchors, GroundContact
from umr_pin.retarget.points import BoundPoints
from umr_pin.retarget.qp import QPSettings, StepQP
from umr_pin.retarget.self_contact import SelfContactPairs
from umr_pin.retarget.smoothness import AccelerationSmoothness, VelocitySmoothness
from umr_pin.retarget.step import FrameSolver
from umr_pin.retarget.tracking import NormalTracking, PointTracking


def g1_paths() -> tuple[str, list[str]]:
    share = Path(site.getsitepackages()[0]) / "cmeel.prefix" / "share"
    return str(share / "example-robot-data/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"), [str(share)]


def surface_points(model: pin.Model, collision: pin.GeometryModel, n: int, rng: np.random.Generator) -> BoundPoints:
    """n points on the collision hulls' vertices, in their joint frames (a stand-in for Stage I slots)."""
    import coal

    joints, pos = [], []
    for go in collision.geometryObjects:
        g = go.geometry
        if isinstance(g, coal.BVHModelBase):
            g.buildConvexHull(False, "Qt")
            verts = np.array(g.convex.points())
        else:
            verts = rng.normal(size=(20, 3)) * 0.02
        M = go.placement
        pos.append(verts @ M.rotation.T + M.translation)
        joints.append(np.full(len(verts), go.parentJoint))
    pos, joints = np.concatenate(pos), np.concatenate(joints)
    pick = rng.choice(len(pos), size=n, replace=len(pos) < n)
    return BoundPoints(joints[pick], pos[pick], rng.normal(size=(n, 3)))


def best_ms(f, number: int = 20, repeat: int = 7) -> float:
    return min(timeit.repeat(f, number=number, repeat=repeat)) / number * 1e3


def _g1():
    """(RobotModel, its CollisionSet) of the registry G1."""
    from umr_pin.robot.collision import CollisionSet
    from umr_pin.robot.model import RobotModel

    robot = RobotModel.load("g1")
    return robot, CollisionSet(robot)


def bench(seed: int = 0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    robot, cset = _g1()
    model, collision = robot.model, robot.collision_model
    data = model.createData()
    lim = JointLimits.from_model(model)
    q = pin.neutral(model)
    q[2] = 0.79
    q[7:] = np.clip(rng.normal(scale=0.2, size=model.nq - 7), lim.lower[7:], lim.upper[7:])
    out: dict[str, float] = {}

    sel = surface_points(model, collision, 456, rng)          # the selected set I
    every = surface_points(model, collision, 4096, rng)       # all slots, for the floor rows
    out["points456_fk_jac"] = best_ms(lambda: sel.evaluate(model, data, q))
    p500 = surface_points(model, collision, 500, rng)
    out["points500_fk_jac"] = best_ms(lambda: p500.evaluate(model, data, q))
    out["points4096_fk_positions"] = best_ms(lambda: (pin.forwardKinematics(model, data, q), every.positions(data)))

    kin = sel.evaluate(model, data, q)
    idx = np.arange(456)
    low = np.argsort(kin.positions[:, 2])[:64]
    pairs = rng.choice(456, size=(256, 2))
    q_prev = pin.integrate(model, q, rng.normal(scale=0.01, size=model.nv))
    q_prev2 = pin.integrate(model, q_prev, rng.normal(scale=0.01, size=model.nv))
    blocks = [PointTracking(sel, idx, kin.positions + 0.01, weights=10.0),
              NormalTracking(sel, idx, kin.normals, weights=5.0),
              GroundContact(sel, low, np.zeros(64)),
              GroundAnchors(sel, low[:32], kin.positions[low[:32]] * [1, 1, 0]),
              SelfContactPairs(sel, pairs, rng.uniform(0, 0.3, 256)),
              VelocitySmoothness(q_prev), AccelerationSmoothness(q_prev, q_prev2=q_prev2)]

    def assemble():
        k = sel.evaluate(model, data, q)
        r, J = stack_residuals(blocks, model, data, q, k)
        return r, J, J.T @ J

    out["assembly_fk_blocks_JtJ"] = best_ms(assemble)
    # what the solver does: J^T J summed per joint (NormalEquations), J never stacked
    out["assembly_fk_normal_equations"] = best_ms(
        lambda: NormalEquations(blocks, model, data, q, sel.evaluate(model, data, q)).JtJ)
    r, J, _ = assemble()
    out["residual_rows"] = float(len(r))

    out["collision_floor_and_self_0.1m"] = best_ms(lambda: (floor_distances(cset, q, threshold=0.1),
                                                             self_distances(cset, q, threshold=0.1)))
    floor_pts = FloorPoints(every)
    cons = [floor_pts, FloorCollision(cset), SelfCollision(cset)]
    out["constraint_rows_all"] = best_ms(lambda: [c.rows(model, data, q) for c in cons])
    rows = [c.rows(model, data, q) for c in cons]
    out["constraint_rows_count"] = float(sum(len(x) for x in rows))
    lb, ub = lim.bounds(model, q)

    qp_warm = StepQP(model.nv, settings=QPSettings(trust_radius=np.inf))
    qp_warm.solve(r, J, lb, ub, rows)
    out["qp_warm_no_trust"] = best_ms(lambda: qp_warm.solve(r * rng.uniform(0.9, 1.1), J, lb, ub, rows))
    out["qp_cold_no_trust"] = best_ms(lambda: StepQP(model.nv, settings=QPSettings(trust_radius=np.inf))
                                      .solve(r, J, lb, ub, rows), number=5)
    qp_tr = StepQP(model.nv)
    r_big = r * 30.0
    qp_tr.solve(r_big, J, lb, ub, rows)
    out["qp_warm_trust_active"] = best_ms(lambda: qp_tr.solve(r_big, J, lb, ub, rows))
    out["qp_trust_solves"] = float(qp_tr.solve(r_big, J, lb, ub, rows).solves)
    # the DAQP backend (cold by design) on the same problems
    qp_daqp = StepQP(model.nv, settings=QPSettings(trust_radius=np.inf, backend="daqp"))
    out["qp_daqp_no_trust"] = best_ms(lambda: qp_daqp.solve(r * rng.uniform(0.9, 1.1), J, lb, ub, rows))
    qp_daqp_tr = StepQP(model.nv, settings=QPSettings(backend="daqp"))
    out["qp_daqp_trust_active"] = best_ms(lambda: qp_daqp_tr.solve(r_big, J, lb, ub, rows))

    solver = FrameSolver(model, lim)
    solver.solve(q, blocks, cons, points=sel)
    out["frame_1iter_total"] = best_ms(lambda: solver.solve(q, blocks, cons, points=sel), number=5)
    out["frame_1iter_no_collision"] = best_ms(lambda: solver.solve(q, blocks, [floor_pts], points=sel), number=5)
    return out


def bench_sequence(n_frames: int = 60, seed: int = 0) -> dict[str, float]:
    """A synthetic clip: bound points follow the G1's own sinusoidal motion, one Gauss-Newton
    iteration per frame (15 at the first), every block and constraint on, the QP warm across frames.

    Returns ms per frame (mean and max), the tracking error (mean point distance, metres) and how
    many frames raised each flag.
    """
    import time

    rng = np.random.default_rng(seed)
    robot, cset = _g1()
    model, collision = robot.model, robot.collision_model
    data = model.createData()
    lim = JointLimits.from_model(model)
    sel = surface_points(model, collision, 456, rng)
    every = surface_points(model, collision, 4096, rng)
    q0 = pin.neutral(model)
    amp = rng.uniform(0.1, 0.5, model.nq - 7)
    phase = rng.uniform(0, 2 * np.pi, model.nq - 7)
    frames = []
    for t in range(n_frames):
        q = q0.copy()
        q[7:] = np.clip(amp * np.sin(2 * np.pi * t / 40 + phase), lim.lower[7:], lim.upper[7:])
        q[0] = 0.01 * t
        pin.forwardKinematics(model, data, q)
        q[2] = 0.79 - min(0.0, every.positions(data)[:, 2].min() - 0.79)  # stand on the floor
        frames.append(q)
    idx = np.arange(len(sel))
    targets = [sel.evaluate(model, data, q) for q in frames]
    solver = FrameSolver(model, lim)
    cons = [FloorPoints(every), FloorCollision(cset), SelfCollision(cset)]
    q = q0.copy()
    q[2] = frames[0][2]
    hist: list[np.ndarray] = []
    times, errors, flags = [], [], {1: 0, 2: 0, 4: 0}
    for t in range(n_frames):
        blocks = [PointTracking(sel, idx, targets[t].positions, weights=10.0),
                  NormalTracking(sel, idx, targets[t].normals, weights=1.0)]
        if len(hist) >= 1:
            blocks.append(VelocitySmoothness(hist[-1]))
        if len(hist) >= 2:
            blocks.append(AccelerationSmoothness(hist[-1], q_prev2=hist[-2]))
        t0 = time.perf_counter()
        res = solver.solve(q, blocks, cons, points=sel, first=(t == 0))
        times.append((time.perf_counter() - t0) * 1e3)
        q = res.q
        hist.append(q)
        errors.append(float(np.linalg.norm(sel.evaluate(model, data, q).positions - targets[t].positions,
                                           axis=1).mean()))
        for f in flags:
            flags[f] += bool(res.flags & f)
    return {"seq_first_frame_ms": times[0], "seq_ms_per_frame_mean": float(np.mean(times[1:])),
            "seq_ms_per_frame_max": float(np.max(times[1:])), "seq_point_error_mean_m": float(np.mean(errors[1:])),
            "seq_frames_flag1_fallback": float(flags[1]), "seq_frames_flag2_trust": float(flags[2]),
            "seq_frames_flag4_relaxed": float(flags[4]), "seq_qp_solves": float(solver.qp.stats["solves"]),
            "seq_qp_warm_failures": float(solver.qp.stats["warm_failures"])}


# ----------------------------------------------------------------------------- Stage II end to end
def nearest_correspondence(robot, motion, n: int = 4096, seed: int = 0):
    """A stand-in for Stage I (speed measurements only): n points sampled evenly on the source
    template, each paired with the robot T-pose surface point nearest to it after both are
    normalised by their heights (z / H, horizontal offset from the centroid / H).  Segments are
    those of the source vertex with the largest barycentric weight."""
    from types import SimpleNamespace

    from scipy.spatial import cKDTree

    from umr_pin.sampling import sample_even
    from umr_pin.robot.surface import robot_surface

    tpl, faces = np.asarray(motion.template), np.asarray(motion.faces)
    hs = sample_even(tpl, faces, n, seed)
    surf = robot_surface(robot)
    Hh = float(tpl[:, 2].max() - tpl[:, 2].min())
    Hr = float(robot.height)

    def norm(p, H):
        out = p / H
        out[:, :2] -= out[:, :2].mean(axis=0)
        return out

    j = cKDTree(norm(surf.points.copy(), Hr)).query(norm(hs.points.copy(), Hh))[1]
    seg = np.full(n, -1) if motion.segments is None else np.asarray(motion.segments)[
        faces[hs.face_ids, np.argmax(hs.barycentric, axis=1)]]
    return SimpleNamespace(
        key=f"nearest-{robot.id}-{n}", n_points=n, human_faces=hs.face_ids, human_bary=hs.barycentric,
        human_points=hs.points, segments=seg, robot_joint_ids=surf.joint_ids[j], robot_links=surf.link_names[j],
        robot_local_points=surf.local_points[j], robot_local_normals=surf.local_normals[j],
        robot_points=surf.points[j], robot_normals=surf.normals[j], robot_tpose=robot.tpose,
        human_height=Hh, robot_height=Hr, scale=Hr / Hh)


class _Split:
    """Exclusive wall time per label of wrapped functions (a nested call's time goes to its own label)."""

    def __init__(self) -> None:
        import time

        self.clock = time.perf_counter
        self.total: dict[str, float] = {}
        self.stack: list[list[float]] = []
        self.saved: list[tuple[object, str, object]] = []

    def restore(self) -> None:
        """Put the original functions back (latest first)."""
        for owner, name, fn in reversed(self.saved):
            setattr(owner, name, fn)
        self.saved.clear()

    def wrap(self, owner, name: str, label: str) -> None:
        fn = getattr(owner, name)
        self.saved.append((owner, name, fn))
        split = self

        def timed(*a, **k):
            split.stack.append([0.0])
            t0 = split.clock()
            try:
                return fn(*a, **k)
            finally:
                dt = split.clock() - t0
                child = split.stack.pop()[0]
                split.total[label] = split.total.get(label, 0.0) + dt - child
                if split.stack:
                    split.stack[-1][0] += dt

        setattr(owner, name, timed)


def _split_targets():
    import umr_pin.retarget.retargeter as rmod
    from umr_pin.retarget.contacts import SelfContactMapper
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.targets import TargetMap

    return [(BoundPoints, "evaluate", "fk_jacobians"), (BoundPoints, "positions", "fk_jacobians"),
            (BoundPoints, "heights", "fk_jacobians"), (NormalEquations, "__init__", "assembly"),
            (NormalEquations, "_compute", "assembly"), (StepQP, "solve_normal", "qp"),
            (FloorCollision, "rows", "collision"), (SelfCollision, "rows", "collision"),
            (FloorPoints, "rows", "floor_points"),
            (TargetMap, "chunk", "targets"), (rmod, "ground_map", "contacts"), (SelfContactMapper, "__call__", "contacts"),
            (rmod, "filter_trajectory", "filter"), (Retargeter, "project", "projection"),
            (Retargeter, "lock_contacts", "contact_lock")]


def _g1_demo(n_frames: int | None, corr):
    """(G1, the built-in demo (its first ``n_frames``), ``corr`` or the :func:`nearest_correspondence` stand-in)."""
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.demo import demo_motion

    robot = RobotModel.load("g1")
    motion = demo_motion()
    if n_frames is not None:
        motion = motion.with_frames(np.arange(min(n_frames, motion.n_frames)))
    return robot, motion, nearest_correspondence(robot, motion) if corr is None else corr


def bench_stage2(n_frames: int | None = None, mode: str = "sequential", split: bool = True,
                 corr=None) -> dict[str, float]:
    """Stage II on G1 with the built-in demo (segmented, 456 selected points), floor and
    self-collision on, one thread.  Returns frames/s of the whole run (targets, contacts, passes,
    filter, projection) and the split in ms per frame.  ``corr``: a trained correspondence (default:
    the :func:`nearest_correspondence` stand-in)."""
    import dataclasses
    import time

    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.settings import RetargetSettings

    robot, motion, corr = _g1_demo(n_frames, corr)
    settings = dataclasses.replace(RetargetSettings(), mode=mode)
    rt = Retargeter(robot, corr, settings)
    sp = _Split()
    passes = 2 if mode == "bidirectional" else 1
    T = motion.n_frames
    # the source posing the run does: the vertices its targets read (Retargeter.run restricts the map)
    vids = None
    if motion.lowest_candidates is not None:
        _, vids = rt.target_map(motion).restricted(motion.lowest_candidates())
    cs = settings.targets.chunk_size

    def pose() -> float:
        t = time.perf_counter()
        for s in range(0, T, cs):
            motion.vertices(np.arange(s, min(s + cs, T)), vids)
        return time.perf_counter() - t

    # best of 2 after a warm-up: a process's first posing builds the body's caches (a cold first
    # call, 3.3 ms per frame instead of ~0.3, once made "solver only" = wall - posing 40 % too fast)
    pose()
    t_src = min(pose(), pose())
    # headline: best of 2 plain runs (no timers); bidirectional as run() chooses (the backward pass
    # forked beside the forward one when two CPUs are free) and in one process
    wall = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        res = rt.run(motion, progress=False)
        wall = min(wall, time.perf_counter() - t0)
    out = {}
    if mode == "bidirectional":
        from umr_pin.retarget.forked import fork_helps

        out["bidirectional_forked"] = float(fork_helps())  # then one pass's posing is on the wall clock's path
        wall1 = np.inf
        for _ in range(2):
            t0 = time.perf_counter()
            rt.run(motion, progress=False, parallel=False)
            wall1 = min(wall1, time.perf_counter() - t0)
        out["bidirectional_one_process_fps_with_source"] = T / wall1
    on_path = 1 if out.get("bidirectional_forked") else passes
    out |= {f"{mode}_fps_with_source": T / wall, f"{mode}_fps_without_source": T / max(wall - t_src * on_path, 1e-9),
           f"{mode}_frames": float(T), f"{mode}_selected_points": float(len(rt.selection)),
           f"{mode}_source_vertices_ms_per_frame": t_src / T * 1e3,
           f"{mode}_iterations_per_frame": float(np.mean(res.extras["iterations"])),
           f"{mode}_flagged_frames": float(np.count_nonzero(res.frame_flags))}
    if split:  # one more run with exclusive timers around the parts (adds ~1 us per wrapped call),
        # in one process (a forked pass's timers would stay in the child)
        for owner, name, label in _split_targets():
            sp.wrap(owner, name, label)
        t0 = time.perf_counter()
        rt.run(motion, progress=False, parallel=False)
        wall_split = time.perf_counter() - t0
        sp.restore()
        for k, v in sp.total.items():
            out[f"{mode}_split_{k}_ms_per_frame"] = v / T * 1e3
        accounted = sum(sp.total.values()) + t_src * passes
        out[f"{mode}_split_source_vertices_ms_per_frame"] = t_src * passes / T * 1e3
        out[f"{mode}_split_other_python_ms_per_frame"] = (wall_split - accounted) / T * 1e3
    return out


def bench_backends(n_frames: int | None = None, corr=None, rounds: int = 3,
                   modes: tuple[str, ...] = ("sequential", "bidirectional")) -> dict[str, float]:
    """Stage II on G1 with the built-in demo on each QP backend (``QPSettings.backend``), runs
    interleaved (ProxSuite, DAQP, ProxSuite, ...; best of ``rounds`` each): on a shared machine two
    runs minutes apart differ by more than the backends do.  Keys ``{mode}_{backend}_interleaved_fps``."""
    import dataclasses
    import time

    from umr_pin.retarget.qp import BACKENDS
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.settings import RetargetSettings

    robot, motion, corr = _g1_demo(n_frames, corr)
    out = {}
    for mode in modes:
        base = dataclasses.replace(RetargetSettings(), mode=mode)
        rts = {b: Retargeter(robot, corr, dataclasses.replace(base, solver=dataclasses.replace(
            base.solver, qp=dataclasses.replace(base.solver.qp, backend=b)))) for b in BACKENDS}
        best = dict.fromkeys(BACKENDS, np.inf)
        for rt in rts.values():  # warm-up: first-run caches
            rt.run(motion, progress=False)
        for _ in range(rounds):
            for b, rt in rts.items():
                t0 = time.perf_counter()
                rt.run(motion, progress=False)
                best[b] = min(best[b], time.perf_counter() - t0)
        out |= {f"{mode}_{b}_interleaved_fps": motion.n_frames / t for b, t in best.items()}
    return out


#: Pinocchio's functions that run coal (the rest of Pinocchio's time is kinematics).
COAL_ENTRY_POINTS = ("computeDistance", "computeDistances", "computeCollision", "computeCollisions")
#: The libraries :func:`bench_library_time` reports, in its keys' order.
LIBRARIES = ("pinocchio", "coal", "proxsuite", "daqp")


def _wrap_libraries(sp: _Split) -> None:
    """Time, under :data:`LIBRARIES` labels, the compiled libraries' Python entry points: every
    function of the ``pinocchio`` module (coal's distances through :data:`COAL_ENTRY_POINTS`),
    ProxSuite's ``QP.init`` / ``update`` / ``solve`` and ``daqp.solve``.

    What it leaves out is the Python side: the interpreter, numpy, and the reads of the libraries'
    results (``data.oMi``, coal's witness points, ProxSuite's ``results``), which a compiled
    per-frame loop would not pay for in Python.
    """
    import types

    import daqp

    from umr_pin.retarget import qp as qp_module

    for name in dir(pin):
        fn = getattr(pin, name)
        # Boost.Python functions (not the module's few Python helpers, which call these)
        if name[:1].islower() and callable(fn) and not isinstance(fn, (type, types.FunctionType, types.ModuleType)):
            sp.wrap(pin, name, "coal" if name in COAL_ENTRY_POINTS else "pinocchio")
    sp.wrap(daqp, "solve", "daqp")
    for method in ("init", "update", "solve"):
        sp.wrap(qp_module.proxqp.dense.QP, method, "proxsuite")


def bench_library_time(n_frames: int | None = None, corr=None, rounds: int = 3) -> dict[str, float]:
    """The time a sequential G1 demo run spends inside Pinocchio, coal, ProxSuite and DAQP, per QP
    backend (:func:`_wrap_libraries`): the floor of any per-frame loop that makes the same library
    calls, so ``1000 / ms`` frames/s is the most a compiled Stage II with the same steps could run.
    Best of ``rounds`` runs each.  Keys ``sequential_{backend}_library_{part}_ms_per_frame`` (part:
    pinocchio, coal, proxsuite, daqp, total) and ``sequential_{backend}_library_run_ms_per_frame``
    (the wall time of that run, timers included)."""
    import dataclasses
    import time

    from umr_pin.retarget.qp import BACKENDS
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.settings import RetargetSettings

    robot, motion, corr = _g1_demo(n_frames, corr)
    base = RetargetSettings()
    out = {}
    for backend in BACKENDS:
        settings = dataclasses.replace(base, solver=dataclasses.replace(
            base.solver, qp=dataclasses.replace(base.solver.qp, backend=backend)))
        Retargeter(robot, corr, settings).run(motion, progress=False)  # warm-up: first-run caches
        best = None
        for _ in range(rounds):
            sp = _Split()
            _wrap_libraries(sp)
            try:
                rt = Retargeter(robot, corr, settings)  # its solver objects are made (and timed) by the run
                t0 = time.perf_counter()
                rt.run(motion, progress=False, parallel=False)
                wall = time.perf_counter() - t0
            finally:
                sp.restore()
            parts = {lib: sp.total.get(lib, 0.0) for lib in LIBRARIES}
            total = sum(parts.values())
            if best is None or total < best[0]:
                best = (total, parts, wall)
        total, parts, wall = best
        T = motion.n_frames
        key = f"sequential_{backend}_library"
        out |= {f"{key}_{p}_ms_per_frame": v / T * 1e3 for p, v in parts.items()}
        out[f"{key}_total_ms_per_frame"] = total / T * 1e3
        out[f"{key}_run_ms_per_frame"] = wall / T * 1e3
    return out


def bench_targets(chunk: int = 128, corr=None) -> dict[str, float]:
    """Target computation alone (transport, T-pose-offset normals, pelvis, heading) on the demo,
    posed vertices precomputed: frames/s (``corr`` as in :func:`bench_stage2`)."""
    import time

    from umr_pin.retarget.selection import select_points
    from umr_pin.retarget.targets import TargetMap
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.demo import demo_motion

    robot = RobotModel.load("g1")
    motion = demo_motion()
    corr = nearest_correspondence(robot, motion) if corr is None else corr
    sel = select_points(corr)
    tm = TargetMap.from_correspondence(corr, motion.faces, motion.template, sel.index)
    vids = None
    if motion.lowest_candidates is not None:   # as Retargeter.run: only the vertices the targets read
        tm, vids = tm.restricted(motion.lowest_candidates())
    V = motion.vertices(np.arange(motion.n_frames), vids)
    best = np.inf
    for _ in range(3):
        tm.reset_centre()
        t0 = time.perf_counter()
        for s in range(0, len(V), chunk):
            tm.chunk(V[s:s + chunk])
        best = min(best, time.perf_counter() - t0)
    return {"targets_fps": len(V) / best, "targets_points": float(len(sel))}


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB: ``VmHWM`` of ``/proc/self/status``, the
    high-water mark of the process's own address space (``ru_maxrss`` where /proc is absent).

    Not ``getrusage(RUSAGE_SELF).ru_maxrss`` on Linux: the kernel carries it over ``exec``, so a
    child started from a large process reports the parent's size (a 14 MB child of a 1.2 GB
    Python process: ru_maxrss 1172 MB, VmHWM 13.7 MB); the bench's memory child, started from
    the bench after Stage I and the quality runs, reported 1.27-1.38 GB that way, its own peak
    being 0.91 GB.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_memory(n_frames: int = 3000, corr=None) -> dict[str, float]:
    """Peak resident memory of a long sequential run: the demo's 241 frames cycled to ``n_frames``
    (posed vertices are produced per chunk and the filter solves windows of at most
    ``COUPLED_WINDOW`` frames, so the peak must not grow with the clip).  Returns the peak RSS
    (MB, :func:`peak_rss_mb`) after a warm-up run over one filter window (or the whole clip, if
    shorter) and after the run, and the growth per 1000 frames between the two."""
    from umr_pin.retarget.filter import COUPLED_OVERLAP, COUPLED_WINDOW
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.demo import demo_motion

    robot = RobotModel.load("g1")
    base = demo_motion()
    motion = base.with_frames(np.arange(n_frames) % base.n_frames)
    corr = nearest_correspondence(robot, base) if corr is None else corr
    rt = Retargeter(robot, corr)
    warm = min(n_frames, COUPLED_WINDOW + 2 * COUPLED_OVERLAP)
    # warm: every workspace allocated once, the filter's largest window included (a 200-frame
    # warm-up left the window's ~0.2 GB to the run, read as growth per frame)
    rt.run(motion, frames=np.arange(warm), progress=False)
    before = peak_rss_mb()
    rt.run(motion, progress=False)
    after = peak_rss_mb()
    return {"memory_frames": float(n_frames), "memory_warm_frames": float(warm), "memory_peak_before_mb": before,
            "memory_peak_after_mb": after,
            "memory_growth_mb_per_1000_frames": (after - before) / max(n_frames - warm, 1) * 1000.0}


if __name__ == "__main__":
    import sys

    if "--stage2" in sys.argv:
        results = bench_targets()
        results.update(bench_stage2(mode="sequential"))
        results.update(bench_stage2(mode="bidirectional"))
        if "--memory" in sys.argv:
            results.update(bench_memory())
        for k, v in results.items():
            print(f"{k:48s} {v:10.3f}")
        raise SystemExit(0)
    results = bench()
    results.update(bench_sequence())
    for k, v in results.items():
        unit = " m" if k.endswith("_m") else ("" if k.endswith(("rows", "count", "solves", "failures")) or "flag" in k else " ms")
        print(f"{k:34s} {v:9.3f}{unit}")
