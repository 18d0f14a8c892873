"""Measures against the source motion: ground-contact preservation, sliding where the source foot is
planted, and root path deviation.

Robot frame t shows source frame ``frame_ids[t]`` when the trajectory stores them, else the source
frame nearest in time, ``round(t * fps_src / fps_robot)``.

Ground contact of a source foot (the vertices of segment ``leftFoot`` / ``rightFoot``) is detected
exactly like the robot's (:func:`umr_pin.evaluate.feet.track_foot`: lowest material point below
``contact_height`` with vertical speed below ``contact_vz``).  Preservation per foot:

    recall    = |C_src and C_rob| / |C_src|      (source contacts the robot keeps)
    precision = |C_src and C_rob| / |C_rob|      (robot contacts the source has)

Sliding where the source foot is planted: over the frames where a source foot is in contact and its
lowest point moves slower than ``planted_speed`` (default 5 cm/s at the robot's size, ``s`` times the
source speed), the horizontal speed of the robot foot's lowest point (m/s): mean, median, p95, max.
The plain ``foot_sliding`` metric also counts what the source does itself (a swing foot skimming
the floor, mocap feet that drift); this one is the sliding the retargeting adds.

Root path deviation: with the robot root ``r_t`` and the source pelvis ``c_t`` (centroid of the
``hips`` segment, or of every vertex when unsegmented) scaled by ``s``, horizontal displacements
from the start ``a_t = (r_t - r_0)_xy`` and ``b_t = s (c_t - c_0)_xy``, and the yaw ``theta`` that best
maps the robot path onto the source path (2-D Procrustes: ``theta = atan2(sum a x b, sum a . b)``;
tools differ in the heading they give a clip),

    e_t = | R(theta) a_t - b_t |      (metres)

reported with ``theta`` and the unaligned ``|a_t - b_t|``.
"""

from __future__ import annotations

import numpy as np

from umr_pin.errors import InputError
from umr_pin.evaluate.feet import FootTrack, speed_stats, track_foot
from umr_pin.sources.segments import INDEX


def source_frames(n_robot: int, fps_robot: float, source, frame_ids: np.ndarray | None = None) -> np.ndarray:
    """(T,) source frame index shown by each robot frame."""
    if frame_ids is not None:
        ids = np.asarray(frame_ids, dtype=np.int64)
    else:
        ids = np.rint(np.arange(n_robot) * source.fps / fps_robot).astype(np.int64)
        over = ids >= source.n_frames
        if over.any() and ids.max() - (source.n_frames - 1) <= max(1.0, source.fps / fps_robot):
            ids[over] = source.n_frames - 1  # the last robot frame rounds past the source's end
    if ids.min() < 0 or ids.max() >= source.n_frames:
        raise InputError(f"the trajectory refers to source frames {ids.min()}..{ids.max()} but the source has "
                         f"{source.n_frames}; expected the source the trajectory was made from")
    return ids


def _segment_vertices(source, name: str) -> np.ndarray:
    if source.segments is None:
        raise InputError("the source surface has no segment labels; ground-contact preservation needs "
                         "the 'leftFoot' / 'rightFoot' segments")
    idx = np.flatnonzero(np.asarray(source.segments) == INDEX[name])
    if idx.size == 0:
        raise InputError(f"the source surface has no vertex labelled '{name}'")
    return idx


def source_foot_tracks(source, ids: np.ndarray, fps: float, contact_height: float, contact_vz: float
                       ) -> dict[str, FootTrack]:
    """{left, right} tracks of the source feet at source frames ``ids`` sampled at ``fps``."""
    sel = {"left": _segment_vertices(source, "leftFoot"), "right": _segment_vertices(source, "rightFoot")}
    pts = {k: [] for k in sel}
    for _, verts in source.chunks(ids):
        for k, v in sel.items():
            pts[k].append(verts[:, v])
    return {k: track_foot(np.concatenate(p), fps, 0.0, contact_height, contact_vz) for k, p in pts.items()}


def contact_preservation(source_tracks: dict[str, FootTrack], robot_tracks: dict[str, FootTrack]) -> dict:
    """Recall and precision of the robot's foot contacts against the source's, per foot and overall."""
    out, inter_all, src_all, rob_all = {}, 0, 0, 0
    for side in ("left", "right"):
        cs, cr = source_tracks[side].contact, robot_tracks[side].contact
        inter = int((cs & cr).sum())
        out[side] = {"source_contact_frames": int(cs.sum()), "robot_contact_frames": int(cr.sum()),
                     "recall": inter / cs.sum() if cs.any() else float("nan"),
                     "precision": inter / cr.sum() if cr.any() else float("nan")}
        inter_all, src_all, rob_all = inter_all + inter, src_all + int(cs.sum()), rob_all + int(cr.sum())
    out["recall"] = inter_all / src_all if src_all else float("nan")
    out["precision"] = inter_all / rob_all if rob_all else float("nan")
    return out


#: Scaled source foot speed (m/s) under which a source foot in contact counts as planted.
PLANTED_SPEED = 0.05


def planted_sliding(source_tracks: dict[str, FootTrack], robot_tracks: dict[str, FootTrack], scale: float,
                    planted_speed: float = PLANTED_SPEED) -> dict:
    """Robot foot slide speed (m/s) over the frames where the source foot is planted (module docstring).

    ``source_mean``: the scaled source foot's own mean speed over the same frames (below
    ``planted_speed`` by definition, but not 0: mocap feet creep and roll), what a robot foot that
    followed the source exactly would score.
    """
    speeds, own, out = [], [], {"planted_speed": float(planted_speed), "feet": {}}
    for side in ("left", "right"):
        src = source_tracks[side]
        planted = src.contact & (scale * src.slide_speed <= planted_speed)
        v = robot_tracks[side].slide_speed[planted]
        speeds.append(v)
        own.append(scale * src.slide_speed[planted])
        out["feet"][side] = {"frames": int(planted.sum()), "mean": float(v.mean()) if v.size else float("nan"),
                             "source_mean": float(own[-1].mean()) if v.size else float("nan")}
    v, s = np.concatenate(speeds), np.concatenate(own)
    out.update(frames=int(v.size), **speed_stats(v, empty=float("nan")),
               source_mean=float(s.mean()) if s.size else float("nan"))
    return out


def source_pelvis(source, ids: np.ndarray) -> np.ndarray:
    """(T, 3) centroid of the source's ``hips`` segment (every vertex when unsegmented) at frames ``ids``."""
    sel = None
    if source.segments is not None:
        sel = np.flatnonzero(np.asarray(source.segments) == INDEX["hips"])
        sel = sel if sel.size else None
    out = [(v if sel is None else v[:, sel]).mean(axis=1) for _, v in source.chunks(ids)]
    return np.concatenate(out)


def root_path_deviation(root_pos: np.ndarray, pelvis: np.ndarray, scale: float) -> dict:
    """Horizontal deviation (m) of the robot root path from the scaled source pelvis path (module docstring)."""
    r = np.asarray(root_pos, dtype=float)
    c = np.asarray(pelvis, dtype=float)
    a = (r - r[0])[:, :2]
    b = scale * (c - c[0])[:, :2]
    theta = float(np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b)))
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    e = np.linalg.norm(a @ R.T - b, axis=1)
    raw = np.linalg.norm(a - b, axis=1)
    return {"mean": float(e.mean()), "max": float(e.max()), "final": float(e[-1]),
            "yaw_offset_deg": float(np.degrees(theta)), "mean_unaligned": float(raw.mean()),
            "max_unaligned": float(raw.max()), "scale": float(scale), "series": e}
