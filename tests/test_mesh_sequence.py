"""Mesh-sequence source: npz (mapped and streamed) and OBJ/PLY folder round trips, errors."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from umr_pin.conventions import yup_to_zup
from umr_pin.errors import InputError
from umr_pin.sources.mesh_sequence import DEFAULT_FPS, mesh_sequence_surface_motion
from umr_pin.sources.segments import INDEX, SEGMENTS


def _sequence(rng, n_frames=6):
    base = trimesh.creation.icosphere(subdivisions=1)
    verts = base.vertices[None] + rng.normal(0, 0.01, (n_frames, len(base.vertices), 3))
    verts[..., 2] += 1.0 + np.arange(n_frames)[:, None] * 0.1
    return verts, np.asarray(base.faces)


@pytest.mark.parametrize("compressed", [False, True])
def test_npz_round_trip(tmp_path, rng, compressed):
    verts, faces = _sequence(rng)
    names = np.array([SEGMENTS[i % len(SEGMENTS)] for i in range(verts.shape[1])])
    save = np.savez_compressed if compressed else np.savez
    save(tmp_path / "seq.npz", vertices=verts.astype(np.float32), faces=faces, segments=names, fps=np.array(50.0))
    sm = mesh_sequence_surface_motion(tmp_path / "seq.npz")
    assert sm.provenance["memory_mapped"] is (not compressed)
    assert (sm.n_frames, sm.fps) == (6, 50.0)
    ids = np.array([4, 0, 5, 1, 2])  # backward jumps restart the compressed stream
    np.testing.assert_allclose(sm.vertices(ids), verts[ids].astype(np.float32), atol=0)
    np.testing.assert_array_equal(sm.faces, faces)
    np.testing.assert_array_equal(sm.segments, [INDEX[n] for n in names])
    frame0 = verts[0].astype(np.float32).astype(float)
    np.testing.assert_allclose(sm.template, frame0 - [0, 0, frame0[:, 2].min()], atol=1e-12)
    assert abs(sm.template[:, 2].min()) < 1e-12


def test_template_key_int_segments_and_y_up(tmp_path, rng):
    verts, faces = _sequence(rng, 3)
    template = verts[1] * 1.5
    labels = rng.integers(0, len(SEGMENTS), verts.shape[1])
    np.savez(tmp_path / "y.npz", vertices=verts, faces=faces, template=template, segments=labels,
             up=np.array("y"))
    sm = mesh_sequence_surface_motion(tmp_path / "y.npz")
    M = yup_to_zup()
    np.testing.assert_allclose(sm.vertices([2, 0]), verts[[2, 0]] @ M.T, atol=1e-12)
    expected = template @ M.T
    np.testing.assert_allclose(sm.template, expected - [0, 0, expected[:, 2].min()], atol=1e-12)
    np.testing.assert_array_equal(sm.segments, labels)
    override = mesh_sequence_surface_motion(tmp_path / "y.npz", up="z", fps=24)
    np.testing.assert_allclose(override.vertices([2]), verts[[2]], atol=1e-12)
    assert override.fps == 24 and sm.provenance["up"] == "y"


def test_obj_folder_in_natural_order(tmp_path, rng, caplog):
    verts, faces = _sequence(rng, 11)
    for i, v in enumerate(verts):
        suffix = "ply" if i == 3 else "obj"
        trimesh.Trimesh(v, faces, process=False).export(tmp_path / f"frame_{i}.{suffix}")
    (tmp_path / "notes.txt").write_text("ignored")
    with caplog.at_level(logging.WARNING):
        sm = mesh_sequence_surface_motion(tmp_path)
    assert sm.segments is None and sm.n_frames == 11 and sm.fps == DEFAULT_FPS
    assert "assuming 30 fps" in caplog.text
    ids = np.array([10, 2, 3, 9])  # frame_10 sorts after frame_9, not after frame_1
    np.testing.assert_allclose(sm.vertices(ids), verts[ids], atol=1e-6)  # OBJ stores ~1e-8 digits
    np.testing.assert_array_equal(sm.faces, faces)


def test_topology_change_names_the_file(tmp_path, rng):
    verts, faces = _sequence(rng, 3)
    for i, v in enumerate(verts):
        f = faces[::-1] if i == 2 else faces
        trimesh.Trimesh(v, f, process=False).export(tmp_path / f"f{i:02d}.obj")
    sm = mesh_sequence_surface_motion(tmp_path)
    sm.vertices([0, 1])
    with pytest.raises(InputError, match=r"f02\.obj .*different topology"):
        sm.vertices([2])
    fewer = trimesh.creation.box()
    fewer.export(tmp_path / "f01.obj")
    with pytest.raises(InputError, match=r"f01\.obj has 8 vertices"):
        mesh_sequence_surface_motion(tmp_path).vertices([1])


def test_missing_keys_and_bad_input_are_named(tmp_path, rng):
    verts, faces = _sequence(rng, 2)
    np.savez(tmp_path / "nofaces.npz", vertices=verts)
    with pytest.raises(InputError, match=r"nofaces\.npz has no key 'faces'"):
        mesh_sequence_surface_motion(tmp_path / "nofaces.npz")
    np.savez(tmp_path / "flat.npz", vertices=verts[0], faces=faces)
    with pytest.raises(InputError, match=r"'vertices' must be \(T, V, 3\)"):
        mesh_sequence_surface_motion(tmp_path / "flat.npz")
    np.savez(tmp_path / "seg.npz", vertices=verts, faces=faces, segments=np.array(["torso"] * 41 + ["tail"]))
    with pytest.raises(InputError, match="unknown names \\['tail'\\]"):
        mesh_sequence_surface_motion(tmp_path / "seg.npz")
    bad = verts.copy()
    bad[1, 5, 0] = np.nan
    np.savez(tmp_path / "nan.npz", vertices=bad, faces=faces)
    sm = mesh_sequence_surface_motion(tmp_path / "nan.npz")
    with pytest.raises(InputError, match="frame 1 holds NaN"):
        sm.vertices([0, 1])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no .obj or .ply"):
        mesh_sequence_surface_motion(tmp_path / "empty")
    with pytest.raises(InputError, match="does not exist"):
        mesh_sequence_surface_motion(tmp_path / "missing.npz")
