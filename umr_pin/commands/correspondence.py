"""Build (or reuse) the Stage I correspondence of a source template on a robot and write its report.

Run once per robot before a big batch: the result is cached per (source template, robot) under
``cache_dir()/correspondence`` and reused by every clip of that source; the quality report (JSON) is
written next to the cache and, with ``--report``, to that file too.

Examples::

    umr-pin correspondence --robot g1
    umr-pin correspondence --robot talos --source walk.bvh --report talos_corr.json
    umr-pin correspondence --robot g1 --points 2048 --steps 300 --force
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

NAME = "correspondence"
HELP = "build or reuse the Stage I correspondence of a robot (cached) and write its quality report"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``umr-pin correspondence``."""
    p.add_argument("--robot", required=True, metavar="ID", help="registry id or URDF/MJCF path")
    p.add_argument("--source", default="anny", metavar="FILE|anny",
                   help="'anny' (default: the Anny template) or a source file: a .bvh (it drives Anny, so the "
                        "default Anny template is used), a mesh-sequence .npz or a folder of OBJ/PLY frames "
                        "(their own template)")
    p.add_argument("--force", action="store_true", help="rebuild even when a matching cache file exists")
    p.add_argument("--report", default=None, metavar="FILE.json",
                   help="also write the quality report here (it is always written next to the cache)")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="folder of the correspondence cache (default: cache_dir()/correspondence, see umr_pin.paths)")
    p.add_argument("--centre", default="pelvis", choices=("pelvis", "mid-height"),
                   help="vertical centre of the canonical frame (default pelvis; mid-height places feet better, "
                        "see umr_pin.correspondence.build)")
    p.add_argument("--points", type=int, default=None, metavar="N",
                   help="correspondence points N (default 4096)")
    p.add_argument("--steps", type=int, default=None, metavar="S",
                   help="training steps (default: the TrainSettings.fast schedule, 150)")


#: Source formats that drive the Anny body: Stage I learns on the default Anny template for them (the
#: same mesh topology; the retarget pipeline adapts the height per clip), as ``umr-pin retarget`` does.
ANNY_DRIVEN = ("anny", "bvh", "demo")


def _template(source: str):
    """The Stage I template of ``--source``: the default Anny body for Anny-driven sources, else the file's."""
    from umr_pin.errors import InputError
    from umr_pin.sources.anny_body import AnnyBody

    if source.lower() == "anny":
        return AnnyBody.load()
    path = Path(source)
    if not path.exists():
        raise InputError(f"--source {source}: no such file or folder; expected 'anny' or a source file")
    if path.suffix.lower() == ".bvh":
        return AnnyBody.load()
    from umr_pin.commands.compare import load_source

    motion = load_source(path)
    if str((motion.provenance or {}).get("format", "")) in ANNY_DRIVEN:
        return AnnyBody.load()
    return motion


def _summary(q: dict, reused: bool) -> str:
    sem = ", ".join(f"{k} {v:.2f}" if v is not None else f"{k} -" for k, v in q.get("semantic", {}).items())
    sec = q.get("seconds", {})
    lines = [
        (f"correspondence {q['robot']}: {q['n_points']} points, {'reused' if reused else 'built'} "
        f"({q['cache_path']})"),
        f"  chamfer {q['chamfer']:.4f} (of height), coverage {100 * q['coverage']:.1f} %",
        f"  semantic: {sem or 'unsegmented source'}" + ("" if q.get("semantic_ok", True) else "  (below 0.95)"),
        f"  uncovered links: {', '.join(q['uncovered_links']) or 'none'}",
        "  seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in sec.items()),
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Build or reuse the correspondence; write the report(s); print a summary; returns 0."""
    from umr_pin.correspondence.build import (
        build_correspondence,
        cache_path,
        template_arrays,
        template_hash,
    )
    from umr_pin.correspondence.train import TrainSettings
    from umr_pin.errors import InputError
    from umr_pin.io.atomic import write_text
    from umr_pin.robot.model import RobotModel

    overrides = {}
    if args.points is not None:
        if args.points < 64:
            raise InputError(f"--points {args.points}: expected at least 64 points")
        overrides["num_points"] = args.points
    if args.steps is not None:
        if args.steps < 1:
            raise InputError(f"--steps {args.steps}: expected a positive number of steps")
        overrides["steps"] = args.steps
    settings = TrainSettings.fast(**overrides)
    robot = RobotModel.load(args.robot)
    template = _template(args.source)
    path = cache_path(robot.id, template_hash(*template_arrays(template)), args.cache_dir)
    before = path.stat().st_mtime_ns if path.is_file() else None
    corr = build_correspondence(robot, template, settings, cache_dir=args.cache_dir, force=args.force,
                                progress=True, centre=args.centre)
    reused = before is not None and path.stat().st_mtime_ns == before
    report = dict(corr.quality, cache_path=str(path), cache_key=corr.key, source=str(args.source))
    text = json.dumps(report, indent=2, sort_keys=True) + "\n"
    beside = path.with_suffix(".json")
    if not beside.is_file():
        write_text(beside, text)
    if args.report:
        write_text(args.report, text)
        log.info("wrote %s", args.report)
    print(_summary(report, reused))
    return 0
