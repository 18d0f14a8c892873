"""Bound points: robot surface points attached to joints, with batched positions, normals and Jacobians.

A bound point i lives on joint ``j_i`` with position ``c_i`` and unit normal ``m_i`` in the joint
frame.  With the joint placement ``oMi[j] = (R_j, o_j)`` (world frame, metres):

    p_i(q) = R_j c_i + o_j                      (N, 3) metres, world frame
    n_i(q) = R_j m_i                            (N, 3) unit, world frame

Jacobians are taken with respect to the tangent ``dq`` (nv columns) of ``pin.integrate(q, dq)`` at
``dq = 0``.  From the joint Jacobian in ``LOCAL_WORLD_ALIGNED`` (linear velocity of the joint origin
and angular velocity, both in world axes) ``J_j = [J_lin; J_ang]`` (6, nv):

    J_p,i = J_lin,j - [p_i - o_j]x J_ang,j      (3, nv)
    J_n,i = -[n_i]x J_ang,j                     (3, nv)

Only ONE joint Jacobian per distinct parent joint is read (``pin.computeJointJacobians`` once, then
``pin.getJointJacobian`` per joint); the per-point part is vectorised numpy, implemented once in
:mod:`umr_pin.robot.kinematics` (this module's ``skew``, ``cross_columns``, ``joint_placements``,
``joint_jacobians`` and ``world_point_jacobians`` are that module's functions).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError
from umr_pin.robot.kinematics import (
    cross_columns,
    joint_placements,
    link_jacobians,
    normal_jacobians,
    offset_point_jacobians,
    skew,
    world_point_jacobians,
)
from umr_pin.robot.kinematics import stacked_joint_jacobians as joint_jacobians

# The batched kinematics live in ONE place, robot/kinematics.py (re-exported here for the blocks).
__all__ = ["BoundPoints", "NearFloor", "PointKinematics", "cross_columns", "joint_jacobians", "joint_placements",
           "point_kinematics", "skew", "world_point_jacobians"]

#: A whole point set of at least this many points is placed joint by joint (:meth:`BoundPoints._world`).
WORLD_BY_JOINT = 2048


class NearFloor(NamedTuple):
    """The points of :meth:`BoundPoints.below` at one configuration.

    Attributes:
        index: (M,) increasing point indices.
        heights: (M,) their world heights z, metres.
        joints: (L,) the parent joints read (their bounding spheres reach below the height asked).
        lowest: (L,) the lowest height of each of those joints' points, metres.
    """

    index: np.ndarray
    heights: np.ndarray
    joints: np.ndarray
    lowest: np.ndarray


@dataclass(frozen=True)
class PointKinematics:
    """Bound-point state at one configuration (a cache shared by every block of one linearisation).

    The Jacobians are kept factored: point i's rows are ``A G_{slot_i}`` with the (6, nv) joint
    Jacobian ``G`` of its parent joint (the module docstring), so blocks that only need ``J^T J``
    never build the (N, 3, nv) arrays (:class:`~umr_pin.retarget.blocks.LinkRows`); ``Jp`` and
    ``Jn`` are computed on first access.

    Attributes:
        positions: (N, 3) metres, world frame.
        normals: (N, 3) unit, world frame.
        slot: (N,) int, row of each point's parent joint in ``link_jacobians`` / ``link_origins``.
        link_jacobians: (U, 6, nv) LOCAL_WORLD_ALIGNED ``[J_lin; J_ang]`` of the distinct parent joints.
        link_origins: (U, 3) metres, their world origins.
        points: the :class:`BoundPoints` evaluated (all of them), or ``None`` for a subset; blocks
            use a shared ``kin`` only when it was computed for their own point set.
    """

    positions: np.ndarray
    normals: np.ndarray
    slot: np.ndarray = field(repr=False)
    link_jacobians: np.ndarray = field(repr=False)
    link_origins: np.ndarray = field(repr=False)
    points: BoundPoints | None = field(default=None, repr=False, compare=False)

    @cached_property
    def offsets(self) -> np.ndarray:
        """(N, 3) metres: ``p_i - o_j``, each point from its parent joint's origin (world axes)."""
        return self.positions - self.link_origins[self.slot]

    @cached_property
    def Jp(self) -> np.ndarray:
        """(N, 3, nv) position Jacobians w.r.t. the tangent dq."""
        return offset_point_jacobians(self.link_jacobians[self.slot], self.offsets)

    @cached_property
    def Jn(self) -> np.ndarray:
        """(N, 3, nv) normal Jacobians w.r.t. the tangent dq."""
        return normal_jacobians(self.link_jacobians[self.slot], self.normals)

    def take(self, index) -> PointKinematics:
        """The points ``index`` (an index array or a slice), sharing the link Jacobians."""
        return PointKinematics(self.positions[index], self.normals[index], self.slot[index], self.link_jacobians,
                               self.link_origins)


