"""Headless renders: image sizes, the robot inside the frame, GIF frame counts, plots."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from umr_pin.robot.model import RobotModel
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.viz.plots import plot_report_series
from umr_pin.viz.render import (
    Camera,
    LIGHT,
    cluster_mesh,
    contact_sheet,
    draw_panel,
    heading_deg,
    render_gif,
    render_robot,
    robot_render_mesh,
)


@pytest.fixture(scope="module")
def g1():
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def rmesh(g1):
    return robot_render_mesh(g1)


def _ink(path) -> np.ndarray:
    """(H, W) bool: coloured pixels (robot blue-grey, source tan); background, floor line and text are grey."""
    img = np.asarray(Image.open(path).convert("RGB"), dtype=int)
    return (img.max(axis=2) - img.min(axis=2)) > 12


def test_render_robot_size_and_robot_in_the_middle(g1, rmesh, tmp_path):
    q = g1.set_root_on_floor(g1.neutral())
    path = render_robot(g1, q, tmp_path / "pose.png", size=(320, 400), rmesh=rmesh)
    ink = _ink(path)
    assert ink.shape == (400, 320)
    rows, cols = np.nonzero(ink)
    # the robot fills the middle: a tall blob centred horizontally, not touching the side edges
    assert 0.35 * 320 < cols.mean() < 0.65 * 320
    span = rows.max() - rows.min()  # the view spans 1.2 robot heights over the narrower side (320 px)
    assert 0.75 * 320 / 1.2 < span < 320 / 1.2 + 2
    assert ink[:, :10].sum() == 0 and ink[:, -10:].sum() == 0
    assert ink[150:250, 130:190].mean() > 0.5  # the torso


def test_view_follows_the_root_and_the_back_view_mirrors_the_front(g1, rmesh, tmp_path):
    q = g1.set_root_on_floor(g1.neutral())
    q[7 + g1.joint_index("left_shoulder_roll_joint")] = 1.5  # left arm out: the pose is not symmetric
    render = lambda q_, name, az: _ink(render_robot(g1, q_, tmp_path / name, size=(200, 200), rmesh=rmesh,
                                                    camera=Camera(az, 0)))
    front = render(q, "front.png", 0)
    q2 = q.copy()
    q2[1] += 2.0
    assert (front != render(q2, "moved.png", 0)).mean() < 0.01  # the view follows the root
    back = render(q, "back.png", 180)
    assert (back != np.fliplr(front)).mean() < 0.02  # orthographic: the back silhouette is the mirrored front
    assert (back != front).mean() > 0.01
    cols = np.nonzero(front)[1]
    assert cols.max() - 100 > 100 - cols.min() + 15  # the raised left arm reaches out on screen right


def test_contact_sheet_has_a_robot_row_and_a_source_row(g1, tmp_path):
    T = 8
    qs = np.repeat(g1.set_root_on_floor(g1.neutral())[None], T, axis=0)
    box = np.array([[x, y, z] for x in (-0.15, 0.15) for y in (-0.2, 0.2) for z in (0.0, 1.7)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    src = SurfaceMotion(box, faces, None, 30.0, T, lambda ids: np.repeat(box[None], len(ids), axis=0))
    path = contact_sheet(g1, qs, tmp_path / "sheet.png", frames=[0, 4, 7], source=src, panel=120)
    ink = _ink(path)
    assert ink.shape == (240, 360)
    for k in range(3):
        assert ink[10:110, k * 120 + 20:(k + 1) * 120 - 20].mean() > 0.05  # robot panel
        assert ink[130:230, k * 120 + 20:(k + 1) * 120 - 20].mean() > 0.1  # source panel


def test_gif_has_one_frame_per_stride_and_its_size(g1, tmp_path):
    T = 9
    qs = np.repeat(g1.set_root_on_floor(g1.neutral())[None], T, axis=0)
    qs[:, 7 + g1.joint_index("left_shoulder_roll_joint")] = np.linspace(0, 1.5, T)
    path = render_gif(g1, qs, tmp_path / "clip.gif", fps=30.0, stride=3, size=120)
    img = Image.open(path)
    assert img.n_frames == 3 and img.size == (120, 120)
    frames = []
    for k in range(3):
        img.seek(k)
        frames.append(np.asarray(img.convert("L"), dtype=int))
    assert np.abs(frames[0] - frames[2]).mean() > 0.5  # the arm moved


def test_vertex_clustering_keeps_a_coarse_mesh_and_merges_a_fine_one():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)  # edges ~ 5 cm
    fine = cluster_mesh(sphere.vertices, sphere.faces, cell=0.001)
    assert len(fine.faces) == len(sphere.faces) and len(fine.counts) == len(sphere.vertices)
    coarse = cluster_mesh(sphere.vertices, sphere.faces, cell=0.2)
    assert 0 < len(coarse.faces) < 0.2 * len(sphere.faces)
    moved = sphere.vertices + [1.0, 2.0, 3.0]
    np.testing.assert_allclose(coarse.vertices(moved), coarse.vertices(sphere.vertices) + [1.0, 2.0, 3.0])
    assert np.linalg.norm(coarse.vertices(sphere.vertices), axis=1).max() <= 0.5 + 1e-9  # means stay inside


def test_heading_of_a_robot_turned_by_90_degrees(g1):
    q = g1.neutral()
    assert heading_deg(g1, q) == pytest.approx(0.0, abs=1e-9)
    q[3:7] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    assert heading_deg(g1, q) == pytest.approx(90.0)


def test_metric_series_plot(tmp_path):
    series = {"lowest_height": np.linspace(0, 0.1, 30), "max_joint_speed": np.ones(30)}
    path = plot_report_series(series, 30.0, tmp_path / "series.png", title="clip")
    img = Image.open(path)
    assert img.size[0] == 800 and img.size[1] == round((1.6 * 2 + 0.6) * 100)


def test_a_panel_puts_a_square_where_the_camera_says_with_its_shade():
    # camera at azimuth 0, elevation 0: screen right = +y, screen up = +z; a unit square in the
    # y-z plane (normal +x) centred on the view, 1 m either side over 100 px: pixels 25..75
    sq = np.array([[0.0, -0.5, -0.5], [0.0, 0.5, -0.5], [0.0, 0.5, 0.5], [0.0, -0.5, 0.5]])
    tris = sq[[[0, 1, 2], [0, 2, 3]]]
    color = np.array([0.6, 0.5, 0.4])
    img = np.asarray(draw_panel(tris, Camera(0.0, 0.0), color, (100, 100), np.zeros(3), 1.0, floor_z=-0.8))
    expected = np.rint(255 * (0.35 + 0.65 * abs(LIGHT[0])) * color)
    np.testing.assert_allclose(img[28:72, 28:72].reshape(-1, 3), np.broadcast_to(expected, (44 * 44, 3)), atol=1)
    assert (img[5:20, 5:95] == 255).all() and (img[28:72, 5:20] == 255).all()  # background around it
    floor_rows = np.flatnonzero((img[:, 5] < 250).any(axis=1))
    assert floor_rows.min() >= 89 and floor_rows.max() <= 91  # the floor z = -0.8 at pixel row 50 + 40


def test_a_hand_raised_overhead_stays_inside_the_panel(g1, rmesh, tmp_path):
    q = g1.set_root_on_floor(g1.neutral())
    up = q.copy()
    up[7 + g1.joint_index("left_shoulder_pitch_joint")] = -2.5  # the arm up, its elbow bent a little
    up[7 + g1.joint_index("left_elbow_joint")] = 0.5
    data = g1.model.createData()
    assert rmesh.triangles(g1.model, data, up)[..., 2].max() > 1.1 * g1.height  # above the standing view
    ink = _ink(render_robot(g1, up, tmp_path / "up.png", size=(200, 200), rmesh=rmesh))
    assert ink[:3].sum() == 0 and ink[-3:].sum() == 0  # neither the hand nor the feet cut at an edge
    standing = _ink(render_robot(g1, q, tmp_path / "stand.png", size=(200, 200), rmesh=rmesh))
    rows = np.nonzero(standing)[0]
    assert 0.75 * 200 / 1.2 < rows.max() - rows.min() < 200 / 1.2 + 2  # the standing view is unchanged


def test_a_contact_sheet_draws_its_robot_row_at_one_scale(g1, rmesh, tmp_path):
    stand = g1.set_root_on_floor(g1.neutral())
    up = stand.copy()
    up[7 + g1.joint_index("left_shoulder_pitch_joint")] = -2.5
    up[7 + g1.joint_index("left_elbow_joint")] = 0.5
    top = rmesh.triangles(g1.model, g1.model.createData(), up)[..., 2].max()

    def standing_span(qs, name):
        ink = _ink(contact_sheet(g1, np.stack(qs), tmp_path / name, panel=200, rmesh=rmesh))
        rows = np.nonzero(ink[:, :200])[0]  # the first column: the standing robot
        return rows.max() - rows.min()

    alone, beside = standing_span([stand, stand], "alone.png"), standing_span([stand, up], "beside.png")
    # beside a raised hand the standing robot is drawn at the raised hand's scale: smaller by height / top
    assert beside == pytest.approx(alone * g1.height / top, abs=2)
