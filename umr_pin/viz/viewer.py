"""Interactive viewer: a self-contained HTML page (meshcat's three.js viewer) with the clip animated.

The page is meshcat's own viewer bundle (``meshcat/viewer/dist/main.min.js``, shipped with the
``meshcat`` package that placo installs) followed by meshcat drawing commands, exactly like
``meshcat.Visualizer.static_html()`` but built without starting meshcat's zmq/tornado server:
every command is ``umsgpack.packb(command.lower())`` and is handed to
``viewer.handle_command_bytearray`` synchronously (base64 in the page), so the scene is complete
when the page has loaded and no network is needed.

Scene (paths under ``/meshcat``):

* ``robot/<link>``: one triangle mesh per moving joint (named after the link it moves) (the hull-decimated geometry of
  :func:`umr_pin.viz.render.robot_render_mesh`, in the joint frame); the animation sets each
  node's transform to the joint placement ``oMi`` of every frame;
* ``source/f<k>``: when a source is given, a translucent simplified source mesh per shown frame
  (every ``ghost_stride``-th), its ``visible`` property animated so one ghost shows at a time;
* meshcat's "Animations" panel gives play / pause / reset and the time slider.

After the commands, a small script writes what the viewer actually loaded into
``<div id="umr-info" data-links=... data-frames=... data-ghosts=...>`` (read from meshcat's scene
tree and animation), which the tests read from headless Chromium.
"""

from __future__ import annotations

import base64
import json
import logging
import os
from pathlib import Path

import numpy as np
import pinocchio as pin

from umr_pin.io.atomic import write_text

log = logging.getLogger(__name__)

ROBOT_RGB = 0x9FADC7
SOURCE_RGB = 0xD9AE8C

_INFO_JS = """
(function () {
  var info = document.getElementById("umr-info");
  var robot = viewer.scene_tree.find(["meshcat", "robot"]);
  var links = Object.keys(robot.children).sort();
  var source = viewer.scene_tree.find(["meshcat", "source"]);
  var ghosts = Object.keys(source.children).length;
  var shown = Object.keys(source.children).filter(function (k) {
    return source.children[k].object.visible; }).length;
  var clips = (viewer.animator.actions || []).map(function (a) { return a.getClip(); });
  var frames = 0;
  clips.forEach(function (c) { c.tracks.forEach(function (t) { frames = Math.max(frames, t.times.length); }); });
  info.setAttribute("data-links", JSON.stringify(links));
  var first = robot.children[links[0]].object.position;
  info.setAttribute("data-firstlink", JSON.stringify([links[0], first.x, first.y, first.z]));
  info.setAttribute("data-frames", String(frames));
  info.setAttribute("data-ghosts", String(ghosts));
  info.setAttribute("data-visibleghosts", String(shown));
  info.setAttribute("data-duration", String(viewer.animator.duration || 0));
  info.textContent = links.length + " links, " + frames + " frames";
})();
"""


def _meshcat():
    import umsgpack
    from meshcat import animation, commands, geometry
    from meshcat.path import Path as McPath

    return umsgpack, animation, commands, geometry, McPath


def _joint_meshes(robot, rmesh) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{joint id: (vertices (V, 3), faces (F, 3))} of the render mesh grouped by joint."""
    out = {}
    face_joint = rmesh.joint[rmesh.faces[:, 0]]
    for j in np.unique(rmesh.joint):
        f = rmesh.faces[face_joint == j]
        used = np.unique(f)
        remap = np.full(len(rmesh.local), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        out[int(j)] = (rmesh.local[used], remap[f])
    return out


def joint_link_name(model: pin.Model, joint_id: int) -> str:
    """The link (first BODY frame) a joint moves, else the joint's name."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == joint_id:
            return f.name
    return model.names[joint_id]


