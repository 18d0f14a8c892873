"""The per-clip entry point (umr_pin.batch.pipeline) and `umr-pin batch` end to end on the real pipeline."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from batch_fakes import write_bvh_clip

from umr_pin.batch.jobs import FrameSelection
from umr_pin.batch.pipeline import batch_settings, retarget_clip, split_settings
from umr_pin.cli import main
from umr_pin.errors import ConfigError, InputError
from umr_pin.io.result import RetargetResult


def test_batch_settings_merge_options_and_split_back():
    s = batch_settings({"solver": {"iters": 2}}, mode="bidirectional",
                       source={"format": "auto", "unit": 0.01, "up": None}, fps=20.0)
    assert s["mode"] == "bidirectional" and s["source"] == {"unit": 0.01} and s["output"] == {"fps": 20.0}
    solve, options, fps = split_settings(s)
    assert solve.mode == "bidirectional" and solve.solver.iters == 2
    assert options.unit == 0.01 and options.up is None and options.format == "auto" and fps == 20.0
    assert batch_settings({}) == {}  # nothing given: nothing written (the settings hash stays as before)


@pytest.mark.parametrize("config, kwargs, needle", [
    ({"solver": {"itres": 3}}, {}, "itres"),
    ({"source": {"unit": 1.0}}, {}, "source"),
    ({}, {"mode": "backwards"}, "mode"),
    ({}, {"fps": 0.0}, "--fps"),
    ({}, {"source": {"format": "fbx"}}, "--format"),
])
def test_batch_settings_reject_bad_keys_and_options(config, kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        batch_settings(config, **kwargs)


def test_retarget_clip_rejects_a_corrupt_source_and_an_empty_selection(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_bytes(b"garbage")
    with pytest.raises(InputError, match="bad.bvh"):
        retarget_clip(bad, "g1", tmp_path / "o.npz", {}, FrameSelection(), None)
    src = write_bvh_clip(tmp_path / "a.bvh", n_frames=4)
    with pytest.raises((ConfigError, InputError)):  # leaves no frame, or the toy skeleton cannot drive Anny
        retarget_clip(src, "g1", tmp_path / "o.npz", {}, FrameSelection(start=10), None)
    assert not (tmp_path / "o.npz").exists()


def test_retarget_clip_rejects_a_non_correspondence_mapping(shared_data, tmp_path):
    src = min((shared_data / "bvh").glob("*.bvh"))
    with pytest.raises(InputError, match="--correspondence"):
        retarget_clip(src, "g1", tmp_path / "o.npz", {}, FrameSelection(end=2), {"marker": np.ones(1)})


def test_cached_robot_gives_the_same_clip_as_a_fresh_one(shared_data, small_g1_correspondence, tmp_path):
    from umr_pin.batch import pipeline as bp
    from umr_pin.correspondence.correspondence import Correspondence

    _, path = small_g1_correspondence
    corr = Correspondence.load(path)
    a, b = sorted((shared_data / "bvh").glob("*.bvh"))[:2]
    frames = FrameSelection(end=8, stride=2)
    bp.ROBOTS = bp.RobotCache()
    retarget_clip(b, "g1", tmp_path / "fresh.npz", {}, frames, corr)
    cached = bp.ROBOTS.get("g1")
    retarget_clip(a, "g1", tmp_path / "a.npz", {}, frames, corr)  # another clip on the same objects
    retarget_clip(b, "g1", tmp_path / "again.npz", {}, frames, corr)
    assert len(bp.ROBOTS) == 1 and bp.ROBOTS.get("g1") is cached
    fresh, again = (RetargetResult.load(tmp_path / n).qpos for n in ("fresh.npz", "again.npz"))
    np.testing.assert_allclose(again, fresh, atol=1e-3)  # solves agree to ~1e-4 (docs/architecture.md)


def test_batch_end_to_end_on_cmu_clips(shared_data, small_g1_correspondence, tmp_path, capsys):
    robot, corr = small_g1_correspondence
    motions = tmp_path / "motions"
    motions.mkdir()
    clips = sorted((shared_data / "bvh").glob("*.bvh"))[:2]
    assert len(clips) == 2
    for c in clips:
        shutil.copy(c, motions / c.name)
    (motions / "corrupt.bvh").write_text("HIERARCHY\nROOT Hips\n{ garbage")
    out = tmp_path / "out"
    argv = ["batch", "--robot", "g1", "--motion-folder", str(motions), "--output-root", str(out),
            "--correspondence", str(corr), "--end", "12", "--stride", "4", "--workers", "2", "--quiet",
            "--mode", "sequential", "--fps", "15"]
    assert main(argv) == 1  # the corrupt clip failed, the others are done
    summary = json.loads((out / "batch_summary.json").read_text())
    status = {c["name"]: c["status"] for c in summary["clips"]}
    assert status == {clips[0].name: "ok", clips[1].name: "ok", "corrupt.bvh": "failed"}
    failed = next(c for c in summary["clips"] if c["status"] == "failed")
    assert "corrupt.bvh" in failed["error"] and "NotImplementedError" not in failed["error"]
    for c in clips:
        res = RetargetResult.load(out / f"{c.stem}_g1.npz")
        assert res.robot_id == "g1" and res.joint_names == robot.joint_names
        assert res.source_format == "bvh" and res.fps == pytest.approx(15.0)
        assert res.qpos.shape[1] == robot.nq and np.all(np.isfinite(res.qpos))
        assert set(np.asarray(res.frame_ids).tolist()) <= {0, 4, 8}
        q = res.qpos[:, 7:]
        assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    capsys.readouterr()
    # rerun: the finished clips are skipped, the corrupt one is tried again and fails again
    assert main(argv) == 1
    summary = json.loads((out / "batch_summary.json").read_text())
    status = {c["name"]: c["status"] for c in summary["clips"]}
    assert status == {clips[0].name: "skipped", clips[1].name: "skipped", "corrupt.bvh": "failed"}
    assert "2 skipped" in capsys.readouterr().out


def test_batch_unknown_config_key_fails_before_any_clip(tmp_path, capsys):
    motions = tmp_path / "m"
    write_bvh_clip(motions / "a.bvh")
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[solver]\nitres = 3\n")
    out = tmp_path / "out"
    assert main(["batch", "--robot", "g1", "--motion-folder", str(motions), "--output-root", str(out),
                 "--config", str(cfg), "--quiet"]) == 2
    assert "itres" in capsys.readouterr().err
    assert not out.exists()  # nothing ran, nothing was written
