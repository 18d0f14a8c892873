"""Constraint blocks of the per-frame QP: joint-limit bounds and linearised inequality rows on dq.

Every block linearises at the current q and returns either bounds ``lb <= dq <= ub`` (nv,) or rows
``lower <= A dq <= upper`` (:class:`ConstraintRows`):

JointLimits (bounds; scalar joints only, root and unlimited joints free):
    lo_j - q_j <= dq_j <= hi_j - q_j
FloorPoints (hard floor clearance of bound points; the <= max_rows lowest points below
z_floor + band, ties by index):
    z_i(q) + e_z^T J_p,i dq >= z_floor
FloorCollision (convex collision geometry vs the floor half-space, coal witness points):
    phi_k + n_k^T (J_w2 - J_w1) dq >= margin          (for pairs with phi_k < threshold)
SelfCollision (convex hulls of non-adjacent links, same row form, pairs with phi_k < threshold).

``phi`` is coal's signed distance over the robot's CollisionSet (see :mod:`umr_pin.retarget.collision`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from umr_pin.errors import ConfigError, InputError
from umr_pin.retarget.collision import Distances, floor_distances, self_distances
from umr_pin.retarget.points import BoundPoints, NearFloor, PointKinematics
from umr_pin.robot.kinematics import joint_placements

log = logging.getLogger(__name__)

#: Reference floor band: points lower than z_floor + 0.05 m are candidates.
FLOOR_BAND = 0.05
#: Reference maximum number of floor rows.
FLOOR_MAX_ROWS = 128
#: Reference candidate threshold of collision pairs, metres (RetargetSettings: 0.05, settings.py says why).
COLLISION_THRESHOLD = 0.1
#: Reference self-collision margin (metres; negative: 1 mm of penetration tolerated).
SELF_COLLISION_MARGIN = -0.001


@dataclass(frozen=True)
class ConstraintRows:
    """``lower <= A dq <= upper`` (k rows).

    Attributes:
        A: (k, nv).
        lower: (k,) (``-inf`` for none).
        upper: (k,) (``+inf`` for none).
        name: the block that made them (diagnostics).
        relaxable: whether the QP may add slack to these rows when it fails.
        ids: optional (k,) int identifying each row (point index, collision pair index).
        optional: rows the QP drops first when it fails, before any slack (the no-slip rows:
            a preference, where floor and collision rows are safety).
    """

    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    name: str = ""
    relaxable: bool = True
    ids: np.ndarray | None = None
    optional: bool = False

    def __post_init__(self) -> None:
        k = self.A.shape[0]
        if self.lower.shape != (k,) or self.upper.shape != (k,):
            raise InputError(f"ConstraintRows {self.name}: lower/upper must be ({k},)")

    def __len__(self) -> int:
        return int(self.A.shape[0])

    @classmethod
    def empty(cls, nv: int, name: str = "") -> ConstraintRows:
        return cls(np.zeros((0, nv)), np.zeros(0), np.zeros(0), name)

    def violation(self, dq: np.ndarray) -> float:
        """Largest violation (>= 0) of the rows at ``dq``."""
        if len(self) == 0:
            return 0.0
        Ax = self.A @ dq
        return float(max(0.0, np.max(self.lower - Ax), np.max(Ax - self.upper)))


@dataclass(frozen=True)
class JointLimits:
    """Position limits of the scalar joints (nq == nv == 1), as bounds on dq.

    Attributes:
        lower, upper: (nq,) position limits; ``+-inf`` (or non-finite) entries are unlimited.
    """

    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def from_model(cls, model: pin.Model, overrides: Mapping[str, tuple[float, float]] | None = None,
                   source: str = "joint_limits") -> JointLimits:
        """The model's limits, intersected with ``overrides`` ``{joint name: (lo, hi)}`` (radians/metres).

        Raises :class:`ConfigError` for an unknown joint, a non-scalar joint, or an empty intersection.
        """
        lo = np.array(model.lowerPositionLimit, dtype=float)
        hi = np.array(model.upperPositionLimit, dtype=float)
        for name, (a, b) in (overrides or {}).items():
            if not model.existJointName(name):
                raise ConfigError(f"{source}: unknown joint {name!r}; expected one of the model's joint names")
            j = model.getJointId(name)
            if model.joints[j].nq != 1 or model.joints[j].nv != 1:
                raise ConfigError(f"{source}: joint {name!r} is not a scalar joint and cannot take limits")
            i = model.joints[j].idx_q
            new_lo, new_hi = max(lo[i], float(a)), min(hi[i], float(b))
            if not new_lo <= new_hi:
                raise ConfigError(f"{source}: limits {a, b} of joint {name!r} do not overlap the model's "
                                  f"[{lo[i]}, {hi[i]}]")
            lo[i], hi[i] = new_lo, new_hi
        return cls(lo, hi)

    def _scalar(self, model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
        """(idx_q, idx_v) of the limited scalar joints (computed once per model: the joint loop
        cost 0.4 ms per call, twice per Gauss-Newton iteration)."""
        cache = self.__dict__.setdefault("_scalar_cache", {})
        key = (id(model), model.nq, model.njoints)
        if key not in cache:
            cache[key] = self._scalar_uncached(model)
        return cache[key]

    def _scalar_uncached(self, model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
        iq, iv = [], []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nq == 1 and jm.nv == 1:
                i = jm.idx_q
                if np.isfinite(self.lower[i]) and np.isfinite(self.upper[i]) and self.lower[i] <= self.upper[i]:
                    iq.append(i)
                    iv.append(jm.idx_v)
        return np.array(iq, dtype=np.int64), np.array(iv, dtype=np.int64)

    def bounds(self, model: pin.Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lb (nv,), ub (nv,)): ``lo - q <= dq <= hi - q`` on limited scalar joints, ``-+inf`` elsewhere."""
        iq, iv = self._scalar(model)
        lb, ub = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
        lb[iv] = self.lower[iq] - q[iq]
        ub[iv] = self.upper[iq] - q[iq]
        return lb, ub

    def clamp(self, model: pin.Model, q: np.ndarray) -> np.ndarray:
        """A copy of ``q`` (..., nq) with the limited scalar joints clipped into their range."""
        iq, _ = self._scalar(model)
        out = np.array(q, dtype=float, copy=True)
        out[..., iq] = np.clip(out[..., iq], self.lower[iq], self.upper[iq])
        return out


