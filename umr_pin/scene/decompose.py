"""Convex parts of environment meshes, for coal distance queries.

coal's signed distances (GJK/EPA) need convex shapes; a concave object (a chair, stairs) queried
through its convex hull would fill its hollows, so it is split first:

1. a mesh that is already convex (trimesh ``is_convex``, e.g. a box) is one part, its hull;
2. otherwise CoACD (``pip install coacd``; approximate convex decomposition with a concavity
   ``threshold``, the reference's ``hsi_hoi.object`` choice) when it imports;
3. else V-HACD through trimesh (``trimesh.decomposition.convex_decomposition``, package ``vhacdx``);
4. else the convex hull, with a logged warning (hollows are filled: contacts inside them are lost).

Parts are vertex arrays (P, 3) in the object frame; :mod:`umr_pin.scene.geometry` turns them into
``coal.Convex`` hulls.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from umr_pin.errors import InputError
from umr_pin.scene.objects import Scene, SceneObject

log = logging.getLogger(__name__)

#: CoACD concavity threshold (its default 0.05: relative to the bounding-box diagonal).
COACD_THRESHOLD = 0.05
#: Methods accepted by :func:`convex_parts`.
METHODS = ("auto", "coacd", "vhacd", "hull")


def _hull(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    import trimesh

    return [np.asarray(trimesh.Trimesh(vertices, faces, process=False).convex_hull.vertices, dtype=float)]


def _coacd(vertices: np.ndarray, faces: np.ndarray, threshold: float, seed: int) -> list[np.ndarray]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(vertices, float), np.asarray(faces, np.int64)),
                            threshold=threshold, seed=seed)
    return [np.asarray(p[0], dtype=float) for p in parts]


def _vhacd(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    import trimesh

    parts = trimesh.decomposition.convex_decomposition(trimesh.Trimesh(vertices, faces, process=False))
    parts = parts if isinstance(parts, list) else [parts]
    return [np.asarray(p["vertices"] if isinstance(p, dict) else p.vertices, dtype=float) for p in parts]


def available_method() -> str:
    """The decomposition :func:`convex_parts` uses with ``method="auto"``: coacd, vhacd or hull."""
    try:
        import coacd  # noqa: F401

        return "coacd"
    except ImportError:
        pass
    try:
        import vhacdx  # noqa: F401

        return "vhacd"
    except ImportError:
        return "hull"


def convex_parts(vertices: np.ndarray, faces: np.ndarray, method: str = "auto", threshold: float = COACD_THRESHOLD,
                 seed: int = 0, name: str = "mesh") -> list[np.ndarray]:
    """Convex parts (list of (P_k, 3) vertex arrays, the mesh's frame) of a triangle mesh.

    A convex mesh gives its hull whatever ``method``; see the module docstring for the order.
    """
    import trimesh

    if method not in METHODS:
        raise InputError(f"convex decomposition method must be one of {METHODS}, got {method!r}")
    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=True)
    if mesh.is_convex or method == "hull":
        return _hull(mesh.vertices, mesh.faces)
    chosen = available_method() if method == "auto" else method
    try:
        if chosen == "coacd":
            parts = _coacd(mesh.vertices, mesh.faces, threshold, seed)
        elif chosen == "vhacd":
            parts = _vhacd(mesh.vertices, mesh.faces)
        else:
            parts = []
    except ImportError:
        if method != "auto":
            raise InputError(f"{name}: convex decomposition {method!r} is not installed; install it "
                             f"(pip install coacd / vhacdx) or use method 'hull'") from None
        parts = []
    parts = [p for p in parts if len(p) >= 4]
    if not parts:
        log.warning("%s: concave mesh without a convex decomposition (install coacd); using its convex hull, "
                    "which fills its hollows", name)
        return _hull(mesh.vertices, mesh.faces)
    log.info("%s: %d convex parts (%s)", name, len(parts), chosen)
    return parts


def with_convex_parts(scene: Scene, method: str = "auto", threshold: float = COACD_THRESHOLD) -> Scene:
    """The scene with every object's ``parts`` filled (objects that already have parts are kept).

    Decompose before scaling or after: the parts scale with the object (:meth:`SceneObject.scaled`).
    """
    out: list[SceneObject] = []
    for o in scene.objects:
        if o.parts:
            out.append(o)
            continue
        parts = convex_parts(o.vertices, o.faces, method, threshold, name=o.name)
        out.append(replace(o, parts=tuple(parts)))
    return Scene(tuple(out))


__all__ = ["COACD_THRESHOLD", "METHODS", "available_method", "convex_parts", "with_convex_parts"]