def viewer_commands(robot, qs: np.ndarray, fps: float, source=None, source_ids: np.ndarray | None = None,
                    ghost_stride: int | None = None, ghost_cell: float = 0.03, rmesh=None) -> list[bytes]:
    """msgpack-encoded meshcat commands drawing and animating ``qs`` (T, nq) at ``fps``.

    Ghost frames default to at most 120 evenly spaced frames; the ghost mesh is the source surface
    clustered on a grid of ``ghost_cell`` metres (:func:`umr_pin.viz.render.cluster_mesh`).
    """
    from umr_pin.viz.render import robot_render_mesh

    umsgpack, animation, commands, geometry, McPath = _meshcat()
    rmesh = robot_render_mesh(robot) if rmesh is None else rmesh
    model = robot.model
    root = McPath(("meshcat",))
    out: list[bytes] = []
    pack = lambda cmd: umsgpack.packb(cmd.lower())
    names = {}
    material = geometry.MeshLambertMaterial(color=ROBOT_RGB)
    for j, (v, f) in _joint_meshes(robot, rmesh).items():
        name = joint_link_name(model, j)
        names[j] = name
        out.append(pack(commands.SetObject(geometry.TriangularMeshGeometry(v.astype(np.float32), f.astype(np.uint32)),
                                           material, root.append("robot").append(name))))
    anim = animation.Animation(default_framerate=fps)
    data = model.createData()
    qs = np.asarray(qs, dtype=float)
    tracks = {j: [] for j in names}
    for q in qs:
        pin.forwardKinematics(model, data, q)
        for j in names:
            tracks[j].append(data.oMi[j].homogeneous.copy())
    frames = list(range(len(qs)))
    for j, mats in tracks.items():  # the first pose before the clip plays
        out.append(pack(commands.SetTransform(mats[0], root.append("robot").append(names[j]))))
    for j, mats in tracks.items():
        clip = animation.AnimationClip(fps=fps)
        clip.tracks["position"] = animation.AnimationTrack("position", "vector3", frames,
                                                           [list(map(float, M[:3, 3])) for M in mats])
        clip.tracks["quaternion"] = animation.AnimationTrack(
            "quaternion", "quaternion", frames,
            [list(map(float, animation.js_quaternion(M))) for M in mats])
        anim.clips[root.append("robot").append(names[j])] = clip
    if source is not None:
        from umr_pin.viz.render import cluster_mesh

        ids = np.arange(len(qs)) if source_ids is None else np.asarray(source_ids)
        stride = ghost_stride or max(1, int(np.ceil(len(qs) / 120)))
        shown = list(range(0, len(qs), stride))
        smesh = cluster_mesh(source.template, source.faces, ghost_cell)
        faces = smesh.faces.astype(np.uint32)
        gmat = geometry.MeshLambertMaterial(color=SOURCE_RGB, opacity=0.35, transparent=True)
        for k, t in enumerate(shown):
            v = smesh.vertices(source.vertices([int(ids[t])])[0]).astype(np.float32)
            path = root.append("source").append(f"f{t}")
            out.append(pack(commands.SetObject(geometry.TriangularMeshGeometry(v, faces), gmat, path)))
            out.append(pack(commands.SetProperty("visible", k == 0, path)))  # before the clip plays
            end = shown[k + 1] if k + 1 < len(shown) else len(qs)
            keys = sorted({0, t, end} - {len(qs)})
            vals = [bool(t <= key < end) for key in keys]
            clip = animation.AnimationClip(fps=fps)
            clip.tracks["visible"] = animation.AnimationTrack("visible", "boolean", keys, vals)
            anim.clips[path] = clip
    # camera: orbit target at the robot's start (hip height), eye 3 m in front-left, slightly above
    start = np.eye(4)
    start[:2, 3] = qs[0, :2]
    start[2, 3] = 0.5 * robot.height
    cam = McPath(("Cameras", "default"))
    out.append(pack(commands.SetTransform(start, cam)))
    # the camera node below "rotated" is y-up: (x, y, z)_rotated = (x, z, -y)_world
    out.append(pack(commands.SetProperty("position", [2.6, 0.3 * robot.height, -1.5],
                                         cam.append("rotated").append("<object>"))))
    out.append(pack(commands.SetAnimation(anim, play=False, repetitions=0)))
    return out


def viewer_html(robot, qs: np.ndarray, fps: float, source=None, source_ids: np.ndarray | None = None,
                title: str = "umr-pin", **kwargs) -> str:
    """The self-contained viewer page (see the module docstring)."""
    import meshcat

    bundle = Path(os.path.dirname(meshcat.__file__)) / "viewer" / "dist" / "main.min.js"
    blobs = viewer_commands(robot, qs, fps, source, source_ids, **kwargs)
    payload = json.dumps([base64.b64encode(b).decode("ascii") for b in blobs])
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#umr-info {{ position: absolute; left: 8px; bottom: 8px; font: 12px sans-serif; color: #eee; }}</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="umr-info" data-robot="{robot.id}"></div>
<script>{bundle.read_text(encoding="utf-8")}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var umrCommands = {payload};
umrCommands.forEach(function (b64) {{
  var raw = atob(b64);
  var bytes = new Uint8Array(raw.length);
  for (var i = 0; i < raw.length; i++) {{ bytes[i] = raw.charCodeAt(i); }}
  viewer.handle_command_bytearray(bytes);
}});
{_INFO_JS}
</script>
</body>
</html>
"""


def write_viewer(path: str | Path, robot, qs: np.ndarray, fps: float, source=None,
                 source_ids: np.ndarray | None = None, **kwargs) -> Path:
    """Write the viewer page to ``path`` atomically; returns the path."""
    write_text(path, viewer_html(robot, qs, fps, source, source_ids, title=Path(path).stem, **kwargs))
    return Path(path)
