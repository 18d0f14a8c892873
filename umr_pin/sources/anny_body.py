"""The Anny body (a free, Apache-2.0 parametric human model) on its ``cmu_mb`` rig, as a surface source.

Anny (``pip install anny``) is used only to *build* a body once per machine and phenotype; the result
is kept in umr-pin's own compact cache (``umr_pin.paths.cache_dir() / "anny"``), and posing from that
cache is plain numpy linear blend skinning, with no torch or anny import.

Frames and transforms
    Everything is in the world frame of :mod:`umr_pin.conventions` (z up, metres).  Anny's own frame
    (z up, body facing -y, left = +x) is rotated once by +90 deg about z, so the body faces +x with its
    left on +y, and shifted so that the T-pose's lowest vertex lies on z = 0 with the Hips head above
    the origin.

    A **bone transform** ``G_b`` is a (4, 4) rigid transform: the world pose of bone ``b``'s frame
    (origin at the bone's head, i.e. the joint it rotates about; axes are Anny's Blender-style bone
    axes, y along the bone).  ``rest_world`` is ``G_b`` in the T-pose (the rig's shipped
    ``cmu_mb_fk/t-pose.json``).  Posing is linear blend skinning from the bind pose (Anny's A-pose
    rest, ``bind_vertices`` and ``bind_world``, both world frame)::

        v_i = sum_b w_ib * (G_b @ inv(bind_world_b)) @ [bind_vertices_i, 1]

    which is exactly what Anny computes, so ``pose(rest_world) == template``.

Local rotations (``pose_local``)
    ``L_b`` (3, 3) is the rotation of bone ``b`` relative to its parent, expressed in **world-aligned
    axes of the T-pose**: with ``dR_b = R_b @ R_b_rest^T`` the world rotation change of bone ``b``
    from the T-pose, ``dR_b = dR_parent @ L_b`` (``dR_root = L_root``).  Identity rotations give the
    T-pose; ``L_LeftArm = Rx(-90 deg)`` lowers the left arm (from +y to -z), whatever Anny's bone axes are.
    The root's head is placed at ``root_translation`` (world, metres); every other head follows its
    parent rigidly: ``h_b = h_p + dR_p @ (h_b_rest - h_p_rest)``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse

from umr_pin.errors import InputError
from umr_pin.io.atomic import save_npz, write_text, write_with
from umr_pin.paths import cache_dir
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources.segments import labels_from_skinning

logger = logging.getLogger(__name__)

#: The rig whose bones carry the CMU MotionBuilder BVH names.
RIG = "cmu_mb"
#: The six phenotype parameters Anny exposes by default, each in [0, 1] (0.5 = average).
PHENOTYPE_KEYS: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")
DEFAULT_PHENOTYPE: dict[str, float] = {k: 0.5 for k in PHENOTYPE_KEYS}
#: Bump when the layout of the compact cache file changes.
CACHE_FORMAT = 1
#: Frames posed per numpy batch (bounds memory: about 1.3 MB per frame).
POSE_BATCH = 64
#: Anny frame (z up, facing -y, left +x) -> world (z up, facing +x, left +y): +90 deg about z.
ANNY_TO_WORLD = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

#: Segment (of :data:`umr_pin.sources.segments.SEGMENTS`) of every cmu_mb bone; upper-arm bones
#: are given as "leftArm"/"rightArm" and split later by :func:`labels_from_skinning`.
BONE_SEGMENTS: dict[str, str] = {
    "Hips": "hips", "LHipJoint": "hips", "RHipJoint": "hips",
    "LowerBack": "torso", "Spine": "torso", "Spine1": "torso",
    "Neck": "head", "Neck1": "head", "Head": "head",
}
for _side, _s in (("Left", "left"), ("Right", "right")):
    _t = "L" if _side == "Left" else "R"
    BONE_SEGMENTS.update({
        f"{_side}UpLeg": f"{_s}UpLeg", f"{_side}Leg": f"{_s}Leg",
        f"{_side}Foot": f"{_s}Foot", f"{_side}ToeBase": f"{_s}Foot",
        f"{_side}Shoulder": f"{_s}Shoulder", f"{_side}Arm": f"{_s}Arm", f"{_side}ForeArm": f"{_s}ForeArm",
        f"{_side}Hand": f"{_s}Hand", f"{_side}FingerBase": f"{_s}Hand", f"{_side}HandFinger1": f"{_s}Hand",
        f"{_t}Thumb": f"{_s}Hand",
    })


def _phenotype(values: Mapping[str, float] | None) -> dict[str, float]:
    """Full phenotype dict (defaults 0.5) after checking names and ranges."""
    out = dict(DEFAULT_PHENOTYPE)
    for key, val in (values or {}).items():
        if key not in out:
            raise InputError(f"Anny phenotype key {key!r} is unknown; expected one of {', '.join(PHENOTYPE_KEYS)}")
        val = float(val)
        if not 0.0 <= val <= 1.0:
            raise InputError(f"Anny phenotype {key!r} = {val} is outside [0, 1]")
        out[key] = round(val, 6)
    return out


def _anny_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("anny")
    except importlib.metadata.PackageNotFoundError:
        return "not-installed"


def _body_dir() -> Path:
    return cache_dir() / "anny"


def _cache_key(version: str, phenotype: Mapping[str, float]) -> str:
    blob = json.dumps({"format": CACHE_FORMAT, "anny": version, "rig": RIG, "phenotype": dict(phenotype)},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


#: A build directory older than this (seconds) belongs to a killed process and is removed.
STALE_BUILD_AGE = 2 * 3600.0


def _remove_stale_builds() -> None:
    """Delete ``anny-build-*`` directories left by killed processes (each can hold 0.8 GB)."""
    now = time.time()
    for d in _body_dir().glob("anny-build-*"):
        with contextlib.suppress(OSError):
            if now - d.stat().st_mtime > STALE_BUILD_AGE:
                logger.info("removing the stale Anny build directory %s", d)
                shutil.rmtree(d, ignore_errors=True)


@contextlib.contextmanager
def _anny_model() -> Iterator[object]:
    """An ``anny.Anny`` cmu_mb model whose one-time build leaves only its compact data behind.

    Anny's first build writes about 0.8 GB under its cache directory, of which only the
    ``build_compact_model_data_*`` file (about 50 MB) is needed to rebuild in under a second.  The
    model is built in a temporary directory seeded with hard links to the kept compact files; new
    compact files are copied (atomically) to ``cache_dir()/anny/anny-data`` and the temporary directory
    is deleted.
    """
    import anny
    from anny import paths as anny_paths

    keep = _body_dir() / "anny-data"
    keep.mkdir(parents=True, exist_ok=True)
    _remove_stale_builds()
    previous = anny_paths.get_anny_cache_path()
    work = Path(tempfile.mkdtemp(prefix="anny-build-", dir=_body_dir()))
    try:
        for f in keep.rglob("build_compact_model_data_*.safetensors"):
            dst = work / f.relative_to(keep)
            dst.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(f, dst)
            except OSError:
                shutil.copy2(f, dst)
        anny_paths.set_anny_cache_path(work)
        if not any(work.rglob("build_compact_model_data_*")):
            logger.info("building the Anny %s rig once (about a minute; later loads take < 1 s)", RIG)
        model = anny.Anny(rig=RIG, pose_parameterization="local-bone", skinning_method="lbs")
        for f in work.rglob("build_compact_model_data_*.safetensors"):
            dst = keep / f.relative_to(work)
            if not dst.exists():  # atomic: a concurrent builder or reader never sees half a file
                write_with(dst, lambda tmp, src=f: shutil.copy2(src, tmp))
        yield model
    finally:
        anny_paths.set_anny_cache_path(previous)
        shutil.rmtree(work, ignore_errors=True)


def _tpose_deltas(bone_names: list[str]) -> np.ndarray:
    """(B, 4, 4) Anny 'local-bone' deltas of the rig's shipped T-pose (Blender XYZ Euler, extrinsic)."""
    import anny
    from scipy.spatial.transform import Rotation

    path = Path(anny.__file__).parent / "data" / "mpfb2" / "poses" / f"{RIG}_fk" / "t-pose.json"
    spec = json.loads(path.read_text())
    deltas = np.tile(np.eye(4), (len(bone_names), 1, 1))
    for name, euler in spec["bone_rotations"].items():
        deltas[bone_names.index(name), :3, :3] = Rotation.from_euler("xyz", euler).as_matrix()
    return deltas


