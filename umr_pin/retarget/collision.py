"""Signed distances with witness points from the robot's :class:`~umr_pin.robot.collision.CollisionSet`.

The robot module's ``CollisionSet`` is the ONE builder of collision geometry (convex hulls of the
meshes, primitives kept, skeleton capsules for geometry-poor links; adjacency, registry and T-pose
contact exclusions; the floor half-space; bounding-sphere broad phases).  A hull contains its mesh,
so hull distances are conservative (<= mesh distances; the floor distance is exact).  This module
only turns its answers into linearisable rows for the step QP.

For pair (1, 2) with signed distance ``phi`` (< 0 when penetrating), world witness points ``w1``,
``w2`` and the unit normal ``n`` from object 1 to object 2, to first order

    phi(q (+) dq) ~= phi(q) + n^T (J_w2 - J_w1) dq,

with J_w the Jacobian of the witness point rigidly attached to its object's joint.  A floor pair is
(object, floor): w1 the object's lowest point, w2 its projection on z = z_floor (joint 0, the
universe), n = (0, 0, -1), so the row is phi + e_z^T J_w1 dq.

``pair_index`` numbering: the object index for floor pairs, ``n_objects + k`` for row k of
``collision_set.pairs``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.conventions import UP
from umr_pin.robot.kinematics import world_point_jacobians


@dataclass(frozen=True)
class Distances:
    """Signed distances of K geometry pairs at one configuration.

    Attributes:
        phi: (K,) metres, < 0 when penetrating.
        witness1, witness2: (K, 3) world points on objects 1 and 2.
        normal: (K, 3) unit, from object 1 to object 2.
        joint1, joint2: (K,) int, parent joints of objects 1 and 2 (0 for the floor).
        pair_index: (K,) int, see the module docstring.
    """

    phi: np.ndarray
    witness1: np.ndarray
    witness2: np.ndarray
    normal: np.ndarray
    joint1: np.ndarray
    joint2: np.ndarray
    pair_index: np.ndarray

    @classmethod
    def empty(cls) -> Distances:
        z3, zi = np.zeros((0, 3)), np.zeros(0, np.int64)
        return cls(np.zeros(0), z3, z3, z3, zi, zi, zi)

    def select(self, mask_or_idx: np.ndarray) -> Distances:
        """The pairs selected by a boolean mask or index array."""
        return Distances(*(np.asarray(a)[mask_or_idx] for a in (self.phi, self.witness1, self.witness2,
                                                                  self.normal, self.joint1, self.joint2,
                                                                  self.pair_index)))

    def jacobians(self, model: pin.Model, data: pin.Data) -> np.ndarray:
        """d phi / d dq (K, nv) = n^T (J_w2 - J_w1); needs ``computeJointJacobians`` on ``data``."""
        K = len(self.phi)
        if K == 0:
            return np.zeros((0, model.nv))
        J = world_point_jacobians(model, data, np.concatenate([self.joint1, self.joint2]),
                                  np.concatenate([self.witness1, self.witness2]))
        return np.einsum("ki,kin->kn", self.normal, J[K:] - J[:K])


def floor_distances(collision_set, q: np.ndarray, z_floor: float = 0.0, threshold: float = np.inf,
                    update: bool = True) -> Distances:
    """Object-floor distances below ``threshold`` (m) at ``q`` (bounding-sphere broad phase first)."""
    cs = collision_set
    if update:
        cs.update(q)
    cand = cs.floor_candidates(z_floor, threshold)
    f = cs.floor_distances(q, floor_z=z_floor, update=False, objects=cand)
    keep = np.flatnonzero(f.phi < threshold)
    w1 = np.asarray(f.points)[keep]
    w2 = w1.copy()
    w2[:, 2] = z_floor
    return Distances(f.phi[keep], w1, w2, np.tile(-UP, (len(keep), 1)), np.asarray(f.joint_ids)[keep],
                     np.zeros(len(keep), np.int64), cand[keep])


def self_distances(collision_set, q: np.ndarray, threshold: float = 0.1, update: bool = True) -> Distances:
    """Distances below ``threshold`` (m) of the checked self pairs at ``q`` (bounding-sphere broad phase)."""
    cs = collision_set
    sd = cs.self_distances(q, threshold=threshold if np.isfinite(threshold) else 1e9, update=update)
    return Distances(sd.phi, sd.pa, sd.pb, sd.normal, sd.joint_ids[:, 0], sd.joint_ids[:, 1],
                     cs.n_objects + sd.rows)
