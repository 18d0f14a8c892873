"""`umr-pin retarget` and `umr-pin demo` end to end at small settings, and their error handling."""

from __future__ import annotations

import json

import numpy as np
import pytest

from umr_pin.cli import main
from umr_pin.io.result import RetargetResult


def test_retarget_demo_writes_a_result_and_prints_joints(small_g1_correspondence, tmp_path, capsys):
    robot, corr = small_g1_correspondence
    out = tmp_path / "demo_g1.npz"
    rc = main(["retarget", "demo", "--robot", "g1", "--correspondence", str(corr), "--end", "12",
               "--out", str(out)])
    assert rc == 0
    captured = capsys.readouterr()
    assert str(out) in captured.out
    assert "left_hip_pitch_joint" in captured.err  # the robot's joint names are printed
    res = RetargetResult.load(out)
    assert res.qpos.shape == (12, robot.nq)
    assert res.joint_names == robot.joint_names
    assert res.fps == pytest.approx(30.0)
    np.testing.assert_array_equal(res.frame_ids, np.arange(12))
    assert res.source_format == "demo" and res.robot_id == "g1"
    q = res.qpos[:, 7:]
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)


def test_stride_and_fps_resample(small_g1_correspondence, tmp_path):
    _, corr = small_g1_correspondence
    out = tmp_path / "s.npz"
    assert main(["retarget", "demo", "--robot", "g1", "--correspondence", str(corr), "--end", "24",
                 "--stride", "3", "--quiet", "--out", str(out)]) == 0
    res = RetargetResult.load(out)
    assert res.fps == pytest.approx(10.0) and len(res.qpos) == 8
    np.testing.assert_array_equal(res.frame_ids, np.arange(0, 24, 3))
    out2 = tmp_path / "s20.npz"
    assert main(["retarget", "demo", "--robot", "g1", "--correspondence", str(corr), "--end", "24",
                 "--stride", "3", "--fps", "20", "--quiet", "--out", str(out2)]) == 0
    res2 = RetargetResult.load(out2)
    assert res2.fps == pytest.approx(20.0) and len(res2.qpos) == 15
    # resampled frames at the original sample times are the solved ones (two solves of the same
    # frames agree bit for bit: docs/architecture.md, "Repeatability")
    from umr_pin.pipeline import resample_result

    np.testing.assert_allclose(resample_result(res, 20.0).qpos[::2], res.qpos, atol=1e-12)
    np.testing.assert_allclose(res2.qpos[::2], res.qpos, rtol=0, atol=1e-12)
    # and the frames between them are the joint-space midpoints
    np.testing.assert_allclose(res2.qpos[1::2, 7:], 0.5 * (res2.qpos[:-1:2, 7:] + res2.qpos[2::2, 7:]), atol=1e-12)


def test_demo_command_writes_result_picture_and_metrics(small_g1_correspondence, tmp_path, capsys):
    _, corr = small_g1_correspondence
    rc = main(["demo", "--robot", "g1", "--correspondence", str(corr), "--end", "10", "--no-gif",
               "--quiet", "--out-dir", str(tmp_path)])
    assert rc == 0
    for name in ("demo_g1.npz", "demo_g1.png", "demo_g1_metrics.json"):
        assert (tmp_path / name).is_file(), name
    metrics = json.loads((tmp_path / "demo_g1_metrics.json").read_text())
    assert metrics["frames"] == 10 and metrics["joint_limits"]["count"] == 0
    # the summary says the planted-foot sliding the report holds, and the source's own
    ps = metrics["planted_sliding"]
    assert ps["frames"] > 0
    err = capsys.readouterr().err
    assert (f"foot sliding where the source foot is planted {100 * ps['mean']:.2f} cm/s (source "
            f"{100 * ps['source_mean']:.2f})") in err
    # and the near-floor foot speed in the same unit, named for what it counts
    fs, ss = metrics["foot_sliding"], metrics["source_foot_sliding"]
    assert (f"feet below 5 cm, swing included: {100 * fs['mean']:.1f} cm/s (source, at the robot's scale: "
            f"{100 * ss['mean']:.1f})") in err


@pytest.mark.parametrize("argv, needle", [
    (["retarget", "demo", "--robot", "no_such_robot"], "no_such_robot"),
    (["retarget", "missing.bvh", "--robot", "g1"], "missing.bvh"),
    (["retarget", "demo", "--robot", "g1", "--stride", "0"], "--stride"),
])
def test_errors_print_one_line_and_exit_2(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_unknown_config_key_is_an_error(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[solver]\nitres = 3\n")
    assert main(["retarget", "demo", "--robot", "g1", "--config", str(cfg)]) == 2
    assert "itres" in capsys.readouterr().err


def test_unknown_format_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["retarget", "demo", "--robot", "g1", "--format", "fbx"])
    assert e.value.code == 2
