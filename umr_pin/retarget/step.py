"""One frame of Stage II: damped Gauss-Newton iterations over residual and constraint blocks.

Iteration k at q_k:
  1. J^T J, J^T r of the residual blocks at q_k (sharing one bound-point kinematics pass; the point
     blocks summed per joint, :class:`~umr_pin.retarget.blocks.NormalEquations`);
  2. lb, ub = joint-limit bounds; rows = constraint blocks linearised at q_k;
  3. dq = StepQP.solve_normal(J^T J, J^T r, lb, ub, rows)     (see :mod:`umr_pin.retarget.qp`);
  4. q_{k+1} = clamp(pin.integrate(q_k, dq)).
:class:`FrameSolver` runs ``iters`` iterations (``first_iters`` on the first frame of a pass), stops
early when ||dq|| or the relative cost change falls below a tolerance and the blocks that can check
themselves exactly (the no-slip rows' ``violation``) hold within ``hold_tol``, and reports the frame
cost AFTER the last step (mean squared residual row at the returned q; the reference reports it
before the final step).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin

from umr_pin.errors import ConfigError
from umr_pin.retarget.blocks import NormalEquations, ResidualBlock
from umr_pin.retarget.constraints import ConstraintRows, JointLimits
from umr_pin.retarget.points import BoundPoints, PointKinematics
from umr_pin.retarget.qp import FLAG_TRUST_REGION, QPSettings, StepQP
from umr_pin.retarget.smoothness import VelocitySmoothness

log = logging.getLogger(__name__)


class ConstraintBlock(Protocol):
    """Anything with ``rows(model, data, q, kin=None) -> ConstraintRows``.

    A block may also offer ``violation(data) -> float``: how far (m) the configuration whose
    placements ``data`` holds is outside its rows, exactly (not linearised), <= 0 inside; the
    solver does not stop early while it exceeds ``SolverSettings.hold_tol``.  A block that keeps
    its rows over a frame's iterations offers ``reset()`` (forget them): the solver calls it before
    such an extra iteration (rows shifted from a distant iterate made those QPs infeasible, iCub
    CMU 131_03: 28 frames in slack fallbacks, 6 instead of 70 frames/s), after a trust-region
    step, and before the feasibility test at the frame's last iterate.  The blocks without
    ``violation`` are the ones that test reads (floor, collision, scene rows).
    """

    def rows(self, model: pin.Model, data: pin.Data, q: np.ndarray,
             kin: PointKinematics | None = None) -> ConstraintRows: ...


def _reset(constraints: Sequence[ConstraintBlock]) -> None:
    """Make every block that caches its rows read them again at its next ``rows`` call."""
    for c in constraints:
        if hasattr(c, "reset"):
            c.reset()


def _held(constraints: Sequence[ConstraintBlock], data: pin.Data, tol: float) -> bool:
    """Whether every block with a ``violation`` is within ``tol`` at the placements in ``data``."""
    return tol == float("inf") or all(c.violation(data) <= tol for c in constraints if hasattr(c, "violation"))


@dataclass(frozen=True)
class SolverSettings:
    """Iteration settings of :class:`FrameSolver`.

    Attributes:
        iters: Gauss-Newton iterations per frame (reference 1).
        first_iters: iterations at the first frame of a pass (reference 15).
        step_tol: stop when ||dq||_2 is below it.
        cost_tol: stop when the cost changed by less than this fraction.
        hold_tol: but not while a constraint block that can tell (``violation``, the no-slip rows)
            is violated by more than this at the new iterate (m): the rows hold the LINEARISED
            motion, and a long step can still drag a held foot (GR2T2 demo frame 163: |dq| 0.29,
            rows met, held points 5 mm out of their 0.33 mm band after the step).
        feasibility_tol: at the end of a frame, read the other constraint blocks' rows afresh at
            the last iterate q (``lower <= A 0 <= upper`` exactly, not shifted from an earlier
            iterate) and, while one is violated by more than this (m; inf: off), take the
            smallest step back inside them (min ||dq||^2 under every row).  A long step meets
            its linearised floor and collision rows and can still end inside: a pair beyond the
            collision threshold at the frame's start is not in its rows at all.
        feasibility_iters: at most this many of those steps per frame.
        qp: settings of the step QP.
    """

    iters: int = 1
    first_iters: int = 15
    step_tol: float = 1e-6
    cost_tol: float = 1e-6
    hold_tol: float = float("inf")
    feasibility_tol: float = float("inf")
    feasibility_iters: int = 0
    qp: QPSettings = field(default_factory=QPSettings)

    def __post_init__(self) -> None:
        if not self.hold_tol > 0:
            raise ConfigError(f"SolverSettings: hold_tol must be > 0 (m; inf: off), got {self.hold_tol}")
        if self.iters < 1 or self.first_iters < 1:
            raise ConfigError(f"SolverSettings: iters and first_iters must be >= 1, got {self.iters}, "
                              f"{self.first_iters}")
        if not (self.feasibility_tol > 0 and self.feasibility_iters >= 0):
            raise ConfigError(f"SolverSettings: feasibility_tol must be > 0 (m; inf: off) and feasibility_iters "
                              f">= 0, got {self.feasibility_tol}, {self.feasibility_iters}")


@dataclass(frozen=True)
class FrameResult:
    """Outcome of one frame.

    Attributes:
        q: (nq,) the solved configuration.
        cost: mean squared residual row at ``q`` (after the last step).
        flags: OR of the step flags (1 QP fallback, 2 trust region hit, 4 constraint relaxed).
        iterations: steps taken (Gauss-Newton, then any back inside the rows: ``feasibility_tol``).
        solves: QP solves spent.
    """

    q: np.ndarray
    cost: float
    flags: int
    iterations: int
    solves: int


@dataclass(frozen=True)
class Linearisation:
    """The residual blocks at one q.

    Attributes:
        equations: their :class:`~umr_pin.retarget.blocks.NormalEquations` (``J^T J`` and ``J^T r``
            are formed when the step reads them: not after a frame's last iteration).
        cost: mean squared residual row (0 without rows).
        kin: the shared bound-point kinematics at q (or ``None``).
    """

    equations: NormalEquations
    cost: float
    kin: PointKinematics | None


class FrameSolver:
    """Iterates Gauss-Newton steps for one frame; keep one per robot and pass (it owns the QP object).

    Args:
        model: the Pinocchio model (free-flyer root expected at q[0:7]).
        limits: joint limits (default: the model's).
        settings: :class:`SolverSettings`.
        trust_dofs: DoFs under the trust region (default: all but the six root DoFs).
    """

    def __init__(self, model: pin.Model, limits: JointLimits | None = None,
                 settings: SolverSettings = SolverSettings(), trust_dofs: np.ndarray | None = None) -> None:
        self.model = model
        self.data = model.createData()
        self.limits = limits or JointLimits.from_model(model)
        self.settings = settings
        self.qp = StepQP(model.nv, trust_dofs, settings.qp)
        # kinematics of the last linearisation: the next frame starts where this one ended (warm
        # start q_init = previous result), so its first pass over the points is reused
        self._kin_cache: tuple[np.ndarray, BoundPoints, PointKinematics] | None = None

    def kinematics(self, q: np.ndarray, points: BoundPoints) -> PointKinematics:
        """``points.evaluate(model, data, q)``, reused when the last call had the same q and points.

        Always leaves ``data`` at ``q`` (joint placements and Jacobians).
        """
        c = self._kin_cache
        if c is not None and c[1] is points and np.array_equal(c[0], q):
            pin.computeJointJacobians(self.model, self.data, q)  # keep data consistent for the blocks
            return c[2]
        kin = points.evaluate(self.model, self.data, q)
        self._kin_cache = (np.array(q, dtype=float, copy=True), points, kin)
        return kin

    def linearise(self, q: np.ndarray, residuals: Sequence[ResidualBlock],
                  points: BoundPoints | None = None) -> Linearisation:
        """The :class:`Linearisation` at ``q``; its ``kin`` is the shared kinematics of ``points``."""
        kin = self.kinematics(q, points) if points is not None else None
        ne = NormalEquations(residuals, self.model, self.data, q, kin)
        return Linearisation(ne, ne.sum_squares / ne.rows if ne.rows else 0.0, kin)

    def step(self, q: np.ndarray, residuals: Sequence[ResidualBlock], constraints: Sequence[ConstraintBlock] = (),
             points: BoundPoints | None = None, linearisation: Linearisation | None = None):
        """One iteration: returns (q_next, StepResult, cost at q)."""
        lin = linearisation if linearisation is not None else self.linearise(q, residuals, points)
        lb, ub = self.limits.bounds(self.model, q)
        rows = [c.rows(self.model, self.data, q, lin.kin) for c in constraints]
        res = self.qp.solve_normal(lin.equations.JtJ, lin.equations.Jtr, lb, ub, rows)
        q_next = self.limits.clamp(self.model, pin.integrate(self.model, q, res.dq))
        return pin.normalize(self.model, q_next), res, lin.cost

    def solve(self, q_init: np.ndarray, residuals: Sequence[ResidualBlock],
              constraints: Sequence[ConstraintBlock] = (), points: BoundPoints | None = None,
              first: bool = False, iters: int | None = None, final_cost: bool = True) -> FrameResult:
        """Run the iterations of one frame from ``q_init`` (the warm start).

        ``final_cost=False``: a caller that reads only ``q`` (the post-processing re-solves) skips
        the linearisation after the last iteration; the result's cost is then NaN when the
        iteration limit ended the loop.
        """
        n_iter = iters if iters is not None else (self.settings.first_iters if first else self.settings.iters)
        q = self.limits.clamp(self.model, np.asarray(q_init, dtype=float))
        lin = self.linearise(q, residuals, points)
        cost = lin.cost
        flags, solves, done = 0, 0, 0
        for _ in range(n_iter):
            q_next, res, _ = self.step(q, residuals, constraints, points, lin)
            flags |= res.flags
            solves += res.solves
            done += 1
            if done == n_iter and not final_cost:
                return FrameResult(q_next, float("nan"), flags, done, solves)
            lin = self.linearise(q_next, residuals, points)
            new_cost = lin.cost
            small_step = float(np.linalg.norm(res.dq)) < self.settings.step_tol
            # |change| and not decrease: a step that restores feasibility may raise the cost
            small_gain = abs(cost - new_cost) < self.settings.cost_tol * max(cost, 1e-300)
            q, cost = q_next, new_cost
            if res.flags & FLAG_TRUST_REGION:
                # a long step: rows cached at the frame's first iterate (shifted linearly since)
                # miss the pairs it brought within the threshold (Talos CMU 131_01 frame 57: three
                # 0.4 rad steps ended 109 mm inside an arm-torso pair); read them again at q
                _reset(constraints)
            if small_step or small_gain:
                if _held(constraints, self.data, self.settings.hold_tol):
                    break
                # going on for the held feet: rows cached at the frame's first iterate (shifted
                # linearly since) are re-read here, after a step long enough to drag a foot
                _reset(constraints)
        restored, kin = 0, lin.kin
        while restored < self.settings.feasibility_iters and self._outside(q, constraints, kin):
            # the smallest step back inside the rows read at q: more Gauss-Newton steps on the
            # frame's own residuals moved it on (iCub CMU 131_03: 0.98 rad) into other contacts
            keep = VelocitySmoothness(np.array(q, dtype=float, copy=True))
            q, res, _ = self.step(q, [keep], constraints, None, self.linearise(q, [keep]))
            flags |= res.flags
            solves += res.solves
            done += 1
            restored += 1
            kin = self.kinematics(q, points) if points is not None else None
        if restored:
            lin = self.linearise(q, residuals, points)
            cost = lin.cost
        return FrameResult(q, cost, flags, done, solves)

    def _outside(self, q: np.ndarray, constraints: Sequence[ConstraintBlock], kin: PointKinematics | None) -> bool:
        """Whether a block without ``violation`` (those are held by ``hold_tol``) has rows violated by
        more than ``feasibility_tol`` at ``q`` itself.  A block that caches its rows (``reset``) is
        made to read them at ``q``: the next iteration, or the next frame warm-started at ``q``,
        then reuses them instead of shifting stale ones."""
        tol = self.settings.feasibility_tol
        if tol == float("inf"):
            return False
        zero = np.zeros(self.model.nv)
        worst = 0.0
        for c in constraints:
            if hasattr(c, "violation"):
                continue
            _reset([c])
            worst = max(worst, c.rows(self.model, self.data, q, kin).violation(zero))
        return worst > tol
