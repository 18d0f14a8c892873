"""Known-answer tests of the clip metrics (floor, limits, smoothness, feet, self-penetration, source)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.evaluate.feet import track_foot, track_rigid_foot
from umr_pin.evaluate.fidelity import PointCorrespondence
from umr_pin.evaluate.geometry import joint_placements, unique_rows
from umr_pin.evaluate.limits import limit_violations
from umr_pin.evaluate.report import EvalSettings, RobotEvaluator, format_table, summarize
from umr_pin.evaluate.self_collision import self_penetration
from umr_pin.evaluate.smoothness import joint_smoothness
from umr_pin.io.readers import Trajectory, read_trajectory
from umr_pin.robot.model import RobotModel
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources.segments import INDEX

FPS = 30.0


@pytest.fixture(scope="module")
def g1():
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def evaluator(g1):
    return RobotEvaluator(g1, EvalSettings(self_collision=False))


def _standing(g1) -> np.ndarray:
    return g1.set_root_on_floor(g1.neutral())


def _traj(g1, qs, fps=FPS, frame_ids=None) -> Trajectory:
    return Trajectory.from_qpos(np.asarray(qs), g1.joint_names, fps, source="test", frame_ids=frame_ids)


# ------------------------------------------------------------------------------------------ geometry
def test_hull_lowest_point_equals_lowest_mesh_vertex(g1, evaluator, rng):
    q = g1.neutral()
    q[7:] = rng.uniform(np.maximum(g1.lower, -1), np.minimum(g1.upper, 1))
    q[3:7] = [0.2, -0.1, 0.3, 0.9]
    q[3:7] /= np.linalg.norm(q[3:7])
    hull_z = evaluator.hulls.world(g1.model, g1.model.createData(), q)[:, 2].min()
    mesh_z = g1.geometry_vertices(q)[:, 2].min()
    assert hull_z == pytest.approx(mesh_z, abs=1e-9)
    assert len(evaluator.hulls.local) < 0.1 * len(g1.geometry_vertices(q))


def test_feet_are_the_lowest_leaf_links_left_then_right(g1, evaluator):
    assert evaluator.feet.links == ("left_ankle_roll_link", "right_ankle_roll_link")


# ------------------------------------------------------------------------------------------ floor
def test_trajectory_sunk_2cm_reports_2cm_penetration(g1, evaluator):
    q = _standing(g1)
    qs = np.repeat(q[None], 6, axis=0)
    qs[2:4, 2] -= 0.02
    floor = evaluator.evaluate(_traj(g1, qs)).metrics["floor"]
    assert floor["max_depth"] == pytest.approx(0.02, abs=1e-9)
    assert floor["mean_depth"] == pytest.approx(0.02, abs=1e-9)
    assert floor["frame_share"] == pytest.approx(2 / 6)
    assert floor["worst_frame"] in (2, 3)


def test_floor_height_setting_moves_the_floor(g1):
    qs = np.repeat(_standing(g1)[None], 3, axis=0)
    ev = RobotEvaluator(g1, EvalSettings(z_floor=0.05, self_collision=False))
    assert ev.evaluate(_traj(g1, qs)).metrics["floor"]["max_depth"] == pytest.approx(0.05, abs=1e-9)


# ------------------------------------------------------------------------------------------ limits
def test_joint_past_its_limit_by_01_rad_is_counted_with_01(g1, evaluator):
    qs = np.repeat(_standing(g1)[None], 5, axis=0)
    k = g1.joint_index("left_elbow_joint")
    qs[1:4, 7 + k] = g1.upper[k] + 0.1
    lim = evaluator.evaluate(_traj(g1, qs)).metrics["joint_limits"]
    assert lim["count"] == 3 and lim["frames"] == 3
    assert lim["worst"] == pytest.approx(0.1, abs=1e-12)
    assert lim["worst_joint"] == "left_elbow_joint"
    assert set(lim["per_joint"]) == {"left_elbow_joint"}


def test_lower_limit_violation_and_no_violation():
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    q = np.array([[0.0, 1.0], [0.0, -0.25]])
    out = limit_violations(q, lo, hi, ["a", "b"])
    assert out["count"] == 1 and out["worst"] == pytest.approx(0.25) and out["worst_joint"] == "b"
    assert limit_violations(q[:1], lo, hi, ["a", "b"])["count"] == 0


# ------------------------------------------------------------------------------------------ smoothness
def test_cubic_joint_motion_has_the_exact_derivatives():
    t = np.arange(20) / FPS
    q = np.stack([2.0 * t, 0.5 * t**3], axis=1)  # joint 0: 2 rad/s; joint 1: jerk 3 rad/s^3
    out = joint_smoothness(q, FPS, ["lin", "cub"])
    assert out["jerk"]["max"] == pytest.approx(3.0, rel=1e-6)
    assert out["jerk"]["p95"] == pytest.approx(3.0, rel=1e-6)
    assert out["velocity"]["p95"] >= 2.0 - 1e-9
    assert out["acceleration"]["max"] == pytest.approx(3.0 * t[-2], rel=1e-3)  # 3 t at the last second difference


# ------------------------------------------------------------------------------------------ feet
def test_foot_dragged_at_5cm_per_s_reads_5cm_per_s(g1, evaluator):
    q = _standing(g1)
    qs = np.repeat(q[None], 31, axis=0)
    qs[:, 0] += 0.05 * np.arange(31) / FPS
    metrics = evaluator.evaluate(_traj(g1, qs)).metrics
    slide = metrics["foot_sliding"]
    assert metrics["root_smoothness"]["speed"]["max"] == pytest.approx(0.05, abs=1e-9)
    assert metrics["root_smoothness"]["acceleration"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert slide["mean"] == pytest.approx(0.05, abs=1e-9)
    assert slide["max"] == pytest.approx(0.05, abs=1e-9)
    assert slide["feet"]["left"]["contact_share"] == 1.0


def test_lifted_feet_are_not_in_contact_and_rolling_does_not_slide():
    # a point set (a "foot") rolling about the floor contact line: the lowest material point does not move
    theta = np.linspace(0.0, 0.3, 10)
    local = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.0, 0.1], [0.2, 0.0, 0.1]])
    pts = []
    for a in theta:  # rotation about the y axis through the heel point (0, 0, 0)
        R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
        pts.append(local @ R.T)
    tr = track_foot(np.stack(pts), FPS)
    assert tr.contact.all()
    assert np.abs(tr.slide_speed).max() < 1e-12
    lifted = track_foot(np.stack(pts) + [0, 0, 0.2], FPS)
    assert not lifted.contact.any()


def test_lift_off_and_touch_down_frames_are_not_contact():
    # a flat foot in stance for 5 frames, a swing at 1.2 m/s horizontally up to 6 cm, stance again
    z = np.array([0.0] * 5 + [0.015, 0.04, 0.06, 0.04, 0.015] + [0.0] * 5)
    x = np.concatenate([np.zeros(5), 1.2 / FPS * np.arange(1, 6), np.full(5, 6 * 1.2 / FPS)])
    local = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.05, 0.0], [0.2, 0.05, 0.05]])
    pts = local[None] + np.stack([x, np.zeros_like(x), z], axis=1)[:, None]
    R, o = np.repeat(np.eye(3)[None], len(x), 0), np.stack([x, 0 * x, z], 1)
    for tr in (track_foot(pts, FPS, contact_height=0.01), track_rigid_foot(local, R, o, FPS, contact_height=0.01)):
        # frames 4 and 10 are on the floor and slow vertically (0.225 m/s), but their central
        # difference straddles the swing
        assert tr.contact.tolist() == [True] * 4 + [False] * 7 + [True] * 4
        assert np.abs(tr.slide_speed[tr.contact]).max() < 1e-12
        assert tr.slide_speed[4] == pytest.approx(0.6, abs=1e-9)  # (x5 - x3) fps / 2: half the swing speed


def test_chunked_rigid_foot_track_equals_the_track_of_the_posed_points(g1, evaluator, rng):
    T = 7
    qs = np.repeat(_standing(g1)[None], T, axis=0)
    k = g1.joint_index("left_ankle_pitch_joint")
    qs[:, 7 + k] = np.linspace(-0.3, 0.3, T)
    qs[:, 0] += rng.normal(scale=0.01, size=T)
    j = evaluator.feet.joints[0]
    sel = evaluator.hulls.joint == j
    R, o = joint_placements(g1.model, qs)
    rigid = track_rigid_foot(evaluator.hulls.local[sel], R[:, j], o[:, j], FPS, chunk=3)
    posed = track_foot(evaluator.hulls.world_trajectory(g1.model, qs)[:, sel], FPS)
    np.testing.assert_allclose(rigid.height, posed.height, atol=1e-12)
    np.testing.assert_allclose(rigid.velocity, posed.velocity, atol=1e-10)
    lowest = evaluator.hulls.lowest_heights(R, o, chunk=2)
    np.testing.assert_allclose(lowest, evaluator.hulls.world_trajectory(g1.model, qs)[..., 2].min(axis=1), atol=1e-12)


# ------------------------------------------------------------------------------------------ self
_TWO_SPHERES = """<mujoco model="spheres">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 1">
      <geom type="sphere" size="0.1"/>
      <body name="mid" pos="0 0 0">
        <joint name="slide1" type="slide" axis="0 0 1" range="-1 1"/>
        <geom type="sphere" size="0.01"/>
        <body name="tip" pos="0 0 -0.5">
          <joint name="slide2" type="slide" axis="0 0 1" range="-1 1"/>
          <geom type="sphere" size="0.1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_two_spheres_overlapping_3cm_report_3cm_self_penetration(tmp_path):
    path = tmp_path / "spheres.xml"
    path.write_text(_TWO_SPHERES)
    robot = RobotModel.load(path)
    qs = np.repeat(robot.neutral()[None], 3, axis=0)
    qs[1, 7] = 0.33  # centres 0.17 apart, radii 0.1 + 0.1
    out = self_penetration(robot, qs, q_reference=robot.neutral())
    assert out["pairs_checked"] == 1  # base/tip are not adjacent (mid sits between them, adjacent to both)
    assert out["max_depth"] == pytest.approx(0.03, abs=1e-5)
    assert out["frame_share"] == pytest.approx(1 / 3)
    assert out["worst_frame"] == 1


