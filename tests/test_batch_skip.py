"""Skip-by-hash and result stamping (umr_pin.batch.skip)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from umr_pin.batch.jobs import ClipJob
from umr_pin.batch.skip import (
    INPUT_HASH_EXTRA,
    SETTINGS_HASH_EXTRA,
    stamp_and_publish,
    stored_hashes,
    up_to_date,
)
from umr_pin.errors import InputError
from umr_pin.io.result import FLAG_FALLBACK, FLAG_TRUST_REGION, RetargetResult


def _result(T: int = 3) -> RetargetResult:
    q = np.zeros((T, 9))
    q[:, 6] = 1.0
    q[:, 7] = np.arange(T)
    flags = np.zeros(T, dtype=np.int64)
    flags[1:] = FLAG_TRUST_REGION  # T - 1 frames limited by the trust region, the last one a fallback too
    flags[-1] |= FLAG_FALLBACK
    return RetargetResult(qpos=q, joint_names=("a", "b"), fps=30.0, robot_id="tiny", extras={"keep": np.arange(2)},
                          frame_flags=flags)


def _flags(T: int) -> dict[str, int]:
    return {"fallback": 1, "trust_region": T - 1, "relaxed": 0}


@pytest.fixture
def job(tmp_path):
    return ClipJob(name="c.bvh", input_path=str(tmp_path / "c.bvh"), output_path=str(tmp_path / "out" / "c_tiny.npz"),
                   robot="tiny", settings_hash="s" * 64, input_hash="i" * 64)


def test_stamp_and_publish_adds_hashes_keeps_the_result_and_removes_staging(tmp_path, job):
    staging = tmp_path / "out" / ".c_tiny.npz.staging.npz"
    staging.parent.mkdir()
    _result().save(staging)
    stamp_and_publish(staging, job)
    assert not staging.exists()
    back = RetargetResult.load(job.output_path)
    np.testing.assert_array_equal(back.qpos, _result().qpos)
    np.testing.assert_array_equal(back.extras["keep"], [0, 1])
    assert str(back.extras[INPUT_HASH_EXTRA]) == job.input_hash
    assert str(back.extras[SETTINGS_HASH_EXTRA]) == job.settings_hash
    assert stored_hashes(job.output_path) == (job.input_hash, job.settings_hash, 3, _flags(3))


def test_up_to_date_only_when_both_hashes_match(tmp_path, job):
    assert up_to_date(job) is None  # no output yet
    staging = tmp_path / "staging.npz"
    _result(T=4).save(staging)
    stamp_and_publish(staging, job)
    assert up_to_date(job) == (job.input_hash, job.settings_hash, 4, _flags(4))
    assert up_to_date(job).frames == 4
    assert up_to_date(dataclasses.replace(job, settings_hash="t" * 64)) is None
    assert up_to_date(dataclasses.replace(job, input_hash="j" * 64)) is None


def test_unstamped_or_corrupt_results_are_not_up_to_date(tmp_path, job):
    _result().save(job.output_path)  # written by `umr-pin retarget`, not by a batch: no batch hashes
    assert up_to_date(job) is None
    with open(job.output_path, "wb") as fh:
        fh.write(b"PK\x03\x04 truncated")
    assert up_to_date(job) is None


def test_stamp_rejects_a_staging_file_that_is_not_a_result(tmp_path, job):
    bad = tmp_path / "bad.npz"
    np.savez(bad, qpos=np.zeros((2, 9)))
    with pytest.raises(InputError, match="missing"):
        stamp_and_publish(bad, job)
