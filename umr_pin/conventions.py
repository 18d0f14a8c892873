"""The one place where frames, units and quaternion orders are decided.

World frame
    z up, metres, floor plane z = 0 unless a floor height is given; a clip starts facing +x.

Configurations
    Pinocchio's free-flyer layout: ``q[0:3]`` root position (world), ``q[3:7]`` root quaternion
    **x, y, z, w**, ``q[7:]`` joints in model order.  Tangent vectors are ``[v_local, w_local]``
    (body-frame linear and angular velocity); integrate with ``pin.integrate``.

MuJoCo layout
    ``qpos[3:7]`` is **w, x, y, z**.  It appears only in code that reads or writes MuJoCo-layout
    files (:mod:`umr_pin.io`), through :func:`xyzw_to_wxyz` / :func:`wxyz_to_xyzw`.

Every function here is vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np

#: Root quaternion order used inside the project and stored in result files.
QUAT_ORDER = "xyzw"
#: Index of the world up axis.
UP_AXIS = 2
#: Forward direction of a robot (and of a source) at the start of a clip.
FORWARD = np.array([1.0, 0.0, 0.0])
#: Left direction (right-handed with FORWARD and UP).
LEFT = np.array([0.0, 1.0, 0.0])
UP = np.array([0.0, 0.0, 1.0])
#: Number of configuration entries of the free-flyer root.
ROOT_NQ = 7
#: Number of tangent entries of the free-flyer root.
ROOT_NV = 6


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder quaternions (..., 4) from x,y,z,w to w,x,y,z."""
    q = np.asarray(q, dtype=float)
    return q[..., [3, 0, 1, 2]]


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder quaternions (..., 4) from w,x,y,z to x,y,z,w."""
    q = np.asarray(q, dtype=float)
    return q[..., [1, 2, 3, 0]]


def qpos_pin_to_mujoco(qpos: np.ndarray) -> np.ndarray:
    """Free-flyer configurations (..., nq): root quaternion x,y,z,w -> w,x,y,z (joints untouched)."""
    out = np.array(qpos, dtype=float, copy=True)
    out[..., 3:7] = xyzw_to_wxyz(out[..., 3:7])
    return out


def qpos_mujoco_to_pin(qpos: np.ndarray) -> np.ndarray:
    """Free-flyer configurations (..., nq): root quaternion w,x,y,z -> x,y,z,w (joints untouched)."""
    out = np.array(qpos, dtype=float, copy=True)
    out[..., 3:7] = wxyz_to_xyzw(out[..., 3:7])
    return out


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in x,y,z,w order."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) in x,y,z,w order (w >= 0) from rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()  # scipy: x,y,z,w
    flat[flat[:, 3] < 0] *= -1.0
    return flat.reshape(R.shape[:-2] + (4,))


def yup_to_zup() -> np.ndarray:
    """Rotation (3, 3) taking a y-up frame (x, y up, z) to the z-up world: x'=x, y'=-z, z'=y."""
    return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
