"""The Ray executor against a local Ray instance (skipped when ray is not installed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from batch_fakes import write_bvh_clip, write_tiny_urdf

from umr_pin.batch import RayExecutor, plan_batch, read_summary, run_batch
from umr_pin.correspondence.cache import save_correspondence
from umr_pin.io.result import RetargetResult

ray = pytest.importorskip("ray")
TESTS = str(Path(__file__).resolve().parent)


def test_ray_batch_on_a_local_instance(tmp_path):
    motions = tmp_path / "motions"
    for i in range(3):
        write_bvh_clip(motions / f"c{i}.bvh", n_frames=4 + i)
    (motions / "bad.bvh").write_text("not a bvh\n")
    corr = tmp_path / "corr.npz"
    save_correspondence(corr, {"marker": np.array([5.0])}, key="k-ray")
    out = tmp_path / "out"
    plan = plan_batch(motions, str(write_tiny_urdf(tmp_path / "tiny.urdf")), output_root=out, correspondence=corr,
                      pipeline="batch_fakes:fake_pipeline")
    executor = RayExecutor(num_cpus=2, runtime_env={"env_vars": {"PYTHONPATH": TESTS}})
    report = run_batch(plan, executor, progress=False)
    assert not ray.is_initialized()  # the instance it started is shut down again
    assert report.exit_code == 1
    status = {o.name: o for o in report.outcomes}
    assert status["bad.bvh"].status == "failed" and status["bad.bvh"].error.startswith("InputError:")
    for i in range(3):
        o = status[f"c{i}.bvh"]
        assert o.status == "ok" and o.frames == 4 + i
        np.testing.assert_allclose(RetargetResult.load(o.output_path).qpos[:, 7], 5.0)  # from the object store
    summary = read_summary(out / "batch_summary.json")
    assert summary["executor"] == "ray" and summary["counts"] == {"ok": 3, "failed": 1, "skipped": 0, "pending": 0}
    # the same results are up to date for any executor: a local dry run skips them
    again = run_batch(plan, executor, dry_run=True)
    assert [o.status for o in again.outcomes] == ["pending", "skipped", "skipped", "skipped"]
