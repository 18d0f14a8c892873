"""A small synthetic SMPL-X model and motions in the official file formats, for tests.

The model is one 8-vertex box around each of the 55 joints of the real SMPL-X tree (SMPL-X canonical
frame: x left, y up, z forward).  The joint regressor averages each joint's box (so the regressed
joint is the box centre), even box corners are skinned to their joint only and odd corners 60/40 to
their joint and its parent.  Shape, expression and pose blend shapes are small random numbers.
"""

from __future__ import annotations

import io
import pickle
import struct
from pathlib import Path
from typing import ClassVar

import numpy as np
import scipy.sparse
from scipy.spatial.transform import Rotation

from umr_pin.sources.smplx import N_JOINTS, PARENTS

_BODY = {  # offset of each joint from its parent, metres, canonical frame (left side; right mirrors x)
    0: (0.0, 0.95, 0.0), 1: (0.09, -0.08, 0.0), 3: (0.0, 0.10, -0.01), 4: (0.0, -0.40, 0.0),
    6: (0.0, 0.13, 0.0), 7: (0.0, -0.40, -0.02), 9: (0.0, 0.05, 0.0), 10: (0.0, -0.05, 0.12),
    12: (0.0, 0.22, 0.0), 13: (0.07, 0.12, 0.0), 15: (0.0, 0.10, 0.02), 16: (0.10, 0.0, 0.0),
    18: (0.26, 0.0, 0.0), 20: (0.25, 0.0, 0.0), 22: (0.0, 0.0, 0.06), 23: (0.03, 0.07, 0.08),
}
_RIGHT_OF = {2: 1, 5: 4, 8: 7, 11: 10, 14: 13, 17: 16, 19: 18, 21: 20, 24: 23}
_FINGER_BASE = {"index": (0.09, 0.0, 0.03), "middle": (0.095, 0.0, 0.01), "pinky": (0.08, 0.0, -0.03),
                "ring": (0.085, 0.0, -0.01), "thumb": (0.03, -0.01, 0.04)}
_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
#: Outward (counter-clockwise) triangles of a box with corners ordered as _CORNERS.
_BOX_FACES = np.array([
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
])
N_POSE = (N_JOINTS - 1) * 9


def joint_offsets() -> np.ndarray:
    """(55, 3) offsets of every joint from its parent (root: position)."""
    off = np.zeros((N_JOINTS, 3))
    for j, o in _BODY.items():
        off[j] = o
    for r, l in _RIGHT_OF.items():
        off[r] = off[l] * np.array([-1.0, 1.0, 1.0])
    for side, start in ((1.0, 25), (-1.0, 40)):
        for k, base in enumerate(_FINGER_BASE.values()):
            j = start + 3 * k
            off[j] = np.array(base) * np.array([side, 1.0, 1.0])
            off[j + 1] = off[j + 2] = np.array([0.03 * side, 0.0, 0.0])
    return off


def joint_positions() -> np.ndarray:
    """(55, 3) rest joint positions, metres, canonical frame."""
    off = joint_offsets()
    pos = np.zeros_like(off)
    for j in range(N_JOINTS):
        pos[j] = off[j] + (pos[PARENTS[j]] if j else 0.0)
    return pos


def box_owner() -> np.ndarray:
    """(V,) the joint whose box each vertex belongs to."""
    return np.repeat(np.arange(N_JOINTS), 8)


def make_model(seed: int = 0, n_shape_columns: int = 310, pose_scale: float = 1e-3,
               shape_scale: float = 5e-3) -> dict[str, np.ndarray]:
    """Arrays of a synthetic SMPL-X model (keys as the official files; posedirs as (V, 3, P))."""
    rng = np.random.default_rng(seed)
    joints = joint_positions()
    half = np.where(np.arange(N_JOINTS) >= 22, 0.008, 0.03)
    v = (joints[:, None, :] + half[:, None, None] * _CORNERS[None]).reshape(-1, 3)
    n_v = len(v)
    faces = (_BOX_FACES[None] + 8 * np.arange(N_JOINTS)[:, None, None]).reshape(-1, 3)
    owner = box_owner()
    jreg = np.zeros((N_JOINTS, n_v))
    jreg[owner, np.arange(n_v)] = 1.0 / 8.0
    weights = np.zeros((n_v, N_JOINTS))
    odd = (np.arange(n_v) % 2 == 1) & (owner > 0)
    weights[np.arange(n_v), owner] = np.where(odd, 0.6, 1.0)
    parent_of_owner = np.array(PARENTS)[owner]
    weights[np.flatnonzero(odd), parent_of_owner[odd]] += 0.4
    kintree = np.stack([np.array(PARENTS), np.arange(N_JOINTS)])
    hands = [np.linalg.qr(rng.normal(size=(45, 45)))[0] for _ in range(2)]
    return {
        "v_template": v, "f": faces.astype(np.uint32), "J_regressor": jreg, "weights": weights,
        "kintree_table": kintree.astype(np.int64),
        "shapedirs": rng.normal(0.0, shape_scale, (n_v, 3, n_shape_columns)),
        "posedirs": rng.normal(0.0, pose_scale, (n_v, 3, N_POSE)),
        "hands_componentsl": hands[0], "hands_componentsr": hands[1],
        "hands_meanl": rng.normal(0, 0.1, 45), "hands_meanr": rng.normal(0, 0.1, 45),
    }


