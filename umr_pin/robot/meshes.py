"""Pinocchio geometry objects as triangle meshes (trimesh) in their parent joint's frame.

Meshes are loaded from ``GeometryObject.meshPath`` with ``meshScale``; coal primitives are
tessellated with the reference's resolutions (sphere 24 x 12, capsule 24 segments x 8 rings per
hemisphere, cylinder 24 segments with caps, box 12 triangles).  Everything is expressed in the
frame of ``GeometryObject.parentJoint``: ``v_joint = placement * v_geom``.
"""

from __future__ import annotations

import functools
import logging
import re
from pathlib import Path

import numpy as np
import trimesh

from umr_pin.conventions import yup_to_zup
from umr_pin.errors import InputError

log = logging.getLogger(__name__)


_COLLADA_UP = re.compile(rb"<up_axis>\s*([XYZ])_UP\s*</up_axis>")


def collada_up_rotation(path: str) -> np.ndarray | None:
    """Rotation (3, 3) taking a COLLADA file's declared up axis to +z, or None when it is Z_UP/absent.

    trimesh and coal both ignore ``<up_axis>``; iCub's meshes declare ``Y_UP`` and come out rotated
    (feet sideways, head in front of the neck) unless it is applied, as COLLADA viewers do.
    """
    with open(path, "rb") as fh:
        head = fh.read(4096)
    m = _COLLADA_UP.search(head)
    if not m or m.group(1) == b"Z":
        return None
    if m.group(1) == b"Y":
        return yup_to_zup()
    return np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # X_UP: x -> z


@functools.lru_cache(maxsize=512)
def _load_mesh_file(path: str) -> trimesh.Trimesh:
    """Load a mesh file once per process (DAE, STL, OBJ ...) as a single Trimesh, units as stored.

    COLLADA files are turned from their declared up axis to z up (:func:`collada_up_rotation`).
    """
    if not Path(path).is_file():
        raise InputError(f"mesh file {path} does not exist")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for broken files
        raise InputError(f"mesh file {path} could not be read ({e})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(f"mesh file {path} holds no triangles")
    if path.lower().endswith(".dae"):
        R = collada_up_rotation(path)
        if R is not None:
            loaded = trimesh.Trimesh(vertices=loaded.vertices @ R.T, faces=loaded.faces, process=False)
    return loaded


def _primitive(shape) -> trimesh.Trimesh | None:
    import coal

    if isinstance(shape, coal.Box):
        return trimesh.creation.box(extents=2.0 * np.asarray(shape.halfSide))
    if isinstance(shape, coal.Sphere):
        return trimesh.creation.uv_sphere(radius=shape.radius, count=[12, 24])
    if isinstance(shape, coal.Capsule):
        return trimesh.creation.capsule(height=2.0 * shape.halfLength, radius=shape.radius, count=[24, 16])
    if isinstance(shape, coal.Cylinder):
        return trimesh.creation.cylinder(radius=shape.radius, height=2.0 * shape.halfLength, sections=24)
    if isinstance(shape, coal.Ellipsoid):
        m = trimesh.creation.uv_sphere(radius=1.0, count=[12, 24])
        m.apply_scale(np.asarray(shape.radii))
        return m
    return None


def geometry_mesh(geom) -> trimesh.Trimesh | None:
    """The triangle mesh of one ``pin.GeometryObject`` in its parent joint's frame, or None.

    None is returned (and logged) for shapes with no surface (planes, octrees, height fields).
    """
    mesh_path = getattr(geom, "meshPath", "")
    if mesh_path and Path(mesh_path).suffix:
        base = _load_mesh_file(mesh_path)
        mesh = trimesh.Trimesh(vertices=base.vertices * np.asarray(geom.meshScale), faces=base.faces, process=False)
    else:
        mesh = _primitive(geom.geometry)
        if mesh is None:
            log.debug("geometry %s (%s) has no surface; skipped", geom.name, type(geom.geometry).__name__)
            return None
    M = geom.placement.homogeneous
    return trimesh.Trimesh(vertices=mesh.vertices @ M[:3, :3].T + M[:3, 3], faces=np.asarray(mesh.faces), process=False)


def file_bytes_hash(paths: list[str], h) -> None:
    """Feed the bytes of every file in ``paths`` (sorted, unique) into the hashlib object ``h``."""
    for p in sorted(set(paths)):
        h.update(Path(p).name.encode())  # not the full path: the hash must not depend on the machine
        h.update(Path(p).read_bytes())
