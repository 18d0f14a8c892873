"""Temporal smoothness residuals on the whole configuration: joints AND root.

With the Lie-group difference ``dq(a, b) = pin.difference(model, a, b)`` (nv,), i.e. b = a (+) dq:

    VelocitySmoothness:      r = sqrt(c w) * dq(q_prev, q)
    AccelerationSmoothness:  r = sqrt(c w) * (dq(q_prev, q) - dq(q_prev2, q_prev))

and in both cases J = diag(sqrt(c w)) * d dq(q_prev, q) / d(tangent at q), from
``pin.dDifference(..., pin.ARG1)``.  Units: the root translation entries are metres, the root
rotation and revolute joints radians (the free-flyer difference is Pinocchio's SE(3) log, expressed
in the frame of ``q_prev``).  The reference regularises scalar joints only (weights 1.0 and 0.5);
:func:`dof_weights` builds per-DoF weights with the root included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.conventions import ROOT_NQ, ROOT_NV
from umr_pin.errors import InputError
from umr_pin.retarget.points import PointKinematics

#: Reference cost of the velocity term.
VELOCITY_COST = 1.0
#: Reference cost of the acceleration term.
ACCELERATION_COST = 0.5


def dof_weights(model: pin.Model, joints: float = 1.0, root_translation: float = 1.0,
                root_rotation: float = 1.0) -> np.ndarray:
    """Per-DoF quadratic weights (nv,): ``root_translation`` on v[0:3], ``root_rotation`` on v[3:6], ``joints`` elsewhere.

    Models without a free-flyer root (first joint not 6-DoF) get ``joints`` everywhere.
    """
    w = np.full(model.nv, float(joints))
    if _has_free_flyer(model):
        w[0:3], w[3:6] = root_translation, root_rotation
    return w


def _has_free_flyer(model: pin.Model) -> bool:
    return model.njoints > 1 and model.joints[1].nq == ROOT_NQ and model.joints[1].nv == ROOT_NV


def _check_q(name: str, field: str, q: np.ndarray, model_nq: int | None = None) -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if model_nq is not None and q.shape != (model_nq,):
        raise InputError(f"{name}: {field} must be ({model_nq},), got {q.shape}")
    if not np.isfinite(q).all():
        raise InputError(f"{name}: {field} must be finite")
    return q


@dataclass(frozen=True)
class VelocitySmoothness:
    """Penalise the step from the previous frame's configuration ``q_prev`` (nq,).

    Attributes:
        q_prev: (nq,) configuration of the previous frame of the pass.
        weights: (nv,) per-DoF quadratic weights (or a scalar), see :func:`dof_weights`.
        cost: scalar multiplier (default :data:`VELOCITY_COST`).
    """

    q_prev: np.ndarray
    weights: np.ndarray | float = 1.0
    cost: float = VELOCITY_COST

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_prev", _check_q(type(self).__name__, "q_prev", self.q_prev))
        w = np.asarray(self.weights, dtype=float)
        if not np.isfinite(w).all() or (w < 0).any():
            raise InputError(f"{type(self).__name__}: weights must be finite and >= 0")
        object.__setattr__(self, "weights", w)

    def _scale(self, nv: int) -> np.ndarray:
        w = np.broadcast_to(self.weights, (nv,)) if self.weights.ndim == 0 else self.weights
        if w.shape != (nv,):
            raise InputError(f"{type(self).__name__}: weights must be a scalar or ({nv},), got {w.shape}")
        return np.sqrt(float(self.cost) * w)

    def _target(self, model: pin.Model) -> np.ndarray:
        """The difference the step should match (zero velocity)."""
        return np.zeros(model.nv)

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(r (nv,), J (nv, nv))."""
        s = self._scale(model.nv)
        dq = pin.difference(model, self.q_prev, q)
        D = pin.dDifference(model, self.q_prev, q, pin.ARG1)
        return s * (dq - self._target(model)), s[:, None] * D


@dataclass(frozen=True)
class AccelerationSmoothness(VelocitySmoothness):
    """Penalise the change of step: (q_prev -> q) minus (q_prev2 -> q_prev).

    Attributes (besides :class:`VelocitySmoothness`):
        q_prev2: (nq,) configuration two frames back.
    """

    q_prev2: np.ndarray | None = None
    cost: float = ACCELERATION_COST

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.q_prev2 is None:
            raise InputError("AccelerationSmoothness: q_prev2 is required")
        object.__setattr__(self, "q_prev2", _check_q(type(self).__name__, "q_prev2", self.q_prev2,
                                                     len(self.q_prev)))

    def _target(self, model: pin.Model) -> np.ndarray:
        return pin.difference(model, self.q_prev2, self.q_prev)