def _build_arrays(phenotype: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Run Anny once for ``phenotype``: bind pose, T-pose and skinning, converted to the world frame."""
    import torch

    with _anny_model() as model:
        names = list(model.bone_labels)
        kw = {k: float(v) for k, v in phenotype.items()}
        deltas = torch.as_tensor(_tpose_deltas(names), dtype=model.dtype)[None]
        with torch.no_grad():
            out = model(pose_parameters=deltas, phenotype_kwargs=kw)
        bind_v = out["rest_vertices"][0].numpy()
        bind_w = out["rest_bone_poses"][0].numpy()
        tpose_v = out["vertices"][0].numpy()
        tpose_w = out["bone_poses"][0].numpy()
        faces = np.asarray(model.get_triangular_faces().numpy(), dtype=np.int64)
        w = model.vertex_bone_weights.numpy()
        idx = model.vertex_bone_indices.numpy().astype(np.int64)
        parents = np.asarray(model.bone_parents, dtype=np.int64)
    C = np.eye(4)
    C[:3, :3] = ANNY_TO_WORLD
    tv = tpose_v @ ANNY_TO_WORLD.T
    hips = ANNY_TO_WORLD @ tpose_w[0, :3, 3]
    C[:3, 3] = [-hips[0], -hips[1], -tv[:, 2].min()]
    return {
        "bind_vertices": bind_v @ ANNY_TO_WORLD.T + C[:3, 3],
        "bind_world": C @ bind_w,
        "rest_world": C @ tpose_w,
        "template": tv + C[:3, 3],
        "faces": faces,
        "weight_values": w, "weight_indices": idx,
        "parents": parents,
        "bone_names": np.array(names),
        "anny_to_world": C,
    }


@dataclass(frozen=True, eq=False)
class AnnyBody:
    """One Anny body (fixed phenotype) on the cmu_mb rig: T-pose template, skinning and rest bones.

    Attributes:
        template: (V, 3) float, metres, world frame: the T-pose, lowest vertex on z = 0, facing +x.
        faces: (F, 3) int64 triangles (counter-clockwise seen from outside).
        weights: (V, B) scipy.sparse CSR skinning weights, rows sum to 1.
        bone_names: (B,) cmu_mb bone names (CMU MotionBuilder BVH names).
        parents: (B,) int parent index of each bone, -1 for the root (Hips).
        rest_world: (B, 4, 4) T-pose bone transforms, world frame (see module docstring).
        bind_vertices: (V, 3) Anny's A-pose rest vertices, world frame (skinning source).
        bind_world: (B, 4, 4) A-pose bone transforms, world frame.
        phenotype: the six phenotype values in [0, 1].
        anny_to_world: (4, 4) rigid transform from Anny's output frame to the world frame.
        anny_version: the anny package version the cache was built with.
    """

    template: np.ndarray
    faces: np.ndarray
    weights: scipy.sparse.csr_matrix
    bone_names: tuple[str, ...]
    parents: np.ndarray
    rest_world: np.ndarray
    bind_vertices: np.ndarray
    bind_world: np.ndarray
    phenotype: dict
    anny_to_world: np.ndarray
    anny_version: str

    # ------------------------------------------------------------------ construction
    @classmethod
    def load(cls, phenotype: Mapping[str, float] | None = None, cache: bool = True) -> AnnyBody:
        """The body for ``phenotype`` (dict of :data:`PHENOTYPE_KEYS`, missing keys 0.5).

        With ``cache`` the compact body file ``cache_dir()/anny/cmu_mb_<key>.npz`` (key = hash of
        anny version, rig, phenotype and cache format) is read when present (no anny import, well
        under 1 s) and written after a build.  Without it the body is always rebuilt through Anny.
        """
        pheno = _phenotype(phenotype)
        version = _anny_version()
        path = _body_dir() / f"{RIG}_{_cache_key(version, pheno)}.npz"
        if cache and path.exists():
            return cls._from_npz(path)
        if version == "not-installed":
            raise InputError(f"the Anny body cache {path} is missing and the 'anny' package is not installed; "
                             "install it with `pip install anny`")
        arrays = _build_arrays(pheno)
        meta = json.dumps({"format": CACHE_FORMAT, "anny": version, "rig": RIG, "phenotype": pheno})
        if cache:
            save_npz(path, meta=np.array(meta), **arrays)
            logger.info("cached the Anny body in %s", path)
        return cls._from_arrays(arrays, meta)

    @classmethod
    def for_height(cls, height: float, phenotype: Mapping[str, float] | None = None,
                   cache: bool = True) -> AnnyBody:
        """The body whose T-pose stands ``height`` metres tall (template z extent), fitted by the
        ``height`` phenotype (others from ``phenotype``, default 0.5).

        Anny's height phenotype alone spans about 1.12-2.13 m at the average phenotype.  The fitted
        value is remembered in a small alias file, so a repeated call needs no anny import.
        """
        height = float(height)
        base = _phenotype(phenotype)
        version = _anny_version()
        alias = _body_dir() / f"{RIG}_height_{_cache_key(version, base)}_{height:.4f}.json"
        if cache and alias.exists():
            return cls.load(json.loads(alias.read_text()), cache=True)
        value = _fit_height(height, base)
        pheno = dict(base, height=value)
        body = cls.load(pheno, cache=cache)
        if cache:
            write_text(alias, json.dumps(body.phenotype))
        return body

    @classmethod
    def _from_npz(cls, path: Path) -> AnnyBody:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        return cls._from_arrays(arrays, str(arrays.pop("meta")))

    @classmethod
    def _from_arrays(cls, a: Mapping[str, np.ndarray], meta: str) -> AnnyBody:
        info = json.loads(meta)
        V, K = a["weight_indices"].shape
        B = len(a["bone_names"])
        if np.any(a["parents"][1:] >= np.arange(1, B)) or a["parents"][0] != -1:
            raise InputError("the Anny body cache lists a bone before its parent; delete cache_dir()/anny and rebuild")
        rows = np.repeat(np.arange(V), K)
        W = scipy.sparse.csr_matrix((a["weight_values"].reshape(-1), (rows, a["weight_indices"].reshape(-1))),
                                    shape=(V, B))
        W.sum_duplicates()
        W.eliminate_zeros()
        return cls(template=np.asarray(a["template"], float), faces=np.asarray(a["faces"], np.int64),
                   weights=W, bone_names=tuple(str(n) for n in a["bone_names"]),
                   parents=np.asarray(a["parents"], np.int64), rest_world=np.asarray(a["rest_world"], float),
                   bind_vertices=np.asarray(a["bind_vertices"], float), bind_world=np.asarray(a["bind_world"], float),
                   phenotype=dict(info["phenotype"]), anny_to_world=np.asarray(a["anny_to_world"], float),
                   anny_version=str(info["anny"]))

    # ------------------------------------------------------------------ properties
    @property
    def n_bones(self) -> int:
        return len(self.bone_names)

    @property
    def height(self) -> float:
        """Standing height of the T-pose template (z extent), metres."""
        return float(np.ptp(self.template[:, 2]))

    def bone_index(self, name: str) -> int:
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise InputError(f"bone {name!r} is not a bone of the Anny {RIG} rig") from None

    def segment_labels(self) -> np.ndarray:
        """(V,) int64 labels into :data:`umr_pin.sources.segments.SEGMENTS` (strongest skinning bone,
        upper arm split by lateral distance in the T-pose)."""
        return labels_from_skinning(self.weights, [BONE_SEGMENTS[n] for n in self.bone_names], self.template)

    def provenance(self) -> dict:
        """Body-model settings to store with a motion."""
        return {"body_model": "anny", "anny_version": self.anny_version, "rig": RIG,
                "phenotype": dict(self.phenotype)}

    # ------------------------------------------------------------------ kinematics
    def forward_kinematics(self, local_rotations: np.ndarray, root_translation: np.ndarray) -> np.ndarray:
        """World bone transforms (T, B, 4, 4) from local rotations (see module docstring).

        Args:
            local_rotations: (T, B, 3, 3) rotations ``L_b`` in world-aligned T-pose axes.
            root_translation: (T, 3) world position of the root (Hips) head, metres.
        """
        L = np.asarray(local_rotations, dtype=float)
        p = np.asarray(root_translation, dtype=float)
        B = self.n_bones
        if L.ndim != 4 or L.shape[1:] != (B, 3, 3):
            raise InputError(f"local_rotations must be (T, {B}, 3, 3), got {L.shape}")
        if p.shape != (L.shape[0], 3):
            raise InputError(f"root_translation must be ({L.shape[0]}, 3), got {p.shape}")
        T = L.shape[0]
        dR = np.empty_like(L)
        heads = np.empty((T, B, 3))
        rest_h = self.rest_world[:, :3, 3]
        for b in range(B):  # parents come before children in the cmu_mb bone order
            par = self.parents[b]
            if par < 0:
                dR[:, b] = L[:, b]
                heads[:, b] = p
            else:
                dR[:, b] = dR[:, par] @ L[:, b]
                heads[:, b] = heads[:, par] + dR[:, par] @ (rest_h[b] - rest_h[par])
        G = np.zeros((T, B, 4, 4))
        G[..., :3, :3] = dR @ self.rest_world[None, :, :3, :3]
        G[..., :3, 3] = heads
        G[..., 3, 3] = 1.0
        return G

    def world_rotation_changes(self, world_bone_transforms: np.ndarray) -> np.ndarray:
        """(T, B, 3, 3) ``dR_b = R_b @ R_b_rest^T`` of world bone transforms (T, B, 4, 4)."""
        G = np.asarray(world_bone_transforms, dtype=float)
        return G[..., :3, :3] @ np.swapaxes(self.rest_world[:, :3, :3], -1, -2)

    def joint_positions(self, local_rotations: np.ndarray, root_translation: np.ndarray) -> np.ndarray:
        """(T, B, 3) world positions of the bone heads (joints), metres, for ``pose_local`` inputs."""
        return self.forward_kinematics(local_rotations, root_translation)[..., :3, 3]

    # ------------------------------------------------------------------ skinning
    def pose(self, world_bone_transforms: np.ndarray, vertex_ids: np.ndarray | None = None) -> np.ndarray:
        """Posed vertices (T, V, 3), metres, world frame, by linear blend skinning.

        ``v_i = sum_b w_ib (G_b inv(bind_b)) [bind_vertices_i; 1]`` with ``G`` (T, B, 4, 4) the world
        bone transforms (see module docstring); ``pose(rest_world[None])[0] == template``.
        ``vertex_ids`` (n,) poses only those vertices (T, n, 3).  Computed in batches of
        :data:`POSE_BATCH` frames as one sparse-times-dense product each.
        """
        G = np.asarray(world_bone_transforms, dtype=float)
        B = self.n_bones
        if G.ndim != 4 or G.shape[1:] != (B, 4, 4):
            raise InputError(f"world bone transforms must be (T, {B}, 4, 4), got {G.shape}")
        bind_inv = np.linalg.inv(self.bind_world)
        W, x = self.weights, self.bind_vertices
        if vertex_ids is not None:
            W, x = W[vertex_ids], x[vertex_ids]
        out = np.empty((G.shape[0], len(x), 3))
        for s in range(0, G.shape[0], POSE_BATCH):
            A = (G[s:s + POSE_BATCH] @ bind_inv)[..., :3, :]           # (t, B, 3, 4)
            t = A.shape[0]
            M = W @ A.transpose(1, 0, 2, 3).reshape(B, -1)             # (V, t*12)
            M = M.reshape(len(x), t, 3, 4)
            out[s:s + t] = (np.einsum("vtij,vj->tvi", M[..., :3], x) + M[..., 3].transpose(1, 0, 2))
        return out

    def pose_local(self, local_rotations: np.ndarray, root_translation: np.ndarray,
                   vertex_ids: np.ndarray | None = None) -> np.ndarray:
        """Posed vertices (T, V, 3) from local rotations (T, B, 3, 3) and root translations (T, 3)."""
        return self.pose(self.forward_kinematics(local_rotations, root_translation), vertex_ids)

    def hull_vertex_ids(self) -> np.ndarray:
        """Indices of the vertices on the convex hull of each bone's region (vertices grouped by their
        strongest bone, bind pose): about a fifth of the mesh.  A rigidly moving region's lowest point
        is one of its hull vertices, so these find a posed mesh's lowest point (blending near joints
        moves it by at most a few millimetres in extreme poses).  Computed once per body (about 0.2 s)."""
        return self._hull_vertex_ids

    @functools.cached_property
    def _hull_vertex_ids(self) -> np.ndarray:
        from scipy.spatial import ConvexHull

        strongest = np.asarray(self.weights.argmax(axis=1)).ravel()
        ids = []
        for b in np.unique(strongest):
            group = np.flatnonzero(strongest == b)
            ids.append(group if len(group) < 5 else group[ConvexHull(self.bind_vertices[group]).vertices])
        out = np.unique(np.concatenate(ids))
        out.setflags(write=False)  # shared by every caller
        return out

    def rest_local(self, n_frames: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Identity local rotations (T, B, 3, 3) and the T-pose root translation (T, 3)."""
        L = np.tile(np.eye(3), (n_frames, self.n_bones, 1, 1))
        return L, np.tile(self.rest_world[0, :3, 3], (n_frames, 1))