@dataclass(frozen=True)
class BoundPoints:
    """N robot points attached to joints.

    Attributes:
        joint_ids: (N,) int, parent joint index in the Pinocchio model (0 = universe is allowed).
        local_positions: (N, 3) metres, in the parent joint frame.
        local_normals: (N, 3) unit vectors, in the parent joint frame (normalised on construction).
        names: optional names of the points (used as frame names by :meth:`add_frames`).
    """

    joint_ids: np.ndarray
    local_positions: np.ndarray
    local_normals: np.ndarray
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        jid = np.asarray(self.joint_ids, dtype=np.int64).reshape(-1)
        pos = np.asarray(self.local_positions, dtype=float)
        nrm = np.asarray(self.local_normals, dtype=float)
        n = len(jid)
        if pos.shape != (n, 3):
            raise InputError(f"BoundPoints: local_positions must be ({n}, 3), got {pos.shape}")
        if nrm.shape != (n, 3):
            raise InputError(f"BoundPoints: local_normals must be ({n}, 3), got {nrm.shape}")
        if not (np.isfinite(pos).all() and np.isfinite(nrm).all()):
            raise InputError("BoundPoints: local_positions and local_normals must be finite")
        length = np.linalg.norm(nrm, axis=1)
        if n and length.min() < 1e-12:
            raise InputError("BoundPoints: every local normal must be non-zero")
        if self.names and len(self.names) != n:
            raise InputError(f"BoundPoints: names must have {n} entries, got {len(self.names)}")
        object.__setattr__(self, "joint_ids", jid)
        object.__setattr__(self, "local_positions", pos)
        object.__setattr__(self, "local_normals", nrm / length[:, None] if n else nrm)
        object.__setattr__(self, "names", tuple(self.names))
        uniq, inv = np.unique(jid, return_inverse=True)
        object.__setattr__(self, "_uniq", uniq)
        object.__setattr__(self, "_inv", inv)
        order = np.argsort(inv, kind="stable")  # points grouped by parent joint, for _world
        object.__setattr__(self, "_order", order)
        object.__setattr__(self, "_starts", np.searchsorted(inv[order], np.arange(len(uniq) + 1)))
        object.__setattr__(self, "_grouped_local", np.ascontiguousarray(pos[order]))
        # whether grouping by joint keeps the index order (points stored joint by joint, in joint order)
        object.__setattr__(self, "_ordered", bool(np.all(np.diff(order) > 0)))
        # per parent joint, a bounding sphere of its points (centre in the joint frame, radius)
        centre = np.zeros((len(uniq), 3))
        radius = np.zeros(len(uniq))
        if n:
            lo = np.full((len(uniq), 3), np.inf)
            hi = np.full((len(uniq), 3), -np.inf)
            np.minimum.at(lo, inv, pos)
            np.maximum.at(hi, inv, pos)
            centre = 0.5 * (lo + hi)
            np.maximum.at(radius, inv, np.linalg.norm(pos - centre[inv], axis=1))
        object.__setattr__(self, "_sphere_centre", centre)
        object.__setattr__(self, "_sphere_radius", radius)

    def __len__(self) -> int:
        return len(self.joint_ids)

    def check_model(self, model: pin.Model) -> None:
        """Raise :class:`InputError` when a parent joint does not exist in ``model``."""
        if len(self) and (self.joint_ids.min() < 0 or self.joint_ids.max() >= model.njoints):
            raise InputError(f"BoundPoints: joint ids must lie in 0..{model.njoints - 1} for model {model.name!r}")

    def subset(self, idx: np.ndarray) -> BoundPoints:
        """The bound points ``idx`` (any integer index array or boolean mask)."""
        idx = np.arange(len(self))[np.asarray(idx)]
        names = tuple(self.names[i] for i in idx) if self.names else ()
        return BoundPoints(self.joint_ids[idx], self.local_positions[idx], self.local_normals[idx], names)

    # --- placements -------------------------------------------------------------------------
    def _select(self, idx: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(uniq joints, inverse map, local positions, local normals) of the selection."""
        if idx is None:
            return self._uniq, self._inv, self.local_positions, self.local_normals
        idx = np.asarray(idx)
        # the distinct joints of the selection by a presence mask over this set's joints (np.unique
        # sorts: 3-4x dearer for the few hundred points of a block)
        slot = self._inv[idx]
        present = np.zeros(len(self._uniq), dtype=bool)
        present[slot] = True
        renumber = np.cumsum(present) - 1
        return self._uniq[present], renumber[slot], self.local_positions[idx], self.local_normals[idx]

    def _world(self, R: np.ndarray, o: np.ndarray, inv: np.ndarray, local: np.ndarray, translate: bool,
               whole: bool) -> np.ndarray:
        """R_j x + o_j (or R_j x) of points ``local`` (N, 3) on the joints ``inv`` indexes in the
        placements ``R``, ``o`` (from :meth:`_select` and :func:`joint_placements`).

        ``whole``: ``local`` is every point of the set in order; from :data:`WORLD_BY_JOINT` points
        on it is transformed with one (n_j, 3) @ (3, 3) product per parent joint (contiguous slices
        of the joint-sorted points, one scatter at the end): 172 vs 226 us for 4096 points on 26
        joints, but 81 vs 33 us for 449 (the batched product wins below ~2000).
        """
        if not whole or len(local) < WORLD_BY_JOINT:
            out = np.einsum("nij,nj->ni", R[inv], local)
            return out + o[inv] if translate else out
        srt = local[self._order]
        st = self._starts
        for k in range(len(self._uniq)):
            block = srt[st[k]:st[k + 1]]
            block[:] = block @ R[k].T
            if translate:
                block += o[k]
        out = np.empty_like(srt)
        out[self._order] = srt
        return out

    def below(self, data: pin.Data, z: float) -> NearFloor:
        """The points that MAY lie below height ``z`` (m) at the placements in ``data.oMi``, with
        their heights: those of the joints whose bounding sphere reaches below it (a broad phase;
        every point under ``z`` is in the answer, the points of links far above it are not read).

        One placement read and one (n_j, 3) @ (3,) product per such joint, on the joint-grouped
        copy of the local positions (G1's 11,490 floor points, ~6 joints and ~1,950 points near
        the floor: 0.1 instead of 0.24 ms for the indices, then their heights, then the joints'
        lowest points).
        """
        R, o = joint_placements(data, self._uniq)
        cz = np.einsum("kj,kj->k", R[:, 2, :], self._sphere_centre) + o[:, 2] if len(self) else np.zeros(0)
        near = np.flatnonzero(cz - self._sphere_radius < z).tolist()
        if not near:
            return NearFloor(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros(0))
        st, local = self._starts, self._grouped_local
        h = [local[st[k]:st[k + 1]] @ R[k, 2] + o[k, 2] for k in near]
        idx = np.concatenate([self._order[st[k]:st[k + 1]] for k in near])
        z_all = np.concatenate(h)
        if not self._ordered:  # the joint-grouped order is not the index order: sort
            srt = np.argsort(idx, kind="stable")
            idx, z_all = idx[srt], z_all[srt]
        return NearFloor(idx, z_all, self._uniq[near], np.array([x.min() for x in h]))

    def positions(self, data: pin.Data, idx: np.ndarray | None = None) -> np.ndarray:
        """World positions (N, 3), metres, from ``data.oMi`` (run ``pin.forwardKinematics`` first)."""
        uniq, inv, c, _ = self._select(idx)
        R, o = joint_placements(data, uniq)
        return self._world(R, o, inv, c, True, idx is None)

    def heights(self, data: pin.Data, idx: np.ndarray | None = None) -> np.ndarray:
        """World heights z (N,), metres, from ``data.oMi``: the third coordinate of :meth:`positions`
        (one dot product per point instead of a 3 x 3 product)."""
        uniq, inv, c, _ = self._select(idx)
        R, o = joint_placements(data, uniq)
        return np.einsum("kj,kj->k", R[inv, 2, :], c) + o[inv, 2]

    def normals(self, data: pin.Data, idx: np.ndarray | None = None) -> np.ndarray:
        """World unit normals (N, 3) from ``data.oMi``."""
        uniq, inv, _, m = self._select(idx)
        R, o = joint_placements(data, uniq)
        return self._world(R, o, inv, m, False, idx is None)

    def jacobians(self, model: pin.Model, data: pin.Data,
                  idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(J_p (N, 3, nv), J_n (N, 3, nv)) w.r.t. the tangent dq; needs ``computeJointJacobians``."""
        kin = self.evaluate(model, data, idx=idx, update=False)
        return kin.Jp, kin.Jn

    def evaluate(self, model: pin.Model, data: pin.Data, q: np.ndarray | None = None,
                 idx: np.ndarray | None = None, update: bool = True) -> PointKinematics:
        """Positions, normals and both Jacobians in one pass.

        With ``update`` (default) runs ``pin.computeJointJacobians(model, data, q)`` first (it also
        updates ``data.oMi``); otherwise trusts ``data``.  The Jacobians stay factored (one joint
        Jacobian per parent joint, :class:`PointKinematics`) until read.
        """
        if update:
            if q is None:
                raise InputError("BoundPoints.evaluate: q is required when update=True")
            pin.computeJointJacobians(model, data, q)
        uniq, inv, c, m = self._select(idx)
        R, o = joint_placements(data, uniq)
        p, n = self._world(R, o, inv, c, True, idx is None), self._world(R, o, inv, m, False, idx is None)
        return PointKinematics(p, n, inv, link_jacobians(model, data, uniq), o, self if idx is None else None)

    # --- Pinocchio frames -----------------------------------------------------------------
    def add_frames(self, model: pin.Model, prefix: str = "bound_point") -> np.ndarray:
        """Add every point to ``model`` as an ``OP_FRAME`` (rotation: identity in the joint frame).

        Returns the frame ids (N,).  Mutates ``model``: create a fresh ``model.createData()`` after.
        The frames let Pinocchio's own ``updateFramePlacements`` / ``getFrameJacobian`` check and
        visualise the points; the batched methods above do not need them.
        """
        self.check_model(model)
        ids = np.empty(len(self), dtype=np.int64)
        for i in range(len(self)):
            j = int(self.joint_ids[i])
            name = self.names[i] if self.names else f"{prefix}_{i}"
            parent_frame = model.getFrameId(model.names[j], pin.JOINT) if j > 0 else 0
            placement = pin.SE3(np.eye(3), self.local_positions[i])
            ids[i] = model.addFrame(pin.Frame(name, j, int(parent_frame), placement, pin.FrameType.OP_FRAME))
        return ids


def point_kinematics(points: BoundPoints, model: pin.Model, data: pin.Data, q: np.ndarray) -> PointKinematics:
    """Shorthand for ``points.evaluate(model, data, q)``."""
    return points.evaluate(model, data, q)
