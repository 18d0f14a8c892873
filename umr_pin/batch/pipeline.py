"""The one call a batch makes per clip: :func:`retarget_clip`.

Every per-clip function a batch can run (this one, or a user's ``module:function`` given to
``umr-pin batch --pipeline``) has the signature::

    fn(input_path: Path, robot: str, out_path: Path, settings: dict, frames: FrameSelection,
       correspondence: Mapping[str, np.ndarray] | None) -> dict

It writes a :class:`umr_pin.io.result.RetargetResult` to ``out_path`` (the batch moves it to its final
place and stamps the hashes) and returns at least ``{"frames": T}``; further keys are kept for the log.
It raises for a clip that cannot be done; the batch records the error and goes on with the others.

Status: Stage II (the per-frame solve, ``umr_pin.retarget.retargeter.Retargeter``) is not in the
package yet.  :func:`retarget_clip` therefore reads and checks the source (so a corrupt or unreadable
file fails with its real :class:`~umr_pin.errors.InputError`), checks the frame selection against it,
and then raises ``NotImplementedError("Stage II not available yet")``.
"""

from __future__ import annotations

import logging
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from umr_pin.batch.jobs import FrameSelection
from umr_pin.errors import InputError

log = logging.getLogger(__name__)

#: Source suffixes :func:`load_source` reads.
SOURCE_SUFFIXES = (".bvh", ".npz")


def load_source(path: str | Path) -> tuple[Any, int, str]:
    """Read a source file with the project's readers: ``(source object, n_frames, format)``.

    ``.bvh``: :func:`umr_pin.sources.bvh.read_bvh` (format ``bvh``).  ``.npz`` with ``vertices`` and
    ``faces``: :func:`umr_pin.sources.mesh_sequence.mesh_sequence_surface_motion` (``mesh``); any other
    ``.npz``: an AMASS-style SMPL-X motion, :func:`umr_pin.sources.smplx.load_smplx_motion` (``smplx``).

    Raises:
        InputError: unknown suffix, unreadable or malformed file (the reader's message names it).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        from umr_pin.sources.bvh import read_bvh

        clip = read_bvh(path)
        return clip, clip.n_frames, "bvh"
    if suffix == ".npz":
        try:
            with zipfile.ZipFile(path) as zf:
                members = set(zf.namelist())
        except (zipfile.BadZipFile, OSError) as exc:
            raise InputError(f"{path}: not a readable .npz file ({exc})") from None
        if {"vertices.npy", "faces.npy"} <= members:
            from umr_pin.sources.mesh_sequence import mesh_sequence_surface_motion

            motion = mesh_sequence_surface_motion(path)
            return motion, motion.n_frames, "mesh"
        from umr_pin.sources.smplx import load_smplx_motion

        motion = load_smplx_motion(path)
        return motion, motion.n_frames, "smplx"
    raise InputError(f"{path}: unknown source suffix {path.suffix!r}; expected one of {', '.join(SOURCE_SUFFIXES)}")


def retarget_clip(input_path: str | Path, robot: str, out_path: str | Path, settings: dict[str, Any],
                  frames: FrameSelection, correspondence: Mapping[str, np.ndarray] | None) -> dict[str, Any]:
    """Retarget one source file onto ``robot`` and write the result to ``out_path`` (module docstring).

    Args:
        input_path: the source file (``.bvh`` or ``.npz``).
        robot: registry id or URDF/MJCF path.
        out_path: where to write the :class:`~umr_pin.io.result.RetargetResult` (``.npz``).
        settings: solver settings (the ``--config`` TOML as a dict).
        frames: source frames to retarget.
        correspondence: the shared Stage I arrays, or ``None``.

    Returns:
        ``{"frames": T, "source_format": ...}``.

    Raises:
        InputError: the source cannot be read; ConfigError: the frame selection leaves no frame.
        NotImplementedError: always after the checks, until Stage II lands.
    """
    _source, n_frames, fmt = load_source(input_path)  # the solve will take _source
    ids = frames.indices(n_frames, str(input_path))
    log.debug("%s: %s source, %d of %d frames selected", input_path, fmt, ids.size, n_frames)
    # The solve belongs to umr_pin.retarget.retargeter.Retargeter(robot, correspondence, config).run(motion),
    # which is not in the package yet.
    raise NotImplementedError("Stage II not available yet")