def _fit_height(height: float, base: Mapping[str, float], tol: float = 1e-5) -> float:
    """The ``height`` phenotype value giving a T-pose of ``height`` metres (bisection on Anny)."""
    import torch

    with _anny_model() as model:
        deltas = torch.as_tensor(_tpose_deltas(list(model.bone_labels)), dtype=model.dtype)[None]

        def tall(h: float) -> float:
            kw = {k: float(v) for k, v in dict(base, height=h).items()}
            with torch.no_grad():
                z = model(pose_parameters=deltas, phenotype_kwargs=kw)["vertices"][0, :, 2]
            return float(z.max() - z.min())

        lo, hi = 0.0, 1.0
        h_lo, h_hi = tall(lo), tall(hi)
        if not h_lo <= height <= h_hi:
            raise InputError(f"body height {height:.3f} m is outside the Anny range "
                             f"{h_lo:.3f}-{h_hi:.3f} m for this phenotype")
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if tall(mid) < height:
                lo = mid
            else:
                hi = mid
            if hi - lo < tol:
                break
    return 0.5 * (lo + hi)


#: ``drive(frame_ids) -> (local_rotations (n, B, 3, 3), root_translation (n, 3))`` of those frames.
DriveFn = Callable[[np.ndarray], "tuple[np.ndarray, np.ndarray]"]


