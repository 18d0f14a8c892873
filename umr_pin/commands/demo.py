"""The main job: retarget the built-in demo motion onto a robot, with pictures and metrics.

Writes under ``--out-dir`` (default ``out/demo``): ``demo_<robot>.npz`` (the result file),
``demo_<robot>.png`` (contact sheet: robot above the source at six frames), ``demo_<robot>.gif``
(the clip, unless ``--no-gif``) and ``demo_<robot>_metrics.json`` (floor and self penetration, joint
limits, smoothness, foot sliding, contact preservation), and prints a summary.  The first run trains
and caches the Stage I correspondence (progress bar); later runs reuse it.

Examples::

    umr-pin demo
    umr-pin demo --robot talos --mode bidirectional
    umr-pin demo --interaction step_box --robot gr1t2

``--interaction`` runs a built-in clip with its box (``step_box``, ``sit_box``, ``carry_box``;
:func:`umr_pin.sources.interaction_demo.interaction_demo`) instead of the plain demo motion.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from umr_pin.commands.retarget import add_solve_arguments, frame_selection, solver_settings

NAME = "demo"
HELP = "retarget the built-in demo motion onto a robot; write result, pictures and metrics (out/demo)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="g1", metavar="ID|PATH", help="registry id or URDF/MJCF file (default g1)")
    p.add_argument("--out-dir", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    p.add_argument("--no-gif", action="store_true", help="skip the GIF (the slowest picture)")
    p.add_argument("--interaction", default=None, choices=("step_box", "sit_box", "carry_box"),
                   help="a built-in interaction clip with its box scene instead of the plain demo")
    add_solve_arguments(p)


def run(args: argparse.Namespace) -> int:
    from umr_pin.evaluate.report import RobotEvaluator
    from umr_pin.io.readers import Trajectory
    from umr_pin.pipeline import correspondence_for, retarget_motion
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.demo import demo_motion
    from umr_pin.viz.render import contact_sheet, render_gif

    settings = solver_settings(args)
    frames = frame_selection(args)
    out_dir = Path(args.out_dir)
    progress = not args.quiet
    t0 = time.perf_counter()
    robot = RobotModel.load(args.robot)
    scene, name = None, "demo"
    if args.interaction:
        from umr_pin.sources.interaction_demo import interaction_demo

        demo = interaction_demo(args.interaction)
        motion, scene, name = demo.motion, demo.scene, args.interaction
    else:
        motion = demo_motion()
    corr = correspondence_for(robot, motion, force=args.force_correspondence, progress=progress,
                              path=args.correspondence)
    t1 = time.perf_counter()
    result = retarget_motion(robot, corr, motion, settings, frames, progress=progress, scene=scene,
                             fps=args.fps)
    t2 = time.perf_counter()
    stem = out_dir / f"{name}_{robot.id}"
    result.save(stem.with_suffix(".npz"))
    qs, ids = result.qpos, result.frame_ids
    contact_sheet(robot, qs, stem.with_suffix(".png"), source=motion, source_ids=ids, fps=result.fps)
    if not args.no_gif:
        render_gif(robot, qs, stem.with_suffix(".gif"), result.fps, source=motion, source_ids=ids,
                   stride=max(1, int(round(result.fps / 10))))
    report = RobotEvaluator(robot).evaluate(Trajectory.from_result(result), source=motion)
    if scene is not None and "scene_centre" in result.extras:  # (resampling with --fps drops it)
        from umr_pin.evaluate.interaction import scene_report

        report.metrics["scene"] = scene_report(robot, result, scene, source=motion, correspondence=corr)
    report.write(Path(f"{stem}_metrics.json"))
    m = report.metrics
    print(f"{name} on {robot.id}: {len(qs)} frames; Stage I {t1 - t0:.1f} s, Stage II {t2 - t1:.1f} s "
          f"({len(qs) / max(t2 - t1, 1e-9):.0f} frames/s)", file=sys.stderr)
    # foot sliding: first where the source foot is planted (what the retarget adds), then the speed
    # of any foot below the contact height, swing included (the source's own is as high), both cm/s
    height = 100 * m["settings"]["contact_height"]
    print(f"  floor penetration max {100 * m['floor']['max_depth']:.2f} cm; self-penetration max "
          f"{100 * m['self_penetration']['max_depth']:.2f} cm; joint-limit violations "
          f"{m['joint_limits']['count']}"
          + (f"; foot sliding where the source foot is planted {100 * m['planted_sliding']['mean']:.2f} cm/s "
             f"(source {100 * m['planted_sliding']['source_mean']:.2f})"
             if m.get("planted_sliding") and m["planted_sliding"]["frames"] else "")
          + f"; feet below {height:g} cm, swing included: {100 * m['foot_sliding']['mean']:.1f} cm/s"
          + (f" (source, at the robot's scale: {100 * m['source_foot_sliding']['mean']:.1f})"
             if m.get("source_foot_sliding") else ""), file=sys.stderr)
    if "scene" in m:
        print("  scene penetration max " + ", ".join(f"{k} {100 * v['max_depth']:.2f} cm"
                                                      for k, v in m["scene"]["objects"].items())
              + f"; scene contacts kept {100 * m['scene']['contacts']['share']:.1f} %", file=sys.stderr)
    for suffix in (".npz", ".png") + (() if args.no_gif else (".gif",)):
        print(stem.with_suffix(suffix))
    print(f"{stem}_metrics.json")
    return 0
