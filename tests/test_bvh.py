"""BVH parser, forward kinematics, world frame, unit / up-axis detection and heading."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.errors import InputError
from umr_pin.sources.bvh import (
    CMU_UNIT,
    BvhClip,
    detect_units,
    facing_direction,
    heading_alignment,
    read_bvh,
    up_rotation,
    write_bvh,
)
from umr_pin.sources.skeleton_map import map_skeleton

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


def _rot_channels(order: str) -> str:
    return " ".join(f"{a}rotation" for a in order)


def _chain_bvh(order: str, frames: np.ndarray) -> str:
    """Root (6 channels: positions, then rotations in ``order``) -> Arm (rotations in ``order``) -> End Site."""
    lines = [
        "HIERARCHY", "ROOT Hips", "{", "\tOFFSET 0 0 0",
        f"\tCHANNELS 6 Xposition Yposition Zposition {_rot_channels(order)}",
        "\tJOINT Arm", "\t{", "\t\tOFFSET 1.0 2.0 -0.5", f"\t\tCHANNELS 3 {_rot_channels(order)}",
        "\t\tEnd Site", "\t\t{", "\t\t\tOFFSET 0.0 -3.0 1.5", "\t\t}", "\t}", "}",
        "MOTION", f"Frames: {len(frames)}", "Frame Time: 0.0333333",
    ]
    lines += [" ".join(f"{v:.10f}" for v in row) for row in frames]
    return "\n".join(lines) + "\n"


def _write(tmp_path, text: str, name: str = "clip.bvh", newline: str = "\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


@pytest.mark.parametrize("order", ORDERS)
def test_every_rotation_order_matches_scipy_intrinsic_euler(tmp_path, rng, order):
    frames = np.concatenate([rng.uniform(-2, 2, (4, 3)), rng.uniform(-170, 170, (4, 6))], axis=1)
    clip = read_bvh(_write(tmp_path, _chain_bvh(order, frames)))
    assert clip.names == ("Hips", "Arm", "Arm_end")
    p, W = clip.fk()
    R0 = Rotation.from_euler(order, frames[:, 3:6], degrees=True).as_matrix()
    R1 = Rotation.from_euler(order, frames[:, 6:9], degrees=True).as_matrix()
    arm = frames[:, :3] + R0 @ np.array([1.0, 2.0, -0.5])
    end = arm + (R0 @ R1) @ np.array([0.0, -3.0, 1.5])
    np.testing.assert_allclose(p[:, 0], frames[:, :3], atol=1e-9)
    np.testing.assert_allclose(p[:, 1], arm, atol=1e-8)
    np.testing.assert_allclose(p[:, 2], end, atol=1e-8)
    np.testing.assert_allclose(W[:, 1], R0 @ R1, atol=1e-9)
    np.testing.assert_allclose(W[:, 2], W[:, 1], atol=1e-12)  # an End Site has no rotation of its own


def test_listed_order_is_composed_left_to_right_by_hand():
    # "Zrotation Xrotation" at 90, 90: R = Rz(90) @ Rx(90); Rx takes +z to -y, then Rz takes -y to +x.
    c, s = 0.0, 1.0
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    clip = BvhClip(path="hand", names=("a", "b"), parents=np.array([-1, 0]),
                   offsets=np.array([[0.0, 0, 0], [0.0, 0, 1.0]]),
                   channels=(("Zrotation", "Xrotation"), ()), frame_time=0.01, motion=np.array([[90.0, 90.0]]))
    p, W = clip.fk()
    np.testing.assert_allclose(W[0, 0], Rz @ Rx, atol=1e-12)
    np.testing.assert_allclose(p[0, 1], Rz @ Rx @ [0, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(p[0, 1], [1.0, 0.0, 0.0], atol=1e-12)


def test_position_channels_on_a_child_replace_its_offset(tmp_path):
    text = "\n".join([
        "HIERARCHY", "ROOT Hips", "{", "OFFSET 5 5 5", "CHANNELS 1 Zrotation",
        "JOINT Slide", "{", "OFFSET 1 2 3", "CHANNELS 4 Yposition Xrotation Xposition Zrotation",
        "End Site", "{", "OFFSET 0 1 0", "}", "}", "}",
        "MOTION", "Frames: 2", "Frame Time: 0.01",
        "0  10 0 7 0", "90  -4 90 0.5 0", ""])
    clip = read_bvh(_write(tmp_path, text))
    assert clip.channels[1] == ("Yposition", "Xrotation", "Xposition", "Zrotation")
    p, _ = clip.fk()
    # frame 0: root at its offset, no rotation; Slide at root + (7, 10, 3) (z keeps its offset)
    np.testing.assert_allclose(p[0, 0], [5, 5, 5])
    np.testing.assert_allclose(p[0, 1], [12, 15, 8])
    np.testing.assert_allclose(p[0, 2], [12, 16, 8])
    # frame 1: root Rz(90) maps the local translation (0.5, -4, 3) to (4, 0.5, 3); Slide Rx(90) then Rz(0)
    Rz = Rotation.from_euler("Z", 90, degrees=True).as_matrix()
    Rx = Rotation.from_euler("X", 90, degrees=True).as_matrix()
    np.testing.assert_allclose(p[1, 1], [9, 5.5, 8], atol=1e-12)
    np.testing.assert_allclose(p[1, 2], p[1, 1] + Rz @ Rx @ [0, 1, 0], atol=1e-12)


def test_end_sites_are_leaf_joints_named_after_their_parent(tmp_path):
    clip = read_bvh(_write(tmp_path, _chain_bvh("ZYX", np.zeros((1, 9)))))
    j = clip.index("Arm_end")
    assert clip.parents[j] == clip.index("Arm")
    assert clip.channels[j] == ()
    np.testing.assert_allclose(clip.offsets[j], [0.0, -3.0, 1.5])
    np.testing.assert_allclose(clip.rest_positions()[j], [1.0, -1.0, 1.0])


def test_mixed_channel_orders_in_one_file(tmp_path, rng):
    angles = rng.uniform(-120, 120, (3, 9))
    text = "\n".join([
        "HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Yrotation Xrotation",
        "JOINT Leg", "{", "OFFSET 0 -2 0", "CHANNELS 3 Zrotation Yrotation Xrotation",
        "End Site", "{", "OFFSET 0 -2 0", "}", "}",
        "JOINT Arm", "{", "OFFSET 1 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation",
        "End Site", "{", "OFFSET 2 0 0", "}", "}", "}",
        "MOTION", "Frames: 3", "Frame Time: 0.01"] + [" ".join(map(str, row)) for row in angles]) + "\n"
    clip = read_bvh(_write(tmp_path, text))
    p, _ = clip.fk()
    R0 = Rotation.from_euler("ZYX", angles[:, 0:3], degrees=True).as_matrix()
    Rleg = Rotation.from_euler("ZYX", angles[:, 3:6], degrees=True).as_matrix()
    Rarm = Rotation.from_euler("ZXY", angles[:, 6:9], degrees=True).as_matrix()
    np.testing.assert_allclose(p[:, clip.index("Leg_end")], R0 @ [0, -2, 0] + R0 @ Rleg @ [0, -2, 0], atol=1e-9)
    np.testing.assert_allclose(p[:, clip.index("Arm_end")], R0 @ [1, 1, 0] + R0 @ Rarm @ [2, 0, 0], atol=1e-9)


def test_braces_on_the_keyword_line_and_names_with_spaces(tmp_path):
    text = "\n".join([
        "HIERARCHY", "ROOT Bip01 Pelvis {", "OFFSET 0 0 0 CHANNELS 3 Xrotation Yrotation Zrotation",
        "JOINT Bip01 L Thigh {", "OFFSET 0 -1 0", "CHANNELS 1 Xrotation", "End Site { OFFSET 0 -2 0 }", "}", "}",
        "MOTION", "Frames: 1", "Frame Time: 0.5", "0 0 90 90"]) + "\n"
    clip = read_bvh(_write(tmp_path, text))
    assert clip.names == ("Bip01 Pelvis", "Bip01 L Thigh", "Bip01 L Thigh_end")
    p, _ = clip.fk()
    # Rz(90) takes -y to +x; the thigh's Rx(90) takes (0, -2, 0) to (0, 0, -2), unchanged by Rz
    np.testing.assert_allclose(p[0], [[0, 0, 0], [1, 0, 0], [1, 0, -2]], atol=1e-12)
    assert clip.fps == 2.0


def test_crlf_and_tabs_parse_the_same(tmp_path, rng):
    frames = rng.uniform(-50, 50, (3, 9))
    text = _chain_bvh("YXZ", frames)
    a = read_bvh(_write(tmp_path, text, "lf.bvh"))
    b = read_bvh(_write(tmp_path, text.replace("\t", "  \t "), "crlf.bvh", newline="\r\n"))
    assert a.names == b.names and a.channels == b.channels
    np.testing.assert_array_equal(a.motion, b.motion)
    np.testing.assert_array_equal(a.offsets, b.offsets)


def test_frame_rate_and_sizes(tmp_path):
    text = _chain_bvh("ZXY", np.zeros((5, 9))).replace("Frame Time: 0.0333333", "Frame Time: .0083333")
    clip = read_bvh(_write(tmp_path, text))
    assert clip.n_frames == 5 and clip.motion.shape == (5, 9)
    assert clip.fps == 120.0 and clip.frame_time == pytest.approx(0.0083333)
    odd = read_bvh(_write(tmp_path, text.replace(".0083333", "0.007"), "odd.bvh"))
    assert odd.fps == pytest.approx(1 / 0.007)


def test_write_then_read_round_trips(tmp_path, rng):
    frames = rng.uniform(-90, 90, (4, 9))
    clip = read_bvh(_write(tmp_path, _chain_bvh("XZY", frames)))
    write_bvh(clip, tmp_path / "again.bvh")
    again = read_bvh(tmp_path / "again.bvh")
    assert again.names == clip.names and again.channels == clip.channels
    np.testing.assert_array_equal(again.parents, clip.parents)
    np.testing.assert_allclose(again.motion, clip.motion, atol=1e-6)
    np.testing.assert_allclose(again.fk()[0], clip.fk()[0], atol=1e-5)


def test_rest_pose_is_the_zero_channel_pose():
    clip = BvhClip(path="rest", names=("a", "b", "c"), parents=np.array([-1, 0, 1]),
                   offsets=np.array([[1.0, 2, 3], [0, 1, 0], [2, 0, 0]]),
                   channels=(("Xposition", "Yposition", "Zposition", "Yrotation"), ("Xrotation",), ()),
                   frame_time=0.01, motion=np.array([[1.0, 2.0, 3.0, 0.0, 0.0]]))
    p, W = clip.fk()
    np.testing.assert_allclose(clip.rest_positions(), p[0])
    np.testing.assert_allclose(clip.rest_positions(), [[1, 2, 3], [1, 3, 3], [3, 3, 3]])
    np.testing.assert_allclose(clip.rest_world_rotations(), W[0])


# ---------------------------------------------------------------- bad input
GOOD = _chain_bvh("ZYX", np.zeros((2, 9))).splitlines()  # 18 header lines, then 2 motion lines


def _edited(edit) -> str:
    lines = list(GOOD)
    edit(lines)
    return "\n".join(lines) + "\n"


def _set(i: int, text: str):
    def edit(lines):
        lines[i] = text
    return edit


BAD_INPUTS = {
    "truncated hierarchy": (lambda lines: lines.__delitem__(slice(10, None)), 10, "truncated"),
    "no MOTION section": (lambda lines: lines.__delitem__(slice(15, None)), 15, "MOTION"),
    "missing brace": (_set(2, "OFFSET_ 0 0 0"), 3, "'{'"),
    "unknown keyword": (_set(7, "\t\tOFSET 1.0 2.0 -0.5"), 8, "OFFSET, CHANNELS"),
    "bad channel name": (_set(8, "\t\tCHANNELS 3 Zrotation Yrot Xrotation"), 9, "channel name"),
    "bad offset number": (_set(7, "\t\tOFFSET 1.0 abc -0.5"), 8, "OFFSET y"),
    "too few values": (_set(19, "0 0 0 0 0 0 0 0"), 20, "expected 9 channel values"),
    "too many values": (_set(18, "0 0 0 0 0 0 0 0 0 0"), 19, "expected 9 channel values"),
    "NaN value": (_set(19, "0 0 0 0 nan 0 0 0 0"), 20, "NaN"),
    "not a number": (_set(19, "0 0 0 0 x 0 0 0 0"), 20, "'x'"),
    "zero frames": (lambda lines: (lines.__setitem__(16, "Frames: 0"), lines.__delitem__(slice(18, None))),
                    17, "zero frames"),
    "frames count too large": (_set(16, "Frames: 3"), 20, "disagrees"),
    "frames count too small": (_set(16, "Frames: 1"), 20, "disagrees"),
    "missing frame time": (_set(17, "Frametime 0.1"), 18, "Frame Time"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_file_and_line(tmp_path, case):
    edit, line, words = BAD_INPUTS[case]
    path = _write(tmp_path, _edited(edit), "bad.bvh")
    with pytest.raises(InputError) as err:
        read_bvh(path)
    msg = str(err.value)
    assert str(path) in msg
    assert f"line {line}:" in msg, msg
    assert words in msg, msg


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_bvh(tmp_path / "nope.bvh")


# ---------------------------------------------------------------- world frame
@pytest.mark.parametrize("up", ["x", "y", "z", "-x", "-y", "-z"])
def test_up_rotation_is_proper_and_lifts_the_up_axis(up):
    A = up_rotation(up)
    v = np.zeros(3)
    v["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(A) == pytest.approx(1.0)
    np.testing.assert_allclose(A @ v, [0, 0, 1], atol=1e-12)


def test_y_up_follows_the_conventions():
    np.testing.assert_allclose(up_rotation("y"), [[1, 0, 0], [0, 0, -1], [0, 1, 0]])


def test_bad_up_axis_is_an_input_error():
    with pytest.raises(InputError, match="up axis"):
        up_rotation("w")


def _stick_human(rest_legs_sideways: bool = False, yaw_deg: float = 0.0, scale: float = 1.0) -> BvhClip:
    """A y-up stick human in metres * ``scale``, facing +z (left = +x), root yawed by ``yaw_deg``.

    With ``rest_legs_sideways`` the leg bones point along +x in the rest pose (as LAFAN1's do) and
    frame 0 rotates each thigh by -90 deg about z to hang them down.
    """
    names, parents, offsets, channels = [], [], [], []

    def add(name, parent, offset, chans=("Zrotation", "Xrotation", "Yrotation")):
        names.append(name)
        parents.append(-1 if parent is None else names.index(parent))
        offsets.append(np.asarray(offset, float) * scale)
        channels.append(chans)

    add("Hips", None, [0, 0.95, 0], ("Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation"))
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        add(f"{side}UpLeg", "Hips", [0.09 * x, -0.06, 0])
        leg = [0.42, 0, 0] if rest_legs_sideways else [0, -0.42, 0]
        foot = [0.42, 0, 0] if rest_legs_sideways else [0, -0.42, 0]
        add(f"{side}Leg", f"{side}UpLeg", leg)
        add(f"{side}Foot", f"{side}Leg", foot)
        add(f"{side}Toe", f"{side}Foot", [0, -0.04, 0.12], ())
    add("Spine", "Hips", [0, 0.1, 0])
    add("Spine1", "Spine", [0, 0.15, 0])
    add("Spine2", "Spine1", [0, 0.15, 0])
    add("Neck", "Spine2", [0, 0.12, 0])
    add("Head", "Neck", [0, 0.1, 0])
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        add(f"{side}Shoulder", "Spine2", [0.04 * x, 0.08, 0])
        add(f"{side}Arm", f"{side}Shoulder", [0.14 * x, 0, 0])
        add(f"{side}ForeArm", f"{side}Arm", [0.28 * x, 0, 0])
        add(f"{side}Hand", f"{side}ForeArm", [0.25 * x, 0, 0], ())
    n_ch = sum(len(c) for c in channels)
    motion = np.zeros((2, n_ch))
    motion[:, 1] = 0.95 * scale
    motion[:, 3] = yaw_deg  # root Yrotation = yaw about the file's up axis
    if rest_legs_sideways:
        col = 0
        for name, chans in zip(names, channels):
            if name.endswith("UpLeg"):
                motion[:, col] = -90.0  # Zrotation is the first channel
            col += len(chans)
    return BvhClip(path="stick", names=tuple(names), parents=np.array(parents), offsets=np.array(offsets),
                   channels=tuple(channels), frame_time=1 / 30, motion=motion)


@pytest.mark.parametrize("name, scale", [("metres", 1.0), ("cm", 100.0), ("mm", 1000.0), ("inches", 1 / 0.0254),
                                         ("feet", 1 / 0.3048), ("cmu", 1 / CMU_UNIT)])
def test_units_of_a_stick_human(name, scale):
    clip = _stick_human(scale=scale)
    unit, up = detect_units(clip, map_skeleton(clip.names))
    assert up == "y"
    assert unit == pytest.approx(1 / scale)


def test_a_rest_pose_that_is_not_upright_falls_back_to_frame_zero():
    clip = _stick_human(rest_legs_sideways=True, scale=100.0)
    p = clip.fk([0])[0][0]
    assert p[clip.index("LeftFoot"), 1] < 0.2 * p[clip.index("Hips"), 1]  # frame 0 stands on its feet
    assert detect_units(clip, map_skeleton(clip.names)) == (0.01, "y")


def test_overrides_win():
    clip = _stick_human(scale=100.0)
    m = map_skeleton(clip.names)
    assert detect_units(clip, m, unit=0.5, up="-x") == (0.5, "-x")
    assert detect_units(clip, m, unit=0.5) == (0.5, "y")
    assert detect_units(clip, m, up="y") == (0.01, "y")
    with pytest.raises(InputError, match="unit"):
        detect_units(clip, m, unit=-1.0)


def test_no_upright_pose_asks_for_overrides():
    clip = _stick_human()
    folded = clip.offsets.copy()
    for side in ("Left", "Right"):  # shins folded up along the thighs: legs and trunk point the same way
        folded[clip.index(f"{side}Leg")] *= -1
        folded[clip.index(f"{side}Foot")] *= -1
    with pytest.raises(InputError, match="up="):
        detect_units(replace(clip, offsets=folded), map_skeleton(clip.names))


@pytest.mark.parametrize("yaw", [0.0, 35.0, 180.0, -100.0])
def test_heading_alignment_turns_frame_zero_to_face_plus_x(yaw):
    clip = _stick_human(yaw_deg=yaw)
    m = map_skeleton(clip.names)
    f = facing_direction(clip, m, "y")
    # facing +z in the file = -y in the z-up world, then yawed by `yaw` about the up axis
    expected = Rotation.from_euler("z", yaw, degrees=True).apply([0.0, -1.0, 0.0])
    np.testing.assert_allclose(f, expected, atol=1e-9)
    H = heading_alignment(clip, m, "y")
    np.testing.assert_allclose(H @ f, [1, 0, 0], atol=1e-9)
    p, W = clip.to_world([0], 1.0, "y", heading=H)
    left = p[0, clip.index("LeftUpLeg")] - p[0, clip.index("RightUpLeg")]
    np.testing.assert_allclose(left / np.linalg.norm(left), [0, 1, 0], atol=1e-9)
    # Rotations are conjugated into the aligned world: the root keeps its yaw relative to the rest pose,
    # and the rest pose itself faces H @ (-y) there.
    np.testing.assert_allclose(W[0, 0], Rotation.from_euler("z", yaw, degrees=True).as_matrix(), atol=1e-9)
    rest = clip.rest_world_positions(1.0, "y", heading=H)
    rest_left = rest[clip.index("LeftUpLeg")] - rest[clip.index("RightUpLeg")]
    np.testing.assert_allclose(W[0, 0] @ rest_left, left, atol=1e-9)


def test_to_world_rotations_are_consistent_with_world_positions(rng):
    clip = _stick_human(scale=100.0)
    motion = clip.motion + rng.uniform(-30, 30, clip.motion.shape) * (np.arange(clip.motion.shape[1]) >= 3)
    clip = replace(clip, motion=motion)
    A = up_rotation("y")
    p, W = clip.to_world(None, 0.01, "y")
    for j, parent in enumerate(clip.parents):
        if parent >= 0:  # child = parent + W_parent (s A offset)
            np.testing.assert_allclose(p[:, j], p[:, parent] + W[:, parent] @ (0.01 * A @ clip.offsets[j]),
                                       atol=1e-9)


# ---------------------------------------------------------------- the shared CMU clip
@pytest.fixture(scope="module")
def cmu(shared_data):
    return read_bvh(shared_data / "bvh" / "cmu_131_01.bvh")


def test_cmu_clip_parses(cmu):
    assert cmu.n_frames == 994 and cmu.fps == 120.0
    assert cmu.motion.shape == (994, sum(len(c) for c in cmu.channels))
    assert cmu.channels[cmu.index("LeftKnee")] == ("Zrotation", "Yrotation", "Xrotation")
    assert cmu.channels[cmu.index("LeftElbow")] == ("Zrotation", "Xrotation", "Yrotation")
    assert cmu.parents[cmu.index("LThumb")] == cmu.index("LeftWrist")


def test_cmu_clip_is_3dsmax_y_up_in_cmu_units(cmu):
    m = map_skeleton(cmu.names)
    assert m.family == "cmu_3dsmax"
    unit, up = detect_units(cmu, m)
    assert up == "y"
    assert unit == pytest.approx(0.0564, abs=0.001)


def test_cmu_stance_foot_stays_near_the_floor(cmu):
    m = map_skeleton(cmu.names)
    p, _ = cmu.to_world(None, *detect_units(cmu, m))
    toes = p[:, [cmu.index(m.canonical_to_source[f"{s}ToeBase"]) for s in ("Left", "Right")], 2]
    lowest = toes.min(axis=1)  # the stance foot's toe height, metres
    assert lowest.std() < 0.02
    assert np.percentile(lowest, 95) - np.percentile(lowest, 5) < 0.06
    hips = p[:, 0, 2]
    assert 0.8 < np.median(hips) < 1.1


def test_cmu_walk_goes_forward_after_heading_alignment(cmu):
    m = map_skeleton(cmu.names)
    unit, up = detect_units(cmu, m)
    H = heading_alignment(cmu, m, up)
    np.testing.assert_allclose(H @ facing_direction(cmu, m, up), [1, 0, 0], atol=1e-12)
    p, _ = cmu.to_world([0, cmu.n_frames - 1], unit, up, heading=H)
    step = p[1, 0] - p[0, 0]  # the subject starts, walks and stops: the hips travel ~2.5 m forward
    assert step[0] > 2.0 and abs(step[0]) > 3 * abs(step[1])


def _reexpressed(clip: BvhClip, A: np.ndarray, scale: float) -> BvhClip:
    """The same motion written in the frame ``x' = scale * A x``: offsets and positions rotated and scaled,
    every local rotation conjugated ``A R A^T`` and written back as Euler angles in the joint's own order."""
    R = A @ clip.local_rotations() @ A.T
    t = scale * clip.local_translations() @ A.T
    motion = np.empty_like(clip.motion)
    col = 0
    for j, chans in enumerate(clip.channels):
        seq = "".join(c[0] for c in chans if c.endswith("rotation"))
        euler = Rotation.from_matrix(R[:, j]).as_euler(seq, degrees=True) if seq else None
        k = 0
        for c in chans:
            if c.endswith("rotation"):
                motion[:, col] = euler[:, k]
                k += 1
            else:
                motion[:, col] = t[:, j, "XYZ".index(c[0])]
            col += 1
    return replace(clip, offsets=scale * clip.offsets @ A.T, motion=motion)


@pytest.mark.parametrize("up, unit", [("z", 0.01), ("x", 0.001), ("-y", 0.0254)])
def test_rewritten_cmu_clip_is_detected_in_its_new_frame_and_unit(cmu, tmp_path, up, unit):
    short = replace(cmu, motion=cmu.motion[:60])
    # file_new = (CMU_UNIT / unit) * B file_old with B taking y-up to the new up axis: B = A_new^T A_y
    B = up_rotation(up).T @ up_rotation("y")
    path = tmp_path / "rewritten.bvh"
    write_bvh(_reexpressed(short, B, CMU_UNIT / unit), path)
    new = read_bvh(path)
    m = map_skeleton(new.names)
    got_unit, got_up = detect_units(new, m)
    assert got_up == up
    assert got_unit == pytest.approx(unit)
    p_old, W_old = short.to_world(None, CMU_UNIT, "y")
    p_new, W_new = new.to_world(None, got_unit, got_up)
    np.testing.assert_allclose(p_new, p_old, atol=1e-4)
    np.testing.assert_allclose(W_new, W_old, atol=1e-5)
