"""Compare two robot trajectories: joint and body differences and the metrics of both.

Either file may be a umr-pin result or another tool's output (UMR npz, GMR pkl, holosoma npz,
BeyondMimic/LAFAN1 CSV, ProtoMotions npz; detected from the content).  B is resampled to A's frame
rate; rows are matched by stored source frame ids when both files have them, else by time from the
first frames (``--align``).

Examples::

    umr-pin compare out/walk_g1.npz gmr/walk_g1.pkl --robot g1 --mjcf g1.xml --json cmp.json --plots cmp/
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

NAME = "compare"
HELP = "compare two robot trajectories (ours or MuJoCo-based tools') joint by joint and metric by metric"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``umr-pin compare``."""
    p.add_argument("a", metavar="A", help="first trajectory file (any supported format)")
    p.add_argument("b", metavar="B", help="second trajectory file (any supported format)")
    p.add_argument("--robot", default=None, metavar="ID",
                   help="robot id or URDF/MJCF path (default: the robot stored in a umr-pin result)")
    p.add_argument("--mjcf", default=None, metavar="FILE",
                   help="MJCF giving the joint order of a file that stores no joint names")
    p.add_argument("--source", default=None, metavar="INPUT",
                   help="the source motion (.bvh, mesh-sequence .npz or OBJ/PLY folder) for contact and root metrics")
    p.add_argument("--json", default=None, metavar="OUT", help="write the comparison as JSON (atomically)")
    p.add_argument("--plots", default=None, metavar="DIR",
                   help="write PNG plots: joints.png (joints that differ most), metrics.png (bars per metric)")
    p.add_argument("--align", choices=("auto", "time", "frame_ids"), default="auto",
                   help="match rows by time from the first frames, or by stored source frame ids "
                        "(default auto: frame ids when both files have them)")
    p.add_argument("--check-mjcf", action="store_true",
                   help="also cross-check forward kinematics of --mjcf (MuJoCo) against the robot model "
                        "(needs the [mujoco] extra) and report the largest body position difference")
    p.add_argument("--no-self-collision", action="store_true", help="skip the self-penetration metric (faster)")


def _robot_id(args, paths: list[Path]) -> str:
    from umr_pin.errors import InputError
    from umr_pin.io.readers import detect_format
    from umr_pin.io.result import RetargetResult

    if args.robot:
        return args.robot
    for p in paths:
        if detect_format(p) == "umr-result":
            return result_robot(RetargetResult.load(p))
    raise InputError("neither A nor B is a umr-pin result that names its robot; pass --robot ID")


def result_robot(result) -> str:
    """The robot a :class:`~umr_pin.io.result.RetargetResult` was made with, as ``RobotModel.load``
    takes it: its registry id when the registry has that id with the same description (the same
    file, or, for a result made on another machine, the same ``robot_hash`` of the description and
    its meshes), else the description path it stores.  The registry's joint-limit overrides and
    T-pose are part of that robot: read through the bare URDF, a G1 result's knees, elbows,
    shoulders and wrists had the URDF's wider limits, up to 1.3 rad apart, and a GMR retarget
    compared with it showed no limit violation instead of 179."""
    from umr_pin.robot.model import RobotModel
    from umr_pin.robot.registry import list_ids, resolve

    rid, desc = result.robot_id, result.robot_description
    if rid in list_ids():
        spec = resolve(rid)
        if not desc or Path(spec.description).resolve() == Path(desc).resolve():
            return rid
        if result.robot_hash and RobotModel.load(spec).description_hash == result.robot_hash:
            return rid
    return desc or rid


def load_source(path: str | Path):
    """The ``--source`` motion of compare / evaluate / view (any format :mod:`umr_pin.sources.load` reads)."""
    from umr_pin.sources.load import load_motion

    return load_motion(path)


def run(args: argparse.Namespace) -> int:
    """Compare ``args.a`` with ``args.b``; prints the table, writes JSON/plots when asked; returns 0."""
    from umr_pin.evaluate.compare import (
        compare,
        format_comparison,
        most_different_joints,
    )
    from umr_pin.evaluate.report import EvalSettings, RobotEvaluator, json_safe
    from umr_pin.io.atomic import write_text
    from umr_pin.io.readers import read_trajectory
    from umr_pin.robot.model import RobotModel

    pa, pb = Path(args.a), Path(args.b)
    a = read_trajectory(pa, mjcf=args.mjcf)
    b = read_trajectory(pb, mjcf=args.mjcf)
    robot = RobotModel.load(_robot_id(args, [pa, pb]))
    source = load_source(args.source) if args.source else None
    ev = RobotEvaluator(robot, EvalSettings(self_collision=not args.no_self_collision))
    if source is not None and a.frame_ids is None and b.frame_ids is None:
        log.info("neither file stores source frame ids; source frames are matched by time")
    result = compare(a, b, robot, ev, source, by=args.align)
    series = result.pop("_series")
    print(format_comparison(result))
    if args.check_mjcf:
        from umr_pin.errors import InputError
        from umr_pin.evaluate.mujoco_check import format_check, mujoco_fk_check

        if not args.mjcf:
            raise InputError("--check-mjcf needs --mjcf FILE (the MJCF to cross-check)")
        result["mujoco_check"] = mujoco_fk_check(robot, args.mjcf)
        print(format_check(result["mujoco_check"]))
    if args.json:
        write_text(args.json, json.dumps(json_safe(result), indent=2) + "\n")
        log.info("wrote %s", args.json)
    if args.plots:
        from umr_pin.viz.plots import plot_joint_curves, plot_metric_bars

        out = Path(args.plots)
        plot_joint_curves(series["joints_a"], series["joints_b"], robot.joint_names, most_different_joints(result),
                          result["fps"], out / "joints.png", (pa.name, pb.name))
        if "side_by_side" in result:
            plot_metric_bars(result["side_by_side"], out / "metrics.png", (pa.name, pb.name))
        log.info("wrote plots to %s", out)
    return 0