def test_g1_crossed_legs_penetrate_and_neutral_does_not(g1):
    q0 = _standing(g1)
    crossed = g1.configuration({"left_hip_roll_joint": -0.5, "right_hip_roll_joint": 0.5}, q0)
    out = self_penetration(g1, np.stack([q0, crossed]))
    assert out["series"][0] == 0.0 and out["series"][1] > 0.02


# ------------------------------------------------------------------------------------------ source
def _box_source(foot_z: np.ndarray, fps: float = FPS, speed: float = 0.1) -> SurfaceMotion:
    """Three vertex clusters (left foot, right foot, hips); the feet at heights foot_z (T, 2)."""
    template = np.array([[0, 0.1, 0.0], [0.1, 0.1, 0.0], [0, 0.1, 0.05],
                         [0, -0.1, 0.0], [0.1, -0.1, 0.0], [0, -0.1, 0.05],
                         [0, 0, 0.9], [0.1, 0, 0.9], [0, 0, 1.7]], dtype=float)
    seg = np.array([INDEX["leftFoot"]] * 3 + [INDEX["rightFoot"]] * 3 + [INDEX["hips"]] * 3)
    faces = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])

    def pose(ids):
        v = np.repeat(template[None], len(ids), axis=0)
        v[:, 0:3, 2] += foot_z[ids, 0, None]
        v[:, 3:6, 2] += foot_z[ids, 1, None]
        v[:, :, 0] += speed * ids[:, None] / fps  # walks forward at ``speed`` m/s (pelvis path)
        return v

    return SurfaceMotion(template, faces, seg, fps, len(foot_z), pose)


