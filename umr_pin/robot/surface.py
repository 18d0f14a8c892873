"""The robot's exterior surface: which geometry stands for each link, and N points sampled on it.

Geometry per link
    A *link* here is everything rigidly attached to one Pinocchio joint (URDF links joined by fixed
    joints are merged by Pinocchio).  Each link takes the first usable source of:

    1. ``visual``: its visual meshes (or tessellated primitives) from ``robot.visual_model``;
    2. ``collision``: its collision geometry from ``robot.collision_model``;
    3. ``skeleton``: capsules from the joint origin to each child joint / frame origin (a sphere
       for a leaf), radius ``SKELETON_RADIUS_RATIO`` x skeleton height -- only when the robot as a
       whole is geometry-poor (fewer than half of its bone links have usable geometry, e.g.
       ``simple_humanoid``); otherwise a link without geometry is simply not part of the surface.

    A geometry object is unusable when its area is below ``MIN_LINK_AREA`` or its bounding-box
    diagonal exceeds ``MAX_PART_SIZE_RATIO`` x the skeleton height (the z extent of the joint origins
    at the T-pose): no real link is that large (at most 0.52 on the ten registry robots), while
    ``simple_humanoid``'s 1-m test capsule and box on a 1.2-m skeleton are 3.5 and 1.5.

Surface at the sampling pose ``q`` (default ``robot.tpose``)
    All link meshes are posed, faces with area <= 1e-12 m^2 are dropped and the hidden ones are
    removed by the 26-view first-hit test of :mod:`umr_pin.robot.exterior`, which also orients every
    face outward.  What remains is the exterior mesh (world frame at ``q``, one joint id per face).

Sampling
    ``n_points x oversample`` candidates area-weighted on the exterior faces, then farthest-point
    sampling down to ``n_points`` (:mod:`umr_pin.sampling`).  The reference draws
    ``N x 8 x 12`` candidates on *all* faces and discards the hidden ones (about 40 per point
    survive on G1 / Talos); drawing ``N x 32`` on the exterior faces directly gives the same
    distribution and the same coverage (``scripts/bench_robot.py coverage``, N = 4096: largest
    gap to the nearest point G1 15.9 mm vs 16.6 mm with 96 per point, Talos 26.9 vs 24.1 mm; with
    8 per point it is 27.9 and 63.4 mm).

Normals
    Vertices are merged per link; the normal of a point with barycentric weights ``b`` on face ``f``
    is ``normalize(sum_k b_k m_k)`` with the corner normals
    ``m_k = normalize(sum_{g ∋ v_k, n_g . n_f > cos(CREASE_ANGLE)} A_g n_g)`` (area-weighted over the
    exterior faces around the corner, not across creases).  On a flat or sharp-edged face this is
    the flat normal ``n_f``.

Binding
    A point on link ``j`` is stored in the joint frame: ``l = R_j^T (p - o_j)``, ``m = R_j^T n``, so
    ``p(q) = R_j(q) l + o_j(q)`` and ``n(q) = R_j(q) m`` (see :mod:`umr_pin.robot.kinematics`).
"""

from __future__ import annotations

import logging
import time
import weakref
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import trimesh

from umr_pin.sampling import (
    MIN_FACE_AREA,
    farthest_point_sampling,
    sample_surface,
)
from umr_pin.errors import InputError
from umr_pin.robot.exterior import exterior_faces
from umr_pin.robot.meshes import geometry_mesh

log = logging.getLogger(__name__)

#: Default number of surface points (reference value).
N_POINTS = 4096
#: Candidates per final point, drawn on the exterior faces only (see module docstring).
OVERSAMPLE = 32
#: Faces meeting at a vertex at more than this angle (degrees) are not smoothed together.
CREASE_ANGLE_DEG = 30.0
#: Skeleton-fallback capsule radius as a fraction of the skeleton height (z extent of the joints).
SKELETON_RADIUS_RATIO = 0.035
#: A geometry object with less area than this (m^2) is unusable.
MIN_LINK_AREA = 1e-8
#: A geometry object larger (bounding-box diagonal) than this x the skeleton height is degenerate.
MAX_PART_SIZE_RATIO = 1.0
#: Fraction of bone links that must have usable geometry for the robot not to be "geometry-poor".
MIN_GEOMETRY_COVERAGE = 0.5
#: Vertices of one link closer than this (m) are merged for the normal computation.
MERGE_TOLERANCE = 1e-7

