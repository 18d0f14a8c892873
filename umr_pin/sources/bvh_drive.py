"""Drive the Anny body from any BVH skeleton: a BVH file becomes a :class:`SurfaceMotion`.

Steps
    1. Read the clip, map its joints onto the cmu_mb bones (:mod:`umr_pin.sources.skeleton_map`),
       detect metres per unit and the up axis (:func:`umr_pin.sources.bvh.detect_units`) and turn the
       clip so frame 0 faces +x (:func:`umr_pin.sources.bvh.heading_alignment`).
    2. Fit the body: Anny's height phenotype is chosen so that its leg length (hip-knee-ankle, mean
       of both legs) equals the BVH skeleton's (:meth:`AnnyBody.for_height`, two proportional
       updates).  Legs, not the stature, because the feet carry the contacts and the "Head" joint
       sits at different heights in different rigs (CMU's is near the skull base, Anny's higher);
       Anny's ``proportions`` phenotype changes the leg share of the body by only about 3 %, too
       little to fit it as well.
    3. Align the rest poses.  With ``Y`` the yaw from Anny's T-pose facing (+x) to the BVH rest
       facing, every mapped bone gets ``Q_b = S_b @ Y`` where ``S_b`` is the smallest rotation taking
       the bone's direction (head to child head) in the yawed Anny T-pose onto its direction in the
       BVH rest pose (bones without a usable direction inherit their parent's ``S``).
    4. Transfer rotations: a mapped bone's world rotation change from the T-pose is the BVH bone's
       world rotation change from its rest, composed with the alignment:
       ``dR_b(t) = W_b(t) @ W_b_rest^T @ Q_b`` (world frame; BVH rest world rotations are I, or
       ``W_b(k)`` when a reference frame ``k`` is chosen, ``BvhDriveSettings.rest_frame``).  Unmapped
       bones follow their parent.  Local rotations follow as ``L_b = dR_parent^T dR_b``.
    5. Root: the Anny Hips head follows the BVH hips, scaled by the leg-length ratio (Anny / BVH)
       so the feet move as far as the skeleton's do; the clip is then put on the floor from its
       lowest surface point over the clip and centred so frame 0's hips are above the origin.

Memory: poses are computed per requested chunk straight from the BVH channels (forward kinematics,
transfer, skinning), so a long clip's rotations are never held for every frame at once.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from umr_pin.errors import InputError
from umr_pin.sources import bvh as bvh_io
from umr_pin.sources.anny_body import AnnyBody, lazy_anny_surface_motion
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources.skeleton_map import SkeletonMapping, map_skeleton

logger = logging.getLogger(__name__)

#: Child bone defining each cmu_mb bone's direction (bones absent here inherit their parent's alignment).
DIRECTION_CHILD: dict[str, str] = {
    "LowerBack": "Spine", "Spine": "Spine1", "Spine1": "Neck", "Neck": "Neck1", "Neck1": "Head",
}
for _side, _s in (("Left", "L"), ("Right", "R")):
    DIRECTION_CHILD.update({
        f"{_s}HipJoint": f"{_side}UpLeg", f"{_side}UpLeg": f"{_side}Leg", f"{_side}Leg": f"{_side}Foot",
        f"{_side}Foot": f"{_side}ToeBase", f"{_side}Shoulder": f"{_side}Arm", f"{_side}Arm": f"{_side}ForeArm",
        f"{_side}ForeArm": f"{_side}Hand", f"{_side}Hand": f"{_side}FingerBase",
        f"{_side}FingerBase": f"{_side}HandFinger1",
    })
#: Bone directions shorter than this share of the body height carry no usable direction.
MIN_BONE_SHARE = 0.01
#: Frames posed to find the clip's lowest surface point: about this many per second.
FLOOR_SAMPLE_FPS = 30.0


@dataclass(frozen=True)
class BvhDriveSettings:
    """Options of :func:`bvh_surface_motion`.

    Attributes:
        fit_height: fit Anny's height phenotype to the skeleton (else the default body).
        phenotype: other phenotype values (gender, muscle ...), default 0.5 each.
        floor_sample_fps: frames per second sampled when searching the clip's lowest surface point.
        rest_frame: align Anny's T-pose with this frame of the clip instead of the file's rest pose
            (every channel zero); for files whose rest pose is not a usable standing pose.
    """

    fit_height: bool = True
    phenotype: Mapping[str, float] | None = None
    floor_sample_fps: float = FLOOR_SAMPLE_FPS
    rest_frame: int | None = None


def _smallest_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking direction ``a`` (3,) onto direction ``b`` (3,)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        perp /= np.linalg.norm(perp)
        return 2.0 * np.outer(perp, perp) - np.eye(3)  # half turn about an axis perpendicular to a
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / s**2)


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _facing(positions: Mapping[str, np.ndarray]) -> float:
    """Yaw (rad) of the forward direction ``left x up`` with ``left = LeftUpLeg - RightUpLeg``."""
    left = positions["LeftUpLeg"] - positions["RightUpLeg"]
    fwd = np.cross(left, [0.0, 0.0, 1.0])
    return float(np.arctan2(fwd[1], fwd[0]))


def _leg_length(positions: Mapping[str, np.ndarray]) -> float:
    """Mean hip-to-knee-to-ankle length of both legs (metres)."""
    total = 0.0
    for side in ("Left", "Right"):
        up, knee, ankle = (positions[f"{side}{n}"] for n in ("UpLeg", "Leg", "Foot"))
        total += np.linalg.norm(knee - up) + np.linalg.norm(ankle - knee)
    return total / 2.0


def _rest_positions(body: AnnyBody) -> dict[str, np.ndarray]:
    return {n: body.rest_world[i, :3, 3] for i, n in enumerate(body.bone_names)}


def fit_body_to_legs(leg_length: float, phenotype: Mapping[str, float] | None = None,
                     start: AnnyBody | None = None, updates: int = 2) -> AnnyBody:
    """The Anny body whose leg length (metres, hip-knee-ankle) matches ``leg_length``, by scaling the
    body height in proportion (``updates`` times; each body is cached, so a repeat is cheap)."""
    body = AnnyBody.load(phenotype) if start is None else start
    for _ in range(updates):
        target = round(body.height * leg_length / _leg_length(_rest_positions(body)), 3)
        if abs(target - body.height) < 1e-3:
            break
        body = AnnyBody.for_height(target, phenotype)
    return body


def rest_alignment(body: AnnyBody, bvh_rest: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per mapped cmu_mb bone, the alignment ``Q_b`` (3, 3) of step 3 (module docstring).

    Args:
        body: the Anny body.
        bvh_rest: canonical bone name -> BVH rest-pose joint position (3,), world frame, metres.
    """
    anny_rest = _rest_positions(body)
    Y = _yaw(_facing(bvh_rest) - _facing(anny_rest))
    min_len = MIN_BONE_SHARE * body.height
    S: dict[str, np.ndarray] = {}
    for b, name in enumerate(body.bone_names):
        parent = body.parents[b]
        inherited = np.eye(3) if parent < 0 else S[body.bone_names[parent]]
        child = DIRECTION_CHILD.get(name)
        S[name] = inherited
        if child is None or name not in bvh_rest or child not in bvh_rest:
            continue
        d_bvh = bvh_rest[child] - bvh_rest[name]
        d_anny = Y @ (anny_rest[child] - anny_rest[name])
        if np.linalg.norm(d_bvh) < min_len or np.linalg.norm(d_anny) < min_len:
            continue
        S[name] = _smallest_rotation(d_anny, d_bvh)
    return {name: S[name] @ Y for name in body.bone_names}