def test_source_contacts_the_robot_keeps_give_recall_and_precision(g1, evaluator):
    T = 12
    foot_z = np.zeros((T, 2))
    foot_z[6:, 0] = 0.3  # the source lifts its left foot for the second half (robot keeps it down)
    source = _box_source(foot_z)
    qs = np.repeat(_standing(g1)[None], T, axis=0)
    rep = evaluator.evaluate(_traj(g1, qs, frame_ids=np.arange(T)), source=source)
    c = rep.metrics["contacts"]
    # the source's left foot leaves at frame 6 (frame 5's central difference sees the lift as vertical speed)
    assert c["right"]["recall"] == 1.0 and c["right"]["precision"] == 1.0
    assert c["left"]["recall"] == 1.0
    assert c["left"]["precision"] == pytest.approx(c["left"]["source_contact_frames"] / T)
    assert c["left"]["source_contact_frames"] < 7
    # the robot stands still while the source pelvis moves 0.1 m/s * scale
    root = rep.metrics["root_path"]
    assert root["final"] == pytest.approx(0.1 * (T - 1) / FPS * root["scale"], rel=1e-9)
    # the source's feet drift with it at 0.1 m/s: its own sliding, at the robot's size, is 0.1 * scale
    src = rep.metrics["source_foot_sliding"]
    assert src["scale"] == pytest.approx(g1.height / 1.7, rel=1e-9)
    assert src["feet"]["right"]["mean"] == pytest.approx(0.1 * src["scale"], rel=1e-9)
    assert src["max"] == pytest.approx(0.1 * src["scale"], rel=1e-9)
    assert rep.metrics["foot_sliding"]["max"] == pytest.approx(0.0, abs=1e-12)  # the robot stands still


