"""Finding the clips of a batch and naming their outputs.

Discovery: every file of ``motion_folder`` whose name matches one of ``patterns`` (shell globs such as
``*.bvh``, matched against the file name), in that folder only or, with ``recursive``, in every
sub-folder; hidden files and folders (``.name``) are left out; sorted by relative path; the first
``limit`` are kept.

Output naming (the reference's): ``<output_root>/<relative path, "/" -> "__", suffix removed>_<robot>.npz``,
e.g. ``walks/01_01.bvh`` with robot ``g1`` -> ``walks__01_01_g1.npz``.
"""

from __future__ import annotations

import fnmatch
import os
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

from umr_pin.errors import ConfigError, InputError

#: Patterns used when none is given.
DEFAULT_PATTERNS: tuple[str, ...] = ("*.bvh", "*.npz")


def discover_clips(motion_folder: str | os.PathLike, patterns: Sequence[str] = DEFAULT_PATTERNS,
                   recursive: bool = False, limit: int | None = None) -> list[Path]:
    """Absolute paths of the source files of a batch, sorted by their path relative to ``motion_folder``.

    Raises:
        InputError: ``motion_folder`` is not a folder.
        ConfigError: no pattern, or ``limit`` < 1.
    """
    folder = Path(motion_folder)
    if not folder.is_dir():
        raise InputError(f"--motion-folder {folder} is not a folder; expected a folder of motion files")
    patterns = tuple(patterns)
    if not patterns:
        raise ConfigError("--pattern: expected at least one file-name glob such as '*.bvh'")
    if limit is not None and limit < 1:
        raise ConfigError(f"--limit is {limit}; expected a positive number of clips")
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".")) if recursive else []
        for name in filenames:
            if name.startswith(".") or not any(fnmatch.fnmatch(name, p) for p in patterns):
                continue
            found.append(Path(os.path.abspath(os.path.join(dirpath, name))))  # symlinked clips keep their place
    root = Path(os.path.abspath(folder))
    found.sort(key=lambda p: relative_name(p, root))
    return found[:limit] if limit is not None else found


def relative_name(path: str | os.PathLike, motion_folder: str | os.PathLike) -> str:
    """``path`` relative to ``motion_folder``, with ``/`` separators (the clip's name in the summary)."""
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(motion_folder))
    return PurePosixPath(Path(rel)).as_posix()


def robot_label(robot: str) -> str:
    """The robot's name in output file names: a registry id as is, a description path by its stem."""
    p = Path(str(robot))
    return p.stem if p.suffix.lower() in (".urdf", ".xml", ".toml") else str(robot)


def output_path_for(name: str, output_root: str | os.PathLike, robot: str) -> Path:
    """``<output_root>/<name with / -> __ and its suffix removed>_<robot>.npz`` (module docstring)."""
    stem = str(PurePosixPath(name).with_suffix("")).replace("/", "__")
    return Path(output_root) / f"{stem}_{robot_label(robot)}.npz"


def default_output_root(robot: str) -> Path:
    """``out/batch/<robot>`` (relative to the working folder)."""
    return Path("out") / "batch" / robot_label(robot)
