"""Export a result (or a trajectory of another tool) to a consumer format.

Joints are mapped by name to the consumer's order: the hinge/slide joints of ``--mjcf`` in document
order (MuJoCo's qpos order) when given, else the result's model order.  The CSV formats are written
at 30 fps unless ``--fps`` says otherwise; the others keep the result's rate.

Examples::

    umr-pin export out/walk_g1.npz --to beyondmimic-csv --out walk_g1.csv --mjcf g1.xml
    umr-pin export out/walk_g1.npz --to mujoco-npz --out walk_g1_mj.npz
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

NAME = "export"
HELP = "write a result as MuJoCo npz, BeyondMimic/LAFAN1 CSV, ProtoMotions npz or GMR pkl"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``umr-pin export``."""
    from umr_pin.io.exporters import FORMATS
    from umr_pin.io.readers import ALIASES, FORMATS as READ_FORMATS

    p.add_argument("result", metavar="RESULT",
                   help="a umr-pin result .npz (or another tool's output, see --from)")
    p.add_argument("--to", dest="to", required=True, choices=FORMATS, metavar="FORMAT",
                   help=f"output format, one of: {', '.join(FORMATS)}")
    p.add_argument("--out", required=True, metavar="PATH", help="output file (written atomically)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="output frame rate (default: 30 for the CSV formats, else the result's rate)")
    p.add_argument("--mjcf", default=None, metavar="FILE",
                   help="MJCF whose hinge/slide joints give the output joint order (and the names of an "
                        "input that has none); default: the result's model order")
    p.add_argument("--from", dest="from_format", default="auto", metavar="FORMAT",
                   choices=("auto", *READ_FORMATS, *ALIASES),
                   help="format of RESULT (default: detected from its content); one of: "
                        f"auto, {', '.join((*READ_FORMATS, *ALIASES))}")


def run(args: argparse.Namespace) -> int:
    """Read ``args.result``, export it to ``args.out`` as ``args.to``; returns 0."""
    from umr_pin.io.exporters import export
    from umr_pin.io.readers import detect_format, read_trajectory
    from umr_pin.io.result import RetargetResult

    src = Path(args.result)
    fmt = detect_format(src) if args.from_format == "auto" else args.from_format
    if fmt == "umr-result":
        data = RetargetResult.load(src)  # keeps robot and source provenance for the export
    else:
        data = read_trajectory(src, fmt=fmt, mjcf=args.mjcf)
    out = export(data, args.to, args.out, fps=args.fps, mjcf=args.mjcf)
    log.info("wrote %s", out)
    return 0