def test_planted_sliding_counts_only_frames_where_the_source_foot_is_planted(g1, evaluator):
    T = 31
    foot_z = np.zeros((T, 2))
    foot_z[16:, 0] = 0.3                                 # the source lifts its left foot half way
    qs = np.repeat(_standing(g1)[None], T, axis=0)
    qs[:, 0] += 0.05 * np.arange(T) / FPS                # the robot drags both feet at 5 cm/s
    rep = evaluator.evaluate(_traj(g1, qs, frame_ids=np.arange(T)), source=_box_source(foot_z, speed=0.0))
    ps = rep.metrics["planted_sliding"]
    assert ps["mean"] == pytest.approx(0.05, abs=1e-9) and ps["max"] == pytest.approx(0.05, abs=1e-9)
    assert ps["feet"]["right"]["frames"] == T and ps["feet"]["left"]["frames"] < 16
    assert ps["source_mean"] == pytest.approx(0.0, abs=1e-12)  # the source's feet stand still
    # a source creeping at 2 cm/s (1.6 cm/s at G1's size) is still planted: that is its own speed
    creep = evaluator.evaluate(_traj(g1, qs, frame_ids=np.arange(T)), source=_box_source(foot_z, speed=0.02))
    cp = creep.metrics["planted_sliding"]
    assert cp["feet"]["right"]["frames"] == T
    assert cp["feet"]["right"]["source_mean"] == pytest.approx(0.02 * g1.height / 1.7, rel=1e-9)
    # a source that itself walks at 10 cm/s (7.8 cm/s at G1's size) plants nothing
    moving = evaluator.evaluate(_traj(g1, qs, frame_ids=np.arange(T)), source=_box_source(foot_z, speed=0.1))
    assert moving.metrics["planted_sliding"]["frames"] == 0


