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

Afterwards the joints are clipped to their limits; the floor is NOT re-checked here: pass a
``project`` hook (e.g. the solver's floor re-projection) to :func:`filter_trajectory`.
"""

from __future__ import annotations

from collections.abc import Callable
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


def smooth_rotations(quat_xyzw: np.ndarray, settings: FilterSettings = FilterSettings()) -> np.ndarray:
    """Smooth unit quaternions (T, 4), x,y,z,w, in the tangent space of the raw trajectory (see module doc)."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise InputError(f"smooth_rotations: quaternions must be (T, 4), got {q.shape}")
    T = len(q)
    if T < 3:
        return q / np.linalg.norm(q, axis=1, keepdims=True)
    R = Rotation.from_quat(q)  # scipy order is x, y, z, w
    inc = (R[:-1].inv() * R[1:]).as_rotvec()
    c = np.vstack([np.zeros(3), np.cumsum(inc, axis=0)])
    delta = smooth_columns(c, settings) - c
    out = (R * Rotation.from_rotvec(delta)).as_quat()
    out[np.sum(out * q, axis=1) < 0] *= -1.0
    return out


def _scalar_joint_columns(model: pin.Model) -> np.ndarray:
    cols = [model.joints[j].idx_q for j in range(1, model.njoints)
            if model.joints[j].nq == 1 and model.joints[j].nv == 1]
    return np.array(cols, dtype=np.int64)


def has_free_flyer(model: pin.Model) -> bool:
    """Whether joint 1 is a free-flyer (nq 7, nv 6) at q[0:7]."""
    return model.njoints > 1 and model.joints[1].nq == ROOT_NQ and model.joints[1].nv == ROOT_NV \
        and model.joints[1].idx_q == 0


def filter_trajectory(model: pin.Model, qpos: np.ndarray, settings: FilterSettings = FilterSettings(),
                      limits: JointLimits | None = None, project: ProjectFn | None = None) -> np.ndarray:
    """Filter a trajectory (T, nq) in Pinocchio layout; returns a new (T, nq) array.

    Scalar joints always; the root translation / orientation as ``settings`` says (only for a
    free-flyer root).  Then joints are clipped to ``limits`` (default: the model's) and ``project``
    (if given) is applied to the whole trajectory.
    """
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise InputError(f"filter_trajectory: qpos must be (T, {model.nq}), got {qpos.shape}")
    out = qpos.copy()
    cols = _scalar_joint_columns(model)
    if has_free_flyer(model) and settings.root_translation:
        cols = np.concatenate([np.arange(3), cols])
    if len(cols):
        out[:, cols] = smooth_columns(qpos[:, cols], settings)
    if has_free_flyer(model) and settings.root_orientation:
        out[:, 3:7] = smooth_rotations(qpos[:, 3:7], settings)
    limits = limits or JointLimits.from_model(model)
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
