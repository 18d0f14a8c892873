"""Tests of umr_pin.io.result: the result file round trip and its validation at load."""

from __future__ import annotations

import json

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.io.result import (FLAG_FALLBACK, FLAG_RELAXED, FLAG_TRUST_REGION, FORMAT_VERSION, RetargetResult,
                               flag_counts, flags_line)

NAMES = ("hip", "knee", "ankle", "shoulder")


def _result(rng, T: int = 12) -> RetargetResult:
    q = np.zeros((T, 7 + len(NAMES)))
    q[:, :3] = rng.normal(size=(T, 3))
    quat = rng.normal(size=(T, 4))
    q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    q[:, 7:] = rng.uniform(-2, 2, size=(T, len(NAMES)))
    return RetargetResult(
        qpos=q, joint_names=NAMES, fps=120.0, robot_id="toy", frame_ids=np.arange(T) * 3 + 5,
        robot_description="robots/toy.urdf", robot_hash="abc123", source_path="clips/walk.bvh",
        source_format="bvh", source_hash="f00d", correspondence_hash="c0ffee", scale=0.71,
        settings_json=json.dumps({"iters": 3, "trust_region": 0.15}), frame_cost=rng.uniform(size=T),
        frame_flags=rng.integers(0, 8, size=T), extras={"contact": rng.uniform(size=(T, 2)) > 0.5,
                                                        "label": np.array("demo")})


def _resave_without(src, dst, drop=(), **replace):
    with np.load(src, allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files if k not in drop}
    arrays.update(replace)
    np.savez(dst, **arrays)