def test_time_mapping_to_source_frames():
    from umr_pin.evaluate.source_contacts import source_frames

    src = _box_source(np.zeros((9, 2)), fps=120.0)  # 9 frames at 120 fps
    np.testing.assert_array_equal(source_frames(3, 30.0, src), [0, 4, 8])
    np.testing.assert_array_equal(source_frames(3, 30.0, src, np.array([1, 2, 3])), [1, 2, 3])
    assert source_frames(4, 40.0, src)[-1] == 8  # frame 3 at 40 fps is source frame 9: one past, clamped
    with pytest.raises(InputError, match="source frames"):
        source_frames(5, 30.0, src)  # 16 is far past the end
    with pytest.raises(InputError, match="source frames"):
        source_frames(2, 30.0, src, np.array([0, 20]))


def test_root_path_turned_by_90_degrees_is_aligned_by_the_yaw():
    from umr_pin.evaluate.source_contacts import root_path_deviation

    t = np.linspace(0, 1, 11)[:, None]
    src = np.hstack([t, 0.5 * t**2, np.ones_like(t)])  # a curved path
    rob = np.hstack([-src[:, 1:2], src[:, 0:1], np.zeros_like(t)]) * 2.0  # turned +90 deg, twice as large
    out = root_path_deviation(rob, src, scale=2.0)
    assert out["yaw_offset_deg"] == pytest.approx(-90.0)
    assert out["max"] == pytest.approx(0.0, abs=1e-12)
    assert out["max_unaligned"] > 1.0


def test_fidelity_is_zero_on_the_bound_points_and_the_offset_over_height(g1):
    ev = RobotEvaluator(g1, EvalSettings(self_collision=False))
    T = 4
    qs = np.repeat(_standing(g1)[None], T, axis=0)
    qs[:, 7 + g1.joint_index("left_elbow_joint")] = np.linspace(0, 1, T)
    hp = ev.hulls
    sel = np.arange(0, len(hp.local), 500)
    joint, local = hp.joint[sel], hp.local[sel]
    world = hp.world_trajectory(g1.model, qs)[:, sel]  # (T, N, 3)
    N = len(sel)
    faces = np.stack([np.arange(N)] * 3, axis=1)  # degenerate triangles: one vertex each
    bary = np.tile([1.0, 0.0, 0.0], (N, 1))
    corr = PointCorrespondence(joint, local, None, np.arange(N), bary, np.full(N, INDEX["torso"]), scale=1.0)
    for offset, expected in ((0.0, 0.0), (0.1, 0.1 / g1.height)):
        verts = world + [offset, 0.0, 0.0]
        src = SurfaceMotion(verts[0], faces, None, FPS, T, lambda ids, v=verts: v[ids])
        fid = ev.evaluate(_traj(g1, qs), source=src, correspondence=corr).metrics["fidelity"]
        assert fid["position_error_mean"] == pytest.approx(expected, abs=1e-9)
        assert fid["segments"]["torso"]["position_error_mean"] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("robot_gap, labels, expected", [
    (0.01, ("leftHand", "torso"), 1.0),       # source hand on the chest, robot hand on the chest: kept
    (0.10, ("leftHand", "torso"), 0.0),       # robot hand 10 cm off the chest: lost
    (0.01, ("leftHand", "leftForeArm"), None),  # adjacent segments are never contacts
])
def test_source_self_contacts_kept_by_the_robot(g1, robot_gap, labels, expected):
    ev = RobotEvaluator(g1, EvalSettings(self_collision=False))
    qs = np.repeat(_standing(g1)[None], 3, axis=0)
    local = np.array([[0.0, 0.0, 0.0], [robot_gap, 0.0, 0.0]])  # two robot points on the pelvis
    src = np.array([[0.0, 0.0, 1.0], [0.015, 0.0, 1.0]])  # 1.5 cm apart: a contact at 2 cm
    faces = np.array([[0, 0, 0], [1, 1, 1]])
    motion = SurfaceMotion(src, faces, None, FPS, 3, lambda ids: np.repeat(src[None], len(ids), axis=0))
    corr = PointCorrespondence(np.array([1, 1]), local, None, np.array([0, 1]), np.tile([1.0, 0, 0], (2, 1)),
                               np.array([INDEX[labels[0]], INDEX[labels[1]]]))
    rep = ev.evaluate(_traj(g1, qs), source=motion, correspondence=corr)
    sc = rep.metrics["fidelity"]["self_contacts"]
    assert sc["source_pairs"] == (0 if expected is None else 3)
    assert sc["recall"] == expected