#: FloorPoints adds a link's exact lowest vertex as a row when it is this much (m) below the
#: link's lowest subsample point (below it the subsample's rows hold the vertex to within it).
REFINE_TOL = 2e-4


@dataclass(frozen=True)
class FloorPoints:
    """Hard floor clearance of bound points (reference mode ``surface_slots_all``).

    With ``refine`` (every hull vertex of the links, of which ``points`` holds a subsample) and
    ``coverage`` (per joint id, the largest distance, metres, from one of that link's vertices to
    the nearest point of ``points``), a link whose lowest point of ``points`` is less than its
    coverage above ``z_floor + band`` also gets a row for its exact lowest vertex: a vertex lies at
    most its coverage below the subsample (a rounded sole's lowest vertex falls between samples).

    Attributes:
        points: the bound-point set checked (typically every robot surface point).
        z_floor: floor height, metres.
        band: points lower than ``z_floor + band`` are candidates (metres).
        max_rows: at most this many (the lowest) rows of ``points``.
        refine: optional every-vertex set (see above).
        coverage: (njoints,) metres, with ``refine``.
    """

    points: BoundPoints
    z_floor: float = 0.0
    band: float = FLOOR_BAND
    max_rows: int = FLOOR_MAX_ROWS
    refine: BoundPoints | None = field(default=None, repr=False)
    coverage: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.refine is not None:
            jid = self.refine.joint_ids
            order = np.argsort(jid, kind="stable")
            uniq, start = np.unique(jid[order], return_index=True)
            parts = np.split(order, start[1:])
            local = self.refine.local_positions
            object.__setattr__(self, "_vertices", {int(j): (p, local[p]) for j, p in zip(uniq, parts)})

    def select(self, z: np.ndarray) -> np.ndarray:
        """Indices of the active points for heights ``z`` (N,): lowest first, ties by index."""
        cand = np.flatnonzero(z < self.z_floor + self.band)
        order = np.lexsort((cand, z[cand]))
        return cand[order[: self.max_rows]]

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
             kin: PointKinematics | None = None) -> ConstraintRows:
        """The floor rows at q.  ``kin`` (all points at q) avoids recomputation."""
        if kin is not None and kin.points is self.points:
            idx = self.select(kin.positions[:, 2])
            k = kin.take(idx)
            nf = _near_floor(np.arange(len(self.points)), self.points.joint_ids, kin.positions[:, 2])
            near, z_near = nf.index, nf.heights
        else:
            pin.computeJointJacobians(model, data, q)
            nf = self.points.below(data, self.z_floor + self.band)  # links near the floor only
            near, z_near = nf.index, nf.heights
            idx = near[self.select(z_near)]
            k = self.points.evaluate(model, data, idx=idx, update=False)
        A, z, ids = k.Jp[:, 2, :], k.positions[:, 2], idx
        if self.refine is not None and len(near):
            # a row only where the subsample is more than REFINE_TOL above the exact lowest vertex
            low = self._lowest_vertices(data, nf.joints, nf.lowest, tol=REFINE_TOL)
            if len(low):
                kv = self.refine.evaluate(model, data, idx=low, update=False)
                A = np.concatenate([A, kv.Jp[:, 2, :]])
                z = np.concatenate([z, kv.positions[:, 2]])
                ids = np.concatenate([ids, len(self.points) + low])  # distinct from the subsample's
        return ConstraintRows(A, self.z_floor - z, np.full(len(z), np.inf), "floor_points", ids=ids)

    def lowest(self, data: pin.Data) -> float:
        """The lowest height (m) of ``points`` and ``refine`` at the placements in ``data`` (run
        ``pin.forwardKinematics`` first): exact when it is below ``z_floor``, else some height
        >= ``z_floor`` (only links that can reach the floor are read)."""
        nf = self.points.below(data, self.z_floor)
        if not len(nf.index):
            return np.inf
        out = float(nf.heights.min())
        if self.refine is not None:
            low = self._lowest_vertices(data, nf.joints, nf.lowest, self.z_floor)
            if len(low):
                out = min(out, float(self.refine.heights(data, low).min()))
        return out

    def _lowest_vertices(self, data: pin.Data, joints: np.ndarray, lowest: np.ndarray,
                         below: float | None = None, tol: float = 0.0) -> np.ndarray:
        """Indices into ``refine`` of the lowest vertex of each link (``joints``, whose points'
        lowest heights are ``lowest``) that may reach below ``below`` (default the band's top) and
        does, and lies more than ``tol`` below the link's points."""
        top = self.z_floor + self.band if below is None else below
        low = dict(zip(joints.tolist(), lowest.tolist()))
        links = [j for j in joints[lowest - self.coverage[joints] < top].tolist() if j in self._vertices]
        if not links:
            return np.zeros(0, dtype=np.int64)
        R, o = joint_placements(data, links)
        out = []
        for j, r, oz in zip(links, R[:, 2, :], o[:, 2]):
            idx, local = self._vertices[j]
            h = local @ r + oz
            i = int(np.argmin(h))
            if h[i] < top and h[i] < low[j] - tol:
                out.append(idx[i])
        return np.asarray(out, dtype=np.int64)


