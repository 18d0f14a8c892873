"""`umr-pin batch` through the real CLI (umr_pin.cli.main), with the fake per-clip function."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from batch_fakes import write_bvh_clip, write_tiny_urdf

from umr_pin.cli import main


@pytest.fixture
def args(tmp_path: Path):
    motions = tmp_path / "motions"
    write_bvh_clip(motions / "walk.bvh", n_frames=6)
    write_bvh_clip(motions / "sub" / "run.bvh", n_frames=9)
    (motions / "sub" / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n")
    robot = write_tiny_urdf(tmp_path / "tiny.urdf")
    return ["batch", "--robot", str(robot), "--motion-folder", str(motions), "--output-root", str(tmp_path / "out"),
            "--pipeline", "batch_fakes:fake_pipeline", "--workers", "2", "--quiet"]


def test_batch_with_a_corrupt_clip_exits_1_and_reports_it(args, tmp_path, capsys):
    assert main(args + ["--recursive", "--stride", "2"]) == 1
    out = capsys.readouterr().out
    assert "2 ok, 1 failed, 0 skipped" in out
    summary = json.loads((tmp_path / "out" / "batch_summary.json").read_text())
    clips = {c["name"]: c for c in summary["clips"]}
    assert clips["sub/broken.bvh"]["status"] == "failed" and "broken.bvh" in clips["sub/broken.bvh"]["error"]
    assert clips["sub/run.bvh"]["frames"] == 5 and clips["walk.bvh"]["frames"] == 3  # --stride 2 reached the clips
    assert summary["frames"] == {"start": 0, "end": None, "stride": 2}
    assert (tmp_path / "out" / "sub__run_tiny.npz").is_file()


def test_dry_run_and_config_enter_the_settings_hash(args, tmp_path, capsys):
    cfg = tmp_path / "solver.toml"
    cfg.write_text("gain = 2.0\n")
    assert main(args + ["--config", str(cfg)]) == 0
    capsys.readouterr()
    assert main([a for a in args if a != "--quiet"] + ["--config", str(cfg), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "skip  walk.bvh" in out and "dry run: 0 to run, 1 up to date" in out
    cfg.write_text("gain = 3.0\n")  # touching a setting re-runs the clip
    assert main(args + ["--config", str(cfg), "--dry-run"]) == 0
    assert "dry run: 1 to run, 0 up to date" in capsys.readouterr().out


def test_clips_with_fallback_frames_are_named_at_the_end(args, tmp_path, capsys):
    cfg = tmp_path / "fake.toml"
    cfg.write_text('[fake]\nfallback_on = "walk.bvh"\n')
    assert main([a for a in args if a != "--quiet"] + ["--recursive", "--config", str(cfg)]) == 1  # broken.bvh
    err = capsys.readouterr().err
    assert "1 clip with QP-fallback or held frames: walk.bvh (1)" in err
    summary = json.loads((tmp_path / "out" / "batch_summary.json").read_text())
    flags = {c["name"]: c["flags"] for c in summary["clips"]}
    assert flags["walk.bvh"]["fallback"] == 1 and flags["sub/run.bvh"]["fallback"] == 0
    assert flags["sub/broken.bvh"] is None  # no result, no flags


@pytest.mark.parametrize("extra, message", [
    (["--robot", "no_such_robot_xyz"], "unknown robot"),
    (["--motion-folder", "/no/such/folder"], "--motion-folder"),
    (["--ray-address", "auto"], "--ray-address needs --executor ray"),
    (["--config", "/no/such.toml"], "--config"),
    (["--pipeline", "nocolon"], "--pipeline"),
    (["--end", "0"], "--end"),
])
def test_user_errors_print_one_line_and_exit_2(args, extra, message, capsys):
    assert main(args + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("umr-pin: error:") and message in err[0]


def test_invalid_option_values_exit_2(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args + ["--workers", "0"])
    assert exc.value.code == 2 and "--workers" in capsys.readouterr().err


def test_bad_toml_is_a_config_error(args, tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("gain = = 2\n")
    assert main(args + ["--config", str(cfg)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_no_matching_clip_is_not_an_error(args, capsys):
    assert main(args + ["--pattern", "*.fbx"]) == 0
    assert "no clips match *.fbx" in capsys.readouterr().err
