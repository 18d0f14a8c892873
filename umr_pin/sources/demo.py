"""The built-in demo motion: an 8 s clip authored in the project as keyframes on the Anny cmu_mb rig.

Content (30 fps): stand, four walking steps along +x, a 90 deg left turn in two steps, a squat, a
reach towards the floor, hands touching in front of the chest, and a wave with the right hand.

How it is made
    1. Keyframes give, per bone, its world rotation change from the T-pose in the *heading frame*
       (``dR_b`` of :mod:`umr_pin.sources.anny_body`, before the key's heading ``Rz(yaw)``); bones
       not listed follow their parent.  They are turned into local rotations and slerped per bone.
    2. Feet are kept flat: every frame the foot's world rotation is set to ``Rz(psi_f(t))``, its
       yaw ``psi_f`` constant while the foot is in stance and interpolated during swing; the yaw
       difference is taken by the hip (the whole leg turns about the vertical), the rest by the ankle.
    3. Root translation: horizontally, every stance foot is locked where it touched down (the mean
       of its sole vertices stays put; with two stance feet, their mean correction); vertically,
       the lowest surface point of every frame lies on z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from umr_pin.sources.anny_body import AnnyBody, anny_surface_motion
from umr_pin.sources.motion import SurfaceMotion

#: Frames per second of the demo clip.
FPS = 30.0
#: Sole vertices: T-pose height below this (metres) and fully skinned to the foot/toe bones.
SOLE_HEIGHT = 0.02


def rot(spec: str = "", *angles_deg: float) -> np.ndarray:
    """(3, 3) rotation: successive rotations about the world axes of ``spec`` (e.g. ``"xy"``: first
    about x, then about y), angles in degrees."""
    if not spec:
        return np.eye(3)
    return Rotation.from_euler(spec, angles_deg, degrees=True).as_matrix()


@dataclass(frozen=True)
class Key:
    """One keyframe: time (s), heading yaw (deg, about +z) and world rotation changes per bone."""

    time: float
    yaw: float
    pose: dict = field(default_factory=dict)


def _arms(left: np.ndarray, right: np.ndarray, elbow_l: float = 15.0, elbow_r: float = 15.0) -> dict:
    """Arms hanging (upper arm world rotations given), elbows flexed forward about world y."""
    return {"LeftArm": left, "LeftForeArm": rot("y", -elbow_l) @ left,
            "RightArm": right, "RightForeArm": rot("y", -elbow_r) @ right}


ARM_DOWN_L = rot("x", -80)
ARM_DOWN_R = rot("x", 80)


def _legs(l_thigh: float, l_shank: float, r_thigh: float, r_shank: float) -> dict:
    """Leg segment pitches in degrees from vertical, positive = the segment points forward-down."""
    return {"LeftUpLeg": rot("y", -l_thigh), "LeftLeg": rot("y", -l_shank),
            "RightUpLeg": rot("y", -r_thigh), "RightLeg": rot("y", -r_shank)}


def _stand(yaw: float, t: float, **extra) -> Key:
    return Key(t, yaw, {**_legs(0, 0, 0, 0), **_arms(ARM_DOWN_L, ARM_DOWN_R), **extra})


def _double(yaw: float, t: float, left_front: bool, stride: float = 18.0) -> Key:
    """Double support, both knees straight (both feet at the same height), arms swinging opposite."""
    s = stride if left_front else -stride
    swing = 20.0 if left_front else -20.0
    return Key(t, yaw, {**_legs(s, s, -s, -s),
                        **_arms(rot("xy", -80, swing), rot("xy", 80, -swing), 20, 20)})


def _mid(yaw: float, t: float, left_stance: bool, lift: float = 30.0, knee: float = 60.0) -> Key:
    """Mid stance: stance leg straight under the hip, swing thigh forward with the knee flexed."""
    legs = _legs(0, 0, lift, lift - knee) if left_stance else _legs(lift, lift - knee, 0, 0)
    return Key(t, yaw, {**legs, **_arms(ARM_DOWN_L, ARM_DOWN_R, 25, 25)})


def _squat(yaw: float, t: float) -> Key:
    torso = rot("y", 35)
    arms = {"LeftArm": rot("xy", -80, -80), "LeftForeArm": rot("xy", -80, -85),
            "RightArm": rot("xy", 80, -80), "RightForeArm": rot("xy", 80, -85)}
    return Key(t, yaw, {"Hips": rot("y", 20), "LowerBack": torso, **_legs(95, -25, 95, -25), **arms})


def _reach(yaw: float, t: float, hip: float = 40.0, bend: float = 30.0, arm: float = 25.0) -> Key:
    """Crouch and reach down in front of the feet: pelvis pitched by ``hip``, the spine bending
    ``bend`` more, arms hanging ``arm`` degrees forward; hands end about 2 cm above the floor."""
    back = {"Hips": rot("y", hip), "LowerBack": rot("y", hip + bend / 3), "Spine": rot("y", hip + 2 * bend / 3),
            "Spine1": rot("y", hip + bend), "Neck": rot("y", hip + 0.6 * bend)}
    arms = {"LeftArm": rot("xy", -85, -arm), "LeftForeArm": rot("xy", -85, -arm - 5),
            "RightArm": rot("xy", 85, -arm), "RightForeArm": rot("xy", 85, -arm - 5)}
    return Key(t, yaw, {**back, **_legs(95, -40, 95, -40), **arms})


def _touch(yaw: float, t: float) -> Key:
    """Hands meeting in front of the chest, palms towards each other (angles fitted so the two hands
    touch: upper arms down and turned in 18 deg, elbows flexed 93 deg)."""
    arms = {"LeftArm": rot("xz", -80, -18), "LeftForeArm": rot("xyz", -80, -93, -36),
            "RightArm": rot("xz", 80, 18), "RightForeArm": rot("xyz", 80, -93, 36)}
    return Key(t, yaw, {**_legs(0, 0, 0, 0), **arms})


def _wave(yaw: float, t: float, a: float) -> Key:
    """Right arm raised sideways by ``a`` degrees, turned palm-forward, forearm up."""
    arm = rot("yx", -90, -a)
    return Key(t, yaw, {**_legs(0, 0, 0, 0), **_arms(ARM_DOWN_L, ARM_DOWN_R),
                        "RightArm": arm, "RightForeArm": arm @ rot("z", 90)})


def demo_keys() -> list[Key]:
    """The keyframes of the demo clip, in time order."""
    k = [_stand(0, 0.0), _stand(0, 0.4), _mid(0, 0.75, left_stance=False),
         _double(0, 1.1, left_front=True), _mid(0, 1.45, left_stance=True),
         _double(0, 1.8, left_front=False), _mid(0, 2.15, left_stance=False),
         _double(0, 2.5, left_front=True), _mid(0, 2.85, left_stance=True),
         _double(0, 3.2, left_front=False),
         # turn left by 90 deg in two steps: the left foot lands turned by 90 deg, the right follows
         _mid(25, 3.55, left_stance=False, lift=15.0, knee=45.0), _stand(45, 3.9),
         _mid(70, 4.2, left_stance=True, lift=15.0, knee=45.0), _stand(90, 4.5),
         _squat(90, 4.95), _stand(90, 5.35), _reach(90, 5.95), _stand(90, 6.5),
         _touch(90, 6.8), _touch(90, 6.95)]
    for t, a in ((7.35, 35.0), (7.5, 15.0), (7.65, 50.0), (7.8, 15.0), (8.0, 45.0)):
        k.append(_wave(90, t, a))
    return k


#: Stance intervals per foot: (start s, end s, foot yaw deg).  Touch-down of one foot is lift-off of
#: the other, so a single frame has both feet in stance between steps.
STANCE: dict[str, tuple[tuple[float, float, float], ...]] = {
    "Left": ((0.0, 0.4, 0.0), (1.1, 1.8, 0.0), (2.5, 3.2, 0.0), (3.9, 8.0, 90.0)),
    "Right": ((0.0, 1.1, 0.0), (1.8, 2.5, 0.0), (3.2, 3.9, 0.0), (4.5, 8.0, 90.0)),
}
DURATION = 8.0


LEG_BONES = ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg")


def _rest_leg_pitch(body: AnnyBody) -> dict[str, np.ndarray]:
    """``Ry(pitch)`` per leg bone that makes the T-pose segment vertical (it leans a few degrees)."""
    h = body.rest_world[:, :3, 3]
    out = {}
    for name in LEG_BONES:
        child = name.replace("UpLeg", "Leg") if "UpLeg" in name else name.replace("Leg", "Foot")
        d = h[body.bone_index(child)] - h[body.bone_index(name)]
        out[name] = rot("y", np.degrees(np.arctan2(d[0], -d[2])))
    return out


def _key_locals(body: AnnyBody, key: Key) -> np.ndarray:
    """(B, 3, 3) local rotations of one keyframe.  Leg pitches are measured from the vertical."""
    heading = rot("z", key.yaw)
    upright = _rest_leg_pitch(body)
    dR = np.empty((body.n_bones, 3, 3))
    L = np.empty_like(dR)
    for b, name in enumerate(body.bone_names):
        p = body.parents[b]
        if name in key.pose:
            dR[b] = heading @ key.pose[name] @ upright.get(name, np.eye(3))
        else:
            dR[b] = heading if p < 0 else dR[p]
        L[b] = dR[b] if p < 0 else dR[p].T @ dR[b]
    return L


def _stance_masks(times: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per foot: (T,) bool stance mask and (T,) foot yaw in radians."""
    half = 0.5 / FPS
    out = {}
    for side, spans in STANCE.items():
        mask = np.zeros(len(times), bool)
        knots_t, knots_y = [], []
        for t0, t1, yaw in spans:
            mask |= (times >= t0 - half) & (times <= t1 + half)
            knots_t += [t0, t1]
            knots_y += [np.radians(yaw)] * 2
        out[side] = (mask, np.interp(times, knots_t, knots_y))
    return out


