"""Stage I end to end: a :class:`~.correspondence.Correspondence` per (source template, robot), cached.

:func:`build_correspondence` (the public entry) takes a robot and a source template and:

1. **clouds**: N human points on the template (area-weighted candidates + FPS, seeded, sorted by
   :func:`~.canonical.template_order`; faces of small disconnected components such as Anny's eyes and
   mouth parts are not sampled, :func:`main_faces`) and N robot points on its exterior surface at the
   T-pose (:func:`umr_pin.robot.surface.robot_surface`);
2. **one canonical frame**: each cloud minus its pelvis, divided by its own height (z extent of the
   full mesh). The human pelvis is the mean of the template's ``hips`` vertices; the robot pelvis is
   the origin of the joint where the legs branch (:func:`umr_pin.robot.limbs.find_limbs`). No
   per-robot ratios;
3. **geodesic graph** of the human points (:func:`~.geodesic.geodesic_knn`), **training**
   (:func:`~.train.train_correspondence`);
4. **binding**: each predicted robot point is snapped to the exterior mesh by an exact closest-point
   query (:func:`~.binding.bind_to_mesh`), takes that face's joint and link, and is stored in the
   joint frame ``l = R_j^T (p - o_j)`` with the crease-aware vertex-interpolated normal of
   :func:`umr_pin.robot.surface.corner_smoothed_normals`. Human points are the samples themselves
   (exactly on their template triangle). Pair i shares the human point's segment label.

Centring (measured Anny -> robot, :meth:`TrainSettings.fast`; "distal" = share of foot points
beyond the ankle, :func:`~.quality.semantic_joint_sets` with ``distal=True``). Both clouds are
divided by their own height and centred at their pelvis, but the robots' pelvis joint sits higher
than the human's hips (z / height: G1 0.60, Talos 0.62, iCub 0.57, GR1T2 0.56 against Anny's 0.51),
so with ``centre="pelvis"`` the human feet start on the robot shins and training only partly moves
them: distal feet 0.68 / 0.61 (G1), 0.65 / 0.68 (Talos) at N = 2048 (0.59 / 0.63 and 0.54 / 0.52 at
N = 4096), and on G1 about 40 % of the human foot points drove the robot's knee link in Stage II.
``centre="proportional"`` (the default) keeps the pelvis centre and warps the canonical human cloud
vertically, piecewise linearly, so that floor meets floor, pelvis meets pelvis and top meets top
(:func:`~.canonical.proportional_warp`; automatic from both meshes, no per-robot ratio): distal feet
0.89 / 0.91 (G1), 0.97 / 0.90 (Talos), 0.86 / 0.88 (GR1T2), 0.94 / 0.94 (iCub) at N = 2048, every
checked segment of the 95 % criterion at 1.00 except the head at 0.98 (Talos, GR1T2), Chamfer the
same or lower. ``"mid-height"`` (centre at the middle of each z extent) raised distal feet too but
dropped the head below 95 % (Talos 0.944, GR1T2 0.939).

Cache. One file per (source template, robot): ``cache_dir()/correspondence/<robot>_<template hash>.npz``
(:func:`cache_path`). Its key (:func:`~.cache.cache_key`) covers the template vertices, faces and
labels, the component filter, the robot description + mesh hash, the T-pose, N, both samplings
(with the robot-surface constants; a change of the exterior-surface *code* is not seen: bump
:data:`~.cache.FORMAT_VERSION` or use ``force``),
the training settings, the centring and the torch version (plus the format version). The key is stored inside and
checked on load: a file built from other inputs is rebuilt and overwritten, ``force=True`` always
rebuilds. The quality report (:func:`quality_report`) is written next to it as ``.json``.

:func:`build_from_arrays` is the inner step on plain arrays (no robot model, no cache).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path

import numpy as np
import trimesh

from umr_pin.errors import InputError
from umr_pin.io.atomic import write_text

from . import quality as q
from .binding import bind_to_mesh, point_labels, weld_groups
from .cache import cache_key
from .canonical import CanonicalFrame, pelvis_center_from_segments, proportional_warp, template_order
from .correspondence import Correspondence, link_names
from .geodesic import geodesic_knn
from umr_pin.sampling import OVERSAMPLE, face_areas, sample_even
from .train import TrainSettings, train_correspondence

log = logging.getLogger(__name__)

#: Human sampling seed (reference: 0 + 1000 x (spec index + 1) for the single default template).
HUMAN_SEED = 1000
#: Robot surface sampling seed (reference value).
ROBOT_SEED = 9000
#: Template components with less than this share of the template area are not sampled (eyes, teeth).
MIN_COMPONENT_SHARE = 0.01
#: Hip height over stature of an adult human (the pelvis of an unsegmented template only).
HUMAN_PELVIS_HEIGHT = 0.53
#: Vertical centres of the canonical frame (module docstring, "Centring") and the default.
CENTRES = ("pelvis", "mid-height", "proportional")
CENTRE = "proportional"


def _torch_version() -> str:
    """The installed torch's version (part of the cache key) from its package metadata: a cached
    correspondence loads without importing torch (1.6-2.3 s).  The same string as
    ``torch.__version__`` for pip wheels ("2.13.0+cpu"); a torch without metadata is imported."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("torch")
    except PackageNotFoundError:
        import torch

        return torch.__version__


