"""Ground residuals: contact heights (z row only) and no-slip anchors (3 rows).

GroundContact (1 row per active point i, metres):
    r_i = sqrt(c w_i) (z_i(q) - h_i),           J_i = sqrt(c w_i) e_z^T J_p,i
GroundAnchors (3 rows per anchored point i, metres):
    r_i = sqrt(c w_i) (p_i(q) - a_i),           J_i = sqrt(c w_i) J_p,i

NoSlipRows (hard rows of the step QP, 2 per held point: x and y, metres):
    |p_i,xy(q) + J_p,i,xy dq - a_i,xy| <= tol,     a_i = p_i at the frame's warm start
on at most ``per_link`` anchored points of every link (the farthest-spread ones in the link frame:
a few points lock a rigid link).  With ``tol = v dt`` a held point moves at most ``v`` (m/s)
horizontally from one frame to the next, to first order.  Why: the soft anchors alone lost to the
pull of the ~450 tracked points: on Talos / cmu_131_01 the anchored foot points ended 2-7 mm (up
to 16 mm) from their anchors every frame and the planted foot slid 5-6 cm/s; stiffer anchors
(cost 1e5) did not help (10 cm/s: a few Gauss-Newton steps cannot balance such weights).  The rows
hold the position of the warm start, not a stored anchor: ``dq = 0`` satisfies them exactly, so on
their own they never make the QP infeasible (anchors stored over several frames did: points
entering at different frames, or the foot and shin both held, disagree with any rigid motion by
the millimetres they moved in between; iCub on cmu_131_03 then fell back to the slack QP on 40 %
of the steps).  With the floor and collision rows they can still clash (two held feet touching
each other): they are ``optional``, so a QP that fails drops them before it tries slack.

``h_i`` is the target height (reference: max(z_src, 0), snapped to 0 below 5 mm), ``a_i`` the anchor
position fixed when the point entered the anchor set.  Reference weights, in this project's
sqrt(cost) convention: contact cost 100 with w_i = s_i^2 (the reference row scale is 10 s_i),
anchors cost 25 with w_i = s_i^2 (row scale 5 s_i), s_i the contact strength in [0.05, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from umr_pin.errors import InputError
from umr_pin.retarget.blocks import LinkRows, check_array, check_index, check_weights, point_link_rows, point_rows
from umr_pin.retarget.constraints import ConstraintRows
from umr_pin.retarget.points import BoundPoints, PointKinematics
from umr_pin.retarget.selection import farthest_point_sampling_nd
from umr_pin.retarget.tracking import PointTracking

#: Reference-equivalent cost of a ground-contact row (row scale 10 s, weight (10 s)^2).
GROUND_CONTACT_COST = 100.0
#: Reference-equivalent cost of an anchor row (row scale 5 s, weight (5 s)^2).
GROUND_ANCHOR_COST = 25.0
#: Entries a :class:`NoSlipRows` memo holds before it is emptied.
NO_SLIP_MEMO_SIZE = 4096


@dataclass(frozen=True)
class GroundContact:
    """Heights of ``points[index]`` follow ``heights`` (K,) metres (world z); one row per point.

    Attributes:
        points: the bound-point set the indices refer to.
        index: (K,) int into ``points``.
        heights: (K,) target z, metres.
        weights: (K,) quadratic weights (or a scalar), e.g. the strength squared.
        cost: scalar multiplier of ``weights`` (default :data:`GROUND_CONTACT_COST`).
    """

    points: BoundPoints
    index: np.ndarray
    heights: np.ndarray
    weights: np.ndarray | float = 1.0
    cost: float = GROUND_CONTACT_COST

    def __post_init__(self) -> None:
        name = type(self).__name__
        idx = check_index(name, self.index, self.points)
        object.__setattr__(self, "index", idx)
        object.__setattr__(self, "heights", check_array(name, "heights", self.heights, (len(idx),)))
        object.__setattr__(self, "weights", check_weights(name, self.weights, len(idx)))
        object.__setattr__(self, "_w", float(self.cost) * self.weights)

    def link_rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                  kin: PointKinematics | None = None) -> LinkRows:
        """The rows of :meth:`residual` with their Jacobian factored per joint."""
        k = point_rows(self.points, self.index, model, data, q, kin)
        s = np.sqrt(self._w)
        return point_link_rows(k, s * (k.positions[:, 2] - self.heights), s, "position", axes=(2,))

    def residual(self, model: pin.Model, data: pin.Data, q: np.ndarray,
                 kin: PointKinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(r (K,), J (K, nv))."""
        lr = self.link_rows(model, data, q, kin)
        return lr.r, lr.jacobian()


