"""Environment blocks of Stage II: the object/scene contact map (residual) and robot-environment
penetration rows (constraint).

Contact map (reference section 2.5, "Environment / objects"), per frame t, over source points s_i(t)
(robot-scaled, world) and environment samples o_m(t) (:mod:`umr_pin.scene.sampling`, the scene scaled
with the same map as the source):

    j(i)  = argmin_m |s_i - o_m|            (nearest environment point, cKDTree)
    d_i   = |s_i - o_j(i)|,    v_i = s_i - o_j(i)   (v_i = 0 when d_i < snap = 0.005 m: touching)
    active: d_i <= tau_c (0.1 m), at most 128, closest first (ties by index)
    s_i   = clip((tau_c - d_i) / tau_c, 0.5, 1)     (strength)

Residual (:class:`EnvironmentContact`): robot point i keeps the source's vector to the same
environment point (paper: c^r_i(q) - c^h_i(t)),

    r_i(q) = sqrt(cost w_i) [(p_i(q) - o_j(i)) - v_i]          (3 rows, metres)
    J_i    = sqrt(cost w_i) J_p,i                              (the environment does not depend on q)

with w_i = s_i^2 (the weight convention of the ground contact rows) and cost 100 (the reference's
GRAIL object-map cost).

Penetration rows (:class:`EnvironmentCollision`): the robot's convex collision objects
(:class:`~umr_pin.robot.collision.CollisionSet`) against the scene's convex parts
(:class:`~umr_pin.scene.geometry.SceneGeometry`) with coal.  For a pair (robot object a, part b)
with signed distance phi (< 0 when penetrating), robot witness w_a, normal n from a to b, and the
part fixed during the step,

    phi(q (+) dq) ~= phi + n^T (0 - J_wa) dq >= margin

for the (at most 128) closest pairs with phi < threshold (0.05 m).  One witness row per pair is not
enough for a long flat foot against a box face: the witness jumps between vertices (heel, toe) and
between faces (top, front) from one iteration to the next, and the foot oscillates inside the box.
So every pair also gets a *plane* row for each of its ``plane_vertices`` robot vertices v (hull
vertices, or rim/corner points of a primitive), the deepest along n and then spread along the plane
(:func:`spread_deepest`; the plain k deepest all sit on the toe rim of GR1T2's tilted cylinder foot,
and a step then pitched the heel 16 mm into the box): with the part's supporting plane
h = min_{y in part} n^T y,

    n^T (v + J_v dq) <= h - margin        (every robot vertex on the robot's side of the plane).

The rows are hard but relaxable: the step QP gives them slack when it cannot meet them (reference:
hard with slack).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

from umr_pin.errors import ConfigError
from umr_pin.retarget.blocks import LinkRows, check_array, check_index, check_weights, point_link_rows, point_rows
from umr_pin.retarget.collision import Distances
from umr_pin.retarget.constraints import ConstraintRows
from umr_pin.retarget.points import BoundPoints, PointKinematics, joint_placements, world_point_jacobians

#: Reference contact distance tau_c (m).
TAU_C = 0.1
#: Reference cap on active environment contacts.
MAX_POINTS = 128
#: Source distances below this (m) are snapped to contact.
SNAP = 0.005
#: Lower clip of the strength.
MIN_STRENGTH = 0.5
#: Reference GRAIL object-map cost.
ENV_COST = 100.0
#: Reference robot-object pair threshold (m) and row cap.
ENV_THRESHOLD = 0.05
ENV_MAX_ROWS = 128
#: coal GJK/EPA tolerance (m): the default 1e-6 hides the first-order change of small steps.
COAL_TOLERANCE = 1e-8


@dataclass(frozen=True)
class EnvironmentSettings:
    """Contact-map and penetration settings.

    Attributes:
        tau: activation distance tau_c (m).
        max_points: at most this many active contacts (the closest).
        snap: source distances below it count as touching (m).
        min_strength: lower clip of the strength.
        cost: multiplier of the contact rows' quadratic weights.
        margin: penetration rows ``phi >= margin`` (m; 0 = touching allowed).
        threshold: pairs with phi below it get a row (m).
        max_rows: at most this many penetration rows (witness rows of the closest pairs first).
        plane_vertices: plane rows per pair (robot vertices chosen by :func:`spread_deepest`).
    """

    tau: float = TAU_C
    max_points: int = MAX_POINTS
    snap: float = SNAP
    min_strength: float = MIN_STRENGTH
    cost: float = ENV_COST
    margin: float = 0.0
    threshold: float = ENV_THRESHOLD
    max_rows: int = ENV_MAX_ROWS
    plane_vertices: int = 4

    def __post_init__(self) -> None:
        for name in ("tau", "snap", "cost", "threshold"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"environment.{name} must be finite and >= 0, got {v}")
        if not 0.0 <= self.min_strength <= 1.0:
            raise ConfigError(f"environment.min_strength must lie in [0, 1], got {self.min_strength}")
        if self.max_points < 0 or self.max_rows < 0 or self.plane_vertices < 0:
            raise ConfigError("environment.max_points and environment.max_rows must be >= 0")


@dataclass(frozen=True)
class EnvironmentMap:
    """Active environment contacts of one frame.

    Attributes:
        index: (K,) int source point ids (into the point set the sources came from).
        env_index: (K,) int environment sample ids.
        env_points: (K, 3) world positions of those samples (m).
        vectors: (K, 3) source vectors s_i - o_j (zero when snapped), metres.
        distances: (K,) source distances (m).
        strength: (K,) in [min_strength, 1].
    """

    index: np.ndarray
    env_index: np.ndarray
    env_points: np.ndarray
    vectors: np.ndarray
    distances: np.ndarray
    strength: np.ndarray

    def __len__(self) -> int:
        return len(self.index)


def environment_map(source: np.ndarray, env_points: np.ndarray, settings: EnvironmentSettings = EnvironmentSettings(),
                    tree: cKDTree | None = None) -> EnvironmentMap:
    """The contact map of source points ``source`` (N, 3) against environment samples ``env_points`` (M, 3).

    ``tree`` (a cKDTree of ``env_points``) is reused when given (a static scene).
    """
    st = settings
    src = np.asarray(source, dtype=float).reshape(-1, 3)
    env = np.asarray(env_points, dtype=float).reshape(-1, 3)
    if len(env) == 0 or len(src) == 0 or st.max_points == 0:
        z = np.zeros(0, np.int64)
        return EnvironmentMap(z, z, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    tree = cKDTree(env) if tree is None else tree
    d, j = tree.query(src, k=1, distance_upper_bound=st.tau + 1e-12)
    cand = np.flatnonzero(d <= st.tau)
    order = np.lexsort((cand, d[cand]))[: st.max_points]
    idx = np.sort(cand[order])
    d, j = d[idx], j[idx].astype(np.int64)
    o = env[j]
    v = src[idx] - o
    v[d < st.snap] = 0.0
    s = np.clip((st.tau - d) / st.tau if st.tau > 0 else np.ones_like(d), st.min_strength, 1.0)
    return EnvironmentMap(idx.astype(np.int64), j, o, v, d, s)


@dataclass(frozen=True)
class EnvironmentContact:
    """Robot points keep the source's vectors to environment points (see the module docstring).

    Attributes:
        points: the bound-point set ``index`` refers to.
        index: (K,) int into ``points``.
        env_points: (K, 3) world environment points o_j(i) (m).
        vectors: (K, 3) source vectors v_i (m).
        weights: (K,) quadratic weights w_i (or a scalar), typically strength^2.
        cost: scalar multiplier of ``weights``.
    """

    points: BoundPoints
    index: np.ndarray
    env_points: np.ndarray
    vectors: np.ndarray
    weights: np.ndarray | float = 1.0
    cost: float = ENV_COST

    def __post_init__(self) -> None:
        name = type(self).__name__
        idx = check_index(name, self.index, self.points)
        object.__setattr__(self, "index", idx)
        object.__setattr__(self, "env_points", check_array(name, "env_points", self.env_points, (len(idx), 3)))
        object.__setattr__(self, "vectors", check_array(name, "vectors", self.vectors, (len(idx), 3)))
        object.__setattr__(self, "weights", check_weights(name, self.weights, len(idx)))
        object.__setattr__(self, "_sw", np.sqrt(float(self.cost) * self.weights))

    @classmethod
    def from_map(cls, points: BoundPoints, emap: EnvironmentMap, cost: float = ENV_COST,
                 index_map: np.ndarray | None = None) -> EnvironmentContact:
        """The block of a contact map; ``index_map`` translates map ids into ``points`` ids."""
        idx = emap.index if index_map is None else np.asarray(index_map)[emap.index]
        return cls(points, idx, emap.env_points, emap.vectors, emap.strength ** 2, cost)

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(r (3K,), J (3K, nv)); point i owns rows 3i..3i+2 (x, y, z)."""
        if len(self.index) == 0:
            return np.zeros(0), np.zeros((0, model.nv))
        lr = self.link_rows(model, data, q, kin)
        return lr.r, lr.jacobian()

    def link_rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                  kin: PointKinematics | None = None) -> LinkRows:
        """The rows of :meth:`residual` with their Jacobian factored per joint."""
        k = point_rows(self.points, self.index, model, data, q, kin)
        sw = self._sw
        return point_link_rows(k, sw[:, None] * (k.positions - self.env_points - self.vectors), sw, "position")