def default_settings() -> TrainSettings:
    """Training settings of :func:`build_correspondence` when none are given: :meth:`TrainSettings.fast`."""
    return TrainSettings.fast()


def _mesh(vertices: np.ndarray, faces: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{name}: expected (V, 3) vertices and (F, 3) integer faces, got {v.shape}, {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"{name}: faces index vertices outside 0..{len(v) - 1}")
    return v, f.astype(np.int64)


def main_faces(vertices: np.ndarray, faces: np.ndarray, min_share: float = MIN_COMPONENT_SHARE) -> np.ndarray:
    """(F,) bool: faces of connected components holding at least ``min_share`` of the total area.

    Components are found on the welded mesh (vertices that round to the same multiple of
    :data:`~umr_pin.correspondence.binding.WELD_TOLERANCE` are one:
    :func:`~umr_pin.correspondence.binding.weld_groups`), so a triangle soup is not split into
    single faces. Anny's template has two eyes (0.19 % of the area each) and a mouth part (0.42 %)
    inside the head: sampling them would put human points (and so robot points) on hidden surfaces.
    """
    v, f = _mesh(vertices, faces, "template")
    fw = weld_groups(v)[f]
    area = face_areas(v, f)
    adjacency = trimesh.graph.face_adjacency(faces=fw)
    keep = np.zeros(len(f), dtype=bool)
    for comp in trimesh.graph.connected_components(adjacency, nodes=np.arange(len(f)), min_len=1):
        if area[comp].sum() >= min_share * area.sum():
            keep[comp] = True
    return keep


def build_from_arrays(template: np.ndarray, template_faces: np.ndarray, robot_vertices: np.ndarray,
                      robot_faces: np.ndarray, robot_face_links: np.ndarray, robot_samples: np.ndarray,
                      robot_center: np.ndarray, *, segment_labels: np.ndarray | None = None,
                      human_center: np.ndarray | None = None, settings: TrainSettings | None = None,
                      human_seed: int = HUMAN_SEED, oversample: int = OVERSAMPLE,
                      sample_faces: np.ndarray | None = None, progress: bool = True,
                      proportional: bool = False) -> dict:
    """The inner Stage I step on plain arrays (world frame, metres): sample, normalise, train, bind.

    Args:
        template: (V, 3) human T-pose vertices.
        template_faces: (F, 3) int template triangles.
        robot_vertices: (Vr, 3) robot exterior mesh at the T-pose.
        robot_faces: (Fr, 3) int robot triangles (outward wound).
        robot_face_links: (Fr,) int link (e.g. Pinocchio joint) id of each robot triangle.
        robot_samples: (M, 3) points on the robot exterior (the Chamfer target).
        robot_center: (3,) robot pelvis at the T-pose.
        segment_labels: (V,) int template segment labels (needed when ``human_center`` is not given).
        human_center: (3,) human pelvis; default: mean of the ``hips`` vertices.
        settings: training settings (default :class:`TrainSettings`); ``num_points`` human points.
        human_seed: seed of the human sampling.
        oversample: human candidates per point before farthest-point sampling.
        sample_faces: (F,) bool, the template faces to sample (default all; see :func:`main_faces`).
        progress: show a progress bar while training.
        proportional: warp the canonical human cloud vertically onto the robot's proportions
            (:func:`~.canonical.proportional_warp`) before training.

    Returns:
        dict: ``human_faces`` (N,) (indices into ``template_faces``), ``human_bary`` (N, 3),
        ``human_points`` (N, 3), ``segments`` (N,) (-1 without labels), ``robot_faces`` (N,),
        ``robot_bary`` (N, 3), ``robot_points`` (N, 3) on the robot mesh, ``robot_normals`` (N, 3)
        (area-weighted vertex normals), ``robot_link_ids`` (N,), ``robot_offsets`` (N,) metres between
        the network's point and the surface, ``human_height``, ``robot_height`` (metres),
        ``human_center``, ``robot_center`` (3,), ``chamfer`` (steps,) training history (canonical) and
        ``seconds`` {sampling, geodesic, training, binding}.
    """
    settings = TrainSettings() if settings is None else settings
    tv, tf = _mesh(template, template_faces, "human template")
    rv, rf = _mesh(robot_vertices, robot_faces, "robot mesh")
    links = np.asarray(robot_face_links, dtype=np.int64)
    if links.shape != (len(rf),):
        raise InputError(f"robot_face_links must be ({len(rf)},), one link per robot face, got {links.shape}")
    samples = np.asarray(robot_samples, dtype=float)
    labels = None if segment_labels is None else np.asarray(segment_labels, dtype=np.int64)
    if human_center is None:
        if labels is None:
            raise InputError("build_from_arrays needs human_center or segment_labels to place the human pelvis")
        human_center = pelvis_center_from_segments(tv, labels)
    keep = np.ones(len(tf), dtype=bool) if sample_faces is None else np.asarray(sample_faces, dtype=bool)
    if keep.shape != (len(tf),) or not keep.any():
        raise InputError(f"sample_faces must be a ({len(tf)},) bool mask with at least one face, got {keep.shape}")
    face_index = np.flatnonzero(keep)
    sub = tf[face_index]
    seconds = {}

    t0 = time.perf_counter()
    hframe = CanonicalFrame.from_mesh(tv, human_center, name="human template")
    rframe = CanonicalFrame.from_mesh(rv, robot_center, name="robot mesh")
    human = sample_even(tv, sub, settings.num_points, human_seed, oversample)
    human = human.take(template_order(hframe.to_canonical(human.points)))
    seconds["sampling"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    neighbours = geodesic_knn(tv, sub, human.points, human.face_ids, k=settings.geodesic_k)
    seconds["geodesic"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    human_c = hframe.to_canonical(human.points)
    if proportional:
        hz, rz = hframe.to_canonical(tv)[:, 2], rframe.to_canonical(rv)[:, 2]
        spans = (hz.min(), hz.max()), (rz.min(), rz.max())
        human_c = proportional_warp(human_c, *spans)
    robot_side, history = train_correspondence(human_c, rframe.to_canonical(samples),
                                               neighbours, settings, progress=progress)
    seconds["training"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if settings.train_human:
        rec = history["human_side"]
        hb = bind_to_mesh(hframe.from_canonical(proportional_warp(rec, spans[1], spans[0]) if proportional else rec),
                          tv, sub)
        h_face, h_bary, h_pts = hb.face_ids, hb.barycentric, hb.points
    else:
        h_face, h_bary, h_pts = human.face_ids, human.barycentric, human.points
    rb = bind_to_mesh(rframe.from_canonical(robot_side), rv, rf)
    seconds["binding"] = time.perf_counter() - t0
    log.info("Stage I: %d points, robot points moved %.1f mm (p95) onto the surface", len(h_pts),
             1e3 * float(np.percentile(rb.distance, 95)))
    return {
        "human_faces": face_index[h_face], "human_bary": h_bary, "human_points": h_pts,
        "segments": (point_labels(sub, h_face, h_bary, labels) if labels is not None
                     else np.full(len(h_face), -1, dtype=np.int64)),
        "robot_faces": rb.face_ids, "robot_bary": rb.barycentric, "robot_points": rb.points,
        "robot_normals": rb.normals, "robot_link_ids": links[rb.face_ids], "robot_offsets": rb.distance,
        "human_height": hframe.scale, "robot_height": rframe.scale,
        "human_center": hframe.center, "robot_center": rframe.center,
        "chamfer": history["chamfer"], "seconds": seconds,
    }


# ------------------------------------------------------------------------------------- public entry
def template_arrays(template) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(vertices (V, 3), faces (F, 3), segment labels (V,) or None)`` of a source template.

    Accepts a :class:`~umr_pin.sources.motion.SurfaceMotion` (``template``, ``faces``, ``segments``)
    or an Anny-like body (``template``, ``faces``, ``segment_labels()``).
    """
    if not hasattr(template, "template") or not hasattr(template, "faces"):
        raise InputError(f"build_correspondence: expected a SurfaceMotion or an AnnyBody as the template, "
                         f"got {type(template).__name__}")
    v, f = _mesh(template.template, template.faces, "source template")
    seg = getattr(template, "segments", None)
    if seg is None and callable(getattr(template, "segment_labels", None)):
        seg = template.segment_labels()
    if seg is not None:
        seg = np.asarray(seg, dtype=np.int64)
        if seg.shape != (len(v),):
            raise InputError(f"source template: segment labels must be ({len(v)},), got {seg.shape}")
    return v, f, seg


def template_hash(vertices: np.ndarray, faces: np.ndarray, segments: np.ndarray | None) -> str:
    """Hex sha256 of the template's vertices (float64), faces (int64) and labels (int64 or none)."""
    return cache_key(vertices=np.asarray(vertices, np.float64), faces=np.asarray(faces, np.int64),
                     segments=None if segments is None else np.asarray(segments, np.int64))


def cache_path(robot_id: str, template_digest: str, cache_dir: str | os.PathLike | None = None) -> Path:
    """``<cache_dir>/<robot id>_<first 16 hex of the template hash>.npz``; default folder
    ``umr_pin.paths.cache_dir()/"correspondence"``. Path-like robot ids keep only their stem."""
    if cache_dir is None:
        from umr_pin.paths import cache_dir as root

        cache_dir = root() / "correspondence"
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in Path(str(robot_id)).stem) or "robot"
    return Path(cache_dir) / f"{safe}_{template_digest[:16]}.npz"


def robot_pelvis(robot) -> tuple[int, np.ndarray]:
    """(joint id, (3,) world origin at the T-pose) of the joint where the legs branch."""
    from umr_pin.robot.limbs import find_limbs

    jid = int(robot.model.getJointId(find_limbs(robot).pelvis_joint))
    return jid, robot.forward(robot.tpose).oMi[jid].translation.copy()


def build_correspondence(robot, template, settings: TrainSettings | None = None,
                         cache_dir: str | os.PathLike | None = None, force: bool = False,
                         progress: bool = True, centre: str = CENTRE) -> Correspondence:
    """The Stage I correspondence of ``template`` on ``robot``, from the cache when its key matches.

    Args:
        robot: a :class:`~umr_pin.robot.model.RobotModel` (its ``tpose`` is the binding pose).
        template: a :class:`~umr_pin.sources.motion.SurfaceMotion` or an AnnyBody (see
            :func:`template_arrays`); its T-pose template is used.
        settings: training settings; default :meth:`TrainSettings.fast` (see :mod:`.train`).
        cache_dir: folder of the cache (default ``cache_dir()/"correspondence"``).
        force: rebuild even when a matching file exists.
        progress: show a progress bar while training.
        centre: canonical alignment: ``"proportional"`` (default), ``"pelvis"`` or ``"mid-height"``
            (module docstring).

    Returns:
        the :class:`Correspondence`; its ``quality`` is also written next to the cache as JSON.
    """
    from umr_pin.robot import surface as rs

    if centre not in CENTRES:
        raise InputError(f"build_correspondence: centre must be one of {CENTRES}, got {centre!r}")
    settings = default_settings() if settings is None else settings
    tv, tf, labels = template_arrays(template)
    t_hash = template_hash(tv, tf, labels)
    tpose = np.asarray(robot.tpose, dtype=float)
    key = cache_key(template_hash=t_hash, min_component_share=MIN_COMPONENT_SHARE,
                    robot_hash=robot.description_hash, robot_tpose=tpose, num_points=settings.num_points,
                    human_sampling={"seed": HUMAN_SEED, "oversample": OVERSAMPLE},
                    robot_sampling={"seed": ROBOT_SEED, "oversample": rs.OVERSAMPLE, "crease_deg": rs.CREASE_ANGLE_DEG,
                                    "skeleton_radius": rs.SKELETON_RADIUS_RATIO, "min_link_area": rs.MIN_LINK_AREA,
                                    "max_part": rs.MAX_PART_SIZE_RATIO, "min_geometry": rs.MIN_GEOMETRY_COVERAGE},
                    settings=settings, centre=centre, torch=_torch_version())
    path = cache_path(robot.id, t_hash, cache_dir)
    if not force and path.is_file():
        try:
            corr = Correspondence.load(path, expected_key=key)
        except InputError as exc:
            log.info("%s", exc)
        else:
            log.info("Stage I correspondence reused from %s", path)
            return corr

    t0 = time.perf_counter()
    surf = rs.robot_surface(robot, n_points=settings.num_points, seed=ROBOT_SEED)
    surface_seconds = time.perf_counter() - t0
    pelvis_joint, robot_c = robot_pelvis(robot)
    human_c = pelvis_center_from_segments(tv, labels) if labels is not None else _bbox_pelvis(tv)
    if centre == "mid-height":
        human_c[2] = 0.5 * (tv[:, 2].min() + tv[:, 2].max())
        robot_c[2] = 0.5 * (surf.mesh_vertices[:, 2].min() + surf.mesh_vertices[:, 2].max())
    raw = build_from_arrays(tv, tf, surf.mesh_vertices, surf.mesh_faces, surf.mesh_joint_ids, surf.points, robot_c,
                            segment_labels=labels, human_center=human_c, settings=settings,
                            sample_faces=main_faces(tv, tf), progress=progress,
                            proportional=centre == "proportional")
    t0 = time.perf_counter()
    faces, bary = raw["robot_faces"], raw["robot_bary"]
    normals = rs.corner_smoothed_normals(surf.mesh_vertices, surf.mesh_faces, faces, bary)
    joints = surf.mesh_joint_ids[faces].astype(np.int64)
    data = robot.forward(tpose)
    H = np.array([M.homogeneous for M in data.oMi])[joints]
    R, o = H[:, :3, :3], H[:, :3, 3]
    local = np.einsum("nji,nj->ni", R, raw["robot_points"] - o)
    local_n = np.einsum("nji,nj->ni", R, normals)
    names = link_names(robot.model)
    raw["seconds"]["binding"] += time.perf_counter() - t0
    raw["seconds"]["sampling"] += surface_seconds
    corr = Correspondence(
        key=key, n_points=settings.num_points, human_faces=raw["human_faces"], human_bary=raw["human_bary"],
        human_points=raw["human_points"], segments=raw["segments"], robot_joint_ids=joints,
        robot_links=np.array([names[int(j)] for j in joints]), robot_local_points=local,
        robot_local_normals=local_n, robot_points=raw["robot_points"], robot_normals=normals,
        robot_tpose=tpose, human_height=raw["human_height"], robot_height=raw["robot_height"],
        scale=raw["robot_height"] / raw["human_height"], template_hash=t_hash, robot_hash=robot.description_hash,
        quality={})
    report = quality_report(corr, robot, surf, raw, path)
    report.update(pelvis_joint=robot.model.names[pelvis_joint], centre=centre)
    corr = dataclasses.replace(corr, quality=report)
    corr.save(path)
    write_text(path.with_suffix(".json"), json.dumps(_finite(report), indent=2, sort_keys=True) + "\n")
    log.info("Stage I correspondence for %s written to %s (semantic %s)", robot.id, path, report["semantic"])
    return corr


def _bbox_pelvis(vertices: np.ndarray) -> np.ndarray:
    """Pelvis of an unsegmented template: centre of the bounding box at 0.53 of its height.

    Used only when the source has no segment labels; 0.53 is the human hip height over stature
    (anthropometric average), a property of the human source, not of the robot.
    """
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    c = 0.5 * (lo + hi)
    c[2] = lo[2] + HUMAN_PELVIS_HEIGHT * (hi[2] - lo[2])
    return c


def quality_report(corr: Correspondence, robot, surf, raw: dict, path: Path | None = None) -> dict:
    """The quality report of a correspondence (module :mod:`.quality` for the measures).

    Keys: ``chamfer`` (correspondence robot points against the surface samples, over the robot
    height), ``coverage`` (share of surface samples within 3 % of the height of a point),
    ``semantic`` {segment: share of its points on the expected joints}, ``semantic_ok`` (every share
    >= 0.95; None for an unsegmented source, whose ``semantic`` is empty), ``semantic_distal`` (the same beyond the wrist / ankle, a stricter diagnostic), ``uncovered_links`` (link names), ``seconds`` {sampling, geodesic, training, binding,
    total}, ``bind_distance_p95`` (metres), ``n_points``, ``steps``, ``robot``, ``cache_path``,
    ``cache_key``.
    """
    from umr_pin.robot.limbs import find_limbs

    h = corr.robot_height
    semantic: dict[str, float | None] = {}
    distal: dict[str, float | None] = {}
    if (corr.segments >= 0).any():
        limbs = find_limbs(robot)
        for out, strict in ((semantic, False), (distal, True)):
            sets = q.semantic_joint_sets(robot.model, limbs, distal=strict)
            shares = q.segment_link_share(corr.segments, corr.robot_joint_ids,
                                          {s: sets[s] for s in q.CHECKED_SEGMENTS})
            out.update({s: (round(v, 4) if np.isfinite(v) else None) for s, v in shares.items()})
    names = link_names(robot.model)
    area = face_areas(surf.mesh_vertices, surf.mesh_faces)
    uncovered = q.uncovered_links(area, surf.mesh_joint_ids, corr.robot_joint_ids)
    seconds = {k: round(float(v), 3) for k, v in raw["seconds"].items()}
    seconds["total"] = round(sum(seconds.values()), 3)
    return {
        "robot": robot.id, "n_points": corr.n_points, "steps": len(raw["chamfer"]),
        "chamfer": round(q.normalized_chamfer(corr.robot_points, surf.points, h), 6),
        "coverage": round(q.coverage(surf.points, corr.robot_points, h), 4),
        "semantic": semantic, "semantic_distal": distal,
        "semantic_ok": (all(v is not None and v >= 0.95 for v in semantic.values()) if semantic else None),
        "uncovered_links": [names[j] for j in uncovered],
        "bind_distance_p95": round(float(np.percentile(raw["robot_offsets"], 95)), 5),
        "seconds": seconds, "cache_path": None if path is None else str(path), "cache_key": corr.key,
        "scale": round(corr.scale, 6),
    }


def _finite(value):
    """JSON-safe copy: NaN/inf -> None."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value

