"""Tests of umr_pin.correspondence.quality: known answers for Chamfer, coverage and segment shares."""

import numpy as np
import pytest

from umr_pin.correspondence.quality import (
    coverage,
    normalized_chamfer,
    segment_link_share,
    segment_link_table,
)
from umr_pin.sources.segments import INDEX


def test_chamfer_and_coverage_known_answers(rng):
    a = rng.normal(size=(100, 3))
    assert normalized_chamfer(a, a, 1.7) == 0.0
    shift = np.array([0.0, 0.0, 0.034])
    assert normalized_chamfer(a, a + shift, 1.7) <= 0.034 / 1.7 + 1e-12
    grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0), [0.0]), -1).reshape(-1, 3)
    assert normalized_chamfer(grid, grid + [0, 0, 0.5], 2.0) == pytest.approx(0.25)
    left_half = grid[grid[:, 0] < 5]
    assert coverage(grid, left_half, height=10.0, threshold=0.03) == pytest.approx(0.5)
    assert coverage(grid, left_half, height=10.0, threshold=0.11) == pytest.approx(0.6)


def test_segment_link_share_and_table():
    labels = np.array([INDEX["leftHand"]] * 4 + [INDEX["head"]] * 2)
    links = np.array([7, 7, 8, 3, 1, 1])
    share = segment_link_share(labels, links, {"leftHand": {7, 8}, INDEX["head"]: [1], "rightFoot": [9]})
    assert share["leftHand"] == pytest.approx(0.75)
    assert share["head"] == 1.0
    assert np.isnan(share["rightFoot"])
    table = segment_link_table(labels, links, 10)
    assert table.sum() == 6 and table[INDEX["leftHand"], 7] == 2
    with pytest.raises(ValueError):
        segment_link_share(labels, links, {"leftPaw": [1]})
