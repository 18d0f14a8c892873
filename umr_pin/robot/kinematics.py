"""Batched point and normal Jacobians: one joint Jacobian per distinct parent joint, then offsets.

For a point ``p`` fixed to joint ``j`` with LOCAL_WORLD_ALIGNED joint Jacobian ``(J_lin, J_ang)``
(3 x nv each, tangent ``[v_local, w_local, joints]``)::

    dp = (J_lin - [p - o_j]x J_ang) dq          (point, world frame, metres per unit tangent)
    dn = -[n]x J_ang dq                          (unit normal fixed in the same joint)

This is what ``pin.getFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` returns for a frame at ``p``;
doing it by offsets avoids one Pinocchio call per point.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def _skew_apply(v: np.ndarray, J: np.ndarray) -> np.ndarray:
    """[v]x J for v (N, 3) and J (N, 3, nv): rows (v_y J_z - v_z J_y, v_z J_x - v_x J_z, v_x J_y - v_y J_x)."""
    out = np.empty_like(J)
    out[:, 0] = v[:, 1, None] * J[:, 2] - v[:, 2, None] * J[:, 1]
    out[:, 1] = v[:, 2, None] * J[:, 0] - v[:, 0, None] * J[:, 2]
    out[:, 2] = v[:, 0, None] * J[:, 1] - v[:, 1, None] * J[:, 0]
    return out


def joint_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stacked LOCAL_WORLD_ALIGNED Jacobians of the distinct joints in ``joint_ids``.

    Requires ``pin.computeJointJacobians(model, data, q)`` first.

    Returns:
        ``(unique_ids (U,), J (U, 6, nv))``.
    """
    uniq = np.unique(np.asarray(joint_ids, dtype=np.int64))
    J = np.stack([pin.getJointJacobian(model, data, int(j), pin.LOCAL_WORLD_ALIGNED) for j in uniq])
    return uniq, J


def points_and_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray,
                         local_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, 3) and Jacobians (N, 3, nv) of points given in their joint frames.

    Requires ``pin.computeJointJacobians(model, data, q)`` (it also computes ``data.oMi``).
    """
    joint_ids = np.asarray(joint_ids, dtype=np.int64)
    local_points = np.asarray(local_points, dtype=float)
    uniq, J = joint_jacobians(model, data, joint_ids)
    inv = np.searchsorted(uniq, joint_ids)
    R = np.stack([data.oMi[int(j)].rotation for j in uniq])
    o = np.stack([data.oMi[int(j)].translation for j in uniq])
    p = np.einsum("nij,nj->ni", R[inv], local_points) + o[inv]
    Jlin, Jang = J[inv, :3], J[inv, 3:]
    return p, Jlin - _skew_apply(p - o[inv], Jang)


def normals_and_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray,
                          local_normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World unit normals (N, 3) and their Jacobians (N, 3, nv); ``local_normals`` in joint frames."""
    joint_ids = np.asarray(joint_ids, dtype=np.int64)
    uniq, J = joint_jacobians(model, data, joint_ids)
    inv = np.searchsorted(uniq, joint_ids)
    R = np.stack([data.oMi[int(j)].rotation for j in uniq])
    n = np.einsum("nij,nj->ni", R[inv], np.asarray(local_normals, dtype=float))
    return n, -_skew_apply(n, J[inv, 3:])
