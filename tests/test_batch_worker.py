"""One clip in a worker (umr_pin.batch.worker.run_clip), run in this process."""

from __future__ import annotations

import numpy as np
import pytest
from batch_fakes import write_bvh_clip

from umr_pin.batch.jobs import BatchContext, ClipJob, FrameSelection
from umr_pin.batch.skip import up_to_date
from umr_pin.batch.worker import (
    load_correspondence,
    resolve_pipeline,
    run_clip,
    staging_path,
)
from umr_pin.errors import ConfigError, InputError
from umr_pin.io.result import RetargetResult


def _job(tmp_path, src, frames=None):
    return ClipJob(name=src.name, input_path=str(src), output_path=str(tmp_path / "out" / f"{src.stem}_tiny.npz"),
                   robot="tiny", frames=frames or FrameSelection(), settings={"gain": 2.5}, settings_hash="s", input_hash="i")


def test_ok_clip_is_published_stamped_with_the_selected_frames(tmp_path):
    src = write_bvh_clip(tmp_path / "walk.bvh", n_frames=10)
    job = _job(tmp_path, src, FrameSelection(start=1, end=9, stride=3))
    out = run_clip(job, BatchContext("tiny", pipeline="batch_fakes:fake_pipeline"))
    assert out.status == "ok" and out.error is None and out.frames == 3 and out.seconds >= 0
    res = RetargetResult.load(job.output_path)
    np.testing.assert_array_equal(res.frame_ids, [1, 4, 7])
    np.testing.assert_allclose(res.qpos[:, 8], 2.5)  # the settings reached the per-clip function
    assert up_to_date(job).frames == 3
    assert out.flags == up_to_date(job).flags == {"fallback": 0, "trust_region": 1,
                                                  "relaxed": 0}
    assert not staging_path(job.output_path).exists()


def test_corrupt_source_fails_with_the_reader_message_and_leaves_nothing(tmp_path):
    src = tmp_path / "bad.bvh"
    src.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    job = _job(tmp_path, src)
    out = run_clip(job, BatchContext("tiny", pipeline="batch_fakes:fake_pipeline"))
    assert out.status == "failed" and out.error.startswith("InputError: ") and "bad.bvh" in out.error
    assert out.traceback is None  # a user error needs no traceback
    assert not (tmp_path / "out" / "bad_tiny.npz").exists()
    assert list((tmp_path / "out").iterdir()) == []


def test_unexpected_exception_keeps_a_traceback(tmp_path):
    src = write_bvh_clip(tmp_path / "a.bvh")
    out = run_clip(_job(tmp_path, src), BatchContext("tiny", pipeline="batch_fakes:raising_pipeline"))
    assert out.status == "failed"
    assert out.error == "RuntimeError: a bug in the per-clip function"
    assert "raising_pipeline" in out.traceback
    assert list((tmp_path / "out").iterdir()) == []  # its partial staging file was removed


def test_a_function_that_writes_nothing_fails(tmp_path):
    src = write_bvh_clip(tmp_path / "a.bvh")
    out = run_clip(_job(tmp_path, src), BatchContext("tiny", pipeline="batch_fakes:no_output_pipeline"))
    assert out.status == "failed" and "without writing" in out.error


def test_correspondence_passed_in_is_used(tmp_path):
    src = write_bvh_clip(tmp_path / "a.bvh")
    job = _job(tmp_path, src)
    run_clip(job, BatchContext("tiny", pipeline="batch_fakes:fake_pipeline"), {"marker": np.array([7.0])})
    np.testing.assert_allclose(RetargetResult.load(job.output_path).qpos[:, 7], 7.0)


def test_resolve_pipeline_and_load_correspondence_errors(tmp_path):
    assert resolve_pipeline("batch_fakes:fake_pipeline").__name__ == "fake_pipeline"
    for bad in ("nocolon", "batch_fakes:missing", "no_such_module_xyz:f", "batch_fakes:JOINTS"):
        with pytest.raises(ConfigError, match="--pipeline"):
            resolve_pipeline(bad)
    assert load_correspondence(None) is None
    (tmp_path / "c.npz").write_text("not a zip")
    with pytest.raises(InputError, match="--correspondence"):
        load_correspondence(tmp_path / "c.npz")
