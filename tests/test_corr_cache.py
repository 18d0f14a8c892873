"""Tests of umr_pin.correspondence.cache: the key covers every input; stale files are not used."""

import numpy as np
import pytest

from umr_pin.correspondence.cache import (
    cache_key,
    load_correspondence,
    save_correspondence,
)
from umr_pin.correspondence.train import TrainSettings
from umr_pin.errors import InputError


def _inputs():
    return {"template_vertices": np.arange(12, dtype=np.float64).reshape(4, 3),
            "template_faces": np.array([[0, 1, 2], [0, 2, 3]]), "robot_hash": "abc123",
            "tpose": {"left_shoulder_roll": 1.2, "right_shoulder_roll": -1.2}, "num_points": 4096,
            "sampling": {"oversample": 8, "seed_human": 1000, "seed_robot": 9000},
            "train_settings": TrainSettings()}


def test_key_changes_with_every_input():
    base = cache_key(**_inputs())
    assert base == cache_key(**_inputs())  # deterministic
    changes = {
        "template_vertices": np.arange(12, dtype=np.float64).reshape(4, 3) + 1e-12,
        "template_faces": np.array([[0, 2, 1], [0, 2, 3]]),
        "robot_hash": "abc124",
        "tpose": {"left_shoulder_roll": 1.2, "right_shoulder_roll": -1.1},
        "num_points": 2048,
        "sampling": {"oversample": 8, "seed_human": 1000, "seed_robot": 9001},
        "train_settings": TrainSettings(steps=499),
    }
    keys = {base}
    for name, value in changes.items():
        k = cache_key(**{**_inputs(), name: value})
        assert k not in keys, name
        keys.add(k)
    assert cache_key(**{**_inputs(), "extra": None}) != base
    assert cache_key(a=np.zeros(3, np.float32)) != cache_key(a=np.zeros(3, np.float64))
    assert cache_key(a=1) != cache_key(a=1.0) and cache_key(a=[1, 2]) != cache_key(a=[[1, 2]])
    with pytest.raises(InputError):
        cache_key(a=object())


def test_round_trip_and_stale_file(tmp_path):
    path = tmp_path / "corr.npz"
    key = cache_key(**_inputs())
    data = {"robot_points": np.random.default_rng(0).normal(size=(10, 3)), "link_ids": np.arange(10)}
    assert load_correspondence(path, key) is None  # missing
    save_correspondence(path, data, key)
    back = load_correspondence(path, key)
    assert set(back) == set(data)
    np.testing.assert_array_equal(back["robot_points"], data["robot_points"])
    other = cache_key(**{**_inputs(), "num_points": 1024})
    assert load_correspondence(path, other) is None
    with pytest.raises(InputError, match="other inputs"):
        load_correspondence(path, other, strict=True)
    path.write_bytes(b"not an npz")
    assert load_correspondence(path, key) is None
    assert not list(tmp_path.glob(".corr.npz.*"))  # no temporary files left behind
