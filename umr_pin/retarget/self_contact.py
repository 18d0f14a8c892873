"""Self-contact residuals between pairs of bound points.

For a pair (a, b) with robot distance d = ||p_a - p_b|| and source distance d_src (metres, robot
scale), u = (p_a - p_b) / d (the source direction ``u_src`` when d is ~0):

    r = sqrt(c w) (d - d_src),                  J = sqrt(c w) u^T (J_p,a - J_p,b)

Activation per pair:
  * d_src >= touch_eps (apart in the source): a one-sided clearance term, active only when
    d < d_src (the reference's behaviour; it never pushes surfaces apart beyond d_src);
  * d_src < touch_eps (touching in the source): TWO-SIDED, always active, so the robot surfaces are
    pulled together (the reference only has the one-sided term and so never transfers contact).
Inactive rows are returned as zeros, so the block always has P rows.
Reference weighting: cost 500 times the pair weight (1 for the global top-k, 1..0.1 by rank).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError
from umr_pin.retarget.blocks import LinkPairRows, check_array, check_index, check_weights, point_rows
from umr_pin.retarget.points import BoundPoints, PointKinematics
from umr_pin.robot.kinematics import cross

#: Reference cost of a self-contact pair row.
SELF_CONTACT_COST = 500.0
#: Source distance (metres) below which a pair counts as touching and the term becomes two-sided.
TOUCH_EPS = 0.01
_COINCIDENT = 1e-9


@dataclass(frozen=True)
class SelfContactPairs:
    """Distances between bound-point pairs follow source distances.

    Attributes:
        points: the bound-point set the pair indices refer to.
        pairs: (P, 2) int, point indices (a, b).
        source_distances: (P,) metres, >= 0.
        weights: (P,) quadratic pair weights (or a scalar).
        source_directions: optional (P, 3) unit vectors s_a - s_b, used when p_a and p_b coincide.
        cost: scalar multiplier (default :data:`SELF_CONTACT_COST`).
        touch_eps: metres; pairs with d_src below it are two-sided.
    """

    points: BoundPoints
    pairs: np.ndarray
    source_distances: np.ndarray
    weights: np.ndarray | float = 1.0
    source_directions: np.ndarray | None = None
    cost: float = SELF_CONTACT_COST
    touch_eps: float = TOUCH_EPS

    def __post_init__(self) -> None:
        name = type(self).__name__
        pairs = np.asarray(self.pairs, dtype=np.int64).reshape(-1, 2)
        check_index(name, pairs.reshape(-1), self.points)
        P = len(pairs)
        d = check_array(name, "source_distances", self.source_distances, (P,))
        if (d < 0).any():
            raise InputError(f"{name}: source_distances must be >= 0")
        object.__setattr__(self, "pairs", pairs)
        object.__setattr__(self, "source_distances", d)
        object.__setattr__(self, "weights", check_weights(name, self.weights, P))
        if self.source_directions is not None:
            object.__setattr__(self, "source_directions",
                               check_array(name, "source_directions", self.source_directions, (P, 3)))
        object.__setattr__(self, "_w", float(self.cost) * self.weights)
        uniq, inv = np.unique(pairs.reshape(-1), return_inverse=True)  # once, not per linearisation
        object.__setattr__(self, "_uniq", uniq)
        object.__setattr__(self, "_ia", inv.reshape(-1, 2)[:, 0].copy())
        object.__setattr__(self, "_ib", inv.reshape(-1, 2)[:, 1].copy())

    def active(self, distances: np.ndarray) -> np.ndarray:
        """(P,) bool: which pairs contribute at robot distances ``distances`` (P,)."""
        touching = self.source_distances < self.touch_eps
        return touching | (distances < self.source_distances)

    def link_rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                  kin: PointKinematics | None = None) -> LinkPairRows:
        """The rows of :meth:`residual` with their Jacobian factored per joint pair: pair (a, b)
        has ``A = s [u^T, (d_a x u)^T]``, ``B = -s [u^T, (d_b x u)^T]`` with ``d = p - o_j``
        (:class:`~umr_pin.retarget.blocks.LinkPairRows`)."""
        if len(self.pairs) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return LinkPairRows(np.zeros(0), empty, empty, np.zeros((0, 6, model.nv)),
                                lambda: (np.zeros((0, 6)), np.zeros((0, 6))))
        k = point_rows(self.points, self._uniq, model, data, q, kin)
        pos, ia, ib = k.positions, self._ia, self._ib
        diff = pos[ia] - pos[ib]
        d = np.linalg.norm(diff, axis=1)
        u = diff / np.maximum(d, _COINCIDENT)[:, None]
        coincident = d < _COINCIDENT
        if coincident.any():
            fallback = self.source_directions[coincident] if self.source_directions is not None else 0.0
            u[coincident] = fallback
        s = np.sqrt(self._w) * self.active(d)
        su = s[:, None] * u
        act = np.flatnonzero(s)  # the inactive one-sided pairs have zero rows

        def coefficients() -> tuple[np.ndarray, np.ndarray]:
            A, B = np.zeros((len(s), 6)), np.zeros((len(s), 6))
            off, sa = k.offsets, su[act]
            A[act, :3], A[act, 3:] = sa, cross(off[ia[act]], sa)
            B[act, :3], B[act, 3:] = -sa, -cross(off[ib[act]], sa)
            return A, B

        return LinkPairRows(s * (d - self.source_distances), k.slot[ia], k.slot[ib], k.link_jacobians, coefficients,
                            act)

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(r (P,), J (P, nv)); inactive pairs give zero rows."""
        lr = self.link_rows(model, data, q, kin)
        return lr.r, lr.jacobian()
