"""Headless renders with Pillow: a robot pose, contact sheets and GIFs.

Meshes are decimated before drawing: each geometry of the robot is replaced by the convex hull of
at most ``points_per_geometry`` of its hull vertices (hand-written: trimesh's quadric decimation
needs ``fast_simplification``, which umr-pin does not depend on, and hulls of links look right at
thumbnail size); a source surface is simplified by grid vertex clustering on its template
(:func:`cluster_mesh`, 2.5 cm cells), the same clusters for every frame.  With a source, the
robot's camera turns by the robot's heading at the first frame (the source starts facing +x).  Each
panel is then rasterised (:func:`draw_panel`) as flat-shaded triangles in an orthographic camera,
far faces first (painter's algorithm), by Pillow's polygon fill at twice the size and downsampled
(anti-aliasing): the G1 demo's GIF (81 frames, two 320-pixel panels of ~5,000 triangles each)
in 3.8-4.0 s, its contact sheet in 0.5 s.  Matplotlib's PolyCollection took 14 s and 1.5 s (a Path
object, a data-limit update and a clipped fill per triangle): over half of ``umr-pin demo``'s wall
time.

Camera: it sits in direction ``d = (cos e cos a, cos e sin a, sin e)`` from the subject (azimuth
``a`` about +z from +x, elevation ``e``); screen right ``r = (-sin a, cos a, 0)``, screen up
``u = d x r``, depth ``d . p`` (larger is nearer).  ``a = 0`` looks at the robot's front.  A panel
of W x H pixels shows ``half_size`` metres either side of its centre over its narrower side.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull, QhullError

from umr_pin.io.atomic import write_with
from umr_pin.robot.kinematics import joint_placements

ROBOT_COLOR = np.array([0.62, 0.68, 0.78])
SOURCE_COLOR = np.array([0.85, 0.68, 0.55])
BACKGROUND = (255, 255, 255)
FLOOR_COLOR = (191, 191, 191)
TEXT_COLOR = (0, 0, 0)
#: Panels are drawn at this multiple of their size and downsampled (anti-aliased edges).
SUPERSAMPLE = 2
#: Light direction (towards the light), world frame.
LIGHT = np.array([0.4, 0.3, 0.85]) / np.linalg.norm([0.4, 0.3, 0.85])


@dataclass(frozen=True)
class Camera:
    """Orthographic camera: ``azimuth`` / ``elevation`` in degrees (see the module docstring)."""

    azimuth: float = 30.0
    elevation: float = 12.0

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, toward-camera) unit vectors (3,)."""
        a, e = np.radians(self.azimuth), np.radians(self.elevation)
        d = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        r = np.array([-np.sin(a), np.cos(a), 0.0])
        return r, np.cross(d, r), d


@dataclass(frozen=True)
class RobotRenderMesh:
    """Decimated robot triangles in joint frames: ``local`` (V, 3), ``faces`` (F, 3), ``joint`` (V,)."""

    local: np.ndarray
    faces: np.ndarray
    joint: np.ndarray

    def vertices(self, model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """(V, 3) world vertices at ``q``."""
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        R, t = joint_placements(data, np.arange(model.njoints))
        return np.einsum("vij,vj->vi", R[self.joint], self.local) + t[self.joint]

    def triangles(self, model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """(F, 3, 3) world triangles at ``q``."""
        return self.vertices(model, data, q)[self.faces]


def robot_render_mesh(robot, points_per_geometry: int = 80, seed: int = 0) -> RobotRenderMesh:
    """Hulls of at most ``points_per_geometry`` hull vertices per mesh standing for a link
    (:func:`umr_pin.evaluate.geometry.robot_parts`: visual, else collision, else skeleton capsules)."""
    from umr_pin.evaluate.geometry import robot_parts, unique_rows

    rng = np.random.default_rng(seed)
    local, faces, joint, offset = [], [], [], 0
    for jid, parts in sorted(robot_parts(robot).items()):
        for part in parts:
            v = unique_rows(part.mesh.vertices)
            try:
                v = v[ConvexHull(v).vertices]
                if len(v) > points_per_geometry:
                    v = v[rng.choice(len(v), points_per_geometry, replace=False)]
                hull = ConvexHull(v)
            except (QhullError, ValueError):
                continue
            local.append(v)
            faces.append(hull.simplices + offset)
            joint.append(np.full(len(v), jid, dtype=np.int64))
            offset += len(v)
    if not local:
        return RobotRenderMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64))
    return RobotRenderMesh(np.concatenate(local), np.concatenate(faces), np.concatenate(joint))