SOURCES = ("visual", "collision", "skeleton")


# ------------------------------------------------------------------------------------ link geometry
@dataclass(frozen=True)
class LinkPart:
    """One triangle mesh standing for (part of) a link, in the frame of its joint.

    Attributes:
        joint_id: Pinocchio joint id.
        link_name: URDF link (Pinocchio BODY frame) the part belongs to.
        source: ``"visual"``, ``"collision"`` or ``"skeleton"``.
        geometry_index: index of the object in ``robot.visual_model`` / ``collision_model``, -1 for skeleton.
        mesh: the triangles, metres, joint frame.
        segment: for skeleton capsules ``(a (3,), b (3,), radius)`` in the joint frame, else None.
    """

    joint_id: int
    link_name: str
    source: str
    geometry_index: int
    mesh: trimesh.Trimesh
    segment: tuple[np.ndarray, np.ndarray, float] | None = None


@dataclass(frozen=True)
class LinkGeometry:
    """The geometry sources of every link of a robot (see the module docstring for the rules).

    Attributes:
        usable: ``{"visual": {joint_id: [LinkPart]}, "collision": {...}}`` of usable geometry objects.
        skeleton: ``{joint_id: [LinkPart]}`` capsules for the links that need the skeleton fallback.
        geometry_poor: True when the robot has usable geometry on fewer than half its bone links.
        radius: skeleton capsule radius (m).
        body_names: ``{joint_id: main link name}``.
    """

    usable: dict[str, dict[int, list[LinkPart]]]
    skeleton: dict[int, list[LinkPart]]
    geometry_poor: bool
    radius: float
    body_names: dict[int, str]

    def parts(self, order: tuple[str, ...] = ("visual", "collision")) -> dict[int, list[LinkPart]]:
        """Per joint, the parts of the first source in ``order`` that has some, else the skeleton."""
        out: dict[int, list[LinkPart]] = {}
        for jid in self.body_names:
            for src in order:
                if self.usable[src].get(jid):
                    out[jid] = self.usable[src][jid]
                    break
            else:
                if jid in self.skeleton:
                    out[jid] = self.skeleton[jid]
        return out


def _body_names(model: pin.Model) -> dict[int, str]:
    """Joint id -> name of the first BODY frame attached to it (its URDF link)."""
    names: dict[int, str] = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint not in names and f.parentJoint > 0:
            names[int(f.parentJoint)] = f.name
    for jid in range(1, model.njoints):
        names.setdefault(jid, model.names[jid])
    return names


def _child_points(model: pin.Model) -> dict[int, list[np.ndarray]]:
    """Joint id -> origins (joint frame) of its child joints and of the frames fixed to it."""
    kids: dict[int, list[np.ndarray]] = {j: [] for j in range(1, model.njoints)}
    for j in range(2, model.njoints):
        kids[int(model.parents[j])].append(np.array(model.jointPlacements[j].translation))
    for f in model.frames:
        if f.type in (pin.FrameType.FIXED_JOINT, pin.FrameType.BODY, pin.FrameType.OP_FRAME) and f.parentJoint > 0:
            kids[int(f.parentJoint)].append(np.array(f.placement.translation))
    return kids


def _capsule(a: np.ndarray, b: np.ndarray, radius: float) -> trimesh.Trimesh:
    """Capsule mesh around segment a-b (a sphere when a == b), the reference tessellation.

    Long side faces are subdivided to edges <= radius: visibility is decided per face (at its
    centre), so a face running from one bone into its neighbour's capsule must be split.
    """
    axis = b - a
    length = float(np.linalg.norm(axis))
    if length < 1e-9:
        mesh = trimesh.creation.uv_sphere(radius=radius, count=[12, 24])
        mesh.apply_translation(a)
        return mesh
    T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
    T[:3, 3] = 0.5 * (a + b)
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[24, 16], transform=T)
    v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=radius)
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


