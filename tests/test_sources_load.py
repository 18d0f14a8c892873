"""load_motion: format detection and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.sources.load import SourceOptions, detect_format, load_motion


def test_detects_formats(tmp_path):
    (tmp_path / "a.bvh").write_text("HIERARCHY\n")
    np.savez(tmp_path / "m.npz", vertices=np.zeros((2, 3, 3)), faces=np.array([[0, 1, 2]]))
    np.savez(tmp_path / "s.npz", poses=np.zeros((2, 165)), trans=np.zeros((2, 3)))
    assert detect_format(tmp_path / "a.bvh") == "bvh"
    assert detect_format(tmp_path / "m.npz") == "mesh"
    assert detect_format(tmp_path / "s.npz") == "smplx"
    assert detect_format(tmp_path) == "mesh"
    assert detect_format("demo") == "demo"


def test_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match="nothere.bvh"):
        detect_format(tmp_path / "nothere.bvh")
    (tmp_path / "x.fbx").write_text("")
    with pytest.raises(InputError, match=r"x\.fbx.*\.fbx"):
        detect_format(tmp_path / "x.fbx")
    (tmp_path / "bad.npz").write_text("not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        detect_format(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="--format"):
        SourceOptions(format="fbx")


def test_smplx_without_model_says_what_is_needed(tmp_path):
    np.savez(tmp_path / "s.npz", poses=np.zeros((2, 165)), trans=np.zeros((2, 3)))
    with pytest.raises(InputError, match=r"s\.npz.*--smplx-model.*SMPLX_NEUTRAL"):
        load_motion(tmp_path / "s.npz")


def test_mesh_sequence_loads(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    np.savez(tmp_path / "m.npz", vertices=np.stack([v, v + 0.1]), faces=faces, fps=25.0)
    motion = load_motion(tmp_path / "m.npz")
    assert motion.n_frames == 2 and motion.fps == 25.0 and motion.segments is None