@dataclass(frozen=True)
class ClusteredMesh:
    """A vertex-clustered (grid) simplification of a deforming mesh.

    Attributes:
        cluster: (V,) cluster index of every original vertex.
        faces: (F', 3) faces over clusters (degenerate and duplicate faces removed).
        counts: (C,) vertices per cluster.
    """

    cluster: np.ndarray
    faces: np.ndarray
    counts: np.ndarray

    def vertices(self, posed: np.ndarray) -> np.ndarray:
        """(C, 3) cluster positions (mean of their vertices) from posed vertices (V, 3)."""
        out = np.zeros((len(self.counts), 3))
        np.add.at(out, self.cluster, np.asarray(posed, dtype=float))
        return out / self.counts[:, None]


def cluster_mesh(template: np.ndarray, faces: np.ndarray, cell: float = 0.025) -> ClusteredMesh:
    """Grid vertex clustering of ``template`` (V, 3) with cubes of ``cell`` metres.

    Hand-written rather than trimesh's quadric decimation (it needs ``fast_simplification``): the
    clusters are fixed on the template, so one simplification serves every frame of the clip.
    """
    key = np.floor(np.asarray(template, dtype=float) / cell).astype(np.int64)
    _, cluster = np.unique(key, axis=0, return_inverse=True)
    cluster = cluster.reshape(-1)
    f = cluster[np.asarray(faces, dtype=np.int64)]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    f = np.unique(f, axis=0) if len(f) else f.reshape(0, 3)
    return ClusteredMesh(cluster, f, np.bincount(cluster).astype(float))


def heading_deg(robot, q: np.ndarray) -> float:
    """Yaw (deg, about +z from +x) of the robot's forward direction at ``q``.

    The description's forward axis is ``R_b^T e_x`` (``R_b`` = :attr:`RobotModel.base_rotation`);
    at ``q`` it points along ``R_root R_b^T e_x``.
    """
    from umr_pin.conventions import quat_xyzw_to_matrix

    f = quat_xyzw_to_matrix(np.asarray(q, dtype=float)[3:7]) @ robot.base_rotation.T @ np.array([1.0, 0.0, 0.0])
    return float(np.degrees(np.arctan2(f[1], f[0])))


def draw_panel(tris: np.ndarray, camera: Camera, color: np.ndarray, size: tuple[int, int],
               centre: np.ndarray | None = None, half_size: float | None = None, floor_z: float | None = 0.0,
               label: str = "", supersample: int = SUPERSAMPLE):
    """A PIL RGB image of ``size`` (width, height) pixels: world triangles (F, 3, 3) flat-shaded, far first.

    The view is centred on ``centre`` (3,) (default: the triangles' bounding-box centre) with
    ``half_size`` metres either side over the narrower side (default: fits the triangles); the
    floor's horizon below the centre is a grey line; ``label`` is written in the top-left corner.
    """
    from PIL import Image, ImageDraw

    r, u, d = camera.axes()
    tris = np.asarray(tris, dtype=float).reshape(-1, 3, 3)
    if centre is None:
        centre = 0.5 * (tris.reshape(-1, 3).min(axis=0) + tris.reshape(-1, 3).max(axis=0)) if len(tris) else np.zeros(3)
    centre = np.asarray(centre, dtype=float)
    cx, cy = float(centre @ r), float(centre @ u)
    if half_size is None:
        pts = tris.reshape(-1, 3)
        half_size = 0.55 * max(np.ptp(pts @ r), np.ptp(pts @ u), 1e-3) if len(pts) else 1.0
    k = max(1, int(supersample))
    W, H = int(size[0]) * k, int(size[1]) * k
    scale = min(W, H) / (2.0 * half_size)  # pixels per metre
    img = Image.new("RGB", (W, H), BACKGROUND)
    draw = ImageDraw.Draw(img)
    if floor_z is not None:  # the floor below the view centre (the horizon of the floor plane there)
        y = 0.5 * H - (float(np.array([centre[0], centre[1], floor_z]) @ u) - cy) * scale
        draw.line([(0, y), (W, y)], fill=FLOOR_COLOR, width=max(1, k))
    if len(tris):
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        shade = 0.35 + 0.65 * np.abs(n @ LIGHT)  # two-sided: hull and soup orientation may vary
        order = np.argsort(tris.mean(axis=1) @ d)
        px = 0.5 * W + (tris[order] @ r - cx) * scale
        py = 0.5 * H - (tris[order] @ u - cy) * scale
        flat = np.stack([px, py], axis=-1).reshape(len(order), 6).tolist()
        colors = np.rint(255.0 * np.clip(shade[order, None] * color[None], 0, 1)).astype(np.uint8).tolist()
        for xy, c in zip(flat, colors):
            c = tuple(c)
            draw.polygon(xy, fill=c, outline=c)  # the outline closes the hairline gaps between faces
    if k > 1:
        img = img.resize((int(size[0]), int(size[1])), Image.BOX)  # the mean of each k x k block: 4 ms, Lanczos 14
    if label:
        _text(img, (0.03 * size[0], 0.03 * size[1]), label)
    return img


