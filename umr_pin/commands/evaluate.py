"""Evaluate robot trajectories on the robot's own geometry: one JSON per clip and a summary table.

Any supported file works (umr-pin results, UMR npz, GMR pkl, holosoma npz, CSV, ProtoMotions npz).
Metrics: floor penetration (exact lowest vertex), self-penetration (convex hulls, coal), joint-limit
violations, joint velocity / acceleration / jerk, foot sliding; with ``--source`` also ground-contact
preservation, the source's own foot sliding at the robot's size, the robot's foot sliding where the
source foot is planted (the sliding the retargeting adds), and root path deviation.

Examples::

    umr-pin evaluate out/*.npz --out reports/
    umr-pin evaluate gmr/walk.pkl --robot g1 --mjcf g1.xml --out reports/ --plots --sheet --gif
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

NAME = "evaluate"
HELP = "metrics of robot trajectories (ours or other tools'): JSON per clip, summary table, pictures"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``umr-pin evaluate``."""
    p.add_argument("files", metavar="FILE", nargs="+", help="trajectory files (any supported format)")
    p.add_argument("--robot", default=None, metavar="ID",
                   help="robot id or URDF/MJCF path (default: the robot stored in each umr-pin result)")
    p.add_argument("--mjcf", default=None, metavar="FILE",
                   help="MJCF giving the joint order of files that store no joint names")
    p.add_argument("--source", default=None, metavar="INPUT",
                   help="source motion (.bvh, mesh-sequence .npz or OBJ/PLY folder) of a single clip")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="folder for <clip>.eval.json, summary.json and pictures (default: print only)")
    p.add_argument("--plots", action="store_true", help="write <clip>.series.png (metrics over time)")
    p.add_argument("--sheet", action="store_true", help="write <clip>.sheet.png (contact sheet)")
    p.add_argument("--gif", action="store_true", help="write <clip>.gif (about 15 frames per second of clip)")
    p.add_argument("--no-self-collision", action="store_true", help="skip the self-penetration metric (faster)")
    p.add_argument("--contact-height", type=float, default=0.05, metavar="M",
                   help="a foot is in contact below this height (m, default 0.05)")


def run(args: argparse.Namespace) -> int:
    """Evaluate every file; returns 0."""
    from umr_pin.commands.compare import _robot_id, load_source
    from umr_pin.errors import InputError
    from umr_pin.evaluate.report import (
        EvalSettings,
        RobotEvaluator,
        format_table,
        json_safe,
        summarize,
    )
    from umr_pin.io.atomic import write_text
    from umr_pin.io.readers import read_trajectory
    from umr_pin.robot.model import RobotModel

    if args.source and len(args.files) != 1:
        raise InputError("--source applies to one clip; pass a single FILE with it")
    if (args.plots or args.sheet or args.gif) and not args.out:
        raise InputError("--plots, --sheet and --gif need --out DIR")
    settings = EvalSettings(self_collision=not args.no_self_collision, contact_height=args.contact_height)
    source = load_source(args.source) if args.source else None
    evaluators: dict[str, RobotEvaluator] = {}
    render_meshes: dict[str, object] = {}
    reports = []
    out = Path(args.out) if args.out else None
    for f in args.files:
        path = Path(f)
        rid = _robot_id(args, [path])
        if rid not in evaluators:
            evaluators[rid] = RobotEvaluator(RobotModel.load(rid), settings)
        ev = evaluators[rid]
        traj = read_trajectory(path, mjcf=args.mjcf)
        rep = ev.evaluate(traj, source)
        reports.append(rep)
        if out is None:
            continue
        stem = path.name.rsplit(".", 1)[0]
        rep.write(out / f"{stem}.eval.json")
        if args.plots:
            from umr_pin.viz.plots import plot_report_series

            plot_report_series(rep.series, traj.fps, out / f"{stem}.series.png", title=path.name)
        if args.sheet or args.gif:
            from umr_pin.viz.render import contact_sheet, render_gif, robot_render_mesh

            if rid not in render_meshes:
                render_meshes[rid] = robot_render_mesh(ev.robot)
            qs = ev.configurations(traj)
            if args.sheet:
                contact_sheet(ev.robot, qs, out / f"{stem}.sheet.png", source=source, fps=traj.fps,
                              rmesh=render_meshes[rid])
            if args.gif:
                stride = max(1, round(traj.fps / 15.0))
                render_gif(ev.robot, qs, out / f"{stem}.gif", traj.fps, source=source, stride=stride,
                           rmesh=render_meshes[rid])
    summary = summarize(reports)
    print(format_table(summary))
    if out is not None:
        write_text(out / "summary.json", json.dumps(json_safe(summary), indent=2) + "\n")
        log.info("wrote %d reports and summary.json to %s", len(reports), out)
    return 0
