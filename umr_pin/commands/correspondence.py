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

NAME = "correspondence"
HELP = "build or reuse the Stage I correspondence of a robot (cached) and write its quality report"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``umr-pin correspondence``."""
    p.add_argument("--robot", required=True, metavar="ID", help="registry id or URDF/MJCF path")
    p.add_argument("--source", default="anny", metavar="FILE|anny",
                   help="'anny' (default: the Anny template), 'demo' or a source file: a .bvh (it drives Anny, "
                        "so the default Anny template is used), an SMPL-X or mesh-sequence .npz or a folder of "
                        "OBJ/PLY frames (their own template)")
    p.add_argument("--smplx-model", default=None, metavar="PATH",
                   help="SMPL-X model file or folder, for an SMPL-X --source")
    p.add_argument("--force", action="store_true", help="rebuild even when a matching cache file exists")
    p.add_argument("--report", default=None, metavar="FILE.json",
                   help="also write the quality report here (it is always written next to the cache)")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="folder of the correspondence cache (default: cache_dir()/correspondence, see umr_pin.paths)")
    p.add_argument("--centre", default="proportional", choices=("proportional", "pelvis", "mid-height"),
                   help="canonical alignment of the two clouds (default proportional: pelvis centre, human "
                        "proportions warped onto the robot's so feet meet feet; see umr_pin.correspondence.build)")
    p.add_argument("--points", type=int, default=None, metavar="N",
                   help="correspondence points N (default 4096)")
    p.add_argument("--steps", type=int, default=None, metavar="S",
                   help="training steps (default: the TrainSettings.fast schedule, 150)")


def _template(source: str, smplx_model: str | None):
    """The Stage I template of ``--source``, by the pipeline's rule (:func:`umr_pin.pipeline.stage1_template`):
    the default Anny body for Anny-driven sources (anny, demo, BVH: one topology, the clip's height is
    adapted per clip), else the file's own template (mesh sequence, SMPL-X)."""
    from umr_pin.sources.anny_body import AnnyBody
    from umr_pin.sources.load import SourceOptions, detect_format, load_motion

    if source.lower() == "anny":
        return AnnyBody.load()
    if detect_format(source) in ("bvh", "demo"):  # no need to read the clip: its template is Anny's
        return AnnyBody.load()
    from umr_pin.pipeline import stage1_template

    return stage1_template(load_motion(source, SourceOptions(smplx_model=smplx_model)))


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
    template = _template(args.source, args.smplx_model)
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
