"""A whole batch in local worker processes (umr_pin.batch.runner + local executor), with the fake pipeline."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from batch_fakes import read_log, write_bvh_clip, write_tiny_urdf

from umr_pin.batch import LocalExecutor, plan_batch, read_summary, run_batch
from umr_pin.batch.runner import output_root_lock
from umr_pin.correspondence.cache import save_correspondence
from umr_pin.errors import ConfigError, InputError
from umr_pin.io.result import RetargetResult

FAKE = "batch_fakes:fake_pipeline"


@pytest.fixture
def setup(tmp_path: Path):
    motions = tmp_path / "motions"
    for i, n in enumerate((4, 5, 6)):
        write_bvh_clip(motions / f"c{i}.bvh", n_frames=n)
    robot = write_tiny_urdf(tmp_path / "tiny.urdf")
    return motions, str(robot), tmp_path / "out", tmp_path / "calls.log"


def _plan(setup, **kw):
    motions, robot, out, log = setup
    settings = {"fake": {"log": str(log)}, **kw.pop("settings", {})}
    return plan_batch(motions, robot, output_root=out, settings=settings, pipeline=kw.pop("pipeline", FAKE), **kw)


def _by_name(summary):
    return {c["name"]: c for c in summary["clips"]}


def test_one_corrupt_clip_fails_the_others_finish(setup, tmp_path):
    motions, _, out, log = setup
    (motions / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    corr = tmp_path / "corr.npz"
    save_correspondence(corr, {"marker": np.array([3.0])}, key="k1")
    plan = _plan(setup, correspondence=corr)
    blas_before = os.environ.get("OPENBLAS_NUM_THREADS")
    report = run_batch(plan, LocalExecutor(workers=2), progress=False)
    assert report.exit_code == 1
    summary = read_summary(out / "batch_summary.json")
    assert summary["finished"] and summary["counts"] == {"ok": 3, "failed": 1, "skipped": 0, "pending": 0}
    clips = _by_name(summary)
    assert list(clips) == ["broken.bvh", "c0.bvh", "c1.bvh", "c2.bvh"]
    bad = clips["broken.bvh"]
    assert bad["status"] == "failed" and bad["error"].startswith("InputError:") and "broken.bvh" in bad["error"]
    assert not Path(bad["output_path"]).exists()
    for i, n in enumerate((4, 5, 6)):
        c = clips[f"c{i}.bvh"]
        assert c["status"] == "ok" and c["frames"] == n and c["error"] is None and c["seconds"] > 0
        res = RetargetResult.load(c["output_path"])
        assert res.n_frames == n and Path(c["output_path"]).name == f"c{i}_tiny.npz"
        np.testing.assert_allclose(res.qpos[:, 7], 3.0)  # the shared correspondence reached every clip
    # the correspondence was loaded once per worker: one object per process, whatever the clip count
    per_pid = defaultdict(set)
    for call in read_log(log):
        per_pid[call.pid].add(call.correspondence)
    assert all(len(ids) == 1 for ids in per_pid.values())
    assert os.getpid() not in per_pid  # clips ran in worker processes
    assert {c.threads for c in read_log(log)} == {"1"}  # one BLAS thread per worker...
    assert os.environ.get("OPENBLAS_NUM_THREADS") == blas_before  # ...without changing this process


def test_skip_by_hash_touching_a_setting_or_a_file_reruns(setup):
    motions, _, out, log = setup
    first = run_batch(_plan(setup), LocalExecutor(workers=2), progress=False)
    assert first.exit_code == 0
    assert sorted(c.clip for c in read_log(log)) == ["c0.bvh", "c1.bvh", "c2.bvh"]
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("*.npz")}

    report = run_batch(_plan(setup), LocalExecutor(workers=2), progress=False)  # nothing changed
    assert [o.status for o in report.outcomes] == ["skipped"] * 3 and [o.frames for o in report.outcomes] == [4, 5, 6]
    # a skipped clip reports the flags of the result it kept, as the run that wrote it did
    assert [o.flags for o in report.outcomes] == [o.flags for o in first.outcomes if o.status == "ok"]
    assert all(o.flags["trust_region"] == 1 for o in report.outcomes)
    assert len(read_log(log)) == 3
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.npz")} == mtimes
    assert read_summary(out / "batch_summary.json")["counts"]["skipped"] == 3  # skipped clips are listed

    report = run_batch(_plan(setup, settings={"gain": 4.0}), LocalExecutor(workers=2), progress=False)
    assert [o.status for o in report.outcomes] == ["ok"] * 3 and len(read_log(log)) == 6
    np.testing.assert_allclose(RetargetResult.load(out / "c1_tiny.npz").qpos[:, 8], 4.0)

    write_bvh_clip(motions / "c1.bvh", n_frames=9)  # new content for one file
    report = run_batch(_plan(setup, settings={"gain": 4.0}), LocalExecutor(workers=1), progress=False)
    assert [o.status for o in report.outcomes] == ["skipped", "ok", "skipped"]
    assert RetargetResult.load(out / "c1_tiny.npz").n_frames == 9

    report = run_batch(_plan(setup, settings={"gain": 4.0}), LocalExecutor(workers=2), force=True, progress=False)
    assert [o.status for o in report.outcomes] == ["ok"] * 3 and len(read_log(log)) == 10


def test_dry_run_lists_and_writes_nothing(setup):
    _, _, out, log = setup
    report = run_batch(_plan(setup), LocalExecutor(workers=2), dry_run=True)
    assert report.dry_run and [o.status for o in report.outcomes] == ["pending"] * 3
    assert not out.exists() and not log.exists()
    run_batch(_plan(setup, limit=2), LocalExecutor(workers=2), progress=False)
    report = run_batch(_plan(setup), LocalExecutor(workers=2), dry_run=True)
    assert [o.status for o in report.outcomes] == ["skipped", "skipped", "pending"]
    assert len(read_log(log)) == 2 and not (out / "c2_tiny.npz").exists()


def test_leftovers_are_removed_and_a_second_batch_is_locked_out(setup):
    out = setup[2]
    out.mkdir()
    # a staging file, an output's and a staging file's atomic-write temporaries (SIGKILL while the
    # per-clip function wrote its staging file), the summary's
    leftovers = [out / ".c0_tiny.npz.staging.npz", out / ".c1_tiny.npz.ab12cd.npz",
                 out / "..c1_tiny.npz.staging.npz.km2chdqe.npz", out / ".batch_summary.json.x1.json"]
    for p in leftovers:
        p.write_bytes(b"partial")
    unrelated = out / ".mine.txt"
    unrelated.write_text("keep")
    plan = _plan(setup)
    with output_root_lock(out), pytest.raises(InputError, match="another batch"):
        run_batch(plan, LocalExecutor(workers=1), progress=False)
    assert run_batch(plan, LocalExecutor(workers=2), progress=False).exit_code == 0
    assert not any(p.exists() for p in leftovers) and unrelated.exists()
    assert sorted(p.name for p in out.iterdir()) == [".batch.lock", ".mine.txt", "batch_summary.json",
                                                     "c0_tiny.npz", "c1_tiny.npz", "c2_tiny.npz"]


def test_a_clip_that_kills_its_worker_fails_alone(setup):
    plan = _plan(setup, settings={"fake": {"crash_on": "c1.bvh"}})
    report = run_batch(plan, LocalExecutor(workers=2), progress=False)
    status = {o.name: (o.status, o.error) for o in report.outcomes}
    assert status["c0.bvh"] == ("ok", None) and status["c2.bvh"] == ("ok", None)
    assert status["c1.bvh"][0] == "failed" and "worker process died" in status["c1.bvh"][1]
    assert report.exit_code == 1


def test_two_clips_with_one_output_name_are_refused(setup):
    motions = setup[0]
    np.savez(motions / "c0.npz", x=np.zeros(1))
    with pytest.raises(ConfigError, match="both be written"):
        _plan(setup)


def test_outputs_inside_the_motion_folder_are_not_clips(setup):
    motions, robot, _, _ = setup
    out = motions / "results"
    plan = plan_batch(motions, robot, output_root=out, recursive=True, limit=2, pipeline=FAKE)
    assert [j.name for j in plan.jobs] == ["c0.bvh", "c1.bvh"]
    run_batch(plan, LocalExecutor(workers=2), progress=False)
    assert (out / "c0_tiny.npz").is_file() and (out / "batch_summary.json").is_file()
    again = plan_batch(motions, robot, output_root=out, recursive=True, patterns=["*"], pipeline=FAKE)
    assert [j.name for j in again.jobs] == ["c0.bvh", "c1.bvh", "c2.bvh"]
