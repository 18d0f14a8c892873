"""Batched point and normal Jacobians: one joint Jacobian per distinct parent joint, then offsets.

For a point ``p`` fixed to joint ``j`` with LOCAL_WORLD_ALIGNED joint Jacobian ``(J_lin, J_ang)``
(3 x nv each, tangent ``[v_local, w_local, joints]``)::

    dp = (J_lin - [p - o_j]x J_ang) dq          (point, world frame, metres per unit tangent)
    dn = -[n]x J_ang dq                          (unit normal fixed in the same joint)

This is what ``pin.getFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` returns for a frame at ``p``;
doing it by offsets avoids one Pinocchio call per point.  The ONE implementation of the project
(:mod:`umr_pin.retarget.points` calls it): ``[a]x B`` is a batched matmul with skew matrices,
measured 4.8x faster than the earlier row-wise cross product for 456 points on G1
(0.24 ms vs 1.13 ms for positions, normals and both Jacobians; ``scripts/bench_retarget.py``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrices (N, 3, 3) of vectors (N, 3): ``skew(a)[n] @ b == cross(a[n], b)``."""
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    S = np.zeros((len(a), 3, 3))
    S[:, 0, 1], S[:, 0, 2] = -a[:, 2], a[:, 1]
    S[:, 1, 0], S[:, 1, 2] = a[:, 2], -a[:, 0]
    S[:, 2, 0], S[:, 2, 1] = -a[:, 1], a[:, 0]
    return S


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a x b`` of (..., 3) arrays (broadcast): ``np.cross`` without its axis handling,
    8 vs 21 us for 392 rows (the self-contact rows of a G1 frame)."""
    c = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=c[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=c[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=c[..., 2])
    return c


def cross_columns(a: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``[a]x B`` for a batch: a (N, 3), B (N, 3, k) -> (N, 3, k) (each column of B crossed by a)."""
    return skew(a) @ B


def joint_placements(data: pin.Data, joint_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (K, 3, 3) and origins (K, 3) of ``joint_ids`` from ``data.oMi``."""
    ids = np.asarray(joint_ids).tolist()
    if not ids:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    # ``data.oMi[j]`` makes a Python SE3 per element read (1.1-1.7 us); ``tolist()`` hands out
    # references to the placements in one call (2.4 us for G1's 31 joints): 12.9 vs 27.4 us for
    # 26 joints, 7.8 vs 18.6 us for 13, 5.5 vs 10.3 us for 5
    oMi = data.oMi.tolist()
    H = np.array([oMi[j].homogeneous for j in ids])
    return H[:, :3, :3], H[:, :3, 3]


def link_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray) -> np.ndarray:
    """LOCAL_WORLD_ALIGNED Jacobians ``[J_lin; J_ang]`` (K, 6, nv) of ``joint_ids`` (K,).

    Needs ``pin.computeJointJacobians(model, data, q)`` to have run on ``data``.
    """
    J = np.empty((len(joint_ids), 6, model.nv))
    for k, j in enumerate(np.asarray(joint_ids).tolist()):
        J[k] = pin.getJointJacobian(model, data, j, pin.LOCAL_WORLD_ALIGNED)
    return J


def stacked_joint_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LOCAL_WORLD_ALIGNED Jacobians of ``joint_ids`` (K,) as (J_lin, J_ang), each (K, 3, nv).

    Needs ``pin.computeJointJacobians(model, data, q)`` to have run on ``data``.
    """
    J = link_jacobians(model, data, joint_ids)
    return J[:, :3], J[:, 3:]


def joint_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stacked LOCAL_WORLD_ALIGNED Jacobians of the distinct joints in ``joint_ids``.

    Requires ``pin.computeJointJacobians(model, data, q)`` first.

    Returns:
        ``(unique_ids (U,), J (U, 6, nv))``.
    """
    uniq = np.unique(np.asarray(joint_ids, dtype=np.int64))
    J_lin, J_ang = stacked_joint_jacobians(model, data, uniq)
    return uniq, np.concatenate([J_lin, J_ang], axis=1)


def offset_point_jacobians(G: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``J_lin - [d]x J_ang`` (N, 3, nv): Jacobians of points at world offsets ``d`` (N, 3) from the
    origins of the joints whose Jacobians ``G`` (N, 6, nv) (one per point) are given."""
    Jp = G[:, :3].copy()
    Jp -= cross_columns(offsets, G[:, 3:])  # in place: each (N, 3, nv) temporary costs page faults
    return Jp


def normal_jacobians(G: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``-[n]x J_ang`` (N, 3, nv): Jacobians of unit normals ``n`` (N, 3) fixed in the joints of ``G``
    (N, 6, nv)."""
    Jn = cross_columns(normals, G[:, 3:])
    np.negative(Jn, out=Jn)
    return Jn


def point_normal_kinematics(model: pin.Model, data: pin.Data, joint_ids: np.ndarray, local_points: np.ndarray,
                            local_normals: np.ndarray | None = None):
    """World positions, normals and both Jacobians of points fixed in joint frames, in one pass.

    Requires ``pin.computeJointJacobians(model, data, q)`` (it also computes ``data.oMi``).

    Args:
        joint_ids: (N,) parent joint ids.
        local_points: (N, 3) metres in the joint frames.
        local_normals: (N, 3) unit normals in the joint frames, or ``None``.

    Returns:
        ``(p (N, 3), J_p (N, 3, nv), n (N, 3) or None, J_n (N, 3, nv) or None)``.
    """
    joint_ids = np.asarray(joint_ids, dtype=np.int64).reshape(-1)
    c = np.asarray(local_points, dtype=float).reshape(-1, 3)
    uniq, inv = np.unique(joint_ids, return_inverse=True)
    R, o = joint_placements(data, uniq)
    G = link_jacobians(model, data, uniq)[inv]
    Rn, on = R[inv], o[inv]
    p = (Rn @ c[:, :, None])[:, :, 0] + on
    Jp = offset_point_jacobians(G, p - on)
    if local_normals is None:
        return p, Jp, None, None
    m = np.asarray(local_normals, dtype=float).reshape(-1, 3)
    n = (Rn @ m[:, :, None])[:, :, 0]
    return p, Jp, n, normal_jacobians(G, n)


def world_point_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Jacobians (N, 3, nv) of WORLD points ``points`` (N, 3) rigidly attached to ``joint_ids`` (N,)
    (e.g. coal witness points).  Needs ``computeJointJacobians`` on ``data``."""
    joint_ids = np.asarray(joint_ids, dtype=np.int64).reshape(-1)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    uniq, inv = np.unique(joint_ids, return_inverse=True)
    J_lin, J_ang = stacked_joint_jacobians(model, data, uniq)
    _, origins = joint_placements(data, uniq)
    return J_lin[inv] - cross_columns(points - origins[inv], J_ang[inv])


def points_and_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray,
                         local_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, 3) and Jacobians (N, 3, nv) of points given in their joint frames.

    Requires ``pin.computeJointJacobians(model, data, q)`` (it also computes ``data.oMi``).
    """
    p, Jp, _, _ = point_normal_kinematics(model, data, joint_ids, local_points)
    return p, Jp


def normals_and_jacobians(model: pin.Model, data: pin.Data, joint_ids: np.ndarray,
                          local_normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World unit normals (N, 3) and their Jacobians (N, 3, nv); ``local_normals`` in joint frames."""
    local_normals = np.asarray(local_normals, dtype=float)
    _, _, n, Jn = point_normal_kinematics(model, data, joint_ids, np.zeros_like(local_normals), local_normals)
    return n, Jn