def link_geometry(robot) -> LinkGeometry:
    """Decide, per link, which geometry represents it (visual, collision, skeleton); see module docstring.

    The skeleton height (which sets the capsule radius and the "degenerate part" size) is measured at
    ``robot.neutral()``, so the answer is a property of the robot, not of a pose: the surface, the
    collision set and ``RobotModel.geometry_vertices`` all see the same geometry.  Use the cached
    ``RobotModel.link_geometry`` rather than calling this directly.

    Args:
        robot: a :class:`~umr_pin.robot.model.RobotModel`.
    """
    model = robot.model
    data = robot.forward(robot.neutral(), model.createData())
    joints = np.array([data.oMi[j].translation for j in range(1, model.njoints)])
    height = max(float(np.ptp(joints[:, 2])), 1e-3)
    radius = SKELETON_RADIUS_RATIO * height
    names = _body_names(model)

    usable: dict[str, dict[int, list[LinkPart]]] = {}
    for src, gm in (("visual", robot.visual_model), ("collision", robot.collision_model)):
        usable[src] = {}
        for gi, g in enumerate(gm.geometryObjects):
            mesh = geometry_mesh(g)
            if mesh is None or g.parentJoint == 0:
                continue
            area = float(mesh.area)
            diag = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
            if area < MIN_LINK_AREA or diag > MAX_PART_SIZE_RATIO * height:
                log.info("%s: %s geometry '%s' is degenerate (area %.3g m^2, size %.2f m on a %.2f m skeleton); "
                         "not used", robot.id, src, g.name, area, diag, height)
                continue
            link = model.frames[g.parentFrame].name if 0 <= g.parentFrame < len(model.frames) else names[g.parentJoint]
            usable[src].setdefault(int(g.parentJoint), []).append(
                LinkPart(int(g.parentJoint), link, src, gi, mesh))

    kids = _child_points(model)
    bones = {j: [c for c in cs if np.linalg.norm(c) > radius] for j, cs in kids.items()}
    bone_links = [j for j, cs in bones.items() if cs]
    covered = [j for j in bone_links if usable["visual"].get(j) or usable["collision"].get(j)]
    poor = len(covered) < MIN_GEOMETRY_COVERAGE * max(len(bone_links), 1)
    skeleton: dict[int, list[LinkPart]] = {}
    if poor:
        for j in range(1, model.njoints):
            if usable["visual"].get(j) or usable["collision"].get(j):
                continue
            ends = bones[j] or [np.zeros(3)]
            skeleton[j] = [LinkPart(j, names[j], "skeleton", -1, _capsule(np.zeros(3), e, radius),
                                    (np.zeros(3), np.asarray(e, dtype=float), radius)) for e in ends]
        log.info("%s: geometry on %d of %d bone links only; skeleton capsules (radius %.3f m) for %d links",
                 robot.id, len(covered), len(bone_links), radius, len(skeleton))
    return LinkGeometry(usable=usable, skeleton=skeleton, geometry_poor=poor, radius=radius, body_names=names)


