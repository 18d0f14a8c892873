"""Trajectory post-filter: quadratic ("LQR") smoothing of every column, root orientation included.

Per column x (T,), with the raw values r and finite-difference matrices D_k ((T-k), T):

    min_x  ||x - r||^2 + w1 ||D1 x||^2 + w2 ||D2 x||^2 + w3 ||D3 x||^2,    x_0 = r_0, x_{T-1} = r_{T-1}

(reference weights w1 = 0, w2 = 0.1, w3 = 0.01).  With the endpoints eliminated the normal equations
(I + Q_ii) x_i = r_i - Q_ib r_b, Q = sum_k w_k D_k^T D_k, are symmetric positive definite and banded
(bandwidth 3), solved for all columns at once with ``scipy.linalg.solveh_banded``: O(T).

Root orientation (the reference leaves it unfiltered): in the tangent space of the raw trajectory.
With the body-frame increments omega_t = log(R_t^T R_{t+1}) (rotation vectors, radians) and their
running sum c_t = sum_{s<t} omega_s (an unwrapped coordinate: no jump at pi), the same filter gives
y = smooth(c); the correction delta_t = y_t - c_t is applied as R'_t = R_t exp(delta_t).  For
rotations about a fixed axis this is exactly the scalar filter on the angle; otherwise it is one
Gauss-Newton step that ignores the transport between neighbouring frames (corrections are small).
The output quaternions are unit by construction and keep the input's sign hemisphere.

Point rows (:class:`FrameRows`): the columns above are smoothed independently, so a planted foot
creeps (each joint's small change moves the foot).  The retargeter passes linearised rows that tie
the filter to the robot's points: with z_t the filter's correction of frame t (world translation,
the body-frame rotation delta above, joint values) and dq_t = M_t z_t its Pinocchio tangent
(M_t = diag(R_t^T, I, I): the free-flyer's linear velocity is in the body frame),

    min  sum_columns [...above...]  +  sum_rows || r + A dq_t - B dq_{t-1} ||^2

(e.g. a held point's horizontal step between frames, a near-floor point's height change).  The
columns these rows read are solved jointly: one banded system (bandwidth 3 frames of m columns,
time-major) per window of at most ``COUPLED_WINDOW`` frames, overlapped by ``COUPLED_OVERLAP``
frames on each side (so memory stays bounded on long clips); the other columns as above.

Afterwards the joints are clipped to their limits; the floor is NOT re-checked here: pass a
``project`` hook (e.g. the solver's floor re-projection) to :func:`filter_trajectory`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from math import comb

import numpy as np
import pinocchio as pin
from scipy import sparse
from scipy.linalg import solveh_banded
from scipy.spatial.transform import Rotation

from umr_pin.conventions import ROOT_NQ, ROOT_NV
from umr_pin.errors import ConfigError, InputError
from umr_pin.retarget.constraints import JointLimits

#: ``project(qpos (T, nq)) -> (T, nq)``: a re-projection hook run after filtering and clamping.
ProjectFn = Callable[[np.ndarray], np.ndarray]

#: Frames per banded solve of the coupled columns, and the frames added on each side of a window
#: (kept out of the answer).  The filter's own response decays within a few frames; 128 frames
#: cover a held foot's chain of rows over a 4-second stance at 30 fps.
COUPLED_WINDOW = 1024
COUPLED_OVERLAP = 128
#: A coupled joint value the filter pushes out of its limits by more than LIMIT_TOL (rad or m) is
#: held at the bound by a row of this weight (a cost of 1e8 per rad^2) and the window solved
#: again, up to LIMIT_ROUNDS times.
LIMIT_ROW = 1e4
LIMIT_TOL = 1e-6
LIMIT_ROUNDS = 3


@dataclass(frozen=True)
class FrameRows:
    """Linearised point rows of the trajectory filter at frame ``t``: ``r + A dq_t - B dq_{t-1}``.

    ``dq_s`` (nv,) is the filter's correction of frame s in Pinocchio's tangent at the raw
    configuration; every row is already scaled by the square root of its cost.

    Attributes:
        t: frame index (row of ``qpos``).
        r: (k,) the rows' value at the raw trajectory.
        A: (k, nv) their Jacobian w.r.t. dq_t.
        B: (k, nv) minus their Jacobian w.r.t. dq_{t-1} (t >= 1), or ``None``: the rows read frame t only.
    """

    t: int
    r: np.ndarray
    A: np.ndarray
    B: np.ndarray | None = None


#: ``rows(start, stop)``: the :class:`FrameRows` of the frames start <= t < stop (one window of the
#: coupled solve; rows outside it are ignored).
RowSource = Callable[[int, int], Sequence[FrameRows]]


@dataclass(frozen=True)
class FilterSettings:
    """Weights and switches of the trajectory filter.

    Attributes:
        w1, w2, w3: weights of the first, second and third differences (per frame^k, unitless).
        root_translation: filter root x, y, z.
        root_orientation: filter the root orientation in its tangent space.
        anchor_start, anchor_end: keep the first / last frame unchanged.
    """

    w1: float = 0.0
    w2: float = 0.1
    w3: float = 0.01
    root_translation: bool = True
    root_orientation: bool = True
    anchor_start: bool = True
    anchor_end: bool = True

    def __post_init__(self) -> None:
        for name in ("w1", "w2", "w3"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"FilterSettings.{name} must be finite and >= 0, got {v}")


def _difference_gram(T: int, settings: FilterSettings) -> sparse.csr_matrix:
    """Q = sum_k w_k D_k^T D_k (T, T), sparse, with D_k the k-th forward difference ((T-k), T)."""
    Q = sparse.csr_matrix((T, T))
    for k, w in ((1, settings.w1), (2, settings.w2), (3, settings.w3)):
        if w == 0.0 or T <= k:
            continue
        stencil = [(-1.0) ** (k - i) * comb(k, i) for i in range(k + 1)]
        D = sparse.diags(stencil, offsets=list(range(k + 1)), shape=(T - k, T))
        Q = Q + w * (D.T @ D)
    return Q.tocsr()


def smooth_columns(X: np.ndarray, settings: FilterSettings = FilterSettings()) -> np.ndarray:
    """Smooth every column of ``X`` (T, k) (or (T,)) with the quadratic filter, endpoints as set."""
    X = np.asarray(X, dtype=float)
    squeeze = X.ndim == 1
    Xc = X[:, None] if squeeze else X
    T = Xc.shape[0]
    if not np.isfinite(Xc).all():
        raise InputError("smooth_columns: the trajectory holds NaN or infinite values")
    fixed = np.zeros(T, dtype=bool)
    if T:
        fixed[0] |= settings.anchor_start
        fixed[-1] |= settings.anchor_end
    free = np.flatnonzero(~fixed)
    if len(free) == 0 or T < 2:
        return X.copy()
    Q = _difference_gram(T, settings)
    # only the first and last frame can be fixed, so the free block is a contiguous range and the
    # system (I + Q_ii) stays banded (bandwidth 3): upper banded form, row 3 - u holds diagonal u
    lo, hi = free[0], free[-1] + 1
    Qii = Q[lo:hi, lo:hi]
    ab = np.zeros((4, hi - lo))
    for u in range(4):
        ab[3 - u, u:] = Qii.diagonal(u)
    ab[3] += 1.0
    rhs = Xc[lo:hi] - Q[lo:hi][:, np.flatnonzero(fixed)] @ Xc[fixed]
    out = Xc.copy()
    out[lo:hi] = solveh_banded(ab, rhs)
    return out[:, 0] if squeeze else out


def _rotation_coordinates(quat_xyzw: np.ndarray) -> tuple[Rotation, np.ndarray]:
    """(R, c): the rotations and their unwrapped coordinate c_t = sum_{s<t} log(R_s^T R_{s+1}) (T, 3)."""
    R = Rotation.from_quat(quat_xyzw)  # scipy order is x, y, z, w
    inc = (R[:-1].inv() * R[1:]).as_rotvec()
    return R, np.vstack([np.zeros(3), np.cumsum(inc, axis=0)])


def _rotated(R: Rotation, delta: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """R_t exp(delta_t) as x,y,z,w quaternions in the hemisphere of ``quat_xyzw``."""
    out = (R * Rotation.from_rotvec(delta)).as_quat()
    out[np.sum(out * quat_xyzw, axis=1) < 0] *= -1.0
    return out


def smooth_rotations(quat_xyzw: np.ndarray, settings: FilterSettings = FilterSettings()) -> np.ndarray:
    """Smooth unit quaternions (T, 4), x,y,z,w, in the tangent space of the raw trajectory (see module doc)."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise InputError(f"smooth_rotations: quaternions must be (T, 4), got {q.shape}")
    if len(q) < 3:
        return q / np.linalg.norm(q, axis=1, keepdims=True)
    R, c = _rotation_coordinates(q)
    return _rotated(R, smooth_columns(c, settings) - c, q)


