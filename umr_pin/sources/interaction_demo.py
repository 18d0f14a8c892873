"""Built-in interaction demos: the Anny body steps onto a box, sits on a box, carries a box.

Authored like :mod:`umr_pin.sources.demo` (keyframes of per-bone world rotation changes on the
``cmu_mb`` rig, slerped per bone, feet kept flat, stance feet locked horizontally), plus a support
height per stance interval: during stance the foot's sole rests on its support (the floor z = 0 or
the box top), so the root height is

    z_root(t) = z_rest + mean over stance feet f of (h_f(t) - min_z sole_f(t))

(with no foot in stance, interpolated).  Scenes are placed from the authored motion, so the contact
is exact in the source:

``step_box``  (4.8 s) the right foot steps onto a 0.15 m box, the left joins, both stand on it, then
    the body steps back down backwards (left first).  The box spans the on-box footprints (5 cm margin).
``sit_box``   (4.0 s) standing in front of a box, the body sits down on it and stands up again.  The
    box top is the lowest buttock/thigh point above it in the sitting pose; it reaches from 0.3 m
    behind the hip joint to 0.2 m in front of it (under the thighs).
``carry_box`` (3.6 s) four steps forward holding a box between the hands.  The box (0.3 m deep,
    0.25 m high) is as wide as the gap between the palms' inner surfaces; its pose per frame is the
    midpoint of the two inner hand points, turned with the pelvis yaw (the object follows the hands).

Each demo returns an :class:`InteractionDemo`: the surface motion, its :class:`~umr_pin.scene.Scene`
(human size, world frame) and per-frame masks of the source contacts (stance on the box, sitting,
holding).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation, Slerp

from umr_pin.conventions import matrix_to_quat_xyzw
from umr_pin.errors import InputError
from umr_pin.scene.objects import Scene, SceneObject, box_mesh, identity_poses
from umr_pin.sources.anny_body import AnnyBody, anny_surface_motion
from umr_pin.sources.demo import (  # the shared authoring helpers of the built-in demo
    ARM_DOWN_L,
    ARM_DOWN_R,
    Key,
    _arms,
    _flat_feet,
    _key_locals,
    _legs,
    _sole_vertices,
    rot,
)
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources.segments import INDEX

#: Frames per second of the demos.
FPS = 30.0
#: Height of the step box (m, human size).
STEP_HEIGHT = 0.15
#: Time stretch of ``step_box`` (1: 4.8 s).
STEP_PACE = 1.0
#: Margin of the step box around the on-box footprints (m).
FOOT_MARGIN = 0.05
#: Size of the carried box along the heading and vertically (m).
CARRY_DEPTH, CARRY_HEIGHT = 0.3, 0.25
#: Seat box of ``sit_box`` around the sitting hip joint: behind it and in front of it (m, under the thighs).
SEAT_BEHIND, SEAT_FRONT = 0.3, 0.2
#: Names of the demos.
NAMES = ("step_box", "sit_box", "carry_box")


@dataclass(frozen=True)
class InteractionDemo:
    """A built-in interaction clip.

    Attributes:
        name: one of :data:`NAMES`.
        motion: the source surface motion (30 fps).
        scene: the box, human size, world frame (static, or moving for ``carry_box``).
        contact: (T,) bool, frames where the source touches the box (stance on it, sitting, holding).
        stance: per foot side ("Left", "Right"): (T,) bool stance mask and (T,) support height (m).
    """

    name: str
    motion: SurfaceMotion
    scene: Scene
    contact: np.ndarray
    stance: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------ authoring
def _stance(spans: dict, times: np.ndarray) -> dict:
    """Per side: (mask (T,), yaw (T,) rad, support height (T,) m) from ``(t0, t1, height)`` spans."""
    half = 0.5 / FPS
    out = {}
    for side, sp in spans.items():
        mask = np.zeros(len(times), bool)
        h = np.zeros(len(times))
        for t0, t1, height in sp:
            m = (times >= t0 - half) & (times <= t1 + half)
            mask |= m
            h[m] = height
        out[side] = (mask, np.zeros(len(times)), h)
    return out


def _slerp_keys(body: AnnyBody, keys: list[Key], times: np.ndarray) -> np.ndarray:
    key_t = np.array([k.time for k in keys])
    key_L = np.stack([_key_locals(body, k) for k in keys])
    L = np.empty((len(times), body.n_bones, 3, 3))
    for b in range(body.n_bones):
        L[:, b] = Slerp(key_t, Rotation.from_matrix(key_L[:, b]))(times).as_matrix()
    return L


def _root(body: AnnyBody, L: np.ndarray, feet: dict) -> np.ndarray:
    """(T, 3) root positions: stance feet locked horizontally, their soles on their support heights."""
    T = len(L)
    p0 = np.tile(body.rest_world[0, :3, 3], (T, 1))
    verts = body.pose_local(L, p0)
    soles = {s: verts[:, _sole_vertices(body, s)] for s in feet}
    xy = {s: v[:, :, :2].mean(axis=1) for s, v in soles.items()}
    low = {s: v[:, :, 2].min(axis=1) for s, v in soles.items()}
    offset = np.zeros((T, 3))
    have_z = np.zeros(T, bool)
    locks: dict[str, np.ndarray] = {}
    for i in range(T):
        on = [s for s in feet if feet[s][0][i]]
        if on:
            offset[i, 2] = np.mean([feet[s][2][i] - low[s][i] for s in on])
            have_z[i] = True
        keep = [s for s in locks if feet[s][0][i]]
        locks = {s: locks[s] for s in keep}
        if keep:
            offset[i, :2] = np.mean([locks[s] - xy[s][i] for s in keep], axis=0)
        elif i > 0:
            offset[i, :2] = offset[i - 1, :2]
        for s in on:
            if s not in locks:
                locks[s] = xy[s][i] + offset[i, :2]
    if not have_z.all():
        offset[~have_z, 2] = np.interp(np.flatnonzero(~have_z), np.flatnonzero(have_z), offset[have_z, 2])
    return p0 + offset


def _author(body: AnnyBody, keys: list[Key], spans: dict, duration: float):
    times = np.arange(round(duration * FPS) + 1) / FPS
    feet = _stance(spans, times)
    L = _flat_feet(body, _slerp_keys(body, keys, times), {s: (m, y) for s, (m, y, _) in feet.items()})
    return L, _root(body, L, feet), feet, times


def _sole_gap(body: AnnyBody, key: Key) -> float:
    """Right sole height minus left sole height (m) of one key (root at rest, flat feet not applied)."""
    flat = {s: (np.ones(1, bool), np.zeros(1)) for s in ("Left", "Right")}
    L = _flat_feet(body, _key_locals(body, key)[None], flat)
    v = body.pose_local(L, body.rest_world[0, :3, 3][None])[0]
    return float(v[_sole_vertices(body, "Right"), 2].min() - v[_sole_vertices(body, "Left"), 2].min())


def _step_key(body: AnnyBody, t: float, height: float, back: float = 12.0, arms=None) -> Key:
    """Double support across the box edge: the right (front) foot ``height`` higher than the left.

    Left leg straight, ``back`` degrees behind; right shank vertical; the right thigh pitch is solved
    (brentq) so the sole heights differ by ``height``.
    """
    arms = arms or _arms(ARM_DOWN_L, ARM_DOWN_R, 20, 20)

    def key(a: float) -> Key:
        return Key(t, 0.0, {**_legs(-back, -back, a, 0.0), **arms, "LowerBack": rot("y", 8)})

    a = brentq(lambda a: _sole_gap(body, key(a)) - height, 5.0, 85.0, xtol=1e-4)
    return key(a)


def _swing(t: float, left_stance: bool, lift: float, knee: float) -> Key:
    legs = _legs(0, 0, lift, lift - knee) if left_stance else _legs(lift, lift - knee, 0, 0)
    return Key(t, 0.0, {**legs, **_arms(ARM_DOWN_L, ARM_DOWN_R, 25, 25), "LowerBack": rot("y", 8)})


def _stand(t: float, **extra) -> Key:
    return Key(t, 0.0, {**_legs(0, 0, 0, 0), **_arms(ARM_DOWN_L, ARM_DOWN_R), **extra})


def _box_object(name: str, lo: np.ndarray, hi: np.ndarray) -> SceneObject:
    v, f = box_mesh(hi - lo)
    P = identity_poses(1)
    P[0, :3] = 0.5 * (lo + hi)
    return SceneObject(name, v, f, P)


# ---------------------------------------------------------------------------------------- demos
def step_box(body: AnnyBody, pace: float = STEP_PACE) -> InteractionDemo:
    """Step onto a box and back down (see the module docstring); ``pace`` stretches the timing."""
    H, k = STEP_HEIGHT, float(pace)
    up = _step_key(body, 1.2 * k, H)
    keys = [_stand(0.0), _stand(0.5 * k), _swing(0.85 * k, True, 60.0, 110.0), up,
            _swing(1.55 * k, False, 65.0, 120.0), _stand(1.9 * k), _stand(2.8 * k),
            _swing(3.15 * k, False, 55.0, 110.0), Key(3.5 * k, 0.0, up.pose),
            _swing(3.85 * k, True, 60.0, 110.0), _stand(4.2 * k), _stand(4.8 * k)]
    spans = {"Left": ((0.0, 1.2 * k, 0.0), (1.9 * k, 2.8 * k, H), (3.5 * k, 4.8 * k, 0.0)),
             "Right": ((0.0, 0.5 * k, 0.0), (1.2 * k, 3.5 * k, H), (4.2 * k, 4.8 * k, 0.0))}
    L, p, feet, _times = _author(body, keys, spans, 4.8 * k)
    # the box spans the on-box footprints
    on_box = {s: feet[s][0] & (feet[s][2] > 0) for s in feet}
    foot_xy = []
    for s in feet:
        ids = np.flatnonzero(on_box[s])
        v = body.pose_local(L[ids], p[ids])[:, _sole_vertices(body, s)]
        foot_xy.append(v[:, :, :2].reshape(-1, 2))
    xy = np.concatenate(foot_xy)
    lo = np.array([*(xy.min(axis=0) - FOOT_MARGIN), 0.0])
    hi = np.array([*(xy.max(axis=0) + FOOT_MARGIN), H])
    contact = on_box["Left"] | on_box["Right"]
    motion = anny_surface_motion(body, L, p, FPS, {"path": "builtin:step_box", "format": "demo"})
    return InteractionDemo("step_box", motion, Scene((_box_object("box", lo, hi),)), contact,
                           {s: (feet[s][0], feet[s][2]) for s in feet})


def _sit_key(t: float) -> Key:
    back = {"Hips": rot("y", 25), "LowerBack": rot("y", 20), "Spine": rot("y", 15), "Spine1": rot("y", 10)}
    arms = _arms(rot("xy", -80, -30), rot("xy", 80, -30), 40, 40)
    return Key(t, 0.0, {**back, **_legs(88, 5, 88, 5), **arms})


def sit_box(body: AnnyBody) -> InteractionDemo:
    """Sit down on a box and stand up (see the module docstring)."""
    keys = [_stand(0.0), _stand(0.5), _sit_key(1.5), _sit_key(2.5), _stand(3.5), _stand(4.0)]
    spans = {"Left": ((0.0, 4.0, 0.0),), "Right": ((0.0, 4.0, 0.0),)}
    L, p, feet, times = _author(body, keys, spans, 4.0)
    sit = (times >= 1.5 - 0.5 / FPS) & (times <= 2.5 + 0.5 / FPS)
    mid = int(np.flatnonzero(sit)[len(np.flatnonzero(sit)) // 2])
    v = body.pose_local(L[mid:mid + 1], p[mid:mid + 1])[0]
    seg = body.segment_labels()
    seat = np.isin(seg, [INDEX["hips"], INDEX["leftUpLeg"], INDEX["rightUpLeg"]])
    hip = body.joint_positions(L[mid:mid + 1], p[mid:mid + 1])[0, body.bone_index("Hips")]
    lo = np.array([hip[0] - SEAT_BEHIND, hip[1] - 0.25, 0.0])
    front = hip[0] + SEAT_FRONT
    under = seat & (v[:, 0] > lo[0]) & (v[:, 0] < front)
    hi = np.array([front, hip[1] + 0.25, float(v[under, 2].min())])
    motion = anny_surface_motion(body, L, p, FPS, {"path": "builtin:sit_box", "format": "demo"})
    return InteractionDemo("sit_box", motion, Scene((_box_object("box", lo, hi),)), sit,
                           {s: (feet[s][0], feet[s][2]) for s in feet})


def _aim(y_dir, z_dir) -> np.ndarray:
    """Rotation (3, 3) taking the bone axis e_y to ``y_dir`` and e_z to ``z_dir`` (orthogonalised)."""
    y = np.asarray(y_dir, float) / np.linalg.norm(y_dir)
    z = np.asarray(z_dir, float) - np.dot(z_dir, y) * y
    z /= np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


def _hold_pose() -> dict:
    """Holding pose: upper arms forward-down, forearms forward and slightly up, palms (the T-pose's
    -z side of the hand) turned towards the midline; the right arm mirrors the left (T-pose arm
    directions +y and -y)."""
    up_l, fore_l = np.array([0.45, 0.15, -0.85]), np.array([1.0, 0.0, 0.1])
    mirror = np.array([1.0, -1.0, 1.0])
    return {"LeftArm": _aim(up_l, [0.0, 0.0, 1.0]), "LeftForeArm": _aim(fore_l, [0.0, 1.0, 0.0]),
            "RightArm": _aim(-up_l * mirror, [0.0, 0.0, 1.0]), "RightForeArm": _aim(-fore_l * mirror, [0.0, -1.0, 0.0])}


HOLD = _hold_pose()


def _hand_points(body: AnnyBody, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) inner points of the left and right hands: per frame the hand vertex with the smallest
    |y| (nearest the midline plane; the clip walks along +x), the surface that touches the box side."""
    seg = body.segment_labels()
    lh, rh = np.flatnonzero(seg == INDEX["leftHand"]), np.flatnonzero(seg == INDEX["rightHand"])
    out = []
    for ids, sign in ((lh, 1.0), (rh, -1.0)):
        y = V[:, ids, 1] * sign
        k = np.argmin(y, axis=1)
        out.append(V[np.arange(len(V)), ids[k]])
    return out[0], out[1]


