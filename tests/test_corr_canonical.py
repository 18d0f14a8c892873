"""Tests of umr_pin.correspondence.canonical: normalisation round trip, height, pelvis, order."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.correspondence.canonical import (
    CanonicalFrame,
    body_height,
    pelvis_center_from_segments,
    template_order,
)
from umr_pin.errors import InputError
from umr_pin.sources.segments import INDEX


def test_round_trip_and_scale(rng):
    verts = rng.uniform([-0.2, -0.8, 0.0], [0.2, 0.8, 1.6], size=(500, 3))
    R = Rotation.from_euler("z", 0.3).as_matrix()
    frame = CanonicalFrame.from_mesh(verts, center=[0.1, 0.0, 0.9], rotation=R)
    assert frame.scale == pytest.approx(np.ptp((verts @ R.T)[:, 2]))
    p = rng.normal(size=(20, 3))
    np.testing.assert_allclose(frame.from_canonical(frame.to_canonical(p)), p, atol=1e-12)
    c = frame.to_canonical(verts)
    assert np.ptp(c[:, 2]) == pytest.approx(1.0)
    np.testing.assert_allclose(frame.to_canonical(np.array([0.1, 0.0, 0.9])), 0.0, atol=1e-15)
    n = frame.rotate_normals(np.array([[1.0, 0, 0]]))
    np.testing.assert_allclose(n, (R @ [1.0, 0, 0])[None])


def test_lying_body_is_rejected(rng):
    lying = rng.uniform([-1.0, -0.3, 0.0], [1.0, 0.3, 0.3], size=(200, 3))
    with pytest.raises(InputError, match="z up"):
        body_height(lying)
    with pytest.raises(InputError):
        CanonicalFrame(center=np.zeros(3), scale=-1.0)


def test_pelvis_center_is_mean_of_hips():
    template = np.array([[0, 0, 1.0], [0, 0, 0.9], [0, 0.1, 0.95], [0, 0, 1.6]])
    labels = np.array([INDEX["hips"], INDEX["hips"], INDEX["hips"], INDEX["head"]])
    np.testing.assert_allclose(pelvis_center_from_segments(template, labels), [0, 0.1 / 3, 0.95])
    with pytest.raises(InputError, match="hips"):
        pelvis_center_from_segments(template, np.full(4, INDEX["head"]))


def test_template_order_sorts_up_then_forward_then_left(rng):
    p = rng.integers(0, 3, size=(200, 3)).astype(float)
    q = p[template_order(p)]
    keys = [tuple(r) for r in q[:, [2, 0, 1]]]
    assert keys == sorted(keys)


def test_proportional_warp_maps_floor_pelvis_and_top():
    from umr_pin.correspondence.canonical import proportional_warp

    human, robot = (-0.51, 0.49), (-0.60, 0.40)
    pts = np.array([[0.1, 0.2, -0.51], [0.0, 0.0, 0.0], [0.3, -0.1, 0.49], [0.0, 0.0, -0.255]])
    out = proportional_warp(pts, human, robot)
    np.testing.assert_allclose(out[:, 2], [-0.60, 0.0, 0.40, -0.30])
    np.testing.assert_array_equal(out[:, :2], pts[:, :2])
    # the inverse warp brings them back
    np.testing.assert_allclose(proportional_warp(out, robot, human), pts)
    with pytest.raises(InputError):
        proportional_warp(pts, (0.1, 0.5), robot)