def anny_surface_motion(body: AnnyBody, local_rotations: np.ndarray, root_translation: np.ndarray,
                        fps: float, provenance: Mapping | None = None) -> SurfaceMotion:
    """A :class:`SurfaceMotion` that poses ``body`` on demand, chunk by chunk.

    Args:
        body: the Anny body.
        local_rotations: (T, B, 3, 3) local rotations (world-aligned T-pose axes, module docstring).
        root_translation: (T, 3) root (Hips head) positions, world frame, metres.
        fps: frames per second.
        provenance: where the motion came from (``path``, ``format`` ...); body settings are added.
            Without a ``hash``, the hash is the content's: sha256 of the rotations, the root
            translations, the fps and the body's rest vertices (first 16 hex digits), so an edited
            built-in clip never matches results made from the old one.
    """
    L = np.asarray(local_rotations, dtype=float)
    p = np.asarray(root_translation, dtype=float)
    if L.ndim != 4 or L.shape[1:] != (body.n_bones, 3, 3) or p.shape != (L.shape[0], 3):
        raise InputError(f"local_rotations must be (T, {body.n_bones}, 3, 3) and root_translation (T, 3); "
                         f"got {L.shape} and {p.shape}")
    prov = dict(provenance or {})
    if "hash" not in prov:
        h = hashlib.sha256()
        for a in (L, p, np.array([fps], dtype=float), np.asarray(body.template, dtype=float)):
            h.update(np.ascontiguousarray(a).tobytes())
        prov["hash"] = h.hexdigest()[:16]
    return lazy_anny_surface_motion(body, lambda ids: (L[ids], p[ids]), len(L), fps, prov)


