"""Open any supported motion file as a :class:`SurfaceMotion` (the one entry point for the CLI and batch).

Formats (``format="auto"`` picks by suffix and content):

=========  =======================================================================================
``demo``   the built-in demo clip (``INPUT`` = ``demo``)
``bvh``    any BVH skeleton family, driving the Anny body (:mod:`umr_pin.sources.bvh_drive`)
``smplx``  AMASS-style SMPL-X ``.npz``; needs the user's model file (``smplx_model``)
``mesh``   mesh-sequence ``.npz`` (``vertices``, ``faces``) or a folder of OBJ/PLY files
=========  =======================================================================================
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

from umr_pin.errors import InputError
from umr_pin.sources.motion import SurfaceMotion

FORMATS = ("auto", "demo", "bvh", "smplx", "mesh")
DEMO = "demo"


@dataclass(frozen=True)
class SourceOptions:
    """How to read a source file.

    Attributes:
        format: one of :data:`FORMATS`.
        smplx_model: SMPL-X model file or folder (``SMPLX_NEUTRAL.npz``), needed for ``smplx``.
        unit: BVH metres per file unit (default: detected from the skeleton).
        up: up axis of the file ('y', 'z', ...; default: detected).
        gender: SMPL-X model gender to use from a folder.
        fps: frames per second of a mesh sequence without an ``fps`` key.
    """

    format: str = "auto"
    smplx_model: str | None = None
    unit: float | None = None
    up: str | None = None
    gender: str | None = None
    fps: float | None = None

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise InputError(f"--format {self.format!r} is not one of {', '.join(FORMATS)}")


def detect_format(path: str | Path) -> str:
    """The format of ``path`` from its suffix and (for ``.npz``) its keys."""
    if str(path) == DEMO:
        return "demo"
    p = Path(path)
    if p.is_dir():
        return "mesh"
    if not p.exists():
        raise InputError(f"motion file {p} does not exist")
    suffix = p.suffix.lower()
    if suffix == ".bvh":
        return "bvh"
    if suffix == ".npz":
        try:
            with zipfile.ZipFile(p) as zf:
                members = set(zf.namelist())
        except (zipfile.BadZipFile, OSError) as exc:
            raise InputError(f"{p}: not a readable .npz file ({exc})") from None
        return "mesh" if {"vertices.npy", "faces.npy"} <= members else "smplx"
    raise InputError(f"{p}: unknown motion format {p.suffix!r}; expected .bvh, .npz, a folder of meshes or 'demo'")


def load_motion(path: str | Path, options: SourceOptions = SourceOptions()) -> SurfaceMotion:
    """Open ``path`` (or ``"demo"``) as a :class:`SurfaceMotion`; raises InputError naming the file."""
    fmt = detect_format(path) if options.format == "auto" else options.format
    if fmt == "demo":
        from umr_pin.sources.demo import demo_motion

        return demo_motion()
    if fmt == "bvh":
        from umr_pin.sources.bvh_drive import bvh_surface_motion

        return bvh_surface_motion(path, unit=options.unit, up=options.up)
    if fmt == "smplx":
        if not options.smplx_model:
            raise InputError(f"{path}: an SMPL-X motion needs the SMPL-X model file: pass --smplx-model "
                             "PATH (SMPLX_NEUTRAL.npz or a folder with it; registration at https://smpl-x.is.tue.mpg.de)")
        from umr_pin.sources.smplx import smplx_surface_motion

        return smplx_surface_motion(path, options.smplx_model, up=options.up, gender=options.gender)
    from umr_pin.sources.mesh_sequence import mesh_sequence_surface_motion

    return mesh_sequence_surface_motion(path, up=options.up, fps=options.fps)
