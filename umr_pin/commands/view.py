"""Open a result (or another tool's trajectory) in an interactive 3-D viewer.

Writes one self-contained HTML page (meshcat's three.js viewer with the clip as an animation:
play / pause / time slider in its "Animations" panel, the source as a translucent ghost when
``--source`` is given) and, with ``--serve``, serves it on localhost; ``--open`` opens it in the
default browser.  The page needs no network.

Examples::

    umr-pin view out/walk_g1.npz --open
    umr-pin view gmr/walk.pkl --robot g1 --mjcf g1.xml --out walk.html --serve --port 7000
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

NAME = "view"
HELP = "open a trajectory in an interactive web viewer (self-contained HTML, meshcat)"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``umr-pin view``."""
    p.add_argument("result", metavar="RESULT", help="a umr-pin result or any supported trajectory file")
    p.add_argument("--robot", default=None, metavar="ID",
                   help="robot id or URDF/MJCF path (default: the robot stored in a umr-pin result)")
    p.add_argument("--mjcf", default=None, metavar="FILE", help="MJCF giving the joint order of a file without names")
    p.add_argument("--source", default=None, metavar="INPUT",
                   help="source motion (.bvh, mesh-sequence .npz or OBJ/PLY folder) shown as a ghost")
    p.add_argument("--out", default=None, metavar="HTML", help="the page to write (default: <RESULT stem>.html here)")
    p.add_argument("--serve", action="store_true", help="serve the page on http://127.0.0.1:PORT until Ctrl-C")
    p.add_argument("--port", type=int, default=7000, metavar="PORT", help="port of --serve (default 7000)")
    p.add_argument("--open", action="store_true", help="open the page in the default web browser")


def serve(path: Path, port: int) -> None:
    """Serve ``path``'s folder on 127.0.0.1:``port`` until interrupted."""
    import functools
    import http.server

    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(path.parent))
    with http.server.ThreadingHTTPServer(("127.0.0.1", port), handler) as httpd:
        print(f"viewer: http://127.0.0.1:{port}/{path.name}  (Ctrl-C to stop)")
        httpd.serve_forever()


def run(args: argparse.Namespace) -> int:
    """Write the viewer page (and serve / open it); returns 0."""
    from umr_pin.commands.compare import _robot_id, load_source
    from umr_pin.evaluate.report import model_order_qpos
    from umr_pin.io.readers import read_trajectory
    from umr_pin.robot.model import RobotModel
    from umr_pin.viz.viewer import write_viewer

    path = Path(args.result)
    traj = read_trajectory(path, mjcf=args.mjcf)
    robot = RobotModel.load(_robot_id(args, [path]))
    q = model_order_qpos(traj, robot)
    source = load_source(args.source) if args.source else None
    ids = traj.frame_ids if source is not None and traj.frame_ids is not None else None
    out = Path(args.out) if args.out else Path.cwd() / f"{path.name.rsplit('.', 1)[0]}.html"
    write_viewer(out, robot, q, traj.fps, source, ids)
    print(f"viewer page: {out}")
    if args.open:
        import webbrowser

        webbrowser.open(out.resolve().as_uri())
    if args.serve:
        serve(out.resolve(), args.port)
    return 0
