"""SMPL-X source: a user-supplied SMPL-X model posed in numpy, driven by an AMASS-style motion file.

SMPL-X model files are licensed (https://smpl-x.is.tue.mpg.de, registration required) and are not
shipped; users pass ``--smplx-model PATH`` (``SMPLX_NEUTRAL.npz|pkl`` or a folder holding
``SMPLX_<GENDER>.npz|pkl``).  The ``smplx`` package is not needed: :class:`SmplxModel` implements the
same linear blend skinning (LBS).

Model (SMPL-X canonical frame: x = body left, y = up, z = forward, metres), for one frame::

    v_shaped = v_template + shapedirs . betas + exprdirs . expression               (V, 3)
    J        = J_regressor @ v_shaped                                              (55, 3)
    R_j      = exp([theta_j]_x)        axis-angle theta (55, 3) -> rotations       (55, 3, 3)
    v_posed  = v_shaped + reshape(posedirs^T . vec(R_1..54 - I), (V, 3))           pose blend shapes
    G_j      = G_parent(j) . [R_j | J_j - J_parent(j)]     (root: [R_0 | J_0])      world bone frames
    A_j      = G_j . [I | -J_j]                             (rest joint removed)
    v        = sum_j weights[v, j] . A_j . [v_posed; 1] + transl                    (V, 3)
    joints   = translation of G_j + transl                                         (55, 3)

Pose vector layout (165 = 55 x 3, SMPL-X joint order): root 0:3, body 3:66 (21 joints), jaw 66:69,
left eye 69:72, right eye 72:75, left hand 75:120, right hand 120:165 (15 joints each).  Hands use the
flat hand mean (as ``smplx.SMPLX(flat_hand_mean=True, use_pca=False)``): a zero hand pose is a flat
hand.  Unlike the reference (which always zeroes them), the motion's own hand poses are used.

World frame of the resulting :class:`SurfaceMotion` (:mod:`umr_pin.conventions`): the motion's up axis
(y or z) is turned to +z, the whole clip is turned about z so the body faces +x at frame 0, moved so the
frame-0 pelvis is above the origin, and shifted so the lowest surface point over the whole clip lies on
z = 0 (one streaming pass over the clip at load time).  The template is the zero pose with the clip's
betas, facing +x, pelvis above the origin, standing on z = 0.

Security: ``.pkl`` model files are read with a restricted unpickler that builds only numpy arrays,
scipy sparse matrices and plain containers, and refuses anything else (a pickle can run code).  ``.npz``
files are read without pickle; a member stored as a pickled object goes through the same unpickler.
``chumpy.ch.Ch`` arrays (old SMPL-family pickles) are read as inert state without chumpy.

Cost (``scripts/bench_smplx.py``, full-size model, one BLAS thread): about 3 ms CPU per posed frame
and 1 ms per frame for the grounding pass, so a 10-minute clip at 120 fps spends about 70 s CPU in
:func:`smplx_surface_motion` before its first frame is posed.
"""

from __future__ import annotations

import hashlib
import io
import logging
import pickle
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse
from scipy.spatial.transform import Rotation

from umr_pin.conventions import UP, yup_to_zup
from umr_pin.errors import InputError
from umr_pin.io.readers import _RestrictedUnpickler as _DataUnpickler
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources.segments import labels_from_skinning

__all__ = ["JOINT_NAMES", "JOINT_SEGMENTS", "PARENTS", "SMPLX_URL", "SmplxModel", "SmplxMotion", "detect_up",
           "load_pickle", "load_smplx_motion", "read_npz", "resolve_model_file", "smplx_surface_motion"]

log = logging.getLogger(__name__)

#: Where users obtain the model files.
SMPLX_URL = "https://smpl-x.is.tue.mpg.de"

#: The 55 SMPL-X joints, in model order.
JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "jaw", "left_eye_smplhf",
    "right_eye_smplhf",
) + tuple(f"{side}_{finger}{k}" for side in ("left", "right")
          for finger in ("index", "middle", "pinky", "ring", "thumb") for k in (1, 2, 3))

#: Parent of every joint in the official SMPL-X ``kintree_table`` (root: -1).
PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
)

N_JOINTS = 55
N_BODY_JOINTS = 21
N_HAND_JOINTS = 15
#: Shape coefficients of a full SMPL-X model before the expression coefficients start (smplx's
#: ``SHAPE_SPACE_DIM``); older files with fewer columns hold 10 shape + the rest expression.
SHAPE_SPACE_DIM = 300
LEGACY_SHAPE_DIM = 10
#: Frame rate assumed when the motion file has none.
DEFAULT_FPS = 30.0
#: Frames whose pose blend shapes are formed in one product (see :meth:`SmplxModel.pose`).
BLEND_BATCH = 128
#: Frames skinned together (bounds the (V, T, 12) buffer: 32 MB at 32 frames of SMPL-X).
SKIN_BATCH = 32
#: Skinning weights with at most this share of non-zeros are blended as a sparse matrix.
SPARSE_SKINNING_DENSITY = 0.3
#: A motion's up axis is detected when the mean body up vector is within ~45 deg of +y or +z.
UP_DETECT_COS = 0.7
#: Below this horizontal length of the body's forward axis, facing is taken from its left axis.
FACING_MIN_HORIZONTAL = 0.2


def _joint_segments() -> tuple[str, ...]:
    """Segment of every SMPL-X joint's skinned region (bone -> segment of the 19-segment schema)."""
    seg = {"pelvis": "hips", "spine1": "torso", "spine2": "torso", "spine3": "torso",
           "neck": "head", "head": "head", "jaw": "head",
           "left_eye_smplhf": "head", "right_eye_smplhf": "head"}
    for side in ("left", "right"):
        seg.update({
            f"{side}_hip": f"{side}UpLeg", f"{side}_knee": f"{side}Leg",
            f"{side}_ankle": f"{side}Foot", f"{side}_foot": f"{side}Foot",
            f"{side}_collar": f"{side}Shoulder", f"{side}_shoulder": f"{side}Arm",
            f"{side}_elbow": f"{side}ForeArm", f"{side}_wrist": f"{side}Hand",
        })
    return tuple(seg.get(name, f"{name.split('_')[0]}Hand") for name in JOINT_NAMES)