def save_npz(path: Path, model: dict) -> Path:
    """The model as an official-style ``.npz`` (dense arrays, no pickles)."""
    np.savez(path, **model)
    return Path(path)


class _Py2Pickler(pickle._Pickler):
    """Writes bytes as Python 2 ``str`` opcodes (SHORT_BINSTRING / BINSTRING), as Python 2 did."""

    dispatch: ClassVar[dict] = dict(pickle._Pickler.dispatch)

    def _save_py2_str(self, obj: bytes) -> None:
        n = len(obj)
        head = pickle.SHORT_BINSTRING + bytes([n]) if n < 256 else pickle.BINSTRING + struct.pack("<i", n)
        self.write(head + obj)
        self.memoize(obj)

    dispatch[bytes] = _save_py2_str


def save_pkl(path: Path, model: dict) -> Path:
    """The model as an official-style Python 2 ``.pkl``: protocol 2, array data as py2 ``str``, the
    module names of numpy 1 / old scipy (``numpy.core.multiarray``, ``scipy.sparse.csc``), sparse CSC
    regressor, uint32 kintree with root 4294967295, posedirs flattened to (P, V*3)."""
    m = dict(model)
    m["J_regressor"] = scipy.sparse.csc_matrix(model["J_regressor"])
    kt = model["kintree_table"].astype(np.int64).copy()
    kt[0, 0] = 4294967295
    m["kintree_table"] = kt.astype(np.uint32)
    m["posedirs"] = model["posedirs"].reshape(-1, N_POSE).T.copy()
    buf = io.BytesIO()
    _Py2Pickler(buf, protocol=2).dump(m)
    data = buf.getvalue()
    for new, old in ((b"numpy.core.multiarray\n", b"numpy._core.multiarray\n"),
                     (b"scipy.sparse.csc\n", b"scipy.sparse._csc\n")):
        data = data.replace(pickle.GLOBAL + old, pickle.GLOBAL + new)
    Path(path).write_bytes(data)
    return Path(path)


def make_motion(n_frames: int = 12, seed: int = 1, n_betas: int = 16) -> dict[str, np.ndarray]:
    """An AMASS-style z-up motion: standing root (canonical up turned to +z) with a random heading,
    small random body, jaw, eye and hand poses, a walking translation."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-np.pi, np.pi)
    yaw = heading + np.linspace(0.0, 0.5, n_frames)
    wobble = rng.normal(0.0, 0.05, (n_frames, 3))
    root = (Rotation.from_euler("z", yaw[:, None]) * Rotation.from_euler("x", np.pi / 2)
            * Rotation.from_rotvec(wobble)).as_rotvec()
    poses = rng.normal(0.0, 0.25, (n_frames, 165))
    poses[:, :3] = root
    trans = np.cumsum(rng.normal(0.0, 0.02, (n_frames, 3)), axis=0) + np.array([1.0, -2.0, 0.3])
    return {"poses": poses, "trans": trans, "betas": rng.normal(0.0, 1.0, n_betas),
            "gender": np.array("neutral"), "mocap_frame_rate": np.array(60.0), "output_up": np.array("z")}


def zup_to_yup_motion(motion: dict, rest_pelvis: np.ndarray) -> dict[str, np.ndarray]:
    """The same motion stored y-up: every posed point p_y = M^T p_z with M = yup_to_zup.

    SMPL-X poses points as ``R (x - J0) + J0 + t``, so ``R_y = M^T R_z`` and
    ``t_y = M^T (t_z + J0) - J0`` with ``J0`` the shaped rest pelvis.
    """
    from umr_pin.conventions import yup_to_zup

    M = yup_to_zup()
    out = {k: np.array(v) for k, v in motion.items()}
    R = Rotation.from_matrix(M.T) * Rotation.from_rotvec(motion["poses"][:, :3])
    out["poses"] = motion["poses"].copy()
    out["poses"][:, :3] = R.as_rotvec()
    out["trans"] = (motion["trans"] + rest_pelvis) @ M - rest_pelvis
    out["output_up"] = np.array("y")
    return out