@dataclass(frozen=True)
class GroundAnchors(PointTracking):
    """No-slip anchors: ``points[index]`` stay at ``targets`` (K, 3) metres (3 rows per point).

    The same residual as :class:`PointTracking`, with the anchor cost as default.
    """

    cost: float = GROUND_ANCHOR_COST


@dataclass(frozen=True)
class NoSlipRows:
    """Hard no-slip rows: held points stay within ``tol`` of ``start`` horizontally.

    Attributes:
        points: the bound-point set the indices refer to.
        index: (K,) anchored points (int into ``points``).
        start: (K, 3) their positions at the frame's warm start, metres (only x, y are read).
        tol: half-width of the allowed band (m): the speed bound times the frame step; a scalar,
            or one per point of ``index`` (K,) (the slip bounds of
            :class:`~umr_pin.retarget.retargeter.Retargeter`: each point's own source speed plus a
            margin).
        per_link: at most this many held points per parent joint (farthest-point spread in the
            joint frame, starting from the link's first anchored point).
        memo: optional dict that remembers the spread of a link's anchored points, for ONE
            ``points`` set (the spread depends on the indices and ``per_link`` only; consecutive
            frames hold the same points: 0.14 ms per block without it).
    """

    points: BoundPoints
    index: np.ndarray
    start: np.ndarray
    tol: float | np.ndarray = 0.0003
    per_link: int = 4
    memo: dict | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        name = type(self).__name__
        idx = check_index(name, self.index, self.points)
        start = check_array(name, "start", self.start, (len(idx), 3))
        tol = np.asarray(self.tol, dtype=float)
        if tol.ndim and tol.shape != (len(idx),):
            raise InputError(f"{name}: tol must be a scalar or ({len(idx)},), got {tol.shape}")
        lo, hi = (tol.min(), tol.max()) if tol.size else (0.0, 0.0)  # NaN fails both tests
        if not (lo >= 0.0 and math.isfinite(hi)):
            raise InputError(f"{name}: tol must be finite and >= 0")
        if len(idx) <= self.per_link:  # no link holds more than per_link: every point kept, in order
            keep = np.arange(len(idx))
        else:
            jid = self.points.joint_ids[idx]
            counts = np.bincount(jid)  # points per joint id (np.unique and np.isin: 0.1 ms a block)
            keep = [np.flatnonzero(counts[jid] <= self.per_link)]  # links with at most per_link: all
            memo = self.memo
            for j in np.flatnonzero(counts > self.per_link).tolist():  # the others: a spread of per_link
                k = np.flatnonzero(jid == j)
                key = (self.per_link, idx[k].tobytes())
                pick = memo.get(key) if memo is not None else None
                if pick is None:
                    pick = farthest_point_sampling_nd(self.points.local_positions[idx[k]], self.per_link, start=0)
                    if memo is not None:
                        if len(memo) >= NO_SLIP_MEMO_SIZE:
                            memo.clear()
                        memo[key] = pick
                keep.append(k[pick])
            keep = np.sort(np.concatenate(keep))
        object.__setattr__(self, "index", idx[keep])
        object.__setattr__(self, "start", start[keep])
        object.__setattr__(self, "tol", tol[keep] if tol.ndim else float(tol))

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
             kin: PointKinematics | None = None) -> ConstraintRows:
        """2 rows (x, y) per held point, linearised at q."""
        if not len(self.index):
            return ConstraintRows.empty(model.nv, "no_slip")
        k = point_rows(self.points, self.index, model, data, q, kin)
        gap = (self.start[:, :2] - k.positions[:, :2]).reshape(-1)
        A = k.Jp[:, :2, :].reshape(-1, model.nv)
        tol = np.repeat(self.tol, 2) if np.ndim(self.tol) else self.tol
        return ConstraintRows(A, gap - tol, gap + tol, "no_slip", ids=np.repeat(self.index, 2),
                              optional=True)

    def violation(self, data: pin.Data) -> float:
        """Largest excess (m) of a held point's x or y offset from ``start`` over ``tol``, from the
        placements in ``data`` (run ``pin.forwardKinematics`` first); <= 0 inside the band."""
        if not len(self.index):
            return -np.inf if np.ndim(self.tol) else -self.tol
        d = self.points.positions(data, self.index)[:, :2] - self.start[:, :2]
        return float((np.abs(d).max(axis=1) - self.tol).max())  # a scalar tol broadcasts


