"""Discovery of batch clips and output naming (umr_pin.batch.discovery)."""

from __future__ import annotations

from pathlib import Path

import pytest

from umr_pin.batch.discovery import (
    default_output_root,
    discover_clips,
    output_path_for,
    relative_name,
    robot_label,
)
from umr_pin.errors import ConfigError, InputError


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    for rel in ("b.bvh", "a.npz", "notes.txt", ".hidden.bvh", "sub/c.bvh", "sub/deep/d.BVH", "sub/deep/e.bvh",
                ".git/x.bvh"):
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")
    return tmp_path


def names(paths, root):
    return [relative_name(p, root) for p in paths]


def test_default_patterns_top_folder_only_sorted(tree):
    assert names(discover_clips(tree), tree) == ["a.npz", "b.bvh"]


def test_recursive_skips_hidden_and_sorts_by_relative_path(tree):
    assert names(discover_clips(tree, recursive=True), tree) == ["a.npz", "b.bvh", "sub/c.bvh", "sub/deep/e.bvh"]


def test_patterns_are_repeatable_globs_on_the_file_name(tree):
    found = names(discover_clips(tree, patterns=["*.BVH", "c.*"], recursive=True), tree)
    assert found == ["sub/c.bvh", "sub/deep/d.BVH"]


def test_limit_keeps_the_first_clips(tree):
    assert names(discover_clips(tree, recursive=True, limit=3), tree) == ["a.npz", "b.bvh", "sub/c.bvh"]


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="--motion-folder"):
        discover_clips(tmp_path / "missing")
    with pytest.raises(ConfigError, match="--pattern"):
        discover_clips(tmp_path, patterns=[])
    with pytest.raises(ConfigError, match="--limit"):
        discover_clips(tmp_path, limit=0)


def test_output_naming_follows_the_reference(tmp_path):
    assert output_path_for("walks/deep/01_01.bvh", tmp_path, "g1") == tmp_path / "walks__deep__01_01_g1.npz"
    assert output_path_for("x.npz", tmp_path, "/robots/talos_full.urdf") == tmp_path / "x_talos_full.npz"
    assert robot_label("g1") == "g1"
    assert default_output_root("g1") == Path("out/batch/g1")


def test_symlinked_clip_is_found_under_its_link_name(tmp_path):
    real = tmp_path / "elsewhere"
    real.mkdir()
    (real / "walk.bvh").write_text("HIERARCHY\n")
    folder = tmp_path / "clips"
    folder.mkdir()
    (folder / "linked.bvh").symlink_to(real / "walk.bvh")
    clips = discover_clips(folder, ("*.bvh",))
    assert [relative_name(c, folder) for c in clips] == ["linked.bvh"]