#: Segment name of every joint, for :func:`umr_pin.sources.segments.labels_from_skinning`
#: (shoulder joints give "Arm"; the helper splits off the proximal "UpperArm").
JOINT_SEGMENTS: tuple[str, ...] = _joint_segments()

#: SMPL-X canonical (x left, y up, z forward) to world (x forward, y left, z up): p_w = M p.
CANONICAL_TO_WORLD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


# --------------------------------------------------------------------------------------------------
# Safe reading of pickles and npz members
# --------------------------------------------------------------------------------------------------

class _ChumpyArray:
    """Inert stand-in for a pickled ``chumpy.ch.Ch``: keeps the state, whose ``x`` is the array."""

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def to_array(self) -> np.ndarray:
        state = getattr(self, "state", None)
        if isinstance(state, dict) and "x" in state:
            return np.asarray(state["x"])
        raise InputError("a chumpy object in the pickle holds no array 'x'; use the chumpy-free model file")


_SPARSE_MODULES = {"scipy.sparse", "scipy.sparse.csc", "scipy.sparse._csc", "scipy.sparse.csr",
                   "scipy.sparse._csr", "scipy.sparse.coo", "scipy.sparse._coo"}
_SPARSE_NAMES = {"csc_matrix", "csr_matrix", "coo_matrix", "csc_array", "csr_array", "coo_array"}


def _model_global(module: str, name: str) -> Any:
    """Globals a model pickle needs beyond the plain numpy data of :mod:`umr_pin.io.readers`, else ``None``."""
    import copyreg

    if module in _SPARSE_MODULES and name in _SPARSE_NAMES:
        return getattr(scipy.sparse, name)
    if module in ("copy_reg", "copyreg") and name == "_reconstructor":  # Python 2 new-style objects
        return copyreg._reconstructor
    if module in ("__builtin__", "builtins") and name == "object":
        return object
    if module == "chumpy.ch" and name == "Ch":
        return _ChumpyArray
    return None


class _RestrictedUnpickler(_DataUnpickler):
    """The project's numpy-only unpickler (:mod:`umr_pin.io.readers`) plus scipy sparse matrices and
    an inert reading of chumpy arrays; latin-1 decoding of Python 2 strings."""

    def __init__(self, file, source: str) -> None:
        super().__init__(file, encoding="latin1")
        self._source = source

    def find_class(self, module: str, name: str) -> Any:
        obj = _model_global(module, name)
        if obj is not None:
            return obj
        if module.split(".")[0] == "chumpy":
            raise InputError(f"{self._source}: holds chumpy object '{module}.{name}', which is not read without "
                             "chumpy; use the .npz model file (or a chumpy-free .pkl) from " + SMPLX_URL)
        try:
            return super().find_class(module, name)
        except pickle.UnpicklingError:
            raise InputError(f"{self._source}: refusing to unpickle '{module}.{name}'; a model pickle may hold "
                             "only numpy arrays, scipy sparse matrices and plain containers") from None


def _unchumpy(obj: Any) -> Any:
    if isinstance(obj, _ChumpyArray):
        return obj.to_array()
    if isinstance(obj, dict):
        return {k: _unchumpy(v) for k, v in obj.items()}
    return obj


def load_pickle(path: str | Path) -> Any:
    """Read a (Python 2 or 3) pickle of numpy / scipy-sparse data with the restricted unpickler.

    Raises:
        InputError: when the pickle references anything else (e.g. ``os.system``) or is corrupt.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        try:
            return _unchumpy(_RestrictedUnpickler(fh, str(path)).load())
        except InputError:
            raise
        except Exception as exc:  # corrupt or truncated pickle
            raise InputError(f"{path}: cannot read the pickle ({exc}); expected an SMPL-X model file") from exc


def _read_npz_member(zf: zipfile.ZipFile, key: str, source: str) -> np.ndarray:
    """One array of an npz without numpy's pickle path: object members use the restricted unpickler."""
    with zf.open(key + ".npy") as raw:
        fh = io.BufferedReader(raw)
        version = np.lib.format.read_magic(fh)
        reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = reader(fh)
        if dtype.hasobject:
            value = _unchumpy(_RestrictedUnpickler(fh, f"{source}['{key}']").load())
            return np.asarray(value, dtype=object) if not hasattr(value, "shape") else value
        count = int(np.prod(shape))
        data = np.frombuffer(fh.read(count * dtype.itemsize), dtype=dtype, count=count)
        return data.reshape(shape, order="F" if fortran else "C")


