"""The canonical frame in which Stage I compares a human and a robot cloud.

Both clouds live in the project's world frame (:mod:`umr_pin.conventions`: z up, facing +x, metres).
Each is then expressed relative to an anatomical centre and divided by its own height::

    p_canonical = R (p - c) / h

* ``R`` (3, 3) rotates the body into the canonical frame (identity for a body that already stands
  z up facing +x, as the template and the robot T-pose do by convention).
* ``c`` (3,) metres: the pelvis of that body, given by the caller (the human's from its segments via
  :func:`pelvis_center_from_segments`, the robot's from its pelvis link), so both clouds are centred at
  the same anatomical height. No per-robot ratios.
* ``h`` metres: the body's height, the z extent of its *full mesh* vertices (not of the samples).

Height fallback. The reference (UMR section 1.6) replaces the up extent by the largest extent when the
up extent is below 0.6 of it. For a body that stands z up this never triggers (a T-pose's arm span is
about its height); it only hides a body given in the wrong frame. We therefore always use the z
extent and raise :class:`~umr_pin.errors.InputError` when it is below ``0.6`` of the largest
horizontal extent, which names the likely cause (the mesh is not z up) instead of silently scaling.

The reference sorts the human template points lexicographically by (up, forward, left) so that slot
``i`` has a stable meaning; :func:`template_order` gives that order in our frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from umr_pin.conventions import UP_AXIS
from umr_pin.errors import InputError
from umr_pin.sources.segments import INDEX

#: Below this ratio of up extent to the largest horizontal extent, a body is taken to be lying down.
MIN_UPRIGHT_RATIO = 0.6


def body_height(vertices: np.ndarray, name: str = "mesh") -> float:
    """Height h = max z - min z of the (V, 3) vertices, metres; raises if the body does not stand z up."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise InputError(f"{name}: vertices must be a non-empty (V, 3) array, got {v.shape}")
    extent = v.max(axis=0) - v.min(axis=0)
    height = float(extent[UP_AXIS])
    horizontal = float(np.delete(extent, UP_AXIS).max())
    if not height > 0 or height < MIN_UPRIGHT_RATIO * horizontal:
        raise InputError(
            f"{name}: its z extent {height:.3f} m is below {MIN_UPRIGHT_RATIO} x its largest horizontal "
            f"extent {horizontal:.3f} m; expected a body standing z up (world frame of umr_pin.conventions)")
    return height


@dataclass(frozen=True)
class CanonicalFrame:
    """``p_canonical = R (p - center) / scale`` (see the module docstring).

    Attributes:
        center: (3,) metres, the anatomical centre (pelvis) in the input frame.
        scale: metres, the body's height.
        rotation: (3, 3) rotation from the input frame to the canonical frame.
    """

    center: np.ndarray
    scale: float
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.isfinite(c).all():
            raise InputError(f"canonical centre must be a finite 3-vector, got {self.center!r}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"canonical scale (body height) must be positive, got {self.scale}")
        R = np.asarray(self.rotation, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError("canonical rotation must be a (3, 3) proper rotation matrix")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "rotation", R)

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, center: np.ndarray, rotation: np.ndarray | None = None,
                  name: str = "mesh") -> CanonicalFrame:
        """Frame of a body whose full mesh is ``vertices`` (V, 3) and whose pelvis is ``center`` (3,)."""
        R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        v = np.asarray(vertices, dtype=float)
        return cls(center=np.asarray(center, dtype=float), scale=body_height(v @ R.T, name), rotation=R)

    def to_canonical(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) points in the input frame -> canonical (height-normalised) frame."""
        return (np.asarray(points, dtype=float) - self.center) @ self.rotation.T / self.scale

    def from_canonical(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) canonical points -> the input frame, metres."""
        return np.asarray(points, dtype=float) * self.scale @ self.rotation + self.center

    def rotate_normals(self, normals: np.ndarray) -> np.ndarray:
        """(..., 3) unit normals in the input frame -> canonical frame (rotation only)."""
        return np.asarray(normals, dtype=float) @ self.rotation.T


def pelvis_center_from_segments(template: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Pelvis centre (3,) metres of a human template: the mean of its ``hips``-segment vertices.

    Args:
        template: (V, 3) T-pose vertices, world frame.
        labels: (V,) int segment labels into :data:`umr_pin.sources.segments.SEGMENTS`.
    """
    t = np.asarray(template, dtype=float)
    lab = np.asarray(labels)
    if lab.shape != (len(t),):
        raise InputError(f"segment labels must be ({len(t)},) for the template, got {lab.shape}")
    hips = lab == INDEX["hips"]
    if not hips.any():
        raise InputError("segment labels hold no 'hips' vertex; cannot place the pelvis centre")
    return t[hips].mean(axis=0)


def template_order(points: np.ndarray) -> np.ndarray:
    """(N,) permutation sorting canonical points by (up, forward, left): the reference's ``y_z_x``.

    The reference sorts in the SMPL frame (x left, y up, z forward) by y, then z, then x; in our frame
    (x forward, y left, z up) that is z, then x, then y.
    """
    p = np.asarray(points, dtype=float)
    return np.lexsort((p[:, 1], p[:, 0], p[:, UP_AXIS])).astype(np.int64)


def proportional_warp(points: np.ndarray, human: tuple[float, float], robot: tuple[float, float]) -> np.ndarray:
    """Piecewise-linear vertical warp of canonical human points onto the robot's proportions.

    In the canonical frame both bodies have height 1 and their pelvis at z = 0, but the pelvis sits
    at another fraction of the height (Anny 0.51, G1 0.60, Talos 0.62): feet would meet shins.  With
    the human's floor and top at ``human = (f_h, t_h)`` (canonical z, f_h < 0 < t_h) and the robot's at
    ``robot = (f_r, t_r)``, ``z' = z f_r / f_h`` below the pelvis and ``z' = z t_r / t_h`` above, so
    floor meets floor, pelvis meets pelvis and top meets top.  x and y are unchanged.

    Args:
        points: (..., 3) canonical human points.
        human, robot: (floor, top) canonical z of each body.
    """
    (fh, th), (fr, tr) = human, robot
    if not (fh < 0 < th and fr < 0 < tr):
        raise InputError(f"proportional_warp: floors must lie below and tops above the pelvis, got {human}, {robot}")
    out = np.array(points, dtype=float, copy=True)
    z = out[..., 2]
    out[..., 2] = np.where(z < 0, z * (fr / fh), z * (tr / th))
    return out
