"""Retarget every motion file of a folder onto one robot, in parallel, resumable.

Every clip whose result already exists with the same input hash (sha256 of the file) and settings hash
(solver settings, frame selection, robot description, correspondence) is skipped; --force re-runs
all.  Results are written atomically to <output-root>/<relative path, / -> __, no suffix>_<robot>.npz;
<output-root>/batch_summary.json lists every clip (ok / failed / skipped) and is rewritten after
every clip.  A failing clip never stops the others; the exit code is 1 when any clip failed.  A batch
killed at any moment restarts where it stopped.

Examples:
  umr-pin batch --robot g1 --motion-folder data/cmu --recursive --workers 2
  umr-pin batch --robot g1 --motion-folder data/cmu --executor ray --ray-address auto
See docs/batch.md.
"""

from __future__ import annotations

import argparse
import sys

from umr_pin.commands.retarget import add_source_arguments
from umr_pin.errors import ConfigError

NAME = "batch"
HELP = "retarget a folder of motions onto one robot (local processes or Ray), resumable"


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _frame_index(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frame index (integer >= 0), got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a frame index (integer >= 0), got {value}")
    return value


def _default_workers() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, metavar="ID|PATH",
                   help="registry id (see 'umr-pin robots') or a URDF/MJCF path")
    p.add_argument("--motion-folder", required=True, metavar="DIR", help="folder of source motion files")
    p.add_argument("--output-root", metavar="DIR",
                   help="where results and batch_summary.json go (default: out/batch/<robot>)")
    p.add_argument("--pattern", action="append", metavar="GLOB", dest="patterns",
                   help="file-name glob of the clips to take; repeatable (default: '*.bvh' and '*.npz')")
    p.add_argument("--recursive", action="store_true", help="also look in every sub-folder of --motion-folder")
    p.add_argument("--limit", type=_positive, metavar="N", help="take only the first N clips (sorted by path)")
    p.add_argument("--start", type=_frame_index, default=0, metavar="F", help="first source frame (default 0)")
    p.add_argument("--end", type=_frame_index, metavar="F", help="stop before this source frame (default: the last)")
    p.add_argument("--stride", type=_positive, default=1, metavar="K", help="take every K-th frame (default 1)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="resample every result to F frames per second (default: source fps / stride)")
    p.add_argument("--mode", default=None, choices=("sequential", "bidirectional"),
                   help="warm-start mode (default: the config's, else sequential)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="solver settings, the same file 'umr-pin retarget' takes (unknown keys are errors)")
    p.add_argument("--correspondence", metavar="FILE.npz",
                   help="the Stage I correspondence shared by every clip (loaded once per worker); default: "
                        "built once for the robot (or taken from the cache) before the clips run")
    add_source_arguments(p)
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="'local': worker processes on this machine (default); 'ray': one Ray task per clip")
    p.add_argument("--workers", type=_positive, default=None, metavar="N",
                   help="local worker processes (default: the CPUs available); with Ray and no --ray-address, "
                        "the CPUs of the local Ray instance")
    p.add_argument("--ray-address", metavar="auto|ADDR",
                   help="join a running Ray cluster ('auto', 'HOST:PORT' or 'ray://HOST:PORT'); default: start "
                        "a local Ray instance")
    p.add_argument("--force", action="store_true", help="re-run every clip, even those with an up-to-date result")
    p.add_argument("--dry-run", action="store_true", help="list what would run and what would be skipped; write nothing")
    p.add_argument("--pipeline", metavar="MODULE:FUNCTION", default=None,
                   help="advanced: run this per-clip function instead of the built-in retargeting (same "
                        "signature as umr_pin.batch.pipeline.retarget_clip; see docs/batch.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar; print only the final line")


def _settings(args: argparse.Namespace, check: bool) -> dict:
    """The batch settings dict: ``--config`` (checked when ``check``) plus ``--mode``, source options, ``--fps``."""
    from pathlib import Path

    from umr_pin.batch import load_settings
    from umr_pin.batch.pipeline import batch_settings

    smplx = str(Path(args.smplx_model).expanduser().resolve()) if args.smplx_model else None  # workers run elsewhere
    source = {"format": args.format, "smplx_model": smplx, "unit": args.unit, "up": args.up}
    return batch_settings(load_settings(args.config), config_name=f"--config {args.config}", mode=args.mode,
                          source=source, fps=args.fps, check=check)


def _executor(args: argparse.Namespace):
    from umr_pin.batch import LocalExecutor, RayExecutor

    if args.executor == "ray":
        return RayExecutor(address=args.ray_address, num_cpus=args.workers)
    if args.ray_address is not None:
        raise ConfigError("--ray-address needs --executor ray")
    return LocalExecutor(workers=args.workers or _default_workers())


def run(args: argparse.Namespace) -> int:
    from umr_pin.batch import (
        DEFAULT_PATTERNS,
        FrameSelection,
        plan_batch,
        run_batch,
    )
    from umr_pin.batch.jobs import (
        DEFAULT_PIPELINE,
        STATUS_FAILED,
        STATUS_OK,
        STATUS_SKIPPED,
    )

    frames = FrameSelection(start=args.start, end=args.end, stride=args.stride)
    pipeline = args.pipeline or DEFAULT_PIPELINE
    # the built-in per-clip function's settings are checked now; a custom one's settings are its own
    settings = _settings(args, check=pipeline == DEFAULT_PIPELINE)
    executor = _executor(args)
    plan = plan_batch(args.motion_folder, args.robot, output_root=args.output_root,
                      patterns=tuple(args.patterns or DEFAULT_PATTERNS), recursive=args.recursive, limit=args.limit,
                      frames=frames, settings=settings, correspondence=args.correspondence,
                      pipeline=pipeline, progress=not args.quiet)
    if not plan.jobs:
        print(f"no clips match {', '.join(plan.patterns)} in {plan.motion_folder}"
              f"{' (add --recursive for sub-folders)' if not args.recursive else ''}", file=sys.stderr)
        return 0
    report = run_batch(plan, executor, force=args.force, dry_run=args.dry_run, progress=not args.quiet)
    if args.dry_run:
        if not args.quiet:
            for o in report.outcomes:
                action = "skip" if o.status == STATUS_SKIPPED else "run "
                print(f"{action}  {o.name}  ->  {o.output_path}")
        print(f"dry run: {len(report.outcomes) - report.count(STATUS_SKIPPED)} to run, "
              f"{report.count(STATUS_SKIPPED)} up to date (output root {plan.output_root})")
        return 0
    if not args.quiet:
        for o in report.outcomes:
            if o.status == STATUS_FAILED:
                print(f"failed  {o.name}: {o.error}", file=sys.stderr)
        fallback = [(o.name, o.flags["fallback"]) for o in report.outcomes if o.flags and o.flags["fallback"]]
        if fallback:  # finished, but with frames whose step QP fell back (or whose source frame was invalid)
            listed = ", ".join(f"{name} ({n})" for name, n in fallback[:10])
            more = f" and {len(fallback) - 10} more" if len(fallback) > 10 else ""
            print(f"{len(fallback)} clip{'s' if len(fallback) != 1 else ''} with QP-fallback or held frames: "
                  f"{listed}{more} (frame_flags bit 1; counts per clip in the summary)", file=sys.stderr)
    print(f"{report.count(STATUS_OK)} ok, {report.count(STATUS_FAILED)} failed, {report.count(STATUS_SKIPPED)} "
          f"skipped; summary {report.summary_path}")
    return report.exit_code
