"""Bidirectional warm start: pick per frame between candidate trajectories with a Viterbi pass.

With S candidate configurations per frame (forward pass, backward pass: S = 2), per-frame costs
c_t(s) and the Lie-group difference ``q_a (-) q_b = pin.difference(model, q_b, q_a)`` (nv,):

    dp_0(s) = c_0(s)
    dp_t(s) = c_t(s) + min_s' [ dp_{t-1}(s') + kappa ||q_t^s (-) q_{t-1}^s'||_W^2 + sigma [s != s'] ]

then backtrack from argmin_s dp_{T-1}(s).  The norm covers joints AND root (the reference excludes
the root), weighted per DoF by W (default: ones; the root translation is in metres, rotations and
revolute joints in radians).  Reference: kappa = 0.1, sigma = 0.01.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from umr_pin.errors import ConfigError, InputError

#: Reference continuity cost kappa.
CONTINUITY_COST = 0.1
#: Reference switch cost sigma.
SWITCH_COST = 0.01


@dataclass(frozen=True)
class DPSettings:
    """Weights of the Viterbi selection.

    Attributes:
        continuity_cost: kappa, multiplies the squared weighted step between chosen frames.
        switch_cost: sigma, paid each time the chosen candidate changes.
        dof_weights: optional (nv,) per-DoF weights of the step norm (default: ones).
    """

    continuity_cost: float = CONTINUITY_COST
    switch_cost: float = SWITCH_COST
    dof_weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("continuity_cost", "switch_cost"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"DPSettings.{name} must be finite and >= 0, got {v}")


@dataclass(frozen=True)
class DPResult:
    """Chosen candidate per frame.

    Attributes:
        choice: (T,) int, index of the chosen candidate (0 forward, 1 backward for two passes).
        qpos: (T, nq) the chosen configurations.
        cost: the optimal total dp value.
        switches: number of frames where the choice changes.
    """

    choice: np.ndarray
    qpos: np.ndarray
    cost: float
    switches: int


def transition_costs(model: pin.Model, candidates: np.ndarray, dof_weights: np.ndarray | None = None) -> np.ndarray:
    """Squared weighted steps (T-1, S, S): ``[t, s', s] = ||q_{t+1}^s (-) q_t^s'||_W^2``.

    ``candidates`` is (S, T, nq).
    """
    S, T, _ = candidates.shape
    w = np.ones(model.nv) if dof_weights is None else np.asarray(dof_weights, dtype=float)
    if w.shape != (model.nv,):
        raise InputError(f"transition_costs: dof_weights must be ({model.nv},), got {w.shape}")
    out = np.empty((max(T - 1, 0), S, S))
    for t in range(T - 1):
        for a in range(S):
            for b in range(S):
                d = pin.difference(model, candidates[a, t], candidates[b, t + 1])
                out[t, a, b] = float(np.dot(w, d * d))
    return out


def viterbi(costs: np.ndarray, transitions: np.ndarray, continuity_cost: float = CONTINUITY_COST,
            switch_cost: float = SWITCH_COST) -> tuple[np.ndarray, float]:
    """Optimal state sequence (T,) and its total cost.

    Args:
        costs: (T, S) per-frame costs c_t(s).
        transitions: (T-1, S, S) step costs before kappa, ``[t, s', s]`` from frame t to t+1.
    """
    costs = np.asarray(costs, dtype=float)
    T, S = costs.shape
    if transitions.shape != (max(T - 1, 0), S, S):
        raise InputError(f"viterbi: transitions must be ({T - 1}, {S}, {S}), got {transitions.shape}")
    if not (np.isfinite(costs).all() and np.isfinite(transitions).all()):
        raise InputError("viterbi: costs and transitions must be finite")
    switch = switch_cost * (1.0 - np.eye(S))
    dp = costs[0].copy()
    back = np.zeros((T, S), dtype=np.int64)
    for t in range(1, T):
        total = dp[:, None] + continuity_cost * transitions[t - 1] + switch  # [s', s]
        back[t] = np.argmin(total, axis=0)
        dp = costs[t] + total[back[t], np.arange(S)]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmin(dp))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path, float(dp.min())


def select_trajectory(model: pin.Model, candidates: np.ndarray, costs: np.ndarray,
                      settings: DPSettings = DPSettings()) -> DPResult:
    """Viterbi choice among ``candidates`` (S, T, nq) with per-frame ``costs`` (T, S)."""
    candidates = np.asarray(candidates, dtype=float)
    if candidates.ndim != 3 or candidates.shape[2] != model.nq:
        raise InputError(f"select_trajectory: candidates must be (S, T, {model.nq}), got {candidates.shape}")
    S, T, _ = candidates.shape
    costs = np.asarray(costs, dtype=float)
    if costs.shape != (T, S):
        raise InputError(f"select_trajectory: costs must be ({T}, {S}), got {costs.shape}")
    trans = transition_costs(model, candidates, settings.dof_weights)
    path, total = viterbi(costs, trans, settings.continuity_cost, settings.switch_cost)
    return DPResult(path, candidates[path, np.arange(T)], total, int(np.count_nonzero(np.diff(path))))


def merge_bidirectional(model: pin.Model, q_forward: np.ndarray, q_backward: np.ndarray,
                        cost_forward: np.ndarray, cost_backward: np.ndarray,
                        settings: DPSettings = DPSettings()) -> DPResult:
    """Forward / backward passes (T, nq) and their frame costs (T,) -> the Viterbi merge (0 fwd, 1 bwd)."""
    qf, qb = np.asarray(q_forward, dtype=float), np.asarray(q_backward, dtype=float)
    cf, cb = np.asarray(cost_forward, dtype=float), np.asarray(cost_backward, dtype=float)
    if qf.shape != qb.shape or cf.shape != (len(qf),) or cb.shape != (len(qf),):
        raise InputError(f"merge_bidirectional: passes must both be (T, nq) with costs (T,); got {qf.shape}, "
                         f"{qb.shape}, costs {cf.shape}, {cb.shape}")
    return select_trajectory(model, np.stack([qf, qb]), np.stack([cf, cb], axis=1), settings)
