"""Per-frame Stage II targets: barycentric transport of the human points, scaled to the robot.

Human point i lies on template triangle f_i = (v_0, v_1, v_2) with barycentric weights b_i (from the
correspondence).  For posed vertices V_t (V, 3) at frame t:

    s_i(t)  = sum_k b_ik V_t[f_i,k]                                  (world, metres, human size)
    s~_i(t) = c + sigma (s_i(t) - c)                                 (robot size)

with the uniform scale sigma = robot_height / human_height.  The reference scales about the world
origin (``scale_about = "origin"``).  The default here scales about c = (x_p, y_p, 0), the floor point
under the source pelvis at the FIRST frame of the run: z = 0 stays z = 0 (whatever the scale), the
clip starts at the source's own position, and travel distances are scaled with the body (so stride
length and travelled distance stay consistent; a per-frame centre would leave travel unscaled).

Normal targets, mode ``"tpose_offset"`` (reference): for the bound triangle the orthonormal frame

    e1 = unit(v1 - v0),  n = unit((v1 - v0) x (v2 - v0)),  e2 = n x e1,   F = [e1, e2, n]  (3, 3)

gives the triangle's rotation since the T-pose R_i(t) = F_i(t) F_i(T)^T and the target
n*_i(t) = R_i(t) n_robot,T(i): the robot keeps its own T-pose normal and turns it with the human's
local surface.  Mode ``"direct"`` uses n_i(t) itself.  Scaling does not change either.

Everything is vectorised over frames and points; :meth:`TargetMap.chunk` works on one chunk of
posed vertices (T_c, V, 3), so a clip is never held whole.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from umr_pin.errors import InputError
from umr_pin.sources.segments import INDEX

_EPS = 1e-12


def triangle_frames(v0: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
    """Orthonormal frames F = [e1, e2, n] (..., 3, 3) (columns) of triangles with corners (..., 3)."""
    a = v1 - v0
    n = np.cross(a, v2 - v0)
    e1 = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _EPS)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), _EPS)
    e2 = np.cross(n, e1)
    return np.stack([e1, e2, n], axis=-1)


@dataclass(frozen=True)
class FrameTargets:
    """Targets of one chunk of frames.

    Attributes:
        points: (T_c, K, 3) robot-scaled target positions of the selected points (m, world).
        normals: (T_c, K, 3) unit normal targets.
        lowest: (T_c,) z of the lowest scaled source vertex (m) per frame.
        pelvis: (T_c, 3) scaled source pelvis point (mean of the hips-segment points, else of all).
        left: (T_c, 3) source left direction (left hip - right hip; template-fitted yaw when unsegmented).
    """

    points: np.ndarray
    normals: np.ndarray
    lowest: np.ndarray
    pelvis: np.ndarray
    left: np.ndarray


@dataclass(frozen=True)
class TargetMap:
    """Transport of K selected correspondence points from posed source vertices to robot targets.

    Build with :meth:`from_correspondence`.

    Attributes:
        corners: (K, 3) int, template vertex ids of each point's triangle.
        bary: (K, 3) barycentric weights.
        robot_normals: (K, 3) robot T-pose normals (world) of the points.
        frames_T: (K, 3, 3) template triangle frames F_i(T).
        scale: sigma, robot_height / human_height.
        normal_mode: ``"tpose_offset"`` or ``"direct"``.
        pelvis_corners, pelvis_bary: triangles / weights of the points averaged into the pelvis.
        left_corners, left_bary, right_corners, right_bary: the same for the left / right hip
            (left / right UpLeg points); empty for an unsegmented source.
        template: (V, 3) template (used for the yaw fit of unsegmented sources).
        centre: (3,) scale centre c, or ``None`` until :meth:`set_centre` (or the first chunk).
        scale_about: ``"floor_under_pelvis"`` or ``"origin"``.
    """

    corners: np.ndarray
    bary: np.ndarray
    robot_normals: np.ndarray
    frames_T: np.ndarray
    scale: float
    normal_mode: str
    pelvis_corners: np.ndarray
    pelvis_bary: np.ndarray
    left_corners: np.ndarray
    left_bary: np.ndarray
    right_corners: np.ndarray
    right_bary: np.ndarray
    template: np.ndarray = field(repr=False)
    scale_about: str = "floor_under_pelvis"
    _centre: list = field(default_factory=lambda: [None], repr=False)

    @classmethod
    def from_correspondence(cls, corr, faces: np.ndarray, template: np.ndarray, index: np.ndarray,
                            normal_mode: str = "tpose_offset", scale_about: str = "floor_under_pelvis") -> TargetMap:
        """Targets of the correspondence points ``index`` (K,) on a source with ``faces`` / ``template``."""
        faces = np.asarray(faces, dtype=np.int64)
        template = np.asarray(template, dtype=float)
        hf = np.asarray(corr.human_faces, dtype=np.int64)
        if hf.size and (hf.min() < 0 or hf.max() >= len(faces)):
            raise InputError(f"correspondence {str(corr.key)[:12]}: human_faces index triangles outside the "
                             f"source's {len(faces)} faces; the correspondence was built for another template")
        index = np.asarray(index, dtype=np.int64)
        corners = faces[hf[index]]
        bary = np.asarray(corr.human_bary, dtype=float)[index]
        seg = np.asarray(corr.segments, dtype=np.int64)

        def group(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return faces[hf[mask]], np.asarray(corr.human_bary, dtype=float)[mask]

        hips = seg == INDEX["hips"]
        pc, pb = group(hips if hips.any() else np.ones(len(seg), dtype=bool))
        lc, lb = group(seg == INDEX["leftUpLeg"])
        rc, rb = group(seg == INDEX["rightUpLeg"])
        t = template[corners]
        return cls(corners, bary, np.asarray(corr.robot_normals, dtype=float)[index],
                   triangle_frames(t[:, 0], t[:, 1], t[:, 2]), float(corr.scale), normal_mode,
                   pc, pb, lc, lb, rc, rb, template, scale_about)

    def restricted(self, lowest_candidates: np.ndarray) -> tuple[TargetMap, np.ndarray]:
        """This map reading only the vertices it needs: ``(map, vertex_ids)``.

        ``vertex_ids`` (n,) sorted = every corner of the selected, pelvis and hip triangles plus
        ``lowest_candidates`` (vertices among which the lowest posed vertex lies); the returned map's
        :meth:`chunk` takes posed vertices (T, n, 3) of those ids and gives the same targets as this
        map on the whole mesh (``lowest`` over the candidates and corners).
        """
        groups = (self.corners, self.pelvis_corners, self.left_corners, self.right_corners)
        ids = np.unique(np.concatenate([np.asarray(g, dtype=np.int64).ravel() for g in groups]
                                       + [np.asarray(lowest_candidates, dtype=np.int64).ravel()]))
        remap = lambda c: np.searchsorted(ids, np.asarray(c, dtype=np.int64)).reshape(np.shape(c))
        sub = dataclasses.replace(self, corners=remap(self.corners), pelvis_corners=remap(self.pelvis_corners),
                                  left_corners=remap(self.left_corners), right_corners=remap(self.right_corners),
                                  template=self.template[ids], _centre=[self.centre])
        return sub, ids

    # --------------------------------------------------------------------------------- transport
    @staticmethod
    def transport(V: np.ndarray, corners: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """sum_k b_k V[corner_k]: (T, V, 3) -> (T, K, 3) (unscaled)."""
        out = bary[None, :, 0, None] * V[:, corners[:, 0]]
        out += bary[None, :, 1, None] * V[:, corners[:, 1]]
        out += bary[None, :, 2, None] * V[:, corners[:, 2]]
        return out

    @property
    def centre(self) -> np.ndarray | None:
        return self._centre[0]

    def set_centre(self, V0: np.ndarray) -> np.ndarray:
        """Fix the scale centre from the posed vertices (V, 3) of the first frame; returns it."""
        if self.scale_about == "origin":
            c = np.zeros(3)
        else:
            p = self.transport(np.asarray(V0, dtype=float)[None], self.pelvis_corners, self.pelvis_bary)[0].mean(axis=0)
            c = np.array([p[0], p[1], 0.0])
        self._centre[0] = c
        return c

    def reset_centre(self) -> None:
        self._centre[0] = None

    def _scaled(self, x: np.ndarray) -> np.ndarray:
        c = self.centre
        return c + self.scale * (x - c)

    def chunk(self, V: np.ndarray) -> FrameTargets:
        """Targets for posed vertices ``V`` (T_c, V, 3) of consecutive frames (centre fixed on first use)."""
        V = np.asarray(V, dtype=float)
        if V.ndim != 3 or V.shape[2] != 3:
            raise InputError(f"TargetMap.chunk: posed vertices must be (T, V, 3), got {V.shape}")
        if self.centre is None:
            self.set_centre(V[0])
        pts = self._scaled(self.transport(V, self.corners, self.bary))
        c = self.corners
        v0, v1, v2 = V[:, c[:, 0]], V[:, c[:, 1]], V[:, c[:, 2]]
        F = triangle_frames(v0, v1, v2)  # (T, K, 3, 3)
        if self.normal_mode == "direct":
            nrm = F[..., 2]
        else:
            # n* = F(t) F(T)^T n_T: first a = F(T)^T n_T (K, 3), then F(t) a
            a = np.einsum("kji,kj->ki", self.frames_T, self.robot_normals)
            nrm = np.einsum("tkij,kj->tki", F, a)
        lowest = self.centre[2] + self.scale * (V[:, :, 2].min(axis=1) - self.centre[2])
        pelvis = self._scaled(self.transport(V, self.pelvis_corners, self.pelvis_bary).mean(axis=1))
        if len(self.left_corners) and len(self.right_corners):
            left = (self.transport(V, self.left_corners, self.left_bary).mean(axis=1)
                    - self.transport(V, self.right_corners, self.right_bary).mean(axis=1))
        else:
            left = self._fitted_left(V)
        return FrameTargets(pts, nrm, lowest, pelvis, left)

    def _fitted_left(self, V: np.ndarray) -> np.ndarray:
        """Left direction (T, 3) of an unsegmented source: the template's +y turned by the yaw that
        best maps the selected points' horizontal layout in the template onto the frame's (2-D
        Procrustes: yaw = atan2(sum a x b, sum a . b) over centred (x, y) pairs)."""
        a = self.transport(self.template[None], self.corners, self.bary)[0, :, :2]
        a = a - a.mean(axis=0)
        b = self.transport(V, self.corners, self.bary)[:, :, :2]
        b = b - b.mean(axis=1, keepdims=True)
        cos = np.einsum("ki,tki->t", a, b)
        sin = np.einsum("k,tk->t", a[:, 0], b[:, :, 1]) - np.einsum("k,tk->t", a[:, 1], b[:, :, 0])
        yaw = np.arctan2(sin, cos)
        return np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=1)