def carry_box(body: AnnyBody) -> InteractionDemo:
    """Walk four steps holding a box between the hands (see the module docstring)."""
    def walk(t, legs):
        return Key(t, 0.0, {**legs, **HOLD})
    keys = [walk(0.0, _legs(0, 0, 0, 0)), walk(0.4, _legs(0, 0, 0, 0)), walk(0.75, _legs(30, -30, 0, 0)),
            walk(1.1, _legs(18, 18, -18, -18)), walk(1.45, _legs(0, 0, 30, -30)),
            walk(1.8, _legs(-18, -18, 18, 18)), walk(2.15, _legs(30, -30, 0, 0)),
            walk(2.5, _legs(18, 18, -18, -18)), walk(2.85, _legs(0, 0, 30, -30)),
            walk(3.2, _legs(0, 0, 0, 0)), walk(3.6, _legs(0, 0, 0, 0))]
    spans = {"Left": ((0.0, 0.4, 0.0), (1.1, 1.8, 0.0), (2.5, 3.6, 0.0)),
             "Right": ((0.0, 1.1, 0.0), (1.8, 2.5, 0.0), (3.2, 3.6, 0.0))}
    L, p, feet, times = _author(body, keys, spans, 3.6)
    V = body.pose_local(L, p)
    left, right = _hand_points(body, V)
    width = float(np.median(left[:, 1] - right[:, 1]))
    centre = 0.5 * (left + right)
    # heading: yaw of the pelvis (Hips world rotation change)
    dR = body.world_rotation_changes(body.forward_kinematics(L, p))[:, body.bone_index("Hips")]
    yaw = np.arctan2(dR[:, 1, 0], dR[:, 0, 0])
    Rz = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    P = np.concatenate([centre, matrix_to_quat_xyzw(Rz)], axis=1)
    v, f = box_mesh(np.array([CARRY_DEPTH, width, CARRY_HEIGHT]))
    box = SceneObject("box", v, f, P, held=True)
    motion = anny_surface_motion(body, L, p, FPS, {"path": "builtin:carry_box", "format": "demo"})
    return InteractionDemo("carry_box", motion, Scene((box,)), np.ones(len(times), bool),
                           {s: (feet[s][0], feet[s][2]) for s in feet})


def interaction_demo(name: str, body: AnnyBody | None = None) -> InteractionDemo:
    """The built-in interaction demo ``name`` (one of :data:`NAMES`) on the default Anny body unless
    ``body`` is given."""
    makers = {"step_box": step_box, "sit_box": sit_box, "carry_box": carry_box}
    if name not in makers:
        raise InputError(f"unknown interaction demo {name!r}; expected one of {NAMES}")
    return makers[name](AnnyBody.load() if body is None else body)


__all__ = ["FPS", "NAMES", "InteractionDemo", "carry_box", "interaction_demo", "sit_box", "step_box"]