def shape_vertices(shape) -> np.ndarray:
    """(V, 3) points of a coal shape in its own frame used by the plane rows: hull vertices of a
    convex mesh, corners of a box, 12-point rims (and poles) of a cylinder or capsule, the 6 axis
    points of a sphere; empty for other shapes (they keep the witness row only)."""
    if isinstance(shape, coal.ConvexBase):
        return np.asarray(shape.points(), dtype=float).reshape(-1, 3)
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide, dtype=float)
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h
    ang = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(12)], axis=1)
    if isinstance(shape, (coal.Cylinder, coal.Capsule)):
        r, hl = float(shape.radius), float(shape.halfLength)
        pts = [ring * r + [0, 0, hl], ring * r - [0, 0, hl]]
        if isinstance(shape, coal.Capsule):
            pts.append(np.array([[0, 0, hl + r], [0, 0, -hl - r]]))
        return np.concatenate(pts)
    if isinstance(shape, coal.Sphere):
        return np.concatenate([np.eye(3), -np.eye(3)]) * float(shape.radius)
    return np.zeros((0, 3))


def spread_deepest(x: np.ndarray, n: np.ndarray, depth: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` robot vertices for the plane rows: the deepest first, then greedily the vertex
    maximising  min_j |P (x - x_j)| + (depth - depth_max)  over the picked x_j (P: projection on the
    plane orthogonal to ``n``; metres).

    The k deepest alone cluster at one end of a long foot (the toe rim of a tilted cylinder holds all
    four), so the rows leave the rotation about that end free and a large step pushes the other end
    into the part; the spread picks span the near-contact patch (toe, heel, a side) at the cost of a
    little depth.  ``x`` (V, 3) world vertices, ``n`` (3,) unit normal, ``depth`` (V,) = n^T x - h.
    """
    k = min(int(k), len(x))
    if k <= 0:
        return np.zeros(0, np.int64)
    flat = x - np.outer(x @ n, n)
    rel = depth - depth.max()
    pick = [int(np.argmax(depth))]
    gap = np.linalg.norm(flat - flat[pick[0]], axis=1)
    for _ in range(k - 1):
        score = gap + rel
        score[pick] = -np.inf
        j = int(np.argmax(score))
        pick.append(j)
        gap = np.minimum(gap, np.linalg.norm(flat - flat[j], axis=1))
    return np.array(pick, dtype=np.int64)


@dataclass(frozen=True)
class EnvironmentCollision:
    """Robot convex objects keep out of the scene's convex parts: phi + dphi >= margin.

    Attributes:
        collision_set: the robot's :class:`~umr_pin.robot.collision.CollisionSet`.
        parts: the scene parts at this frame (:meth:`SceneGeometry.at`).
        margin: metres (0: touching allowed).
        threshold: pairs whose phi is below it get a row (m); also the broad-phase gap.
        max_rows: at most this many rows (witness rows of the closest pairs first, then plane rows).
        plane_vertices: plane rows per pair (0: witness rows only).
        robot_vertices: per robot object its :func:`shape_vertices` (computed here when absent;
            :class:`SceneTerms` computes them once per run).
    """

    collision_set: object = field(repr=False)
    parts: object = field(repr=False)
    margin: float = 0.0
    threshold: float = ENV_THRESHOLD
    max_rows: int = ENV_MAX_ROWS
    plane_vertices: int = 4
    robot_vertices: tuple | None = field(default=None, repr=False)

    def distances(self, model: pin.Model, data: pin.Data, q: np.ndarray, threshold: float | None = None) -> Distances:
        """Signed distances of the robot-part pairs with phi below ``threshold`` (default the block's).

        Runs ``pin.computeJointJacobians`` on ``data`` (needed by the rows).  ``pair_index`` is
        ``robot object * n_parts + part``; ``joint2`` is 0 (the scene is fixed).
        """
        thr = self.threshold if threshold is None else float(threshold)
        cs, P = self.collision_set, self.parts
        pin.computeJointJacobians(model, data, q)
        cs.update(q)
        objs = cs.objects
        R, o_ = joint_placements(data, [o.joint_id for o in objs])
        centres = np.einsum("nij,nj->ni", R, np.array([o.center for o in objs])) + o_
        radii = np.array([o.radius for o in objs])
        gap = (np.linalg.norm(centres[:, None] - P.centres[None], axis=2) - radii[:, None] - P.radii[None])
        ia, ib = np.nonzero(gap < thr)
        req = coal.DistanceRequest()
        req.enable_signed_distance = True
        req.gjk_tolerance = COAL_TOLERANCE
        req.epa_tolerance = COAL_TOLERANCE
        gm, oMg = cs.geometry_model, cs.geometry_data.oMg
        phi, w1, w2, nrm = [], [], [], []
        for a, b in zip(ia.tolist(), ib.tolist()):
            res = coal.DistanceResult()
            M = oMg[a]
            d = coal.distance(gm.geometryObjects[a].geometry, coal.Transform3s(M.rotation, M.translation),
                              P.shapes[b], P.transforms[b], req, res)
            pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
            phi.append(d)
            w1.append(pa)
            w2.append(pb)
            nrm.append((pb - pa) / d if abs(d) > 1e-9 else np.array(res.normal))
        phi = np.array(phi, dtype=float)
        keep = np.flatnonzero(phi < thr)
        K = len(keep)
        arr = (lambda x: np.array(x, dtype=float).reshape(-1, 3)[keep])
        return Distances(phi[keep], arr(w1), arr(w2), arr(nrm), cs.joint_ids[ia[keep]],
                         np.zeros(K, np.int64), (ia * len(P.radii) + ib)[keep].astype(np.int64))

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
             kin: PointKinematics | None = None) -> ConstraintRows:
        """Witness rows ``-n^T J_wa dq >= margin - phi`` of the closest pairs at ``q``, then their
        plane rows ``-n^T J_v dq >= n^T v - h + margin`` (ids: pair index, and -1 - pair index)."""
        D = self.distances(model, data, q)
        D = D.select(np.argsort(D.phi, kind="stable")[: self.max_rows])
        if len(D.phi) == 0:
            return ConstraintRows.empty(model.nv, "environment_collision")
        joints, points = [D.joint1], [D.witness1]
        normals, lower, ids = [D.normal], [self.margin - D.phi], [D.pair_index]
        if self.plane_vertices > 0:
            cs, P = self.collision_set, self.parts
            verts = self.robot_vertices
            if verts is None:
                verts = tuple(shape_vertices(cs.geometry_model.geometryObjects[a].geometry)
                              for a in range(cs.n_objects))
            n_parts = len(P.radii)
            oMg = cs.geometry_data.oMg
            for k in range(len(D.phi)):
                a, b = divmod(int(D.pair_index[k]), n_parts)
                local = verts[a]
                if len(local) == 0:
                    continue
                M = oMg[a]
                x = local @ M.rotation.T + M.translation
                n = D.normal[k]
                T = P.transforms[b]
                y = P.vertices[b] @ np.asarray(T.getRotation()).T + np.asarray(T.getTranslation())
                h = float((y @ n).min())
                depth = x @ n - h  # > 0: on the part's side of its supporting plane
                pick = spread_deepest(x, n, depth, self.plane_vertices)
                joints.append(np.full(len(pick), D.joint1[k]))
                points.append(x[pick])
                normals.append(np.tile(n, (len(pick), 1)))
                lower.append(depth[pick] + self.margin)
                ids.append(np.full(len(pick), -1 - int(D.pair_index[k])))
        J = world_point_jacobians(model, data, np.concatenate(joints), np.concatenate(points))
        A = -np.einsum("ki,kin->kn", np.concatenate(normals), J)
        lo = np.concatenate(lower)
        return ConstraintRows(A, lo, np.full(len(lo), np.inf), "environment_collision", relaxable=True,
                              ids=np.concatenate(ids).astype(np.int64))


class SceneTerms:
    """The environment blocks of one run: the scene in robot size, its samples and convex parts.

    The scene is scaled with the targets' map ``x -> centre + scale (x - centre)``
    (:mod:`umr_pin.retarget.targets`), decomposed into convex parts (when not already) and sampled
    (1024 points per object).  Per frame, :meth:`residuals` gives the contact-map block of the
    source points and :meth:`constraints` the penetration rows.

    Args:
        scene: the :class:`~umr_pin.scene.Scene` in source size.
        scale, centre: the human-to-robot map of the targets.
        collision_set: the robot's :class:`~umr_pin.robot.collision.CollisionSet`.
        points: the bound points paired with the source points passed to :meth:`residuals`.
        settings: :class:`EnvironmentSettings`.
    """

    def __init__(self, scene, scale: float, centre: np.ndarray, collision_set, points: BoundPoints,
                 settings: EnvironmentSettings = EnvironmentSettings()) -> None:
        from umr_pin.scene.decompose import with_convex_parts
        from umr_pin.scene.geometry import SceneGeometry
        from umr_pin.scene.sampling import sample_scene

        self.scene = with_convex_parts(scene).scaled(scale, centre)
        self.samples = sample_scene(self.scene)
        self.geometry = SceneGeometry.build(self.scene)
        self.collision_set, self.points, self.settings = collision_set, points, settings
        self._tree = cKDTree(self.samples.world(0)) if self.scene.n_frames is None else None
        self._robot_vertices = tuple(shape_vertices(collision_set.geometry_model.geometryObjects[a].geometry)
                                     for a in range(collision_set.n_objects))

    def contact_map(self, frame_id: int, source_points: np.ndarray) -> EnvironmentMap:
        """The contact map of robot-size source points (K, 3) at scene frame ``frame_id``."""
        env = self.samples.world(frame_id)
        return environment_map(source_points, env, self.settings, self._tree)

    def residuals(self, frame_id: int, source_points: np.ndarray) -> list:
        """[EnvironmentContact] of the active contacts (empty list when none or cost 0)."""
        if self.settings.cost <= 0:
            return []
        m = self.contact_map(frame_id, source_points)
        return [EnvironmentContact.from_map(self.points, m, self.settings.cost)] if len(m) else []

    def constraints(self, frame_id: int) -> list:
        """[EnvironmentCollision] at scene frame ``frame_id``."""
        st = self.settings
        return [EnvironmentCollision(self.collision_set, self.geometry.at(frame_id), st.margin, st.threshold,
                                     st.max_rows, st.plane_vertices, self._robot_vertices)]


__all__ = ["ENV_COST", "ENV_MAX_ROWS", "ENV_THRESHOLD", "MAX_POINTS", "SNAP", "TAU_C", "EnvironmentCollision",
           "EnvironmentContact", "EnvironmentMap", "EnvironmentSettings", "SceneTerms", "environment_map",
           "shape_vertices", "spread_deepest"]
