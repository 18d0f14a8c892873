"""Retarget one motion file onto a robot and write the self-describing result file.

INPUT is a BVH file (any skeleton family; it drives the free Anny body), an AMASS-style SMPL-X
``.npz`` (with ``--smplx-model``), a mesh-sequence ``.npz`` or folder of OBJ/PLY frames, or ``demo``
(the built-in clip).  The Stage I correspondence of the source template on the robot is built on
first use (a progress bar; about a minute on 2 cores) and cached for every later clip.

Examples::

    umr-pin retarget demo --robot g1
    umr-pin retarget walk.bvh --robot talos --mode bidirectional --stride 4 --out walk_talos.npz
    umr-pin retarget clip.npz --robot path/to/robot.urdf --smplx-model ~/models/SMPLX_NEUTRAL.npz
    umr-pin retarget climb.bvh --robot g1 --scene stairs.obj --object box.obj --object-poses box.csv

Scenes (``--scene``, ``--object`` with ``--object-poses``) are in the source's world frame and size
(:func:`umr_pin.scene.io.load_scene`); Stage II scales them with the motion and keeps the robot out
of them while it keeps the source's contacts with them.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

NAME = "retarget"
HELP = "retarget one motion file (BVH, SMPL-X, mesh sequence, or 'demo') onto a robot"

log = logging.getLogger(__name__)


def add_source_arguments(p: argparse.ArgumentParser) -> None:
    """Options that say how to read a source (shared with ``demo`` and ``batch``)."""
    from umr_pin.sources.load import FORMATS

    p.add_argument("--format", default="auto", choices=FORMATS,
                   help="source format (default: from the suffix and content)")
    p.add_argument("--smplx-model", default=None, metavar="PATH",
                   help="SMPL-X model file or folder (SMPLX_NEUTRAL.npz|pkl) for SMPL-X inputs")
    p.add_argument("--unit", type=float, default=None, metavar="M",
                   help="BVH metres per file unit (default: detected from the skeleton)")
    p.add_argument("--up", default=None, metavar="AXIS", help="up axis of the file: y, z, -y ... (default: detected)")


def add_solve_arguments(p: argparse.ArgumentParser) -> None:
    """Frame selection and solver options (shared with ``demo`` and ``batch``)."""
    p.add_argument("--start", type=int, default=0, metavar="F", help="first source frame (default 0)")
    p.add_argument("--end", type=int, default=None, metavar="F", help="stop before this source frame (default: last)")
    p.add_argument("--stride", type=int, default=1, metavar="K", help="every K-th source frame (default 1)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="resample the result to F frames per second (default: source fps / stride); the "
                        "clip is still solved at source fps / stride: for a 120 fps BVH, --stride 4 solves a "
                        "quarter of the frames, --fps 30 all of them")
    p.add_argument("--mode", default=None, choices=("sequential", "bidirectional"),
                   help="warm-start mode (default: the config's, else sequential); bidirectional runs its "
                        "backward pass in a second process when two CPUs are free (Linux)")
    p.add_argument("--config", default=None, metavar="FILE.toml",
                   help="solver settings; docs/settings.toml lists every key with its default (unknown keys "
                        "are errors)")
    p.add_argument("--force-correspondence", action="store_true",
                   help="rebuild the Stage I correspondence even when the cache matches")
    p.add_argument("--correspondence", default=None, metavar="FILE.npz",
                   help="use this correspondence file instead of the cache")
    p.add_argument("--quiet", action="store_true", help="no progress bars, only the output path")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", metavar="INPUT", help="motion file or folder, or 'demo'")
    p.add_argument("--robot", required=True, metavar="ID|PATH", help="registry id, or a URDF/MJCF file")
    p.add_argument("--out", default=None, metavar="FILE.npz",
                   help="result file (default: out/<input stem>_<robot>.npz)")
    add_source_arguments(p)
    add_solve_arguments(p)
    add_scene_arguments(p)


def add_scene_arguments(p: argparse.ArgumentParser) -> None:
    """Environment options: static meshes and moving objects with per-frame poses."""
    p.add_argument("--scene", action="append", default=[], metavar="MESH",
                   help="static scene mesh (OBJ/STL/PLY, world frame; repeatable)")
    p.add_argument("--object", action="append", default=[], metavar="MESH",
                   help="moving object mesh in its own frame (repeatable; pair each with --object-poses)")
    p.add_argument("--object-poses", action="append", default=[], metavar="FILE",
                   help="CSV/npz of px,py,pz,qx,qy,qz,qw per motion frame for the matching --object")
    p.add_argument("--scene-up", default="z", choices=("y", "z"), help="up axis of the scene meshes (default z)")


def scene_from_args(args: argparse.Namespace, n_frames: int):
    """The :class:`~umr_pin.scene.Scene` of ``--scene``/``--object``/``--object-poses`` (None when none given)."""
    from umr_pin.errors import ConfigError
    from umr_pin.scene.io import load_scene

    if len(args.object) != len(args.object_poses):
        raise ConfigError(f"--object given {len(args.object)} times but --object-poses {len(args.object_poses)} "
                          f"times; expected one pose file per object mesh")
    if not args.scene and not args.object:
        return None
    return load_scene(tuple(args.scene), tuple(zip(args.object, args.object_poses)), up=args.scene_up,
                      n_frames=n_frames)


def solver_settings(args: argparse.Namespace):
    """RetargetSettings from ``--config`` and ``--mode``."""
    import dataclasses

    from umr_pin.retarget.settings import RetargetSettings

    settings = RetargetSettings.from_toml(args.config) if args.config else RetargetSettings()
    if args.mode:
        settings = dataclasses.replace(settings, mode=args.mode)
    return settings


def source_options(args: argparse.Namespace):
    from umr_pin.sources.load import SourceOptions

    return SourceOptions(format=args.format, smplx_model=args.smplx_model, unit=args.unit, up=args.up)


def frame_selection(args: argparse.Namespace):
    from umr_pin.pipeline import FrameSelection

    return FrameSelection(start=args.start, end=args.end, stride=args.stride)


def default_out(input_path: str, robot) -> Path:
    stem = "demo" if input_path == "demo" else Path(input_path.rstrip("/")).stem
    return Path("out") / f"{stem}_{robot.id}.npz"


def run(args: argparse.Namespace) -> int:
    from umr_pin.io.result import flags_line
    from umr_pin.pipeline import correspondence_for, retarget_motion
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.load import load_motion

    settings = solver_settings(args)        # bad options fail before any work
    frames = frame_selection(args)
    motion = load_motion(args.input, source_options(args))
    scene = scene_from_args(args, motion.n_frames)
    robot = RobotModel.load(args.robot)
    out = Path(args.out) if args.out else default_out(args.input, robot)
    progress = not args.quiet
    if not args.quiet:
        print(f"robot {robot.id}: {robot.n_joints} joints: {', '.join(robot.joint_names)}", file=sys.stderr)
    corr = correspondence_for(robot, motion, force=args.force_correspondence, progress=progress,
                              path=args.correspondence)
    result = retarget_motion(robot, corr, motion, settings, frames, progress=progress, scene=scene,
                             fps=args.fps)
    result.save(out)
    if not args.quiet:
        print(f"{len(result.qpos)} frames at {result.fps:g} fps; {flags_line(result.frame_flags)}", file=sys.stderr)
    print(out)
    return 0