def _text(img, xy: tuple[float, float], text: str, size: int = 11) -> None:
    from PIL import ImageDraw, ImageFont

    ImageDraw.Draw(img).text(xy, text, fill=TEXT_COLOR, font=ImageFont.load_default(size=size))


def _save_png(img, path: str | Path) -> Path:
    write_with(path, lambda tmp: img.save(tmp, format="PNG"))
    return Path(path)


def _view_top(robot, z: np.ndarray) -> float:
    """The top (m) a robot panel shows: the highest of the heights ``z``, at least the standing height."""
    return max(robot.height, float(z.max())) if z.size else robot.height


def _robot_top(robot, rmesh: RobotRenderMesh, qs: np.ndarray, data: pin.Data) -> float:
    """:func:`_view_top` over the configurations ``qs`` (K, nq): the one view scale of a sheet's or
    a GIF's robot panels (from the mesh's vertices, without forming its triangles)."""
    return max((_view_top(robot, rmesh.vertices(robot.model, data, q)[:, 2]) for q in qs), default=robot.height)


def _robot_view(robot, rmesh: RobotRenderMesh, q: np.ndarray, data: pin.Data,
                top: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """(triangles, view centre, half size): above the root, from the floor to ``top`` (m; default
    :func:`_view_top` of ``q`` alone) with a 10 % margin.  The standing height alone cut off a
    hand raised overhead (G1's reaches ~1.54 m, the view ended at 1.1 x 1.33 m)."""
    tris = rmesh.triangles(robot.model, data, q)
    if top is None:
        top = _view_top(robot, tris[..., 2])
    centre = np.array([q[0], q[1], 0.5 * top])
    return tris, centre, 0.6 * top


def render_robot(robot, q: np.ndarray, path: str | Path, size: tuple[int, int] = (480, 480),
                 camera: Camera = Camera(), rmesh: RobotRenderMesh | None = None, title: str = "") -> Path:
    """PNG of the robot at configuration ``q`` (nq,), ``size`` pixels (width, height)."""
    rmesh = robot_render_mesh(robot) if rmesh is None else rmesh
    tris, centre, half = _robot_view(robot, rmesh, q, robot.model.createData())
    img = draw_panel(tris, camera, ROBOT_COLOR, size, centre, half)
    if title:
        _text(img, (0.5 * size[0] - 3.0 * len(title), 0.02 * size[1]), title)
    return _save_png(img, path)


def _source_top(source, frames: np.ndarray, chunk: int = 64) -> float:
    """The highest vertex (m) of the source over ``frames``: the one view scale of its panels."""
    frames = np.asarray(frames, dtype=int)
    top = 1e-3
    for k in range(0, len(frames), chunk):
        top = max(top, float(source.vertices(frames[k:k + chunk].tolist())[..., 2].max()))
    return top


def _source_view(source, frame: int, mesh: ClusteredMesh, scale: float, top: float | None = None):
    """(triangles, view centre, half size) of the source at ``frame``: above its mean vertex, from
    the floor to ``top`` (m, before ``scale``; default the frame's own highest vertex)."""
    v = mesh.vertices(source.vertices([frame])[0]) * scale
    c = v.mean(axis=0)
    zmax = float(v[:, 2].max()) if top is None else top * scale
    return v[mesh.faces], np.array([c[0], c[1], 0.5 * zmax]), 0.6 * max(zmax, 1e-3)


def _frame_image(robot, rmesh, q, data, camera, size: int, source=None, source_frame=None, source_mesh=None,
                 source_scale=1.0, label="", robot_camera=None, robot_top=None, source_top=None):
    """One GIF frame: the robot panel (size x size), the source's beside it when given."""
    from PIL import Image

    tris, centre, half = _robot_view(robot, rmesh, q, data, robot_top)
    robot_img = draw_panel(tris, robot_camera or camera, ROBOT_COLOR, (size, size), centre, half, label=label)
    if source is None:
        return robot_img
    stris, scentre, shalf = _source_view(source, source_frame, source_mesh, source_scale, source_top)
    out = Image.new("RGB", (2 * size, size), BACKGROUND)
    out.paste(robot_img, (0, 0))
    out.paste(draw_panel(stris, camera, SOURCE_COLOR, (size, size), scentre, shalf), (size, 0))
    return out


def _robot_camera(robot, qs: np.ndarray, camera: Camera, source) -> Camera:
    """With a source (which starts facing +x), turn the robot's camera by the robot's heading at the
    first frame, so both are seen from the same side even when a tool kept another heading."""
    if source is None:
        return camera
    return Camera(camera.azimuth + heading_deg(robot, qs[0]), camera.elevation)


def contact_sheet(robot, qs: np.ndarray, path: str | Path, frames: Sequence[int] | None = None, source=None,
                  source_ids: np.ndarray | None = None, n_frames: int = 6, panel: int = 240,
                  camera: Camera = Camera(), fps: float | None = None, rmesh: RobotRenderMesh | None = None) -> Path:
    """PNG grid: one column per chosen frame, the robot on top and (when given) the source below,
    each row at one scale (fitted to its highest point over the columns).

    Args:
        qs: (T, nq) configurations in model order.
        frames: robot frame indices to show (default ``n_frames`` evenly spaced).
        source: optional :class:`SurfaceMotion`; ``source_ids`` (T,) gives its frame per robot frame
            (default: the same index).
        panel: pixel size of one square panel.
        rmesh: the robot's render mesh (default: built here; pass one to reuse it over clips).
    """
    from PIL import Image

    T = len(qs)
    frames = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int)) if frames is None else np.asarray(frames)
    rows = 2 if source is not None else 1
    sheet = Image.new("RGB", (panel * len(frames), panel * rows), BACKGROUND)
    rmesh = robot_render_mesh(robot) if rmesh is None else rmesh
    data = robot.model.createData()
    smesh = cluster_mesh(source.template, source.faces) if source is not None else None
    ids = np.arange(T) if source_ids is None else np.asarray(source_ids)
    rcam = _robot_camera(robot, qs, camera, source)
    rtop = _robot_top(robot, rmesh, qs[frames], data)  # one scale across the columns
    stop = _source_top(source, ids[frames]) if source is not None else None
    for k, t in enumerate(frames):
        tris, centre, half = _robot_view(robot, rmesh, qs[t], data, rtop)
        label = f"frame {t}" + (f"  {t / fps:.2f} s" if fps else "")
        sheet.paste(draw_panel(tris, rcam, ROBOT_COLOR, (panel, panel), centre, half, label=label), (k * panel, 0))
        if source is not None:
            stris, scentre, shalf = _source_view(source, int(ids[t]), smesh, 1.0, stop)
            sheet.paste(draw_panel(stris, camera, SOURCE_COLOR, (panel, panel), scentre, shalf), (k * panel, panel))
    return _save_png(sheet, path)