def test_round_trip_keeps_every_array_and_field(tmp_path, rng):
    r = _result(rng)
    path = r.save(tmp_path / "out" / "r.npz")
    back = RetargetResult.load(path)
    for name in ("qpos", "frame_ids", "frame_cost", "frame_flags"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
        assert getattr(back, name).dtype == getattr(r, name).dtype
    for name in ("joint_names", "fps", "robot_id", "robot_description", "robot_hash", "source_path",
                 "source_format", "source_hash", "correspondence_hash", "scale", "settings_json", "format",
                 "format_version", "root_quat_order"):
        assert getattr(back, name) == getattr(r, name), name
    assert set(back.extras) == {"contact", "label"}
    np.testing.assert_array_equal(back.extras["contact"], r.extras["contact"])
    assert str(back.extras["label"]) == "demo"
    assert back.settings == {"iters": 3, "trust_region": 0.15}
    # no temporary files left behind by the atomic write
    assert sorted(p.name for p in path.parent.iterdir()) == ["r.npz"]


def test_file_has_the_architecture_keys_and_no_pickles(tmp_path, rng):
    path = _result(rng).save(tmp_path / "r.npz")
    with np.load(path, allow_pickle=False) as d:
        arrays = {k: d[k] for k in d.files}  # would raise on an object array
    assert str(arrays["format"]) == "umr-pin/result"
    assert int(arrays["format_version"]) == 1
    assert str(arrays["root_quat_order"]) == "xyzw"
    assert arrays["qpos"].dtype == np.float64 and arrays["qpos"].shape == (12, 11)
    assert arrays["joint_names"].dtype.kind == "U"
    for key in ("fps", "frame_ids", "robot_id", "robot_description", "robot_hash", "source_path",
                "source_format", "source_hash", "correspondence_hash", "scale", "settings_json",
                "frame_cost", "frame_flags"):
        assert key in arrays, key


def test_defaults_fill_frame_ids_cost_and_flags(rng):
    q = _result(rng).qpos
    r = RetargetResult(qpos=q, joint_names=NAMES, fps=30, robot_id="toy")
    np.testing.assert_array_equal(r.frame_ids, np.arange(len(q)))
    assert r.frame_cost.shape == (len(q),) and not r.frame_cost.any()
    assert r.frame_flags.dtype == np.int64
    with pytest.raises(ValueError):
        r.qpos[0, 0] = 1.0  # frozen: arrays are read-only


@pytest.mark.parametrize("drop", ["fps", "qpos", "joint_names", "frame_flags", "format_version"])
def test_missing_key_is_named(tmp_path, rng, drop):
    src = _result(rng).save(tmp_path / "r.npz")
    bad = tmp_path / "bad.npz"
    _resave_without(src, bad, drop=(drop,))
    with pytest.raises(InputError, match=rf"bad\.npz.*'{drop}'"):
        RetargetResult.load(bad)


def test_wrong_format_and_newer_version_are_refused(tmp_path, rng):
    src = _result(rng).save(tmp_path / "r.npz")
    _resave_without(src, tmp_path / "fmt.npz", format=np.array("someone-else/result"))
    with pytest.raises(InputError, match=r"fmt\.npz.*'format'"):
        RetargetResult.load(tmp_path / "fmt.npz")
    _resave_without(src, tmp_path / "ver.npz", format_version=np.array(FORMAT_VERSION + 1))
    with pytest.raises(InputError, match=r"ver\.npz.*'format_version'.*newer"):
        RetargetResult.load(tmp_path / "ver.npz")


@pytest.mark.parametrize("key,value", [
    ("frame_cost", np.zeros(5)),
    ("frame_ids", np.arange(13)),
    ("joint_names", np.array(["a", "b"])),
    ("qpos", np.zeros((12, 5))),
])
def test_shape_mismatch_is_named(tmp_path, rng, key, value):
    src = _result(rng).save(tmp_path / "r.npz")
    _resave_without(src, tmp_path / "shape.npz", **{key: value})
    with pytest.raises(InputError, match=rf"shape\.npz.*'{key}'"):
        RetargetResult.load(tmp_path / "shape.npz")


def test_not_an_npz_is_an_input_error(tmp_path):
    p = tmp_path / "r.npz"
    p.write_text("hello")
    with pytest.raises(InputError, match=r"r\.npz"):
        RetargetResult.load(p)
    with pytest.raises(InputError, match="not found"):
        RetargetResult.load(tmp_path / "missing.npz")


def test_constructor_validates_shapes(rng):
    q = _result(rng).qpos
    with pytest.raises(InputError, match="joint_names"):
        RetargetResult(qpos=q, joint_names=NAMES[:-1], fps=30, robot_id="toy")
    with pytest.raises(InputError, match="frame_flags"):
        RetargetResult(qpos=q, joint_names=NAMES, fps=30, robot_id="toy", frame_flags=np.zeros(3, int))
    with pytest.raises(InputError, match="fps"):
        RetargetResult(qpos=q, joint_names=NAMES, fps=0, robot_id="toy")
    with pytest.raises(InputError, match="settings_json"):
        RetargetResult(qpos=q, joint_names=NAMES, fps=30, robot_id="toy", settings_json="{not json")


def test_flag_counts_count_frames_per_bit_and_the_line_names_them():
    flags = np.array([0, FLAG_TRUST_REGION, FLAG_TRUST_REGION, FLAG_FALLBACK | FLAG_RELAXED | FLAG_TRUST_REGION, 0])
    assert flag_counts(flags) == {"fallback": 1, "trust_region": 3, "relaxed": 1}
    assert flags_line(flags) == ("3 frames flagged (QP fallback or held frame 1, trust region limited a step 3, "
                                 "rows relaxed 1)")
    assert flags_line(np.array([0, FLAG_TRUST_REGION])) == "1 frame flagged (trust region limited a step 1)"
    assert flags_line(np.zeros(4, dtype=np.int64)) == "no frame flagged"


def test_the_solver_sets_the_flag_bits_the_result_file_defines():
    from umr_pin.retarget import qp

    assert (qp.FLAG_FALLBACK, qp.FLAG_TRUST_REGION, qp.FLAG_RELAXED) == (FLAG_FALLBACK, FLAG_TRUST_REGION,
                                                                          FLAG_RELAXED) == (1, 2, 4)