def lazy_anny_surface_motion(body: AnnyBody, drive: DriveFn, n_frames: int, fps: float,
                             provenance: Mapping | None = None) -> SurfaceMotion:
    """Like :func:`anny_surface_motion`, with the pose of each requested chunk computed by ``drive``
    (so a long clip's rotations need not sit in memory either)."""
    prov = dict(provenance or {})
    prov.setdefault("format", "anny")
    prov.update(body.provenance())

    def pose_fn(ids: np.ndarray) -> np.ndarray:
        return body.pose_local(*drive(ids))

    def subset_pose_fn(ids: np.ndarray, vertex_ids: np.ndarray) -> np.ndarray:
        return body.pose_local(*drive(ids), vertex_ids)

    def joints_fn(ids: np.ndarray) -> np.ndarray:
        return body.joint_positions(*drive(ids))

    return SurfaceMotion(template=body.template, faces=body.faces, segments=body.segment_labels(),
                         fps=float(fps), n_frames=int(n_frames), pose_fn=pose_fn, provenance=prov,
                         joints_fn=joints_fn, joint_names=body.bone_names, subset_pose_fn=subset_pose_fn,
                         lowest_candidates=body.hull_vertex_ids)


__all__ = ["BONE_SEGMENTS", "DEFAULT_PHENOTYPE", "PHENOTYPE_KEYS", "RIG", "AnnyBody", "anny_surface_motion",
           "lazy_anny_surface_motion"]