def render_gif(robot, qs: np.ndarray, path: str | Path, fps: float, source=None, source_ids: np.ndarray | None = None,
               stride: int = 1, size: int = 320, camera: Camera = Camera(),
               rmesh: RobotRenderMesh | None = None) -> Path:
    """Animated GIF of the clip (every ``stride``-th frame), the source beside the robot when given;
    each at one scale over the clip (fitted to its highest point)."""
    from PIL import Image

    rmesh = robot_render_mesh(robot) if rmesh is None else rmesh
    data = robot.model.createData()
    smesh = cluster_mesh(source.template, source.faces) if source is not None else None
    ids = np.arange(len(qs)) if source_ids is None else np.asarray(source_ids)
    rcam = _robot_camera(robot, qs, camera, source)
    shown = np.arange(0, len(qs), max(1, int(stride)))
    rtop = _robot_top(robot, rmesh, qs[shown], data)  # one scale for the whole clip: no zooming
    stop = _source_top(source, ids[shown]) if source is not None else None
    images = []
    for t in shown.tolist():
        img = _frame_image(robot, rmesh, qs[t], data, camera, size, source, int(ids[t]), smesh, 1.0,
                           f"{t / fps:.2f} s", rcam, rtop, stop)
        images.append(img.quantize(64, method=Image.Quantize.FASTOCTREE))  # 4.6 ms a frame, median cut 22
    duration = round(1000.0 * max(1, int(stride)) / fps)
    write_with(path, lambda tmp: images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                                                duration=duration, loop=0))
    return Path(path)