@pytest.mark.parametrize("robot_normal, angle", [((0.0, 0.0, 1.0), 0.0), ((1.0, 0.0, 0.0), 90.0)])
def test_normal_angles_next_to_self_contacts(g1, robot_normal, angle):
    ev = RobotEvaluator(g1, EvalSettings(self_collision=False))
    qs = np.repeat(_standing(g1)[None], 3, axis=0)  # root unrotated: joint 1's frame is the world's
    tri = np.array([[0.0, 0.0, 1.0], [0.01, 0.0, 1.0], [0.0, 0.01, 1.0]])  # normal +z
    src = np.concatenate([tri, tri + [0.015, 0.0, 0.0]])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    motion = SurfaceMotion(src, faces, None, FPS, 3, lambda ids: np.repeat(src[None], len(ids), axis=0))
    local = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    corr = PointCorrespondence(np.array([1, 1]), local, np.tile(robot_normal, (2, 1)), np.array([0, 1]),
                               np.full((2, 3), 1 / 3), np.array([INDEX["leftHand"], INDEX["torso"]]))
    fid = ev.evaluate(_traj(g1, qs), source=motion, correspondence=corr).metrics["fidelity"]
    assert fid["normal_angle_mean_deg"] == pytest.approx(angle, abs=1e-6)
    assert fid["self_contacts"]["source_pairs"] == 3 and fid["self_contacts"]["recall"] == 1.0


def test_correspondence_without_source_is_an_error(g1, evaluator):
    qs = np.repeat(_standing(g1)[None], 2, axis=0)
    corr = PointCorrespondence(np.array([1]), np.zeros((1, 3)), None, np.array([0]), np.array([[1.0, 0, 0]]),
                               np.array([0]))
    with pytest.raises(InputError, match="source"):
        evaluator.evaluate(_traj(g1, qs), correspondence=corr)


# ------------------------------------------------------------------------------------------ reports
def test_report_json_and_summary(g1, evaluator, tmp_path):
    q = _standing(g1)
    a = np.repeat(q[None], 4, axis=0)
    b = a.copy()
    b[:, 2] -= 0.03
    ra, rb = evaluator.evaluate(_traj(g1, a)), evaluator.evaluate(_traj(g1, b))
    path = rb.write(tmp_path / "clip.json")
    loaded = json.loads(path.read_text())
    assert loaded["floor"]["max_depth"] == pytest.approx(0.03, abs=1e-9)
    assert "series" not in loaded["joint_limits"]
    s = summarize([ra, loaded])
    assert [r["floor_max_cm"] for r in s["rows"]] == pytest.approx([0.0, 3.0], abs=1e-6)
    assert s["mean"]["floor_max_cm"] == pytest.approx(1.5, abs=1e-6)
    assert s["max"]["floor_max_cm"] == pytest.approx(3.0, abs=1e-6)
    assert "contact_recall" not in s["columns"]
    # every printed column says its unit under its name (the depths in cm, speeds in m/s)
    assert s["units"]["floor_max_cm"] == "cm" and s["units"]["slide_mean"] == "m/s"
    _check_table(s)


def test_the_summary_reports_the_root_jerk(g1, evaluator):
    q = _standing(g1)
    qs = np.repeat(q[None], 12, axis=0)
    t = np.arange(12) / FPS
    qs[:, 2] += 0.5 * t**3  # the root rises with a jerk of 3 m/s^3, the joints stay still
    s = summarize([evaluator.evaluate(_traj(g1, qs))])
    assert s["rows"][0]["root_jerk_p95"] == pytest.approx(3.0, rel=1e-6) and s["units"]["root_jerk_p95"] == "m/s3"
    assert s["rows"][0]["jerk_p95"] == pytest.approx(0.0, abs=1e-9)


