"""Convex collision geometry, the floor half-space and signed distances with witness points (coal).

Per-frame distance queries run on the CONVEX HULLS of the robot's collision meshes (primitives such
as spheres and cylinders are kept as they are).  This is a conservative approximation: a hull
contains its mesh, so hull distances are <= mesh distances (on the G1 they agree within 0.4 mm at
the feet; concave links such as the pelvis are fattened).  Raw meshes cost ~68 ms per frame for all
pairs; hulls ~1 ms.  Hulls are built with ``buildConvexHull(False, "Qt")``:
``buildConvexRepresentation`` gave wrong floor distances on this machine.

Distances come from Pinocchio's ``computeDistances`` over a ``GeometryModel`` holding the hulls, a
``coal.Halfspace`` floor (attached to the universe) and the candidate pairs.  For pair (1, 2) coal
returns the signed distance ``phi`` (< 0 when penetrating), witness points ``w1``, ``w2`` (world
frame) and the unit normal ``n`` pointing from object 1 to object 2, so to first order

    phi(q (+) dq) ~= phi(q) + n^T (J_w2 - J_w1) dq,

with J_w the Jacobian of the witness point rigidly attached to its geometry's parent joint.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from umr_pin.conventions import UP
from umr_pin.errors import InputError
from umr_pin.retarget.points import world_point_jacobians

log = logging.getLogger(__name__)

#: Name of the floor geometry added to the distance model.
FLOOR_NAME = "umr_floor"


def convex_hull_geometry(collision_model: pin.GeometryModel) -> pin.GeometryModel:
    """A copy of ``collision_model`` with every mesh (BVH) replaced by its convex hull.

    Primitives are kept.  Hulls are computed with qhull (``buildConvexHull(False, "Qt")``) on the
    already scaled mesh; placements and parent joints are unchanged.
    """
    out = pin.GeometryModel()
    for go in collision_model.geometryObjects:
        geom = go.geometry
        if isinstance(geom, coal.BVHModelBase):
            if geom.num_vertices < 4:
                log.warning("collision mesh %s has %d vertices; skipped", go.name, geom.num_vertices)
                continue
            geom.buildConvexHull(False, "Qt")
            geom = geom.convex
        obj = pin.GeometryObject(go.name, go.parentJoint, go.parentFrame, go.placement, geom)
        out.addGeometryObject(obj)
    return out


def self_collision_pairs(model: pin.Model, geom_model: pin.GeometryModel,
                         q_ref: np.ndarray | None = None, min_clearance: float = 0.0) -> list[tuple[int, int]]:
    """Candidate self-collision pairs (i, j), i < j, of ``geom_model`` (ignoring a floor object).

    Excluded: geometries on the same joint, on a parent/child joint pair (adjacent links), and, when
    ``q_ref`` is given, pairs whose distance at ``q_ref`` is below ``min_clearance`` (they overlap by
    construction, like an SRDF "Default" entry, and could never be satisfied).
    """
    objs = geom_model.geometryObjects
    ids = [k for k, o in enumerate(objs) if o.name != FLOOR_NAME]
    parents = model.parents
    pairs = []
    for a_pos, i in enumerate(ids):
        for j in ids[a_pos + 1:]:
            ja, jb = objs[i].parentJoint, objs[j].parentJoint
            if ja == jb or parents[ja] == jb or parents[jb] == ja:
                continue
            pairs.append((i, j))
    if q_ref is not None and pairs:
        gm = pin.GeometryModel()
        for o in objs:
            gm.addGeometryObject(o)
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        gd = gm.createData()
        pin.computeDistances(model, model.createData(), gm, gd, np.asarray(q_ref, dtype=float))
        phi = np.array([r.min_distance for r in gd.distanceResults])
        dropped = int((phi < min_clearance).sum())
        if dropped:
            log.info("self-collision: %d pairs closer than %.3f m at the reference pose are excluded",
                     dropped, min_clearance)
        pairs = [p for p, d in zip(pairs, phi) if d >= min_clearance]
    return pairs


@dataclass(frozen=True)
class Distances:
    """Signed distances of K geometry pairs at one configuration.

    Attributes:
        phi: (K,) metres, < 0 when penetrating.
        witness1, witness2: (K, 3) world points on objects 1 and 2.
        normal: (K, 3) unit, from object 1 to object 2.
        joint1, joint2: (K,) int, parent joints of objects 1 and 2 (0 for the floor).
        pair_index: (K,) int, index of the pair in the checker's pair list.
    """

    phi: np.ndarray
    witness1: np.ndarray
    witness2: np.ndarray
    normal: np.ndarray
    joint1: np.ndarray
    joint2: np.ndarray
    pair_index: np.ndarray

    def select(self, mask_or_idx: np.ndarray) -> Distances:
        """The pairs selected by a boolean mask or index array."""
        return Distances(*(np.asarray(a)[mask_or_idx] for a in (self.phi, self.witness1, self.witness2,
                                                                  self.normal, self.joint1, self.joint2,
                                                                  self.pair_index)))

    def jacobians(self, model: pin.Model, data: pin.Data) -> np.ndarray:
        """d phi / d dq (K, nv) = n^T (J_w2 - J_w1); needs ``computeJointJacobians`` on ``data``."""
        K = len(self.phi)
        if K == 0:
            return np.zeros((0, model.nv))
        J = world_point_jacobians(model, data, np.concatenate([self.joint1, self.joint2]),
                                  np.concatenate([self.witness1, self.witness2]))
        dJ = J[K:] - J[:K]
        return np.einsum("ki,kin->kn", self.normal, dJ)


@dataclass
class CollisionChecker:
    """Distance queries between convex robot geometry and the floor, and between robot links.

    Build with :meth:`build`.  Holds its own ``GeometryModel`` and ``GeometryData`` (a workspace,
    like ``pin.Data``): use one checker per thread.

    Attributes:
        geom_model: hulls + floor half-space, with every candidate pair registered.
        geom_data: the matching workspace.
        floor_pairs: (F,) indices into ``geom_model.collisionPairs`` of the robot-floor pairs.
        self_pairs: (S,) indices of the robot-robot pairs.
        z_floor: floor height, metres.
    """

    geom_model: pin.GeometryModel
    geom_data: pin.GeometryData = field(repr=False)
    floor_pairs: np.ndarray
    self_pairs: np.ndarray
    z_floor: float
    _obj1: np.ndarray = field(repr=False, default=None)
    _obj2: np.ndarray = field(repr=False, default=None)
    _joint: np.ndarray = field(repr=False, default=None)
    _centre: np.ndarray = field(repr=False, default=None)
    _radius: np.ndarray = field(repr=False, default=None)

    @classmethod
    def build(cls, model: pin.Model, collision_model: pin.GeometryModel, z_floor: float = 0.0,
              floor: bool = True, self_collision: bool = True, q_ref: np.ndarray | None = None,
              min_clearance: float = 0.0, convex: bool = True,
              tolerance: float = 1e-8) -> CollisionChecker:
        """Hulls of ``collision_model`` (``convex``), a floor at ``z_floor`` and the candidate pairs.

        ``q_ref`` (default: none) drops self pairs that are closer than ``min_clearance`` there.
        ``tolerance`` is coal's GJK/EPA tolerance (metres); the default 1e-6 leaves ~1e-6 m of
        noise in phi, which hides the first-order change of small steps.
        """
        if not np.isfinite(z_floor):
            raise InputError(f"CollisionChecker: z_floor must be finite, got {z_floor}")
        gm = convex_hull_geometry(collision_model) if convex else collision_model.clone()
        n_robot = len(gm.geometryObjects)
        if n_robot == 0:
            raise InputError("CollisionChecker: the collision model has no geometry")
        pairs: list[tuple[int, int]] = []
        floor_idx, self_idx = [], []
        if self_collision:
            for p in self_collision_pairs(model, gm, q_ref, min_clearance):
                self_idx.append(len(pairs))
                pairs.append(p)
        if floor:
            fid = gm.addGeometryObject(pin.GeometryObject(FLOOR_NAME, 0, 0, pin.SE3.Identity(),
                                                          coal.Halfspace(UP.copy(), float(z_floor))))
            for i in range(n_robot):
                floor_idx.append(len(pairs))
                pairs.append((i, fid))
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        joint = np.array([o.parentJoint for o in gm.geometryObjects], dtype=np.int64)
        centre, radius = np.zeros((len(joint), 3)), np.zeros(len(joint))
        for k, o in enumerate(gm.geometryObjects):
            if o.name == FLOOR_NAME:
                continue
            o.geometry.computeLocalAABB()
            centre[k], radius[k] = o.geometry.aabb_center, o.geometry.aabb_radius
        obj1 = np.array([p[0] for p in pairs], dtype=np.int64)
        obj2 = np.array([p[1] for p in pairs], dtype=np.int64)
        gd = gm.createData()
        for req in gd.distanceRequests:
            req.gjk_tolerance = tolerance
            req.epa_tolerance = tolerance
        return cls(gm, gd, np.array(floor_idx, dtype=np.int64), np.array(self_idx, dtype=np.int64),
                   float(z_floor), obj1, obj2, joint, centre, radius)

    def names(self, pair_index: int) -> tuple[str, str]:
        """Geometry names of pair ``pair_index``."""
        objs = self.geom_model.geometryObjects
        return objs[int(self._obj1[pair_index])].name, objs[int(self._obj2[pair_index])].name

    def distances(self, model: pin.Model, data: pin.Data, q: np.ndarray | None = None,
                  threshold: float = np.inf, which: str = "all") -> Distances:
        """Signed distances of the registered pairs that may lie within ``threshold`` metres.

        A bounding-sphere broad phase (local AABB centre and radius of each geometry) skips pairs
        that are surely farther than ``threshold``; the others are queried one by one with
        ``pin.computeDistance``; only pairs with ``phi < threshold`` are returned.  ``which`` is
        ``"all"``, ``"floor"`` or ``"self"``.  With ``q`` runs forward kinematics first; without,
        trusts ``data.oMi`` (e.g. after ``computeJointJacobians``).
        """
        if which not in ("all", "floor", "self"):
            raise InputError(f"CollisionChecker.distances: which must be 'all', 'floor' or 'self', got {which!r}")
        if q is not None:
            pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, self.geom_model, self.geom_data)
        oMg = self.geom_data.oMg
        centres = np.stack([oMg[i].act(self._centre[i]) for i in range(len(self._centre))])
        cand = []
        if which in ("all", "floor") and len(self.floor_pairs):
            i = self._obj1[self.floor_pairs]
            near = centres[i, 2] - self._radius[i] < self.z_floor + threshold
            cand.append(self.floor_pairs[near])
        if which in ("all", "self") and len(self.self_pairs):
            i, j = self._obj1[self.self_pairs], self._obj2[self.self_pairs]
            gap = np.linalg.norm(centres[i] - centres[j], axis=1) - self._radius[i] - self._radius[j]
            cand.append(self.self_pairs[gap < threshold])
        idx = np.sort(np.concatenate(cand)) if cand else np.zeros(0, dtype=np.int64)
        results = [pin.computeDistance(self.geom_model, self.geom_data, p) for p in idx.tolist()]
        phi = np.array([r.min_distance for r in results], dtype=float)
        keep = np.flatnonzero(phi < threshold)  # read witness points only where they will be used
        idx, phi = idx[keep], phi[keep]
        K = len(idx)
        w1, w2, n = np.empty((K, 3)), np.empty((K, 3)), np.empty((K, 3))
        for k, src in enumerate(keep.tolist()):
            r = results[src]
            w1[k] = r.getNearestPoint1()
            w2[k] = r.getNearestPoint2()
            n[k] = r.normal
        return Distances(phi, w1, w2, n, self._joint[self._obj1[idx]], self._joint[self._obj2[idx]], idx)


class CollisionSetDistances:
    """The :meth:`CollisionChecker.distances` interface over a robot's own collision set.

    Adapts :class:`umr_pin.robot.collision.CollisionSet` (hulls / primitives / skeleton capsules
    chosen per link by the robot module, its exclusions and reference-pose filter) so the constraint
    blocks can use it instead of a :class:`CollisionChecker` built from a bare ``GeometryModel``.
    Floor pairs are reported as (object, floor) with the floor witness the object's lowest point
    projected onto ``z = z_floor``, normal (0, 0, -1) and joint 0; ``pair_index`` is the object
    index for floor pairs and ``n_objects + pair row`` for self pairs.

    Args:
        collision_set: a ``CollisionSet`` (anything with ``floor_distances(q, floor_z)``,
            ``self_distances(q, threshold)``, ``pairs`` and ``n_objects``).
        z_floor: floor height, metres.
    """

    def __init__(self, collision_set, z_floor: float = 0.0) -> None:
        self.collision_set = collision_set
        self.z_floor = float(z_floor)
        self._pair_row = {(int(a), int(b)): k for k, (a, b) in enumerate(np.asarray(collision_set.pairs))}

    def distances(self, model: pin.Model, data: pin.Data, q: np.ndarray | None = None,
                  threshold: float = np.inf, which: str = "all") -> Distances:
        """Signed distances below ``threshold`` at ``q`` (required: the set keeps its own workspace)."""
        if q is None:
            raise InputError("CollisionSetDistances.distances: q is required")
        if which not in ("all", "floor", "self"):
            raise InputError(f"CollisionSetDistances.distances: which must be 'all', 'floor' or 'self', got {which!r}")
        cs = self.collision_set
        parts = []
        cs.update(q)
        if which in ("all", "floor"):
            f = cs.floor_distances(q, floor_z=self.z_floor, update=False)
            keep = np.flatnonzero(f.phi < threshold)
            w1 = np.asarray(f.points)[keep]
            w2 = w1.copy()
            w2[:, 2] = self.z_floor
            n = np.tile(-UP, (len(keep), 1))
            parts.append((f.phi[keep], w1, w2, n, np.asarray(f.joint_ids)[keep], np.zeros(len(keep), np.int64), keep))
        if which in ("all", "self"):
            sd = cs.self_distances(q, threshold=threshold if np.isfinite(threshold) else 1e9, update=False)
            keep = np.flatnonzero(sd.phi < threshold)
            rows = np.array([self._pair_row[(int(a), int(b))] for a, b in sd.pairs[keep]], dtype=np.int64)
            parts.append((sd.phi[keep], sd.pa[keep], sd.pb[keep], sd.normal[keep], sd.joint_ids[keep, 0],
                          sd.joint_ids[keep, 1], cs.n_objects + rows))
        if not parts:
            return Distances(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                             np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
        cols = [np.concatenate([p[i] for p in parts]) for i in range(7)]
        return Distances(*cols)
