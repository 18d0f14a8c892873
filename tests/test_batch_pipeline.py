"""The per-clip entry point (umr_pin.batch.pipeline): real source readers, frame checks, no Stage II yet."""

from __future__ import annotations

import numpy as np
import pytest
from batch_fakes import write_bvh_clip

from umr_pin.batch.jobs import FrameSelection
from umr_pin.batch.pipeline import load_source, retarget_clip
from umr_pin.errors import ConfigError, InputError


def test_load_source_bvh(tmp_path):
    clip, n, fmt = load_source(write_bvh_clip(tmp_path / "a.bvh", n_frames=7))
    assert (n, fmt) == (7, "bvh") and clip.names == ("Hips", "Chest", "Chest_end")


def test_load_source_mesh_npz(tmp_path):
    verts = np.zeros((3, 4, 3))
    verts[:, 1, 0] = verts[:, 2, 1] = verts[:, 3, 2] = 1.0
    np.savez(tmp_path / "m.npz", vertices=verts, faces=np.array([[0, 1, 2], [0, 2, 3]]))
    motion, n, fmt = load_source(tmp_path / "m.npz")
    assert (n, fmt) == (3, "mesh") and motion.n_vertices == 4


@pytest.mark.parametrize("name, content", [("bad.bvh", b"garbage"), ("bad.npz", b"not a zip"),
                                           ("keys.npz", None), ("clip.fbx", b"x")])
def test_load_source_rejects_bad_files(tmp_path, name, content):
    p = tmp_path / name
    if content is None:
        np.savez(p, something=np.zeros(3))  # an npz that is neither a mesh sequence nor SMPL-X
    else:
        p.write_bytes(content)
    with pytest.raises(InputError):
        load_source(p)


def test_retarget_clip_checks_source_and_frames_then_stops_before_stage_two(tmp_path):
    src = write_bvh_clip(tmp_path / "a.bvh", n_frames=4)
    with pytest.raises(ConfigError, match="leaves no frame"):
        retarget_clip(src, "g1", tmp_path / "o.npz", {}, FrameSelection(start=10), None)
    with pytest.raises(NotImplementedError, match="Stage II not available yet"):
        retarget_clip(src, "g1", tmp_path / "o.npz", {}, FrameSelection(), None)
    assert not (tmp_path / "o.npz").exists()


def test_retarget_clip_reads_a_real_cmu_clip(shared_data):
    src = min((shared_data / "bvh").glob("*.bvh"))
    with pytest.raises(NotImplementedError):
        retarget_clip(src, "g1", src.with_suffix(".never.npz"), {}, FrameSelection(stride=4), None)