def _solve_window(base: np.ndarray, settings: FilterSettings, rows: list, fix_start: bool, fix_end: bool,
                  lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Corrections Z (T, m) of the coupled columns ``base`` (T, m) of one window.

    ``rows``: (t, r, A, B) with t local to the window and A, B (k, m) in filter coordinates.
    Minimises sum_j ||z_j||^2 + (base_j + z_j)^T Q (base_j + z_j) + sum ||r + A z_t - B z_{t-1}||^2
    over the free frames (a fixed frame keeps z = 0) by one banded Cholesky solve, time-major
    (unknown t * m + j): Q couples frames up to 3 apart (offset 3m), a row pair frames t - 1 and t.

    Limits ``lower``, ``upper`` (m,): clipping the answer afterwards would move the points the rows
    hold (a knee pushed past its limit and clipped back slides the foot: Romeo demo planted sliding
    0.3 -> 7 cm/s), so a value out of its range is held at the bound instead, by a row of weight
    :data:`LIMIT_ROW` (a diagonal term), and the system solved again with the others free to
    absorb it, at most :data:`LIMIT_ROUNDS` times (the caller still clips whatever is left).
    """
    T, m = base.shape
    fixed = np.zeros(T, dtype=bool)
    fixed[0] |= fix_start
    fixed[-1] |= fix_end
    Z = np.zeros((T, m))
    free = np.flatnonzero(~fixed)
    if len(free) == 0 or m == 0:
        return Z
    lo, hi = int(free[0]), int(free[-1]) + 1  # only the end frames can be fixed: a contiguous range
    nf, u = hi - lo, 3 * m
    Q = _difference_gram(T, settings)
    ab = np.zeros((u + 1, nf * m))  # upper banded form: ab[u + i - j, j] = H[i, j]
    for d in range(min(4, nf)):
        ab[u - d * m, d * m:] = np.repeat(Q.diagonal(d)[lo:hi - d] + (1.0 if d == 0 else 0.0), m)
    g = np.asarray(Q @ base)[lo:hi]  # gradient at z = 0 of the difference terms, (nf, m)
    D = np.zeros((nf, m, m))  # diagonal blocks of the rows
    O = np.zeros((nf, m, m))  # O[k]: block (k - 1, k)
    for t, r, A, B in rows:
        k = t - lo
        if 0 <= k < nf:
            D[k] += A.T @ A
            g[k] += A.T @ r
        if B is not None and 0 <= k - 1 < nf:
            D[k - 1] += B.T @ B
            g[k - 1] -= B.T @ r
            if k < nf:
                O[k] -= B.T @ A
    iu, ju = np.triu_indices(m)
    ab[(u + iu - ju)[None, :], (np.arange(nf) * m)[:, None] + ju[None, :]] += D[:, iu, ju]
    if nf > 1:
        io, jo = (x.reshape(-1) for x in np.meshgrid(np.arange(m), np.arange(m), indexing="ij"))
        ab[(u - m + io - jo)[None, :], (np.arange(1, nf) * m)[:, None] + jo[None, :]] += O[1:, io, jo]
    held = np.zeros((nf, m), dtype=bool)
    for _ in range(LIMIT_ROUNDS + 1):
        z = solveh_banded(ab, -g.reshape(-1)).reshape(nf, m)
        y = base[lo:hi] + z
        out = ((y < lower - LIMIT_TOL) | (y > upper + LIMIT_TOL)) & ~held
        if not out.any():
            break
        held |= out
        k, j = np.nonzero(out)
        bound = np.where(y[k, j] < lower[j], lower[j], upper[j])
        ab[u, k * m + j] += LIMIT_ROW ** 2
        g[k, j] -= LIMIT_ROW ** 2 * (bound - base[lo + k, j])
    Z[lo:hi] = z
    return Z


def _windows(T: int) -> list[tuple[int, int, int, int]]:
    """(a, b, s, e): the frames [a, b) kept from the solve over [s, e) (:data:`COUPLED_WINDOW`)."""
    if T <= COUPLED_WINDOW + 2 * COUPLED_OVERLAP:
        return [(0, T, 0, T)]
    return [(a, min(T, a + COUPLED_WINDOW), max(0, a - COUPLED_OVERLAP),
             min(T, a + COUPLED_WINDOW + COUPLED_OVERLAP)) for a in range(0, T, COUPLED_WINDOW)]


def _solve_coupled(base: np.ndarray, settings: FilterSettings, groups: Callable[[int, int], list],
                   lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Corrections (T, m) of the coupled columns, window by window; ``groups(s, e)``: the row
    groups (t, r, A, B) of the frames s <= t < e in these columns."""
    T = len(base)
    Z = np.zeros_like(base)
    for a, b, s, e in _windows(T):
        local = [(t - s, r, A, B) for t, r, A, B in groups(s, e)]
        Zw = _solve_window(base[s:e], settings, local, settings.anchor_start and s == 0,
                           settings.anchor_end and e == T, lower, upper)
        Z[a:b] = Zw[a - s:b - s]
    return Z


def _scalar_joint_columns(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """(idx_q, idx_v) of the scalar joints (nq == nv == 1), in model order."""
    js = [model.joints[j] for j in range(1, model.njoints) if model.joints[j].nq == 1 and model.joints[j].nv == 1]
    return np.array([j.idx_q for j in js], dtype=np.int64), np.array([j.idx_v for j in js], dtype=np.int64)


def has_free_flyer(model: pin.Model) -> bool:
    """Whether joint 1 is a free-flyer (nq 7, nv 6) at q[0:7]."""
    return model.njoints > 1 and model.joints[1].nq == ROOT_NQ and model.joints[1].nv == ROOT_NV \
        and model.joints[1].idx_q == 0


def filter_trajectory(model: pin.Model, qpos: np.ndarray, settings: FilterSettings = FilterSettings(),
                      limits: JointLimits | None = None, project: ProjectFn | None = None,
                      rows: Sequence[FrameRows] | RowSource = ()) -> np.ndarray:
    """Filter a trajectory (T, nq) in Pinocchio layout; returns a new (T, nq) array.

    Scalar joints always; the root translation / orientation as ``settings`` says (only for a
    free-flyer root).  With point ``rows`` (:class:`FrameRows`, linearised at ``qpos``) the
    columns they read are solved jointly with them (module doc); without, every column alone.
    ``rows`` may be a :data:`RowSource` instead, asked window by window (memory stays bounded on
    long clips); every column is then solved jointly.  Then joints are clipped to ``limits``
    (default: the model's) and ``project`` (if given) is applied to the whole trajectory.
    """
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise InputError(f"filter_trajectory: qpos must be (T, {model.nq}), got {qpos.shape}")
    T = len(qpos)
    out = qpos.copy()
    ff = has_free_flyer(model)
    trans, rot = ff and settings.root_translation, ff and settings.root_orientation and T >= 3
    jq, jv = _scalar_joint_columns(model)
    # filter coordinates: [root translation (world, 3)] [root rotation (body delta, 3)] [scalar joints]
    base, vidx = [], []
    if trans:
        base.append(qpos[:, :3])
        vidx.append(np.arange(3))
    if rot:
        R, c = _rotation_coordinates(qpos[:, 3:7])
        base.append(c)
        vidx.append(np.arange(3, 6))
    base.append(qpos[:, jq])
    vidx.append(jv)
    X, vidx = np.hstack(base), np.concatenate(vidx)
    m = X.shape[1]
    Rm = Rotation.from_quat(qpos[:, 3:7]).as_matrix() if trans else None

    def groups(frame_rows: Sequence[FrameRows], start: int, stop: int) -> list:
        """One (t, r, A, B) per frame start <= t < stop, A and B in filter coordinates (all m columns)."""
        def to_filter(J: np.ndarray, t: int) -> np.ndarray:
            Jf = J[:, vidx]
            if trans:
                Jf[:, :3] = J[:, :3] @ Rm[t].T  # dq_lin = R_t^T dt_world
            return Jf

        by_frame: dict[int, list[FrameRows]] = {}
        for fr in frame_rows:
            t = int(fr.t)
            k = len(fr.r)
            if not 0 <= t < T or np.shape(fr.A) != (k, model.nv) or (
                    fr.B is not None and (t == 0 or np.shape(fr.B) != (k, model.nv))):
                raise InputError(f"filter_trajectory: FrameRows at t={t} do not fit {T} frames of nv={model.nv}")
            if start <= t < stop:
                by_frame.setdefault(t, []).append(fr)
        out_groups = []
        for t in sorted(by_frame):  # one stacked group per frame
            group = by_frame[t]
            A = to_filter(np.vstack([fr.A for fr in group]).astype(float, copy=False), t)
            B = None
            if any(fr.B is not None for fr in group):
                B = to_filter(np.vstack([np.zeros_like(fr.A) if fr.B is None else fr.B for fr in group])
                              .astype(float, copy=False), t - 1)
            out_groups.append((t, np.concatenate([np.asarray(fr.r, dtype=float) for fr in group]), A, B))
        return out_groups

    coupled = np.zeros(m, dtype=bool)
    if T >= 3 and callable(rows):
        coupled[:] = True
        window_groups = lambda s, e: groups(rows(s, e), s, e)
    elif T >= 3 and len(rows):
        every = groups(rows, 0, T)
        for _, _, A, B in every:
            coupled |= np.any(A != 0.0, axis=0)
            if B is not None:
                coupled |= np.any(B != 0.0, axis=0)
        window_groups = lambda s, e: [g for g in every if s <= g[0] < e]
    limits = limits or JointLimits.from_model(model)
    Y = X.copy()
    if (~coupled).any():
        Y[:, ~coupled] = smooth_columns(X[:, ~coupled], settings)
    if coupled.any():
        cols = np.flatnonzero(coupled)
        only = lambda s, e: [(t, r, A[:, cols], None if B is None else B[:, cols]) for t, r, A, B in window_groups(s, e)]
        lo, hi = np.full(m, -np.inf), np.full(m, np.inf)
        nj = len(jq)
        lo[m - nj:], hi[m - nj:] = limits.lower[jq], limits.upper[jq]
        Y[:, coupled] = X[:, coupled] + _solve_coupled(X[:, coupled], settings, only, lo[coupled], hi[coupled])
    k = 0
    if trans:
        out[:, :3] = Y[:, :3]
        k = 3
    if rot:
        out[:, 3:7] = _rotated(R, Y[:, k:k + 3] - X[:, k:k + 3], qpos[:, 3:7])
        k += 3
    elif ff and settings.root_orientation:
        out[:, 3:7] = smooth_rotations(qpos[:, 3:7], settings)  # T < 3: normalised
    out[:, jq] = Y[:, k:]
    out = limits.clamp(model, out)
    if project is not None:
        out = np.asarray(project(out), dtype=float)
        if out.shape != qpos.shape:
            raise InputError(f"filter_trajectory: project returned {out.shape}, expected {qpos.shape}")
    return out


def temporal_summary(qpos: np.ndarray, columns: np.ndarray | None = None) -> dict[str, float]:
    """p95 of |D1 q|, |D2 q|, |D3 q| over frames and the given columns (default: all but the root)."""
    q = np.asarray(qpos, dtype=float)
    cols = np.arange(ROOT_NQ, q.shape[1]) if columns is None else np.asarray(columns)
    out = {}
    for k in (1, 2, 3):
        d = np.diff(q[:, cols], n=k, axis=0)
        out[f"p95_abs_d{k}"] = float(np.percentile(np.abs(d), 95)) if d.size else 0.0
    return out
