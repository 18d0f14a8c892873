"""Scenes on the command line: ``umr-pin retarget --scene/--object/--object-poses/--scene-up`` and
``umr-pin demo --interaction`` end to end at small settings (the small G1 correspondence, 5 frames)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from umr_pin.cli import main
from umr_pin.conventions import yup_to_zup
from umr_pin.io.result import RetargetResult

FRAMES = ["--end", "5"]


def _box(path, lo, hi, R=None):
    """Write an axis-aligned box [lo, hi] (world, metres), its vertices rotated by ``R``, to ``path``."""
    import trimesh

    m = trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))
    R = np.eye(3) if R is None else R
    trimesh.Trimesh(m.vertices @ R.T, m.faces, process=False).export(path)
    return str(path)


@pytest.fixture(scope="module")
def feet_box():
    """(lo, hi) of an 8 cm high box under the demo source's feet at frame 0 (they start inside it)."""
    from umr_pin.sources.demo import demo_motion

    motion = demo_motion()
    v = motion.vertices(np.array([0]))[0]
    feet = v[v[:, 2] < v[:, 2].min() + 0.05]
    c = feet[:, :2].mean(axis=0)
    return np.array([c[0] - 0.3, c[1] - 0.3, 0.0]), np.array([c[0] + 0.3, c[1] + 0.3, 0.08]), motion.n_frames


def _retarget(corr, out, *extra):
    assert main(["retarget", "demo", "--robot", "g1", "--correspondence", str(corr), *FRAMES, "--quiet",
                 "--out", str(out), *extra]) == 0
    return RetargetResult.load(out).qpos


def test_retarget_scene_options(small_g1_correspondence, feet_box, tmp_path):
    _, corr = small_g1_correspondence
    lo, hi, n_frames = feet_box
    free = _retarget(corr, tmp_path / "free.npz")
    # far away (static mesh and a moving object): no contact, no rows -> the scene-free result
    far = _box(tmp_path / "far.obj", lo + [50, 0, 0], hi + [50, 0, 0])
    poses = tmp_path / "poses.csv"
    rows = np.tile([60.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0], (n_frames, 1))
    np.savetxt(poses, rows, delimiter=",", header="px,py,pz,qx,qy,qz,qw")
    q_far = _retarget(corr, tmp_path / "far.npz", "--scene", far, "--object", far, "--object-poses", str(poses))
    np.testing.assert_array_equal(q_far, free)
    # a box around the feet changes the result
    near = _box(tmp_path / "near.obj", lo, hi)
    q_near = _retarget(corr, tmp_path / "near.npz", "--scene", near)
    assert np.abs(q_near - free).max() > 1e-2


def test_scene_up_y_reads_a_y_up_file_into_the_z_up_scene(tmp_path):
    import argparse

    from umr_pin.commands.retarget import add_arguments, scene_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    lo, hi = np.array([0.2, -0.1, 0.0]), np.array([0.6, 0.3, 0.15])
    z = _box(tmp_path / "z.obj", lo, hi)
    y = _box(tmp_path / "y.stl", lo, hi, yup_to_zup().T)
    sz = scene_from_args(p.parse_args(["demo", "--robot", "g1", "--scene", z]), 10)
    sy = scene_from_args(p.parse_args(["demo", "--robot", "g1", "--scene", y, "--scene-up", "y"]), 10)
    vz, vy = sz.objects[0].world_vertices(0), sy.objects[0].world_vertices(0)
    np.testing.assert_allclose(np.sort(vy, axis=0), np.sort(vz, axis=0), atol=1e-9)
    np.testing.assert_allclose(vz.min(0), lo, atol=1e-12)
    assert scene_from_args(p.parse_args(["demo", "--robot", "g1"]), 10) is None


@pytest.mark.parametrize("extra, needle", [
    (["--object", "box.obj"], "--object-poses"),       # a mesh without its poses
    (["--scene", "missing.obj"], "missing.obj"),
    (["--object", "box.obj", "--object-poses", "short.csv"], "short.csv"),  # 2 rows, not one per frame
])
def test_scene_option_errors_exit_2(extra, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _box(tmp_path / "box.obj", [0, 0, 0], [1, 1, 1])
    np.savetxt(tmp_path / "short.csv", np.tile([0, 0, 0, 0, 0, 0, 1.0], (2, 1)), delimiter=",")
    assert main(["retarget", "demo", "--robot", "g1", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "out").exists()


def test_demo_interaction_writes_its_files(small_g1_correspondence, tmp_path):
    from umr_pin.sources.interaction_demo import interaction_demo

    robot, corr = small_g1_correspondence
    mask, height = interaction_demo("step_box").stance["Left"]
    on = int(np.flatnonzero(mask & (height > 0))[0])  # 5 frames from where the left foot stands on the box
    assert main(["demo", "--interaction", "step_box", "--robot", "g1", "--correspondence", str(corr),
                 "--start", str(on), "--end", str(on + 5), "--no-gif", "--quiet", "--out-dir", str(tmp_path)]) == 0
    for name in ("step_box_g1.npz", "step_box_g1.png", "step_box_g1_metrics.json"):
        assert (tmp_path / name).is_file(), name
    res = RetargetResult.load(tmp_path / "step_box_g1.npz")
    assert res.qpos.shape == (5, robot.nq)
    assert res.source_path == interaction_demo("step_box").motion.provenance["path"]  # the step_box clip, not the demo
    metrics = json.loads((tmp_path / "step_box_g1_metrics.json").read_text())
    box = metrics["scene"]["objects"]["box"]
    assert 0.0 <= box["max_depth"] <= 5e-3 and 0 <= box["worst_frame"] < 5
    # the foot on the box: source contacts, some kept.  5 frames of a small test correspondence give
    # 0.06, 0.35 or above 0.5 from run to run, with the settings of this commit and of the last ones
    # alike (solves are not bit-reproducible, the first frame starts from a rough pose, and many
    # points sit near the 2 cm tolerance); the share is measured on the full clip instead (91 %,
    # README and the closing notes), here only that the metric is wired
    contacts = metrics["scene"]["contacts"]
    assert contacts["source_contacts"] > 0 and 0.0 < contacts["share"] <= 1.0
    assert contacts["kept"] == round(contacts["share"] * contacts["source_contacts"])
    assert np.asarray(res.extras["scene_centre"]).shape == (3,)
    with pytest.raises(SystemExit):
        main(["demo", "--interaction", "jump_box"])
