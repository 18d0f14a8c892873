"""Stage II end to end: ``Retargeter(robot, correspondence, settings).run(motion) -> RetargetResult``.

Per frame t of a pass (forward 0 -> T-1, or backward T-1 -> 0 with its own state):

  1. targets (:mod:`.targets`): scaled source points s~_i(t) and normal targets n*_i(t) of the
     selected set I (:mod:`.selection`), the lowest source vertex, the pelvis point and the left
     direction, computed per chunk of frames (``targets.chunk_size``) so a clip is never whole in
     memory;
  2. contact maps (:mod:`.contacts`): ground contact heights and strengths, anchored points, and
     self-contact pairs;
  3. warm start q_init = q(t-1) of the same pass; the first frame of a pass starts from the
     correspondence's robot T-pose turned by the source's yaw-only heading (forward = left x up,
     R = [forward, left, up]) and moved so the robot's hips points sit on the scaled source pelvis;
  4. damped Gauss-Newton (:class:`~.step.FrameSolver`): ``solver.first_iters`` (15) on the first
     frame, up to ``solver.iters`` (3) later with early stop; residual blocks point and normal
     tracking, ground contact, no-slip anchors (entering points anchor at their robot position at
     q_init with z = z_floor; the first frame of a pass only seeds the anchors from its solution),
     self-contact pairs, velocity and acceleration smoothness over joints AND root; hard rows joint
     limits (box), the trust region, floor clearance of the lowest correspondence points and link
     hull corners (:func:`link_hull_corners`) and of the CollisionSet objects, and self-collision of non-adjacent CollisionSet pairs (margin);
     no-slip rows on the anchored points, their links' floor-touching hull corners, and the pivot
     of a planted link none of whose points is slow (:mod:`.pivot`, :meth:`Retargeter._pivots`);
  5. the frame's last iterate tested against its floor and collision rows read afresh there, and
     beyond ``solver.feasibility_tol`` the smallest step back inside them (those rows are the next
     frame's warm-start rows; the self pairs near their bound are kept for the filter rows).

Bidirectional mode merges both passes with the Viterbi selection of :mod:`.dp` over the frame costs
measured AFTER each frame's last step (continuity over joints and root).  Then the LQR filter
(:mod:`.filter`, root orientation included) with point rows (:meth:`Retargeter.filter_rows`: the
points the passes held, and the geometry near the floor and self-collision bounds, kept to first
order), the contact lock (:meth:`Retargeter.lock_contacts`: the held points' no-slip rows imposed
again, in time order, where the filter still let them creep) and a final projection: every frame
where the filtered
pose goes through the floor or into self-collision by more than ``postprocess.project_tol`` is
re-solved as the minimum-change projection min ||q (-) q_filtered||^2 under the same hard rows
(a few Gauss-Newton/QP iterations).  A per-frame vertical shift was rejected: it lifts the whole body
(breaking the other foot's contact) and cannot fix a hand or knee through the floor, nor a
self-collision.  A failing QP never stops the clip: :class:`~.qp.StepQP` falls back (slack, smaller
trust region, zero step) and the frame is flagged in ``frame_flags``.

Pitfalls measured on this machine (see :mod:`.qp`, :mod:`.points`): ProxSuite warm starts with the
preconditioner stall (it stays off); threaded OpenBLAS makes J^T J ~4x slower for these sizes (run
workers and benchmarks with ``OPENBLAS_NUM_THREADS=1``); blocks share one bound-point kinematics
pass instead of copying (N, 3, nv) Jacobians.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.conventions import ROOT_NQ, UP
from umr_pin.errors import InputError
from umr_pin.io.result import RetargetResult
from umr_pin.retarget.collision import self_distances
from umr_pin.retarget.constraints import (
    ConstraintRows,
    FloorCollision,
    FloorPoints,
    JointLimits,
    SelfCollision,
)
from umr_pin.retarget.contacts import SelfContactMapper, ground_map
from umr_pin.retarget.dp import merge_bidirectional
from umr_pin.retarget.filter import FrameRows, filter_trajectory
from umr_pin.retarget.forked import ForkedCall, fork_helps
from umr_pin.retarget.ground import AnchorTracker, GroundAnchors, GroundContact, NoSlipRows
from umr_pin.retarget.pivot import MIN_POINTS, affine_2d, source_pivot
from umr_pin.retarget.points import BoundPoints
from umr_pin.retarget.qp import FLAG_FALLBACK
from umr_pin.retarget.selection import Selection, segment_costs, select_points
from umr_pin.retarget.self_contact import SelfContactPairs
from umr_pin.retarget.settings import RetargetSettings
from umr_pin.retarget.smoothness import (
    AccelerationSmoothness,
    VelocitySmoothness,
    dof_weights,
)
from umr_pin.retarget.step import FrameResult, FrameSolver
from umr_pin.retarget.targets import FrameTargets, TargetMap
from umr_pin.retarget.tracking import NormalTracking, PointTracking
from umr_pin.sources.segments import INDEX

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HeldSet:
    """The points one frame's no-slip rows held, as the pass chose them (:meth:`Retargeter._no_slip`).

    Attributes:
        points: (K,) indices into the selected points (``Retargeter.points``).
        corners: (L,) indices into the floor points (``Retargeter.floor_points``): the hull corners
            of those links that touched the floor.
        pivots: the floor points that planted links without an anchor turned about
            (:meth:`Retargeter._pivots`), bound to their links; ``None``: none.
    """

    points: np.ndarray
    corners: np.ndarray
    pivots: BoundPoints | None = None

    def __len__(self) -> int:
        return len(self.points) + len(self.corners) + (0 if self.pivots is None else len(self.pivots.joint_ids))


@dataclass(frozen=True)
class SelfGaps:
    """The self-collision pairs within the filter's keep band at one frame's solved q, as the
    pass's feasibility test read them there (:meth:`Retargeter.filter_rows` reuses them).

    Attributes:
        q: (nq,) the configuration they were read at.
        gaps: (k,) phi - self margin (m), below ``postprocess.filter_keep_band``.
        A: (k, nv) their rows d phi / d dq.
    """

    q: np.ndarray
    gaps: np.ndarray
    A: np.ndarray


@dataclass(frozen=True)
class PassResult:
    """One pass over the frames (in frame order, whatever the pass direction).

    Attributes:
        qpos: (T, nq) configurations.
        cost: (T,) mean squared residual row after each frame's last step.
        flags: (T,) int step flags.
        iterations: (T,) steps taken per frame (Gauss-Newton, then any back inside the rows).
        held: (T,) per frame the :class:`HeldSet` whose no-slip rows the frame's QP had (empty
            arrays where none): the filter's rows and the contact lock hold the same points.
        self_gaps: (T,) per frame its :class:`SelfGaps` (``None`` where the pass did not read
            the rows at the solved q).
    """

    qpos: np.ndarray
    cost: np.ndarray
    flags: np.ndarray
    iterations: np.ndarray
    held: list[HeldSet | np.ndarray]
    self_gaps: list[SelfGaps | None]


class _PassState:
    """Solver, anchor tracker and smoothness history of one pass."""

    def __init__(self, rt: Retargeter) -> None:
        self.solver = FrameSolver(rt.model, rt.limits, rt.settings.solver)
        self.anchors = AnchorTracker(z_floor=rt.settings.constraints.z_floor,
                                     drift=rt.settings.contacts.anchor_drift)
        self.q_prev: np.ndarray | None = None
        self.q_prev2: np.ndarray | None = None
        self.prev_targets: np.ndarray | None = None      # (K, 3) point targets of the last solved frame
        self.prev_time: float | None = None              # its time (s)
        self.held: HeldSet | np.ndarray = np.zeros(0, dtype=np.int64)  # the last frame's no-slip points
        self.self_gaps: SelfGaps | None = None  # the last frame's self pairs near their bound


#: Hull corners of a link with anchored points lower than this above the floor (m) are held too.
NO_SLIP_CONTACT = 0.01
#: At most this many held points (2 QP rows each) per frame.  Their rows are stacked after the floor
#: and collision rows (up to 128 + 2 x 64, the QP's 256), so a full QP drops them, never a safety row.
NO_SLIP_MAX_POINTS = 16


#: The contact lock keeps a filtered frame whose held points leave their band (half-width h =
#: lock_speed x dt) by at most max(LOCK_SLACK, LOCK_SLACK_BANDS x h) metres.  The pass itself ends a
#: frame with its held points up to ``solver.hold_tol`` = 1 mm out of their band (linearised rows),
#: so an exact test (1e-5 m alone) re-solved 137 of the G1 demo's 240 held frames of the UNFILTERED
#: pass and 173 of the filtered one; one more half-width (0.33 mm at 30 fps): 137, the same planted
#: sliding, contacts, floor and self-penetration over 7 robots x 3 clips (demo 0.84 vs 0.83, CMU
#: 2.97 vs 2.98 cm/s); a fixed 0.5 mm: demo 0.72 instead of 0.69 on 4 of them, 1 mm: 0.81.  In
#: half-widths, so the creep it allows per second does not grow with the frame rate.
LOCK_SLACK = 1e-5
LOCK_SLACK_BANDS = 1.0
#: Cost (1/m^2, against the keep cost of 1/rad^2) of the held points' heights in the contact lock.
LOCK_HEIGHT_COST = 1e4
#: At most this many (the lowest) near-floor points per frame keep their height in the filter.
FILTER_HEIGHT_POINTS = 64


def _first_points(rows: NoSlipRows, n: int) -> NoSlipRows:
    """``rows`` restricted to its first ``n`` held points (their order: by link, spread within)."""
    if len(rows.index) <= n:
        return rows
    tol = rows.tol[:n] if np.ndim(rows.tol) else rows.tol
    return NoSlipRows(rows.points, rows.index[:n], rows.start[:n], tol, rows.per_link, rows.memo)

#: At most this many hull vertices per link join the floor-clearance points.  256: with 128 the
#: subsample missed the lowest hull vertex by up to 3.1 mm on Romeo (its ankle links' hulls have 204
#: vertices; 300 random poses; 0.9 mm with 256, and Romeo cmu_131_01 floor penetration 2.5 -> 0.3 mm
#: once the contact lock held a tilted foot), at no measurable cost (Romeo demo 42 vs 44 frames/s).
FLOOR_HULL_POINTS_PER_LINK = 256


@dataclass(frozen=True)
class FloorHull:
    """The links' hull vertices for floor clearance (:func:`link_hull_corners`).

    Attributes:
        corners: per link, up to ``per_link`` of them (a farthest-point subsample): floor rows for
            the lowest ones, with the correspondence points.
        vertices: every hull vertex: an exact row for the lowest of a link that may reach the
            floor (:class:`~umr_pin.retarget.constraints.FloorPoints` ``refine``), and the
            projection's check.  A subsample misses a rounded sole's lowest vertex by up to ~s^2/8r
            (spacing s, radius r): GR3's feet have ~990 hull vertices and sank 1.7 mm on a CMU clip
            with only the 256 corners as rows; every vertex as a row made the G1 demo 20 % slower
            (more, nearly parallel active rows in the QP).
        coverage: joint id -> metres, the largest distance from a vertex to the nearest corner.
    """

    corners: BoundPoints
    vertices: BoundPoints
    coverage: dict[int, float]


def link_hull_corners(robot, per_link: int = FLOOR_HULL_POINTS_PER_LINK) -> FloorHull:
    """Per link, the vertices of the convex hull of the link's geometry
    (:func:`umr_pin.evaluate.geometry.hull_points`, the geometry the floor metric reads) and up to
    ``per_link`` of them (farthest-point subsample starting at the lowest T-pose vertex: FPS keeps
    the extreme corners first), as bound points (:class:`FloorHull`).

    Why: the correspondence points alone are too sparse for floor clearance: on a tilted G1 foot the
    visual mesh's corner went 15 mm below the lowest correspondence point (and below the collision
    spheres) on a CMU clip; with these corners the clip stays within 1 mm.
    """
    from scipy.spatial import ConvexHull, QhullError, cKDTree

    from umr_pin.evaluate.geometry import hull_points
    from umr_pin.retarget.selection import farthest_point_sampling_nd

    hp = hull_points(robot)
    sets: dict[str, tuple[list, list]] = {"corners": ([], []), "vertices": ([], [])}
    coverage: dict[int, float] = {}
    for j in np.unique(hp.joint):
        v = hp.local[hp.joint == j]
        try:
            v = v[ConvexHull(v).vertices] if len(v) > 4 else v
        except QhullError:
            pass
        c = v[farthest_point_sampling_nd(v, per_link, start=int(np.argmin(v[:, 2])))] if len(v) > per_link else v
        coverage[int(j)] = float(cKDTree(c).query(v)[0].max()) if len(v) > len(c) else 0.0
        for name, pts in (("corners", c), ("vertices", v)):
            sets[name][0].append(np.full(len(pts), j, dtype=np.int64))
            sets[name][1].append(pts)

    def points(name: str) -> BoundPoints:
        lp = np.concatenate(sets[name][1])
        return BoundPoints(np.concatenate(sets[name][0]), lp, np.tile([0.0, 0.0, 1.0], (len(lp), 1)))

    return FloorHull(points("corners"), points("vertices"), coverage)


class _OncePerFrame:
    """A constraint block linearised once per frame, at the warm start q_0 of the frame.

    Later iterations of the same frame reuse the rows, shifted to the current iterate q:
    with delta = q_0^{-1} q (``pin.difference``), A dq >= lower becomes A dq >= lower - A delta
    (first order in delta; the tangents at q_0 and q differ by O(|delta|^2)).  The geometry queries
    (coal distances, the lowest of all surface points) are the most expensive part of an
    iteration, and a warm-started frame moves by millimetres; first frames of a pass (15
    iterations from a rough start) and the final projection use the plain blocks.

    The solver's feasibility test reads the rows afresh at a frame's last iterate; :meth:`start`
    keeps them for the next frame when it is warm-started there (a sequential pass: the geometry
    queries of a frame's start are then those of the frame before's end, asked once).
    """

    def __init__(self, block) -> None:
        self.block = block
        self._at: tuple[np.ndarray, ConstraintRows] | None = None

    def reset(self) -> None:
        self._at = None

    def rows_at(self, q: np.ndarray) -> ConstraintRows | None:
        """The rows if they were read at ``q`` exactly (not shifted), else ``None``."""
        return self._at[1] if self._at is not None and np.array_equal(self._at[0], q) else None

    def start(self, q: np.ndarray) -> None:
        """Begin a frame warm-started at ``q``: keep the rows only if they were read at ``q`` exactly."""
        if self._at is not None and not np.array_equal(self._at[0], q):
            self._at = None

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray, kin=None) -> ConstraintRows:
        if self._at is None:
            r = self.block.rows(model, data, q, kin)
            self._at = (np.array(q, dtype=float, copy=True), r)
            return r
        q0, r = self._at
        shift = r.A @ pin.difference(model, q0, q)
        return ConstraintRows(r.A, r.lower - shift, r.upper - shift, r.name, r.relaxable, r.ids, r.optional)


def held_in_time_order(forward: list, backward: list, choice: np.ndarray) -> list:
    """The points the contact lock holds at each frame t (against frame t - 1) of a merged
    bidirectional trajectory.

    The forward pass held frame t's points against frame t - 1, the backward pass against frame
    t + 1: for the step from t - 1 to t that is the backward pass's set of frame t - 1.  Frame t
    takes the set of the pass the merge chose for it (``choice`` (T,), 1 = backward); the first
    frame holds nothing from the backward pass.  (Frame t's own backward set held a foot against
    the frame BEFORE it had landed: 124 of the G1 demo's lock QPs could not meet the rows.)
    """
    out = []
    for t, c in enumerate(np.asarray(choice).tolist()):
        if not c:
            out.append(forward[t])
        else:
            out.append(backward[t - 1] if t > 0 else np.zeros(0, dtype=np.int64))
    return out


def _even_step(ids: np.ndarray) -> int:
    """The common step of frame ids ``ids`` when they are evenly spaced and increasing, else 1."""
    steps = np.diff(ids)
    return int(steps[0]) if len(steps) and steps[0] > 0 and np.all(steps == steps[0]) else 1


class Retargeter:
    """Correspondence-guided retargeting of surface motions onto one robot.

    Args:
        robot: a :class:`~umr_pin.robot.model.RobotModel`.
        correspondence: the Stage I :class:`~umr_pin.correspondence.correspondence.Correspondence`
            (read: bindings, segments, T-pose points/normals, heights, scale, key).
        settings: :class:`~umr_pin.retarget.settings.RetargetSettings`.
        collision_set: a prebuilt :class:`~umr_pin.robot.collision.CollisionSet` (built here when
            floor or self-collision is on and none is given).
        scene: optional :class:`~umr_pin.scene.Scene` (source size): adds the environment contact
            map and robot-scene penetration rows of :mod:`.environment` to every frame.
        environment: settings of those blocks (:class:`~.environment.EnvironmentSettings`).
        floor_hull: prebuilt :func:`link_hull_corners` of the robot (built here when None).
    """

    def __init__(self, robot, correspondence, settings: RetargetSettings | None = None,
                 collision_set=None, scene=None, environment=None, floor_hull: FloorHull | None = None) -> None:
        corr = correspondence
        settings = settings or RetargetSettings()
        if hasattr(corr, "check_robot"):
            corr.check_robot(robot)
        self.robot, self.corr, self.settings = robot, corr, settings
        self.model = robot.model
        model = self.model
        st = settings
        self.selection: Selection = select_points(corr, segment_costs(st.selection.leg_normal_scale),
                                                  seed=st.selection.seed,
                                                  uniform_points=st.selection.uniform_points)
        # order the selected points [point cost only | point and normal | normal only | neither] so
        # that the point and normal tracking blocks each read one contiguous run of the shared
        # kinematics (views instead of (K, 3, nv) copies per linearisation)
        s0 = self.selection
        has_p, has_n = s0.point_cost > 0, s0.normal_cost > 0
        group = np.select([has_p & ~has_n, has_p & has_n, has_n], [0, 1, 2], 3)
        perm = np.argsort(group, kind="stable")
        self.selection = Selection(s0.index[perm], s0.segments[perm], s0.point_cost[perm], s0.normal_cost[perm],
                                   s0.segmented)
        sel = self.selection.index
        jid = np.asarray(corr.robot_joint_ids, dtype=np.int64)
        lp, ln = np.asarray(corr.robot_local_points, float), np.asarray(corr.robot_local_normals, float)
        self.points = BoundPoints(jid[sel], lp[sel], ln[sel])
        self.points.check_model(model)
        self.all_points = BoundPoints(jid, lp, ln)
        # floor clearance over the correspondence points AND the links' hull corners
        self.floor_points = self.all_points
        self.floor_vertices: BoundPoints | None = None
        if st.constraints.floor_points:
            hull = link_hull_corners(robot) if floor_hull is None else floor_hull
            corners = hull.corners
            self.floor_points = BoundPoints(np.concatenate([jid, corners.joint_ids]),
                                            np.concatenate([lp, corners.local_positions]),
                                            np.concatenate([ln, corners.local_normals]))
            self.floor_vertices = hull.vertices
            # per joint, how far below the floor points a hull vertex can be (0: none beyond)
            self._floor_coverage = np.zeros(model.njoints)
            for j, r in hull.coverage.items():
                self._floor_coverage[j] = r
        lo, hi = np.full(model.nq, -np.inf), np.full(model.nq, np.inf)
        lo[ROOT_NQ:], hi[ROOT_NQ:] = robot.lower, robot.upper
        self.limits = JointLimits(lo, hi)
        self._idx_p = np.flatnonzero(self.selection.point_cost > 0)
        self._idx_n = np.flatnonzero(self.selection.normal_cost > 0)
        contacts = st.contacts
        self.mapper = SelfContactMapper(self.selection.segments, contacts)
        sm = st.smoothness
        self.dof_w = dof_weights(model, 1.0, sm.root_translation, sm.root_rotation)
        self.collision_set = None
        self.constraints = self._constraints(collision_set)
        self._cached_constraints = [_OncePerFrame(c) for c in self.constraints]
        self._cached_self = next((c for c in self._cached_constraints if isinstance(c.block, SelfCollision)), None)
        # robot-side pelvis: hips points of the correspondence (all points when unsegmented)
        seg = np.asarray(corr.segments, dtype=np.int64)
        hips = seg == INDEX["hips"]
        mask = hips if hips.any() else np.ones(len(seg), dtype=bool)
        self._tpose = self.limits.clamp(model, np.asarray(corr.robot_tpose, dtype=float))
        self._robot_pelvis_offset = np.asarray(corr.robot_points, float)[mask].mean(axis=0) - self._tpose[:3]
        self._stream: tuple[TargetMap, _PassState, float | None] | None = None  # (map, state, fps) of begin()
        self._streamed = 0  # frames stepped since begin()
        self._vdata = model.createData()  # workspace of violations()
        # NoSlipRows spread memos of self.points and self.floor_points (the held sets repeat)
        self._spread_memo: tuple[dict, dict] = ({}, {})
        self.scene, self.environment = scene, environment
        self._scene_terms = None  # SceneTerms of the current run (scaled about its centre)

    # --------------------------------------------------------------------------------- building
    def _constraints(self, collision_set) -> list:
        c = self.settings.constraints
        out: list = []
        if c.floor_points:
            self._floor = FloorPoints(self.floor_points, c.z_floor, c.floor_band, c.floor_max_rows,
                                      self.floor_vertices, self._floor_coverage)
            out.append(self._floor)
        if c.floor_collision or c.self_collision:
            from umr_pin.robot.collision import CollisionSet

            cs = collision_set if collision_set is not None else CollisionSet(self.robot)
            self.collision_set = cs
            if c.floor_collision:
                out.append(FloorCollision(cs, c.z_floor, c.floor_margin, c.collision_threshold, c.collision_max_rows))
            if c.self_collision:
                out.append(SelfCollision(cs, c.self_margin, c.collision_threshold, c.collision_max_rows))
        return out

    def _forget_queries(self) -> None:
        """Start a clip or stream as a new Retargeter would: coal's per-pair warm starts and the
        rows kept from the last frame solved are dropped (:meth:`CollisionSet.reset`), so that a
        result does not depend on what this Retargeter, or another one sharing its collision
        set, solved before."""
        if self.collision_set is not None:
            self.collision_set.reset()
        for block in self._cached_constraints:
            block.reset()

    def target_map(self, motion) -> TargetMap:
        """The :class:`TargetMap` of the selected points on ``motion``'s template."""
        t = self.settings.targets
        return TargetMap.from_correspondence(self.corr, motion.faces, motion.template, self.selection.index,
                                             t.normal_mode, t.scale_about)

    def initial_q(self, pelvis: np.ndarray, left: np.ndarray) -> np.ndarray:
        """First-frame start: T-pose joints, yaw-only heading from ``left`` (3,), hips on ``pelvis`` (3,)."""
        lft = np.array(left, dtype=float)
        lft[2] = 0.0
        n = np.linalg.norm(lft)
        lft = lft / n if n > 1e-9 else np.array([0.0, 1.0, 0.0])
        fwd = np.cross(lft, UP)
        R_yaw = np.column_stack([fwd, lft, UP])
        q = self._tpose.copy()
        R0 = pin.Quaternion(q[3:7]).toRotationMatrix()
        q[3:7] = pin.Quaternion(R_yaw @ R0).coeffs()
        q[:3] = np.asarray(pelvis, dtype=float) - R_yaw @ self._robot_pelvis_offset
        return q

    # ------------------------------------------------------------------------------------ frames
    def _frame(self, state: _PassState, tg: FrameTargets, t: int, frame_id: int | None = None,
               time_s: float | None = None) -> FrameResult:
        """Solve one frame (index ``t`` inside the chunk targets ``tg``; ``frame_id``: motion frame, for the
        scene; ``time_s``: its time in seconds, for the source point speeds of the anchors)."""
        st, pts = self.settings, self.points
        c = st.contacts
        target_p, target_n = tg.points[t], tg.normals[t]
        first = state.q_prev is None
        if not (np.isfinite(target_p).all() and np.isfinite(target_n).all() and np.isfinite(tg.lowest[t])
                and np.isfinite(tg.pelvis[t]).all() and np.isfinite(tg.left[t]).all()):
            return self._hold(state)
        q_init = self.initial_q(tg.pelvis[t], tg.left[t]) if first else state.q_prev
        blocks: list = []
        if len(self._idx_p):
            blocks.append(PointTracking(pts, self._idx_p, target_p[self._idx_p], self.selection.point_cost[self._idx_p]))
        if len(self._idx_n):
            blocks.append(NormalTracking(pts, self._idx_n, target_n[self._idx_n],
                                         self.selection.normal_cost[self._idx_n]))
        speed = dt = None
        prev_targets = state.prev_targets
        if prev_targets is not None and time_s is not None and time_s != state.prev_time:
            dt = abs(time_s - state.prev_time)
            speed = np.linalg.norm(target_p[:, :2] - prev_targets[:, :2], axis=1) / dt
        state.prev_targets, state.prev_time = target_p, time_s
        gm = ground_map(target_p[:, 2], float(tg.lowest[t]), c, st.constraints.z_floor, speed)
        if len(gm.index) and c.ground_cost > 0:
            blocks.append(GroundContact(pts, gm.index, gm.heights, gm.strength ** 2, c.ground_cost))
        no_slip = None
        state.held = np.zeros(0, dtype=np.int64)
        if c.anchors and not first:
            kin0 = state.solver.kinematics(q_init, pts)
            anchor = state.anchors.update(gm.anchor_index, kin0.positions[gm.anchor_index],
                                          target_p[gm.anchor_index], gm.anchor_heights)
            if len(gm.anchor_index) and c.anchor_cost > 0:
                blocks.append(GroundAnchors(pts, gm.anchor_index, anchor, gm.anchor_strength ** 2, c.anchor_cost))
            if c.no_slip and dt is not None:
                tol = c.no_slip_speed * dt
                rows = self._no_slip(state.solver.data, gm.anchor_index, kin0.positions[gm.anchor_index],
                                     tol) if len(gm.anchor_index) else []
                none = np.zeros(0, dtype=np.int64)
                points, corners = (rows[0].index if rows else none), (rows[1].index if len(rows) > 1 else none)
                pivots = self._pivots(state.solver.data, gm, prev_targets, target_p, kin0.positions, dt) \
                    if c.pivots else None
                if pivots is not None:
                    rows.append(NoSlipRows(pivots[0], np.arange(len(pivots[1])), pivots[1], tol, per_link=1))
                if rows:
                    state.held = HeldSet(points, corners, None if pivots is None else pivots[0])
                # the slip bounds are the pass's own: the filter and the contact lock hold only the
                # HeldSet (at lock_speed), not points that move with their source
                slip = self._slip_rows(gm, speed, kin0.positions, dt) if np.isfinite(c.slip_margin) else None
                if slip is not None:
                    rows.append(slip)
                if rows:
                    no_slip = rows
        if self.mapper.enabled and c.self_cost > 0:
            sc = self.mapper(target_p)
            if len(sc):
                blocks.append(SelfContactPairs(pts, sc.pairs, sc.distances, sc.weights, sc.directions,
                                               c.self_cost, c.touch_eps))
        sm = st.smoothness
        if not first and sm.velocity_cost > 0:
            blocks.append(VelocitySmoothness(state.q_prev, self.dof_w, sm.velocity_cost))
        if state.q_prev2 is not None and sm.acceleration_cost > 0:
            blocks.append(AccelerationSmoothness(state.q_prev, self.dof_w, sm.acceleration_cost,
                                                 q_prev2=state.q_prev2))
        if first:
            constraints = self.constraints
        else:
            constraints = self._cached_constraints
            q_start = self.limits.clamp(self.model, q_init)  # the solver's first iterate
            for block in constraints:
                block.start(q_start)
        if no_slip is not None:  # last: over max_rows the QP drops rows from the end, floor and
            constraints = [*constraints, *no_slip]  # collision rows go first
        env = self._scene_terms
        if env is not None and frame_id is not None:
            blocks += env.residuals(frame_id, target_p)
            constraints = list(constraints) + env.constraints(frame_id)
        res = state.solver.solve(q_init, blocks, constraints, points=pts, first=first)
        if first and c.anchors:  # seed the anchors at the solved pose, not at the rough start
            kin = state.solver.kinematics(res.q, pts)
            state.anchors.update(gm.anchor_index, kin.positions[gm.anchor_index], target_p[gm.anchor_index],
                                 gm.anchor_heights)
        state.q_prev2, state.q_prev = state.q_prev, res.q
        state.self_gaps = self._self_gaps(res.q)
        return res

    def _self_gaps(self, q: np.ndarray) -> SelfGaps | None:
        """The :class:`SelfGaps` at ``q`` from the self-collision rows read there (the solver's
        feasibility test reads them at a frame's last iterate), or ``None``."""
        pp = self.settings.postprocess
        r = self._cached_self.rows_at(q) if self._cached_self is not None else None
        if r is None or not (pp.filter and pp.filter_keep_cost > 0):
            return None
        gaps = -r.lower  # the rows are A dq >= margin - phi
        near = gaps < pp.filter_keep_band
        return SelfGaps(np.array(q, dtype=float, copy=True), gaps[near], r.A[near])

    def _no_slip(self, data: pin.Data, anchored: np.ndarray, start: np.ndarray, tol: float) -> list:
        """The :class:`NoSlipRows` of a frame: the anchored correspondence points, and on each of their
        links the hull corners touching the floor at the configuration whose kinematics ``data``
        holds (the warm start), which a foot tilting about the held correspondence points would
        otherwise slide."""
        c, cst = self.settings.contacts, self.settings.constraints
        # half the budget for the correspondence points, shared evenly by their links (both feet)
        per_link = lambda links: max(1, min(c.no_slip_points, NO_SLIP_MAX_POINTS // 2 // max(links, 1)))
        links = np.unique(self.points.joint_ids[anchored])
        held = NoSlipRows(self.points, anchored, start, tol, per_link(len(links)), self._spread_memo[0])
        out = [_first_points(held, NO_SLIP_MAX_POINTS)]
        room = NO_SLIP_MAX_POINTS - len(out[0].index)
        fp = self.floor_points
        near = np.zeros(0, np.int64)
        if room > 0:
            nf = fp.below(data, cst.z_floor + NO_SLIP_CONTACT)
            near = nf.index[nf.heights < cst.z_floor + NO_SLIP_CONTACT]
            on = np.zeros(self.model.njoints, dtype=bool)  # the anchored points' links
            on[links] = True
            near = near[on[fp.joint_ids[near]]]
        if len(near):
            k = max(1, min(c.no_slip_points, room // len(np.unique(fp.joint_ids[near]))))
            out.append(_first_points(NoSlipRows(fp, near, fp.positions(data, near), tol, k, self._spread_memo[1]),
                                     room))
        return out

    def _slip_rows(self, gm, speed: np.ndarray, robot: np.ndarray, dt: float) -> NoSlipRows | None:
        """The slip bounds of a frame: on each link with points planted by height (``gm.low_index``)
        but none anchored, and no such link below it in the tree, up to ``no_slip_points`` of them
        (spread in the link frame) move at most their source point's horizontal speed (``speed``
        (K,), m/s) plus ``slip_margin`` over the frame step ``dt`` from their warm-start positions
        ``robot`` (K, 3); ``None``: none.

        Only the lowest link of a chain: a shin whose lower points are planted by height above a
        foot that is too was held against the foot's own motion (over 6 robots x 2 CMU clips,
        planted sliding 0.91 -> 0.89 cm/s, <= 1 cm/s on 7 -> 9 of 12)."""
        c = self.settings.contacts
        low = gm.low_index
        if not len(low):
            return None
        anchored = np.zeros(self.model.njoints, dtype=bool)
        anchored[self.points.joint_ids[gm.anchor_index]] = True
        free = low[~anchored[self.points.joint_ids[low]]]
        if not len(free):
            return None
        jf = self.points.joint_ids[free]
        links = np.unique(jf).tolist()
        above = {int(a) for j in links for a in list(self.model.supports[j])[:-1]}  # proper ancestors
        if above.intersection(links):
            free = free[~np.isin(jf, list(above))]
        free = np.sort(free)
        tol = (speed[free] + c.slip_margin) * dt
        return NoSlipRows(self.points, free, robot[free], tol, c.no_slip_points, self._spread_memo[0])

    def _pivots(self, data: pin.Data, gm, prev: np.ndarray, targets: np.ndarray,
                robot: np.ndarray, dt: float) -> tuple[BoundPoints, np.ndarray] | None:
        """(points, (P, 3) world positions at the warm start) of the pivots of this frame: one per
        link with points planted by height (``gm.low_index``) but none anchored, whose planted
        targets turn about a floor point (:func:`~umr_pin.retarget.pivot.source_pivot`) that moves
        slower than ``pivot_speed`` and lies within ``pivot_reach`` of them; ``None``: none.

        ``prev`` / ``targets``: (K, 3) the selected points' targets at the previous and this frame;
        ``robot``: (K, 3) their robot positions at the warm start, whose placements ``data`` holds.
        """
        c = self.settings.contacts
        low = gm.low_index
        if len(low) < MIN_POINTS:
            return None
        jl = self.points.joint_ids[low]
        anchored = set(self.points.joint_ids[gm.anchor_index].tolist())
        jids, local, world = [], [], []
        for j in np.unique(jl).tolist():
            idx = low[jl == j]
            if j in anchored or len(idx) < MIN_POINTS:
                continue
            piv = source_pivot(prev[idx], targets[idx])
            if piv is None or piv.step > c.pivot_speed * dt or piv.reach > c.pivot_reach:
                continue
            xy = affine_2d(prev[idx, :2], robot[idx, :2], piv.xy)
            p = np.array([xy[0], xy[1], float(robot[idx, 2].min())])
            M = data.oMi[j]
            jids.append(j)
            local.append(M.rotation.T @ (p - M.translation))
            world.append(p)
        if not jids:
            return None
        n = len(jids)
        return BoundPoints(np.array(jids), np.array(local), np.tile([0.0, 0.0, -1.0], (n, 1))), np.array(world)

    def _held_rows(self, data: pin.Data, held: HeldSet | np.ndarray, tol: float) -> list:
        """The :class:`NoSlipRows` of a frame's held points around their positions in ``data``: a
        :class:`HeldSet` as the pass chose it, or anchored points (an index array) chosen here by
        :meth:`_no_slip` (0.24 ms a frame on G1, once per held frame in the pass)."""
        if not isinstance(held, HeldSet):
            return self._no_slip(data, held, self.points.positions(data, held), tol)
        return [NoSlipRows(pts, idx, pts.positions(data, idx), tol, per_link=len(idx))
                for pts, idx in self._held_sets(held)]

    def _held_sets(self, held: HeldSet) -> list[tuple[BoundPoints, np.ndarray]]:
        """(point set, indices) of each non-empty part of ``held``: correspondence points, hull
        corners, pivots."""
        sets = [(self.points, held.points), (self.floor_points, held.corners)]
        if held.pivots is not None:
            sets.append((held.pivots, np.arange(len(held.pivots.joint_ids))))
        return [(pts, idx) for pts, idx in sets if len(idx)]

    def _hold(self, state: _PassState) -> FrameResult:
        """A frame whose source is not finite (NaN / inf vertices) or that the source marks invalid
        (``motion.valid``): keep the previous pose (the
        correspondence T-pose before the first solved frame), flag it (1) and give it cost 0 so it
        does not steer the bidirectional selection."""
        log.warning("a source frame is invalid or has non-finite vertices; holding the previous pose (flag 1)")
        q = self._tpose.copy() if state.q_prev is None else state.q_prev.copy()
        state.held, state.self_gaps = np.zeros(0, dtype=np.int64), None
        if state.q_prev is not None:
            state.q_prev2, state.q_prev = state.q_prev, q
        return FrameResult(q, 0.0, FLAG_FALLBACK, 0, 0)

    def _pass(self, motion, tmap: TargetMap, ids: np.ndarray, reverse: bool, progress: bool,
              vertex_ids: np.ndarray | None = None) -> PassResult:
        T = len(ids)
        order = np.arange(T)[::-1] if reverse else np.arange(T)
        Q = np.empty((T, self.model.nq))
        cost, flags, iters = np.empty(T), np.zeros(T, dtype=np.int64), np.zeros(T, dtype=np.int64)
        state = _PassState(self)
        held: list[np.ndarray] = [np.zeros(0, dtype=np.int64)] * T
        gaps: list[SelfGaps | None] = [None] * T
        fps = float(motion.fps)
        valid = None if getattr(motion, "valid", None) is None else np.asarray(motion.valid, dtype=bool)
        cs = self.settings.targets.chunk_size
        t0, done = time.perf_counter(), 0
        for s in range(0, T, cs):
            rows = order[s:s + cs]
            tg = tmap.chunk(motion.vertices(ids[rows], vertex_ids))
            for k, row in enumerate(rows.tolist()):
                if valid is not None and not valid[ids[row]]:
                    r = self._hold(state)  # the source marks the frame invalid
                else:
                    r = self._frame(state, tg, k, int(ids[row]), int(ids[row]) / fps)
                Q[row], cost[row], flags[row], iters[row] = r.q, r.cost, r.flags, r.iterations
                held[row], gaps[row] = state.held, state.self_gaps
            done += len(rows)
            if progress:
                el = time.perf_counter() - t0
                log.info("%s pass: %d/%d frames (%.0f fps)", "backward" if reverse else "forward", done, T,
                         done / max(el, 1e-9))
        return PassResult(Q, cost, flags, iters, held, gaps)

    # --------------------------------------------------------------------------- post-processing
    def violations(self, q: np.ndarray, frame_id: int | None = None) -> float:
        """Largest hard-row violation (m) at ``q``: floor (points, objects), self-collision, and with a
        scene and its ``frame_id`` the scene penetration rows."""
        cst = self.settings.constraints
        worst = 0.0
        data = self._vdata
        for blk in self._scene_constraints(frame_id):
            d = blk.distances(self.model, data, q, threshold=blk.margin)
            if len(d.phi):
                worst = max(worst, blk.margin - float(d.phi.min()))
        if cst.floor_points:
            pin.forwardKinematics(self.model, data, q)
            worst = max(worst, cst.z_floor - self._floor.lowest(data))  # links reaching the floor only
        cs = self.collision_set
        if cs is not None:
            cs.update(q)
            if cst.floor_collision:
                # only objects whose bounding sphere reaches below the margin can violate it
                near = cs.floor_candidates(cst.z_floor, cst.floor_margin)
                if len(near):
                    f = cs.floor_distances(q, floor_z=cst.z_floor, update=False, objects=near)
                    worst = max(worst, cst.floor_margin - float(f.phi.min()))
            if cst.self_collision:
                sd = cs.self_distances(q, threshold=cst.self_margin, update=False)  # the pairs inside the margin
                if len(sd.phi):
                    worst = max(worst, cst.self_margin - float(sd.phi.min()))
        return worst

    def _scene_constraints(self, frame_id: int | None) -> list:
        """The scene's hard rows at ``frame_id`` (empty without a scene or a frame id)."""
        if self._scene_terms is None or frame_id is None:
            return []
        return self._scene_terms.constraints(int(frame_id))

    def project(self, qpos: np.ndarray, frame_ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Re-solve the frames of ``qpos`` (T, nq) that violate the hard rows; returns (qpos, mask).

        ``frame_ids`` (T,): the source frame of each row, so that a scene's rows are checked and
        kept too (the filter can push a foot into a box as well as through the floor).
        """
        pp = self.settings.postprocess
        out = np.array(qpos, dtype=float, copy=True)
        mask = np.zeros(len(out), dtype=bool)
        solver = FrameSolver(self.model, self.limits, self.settings.solver)
        for t in range(len(out)):
            fid = None if frame_ids is None else int(frame_ids[t])
            if self.violations(out[t], fid) <= pp.project_tol:
                continue
            mask[t] = True
            keep = VelocitySmoothness(out[t].copy(), self.dof_w, 1.0)
            rows = list(self.constraints) + self._scene_constraints(fid)
            res = solver.solve(out[t], [keep], rows, points=self.points, iters=pp.project_iters, final_cost=False)
            out[t] = res.q
        if mask.any():
            log.info("final projection re-solved %d of %d frames", int(mask.sum()), len(out))
        return out, mask

    def filter_rows(self, qpos: np.ndarray, held: list[np.ndarray], start: int = 0,
                    stop: int | None = None, self_gaps: list[SelfGaps | None] | None = None) -> list[FrameRows]:
        """The point rows (:class:`~umr_pin.retarget.filter.FrameRows`) of the frames
        ``start <= t < stop`` (default: all) that keep the filter from moving the feet and from
        undoing the hard rows, linearised at the passes' trajectory ``qpos`` (T, nq).

        - Held points: for each frame t >= 1 with held points ``held[t]`` (a :class:`HeldSet`, or
          anchored points chosen as the pass does), the points of the pass's and the contact
          lock's :class:`NoSlipRows` (those correspondence points and their links'
          floor-touching hull corners, chosen at frame t - 1), with the rows
          sqrt(c_h) (p_i(q_t) - p_i(q_{t-1}))_xy: no horizontal step between frames
          (c_h = ``postprocess.filter_hold_cost``).
        - Kept geometry, at every frame (c_k = ``postprocess.filter_keep_cost``, b =
          ``postprocess.filter_keep_band``): sqrt(c_k) dz_i of the floor points (correspondence
          points and hull corners) lower than b above the floor, at most
          :data:`FILTER_HEIGHT_POINTS` of the lowest; sqrt(c_k) dphi_k of the self-collision pairs
          within b of the self margin (the hard rows' Jacobians), each row sqrt(c_k) min(gap, 0) +
          sqrt(c_k) dgap: a clear gap keeps its value to first order, one the pass left violated
          (relaxed rows) is pulled back to its bound.  Not the collision objects' floor distances:
          a flat sole's witness point is any point of its face, the one coal returns jumps with a
          last-bit change of the pose, and as a kept row it changed the answer from run to run
          (7.5e-7 rad on the test scene); the hull corners' heights hold the same soles.
          ``self_gaps`` (T,): the pass's :class:`SelfGaps`, used where read at ``qpos[t]`` itself
          instead of asking coal again (0.55 ms a G1 frame).

        Why: the filter smooths every column alone, and each joint's small change moves a planted
        foot (G1, CMU 131_01: planted sliding 2.8 cm/s before the filter, 4.3 after), which the
        contact lock then re-solved frame by frame (~3 ms each, with fresh floor and collision
        rows) on ~80 % of the held frames.  Held feet alone moved the other geometry instead: the
        final projection re-solved up to 77 frames of a clip for self-collision (Talos).
        """
        pp, cst = self.settings.postprocess, self.settings.constraints
        model, nv = self.model, self.model.nv
        sh, sk = np.sqrt(pp.filter_hold_cost), np.sqrt(pp.filter_keep_cost)
        out: list[FrameRows] = []
        if sh == 0.0 and sk == 0.0:
            return out
        cs, band = self.collision_set, pp.filter_keep_band
        self_rows = sk > 0.0 and cs is not None and cst.self_collision
        datas = (model.createData(), model.createData())
        fp, top = self.floor_points, cst.z_floor + band
        stop = len(qpos) if stop is None else min(int(stop), len(qpos))
        start = max(int(start), 0)
        if start > 0:  # the kinematics of the frame before, for the held steps
            pin.computeJointJacobians(model, datas[(start - 1) % 2], qpos[start - 1])
        for t in range(start, stop):
            d, dp = datas[t % 2], datas[(t - 1) % 2]
            pin.computeJointJacobians(model, d, qpos[t])  # placements and joint Jacobians at q_t
            if sk > 0.0:
                near = fp.below(d, top)
                low = near.heights < top
                idx, z = near.index[low], near.heights[low]
                if len(idx) > FILTER_HEIGHT_POINTS:
                    pick = np.sort(np.argpartition(z, FILTER_HEIGHT_POINTS)[:FILTER_HEIGHT_POINTS])
                    idx, z = idx[pick], z[pick]
                gaps = [z - cst.z_floor] if len(idx) else []
                rows = [fp.evaluate(model, d, idx=idx, update=False).Jp[:, 2, :]] if len(idx) else []
                kept = self_gaps[t] if self_rows and self_gaps is not None else None
                if kept is not None and np.array_equal(kept.q, qpos[t]):
                    if len(kept.gaps):
                        gaps.append(kept.gaps)
                        rows.append(kept.A)
                elif self_rows:
                    D = self_distances(cs, qpos[t], cst.self_margin + band)
                    if len(D.phi):
                        gaps.append(D.phi - cst.self_margin)
                        rows.append(D.jacobians(model, d))  # the hard rows' d phi / d dq
                if rows:
                    # kept where clear (gap >= 0), pushed back to the bound where the pass left it violated
                    out.append(FrameRows(t, sk * np.minimum(np.concatenate(gaps), 0.0), sk * np.vstack(rows)))
            if t == 0 or sh == 0.0 or not len(held[t]):
                continue
            # the held points (a HeldSet's as they are: its rows' positions are not needed here)
            parts = self._held_sets(held[t]) if isinstance(held[t], HeldSet) else \
                [(r.points, r.index) for r in self._held_rows(dp, held[t], 0.0) if len(r.index)]
            for pts, idx in parts:
                k0 = pts.evaluate(model, dp, idx=idx, update=False)
                k1 = pts.evaluate(model, d, idx=idx, update=False)
                out.append(FrameRows(t, sh * (k1.positions - k0.positions)[:, :2].reshape(-1),
                                     sh * k1.Jp[:, :2, :].reshape(-1, nv), sh * k0.Jp[:, :2, :].reshape(-1, nv)))
        return out

    def lock_contacts(self, qpos: np.ndarray, held: list[np.ndarray], frame_ids: np.ndarray,
                      fps: float) -> tuple[np.ndarray, np.ndarray]:
        """Hold the planted feet of a filtered trajectory ``qpos`` (T, nq); returns (qpos, mask).

        The filter's rows (:meth:`filter_rows`) hold the feet to first order; this makes it exact
        where they did not (linearisation, the filter's compromise with smoothness: ~20 of ~240
        held frames a clip over 7 robots, ~190 behind the plain column filter, which let a planted
        foot creep: G1, CMU 131_01, 2.8 cm/s planted sliding before it, 4.3 after).  Frame by
        frame, in time order, each frame
        t >= 1 whose pass held points ``held[t]`` (a :class:`HeldSet`, see :class:`PassResult`, or
        anchored points as indices into the selected points, whose rows are chosen here) gets the
        same :class:`NoSlipRows` as in the pass (those points and their links' floor-touching hull
        corners), now around their positions at the FINAL frame
        t - 1, with the half-width ``postprocess.lock_speed`` x dt.  Frames inside the band, or out
        of it by at most one more half-width (:data:`LOCK_SLACK_BANDS`), are kept; the others are
        re-solved as the minimum-change projection

            min ||q (-) q_filtered||^2_W + c sum_i (z_i(q) - z_i(q_filtered))^2

        (W the DoF weights, c = LOCK_HEIGHT_COST on the held points' heights: restoring x, y alone
        moved them up and down, 0.5 m/s vertically on Talos, CMU 131_01, which ends a contact)
        under those rows and every hard row of the pass.  Where they cannot all hold, the QP drops
        the optional no-slip rows (as in the pass): the frame keeps its filtered feet and the next
        frame locks to them, so a lock never drags a foot far behind the filtered trajectory.

        Measured and not kept: a QP of the no-slip rows alone followed by the plain projection (the
        projection moved the locked feet again: Talos CMU 131_01 4.5 cm/s instead of 2.7), and a
        soft least-change solve without a QP (it has no such release: the lock lagged the filtered
        pose by up to 40 cm on simple_humanoid), and a lock with the floor-point rows alone, leaving
        the collision rows to the projection (3-6 % faster, but the projection then re-solved up to
        66 frames a clip and moved their feet: CMU planted sliding 2.98 -> 3.40 cm/s over 7 robots,
        Talos CMU 131_03 1.86 -> 3.02).  ``frame_ids`` (T,) and ``fps`` give each frame's
        dt (and its scene rows).
        """
        pp = self.settings.postprocess
        out = np.array(qpos, dtype=float, copy=True)
        mask = np.zeros(len(out), dtype=bool)
        solver = FrameSolver(self.model, self.limits, self.settings.solver)
        data_prev, data = self.model.createData(), self.model.createData()
        for t in range(1, len(out)):
            idx = held[t]
            if not len(idx):
                continue
            tol = pp.lock_speed * abs(float(frame_ids[t] - frame_ids[t - 1])) / fps
            pin.forwardKinematics(self.model, data_prev, out[t - 1])
            rows = self._held_rows(data_prev, idx, tol)
            pin.forwardKinematics(self.model, data, out[t])
            if max(r.violation(data) for r in rows) <= max(LOCK_SLACK, LOCK_SLACK_BANDS * tol):
                continue
            mask[t] = True
            keep = [VelocitySmoothness(out[t].copy(), self.dof_w, 1.0)]
            keep += [GroundContact(r.points, r.index, r.points.heights(data, r.index), 1.0, LOCK_HEIGHT_COST)
                     for r in rows if len(r.index)]
            fid = int(frame_ids[t])
            for block in self._cached_constraints:  # the geometry queried once per frame
                block.reset()
            hard = list(self._cached_constraints) + self._scene_constraints(fid) + rows
            # points=None: no block reads the selected points' shared kinematics
            out[t] = solver.solve(out[t], keep, hard, points=None, iters=pp.lock_iters, final_cost=False).q
        if mask.any():
            log.info("contact lock re-solved %d of %d frames", int(mask.sum()), len(out))
        return out, mask

    # -------------------------------------------------------------------------------------- API
    def run(self, motion, frames: np.ndarray | None = None, progress: bool = True,
            parallel: bool | None = None) -> RetargetResult:
        """Retarget ``motion`` (a SurfaceMotion) over ``frames`` (default all) -> RetargetResult.

        The result's fps is ``motion.fps / k`` when ``frames`` are evenly spaced by ``k`` source
        frames, else ``motion.fps`` (``frame_ids`` then says which source frames were solved).

        ``parallel`` (bidirectional mode): run the backward pass in a forked child process beside
        the forward pass (:mod:`.forked`); the result is the same to the bit either way, as every
        pass and the post-processing start from forgotten collision queries.  ``None``: when
        :func:`~.forked.fork_helps` (Linux, two usable CPUs, no other Python thread but daemon ones).  A batch
        running several workers passes ``False``: its processes already fill the cores.
        """
        ids = np.arange(motion.n_frames) if frames is None else np.asarray(frames, dtype=np.int64).reshape(-1)
        if len(ids) == 0:
            raise InputError("Retargeter.run: frames is empty; expected at least one frame id")
        tmap, vids = self.target_map(motion), None
        if getattr(motion, "lowest_candidates", None) is not None:
            # pose only the vertices the targets read (Anny: about 4,000 of 13,718)
            tmap, vids = tmap.restricted(motion.lowest_candidates())
        tmap.set_centre(motion.vertices(ids[:1], vids)[0])
        st = self.settings
        if self.scene is not None:
            from umr_pin.retarget.environment import EnvironmentSettings, SceneTerms
            from umr_pin.robot.collision import CollisionSet

            self.scene.check_frames(motion.n_frames, "Retargeter.run scene")
            if self.collision_set is None:
                self.collision_set = CollisionSet(self.robot)
            self._scene_terms = SceneTerms(self.scene, float(self.corr.scale), tmap.centre, self.collision_set,
                                           self.points, self.environment or EnvironmentSettings())
        scene_extras = {} if self.scene is None else {"scene_centre": np.asarray(tmap.centre, dtype=float)}
        self._forget_queries()
        if st.mode == "bidirectional" and (fork_helps() if parallel is None else parallel):
            with ForkedCall(lambda: self._pass(motion, tmap, ids, True, progress, vids), "the backward pass") as child:
                fwd = self._pass(motion, tmap, ids, False, progress, vids)
                bwd = child.result()
        else:
            fwd = self._pass(motion, tmap, ids, False, progress, vids)
            if st.mode == "bidirectional":
                self._forget_queries()  # as the forked backward pass starts
                bwd = self._pass(motion, tmap, ids, True, progress, vids)
        self._forget_queries()  # the post-processing's queries start as after either pass
        extras: dict[str, np.ndarray] = {"iterations": fwd.iterations, **scene_extras}
        if st.mode == "bidirectional":
            dp = merge_bidirectional(self.model, fwd.qpos, bwd.qpos, fwd.cost, bwd.cost, st.dp)
            Q = dp.qpos
            cost = np.where(dp.choice == 0, fwd.cost, bwd.cost)
            flags = np.where(dp.choice == 0, fwd.flags, bwd.flags)
            extras["choice"] = dp.choice.astype(np.int64)
            extras["iterations_backward"] = bwd.iterations
            log.info("bidirectional: %d frames from the backward pass, %d switches; mean cost fwd %.3g bwd %.3g "
                     "merged %.3g", int(dp.choice.sum()), dp.switches, fwd.cost.mean(), bwd.cost.mean(), cost.mean())
        else:
            Q, cost, flags = fwd.qpos, fwd.cost, fwd.flags
        if st.postprocess.filter and len(Q) > 3:
            if st.mode != "bidirectional":
                held, gaps = fwd.held, fwd.self_gaps
            else:
                held = held_in_time_order(fwd.held, bwd.held, dp.choice)
                gaps = [f if c == 0 else b for f, b, c in zip(fwd.self_gaps, bwd.self_gaps, dp.choice)]
            rows = (lambda a, b, Q=Q: self.filter_rows(Q, held, a, b, gaps)) if (
                st.postprocess.filter_hold_cost > 0 or st.postprocess.filter_keep_cost > 0) else ()
            Q = filter_trajectory(self.model, Q, st.filter, self.limits, rows=rows)  # rows asked per window
            if st.postprocess.contact_lock:
                Q, locked = self.lock_contacts(Q, held, ids, float(motion.fps))
                extras["locked"] = locked
        if st.postprocess.project:
            Q, projected = self.project(Q, ids)
            extras["projected"] = projected
        Q = self.limits.clamp(self.model, Q)
        prov = getattr(motion, "provenance", {}) or {}
        return RetargetResult(
            qpos=Q, joint_names=tuple(self.robot.joint_names), fps=float(motion.fps) / _even_step(ids),
            robot_id=str(self.robot.id),
            frame_ids=ids, robot_description=str(getattr(self.robot.spec, "description", "")),
            robot_hash=str(self.robot.description_hash), source_path=str(prov.get("path", "")),
            source_format=str(prov.get("format", "")), source_hash=str(prov.get("hash", "")),
            correspondence_hash=str(self.corr.key), scale=float(self.corr.scale), settings_json=st.to_json(),
            frame_cost=np.asarray(cost, dtype=float), frame_flags=np.asarray(flags, dtype=np.int64), extras=extras)

    # -------------------------------------------------------------------------------- streaming
    def begin(self, template: np.ndarray, faces: np.ndarray, fps: float | None = None) -> None:
        """Start a real-time stream on a source with ``template`` (V, 3) and ``faces`` (F, 3).

        ``fps``: the stream's frame rate, for the speed test of the anchors and the speed bound of the
        no-slip rows (``None`` skips both).
        """
        t = self.settings.targets
        tmap = TargetMap.from_correspondence(self.corr, faces, template, self.selection.index,
                                             t.normal_mode, t.scale_about)
        self._forget_queries()
        self._stream = (tmap, _PassState(self), None if fps is None else float(fps))
        self._streamed = 0

    def step(self, frame_vertices: np.ndarray) -> np.ndarray:
        """Solve the next streamed frame (posed vertices (V, 3)) sequentially; returns q (nq,).

        Call :meth:`begin` first.  No filter and no bidirectional pass (they need the future), so
        no final projection either: a streamed frame ends within ``solver.feasibility_tol`` of its
        floor and collision rows (the solver's own test), not exactly on them.
        """
        if self._stream is None:
            raise InputError("Retargeter.step: call begin(template, faces) before streaming frames")
        tmap, state, fps = self._stream
        tg = tmap.chunk(np.asarray(frame_vertices, dtype=float)[None])
        time_s = None if fps is None else self._streamed / fps
        self._streamed += 1
        return self._frame(state, tg, 0, time_s=time_s).q.copy()