def _flat_feet(body: AnnyBody, L: np.ndarray, feet: dict) -> np.ndarray:
    """Local rotations with both feet flat at their yaw; the hip takes the yaw difference."""
    L = L.copy()
    T = len(L)
    for side, (_, yaw) in feet.items():
        up, leg, foot, toe = (body.bone_index(f"{side}{n}") for n in ("UpLeg", "Leg", "Foot", "ToeBase"))
        target = Rotation.from_euler("z", yaw[:, None]).as_matrix()                    # (T, 3, 3)
        dR = body.world_rotation_changes(body.forward_kinematics(L, np.zeros((T, 3))))
        c = target @ np.swapaxes(dR[:, foot], -1, -2)
        dpsi = np.arctan2(c[:, 1, 0] - c[:, 0, 1], c[:, 0, 0] + c[:, 1, 1])
        new_up = Rotation.from_euler("z", dpsi[:, None]).as_matrix() @ dR[:, up]
        parent = dR[:, body.parents[up]]
        L[:, up] = np.swapaxes(parent, -1, -2) @ new_up
        new_leg = new_up @ L[:, leg]
        L[:, foot] = np.swapaxes(new_leg, -1, -2) @ target
        L[:, toe] = np.eye(3)
    return L


def _sole_vertices(body: AnnyBody, side: str) -> np.ndarray:
    """Indices of the sole vertices of one foot (rigid with the flat foot)."""
    W = body.weights.tocsc()
    cols = [body.bone_index(f"{side}Foot"), body.bone_index(f"{side}ToeBase")]
    on_foot = np.asarray(W[:, cols].sum(axis=1)).ravel() > 0.999
    return np.flatnonzero(on_foot & (body.template[:, 2] < SOLE_HEIGHT))