# ------------------------------------------------------------------------------------------ surface
@dataclass(frozen=True)
class RobotSurface:
    """N points on the robot's exterior surface, bound to links, and the exterior mesh.

    Attributes:
        robot_id: the robot's id.
        q: (nq,) the sampling configuration.
        seed: the sampling seed.
        joint_ids: (N,) int, Pinocchio joint id of each point's link.
        link_names: (N,) str, URDF link of each point.
        local_points: (N, 3) metres, joint frame.
        local_normals: (N, 3) unit outward normals, joint frame.
        points, normals: (N, 3) world positions (m) and unit normals at ``q``.
        face_ids: (N,) int, face of ``mesh_faces`` each point lies on.
        barycentric: (N, 3) weights of the face's vertices (rows sum to 1).
        mesh_vertices: (V, 3) exterior mesh vertices, metres, world frame at ``q`` (merged per link).
        mesh_local_vertices: (V, 3) the same vertices in their joint frames.
        mesh_faces: (F, 3) int, outward-wound exterior triangles.
        mesh_joint_ids: (F,) int joint id of each face.
        mesh_sources: (F,) int index into :data:`SOURCES` of each face's geometry source.
        mesh_geometry: (F,) int index of each face's geometry object in the visual / collision model
            (-1 for skeleton capsules).
        link_sources: ``{link name: source}`` of every link on the surface.
        raw_area, exterior_area: total area (m^2) of all posed faces and of the exterior ones.
    """

    robot_id: str
    q: np.ndarray
    seed: int
    joint_ids: np.ndarray
    link_names: np.ndarray
    local_points: np.ndarray
    local_normals: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    face_ids: np.ndarray
    barycentric: np.ndarray
    mesh_vertices: np.ndarray
    mesh_local_vertices: np.ndarray
    mesh_faces: np.ndarray
    mesh_joint_ids: np.ndarray
    mesh_sources: np.ndarray
    mesh_geometry: np.ndarray
    link_sources: dict[str, str] = field(default_factory=dict)
    raw_area: float = 0.0
    exterior_area: float = 0.0

    @property
    def n_points(self) -> int:
        return len(self.points)

    def posed(self, robot, q: np.ndarray, data: pin.Data | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) metres and unit normals (N, 3) at configuration ``q`` (nq,)."""
        data = robot.forward(q, data)
        R, o = _placements(data, self.joint_ids)
        return (np.einsum("nij,nj->ni", R, self.local_points) + o,
                np.einsum("nij,nj->ni", R, self.local_normals))

    def jacobians(self, robot, q: np.ndarray, data: pin.Data | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(p (N, 3), J_p (N, 3, nv), n (N, 3), J_n (N, 3, nv))`` at ``q``; tangent as ``pin.integrate``."""
        from umr_pin.robot.kinematics import normals_and_jacobians, points_and_jacobians

        data = robot.data if data is None else data
        pin.computeJointJacobians(robot.model, data, np.asarray(q, dtype=float))
        p, Jp = points_and_jacobians(robot.model, data, self.joint_ids, self.local_points)
        n, Jn = normals_and_jacobians(robot.model, data, self.joint_ids, self.local_normals)
        return p, Jp, n, Jn

    def mesh_at(self, robot, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """(V, 3) exterior mesh vertices in the world at ``q`` (faces: ``mesh_faces``)."""
        data = robot.forward(q, data)
        vj = self.mesh_vertex_joint_ids
        R, o = _placements(data, vj)
        return np.einsum("nij,nj->ni", R, self.mesh_local_vertices) + o

    @property
    def mesh_vertex_joint_ids(self) -> np.ndarray:
        """(V,) joint id of each exterior mesh vertex (vertices are never shared between links)."""
        out = np.zeros(len(self.mesh_vertices), dtype=np.int64)
        out[self.mesh_faces.ravel()] = np.repeat(self.mesh_joint_ids, 3)
        return out


def _placements(data: pin.Data, joint_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, 3, 3) and origins (N, 3) of ``data.oMi`` for each entry of ``joint_ids``."""
    H = np.array([M.homogeneous for M in data.oMi])[np.asarray(joint_ids, dtype=np.int64)]
    return H[:, :3, :3], H[:, :3, 3]


def _combine(parts: dict[int, list[LinkPart]]):
    """Concatenate the link meshes: local vertices, faces, per-face joint id, source, geometry index, link."""
    V, F, jf, sf, gf, lf = [], [], [], [], [], []
    links: list[str] = []
    off = 0
    for jid in sorted(parts):
        for part in parts[jid]:
            v = np.asarray(part.mesh.vertices, dtype=float)
            f = np.asarray(part.mesh.faces, dtype=np.int64)
            if part.link_name not in links:
                links.append(part.link_name)
            V.append(v)
            F.append(f + off)
            off += len(v)
            n = len(f)
            jf.append(np.full(n, jid))
            sf.append(np.full(n, SOURCES.index(part.source)))
            gf.append(np.full(n, part.geometry_index))
            lf.append(np.full(n, links.index(part.link_name)))
    return (np.concatenate(V), np.concatenate(F), np.concatenate(jf), np.concatenate(sf), np.concatenate(gf),
            np.concatenate(lf), links)


def _merge_per_link(local: np.ndarray, faces: np.ndarray, face_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices of the same link: ``(unique local vertices (U, 3), faces (F, 3))``."""
    vj = np.zeros(len(local), dtype=np.int64)
    vj[faces.ravel()] = np.repeat(face_joint, 3)
    used = np.flatnonzero(np.bincount(faces.ravel(), minlength=len(local)))
    key = np.column_stack([vj[used], np.round(local[used] / MERGE_TOLERANCE).astype(np.int64)])
    first, inverse = trimesh.grouping.unique_rows(key)  # row hashing: 5x faster than np.unique(axis=0)
    remap = np.full(len(local), -1, dtype=np.int64)
    remap[used] = np.asarray(inverse).ravel()
    return local[used[first]], remap[faces]


def corner_smoothed_normals(vertices: np.ndarray, faces: np.ndarray, face_ids: np.ndarray,
                            barycentric: np.ndarray, crease_deg: float = CREASE_ANGLE_DEG) -> np.ndarray:
    """Unit normals (M, 3) at points on ``faces[face_ids]``, vertex-interpolated within smooth regions.

    For each corner ``k`` of face ``f``: ``m_k = sum A_g n_g`` over the faces ``g`` around vertex ``v_k``
    with ``n_g . n_f > cos(crease)``; the point's normal is ``normalize(sum_k b_k normalize(m_k))``.
    Faces must be consistently (outward) wound.  Only the faces of the M points are visited.
    Hand-written: trimesh's ``smooth_shade`` splits the whole mesh into connected smooth patches and
    reorders its faces, which is costlier on 300k faces and loses the face ids we bind to.
    """
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # = 2 A n
    dbl_area = np.linalg.norm(cross, axis=1)
    unit = cross / np.maximum(dbl_area, 1e-300)[:, None]
    # CSR vertex -> incident faces
    flat = f.ravel()
    order = np.argsort(flat, kind="stable")
    inc_faces = order // 3
    start = np.searchsorted(flat[order], np.arange(len(v) + 1))
    corners = f[face_ids]  # (M, 3)
    deg = start[corners + 1] - start[corners]  # (M, 3)
    owner = np.repeat(np.arange(corners.size), deg.ravel())  # which (point, corner) each incident face serves
    base = np.repeat(start[corners.ravel()], deg.ravel())
    offs = np.arange(owner.size) - np.repeat(np.cumsum(deg.ravel()) - deg.ravel(), deg.ravel())
    g = inc_faces[base + offs]
    own_face = np.repeat(face_ids, 3)[owner]
    ok = np.einsum("ij,ij->i", unit[g], unit[own_face]) > np.cos(np.radians(crease_deg))
    m = np.zeros((corners.size, 3))
    np.add.at(m, owner[ok], cross[g[ok]])
    m = m.reshape(-1, 3, 3)
    m /= np.maximum(np.linalg.norm(m, axis=2, keepdims=True), 1e-300)
    n = np.einsum("mk,mkd->md", barycentric, m)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    flat_n = unit[face_ids]
    return np.where(norm > 1e-9, n / np.maximum(norm, 1e-300), flat_n)


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # robot -> {key: RobotSurface}


def robot_surface(robot, n_points: int = N_POINTS, seed: int = 0, q: np.ndarray | None = None,
                  oversample: int = OVERSAMPLE) -> RobotSurface:
    """Sample the exterior surface of ``robot`` at ``q`` (default ``robot.tpose``); cached per robot.

    Args:
        robot: a :class:`~umr_pin.robot.model.RobotModel`.
        n_points: N, the number of points.
        seed: seed of the area-weighted candidates and of the first FPS index.
        q: (nq,) sampling configuration.
        oversample: candidates per point before farthest-point sampling.

    Returns:
        a read-only :class:`RobotSurface` (shared between callers with the same arguments).

    Raises:
        InputError: ``q`` has the wrong size, or no face of the robot's geometry is visible from
        outside (no usable geometry and no skeleton).
    """
    q = np.array(robot.tpose if q is None else q, dtype=float)
    if q.shape != (robot.nq,):
        raise InputError(f"robot_surface: q must have shape ({robot.nq},) for robot '{robot.id}', got {q.shape}")
    key = (int(n_points), int(seed), int(oversample), q.tobytes())
    per_robot = _CACHE.setdefault(robot, {})
    if key not in per_robot:
        per_robot[key] = _build_surface(robot, int(n_points), int(seed), q, int(oversample))
    return per_robot[key]


def _build_surface(robot, n_points: int, seed: int, q: np.ndarray, oversample: int) -> RobotSurface:
    t0 = time.perf_counter()
    geo = robot.link_geometry
    parts = geo.parts(("visual", "collision"))
    if not parts:
        raise InputError(f"robot '{robot.id}' ({robot.spec.description}) has no visual or collision geometry "
                         "and no skeleton to build a surface from")
    link_sources = {p.link_name: p.source for ps in parts.values() for p in ps}
    for src in SOURCES:
        links = sorted(k for k, v in link_sources.items() if v == src)
        if links:
            log.info("%s surface: %d links from %s geometry", robot.id, len(links), src)
            log.debug("%s surface %s links: %s", robot.id, src, ", ".join(links))
    local, faces, fjoint, fsrc, fgeom, flink, link_table = _combine(parts)
    local, faces = _merge_per_link(local, faces, fjoint)
    vjoint = np.zeros(len(local), dtype=np.int64)
    vjoint[faces.ravel()] = np.repeat(fjoint, 3)

    data = robot.forward(q, robot.model.createData())
    R, o = _placements(data, vjoint)
    world = np.einsum("nij,nj->ni", R, local) + o
    tri = world[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = area > MIN_FACE_AREA
    raw_area = float(area.sum())
    t1 = time.perf_counter()
    ext = exterior_faces(world, faces[keep])
    t2 = time.perf_counter()
    sel = np.flatnonzero(keep)[ext.mask]
    ef = faces[sel].copy()
    flip = ext.outward[ext.mask] < 0
    ef[flip] = ef[flip][:, [0, 2, 1]]
    # compact the vertex table to the exterior faces
    used = np.flatnonzero(np.bincount(ef.ravel(), minlength=len(world)))
    remap = np.full(len(world), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    ef = remap[ef]
    world, local, vjoint = world[used], local[used], vjoint[used]
    fjoint, fsrc, fgeom, flink = fjoint[sel], fsrc[sel], fgeom[sel], flink[sel]
    ext_area = float(area[sel].sum())

    rng = np.random.default_rng(seed)
    n_cand = n_points * oversample
    if len(ef) == 0:
        raise InputError(f"robot '{robot.id}': no exterior faces survived the visibility test")
    cand = sample_surface(world, ef, n_cand, rng)
    pick = cand.take(farthest_point_sampling(cand.points, n_points, rng))
    normals = corner_smoothed_normals(world, ef, pick.face_ids, pick.barycentric)
    jid = fjoint[pick.face_ids]
    Rp, op = _placements(data, jid)
    local_pts = np.einsum("nji,nj->ni", Rp, pick.points - op)
    local_nrm = np.einsum("nji,nj->ni", Rp, normals)
    link_names = np.array(link_table, dtype=object)[flink[pick.face_ids]]
    t3 = time.perf_counter()
    log.info("%s surface: %d points, %d of %d faces exterior (area %.3f of %.3f m^2); mesh %.2fs, rays %.2fs, "
             "sampling %.2fs", robot.id, n_points, len(ef), int(keep.sum()), ext_area, raw_area, t1 - t0, t2 - t1,
             t3 - t2)
    arrays = {"q": q, "joint_ids": jid, "link_names": link_names, "local_points": local_pts,
              "local_normals": local_nrm, "points": pick.points, "normals": normals, "face_ids": pick.face_ids,
              "barycentric": pick.barycentric, "mesh_vertices": world, "mesh_local_vertices": local,
              "mesh_faces": ef, "mesh_joint_ids": fjoint, "mesh_sources": fsrc, "mesh_geometry": fgeom}
    for a in arrays.values():
        a.setflags(write=False)
    return RobotSurface(robot_id=robot.id, seed=seed, link_sources=link_sources, raw_area=raw_area,
                        exterior_area=ext_area, **arrays)


__all__ = [
    "N_POINTS",
    "SOURCES",
    "LinkGeometry",
    "LinkPart",
    "RobotSurface",
    "corner_smoothed_normals",
    "link_geometry",
    "robot_surface",
]