def _check_table(s: dict) -> None:
    """The units line lists each column's unit, and units and values end where their names do."""
    header, units_line, *rows = format_table(s).splitlines()
    assert units_line.split() == [f"({s['units'][c]})" for c in s["columns"] if s["units"][c]]
    for c in s["columns"]:
        end = header.index(c) + len(c)
        if s["units"][c]:
            assert units_line[:end].endswith(f"({s['units'][c]})"), c
        for row in rows:
            assert row[:end] == row[:end].rstrip() and row[end:end + 1] in ("", " "), (c, row)


def test_table_columns_longer_than_their_values_stay_aligned():
    cols = ["planted_slide_mean", "floor_max_cm", "planted_source_mean"]
    row = {"clip": "a_long_clip_name.npz", "planted_slide_mean": 0.0007002, "floor_max_cm": 0.042,
           "planted_source_mean": 0.0001939}
    s = {"columns": cols, "units": {"planted_slide_mean": "m/s", "floor_max_cm": "cm", "planted_source_mean": "m/s"},
         "rows": [row], "mean": {c: row[c] for c in cols}, "max": {c: row[c] for c in cols}}
    _check_table(s)


def test_unnamed_columns_of_the_wrong_count_are_an_error(g1, evaluator):
    qs = np.zeros((2, 7 + 5))
    qs[:, 6] = 1.0
    with pytest.raises(InputError, match="joint columns"):
        evaluator.evaluate(Trajectory.from_qpos(qs, None, FPS))


# ------------------------------------------------------------------------------------------ shared data
@pytest.mark.shared_data
def test_shared_gmr_clip_matches_the_data_readme(g1, evaluator, shared_data):
    traj = read_trajectory(shared_data / "gmr" / "cmu_131_01_g1_h1.75.npz")
    m = evaluator.evaluate(traj).metrics
    assert m["floor"]["max_depth"] == pytest.approx(0.043, abs=0.002)
    assert 0.02 <= m["floor"]["median_clearance"] <= 0.03  # feet hovering 2-3 cm
    assert 0.08 <= m["foot_sliding"]["median"] <= 0.25  # README: ~0.15 m/s in contact
    assert m["joint_limits_description"]["count"] == 0  # against the URDF's own limits


@pytest.mark.shared_data
def test_shared_gmr_clip_against_its_bvh_source(g1, evaluator, shared_data):
    from umr_pin.sources.bvh_drive import bvh_surface_motion

    source = bvh_surface_motion(shared_data / "bvh" / "cmu_131_01.bvh")
    traj = read_trajectory(shared_data / "gmr" / "cmu_131_01_g1_h1.75.npz")  # every 4th BVH frame
    m = evaluator.evaluate(traj, source=source).metrics
    assert m["contacts"]["recall"] > 0.6 and m["contacts"]["precision"] > 0.6  # a walk keeps most contacts
    # GMR keeps the clip's own heading; our source starts facing +x: the yaw fit finds the turn
    assert abs(m["root_path"]["yaw_offset_deg"]) > 30
    assert m["root_path"]["max"] < 0.5 < m["root_path"]["max_unaligned"]


def test_unique_rows_is_numpys_unique_on_rows(rng):
    # a grid of few values: many exact copies and rows equal in one or two columns only
    v = rng.integers(0, 4, size=(5000, 3)).astype(float) * 0.25 - 0.3
    v[::7] += 1e-12  # near but not exact copies stay apart
    ref = np.unique(v, axis=0)
    got = unique_rows(v)
    assert got.shape == ref.shape and np.array_equal(got, ref)
    assert len(ref) > 64  # the near copies are distinct rows
    assert np.array_equal(unique_rows(v[:1]), v[:1]) and unique_rows(np.zeros((0, 3))).shape == (0, 3)
