"""What every residual block shares: the protocol, weight checks, point rows and stacking.

A residual block is a frozen dataclass of targets and weights with

    residual(model, data, q, kin=None) -> (r (m,), J (m, nv))

where ``J`` is the derivative of ``r(pin.integrate(q, dq))`` at ``dq = 0``.  One weighting convention
everywhere: a row with quadratic weight ``w`` (``cost`` times a per-point or per-pair weight) is
scaled by ``sqrt(w)``, so the block contributes ``w * (raw residual)^2`` to ``||r||^2``.

Blocks that read bound points accept an optional :class:`~umr_pin.retarget.points.PointKinematics`
``kin`` computed once at ``q`` for ALL points of ``points`` (so five blocks of one linearisation share
one Jacobian pass); when ``kin`` is absent or belongs to another point set they evaluate only the
points they use.  Point blocks also offer

    link_rows(model, data, q, kin=None) -> LinkRows (LinkPairRows for rows between two points)

the same rows with each Jacobian row factored through its joint's Jacobian, which
:class:`NormalEquations` (what the solver reads) sums per joint; their ``residual`` is built from
it, so the finite-difference tests of ``residual`` check the factored rows too.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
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
            return kin  # every point in order
        if len(index) and index[-1] - index[0] + 1 == len(index) and np.all(np.diff(index) == 1):
            return kin.take(slice(int(index[0]), int(index[-1]) + 1))  # a contiguous run: views
        return kin.take(index)
    return points.evaluate(model, data, q, idx=index)


@dataclass(frozen=True)
class LinkRows:
    """Residual rows whose Jacobian factors through one joint Jacobian each.

    Row k is ``r_k`` with Jacobian ``A_k G_{slot_k}`` (1 x 6 times 6 x nv): ``G`` the
    LOCAL_WORLD_ALIGNED joint Jacobians ``[J_lin; J_ang]`` of a :class:`PointKinematics`.  Every row
    of a point rigidly fixed to a joint has this form (:mod:`umr_pin.retarget.points`):

        position row a of point i:  A = s_i [e_a^T, -(e_a^T [d_i]x)]     (d_i = p_i - o_j)
        normal row a of point i:    A = s_i [0, -(e_a^T [n_i]x)]

    so ``J^T J = sum_u G_u^T (sum_{k: slot_k = u} A_k^T A_k) G_u`` needs one 6 x 6 matrix per joint
    instead of the (m, nv) matrix (:class:`NormalEquations`).

    Attributes:
        r: (m,) residual values.
        slot: (m,) int, row of ``G`` of each residual row.
        G: (U, 6, nv) the joint Jacobians ``slot`` refers to (shared by the blocks of one
            linearisation).
        coefficients: a function returning ``A`` (m, 6), called on the first read of :attr:`A`
            (a cost-only evaluation never builds it).
    """

    r: np.ndarray
    slot: np.ndarray
    G: np.ndarray = field(repr=False)
    coefficients: Callable[[], np.ndarray] = field(repr=False, compare=False)

    @cached_property
    def A(self) -> np.ndarray:
        """(m, 6) coefficients."""
        return self.coefficients()

    def jacobian(self) -> np.ndarray:
        """The dense (m, nv) Jacobian."""
        return np.einsum("mi,min->mn", self.A, self.G[self.slot])


@dataclass(frozen=True)
class LinkPairRows:
    """Residual rows between two bound points: row k has Jacobian ``A_k G_{slot_k} + B_k G_{slot2_k}``.

    A distance row ``u^T (p_a - p_b)`` of points a, b on joints with Jacobians ``G_a``, ``G_b``
    (:class:`LinkRows`) has ``A = [u^T, (d_a x u)^T]`` and ``B = -[u^T, (d_b x u)^T]``
    (``d = p - o_j``, world axes).  :class:`NormalEquations` forms these rows densely, from ``G``
    (no per-point Jacobians): summing them per joint pair instead (``G_a^T (sum A^T B) G_b`` over
    the ~100-300 distinct joint pairs of a frame's self-contact rows) took 0.8 ms against 0.12 ms.

    Attributes:
        r: (m,) residual values.
        slot, slot2: (m,) int, rows of ``G`` of the two joints of each row.
        G: (U, 6, nv) joint Jacobians (as :class:`LinkRows`).
        coefficients: a function returning ``(A, B)``, each (m, 6), called on the first read.
        nonzero: the rows whose coefficients may be nonzero (``None``: any row); the others are
            zero rows (inactive one-sided pairs), which :class:`NormalEquations` skips.
    """

    r: np.ndarray
    slot: np.ndarray
    slot2: np.ndarray
    G: np.ndarray = field(repr=False)
    coefficients: Callable[[], tuple[np.ndarray, np.ndarray]] = field(repr=False, compare=False)
    nonzero: np.ndarray | None = None

    @cached_property
    def AB(self) -> tuple[np.ndarray, np.ndarray]:
        """(A (m, 6), B (m, 6)) coefficients."""
        return self.coefficients()

    def jacobian(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The dense (m, nv) Jacobian (of the rows ``rows`` only, when given)."""
        A, B = self.AB
        k = slice(None) if rows is None else rows
        return (A[k, None, :] @ self.G[self.slot[k]])[:, 0] + (B[k, None, :] @ self.G[self.slot2[k]])[:, 0]


def point_link_rows(kin: PointKinematics, residual: np.ndarray, sqrt_w: np.ndarray, kind: str,
                    axes: Sequence[int] = (0, 1, 2)) -> LinkRows:
    """:class:`LinkRows` of points ``kin`` (K of them): rows ``axes`` of each point's position
    (``kind="position"``) or normal (``"normal"``) Jacobian, scaled by ``sqrt_w`` (K,); ``residual``
    (K, len(axes)) already scaled.  Row order: point-major (point i owns rows i*len(axes)...)."""
    axes = tuple(axes)
    a = len(axes)

    def coefficients() -> np.ndarray:
        # row of axis x: s [e_x^T, -(e_x^T [v]x)], and -[v]x has rows (0, v_z, -v_y), (-v_z, 0, v_x),
        # (v_y, -v_x, 0): written column by column (a third of the time of forming skew(v))
        vec = kin.offsets if kind == "position" else kin.normals
        sv = vec * sqrt_w[:, None]
        A = np.zeros((len(vec), a, 6))
        for row, x in enumerate(axes):
            i, j = (x + 1) % 3, (x + 2) % 3
            A[:, row, 3 + i] = sv[:, j]
            A[:, row, 3 + j] = -sv[:, i]
            if kind == "position":
                A[:, row, x] = sqrt_w
        return A.reshape(-1, 6)

    return LinkRows(np.asarray(residual, dtype=float).reshape(-1), np.repeat(kin.slot, a), kin.link_jacobians,
                    coefficients)


def stack_residuals(blocks: Sequence[ResidualBlock], model: pin.Model, data: pin.Data, q: np.ndarray,
                    kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate the rows of ``blocks``: (r (m,), J (m, nv))."""
    rs, Js = [np.zeros(0)], [np.zeros((0, model.nv))]
    for b in blocks:
        r, J = b.residual(model, data, q, kin)
        rs.append(r)
        Js.append(J)
    return np.concatenate(rs), np.concatenate(Js, axis=0)


class NormalEquations:
    """The stacked rows of residual blocks at one q as ``J^T J`` and ``J^T r``, without stacking J.

    The residual values are evaluated on construction (:attr:`sum_squares`, :attr:`rows`); the
    matrices on the first read of :attr:`JtJ` / :attr:`Jtr` (a caller that only needs the cost, such
    as the check after a frame's last Gauss-Newton step, never pays for them).

    Blocks with a ``link_rows(model, data, q, kin)`` method (the point blocks) are summed per joint:
    for joint u with rows k, ``M_u = sum A_k^T A_k`` (6, 6) and ``b_u = sum A_k^T r_k``, then
    ``J^T J = sum_u G_u^T M_u G_u`` and ``J^T r = sum_u G_u^T b_u`` (:class:`LinkRows`); rows between
    two points (:class:`LinkPairRows`) are formed densely from the same joint Jacobians, and they
    and the other blocks add ``J^T J`` and ``J^T r`` of their dense rows.  Equal to ``J.T @ J``
    and ``J.T @ r`` of :func:`stack_residuals` up to rounding.
    """

    def __init__(self, blocks: Sequence[ResidualBlock], model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> None:
        self.nv = model.nv
        self._factored: dict[int, list[LinkRows | LinkPairRows]] = {}
        self._dense: list[tuple[np.ndarray, np.ndarray]] = []
        ss, rows = 0.0, 0
        for b in blocks:
            lr = b.link_rows(model, data, q, kin) if hasattr(b, "link_rows") else None
            if lr is not None:
                self._factored.setdefault(id(lr.G), []).append(lr)
                r = lr.r
            else:
                r, J = b.residual(model, data, q, kin)
                self._dense.append((r, J))
            ss += float(r @ r)
            rows += len(r)
        #: ||r||^2 of the stacked rows, and their number
        self.sum_squares, self.rows = ss, rows

    @property
    def JtJ(self) -> np.ndarray:
        """(nv, nv) ``J^T J``."""
        return self._matrices[0]

    @property
    def Jtr(self) -> np.ndarray:
        """(nv,) ``J^T r``."""
        return self._matrices[1]

    @cached_property
    def _matrices(self) -> tuple[np.ndarray, np.ndarray]:
        return self._compute()

    def _compute(self) -> tuple[np.ndarray, np.ndarray]:
        nv = self.nv
        JtJ, Jtr = np.zeros((nv, nv)), np.zeros(nv)
        for r, J in self._dense:
            JtJ += J.T @ J
            Jtr += J.T @ r
        for group in self._factored.values():
            G = group[0].G
            for g in group:
                if isinstance(g, LinkPairRows) and len(g.r):  # dense, over the rows that are not zero
                    if g.nonzero is None:
                        A, B = g.AB
                        act = np.flatnonzero(A.any(axis=1) | B.any(axis=1))
                    else:
                        act = g.nonzero
                    J = g.jacobian(act)
                    JtJ += J.T @ J
                    Jtr += J.T @ g.r[act]
            group = [g for g in group if isinstance(g, LinkRows)]
            if not group:
                continue
            r = np.concatenate([g.r for g in group])
            slot = np.concatenate([g.slot for g in group])
            A = np.concatenate([g.A for g in group])
            order = np.argsort(slot, kind="stable")
            slot, A, r = slot[order], A[order], r[order]
            starts = np.flatnonzero(np.r_[True, slot[1:] != slot[:-1]]) if len(slot) else np.zeros(0, np.int64)
            ends = np.append(starts[1:], len(slot))
            M = np.empty((len(starts), 6, 6))
            b = np.empty((len(starts), 6))
            for k, (s0, s1) in enumerate(zip(starts.tolist(), ends.tolist())):  # ~30 joints
                a = A[s0:s1]
                M[k] = a.T @ a
                b[k] = a.T @ r[s0:s1]
            Gs = G[slot[starts]]
            Gf = Gs.reshape(-1, nv)
            JtJ += Gf.T @ (M @ Gs).reshape(-1, nv)
            Jtr += Gf.T @ b.reshape(-1)
        return 0.5 * (JtJ + JtJ.T), Jtr


def normal_equations(blocks: Sequence[ResidualBlock], model: pin.Model, data: pin.Data, q: np.ndarray,
                     kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray, float, int]:
    """``(J^T J (nv, nv), J^T r (nv,), ||r||^2, rows)`` of the stacked ``blocks``
    (:class:`NormalEquations`, evaluated at once); on G1 (3222 rows, 29 joints) 0.8 instead of
    1.3 ms for the dense rows and their product."""
    ne = NormalEquations(blocks, model, data, q, kin)
    return ne.JtJ, ne.Jtr, ne.sum_squares, ne.rows
