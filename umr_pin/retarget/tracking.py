"""Surface tracking residuals: bound-point positions and normals against per-frame targets.

PointTracking (3 rows per point i, metres):
    r_i = sqrt(c w_i) (p_i(q) - s_i),           J_i = sqrt(c w_i) J_p,i
NormalTracking (3 rows per point i, unitless):
    r_i = sqrt(c w_i) (n_i(q) - n*_i),          J_i = sqrt(c w_i) J_n,i

``s_i`` and ``n*_i`` are world-frame targets (metres / unit vectors), ``w_i`` the per-point quadratic
weight (reference: the segment's point_cost / normal_cost), ``c`` a scalar cost multiplier.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError
from umr_pin.retarget.blocks import LinkRows, check_array, check_index, check_weights, point_link_rows, point_rows
from umr_pin.retarget.points import BoundPoints, PointKinematics




@dataclass(frozen=True)
class PointTracking:
    """Bound points ``points[index]`` follow world targets ``targets`` (K, 3) metres.

    Attributes:
        points: the bound-point set the indices refer to.
        index: (K,) int into ``points``.
        targets: (K, 3) metres, world frame.
        weights: (K,) quadratic weights (or a scalar).
        cost: scalar multiplier of ``weights``.
    """

    points: BoundPoints
    index: np.ndarray
    targets: np.ndarray
    weights: np.ndarray | float = 1.0
    cost: float = 1.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        idx = check_index(name, self.index, self.points)
        object.__setattr__(self, "index", idx)
        object.__setattr__(self, "targets", check_array(name, "targets", self.targets, (len(idx), 3)))
        object.__setattr__(self, "weights", check_weights(name, self.weights, len(idx)))
        object.__setattr__(self, "_w", float(self.cost) * self.weights)

    def link_rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                  kin: PointKinematics | None = None) -> LinkRows:
        """The rows of :meth:`residual` with their Jacobian factored per joint."""
        k = point_rows(self.points, self.index, model, data, q, kin)
        s = np.sqrt(self._w)
        return point_link_rows(k, s[:, None] * (k.positions - self.targets), s, "position")

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(r (3K,), J (3K, nv)); point i owns rows 3i..3i+2 (x, y, z)."""
        lr = self.link_rows(model, data, q, kin)
        return lr.r, lr.jacobian()


@dataclass(frozen=True)
class NormalTracking:
    """Normals of ``points[index]`` follow world unit targets ``targets`` (K, 3).

    Same attributes as :class:`PointTracking`; the targets are normalised on construction.
    """

    points: BoundPoints
    index: np.ndarray
    targets: np.ndarray
    weights: np.ndarray | float = 1.0
    cost: float = 1.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        idx = check_index(name, self.index, self.points)
        t = check_array(name, "targets", self.targets, (len(idx), 3))
        norm = np.linalg.norm(t, axis=1, keepdims=True)
        if len(idx) and norm.min() < 1e-12:
            raise InputError(f"{name}: every target normal must be non-zero")
        object.__setattr__(self, "index", idx)
        object.__setattr__(self, "targets", t / np.where(norm > 0, norm, 1.0))
        object.__setattr__(self, "weights", check_weights(name, self.weights, len(idx)))
        object.__setattr__(self, "_w", float(self.cost) * self.weights)

    def link_rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                  kin: PointKinematics | None = None) -> LinkRows:
        """The rows of :meth:`residual` with their Jacobian factored per joint."""
        k = point_rows(self.points, self.index, model, data, q, kin)
        s = np.sqrt(self._w)
        return point_link_rows(k, s[:, None] * (k.normals - self.targets), s, "normal")

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(r (3K,), J (3K, nv))."""
        lr = self.link_rows(model, data, q, kin)
        return lr.r, lr.jacobian()