def read_npz(path: str | Path, keys: list[str] | None = None) -> dict[str, Any]:
    """Arrays of an ``.npz`` file (all, or only ``keys`` that exist), never running untrusted pickles."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            present = [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
            wanted = present if keys is None else [k for k in keys if k in present]
            return {k: _read_npz_member(zf, k, str(path)) for k in wanted}
    except (zipfile.BadZipFile, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from exc


def _rebuild_sparse(a: Any) -> Any:
    """A fresh CSR copy of an unpickled scipy sparse matrix (old pickles can miss newer attributes)."""
    d = getattr(a, "__dict__", {})
    if {"data", "indices", "indptr", "_shape"} <= set(d):
        cls = scipy.sparse.csc_matrix if getattr(a, "format", "csc") == "csc" else scipy.sparse.csr_matrix
        return cls((np.asarray(d["data"]), np.asarray(d["indices"]), np.asarray(d["indptr"])),
                   shape=tuple(d["_shape"])).tocsr()
    return a.tocsr()


def _as_dense(a: Any) -> np.ndarray:
    if hasattr(a, "toarray"):
        return np.asarray(_rebuild_sparse(a).toarray())
    return np.asarray(a)


def _scalar_str(v: Any) -> str:
    v = np.asarray(v).reshape(-1)[0] if np.asarray(v).size else ""
    if isinstance(v, bytes):
        v = v.decode("utf-8", "replace")
    return str(v).strip().lower()


# --------------------------------------------------------------------------------------------------
# The body model
# --------------------------------------------------------------------------------------------------

def resolve_model_file(path: str | Path, gender: str = "neutral") -> Path:
    """The SMPL-X model file for ``path``: the file itself, or ``SMPLX_<GENDER>.npz|pkl`` inside a folder
    (or its ``smplx/`` sub-folder, the layout of the ``smplx`` package).

    Raises:
        InputError: naming the file needed and where to get it.
    """
    p = Path(path).expanduser()
    stem = f"SMPLX_{gender.upper()}"
    how = (f"download the SMPL-X model from {SMPLX_URL} (registration required) and pass the file or its folder "
           "with --smplx-model PATH")
    if p.is_file():
        return p
    if p.is_dir():
        for folder in (p, p / "smplx"):
            for ext in ("npz", "pkl"):
                if (folder / f"{stem}.{ext}").is_file():
                    return folder / f"{stem}.{ext}"
        raise InputError(f"SMPL-X model folder {p} holds no {stem}.npz or {stem}.pkl; {how}")
    raise InputError(f"SMPL-X model {p} does not exist (expected {stem}.npz or {stem}.pkl); {how}")


_REQUIRED_KEYS = ("v_template", "f", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table")


@dataclass(frozen=True, eq=False)
class SmplxModel:
    """An SMPL-X body model (canonical frame: x left, y up, z forward; metres).

    Attributes:
        v_template: (V, 3) float rest vertices.
        faces: (F, 3) int64 triangles.
        shapedirs: (V, 3, S) float shape blend shapes (S = :attr:`n_betas`).
        exprdirs: (V, 3, E) float expression blend shapes.
        posedirs: (54 * 9, V * 3) float pose blend shapes (rows: joints 1..54, row-major (R - I)).
        J_regressor: (55, V) float joint regressor (dense or scipy sparse CSR).
        weights: (V, 55) float skinning weights.
        parents: (55,) int64 parent joint (root -1), parents[j] < j.
        hands_components: (2, 45, 45) PCA hand bases (left, right) or ``None``.
        path: the model file.
        gender: "neutral", "male", "female" (from the file name) or "unknown".
    """

    v_template: np.ndarray
    faces: np.ndarray
    shapedirs: np.ndarray
    exprdirs: np.ndarray
    posedirs: np.ndarray
    J_regressor: Any
    weights: np.ndarray
    parents: np.ndarray
    hands_components: np.ndarray | None = None
    path: Path | None = None
    gender: str = "unknown"
    _skinning: Any = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # skinning weights as CSR when sparse enough (the official files: a few bones per vertex)
        dense = np.count_nonzero(self.weights) > SPARSE_SKINNING_DENSITY * self.weights.size
        object.__setattr__(self, "_skinning", self.weights if dense else scipy.sparse.csr_matrix(self.weights))

    # ---------------------------------------------------------------- loading
    @classmethod
    def load(cls, path: str | Path, gender: str = "neutral") -> SmplxModel:
        """Load ``SMPLX_*.npz`` / ``.pkl`` (or ``SMPLX_<GENDER>`` from a folder).

        Raises:
            InputError: missing file (naming it and where to get it), missing key, wrong shape.
        """
        file = resolve_model_file(path, gender)
        if file.suffix.lower() == ".pkl":
            data = load_pickle(file)
            if not isinstance(data, dict):
                raise InputError(f"{file}: expected a pickled dict of model arrays, got {type(data).__name__}")
        elif file.suffix.lower() == ".npz":
            data = read_npz(file, list(_REQUIRED_KEYS) + ["hands_componentsl", "hands_componentsr"])
        else:
            raise InputError(f"SMPL-X model {file}: expected a .npz or .pkl file")
        for key in _REQUIRED_KEYS:
            if key not in data:
                raise InputError(f"SMPL-X model {file} has no key '{key}'; expected the official SMPL-X file "
                                 f"(keys {', '.join(_REQUIRED_KEYS)})")
        name_gender = file.stem.split("_")[-1].lower()
        return cls._from_arrays(data, file, name_gender if name_gender in ("neutral", "male", "female")
                                else "unknown")

    @classmethod
    def _from_arrays(cls, data: dict, file: Path, gender: str) -> SmplxModel:
        def bad(key: str, expected: str, got: Any) -> InputError:
            return InputError(f"SMPL-X model {file}: '{key}' must be {expected}, got shape {np.shape(got)}")

        v_template = np.asarray(_as_dense(data["v_template"]), dtype=float)
        if v_template.ndim != 2 or v_template.shape[1] != 3:
            raise bad("v_template", "(V, 3)", v_template)
        n_v = len(v_template)
        faces = np.asarray(_as_dense(data["f"])).astype(np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= n_v:
            raise bad("f", f"(F, 3) indices below {n_v}", faces)
        kintree = np.asarray(_as_dense(data["kintree_table"])).astype(np.int64)
        if kintree.ndim != 2 or kintree.shape != (2, N_JOINTS):
            raise InputError(f"SMPL-X model {file}: 'kintree_table' must be (2, {N_JOINTS}) (the 55-joint SMPL-X "
                             f"tree; SMPL and SMPL+H models are not supported), got {kintree.shape}")
        parents = kintree[0].copy()
        parents[0] = -1  # stored as -1 or as uint32 4294967295
        if np.any(parents[1:] >= np.arange(1, N_JOINTS)) or np.any(parents[1:] < 0):
            raise InputError(f"SMPL-X model {file}: 'kintree_table' parents must precede their children")
        weights = np.asarray(_as_dense(data["weights"]), dtype=float)
        if weights.shape != (n_v, N_JOINTS):
            raise bad("weights", f"({n_v}, {N_JOINTS})", weights)
        jreg = data["J_regressor"]
        if hasattr(jreg, "tocsr"):
            jreg = _rebuild_sparse(jreg).astype(float)
        else:
            jreg = np.asarray(jreg, dtype=float)
        if jreg.shape != (N_JOINTS, n_v):
            raise bad("J_regressor", f"({N_JOINTS}, {n_v})", jreg)
        n_pose = (N_JOINTS - 1) * 9
        posedirs = np.asarray(_as_dense(data["posedirs"]), dtype=float)
        if posedirs.shape == (n_v, 3, n_pose):
            posedirs = posedirs.reshape(n_v * 3, n_pose).T
        elif posedirs.shape == (n_v * 3, n_pose):
            posedirs = posedirs.T
        elif posedirs.shape != (n_pose, n_v * 3):
            raise bad("posedirs", f"({n_v}, 3, {n_pose}) or ({n_pose}, {n_v * 3})", posedirs)
        shapedirs = np.asarray(_as_dense(data["shapedirs"]), dtype=float)
        if shapedirs.ndim != 3 or shapedirs.shape[:2] != (n_v, 3):
            raise bad("shapedirs", f"({n_v}, 3, S)", shapedirs)
        n_cols = shapedirs.shape[2]
        n_shape = SHAPE_SPACE_DIM if n_cols >= SHAPE_SPACE_DIM else min(n_cols, LEGACY_SHAPE_DIM)
        hands = None
        if "hands_componentsl" in data and "hands_componentsr" in data:
            hands = np.stack([np.asarray(_as_dense(data["hands_componentsl"]), dtype=float),
                              np.asarray(_as_dense(data["hands_componentsr"]), dtype=float)])
            if hands.shape[1:] != (3 * N_HAND_JOINTS, 3 * N_HAND_JOINTS):
                raise bad("hands_componentsl/r", "(45, 45)", hands[0])
        for key, arr in (("v_template", v_template), ("weights", weights), ("posedirs", posedirs),
                         ("shapedirs", shapedirs)):
            if not np.isfinite(arr).all():
                raise InputError(f"SMPL-X model {file}: '{key}' holds NaN or infinite values")
        return cls(v_template=v_template, faces=faces, shapedirs=np.ascontiguousarray(shapedirs[:, :, :n_shape]),
                   exprdirs=np.ascontiguousarray(shapedirs[:, :, n_shape:]), posedirs=np.ascontiguousarray(posedirs),
                   J_regressor=jreg, weights=weights, parents=parents, hands_components=hands, path=file,
                   gender=gender)

    # ---------------------------------------------------------------- sizes
    @property
    def n_vertices(self) -> int:
        return len(self.v_template)

    @property
    def n_betas(self) -> int:
        """Number of shape coefficients the model holds."""
        return int(self.shapedirs.shape[2])

    @property
    def n_expression(self) -> int:
        return int(self.exprdirs.shape[2])

    # ---------------------------------------------------------------- math
    def fit_coefficients(self, values: np.ndarray | None, count: int, what: str) -> np.ndarray:
        """Pad with zeros or truncate (..., n) coefficients to (..., count); truncation is logged."""
        if values is None:
            return np.zeros(count)
        values = np.asarray(values, dtype=float)
        n = values.shape[-1]
        if n > count:
            dropped = values[..., count:]
            if np.any(dropped != 0):
                log.warning("%d %s given, the SMPL-X model %s holds %d; the extra non-zero ones are ignored",
                            n, what, self.path, count)
            return values[..., :count]
        if n < count:
            pad = np.zeros(values.shape[:-1] + (count - n,))
            return np.concatenate([values, pad], axis=-1)
        return values

    def shape(self, betas: np.ndarray | None = None,
              expression: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Shaped rest vertices and joints.

        Args:
            betas: (S',) or (T, S') shape coefficients (padded / truncated to :attr:`n_betas`).
            expression: (E',) or (T, E') expression coefficients, or ``None``.

        Returns:
            v_shaped (V, 3) or (T, V, 3) and rest joints (55, 3) or (T, 55, 3), metres, canonical frame.
        """
        b = self.fit_coefficients(betas, self.n_betas, "betas")
        e = self.fit_coefficients(expression, self.n_expression, "expression coefficients")
        lead = np.broadcast_shapes(b.shape[:-1], e.shape[:-1])
        b = np.broadcast_to(b, lead + b.shape[-1:])
        e = np.broadcast_to(e, lead + e.shape[-1:])
        v = (self.v_template + np.einsum("vcs,...s->...vc", self.shapedirs, b)
             + np.einsum("vcs,...s->...vc", self.exprdirs, e))
        return v, self.regress_joints(v)

    def regress_joints(self, vertices: np.ndarray) -> np.ndarray:
        """``J_regressor @ vertices``: (..., V, 3) -> (..., 55, 3)."""
        v = np.asarray(vertices, dtype=float)
        lead = v.shape[:-2]
        flat = np.moveaxis(v.reshape((-1,) + v.shape[-2:]), 0, 1).reshape(self.n_vertices, -1)  # (V, T*3)
        j = np.asarray(self.J_regressor @ flat)  # (55, T*3)
        return np.moveaxis(j.reshape(N_JOINTS, -1, 3), 1, 0).reshape(lead + (N_JOINTS, 3))

    def hands_from_pca(self, coefficients: np.ndarray) -> np.ndarray:
        """Full hand poses (T, 30, 3) from PCA coefficients (T, 2k): ``theta = c . components[:k]``
        per hand (flat hand mean: no mean is added).

        Raises:
            InputError: when the model file has no ``hands_componentsl/r``.
        """
        if self.hands_components is None:
            raise InputError(f"SMPL-X model {self.path} has no 'hands_componentsl'/'hands_componentsr' to expand "
                             "PCA hand poses; give full 90-value hand poses")
        c = np.asarray(coefficients, dtype=float)
        k = c.shape[-1] // 2
        left = c[..., :k] @ self.hands_components[0, :k]
        right = c[..., k:2 * k] @ self.hands_components[1, :k]
        return np.concatenate([left, right], axis=-1).reshape(c.shape[:-1] + (2 * N_HAND_JOINTS, 3))

    def bone_transforms(self, rotations: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
        """World bone frames ``G`` (T, 55, 4, 4) from joint rotations (T, 55, 3, 3) and rest joints
        (55, 3) or (T, 55, 3): ``G_j = G_parent . [R_j | J_j - J_parent]``."""
        n = rotations.shape[0]
        rest = np.broadcast_to(rest_joints, (n, N_JOINTS, 3))
        rel = rest.copy()
        rel[:, 1:] -= rest[:, self.parents[1:]]
        local = np.zeros((n, N_JOINTS, 4, 4))
        local[..., :3, :3] = rotations
        local[..., :3, 3] = rel
        local[..., 3, 3] = 1.0
        G = np.empty_like(local)
        G[:, 0] = local[:, 0]
        for j in range(1, N_JOINTS):  # parents precede children
            G[:, j] = G[:, self.parents[j]] @ local[:, j]
        return G

    def pose(self, full_pose: np.ndarray, v_shaped: np.ndarray, rest_joints: np.ndarray,
             transl: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """LBS of shaped vertices (module docstring).

        Pose blend shapes are formed :data:`BLEND_BATCH` frames at a time (the product streams the
        122 MB ``posedirs`` once per batch), skinning :data:`SKIN_BATCH` frames at a time (bounds its
        (V, T, 12) buffer).

        Args:
            full_pose: (T, 55, 3) axis-angle per joint, radians.
            v_shaped: (V, 3) or (T, V, 3) shaped rest vertices; rest_joints: (55, 3) or (T, 55, 3).
            transl: (T, 3) or ``None``.

        Returns:
            vertices (T, V, 3) and joints (T, 55, 3), metres, canonical frame of the motion.
        """
        return self._pose(full_pose, v_shaped, rest_joints, transl, None)

    def heights(self, full_pose: np.ndarray, v_shaped: np.ndarray, rest_joints: np.ndarray,
                transl: np.ndarray | None, axis: np.ndarray) -> np.ndarray:
        """``axis . v`` (T, V) of the posed vertices of :meth:`pose` for a unit ``axis`` (3,) of the
        motion frame, skinning only that row of every bone transform (about 3x less skinning work)."""
        return self._pose(full_pose, v_shaped, rest_joints, transl, np.asarray(axis, dtype=float))[0]

    def _pose(self, full_pose: np.ndarray, v_shaped: np.ndarray, rest_joints: np.ndarray,
              transl: np.ndarray | None, axis: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        full_pose = np.asarray(full_pose, dtype=float)
        n = full_pose.shape[0]
        rot = Rotation.from_rotvec(full_pose.reshape(-1, 3)).as_matrix().reshape(n, N_JOINTS, 3, 3)
        rest = np.broadcast_to(rest_joints, (n, N_JOINTS, 3))
        G = self.bone_transforms(rot, rest)
        joints = G[..., :3, 3].copy()
        if transl is not None:
            joints += np.asarray(transl, dtype=float)[:, None, :]
        out = np.empty((n, self.n_vertices, 3) if axis is None else (n, self.n_vertices))
        for b in range(0, n, BLEND_BATCH):
            blk = slice(b, min(n, b + BLEND_BATCH))
            feature = (rot[blk, 1:] - np.eye(3)).reshape(blk.stop - b, -1)  # (T, 486)
            v_posed = (feature @ self.posedirs).reshape(-1, self.n_vertices, 3)
            v_posed += v_shaped[blk] if np.ndim(v_shaped) == 3 else v_shaped
            for s in range(0, blk.stop - b, SKIN_BATCH):
                sub = slice(s, min(blk.stop - b, s + SKIN_BATCH))
                frames = slice(b + sub.start, b + sub.stop)
                out[frames] = self._skin(G[frames], rest[frames], v_posed[sub], axis)
        if transl is not None:
            t = np.asarray(transl, dtype=float)
            out += t[:, None, :] if axis is None else (t @ axis)[:, None]
        return out, joints

    def _skin(self, G: np.ndarray, rest_joints: np.ndarray, v_posed: np.ndarray,
              axis: np.ndarray | None) -> np.ndarray:
        """``sum_j w_vj A_j [v; 1]`` (T, V, 3), or its ``axis`` component (T, V), for bone frames
        G (T, 55, 4, 4), rest joints (T, 55, 3) and posed rest vertices v_posed (T, V, 3)."""
        n = len(G)
        R = G[..., :3, :3]
        t = G[..., :3, 3] - np.einsum("tjab,tjb->tja", R, rest_joints)
        if axis is None:
            A = np.concatenate([R.reshape(n, N_JOINTS, 9), t], axis=-1)  # (T, 55, 12)
        else:
            A = np.concatenate([np.einsum("a,tjab->tjb", axis, R), (t @ axis)[..., None]], axis=-1)  # (T, 55, 4)
        width = A.shape[-1]
        # one (V, 55) x (55, T*k) product; a broadcast (V,55)@(T,55,k) matmul is ~10x slower here
        blended = np.asarray(self._skinning @ A.transpose(1, 0, 2).reshape(N_JOINTS, -1))
        blended = blended.reshape(self.n_vertices, n, width)  # (V, T, k)
        vp = v_posed.transpose(1, 0, 2)  # (V, T, 3)
        if axis is None:
            verts = np.einsum("vtab,vtb->vta", blended[..., :9].reshape(self.n_vertices, n, 3, 3), vp)
            return (verts + blended[..., 9:]).transpose(1, 0, 2)
        return (np.einsum("vtb,vtb->vt", blended[..., :3], vp) + blended[..., 3]).T

    def forward(self, global_orient: np.ndarray, body_pose: np.ndarray, hand_pose: np.ndarray | None = None,
                jaw_pose: np.ndarray | None = None, eye_pose: np.ndarray | None = None,
                betas: np.ndarray | None = None, transl: np.ndarray | None = None,
                expression: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Posed vertices and joints, vectorised over T frames (axis-angle inputs, radians).

        Args:
            global_orient: (T, 3) root rotation.
            body_pose: (T, 63) or (T, 21, 3).
            hand_pose: (T, 90) or (T, 30, 3), left then right hand, flat hand mean (zero = flat).
            jaw_pose: (T, 3); eye_pose: (T, 6) or (T, 2, 3), left then right eye.
            betas: (S',) or (T, S'); expression: (E',) or (T, E'); transl: (T, 3) metres.

        Returns:
            vertices (T, V, 3) and joints (T, 55, 3), metres, SMPL-X frame of the inputs.
        """
        go = np.asarray(global_orient, dtype=float).reshape(-1, 3)
        n = len(go)
        full = np.zeros((n, N_JOINTS, 3))
        full[:, 0] = go
        full[:, 1:1 + N_BODY_JOINTS] = np.asarray(body_pose, dtype=float).reshape(n, N_BODY_JOINTS, 3)
        if jaw_pose is not None:
            full[:, 22] = np.asarray(jaw_pose, dtype=float).reshape(n, 3)
        if eye_pose is not None:
            full[:, 23:25] = np.asarray(eye_pose, dtype=float).reshape(n, 2, 3)
        if hand_pose is not None:
            full[:, 25:] = np.asarray(hand_pose, dtype=float).reshape(n, 2 * N_HAND_JOINTS, 3)
        v_shaped, rest = self.shape(betas, expression)
        return self.pose(full, v_shaped, rest, transl)


# --------------------------------------------------------------------------------------------------
# Motion files
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SmplxMotion:
    """An AMASS-style SMPL-X motion, as read from its ``.npz`` (SMPL-X frame of the file).

    Attributes:
        full_pose: (T, 55, 3) axis-angle, radians, SMPL-X joint order.
        transl: (T, 3) metres.
        betas: (S,) shape coefficients as stored (any length).
        expression: (T, E) or ``None``.
        hand_pca: (T, 2k) PCA hand coefficients when the file stores hands that way, else ``None``.
        gender: "neutral" / "male" / "female" or ``None``.
        fps: frames per second.
        up: the file's declared up axis ("y" / "z") or ``None``.
        has_hands: whether the file holds hand poses.
        path: the file.
    """

    full_pose: np.ndarray
    transl: np.ndarray
    betas: np.ndarray
    expression: np.ndarray | None
    hand_pca: np.ndarray | None
    gender: str | None
    fps: float
    up: str | None
    has_hands: bool
    path: Path

    @property
    def n_frames(self) -> int:
        return len(self.full_pose)


_MOTION_KEYS = ["poses", "pose_aa", "root_orient", "pose_body", "pose_hand", "pose_jaw", "pose_eye", "trans",
                "trans_orig", "betas", "beta", "gender", "mocap_frame_rate", "mocap_framerate", "fps",
                "output_up", "expression"]


def _frames(d: dict, key: str, width: int, path: Path, n: int | None = None) -> np.ndarray:
    a = np.asarray(d[key], dtype=float)
    if a.ndim == 3 and a.shape[1] * a.shape[2] == width:
        a = a.reshape(len(a), width)
    if a.ndim != 2 or a.shape[1] != width:
        raise InputError(f"{path}: '{key}' must be (T, {width}), got shape {np.shape(d[key])}")
    if n is not None and len(a) != n:
        raise InputError(f"{path}: '{key}' has {len(a)} frames, expected {n} like the poses")
    return a


def load_smplx_motion(path: str | Path) -> SmplxMotion:
    """Read an AMASS-style SMPL-X ``.npz``.

    Poses come from ``poses`` or ``pose_aa`` ((T, 165), (T, 55, 3); (T, 66) body-only is accepted with
    flat hands), or from ``root_orient`` (T, 3) + ``pose_body`` (T, 63) with optional ``pose_hand``
    (T, 90, or (T, 2k) PCA coefficients), ``pose_jaw`` (T, 3) and ``pose_eye`` (T, 6).  Translation from
    ``trans`` or ``trans_orig``; ``betas``/``beta``; ``gender``; fps from ``mocap_frame_rate``,
    ``mocap_framerate`` or ``fps`` (default 30, logged); ``output_up`` ("y"/"z"); ``expression``.

    Raises:
        InputError: unreadable file, missing key (named), wrong shape, NaN, zero frames.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"SMPL-X motion {path} does not exist")
    d = read_npz(path, _MOTION_KEYS)
    pose_key = "poses" if "poses" in d else ("pose_aa" if "pose_aa" in d else None)
    hand_pca = None
    if pose_key is not None:
        p = np.asarray(d[pose_key], dtype=float)
        if p.ndim == 3 and p.shape[2] == 3:
            p = p.reshape(len(p), -1)
        if p.ndim != 2 or p.shape[1] not in (3 * N_JOINTS, 66):
            hint = " (156 values are SMPL+H poses, which this SMPL-X source does not read)" if p.shape[-1] == 156 else ""
            raise InputError(f"{path}: '{pose_key}' must be (T, 165) or (T, 55, 3) SMPL-X poses, got shape "
                             f"{np.shape(d[pose_key])}{hint}")
        n = len(p)
        full = np.zeros((n, 3 * N_JOINTS))
        full[:, :p.shape[1]] = p
        full = full.reshape(n, N_JOINTS, 3)
        has_hands = p.shape[1] == 3 * N_JOINTS
        if not has_hands:
            log.info("%s: '%s' holds body joints only; hands stay flat", path, pose_key)
    elif "root_orient" in d and "pose_body" in d:
        root = _frames(d, "root_orient", 3, path)
        n = len(root)
        full = np.zeros((n, N_JOINTS, 3))
        full[:, 0] = root
        full[:, 1:1 + N_BODY_JOINTS] = _frames(d, "pose_body", 3 * N_BODY_JOINTS, path, n).reshape(n, -1, 3)
        if "pose_jaw" in d:
            full[:, 22] = _frames(d, "pose_jaw", 3, path, n)
        if "pose_eye" in d:
            full[:, 23:25] = _frames(d, "pose_eye", 6, path, n).reshape(n, 2, 3)
        has_hands = "pose_hand" in d
        if has_hands:
            hand = np.asarray(d["pose_hand"], dtype=float).reshape(len(d["pose_hand"]), -1)
            if hand.shape == (n, 6 * N_HAND_JOINTS):
                full[:, 25:] = hand.reshape(n, -1, 3)
            elif len(hand) == n and hand.shape[1] % 2 == 0 and 0 < hand.shape[1] < 6 * N_HAND_JOINTS:
                hand_pca = hand
            else:
                raise InputError(f"{path}: 'pose_hand' must be (T, 90) axis-angle or (T, 2k) PCA coefficients "
                                 f"for T = {n} frames, got shape {np.shape(d['pose_hand'])}")
    else:
        raise InputError(f"{path} has no key 'poses', 'pose_aa' or 'root_orient' + 'pose_body'; expected an "
                         "AMASS-style SMPL-X motion")
    if n == 0:
        raise InputError(f"{path}: the motion has zero frames")
    trans_key = "trans" if "trans" in d else ("trans_orig" if "trans_orig" in d else None)
    if trans_key is None:
        raise InputError(f"{path} has no key 'trans' (or 'trans_orig'); expected (T, 3) root translations in metres")
    transl = _frames(d, trans_key, 3, path, n)
    betas_key = "betas" if "betas" in d else ("beta" if "beta" in d else None)
    betas = np.zeros(0)
    if betas_key is not None:
        b = np.asarray(d[betas_key], dtype=float)
        if b.ndim == 2 and len(b) > 1:
            if not np.allclose(b, b[:1]):
                log.warning("%s: per-frame '%s' differ; the clip mean is used as the body shape", path, betas_key)
            b = b.mean(axis=0)
        betas = b.reshape(-1)
    expression = None
    if "expression" in d:
        expression = np.asarray(d["expression"], dtype=float)
        expression = expression.reshape(n, -1) if expression.ndim == 2 else np.broadcast_to(
            expression.reshape(-1), (n, expression.size)).copy()
    for key, arr in (("poses", full), (trans_key, transl), (betas_key or "betas", betas),
                     ("expression", expression), ("pose_hand", hand_pca)):
        if arr is not None and not np.isfinite(arr).all():
            raise InputError(f"{path}: '{key}' holds NaN or infinite values")
    gender = _scalar_str(d["gender"]) if "gender" in d else None
    if gender is not None and gender not in ("neutral", "male", "female"):
        log.warning("%s: unknown gender %r ignored", path, gender)
        gender = None
    fps_key = next((k for k in ("mocap_frame_rate", "mocap_framerate", "fps") if k in d), None)
    if fps_key is None:
        log.warning("%s has no 'mocap_frame_rate', 'mocap_framerate' or 'fps'; assuming %g fps", path, DEFAULT_FPS)
        fps = DEFAULT_FPS
    else:
        fps = float(np.asarray(d[fps_key], dtype=float).reshape(-1)[0])
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"{path}: '{fps_key}' must be a positive frame rate, got {fps}")
    up = _scalar_str(d["output_up"]) if "output_up" in d else None
    if up is not None and up not in ("y", "z"):
        raise InputError(f"{path}: 'output_up' must be 'y' or 'z', got {up!r}")
    return SmplxMotion(full_pose=full, transl=transl, betas=betas, expression=expression, hand_pca=hand_pca,
                       gender=gender, fps=fps, up=up, has_hands=has_hands, path=path)


def detect_up(root_orient: np.ndarray) -> str | None:
    """Up axis of a motion's frame from its root orientations (T, 3) axis-angle.

    The body's own up axis is canonical +y; ``u = mean_t R_root(t) e_y`` points along the motion
    frame's up when the person is mostly upright.  Returns "y" or "z" when ``u/|u|`` is within
    ``acos(UP_DETECT_COS)`` of that axis, else ``None``.
    """
    R = Rotation.from_rotvec(np.asarray(root_orient, dtype=float).reshape(-1, 3)).as_matrix()
    u = R[:, :, 1].mean(axis=0)
    norm = np.linalg.norm(u)
    if norm < 1e-6:
        return None
    u = u / norm
    if u[2] > UP_DETECT_COS:
        return "z"
    if u[1] > UP_DETECT_COS:
        return "y"
    return None


def _facing_yaw(root_world: np.ndarray) -> float:
    """Heading (rad about +z) of a body whose root rotation in the world is ``root_world`` (3, 3).

    Forward is the canonical +z axis ``R e_z`` projected on the floor; when it is nearly vertical the
    left axis gives it instead: ``forward = (R e_x) x up``.
    """
    fwd = root_world[:, 2]
    if np.hypot(fwd[0], fwd[1]) < FACING_MIN_HORIZONTAL:
        fwd = np.cross(root_world[:, 0], UP)
    return float(np.arctan2(fwd[1], fwd[0]))


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _file_hash(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _load_model_for(model_path: str | Path, gender: str | None, motion_gender: str | None) -> SmplxModel:
    if gender is not None:
        return SmplxModel.load(model_path, gender)
    if motion_gender is not None and motion_gender != "neutral" and Path(model_path).is_dir():
        try:
            return SmplxModel.load(model_path, motion_gender)
        except InputError:
            log.warning("%s: no SMPLX_%s model; using SMPLX_NEUTRAL for a %s motion", model_path,
                        motion_gender.upper(), motion_gender)
    return SmplxModel.load(model_path, "neutral")


def smplx_surface_motion(motion_path: str | Path, model_path: str | Path, up: str | None = None,
                         gender: str | None = None, chunk_size: int = 256) -> SurfaceMotion:
    """A :class:`SurfaceMotion` of an SMPL-X motion, in the world frame (module docstring).

    Args:
        motion_path: AMASS-style ``.npz`` (see :func:`load_smplx_motion`).
        model_path: ``SMPLX_<GENDER>.npz|pkl`` or a folder holding it.
        up: "y" or "z" to override the file's ``output_up`` and the detection.
        gender: "neutral", "male" or "female" to pick ``SMPLX_<GENDER>`` from a folder (default: the
            motion's gender if that file exists, else neutral).
        chunk_size: frames posed at once in the grounding pass.

    Returns:
        The surface motion; posed vertices are computed on demand by ``pose_fn``.

    Raises:
        InputError: bad motion or model file, missing model (naming the file needed).
    """
    if up is not None and up not in ("y", "z"):
        raise InputError(f"up must be 'y' or 'z', got {up!r}")
    if gender is not None and gender not in ("neutral", "male", "female"):
        raise InputError(f"gender must be 'neutral', 'male' or 'female', got {gender!r}")
    motion = load_smplx_motion(motion_path)
    model = _load_model_for(model_path, gender, motion.gender)
    betas = model.fit_coefficients(motion.betas, model.n_betas, "betas")
    full_pose = motion.full_pose
    if motion.hand_pca is not None:
        full_pose = full_pose.copy()
        full_pose[:, 25:] = model.hands_from_pca(motion.hand_pca)
    expression = (None if motion.expression is None
                  else model.fit_coefficients(motion.expression, model.n_expression, "expression coefficients"))
    v_shaped, rest_joints = model.shape(betas)

    if up is not None:
        up_axis, up_source = up, "argument"
    elif motion.up is not None:
        up_axis, up_source = motion.up, "file"
    else:
        detected = detect_up(full_pose[:, 0])
        if detected is None:
            log.warning("%s: cannot tell whether the motion is y-up or z-up from its root orientations; "
                        "assuming z-up (pass up='y' to override)", motion.path)
            detected = "z"
        up_axis, up_source = detected, "detected"
    R_up = yup_to_zup() if up_axis == "y" else np.eye(3)
    root0 = R_up @ Rotation.from_rotvec(full_pose[0, 0]).as_matrix()
    yaw = _facing_yaw(root0)
    R_world = _rot_z(-yaw) @ R_up
    pelvis0 = R_world @ (rest_joints[0] + motion.transl[0])
    offset = np.array([-pelvis0[0], -pelvis0[1], 0.0])

    def canonical(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if expression is None:
            vs, js = v_shaped, rest_joints
        else:
            vs, js = model.shape(betas, expression[ids])
        return model.pose(full_pose[ids], vs, js, motion.transl[ids])

    lowest = np.inf  # grounding pass: world heights only, chunk by chunk
    for s in range(0, motion.n_frames, chunk_size):
        ids = np.arange(s, min(motion.n_frames, s + chunk_size))
        vs, js = (v_shaped, rest_joints) if expression is None else model.shape(betas, expression[ids])
        heights = model.heights(full_pose[ids], vs, js, motion.transl[ids], R_world[2])
        lowest = min(lowest, float(heights.min()))
    offset[2] = -lowest

    def pose_fn(ids: np.ndarray) -> np.ndarray:
        verts, _ = canonical(np.asarray(ids, dtype=np.int64))
        return verts @ R_world.T + offset

    def joints_fn(ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids, dtype=np.int64)
        js = rest_joints if expression is None else model.shape(betas, expression[ids])[1]
        rot = Rotation.from_rotvec(full_pose[ids].reshape(-1, 3)).as_matrix().reshape(len(ids), N_JOINTS, 3, 3)
        joints = model.bone_transforms(rot, js)[..., :3, 3] + motion.transl[ids][:, None]
        return joints @ R_world.T + offset

    template = v_shaped @ CANONICAL_TO_WORLD.T
    pelvis_t = CANONICAL_TO_WORLD @ rest_joints[0]
    template = template - np.array([pelvis_t[0], pelvis_t[1], template[:, 2].min()])
    labels = labels_from_skinning(model.weights, list(JOINT_SEGMENTS), template)
    provenance = {
        "path": str(motion.path), "format": "smplx_npz", "hash": _file_hash(motion.path),
        "body_model": "smplx", "model_path": str(model.path), "gender": model.gender,
        "betas": betas.tolist(), "n_betas": model.n_betas, "up": up_axis, "up_source": up_source,
        "yaw_rad": yaw, "world_offset": offset.tolist(),
        "hands": "motion" if (motion.has_hands or motion.hand_pca is not None) else "flat",
        "flat_hand_mean": True,
    }
    log.info("%s: %d frames at %g fps, %s-up (%s), yaw %.3f rad, lowest point %.4f m", motion.path,
             motion.n_frames, motion.fps, up_axis, up_source, yaw, lowest)
    return SurfaceMotion(template=template, faces=model.faces, segments=labels, fps=motion.fps,
                         n_frames=motion.n_frames, pose_fn=pose_fn, provenance=provenance, joints_fn=joints_fn,
                         joint_names=JOINT_NAMES)