def drive_arrays(body: AnnyBody, world_rotations: Mapping[str, np.ndarray], hips_position: np.ndarray,
                 alignment: Mapping[str, np.ndarray], root_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, B, 3, 3) and root translations (T, 3) of the driven body (steps 4-5,
    before the floor shift).

    Args:
        world_rotations: canonical bone -> (T, 3, 3) BVH world rotations (rest = I), world frame.
        hips_position: (T, 3) BVH hips joint positions, world frame, metres.
        alignment: output of :func:`rest_alignment`.
        root_scale: factor applied to the hips trajectory (leg-length ratio Anny / BVH).
    """
    T = len(hips_position)
    B = body.n_bones
    dR = np.empty((T, B, 3, 3))
    L = np.empty_like(dR)
    for b, name in enumerate(body.bone_names):
        p = body.parents[b]
        if name in world_rotations:
            dR[:, b] = world_rotations[name] @ alignment[name]
        else:
            dR[:, b] = alignment[name] if p < 0 else dR[:, p]
        L[:, b] = dR[:, b] if p < 0 else np.swapaxes(dR[:, p], -1, -2) @ dR[:, b]
    return L, root_scale * np.asarray(hips_position, dtype=float)


#: Frames re-posed in full after the hull-vertex search for the lowest point.
FLOOR_REFINE_FRAMES = 16


def _lowest_point(body: AnnyBody, drive, n_frames: int, stride: int) -> float:
    """Lowest surface z over every ``stride``-th frame: hull vertices of every frame first, then the
    :data:`FLOOR_REFINE_FRAMES` lowest frames posed in full (about 4x cheaper than posing all)."""
    sample = np.arange(0, n_frames, stride)
    hull = body.hull_vertex_ids()
    per_frame = np.concatenate([body.pose_local(*drive(c), vertex_ids=hull)[..., 2].min(axis=1)
                                for c in np.array_split(sample, max(1, len(sample) // 64))])
    best = sample[np.argsort(per_frame)[:FLOOR_REFINE_FRAMES]]
    return float(body.pose_local(*drive(best))[..., 2].min())


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def bvh_surface_motion(path: str | os.PathLike, unit: float | None = None, up: str | None = None,
                       settings: BvhDriveSettings = BvhDriveSettings(),
                       body: AnnyBody | None = None) -> SurfaceMotion:
    """The Anny body driven by the BVH file at ``path``, as a :class:`SurfaceMotion`.

    Args:
        path: a BVH file of any supported skeleton family (CMU, LAFAN1, Mixamo, keyword fallback).
        unit: metres per file unit (default: detected from the skeleton's stature).
        up: the file's up axis ('y', 'z', '-y' ...; default: detected).
        settings: body fit and floor options.
        body: use this body instead of fitting one (``settings.fit_height`` is then ignored).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"BVH file {path} does not exist")
    clip = bvh_io.read_bvh(path)
    mapping: SkeletonMapping = map_skeleton(clip.names, source=str(path))
    mpu, up_axis = bvh_io.detect_units(clip, mapping, unit=unit, up=up)
    heading = bvh_io.heading_alignment(clip, mapping, up_axis)
    index = {c: clip.index(s) for c, s in mapping.canonical_to_source.items()}

    k = settings.rest_frame
    if k is None:
        rest_p = clip.rest_world_positions(mpu, up_axis, heading)
        reference = None
    elif 0 <= k < clip.n_frames:
        rest_p, ref_rot = clip.to_world([k], mpu, up_axis, heading)
        rest_p, reference = rest_p[0], np.swapaxes(ref_rot[0], -1, -2)  # W(t) W(k)^T: change from frame k
    else:
        raise InputError(f"{path}: rest_frame {k} is outside the clip's frames 0..{clip.n_frames - 1}")
    bvh_rest = {c: rest_p[j] for c, j in index.items()}
    if body is None:
        body = AnnyBody.load(settings.phenotype)
        if settings.fit_height:
            body = fit_body_to_legs(_leg_length(bvh_rest), settings.phenotype, body)
    anny_rest = _rest_positions(body)
    alignment = rest_alignment(body, bvh_rest)
    root_scale = float(_leg_length(anny_rest) / _leg_length(bvh_rest))
    shift = np.zeros(3)

    def drive(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        positions, rotations = clip.to_world(ids, mpu, up_axis, heading)
        if reference is not None:
            rotations = rotations @ reference
        world_rot = {c: rotations[:, j] for c, j in index.items()}
        L, root = drive_arrays(body, world_rot, positions[:, index["Hips"]], alignment, root_scale)
        return L, root - shift

    # floor and centre: lowest surface point over (a sample of) the clip on z = 0, frame 0 above the origin
    shift[2] = _lowest_point(body, drive, clip.n_frames, max(1, round(clip.fps / settings.floor_sample_fps)))
    start = drive(np.array([0]))[1][0]
    shift[:2] = start[:2]

    provenance = {"path": str(path), "format": "bvh", "hash": _file_hash(path), "skeleton_family": mapping.family,
                  "metres_per_unit": float(mpu), "up_axis": up_axis, "rest_frame": k, "root_scale": float(root_scale)}
    logger.info("%s: %s skeleton, %.4g m/unit, up %s, body height %.3f m, root scale %.3f", path,
                mapping.family, mpu, up_axis, body.height, root_scale)
    return lazy_anny_surface_motion(body, drive, clip.n_frames, fps=clip.fps, provenance=provenance)


__all__ = ["DIRECTION_CHILD", "BvhDriveSettings", "bvh_surface_motion", "drive_arrays", "fit_body_to_legs", "rest_alignment"]
