"""What every residual block shares: the protocol, weight checks, point rows and stacking.

A residual block is a frozen dataclass of targets and weights with

    residual(model, data, q, kin=None) -> (r (m,), J (m, nv))

where ``J`` is the derivative of ``r(pin.integrate(q, dq))`` at ``dq = 0``.  One weighting convention
everywhere: a row with quadratic weight ``w`` (``cost`` times a per-point or per-pair weight) is
scaled by ``sqrt(w)``, so the block contributes ``w * (raw residual)^2`` to ``||r||^2``.

Blocks that read bound points accept an optional :class:`~umr_pin.retarget.points.PointKinematics`
``kin`` computed once at ``q`` for ALL points of ``points`` (so five blocks of one linearisation share
one Jacobian pass); when ``kin`` is absent or belongs to another point set they evaluate only the
points they use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError
from umr_pin.retarget.points import BoundPoints, PointKinematics


class ResidualBlock(Protocol):
    """Anything with ``residual(model, data, q, kin=None) -> (r (m,), J (m, nv))``."""

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]: ...


def check_weights(name: str, weights: np.ndarray, n: int) -> np.ndarray:
    """``weights`` as a float (n,) array; a scalar is broadcast.  Raises on a wrong shape or sign."""
    w = np.asarray(weights, dtype=float)
    if w.ndim == 0:
        w = np.full(n, float(w))
    if w.shape != (n,):
        raise InputError(f"{name}: weights must be a scalar or ({n},), got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise InputError(f"{name}: weights must be finite and >= 0")
    return w


def check_array(name: str, field: str, a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` as a finite float array of ``shape``; raises :class:`InputError` otherwise."""
    a = np.asarray(a, dtype=float)
    if a.shape != shape:
        raise InputError(f"{name}: {field} must be {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"{name}: {field} must be finite")
    return a


def check_index(name: str, index: np.ndarray, points: BoundPoints) -> np.ndarray:
    """``index`` as an int (K,) array into ``points``; raises when out of range."""
    idx = np.asarray(index, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= len(points)):
        raise InputError(f"{name}: point indices must lie in 0..{len(points) - 1}")
    return idx


def point_rows(points: BoundPoints, index: np.ndarray, model: pin.Model, data: pin.Data, q: np.ndarray,
               kin: PointKinematics | None) -> PointKinematics:
    """Kinematics of ``points[index]``: sliced from ``kin`` when it was computed (at q) for this very
    point set, else evaluated here."""
    if kin is not None and kin.points is points:
        if len(index) == len(points) and np.array_equal(index, np.arange(len(points))):
            return kin  # every point in order: no (N, 3, nv) copies
        if len(index) and index[-1] - index[0] + 1 == len(index) and np.all(np.diff(index) == 1):
            sl = slice(int(index[0]), int(index[-1]) + 1)  # a contiguous run: views, no copies
            return PointKinematics(kin.positions[sl], kin.normals[sl], kin.Jp[sl], kin.Jn[sl])
        return PointKinematics(kin.positions[index], kin.normals[index], kin.Jp[index], kin.Jn[index])
    return points.evaluate(model, data, q, idx=index)


def stack_residuals(blocks: Sequence[ResidualBlock], model: pin.Model, data: pin.Data, q: np.ndarray,
                    kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate the rows of ``blocks``: (r (m,), J (m, nv))."""
    rs, Js = [np.zeros(0)], [np.zeros((0, model.nv))]
    for b in blocks:
        r, J = b.residual(model, data, q, kin)
        rs.append(r)
        Js.append(J)
    return np.concatenate(rs), np.concatenate(Js, axis=0)