def _near_floor(index: np.ndarray, joint_ids: np.ndarray, z: np.ndarray) -> NearFloor:
    """The :class:`NearFloor` of the points ``index`` (M,) on ``joint_ids`` (M,) at heights ``z`` (M,)."""
    joints, inv = np.unique(joint_ids, return_inverse=True)
    lowest = np.full(len(joints), np.inf)
    np.minimum.at(lowest, inv, z)
    return NearFloor(index, z, joints, lowest)


def _distance_rows(model: pin.Model, data: pin.Data, D: Distances, margin: float, max_rows: int,
                   name: str) -> ConstraintRows:
    order = np.argsort(D.phi, kind="stable")[:max_rows]
    D = D.select(order)
    A = D.jacobians(model, data)
    return ConstraintRows(A, margin - D.phi, np.full(len(D.phi), np.inf), name, ids=D.pair_index)


@dataclass(frozen=True)
class FloorCollision:
    """Convex collision geometry stays above the floor: phi + dphi >= margin.

    Attributes:
        collision_set: the robot's :class:`~umr_pin.robot.collision.CollisionSet` (it keeps its own
            workspace: one per thread).
        z_floor: floor height, metres.
        margin: metres (0: touching allowed, no penetration).
        threshold: objects with phi below it get a row (metres).
        max_rows: at most this many rows (the closest).
    """

    collision_set: object = field(repr=False)
    z_floor: float = 0.0
    margin: float = 0.0
    threshold: float = COLLISION_THRESHOLD
    max_rows: int = 64

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
             kin: PointKinematics | None = None) -> ConstraintRows:
        """Rows at q (runs ``computeJointJacobians``)."""
        pin.computeJointJacobians(model, data, q)
        D = floor_distances(self.collision_set, q, self.z_floor, self.threshold)
        return _distance_rows(model, data, D, self.margin, self.max_rows, "floor_collision")


@dataclass(frozen=True)
class SelfCollision:
    """Non-adjacent links' convex objects keep apart: phi + n^T (J_w2 - J_w1) dq >= margin.

    Attributes:
        collision_set: the robot's :class:`~umr_pin.robot.collision.CollisionSet` (its pairs exclude
            adjacent links, registry exclusions and pairs touching at the T-pose).
        margin: metres (reference -0.001).
        threshold: candidate distance (metres).
        max_rows: at most this many rows (the closest pairs).
    """

    collision_set: object = field(repr=False)
    margin: float = SELF_COLLISION_MARGIN
    threshold: float = COLLISION_THRESHOLD
    max_rows: int = 64

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
             kin: PointKinematics | None = None) -> ConstraintRows:
        """Rows at q (runs ``computeJointJacobians``)."""
        pin.computeJointJacobians(model, data, q)
        D = self_distances(self.collision_set, q, self.threshold)
        return _distance_rows(model, data, D, self.margin, self.max_rows, "self_collision")