def _root_translation(body: AnnyBody, L: np.ndarray, feet: dict) -> np.ndarray:
    """(T, 3) root positions: stance feet locked horizontally, lowest vertex on z = 0."""
    T = len(L)
    p0 = np.tile(body.rest_world[0, :3, 3], (T, 1))
    verts = body.pose_local(L, p0)
    soles = {side: verts[:, _sole_vertices(body, side), :2].mean(axis=1) for side in feet}
    offset = np.zeros((T, 3))
    offset[:, 2] = -verts[:, :, 2].min(axis=1)
    locks: dict[str, np.ndarray] = {}
    for i in range(T):
        keep = [s for s in locks if feet[s][0][i]]
        locks = {s: locks[s] for s in keep}
        if keep:
            offset[i, :2] = np.mean([locks[s] - soles[s][i] for s in keep], axis=0)
        elif i > 0:
            offset[i, :2] = offset[i - 1, :2]
        for s, (mask, _) in feet.items():
            if mask[i] and s not in locks:
                locks[s] = soles[s][i] + offset[i, :2]
    return p0 + offset


def demo_arrays(body: AnnyBody) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, B, 3, 3) and root translations (T, 3) of the demo on ``body``."""
    keys = demo_keys()
    key_t = np.array([k.time for k in keys])
    key_L = np.stack([_key_locals(body, k) for k in keys])                    # (K, B, 3, 3)
    times = np.arange(round(DURATION * FPS) + 1) / FPS
    L = np.empty((len(times), body.n_bones, 3, 3))
    for b in range(body.n_bones):
        L[:, b] = Slerp(key_t, Rotation.from_matrix(key_L[:, b]))(times).as_matrix()
    feet = _stance_masks(times)
    L = _flat_feet(body, L, feet)
    return L, _root_translation(body, L, feet)


def stance_masks(n_frames: int | None = None) -> dict[str, np.ndarray]:
    """(T,) bool stance mask per foot side ("Left", "Right") of the demo clip."""
    n = round(DURATION * FPS) + 1 if n_frames is None else n_frames
    return {s: m for s, (m, _) in _stance_masks(np.arange(n) / FPS).items()}


def demo_motion(body: AnnyBody | None = None) -> SurfaceMotion:
    """The built-in demo as a :class:`SurfaceMotion` (provenance format ``"demo"``), on the default
    Anny body unless ``body`` is given."""
    body = AnnyBody.load() if body is None else body
    L, p = demo_arrays(body)
    return anny_surface_motion(body, L, p, fps=FPS,
                               provenance={"path": "builtin:demo", "format": "demo"})


__all__ = ["FPS", "Key", "demo_arrays", "demo_keys", "demo_motion", "stance_masks"]
