"""Frame selection and the hashes of a batch job (umr_pin.batch.jobs)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from umr_pin.batch.jobs import (
    BatchContext,
    FrameSelection,
    canonical_json,
    correspondence_key,
    file_sha256,
    settings_hash,
)
from umr_pin.correspondence.cache import save_correspondence
from umr_pin.errors import ConfigError


def test_frame_selection_indices():
    np.testing.assert_array_equal(FrameSelection().indices(4), [0, 1, 2, 3])
    np.testing.assert_array_equal(FrameSelection(start=1, end=8, stride=3).indices(100), [1, 4, 7])
    np.testing.assert_array_equal(FrameSelection(start=2, end=50, stride=2).indices(7), [2, 4, 6])
    with pytest.raises(ConfigError, match="leaves no frame"):
        FrameSelection(start=10).indices(5, "clip.bvh")


@pytest.mark.parametrize("kwargs, option", [({"start": -1}, "--start"), ({"stride": 0}, "--stride"),
                                            ({"start": 5, "end": 5}, "--end")])
def test_frame_selection_rejects_bad_values(kwargs, option):
    with pytest.raises(ConfigError, match=option):
        FrameSelection(**kwargs)


def test_file_sha256_is_the_hash_of_the_bytes(tmp_path):
    data = bytes(range(256)) * 5000  # more than one read chunk
    p = tmp_path / "clip.bvh"
    p.write_bytes(data)
    assert file_sha256(p) == hashlib.sha256(data).hexdigest()


def test_settings_hash_changes_with_every_input_and_not_with_key_order():
    ctx = BatchContext(robot="g1", robot_hash="r", correspondence_key="c")
    base = settings_hash({"a": 1, "b": {"x": 2.0}}, FrameSelection(), ctx)
    assert settings_hash({"b": {"x": 2.0}, "a": 1}, FrameSelection(), ctx) == base
    variants = [
        settings_hash({"a": 1, "b": {"x": 2.5}}, FrameSelection(), ctx),
        settings_hash({"a": 1, "b": {"x": 2.0}}, FrameSelection(stride=2), ctx),
        settings_hash({"a": 1, "b": {"x": 2.0}}, FrameSelection(), BatchContext("g1", "r2", correspondence_key="c")),
        settings_hash({"a": 1, "b": {"x": 2.0}}, FrameSelection(), BatchContext("g1", "r", correspondence_key="d")),
        settings_hash({"a": 1, "b": {"x": 2.0}}, FrameSelection(), BatchContext("g1", "r", None, "c", "m:f")),
    ]
    assert len({base, *variants}) == 6


def test_canonical_json_rejects_non_json_settings():
    assert canonical_json({"b": 1, "a": [1, "x"]}) == '{"a":[1,"x"],"b":1}'
    with pytest.raises(ConfigError):
        canonical_json({"when": object()})


def test_correspondence_key_reads_the_stored_cache_key(tmp_path):
    p = tmp_path / "corr.npz"
    save_correspondence(p, {"marker": np.array([1.0])}, key="abc123")
    assert correspondence_key(p) == "abc123"
    raw = tmp_path / "raw.npz"
    np.savez(raw, marker=np.array([2.0]))
    assert correspondence_key(raw) == file_sha256(raw)
    assert correspondence_key(None) == ""
