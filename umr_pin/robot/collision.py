"""Convex collision geometry of a robot, for fast floor and self distance queries (coal via Pinocchio).

Objects
    One coal object per collision geometry object of each link, chosen by
    :func:`umr_pin.robot.surface.link_geometry` in the order collision -> visual -> skeleton:

    * meshes (collision BVH meshes, or visual meshes for links without collision geometry, e.g.
      ``human.urdf``) become their **convex hull** (``BVHModel.buildConvexHull(False, "Qt")``),
      expressed in the joint frame;
    * primitives (sphere, capsule, cylinder, box) and coal ``Convex`` shapes are kept as they are;
    * skeleton-fallback links (``simple_humanoid``) get coal capsules along their bones.

    The hull of a mesh contains the mesh, so a hull distance is a lower bound of the mesh distance
    (the floor distance is exact: the lowest point of a mesh is a hull vertex).  The error on G1 is
    measured in ``scripts/bench_robot.py``.

Pairs checked for self-collision (SRDF-style "disable collisions")
    all pairs of objects on different joints, except

    * *adjacent* links: a joint and its nearest ancestor that carries geometry (parent-child in the
      kinematic tree, skipping geometry-less intermediate joints such as stacked hip joints); two
      objects on the same joint (URDF links sharing a joint through fixed joints) are never paired;
    * the link pairs of ``spec.collision_exclude`` (``[self_collision] exclude`` in the registry);
    * pairs already in contact or overlapping (signed distance <= 0) at the reference pose
      (``robot.tpose``): the "never collide"/"default" pairs of an SRDF generator.

Distances are signed (coal GJK/EPA): positive separation, negative penetration depth.  The normal
of a pair points from object a to object b.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin
import trimesh

from umr_pin.errors import ConfigError
from umr_pin.robot.kinematics import joint_placements
from umr_pin.robot.surface import LinkPart

log = logging.getLogger(__name__)

#: Default bounding-sphere gap (m) under which a self pair is evaluated.
SELF_THRESHOLD = 0.1
#: Pairs closer than this (m) at the reference pose are treated as "never collide".
REFERENCE_CONTACT_MARGIN = 0.0


class FloorDistances(NamedTuple):
    """Signed distances of every collision object to the floor plane ``z = floor_z``.

    Attributes:
        phi: (n,) metres, positive above the floor, negative when the object goes through it.
        points: (n, 3) world witness point on each object (its lowest point).
        joint_ids: (n,) Pinocchio joint id of each object.
    """

    phi: np.ndarray
    points: np.ndarray
    joint_ids: np.ndarray


class SelfDistances(NamedTuple):
    """Signed distances of the self pairs closer than the threshold.

    Attributes:
        pairs: (m, 2) object indices (a, b) into :attr:`CollisionSet.objects`.
        rows: (m,) their rows in :attr:`CollisionSet.pairs`.
        phi: (m,) metres, negative when the pair overlaps (penetration depth).
        pa, pb: (m, 3) world witness points on a and on b.
        normal: (m, 3) unit vector from a to b (``pb - pa = phi * normal`` when separated).
        joint_ids: (m, 2) Pinocchio joint ids of a and b.
    """

    pairs: np.ndarray
    rows: np.ndarray
    phi: np.ndarray
    pa: np.ndarray
    pb: np.ndarray
    normal: np.ndarray
    joint_ids: np.ndarray


@dataclass(frozen=True)
class CollisionObject:
    """One convex object fixed to a joint.

    Attributes:
        name: unique name (source geometry name, or ``<link>_bone<k>``).
        joint_id: Pinocchio joint id.
        link_name: the URDF link it belongs to.
        kind: ``"hull"``, ``"primitive"`` or ``"skeleton"``.
        source: ``"collision"``, ``"visual"`` or ``"skeleton"``.
        center, radius: bounding sphere in the joint frame (m).
    """

    name: str
    joint_id: int
    link_name: str
    kind: str
    source: str
    center: np.ndarray
    radius: float


def _hull(vertices: np.ndarray) -> coal.ConvexBase:
    """Convex hull (qhull "Qt") of mesh vertices (n, 3) through a coal BVH model.

    Duplicate vertices (STL files repeat each one about 6 times) are removed first: same hull,
    2.3 s -> 0.9 s for G1's 26 meshes.
    """
    vertices = np.asarray(vertices, dtype=float)
    vertices = vertices[trimesh.grouping.unique_rows(vertices)[0]]
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(0, len(vertices))
    bvh.addVertices(np.asarray(vertices, dtype=float))
    bvh.endModel()
    bvh.buildConvexHull(False, "Qt")
    return bvh.convex


def _shape_of(part: LinkPart, robot) -> tuple[object, pin.SE3, str]:
    """(coal shape, placement in the joint frame, kind) for one link part."""
    if part.source == "skeleton":
        a, b, r = part.segment
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length < 1e-9:
            return coal.Sphere(r), pin.SE3(np.eye(3), a), "skeleton"
        z = axis / length
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        return coal.Capsule(r, 0.5 * length), pin.SE3(R, 0.5 * (a + b)), "skeleton"
    gm = robot.collision_model if part.source == "collision" else robot.visual_model
    g = gm.geometryObjects[part.geometry_index]
    shape = g.geometry
    if isinstance(shape, coal.ShapeBase):  # primitives and coal Convex shapes stay as they are
        return shape.clone(), pin.SE3(g.placement), "primitive"
    return _hull(np.asarray(part.mesh.vertices)), pin.SE3.Identity(), "hull"


def _config_exclusions(robot) -> set[frozenset]:
    """Joint-id pairs of ``spec.collision_exclude`` (ConfigError naming an unknown link)."""
    model = robot.model
    out = set()
    for la, lb in robot.spec.collision_exclude:
        ids = []
        for name in (la, lb):
            if not model.existFrame(name):
                raise ConfigError(f"{robot.spec.config_path or robot.spec.description}: self_collision.exclude "
                                  f"names '{name}', which is not a link of the model")
            ids.append(int(model.frames[model.getFrameId(name)].parentJoint))
        out.add(frozenset(ids))
    return out


class CollisionSet:
    """Convex objects of a robot and the floor, with floor and self signed-distance queries.

    Args:
        robot: a :class:`~umr_pin.robot.model.RobotModel`.
        q_reference: (nq,) pose whose contacts define the "never collide" pairs (default ``robot.tpose``).

    Attributes:
        objects: list of :class:`CollisionObject` (index = object id).
        pairs: (m, 2) object pairs checked for self-collision.
        excluded: ``{(a, b): reason}`` for every pair not checked (``"adjacent"``, ``"config"``,
            ``"reference contact"``); same-joint pairs are not listed.
    """

    def __init__(self, robot, q_reference: np.ndarray | None = None):
        self.robot = robot
        model = robot.model
        self._config_exclusions = _config_exclusions(robot)
        geo = robot.link_geometry
        parts = geo.parts(("collision", "visual"))
        self.geometry_model = pin.GeometryModel()
        self.objects: list[CollisionObject] = []
        for jid in sorted(parts):
            for k, part in enumerate(parts[jid]):
                shape, placement, kind = _shape_of(part, robot)
                if part.source == "skeleton":
                    name = f"{part.link_name}_bone{k}"
                else:
                    gm = robot.collision_model if part.source == "collision" else robot.visual_model
                    name = f"{part.source}:{gm.geometryObjects[part.geometry_index].name}"
                shape.computeLocalAABB()
                center = placement.act(np.asarray(shape.aabb_center, dtype=float))
                frame = model.getFrameId(part.link_name) if model.existFrame(part.link_name) else 0
                go = pin.GeometryObject(name, jid, frame, placement, shape)
                self.geometry_model.addGeometryObject(go)
                self.objects.append(CollisionObject(name, jid, part.link_name, kind, part.source, center,
                                                    float(shape.aabb_radius)))
        n = len(self.objects)
        self.n_objects = n
        self.joint_ids = np.array([o.joint_id for o in self.objects], dtype=np.int64)
        self._centers = np.array([o.center for o in self.objects]).reshape(n, 3)
        self._radii = np.array([o.radius for o in self.objects])
        # floor: the half-space z <= 0 fixed to the universe; distances for other heights are shifted
        floor = pin.GeometryObject("floor", 0, 0, pin.SE3.Identity(), coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0))
        self._floor = self.geometry_model.addGeometryObject(floor)
        for i in range(n):
            self.geometry_model.addCollisionPair(pin.CollisionPair(i, self._floor))
        self.excluded: dict[tuple[int, int], str] = {}
        candidates = self._candidate_pairs(parts)
        self._pair_offset = n
        for a, b in candidates:
            self.geometry_model.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        self._pin_data = model.createData()
        self._new_geometry_data()
        keep = self._reference_filter(candidates, robot.tpose if q_reference is None else q_reference)
        self.pairs = candidates[keep].reshape(-1, 2)
        self._pair_a, self._pair_b = self.pairs[:, 0].copy(), self.pairs[:, 1].copy()
        self._pair_r = self._radii[self._pair_a] + self._radii[self._pair_b]
        self._pair_index = self._pair_offset + np.flatnonzero(keep)
        self.reset()
        log.info("%s collision set: %d objects (%d hulls), %d self pairs checked, %d excluded",
                 robot.id, n, sum(o.kind == "hull" for o in self.objects), len(self.pairs), len(self.excluded))

    # ------------------------------------------------------------------------------------------ pairs
    def _candidate_pairs(self, parts) -> np.ndarray:
        model = self.robot.model
        with_geometry = set(parts)

        def geometric_parent(j: int) -> int:
            p = int(model.parents[j])
            while p > 0 and p not in with_geometry:
                p = int(model.parents[p])
            return p

        adjacent = {frozenset((j, geometric_parent(j))) for j in with_geometry}
        config = self._config_exclusions
        out = []
        for a in range(self.n_objects):
            for b in range(a + 1, self.n_objects):
                ja, jb = self.joint_ids[a], self.joint_ids[b]
                if ja == jb:
                    continue
                key = frozenset((int(ja), int(jb)))
                if key in adjacent:
                    self.excluded[(a, b)] = "adjacent"
                elif key in config:
                    self.excluded[(a, b)] = "config"
                else:
                    out.append((a, b))
        return np.array(out, dtype=np.int64).reshape(-1, 2)

    def _reference_filter(self, candidates: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Mask of candidate pairs kept: those separated by more than the margin at ``q``."""
        self.update(q)
        keep = np.ones(len(candidates), dtype=bool)
        for k, (a, b) in enumerate(candidates):
            d = pin.computeDistance(self.geometry_model, self.geometry_data, self._pair_offset + k).min_distance
            if d <= REFERENCE_CONTACT_MARGIN:
                keep[k] = False
                self.excluded[(int(a), int(b))] = "reference contact"
        return keep

    # ---------------------------------------------------------------------------------------- queries
    def reset(self) -> None:
        """Forget every earlier query: the state of a set just built.

        coal warm-starts each pair's support-point search from that pair's previous query, so a
        distance depends on the queries before it: at the same pose, a set that had answered 30
        other poses gave distances up to 6e-7 m and witness points up to 1 cm (on flat faces) off
        a new set's.  :class:`~umr_pin.retarget.retargeter.Retargeter` resets its set at the start of
        every clip, so that a clip's result does not depend on the clips solved before it (a
        batch worker reuses one set per robot).  Costs a new ``pin.GeometryData``.
        """
        self._new_geometry_data()
        # self pairs are evaluated in C++ by pin.computeDistances over the active pairs only; the
        # active set follows the bounding-sphere filter and is toggled incrementally between calls
        self.geometry_data.deactivateAllCollisionPairs()
        self._active = np.zeros(len(self.pairs), dtype=bool)
        # per pair: its last computed distance and both objects' world placements then (the
        # distance bound of self_distances); -inf = never computed
        m = len(self.pairs)
        self._last_phi = np.full(m, -np.inf)
        self._last_R = np.tile(np.eye(3), (m, 2, 1, 1))
        self._last_c = np.zeros((m, 2, 3))

    def _new_geometry_data(self) -> None:
        """A new ``pin.GeometryData`` (coal's per-pair state with it), signed distances on, no
        placement update on record."""
        self.geometry_data = pin.GeometryData(self.geometry_model)
        for req in self.geometry_data.distanceRequests:
            req.enable_signed_distance = True
        self._q: np.ndarray | None = None  # the configuration of the last placement update
        self._spheres: np.ndarray | None = None  # world sphere centres of the last placement update
        self._rotations: np.ndarray | None = None  # and the objects' joint rotations (n, 3, 3)
        # references into geometry_data.distanceResults (they follow every recomputation); indexing
        # the std::vector from Python costs more than the distance itself
        self._results = list(self.geometry_data.distanceResults)

    def update(self, q: np.ndarray) -> None:
        """Place every object at configuration ``q`` (nq,) (forward kinematics included); a no-op
        when the last update had the same ``q`` (a linearisation's floor and self rows both ask)."""
        q = np.asarray(q, dtype=float)
        if self._q is not None and np.array_equal(q, self._q):
            return
        pin.updateGeometryPlacements(self.robot.model, self._pin_data, self.geometry_model, self.geometry_data, q)
        self._q = q.copy()
        self._spheres = None

    def world_spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding spheres (centres (n, 3) world, radii (n,)) at the placements of the last :meth:`update`
        (computed once per update: the floor and the self broad phases both read them)."""
        if self._spheres is None:
            R, o = joint_placements(self._pin_data, self.joint_ids)
            self._rotations = R
            self._spheres = np.einsum("nij,nj->ni", R, self._centers) + o
            self._spheres.flags.writeable = False
        return self._spheres, self._radii

    def floor_candidates(self, floor_z: float = 0.0, threshold: float = np.inf) -> np.ndarray:
        """Objects whose bounding sphere reaches below ``floor_z + threshold`` (a broad phase; the
        placements of the last :meth:`update`)."""
        c, r = self.world_spheres()
        return np.flatnonzero(c[:, 2] - r < floor_z + threshold)

    def floor_distances(self, q: np.ndarray, floor_z: float = 0.0, update: bool = True,
                        objects: np.ndarray | None = None) -> FloorDistances:
        """Signed distance of every object (or of ``objects``) to the horizontal floor ``z = floor_z`` at ``q``.

        ``phi_k = min_{x in object k} x_z - floor_z`` (coal against a half-space), witness = the
        object's lowest point.  Pass ``update=False`` after :meth:`update` with the same ``q``.
        """
        if update:
            self.update(q)
        gm, gd, results = self.geometry_model, self.geometry_data, self._results
        ids = np.arange(self.n_objects) if objects is None else np.asarray(objects, dtype=np.int64)
        phi = np.empty(len(ids))
        pts = np.empty((len(ids), 3))
        for i, k in enumerate(ids.tolist()):
            pin.computeDistance(gm, gd, k)
            res = results[k]
            phi[i] = res.min_distance
            pts[i] = res.getNearestPoint1()
        return FloorDistances(phi - floor_z, pts, self.joint_ids[ids])

    def self_distances(self, q: np.ndarray, threshold: float = SELF_THRESHOLD, update: bool = True) -> SelfDistances:
        """Signed distances at ``q`` of the checked pairs closer than ``threshold`` (m).

        A pair is computed (coal GJK / EPA) unless a lower bound of its distance reaches ``threshold``:
        the bounding-sphere gap ``|c_a - c_b| - r_a - r_b``, or, from its last computed distance
        ``phi_0`` (at any earlier query of this set),

            phi >= phi_0 - delta_a - delta_b,    delta_k = |c_k - c_k,0| + r_k theta_k,

        where ``delta_k`` bounds how far any point of object k moved since then (sphere centre c_k,
        radius r_k, rotation angle theta_k of R_k,0^T R_k).  On the G1 demo the spheres let ~108
        pairs through at 0.1 m, ~49 are closer; the bound skips ~21 of the others per query (84-87
        computed); at 0.05 m (the retargeter's default) 43 are computed and 13 are closer.  Witness
        points are read for the closer pairs only.
        """
        if update:
            self.update(q)
        c, r = self.world_spheres()
        d = c[self._pair_a] - c[self._pair_b]
        want = np.sqrt(np.einsum("ij,ij->i", d, d)) - self._pair_r < threshold  # the sphere gap
        cand = np.flatnonzero(want & (self._last_phi >= threshold))
        if len(cand):  # the bound from the last computed distance, for pairs that were far then
            R = self._rotations
            ab = self.pairs[cand]
            trace = np.einsum("pkij,pkij->pk", self._last_R[cand], R[ab])
            theta = np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))
            delta = np.linalg.norm(c[ab] - self._last_c[cand], axis=2) + r[ab] * theta
            want[cand[self._last_phi[cand] - delta.sum(axis=1) >= threshold]] = False
        gm, gd = self.geometry_model, self.geometry_data
        for k in np.flatnonzero(want != self._active):
            if want[k]:
                gd.activateCollisionPair(int(self._pair_index[k]))
            else:
                gd.deactivateCollisionPair(int(self._pair_index[k]))
        self._active = want
        sel = np.flatnonzero(want)
        pin.computeDistances(gm, gd)
        results = self._results
        index = self._pair_index[sel].tolist()
        phi = np.array([results[k].min_distance for k in index], dtype=float).reshape(-1)
        ab = self.pairs[sel]
        self._last_phi[sel] = phi
        self._last_R[sel] = self._rotations[ab]
        self._last_c[sel] = c[ab]
        # witness points of the pairs closer than the threshold only (about half of those computed)
        close = np.flatnonzero(phi < threshold)
        m = len(close)
        pa = np.empty((m, 3))
        pb = np.empty((m, 3))
        nrm = np.empty((m, 3))
        for i, k in enumerate(close.tolist()):
            res = results[index[k]]
            pa[i] = res.getNearestPoint1()
            pb[i] = res.getNearestPoint2()
        phi, rows = phi[close], sel[close]
        # coal: pb - pa = phi * normal (normal from a to b); read the normal only where phi ~ 0
        touching = np.abs(phi) < 1e-9
        nrm[~touching] = (pb[~touching] - pa[~touching]) / phi[~touching, None]
        for i in np.flatnonzero(touching):
            nrm[i] = results[int(self._pair_index[rows[i]])].normal
        pairs = self.pairs[rows]
        return SelfDistances(pairs, rows, phi, pa, pb, nrm, self.joint_ids[pairs].reshape(-1, 2))

    def __repr__(self) -> str:
        return f"CollisionSet({self.robot.id!r}, objects={self.n_objects}, pairs={len(self.pairs)})"


__all__ = ["CollisionObject", "CollisionSet", "FloorDistances", "SelfDistances"]