@dataclass
class AnchorTracker:
    """No-slip anchor targets over one pass (forward or backward): create a new tracker per pass.

    When point i enters the anchored set its anchor becomes the robot's current position of that
    point (at the warm-start pose of the frame) with z set to its target height, but never above the
    point's current height nor below the floor: ``z = max(z_floor, min(h_i, z_current))``
    (``z_floor`` when no heights are given, the reference).  An anchor holds a planted foot; lifting
    it to a source that hovers (BVH feet stand 2-4 cm up) made the robot's foot bob: Talos, CMU
    131_01, the foot's points 20-40 mm under their hover targets, lifted 20-25 mm while anchored
    and dropped when the anchors ended (source contacts kept: 94.9 %, now 97.9; planted sliding
    over 7 robots x 2 CMU clips 2.97 -> 2.75 cm/s).  It stays fixed while i
    remains anchored and is forgotten when i leaves (the reference's rule).  With ``drift`` and the
    source targets given, an anchor is also renewed (at the robot's current position) once the
    source point has moved more than ``drift`` metres horizontally from where it was when the anchor
    was set: a source foot that creeps (a shuffle, a pivot) is followed in steps of at most
    ``drift`` instead of being left behind for as long as it stays slow.

    The state is three arrays over the anchored points, sorted by point index (one vectorised
    update a frame instead of a Python loop over its ~40 anchored points).

    Attributes:
        z_floor: floor height, metres.
        drift: horizontal source displacement (m) that renews an anchor; ``inf``: never (reference).
    """

    z_floor: float = 0.0
    drift: float = float("inf")
    _index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    _anchor: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    _source: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)  # NaN: not given

    @property
    def anchors(self) -> dict[int, np.ndarray]:
        """Point index -> (3,) anchor position (metres) of the anchored points (a copy)."""
        return {int(i): a.copy() for i, a in zip(self._index, self._anchor)}

    def update(self, active: np.ndarray, current: np.ndarray, source: np.ndarray | None = None,
               heights: np.ndarray | None = None) -> np.ndarray:
        """Anchors (K, 3) of the anchored points ``active`` (K,) this frame.

        ``current`` (K, 3) is the robot position of those points at the warm start (used only for
        points entering the set or renewed); ``source`` (K, 3) their source targets (for ``drift``);
        ``heights`` (K,) the target heights of points entering the set, their anchor z clipped to
        ``[z_floor, current z]`` (default ``z_floor``).
        """
        active = np.asarray(active, dtype=np.int64).reshape(-1)
        current = np.asarray(current, dtype=float).reshape(len(active), 3)
        src = (np.full((len(active), 2), np.nan) if source is None
               else np.asarray(source, dtype=float).reshape(len(active), 3)[:, :2])
        anchor, src_set = current.copy(), src.copy()
        if heights is None:
            anchor[:, 2] = self.z_floor
        else:
            h = np.asarray(heights, dtype=float).reshape(-1)
            anchor[:, 2] = np.maximum(self.z_floor, np.minimum(h, current[:, 2]))
        if len(self._index):  # points anchored before keep their anchor unless renewed
            at = np.minimum(np.searchsorted(self._index, active), len(self._index) - 1)
            old = np.flatnonzero(self._index[at] == active)
            prev = at[old]
            # a NaN distance (no source now or when set) never renews
            kept = ~(np.linalg.norm(src[old] - self._source[prev], axis=1) > self.drift)
            anchor[old[kept]] = self._anchor[prev[kept]]
            src_set[old[kept]] = self._source[prev[kept]]
        order = np.argsort(active, kind="stable")
        self._index, self._anchor, self._source = active[order], anchor[order], src_set[order]
        return anchor

    def reset(self) -> None:
        """Forget every anchor (start of a pass)."""
        self._index = np.zeros(0, dtype=np.int64)
        self._anchor = np.zeros((0, 3))
        self._source = np.zeros((0, 2))
