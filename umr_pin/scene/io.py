"""Reading environment input: static scene meshes (OBJ/STL/PLY) and object poses (CSV or npz).

Meshes are read with trimesh (a scene file is concatenated into one mesh) and taken as given in the
world frame, z up, metres (``up="y"`` turns a y-up file with :func:`umr_pin.conventions.yup_to_zup`).

Pose files hold one row per motion frame ``px, py, pz, qx, qy, qz, qw`` (metres, quaternion x, y, z,
w, world frame):

* CSV: comma-separated, an optional header line (any line whose first field is not a number), ``#``
  comments and blank lines skipped;
* npz: an array ``poses`` (T, 7), or ``position`` (T, 3) with ``quaternion`` (T, 4) (x, y, z, w).

Every error names the file and, for a CSV, the line: a wrong column count, a non-number, NaN, a
quaternion whose norm is not 1.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from umr_pin.conventions import yup_to_zup
from umr_pin.errors import InputError
from umr_pin.scene.objects import QUAT_NORM_TOL, Scene, SceneObject, check_poses, identity_poses

log = logging.getLogger(__name__)

#: Mesh formats read by :func:`load_mesh`.
MESH_SUFFIXES = (".obj", ".stl", ".ply")


def load_mesh(path: str | os.PathLike, up: str = "z") -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float metres, faces (F, 3) int) of an OBJ/STL/PLY file; ``up`` is ``"z"`` or ``"y"``."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: mesh file not found; expected an existing OBJ, STL or PLY file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format {path.suffix!r}; expected one of {MESH_SUFFIXES}")
    if up not in ("z", "y"):
        raise InputError(f"mesh up axis must be 'z' or 'y', got {up!r}")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for a damaged file
        raise InputError(f"{path}: could not be read as a mesh ({exc}); expected a valid OBJ, STL or PLY file") from exc
    v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=float)
    f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(v) < 4 or len(f) == 0:
        raise InputError(f"{path}: the mesh has {len(v)} vertices and {len(f)} triangles; expected a surface "
                         f"with at least 4 vertices")
    if not np.isfinite(v).all():
        raise InputError(f"{path}: the mesh holds NaN or infinite vertex coordinates")
    if up == "y":
        v = v @ yup_to_zup().T
    return v, f


def _parse_csv(path: Path) -> np.ndarray:
    rows, first = [], None
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            fields = [s.strip() for s in text.split(",")]
            if not rows and first is None:
                try:
                    float(fields[0])
                except ValueError:  # a header line
                    first = n
                    continue
            if len(fields) != 7:
                raise InputError(f"{path}: line {n} has {len(fields)} columns; expected 7 (px,py,pz,qx,qy,qz,qw)")
            try:
                vals = [float(s) for s in fields]
            except ValueError as exc:
                raise InputError(f"{path}: line {n} holds a value that is not a number ({exc}); expected 7 "
                                 f"numbers px,py,pz,qx,qy,qz,qw") from exc
            rows.append((n, vals))
    if not rows:
        raise InputError(f"{path}: no pose rows; expected one line px,py,pz,qx,qy,qz,qw per frame")
    P = np.array([r[1] for r in rows], dtype=float)
    lines = np.array([r[0] for r in rows])
    finite = np.isfinite(P).all(axis=1)
    norm = np.linalg.norm(P[:, 3:7], axis=1)
    bad = np.flatnonzero(~finite | ~(np.abs(norm - 1.0) <= QUAT_NORM_TOL))
    if bad.size:  # re-check the first bad row alone so the message names its file line
        check_poses(P[bad[0]:bad[0] + 1], str(path), first_line=int(lines[bad[0]]) - 1)
    return P


def _parse_npz(path: Path) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as z:
            if "poses" in z.files:
                P = np.asarray(z["poses"], dtype=float)
            elif "position" in z.files and "quaternion" in z.files:
                P = np.concatenate([np.asarray(z["position"], float), np.asarray(z["quaternion"], float)], axis=1)
            else:
                raise InputError(f"{path}: no array 'poses' (T, 7) nor 'position' (T, 3) + 'quaternion' (T, 4); "
                                 f"found {z.files}")
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: could not be read as npz ({exc})") from exc
    if P.ndim != 2 or P.shape[1] != 7 or len(P) == 0:
        raise InputError(f"{path}: poses must be (T, 7) px,py,pz,qx,qy,qz,qw, got {P.shape}")
    bad = np.flatnonzero(~np.isfinite(P).all(axis=1) | ~(np.abs(np.linalg.norm(P[:, 3:], axis=1) - 1) <= QUAT_NORM_TOL))
    if bad.size:
        raise InputError(f"{path}: row {bad[0]} is not finite or its quaternion is not unit; expected finite "
                         f"px,py,pz and a unit qx,qy,qz,qw")
    return P


def load_poses(path: str | os.PathLike) -> np.ndarray:
    """(T, 7) poses ``px, py, pz, qx, qy, qz, qw`` from a CSV or npz file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: pose file not found; expected a CSV or npz of px,py,pz,qx,qy,qz,qw rows")
    if path.suffix.lower() == ".npz":
        return _parse_npz(path)
    return _parse_csv(path)


def load_scene(scene_files: tuple[str | os.PathLike, ...] = (),
               objects: tuple[tuple[str | os.PathLike, str | os.PathLike], ...] = (), up: str = "z",
               n_frames: int | None = None, held: bool = True) -> Scene:
    """A :class:`Scene` from static mesh files and ``(mesh, poses)`` pairs of moving objects.

    Static meshes are in world coordinates (identity pose); a moving object's mesh is in its own
    frame and placed per frame by its poses.  With ``n_frames`` every pose file must have that many
    rows.  Moving objects are marked ``held`` (the source carries them) unless ``held=False``.
    """
    objs: list[SceneObject] = []
    names: set[str] = set()

    def unique(stem: str) -> str:
        name, k = stem, 1
        while name in names:
            k += 1
            name = f"{stem}_{k}"
        names.add(name)
        return name

    for f in scene_files:
        v, fc = load_mesh(f, up)
        objs.append(SceneObject(unique(Path(f).stem), v, fc, identity_poses(1)))
    for mesh, poses in objects:
        v, fc = load_mesh(mesh, up)
        P = load_poses(poses)
        if n_frames is not None and len(P) != n_frames:
            raise InputError(f"{poses}: {len(P)} pose rows but the motion has {n_frames} frames; expected one "
                             f"row per frame")
        objs.append(SceneObject(unique(Path(mesh).stem), v, fc, P, held=held))
    scene = Scene(tuple(objs))
    log.info("scene: %d static meshes, %d moving objects", len(scene_files), len(objects))
    return scene


__all__ = ["MESH_SUFFIXES", "load_mesh", "load_poses", "load_scene"]
