"""The per-frame damped Gauss-Newton step as a ProxSuite dense QP (stacking only, no kinematics).

    min_dq  1/2 ||r + J dq||^2 + mu/2 ||dq||^2
    s.t.    lb <= dq <= ub                       (box: joint limits)
            lower <= C dq <= upper               (floor / collision rows)
            ||dq_T||_2 <= eta                    (trust region on the joint DoFs T)

i.e. H = J^T J + mu I, g = J^T r.  ProxSuite has no second-order cone, so the trust region is a
Levenberg-Marquardt loop: solve with extra damping lambda on the DoFs T,
H(lambda) = H + lambda I_T, and search lambda >= 0 (secant steps on 1/||dq_T(lambda)||, which is
nearly linear in lambda, safeguarded by bisection) until (1 - tol) eta <= ||dq_T|| <= eta.  At the
solution lambda is the cone's multiplier, so this is the KKT point of the cone problem under the same
box and rows.  Where the rows need a longer step than eta (the cone problem is infeasible), lambda
stops at a cap (:data:`LAMBDA_CAP`) and the step there, the shortest the rows allow, is taken
(flag 2): the floor, collision and held-feet rows win over the trust radius.

One ``proxqp.dense.QP`` object is created per problem shape and REUSED across iterations and frames
(``update`` + ``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT``; an explicit start point with box
constraints ran to the iteration limit on this machine, and so did one without a box from the
previous working-set round's x and multipliers: 12-19 ms per run on average; with ProxSuite's
inequality penalty mu_in given too, 1e-4 to 1e-8, and the last solve's multipliers matched to
the rows by key, a G1 demo run took 10-12 instead of 13.6 iterations a solve at best (1e-6),
ProxSuite 12-21 % less time, 1-3 % more frames/s end to end, steps 9.8e-5 instead of 4.1e-5
from the exact minimiser: not kept), with the
PrimalDualLDLT backend (ProxSuite's automatic choice picks PrimalLDLT for 35 variables and 256
rows; on recorded G1 steps PrimalDualLDLT took 0.89 vs 1.17 ms per solve inside a run, 81 -> 104
frames/s end to end).  The rows go to the
solver through a working set (``working_set``, :meth:`StepQP._working_set`): only the rows a
solve finds violated or active, padded to one of a few fixed sizes (``-inf <= 0 dq <= inf``), each
size one reused object; without it every solve has ``max_rows`` rows.  The working set carries the
joint limits too, as rows after the stacked ones (:meth:`StepQP._box_rows`), so a solve has no
ProxSuite box (2 nv bounds in every solve): on recorded G1 steps 0.30 instead of 0.34 ms per
ProxSuite run.  A warm solve with a multiplier that pushes against a bound which is infinite or
not active is redone cold (:func:`_signs_agree`: ProxSuite can keep such a multiplier and report
"solved" off the minimiser).

Fallbacks (a QP failure never kills a clip), reported as bit flags:
  0. with the ``optional`` rows soft (flag 4), when there are any: a slack on each of them with
     cost ``optional_slack_cost/2 ||s||^2``, every other row hard, so they give way only as far
     as the hard rows need (dropping them let a held foot slide freely: G1 CMU 131_01 frame 72,
     where the floor and collision rows could not hold with the no-slip rows);
     then without them (flag 4);
  1. retry with a free slack s per relaxable row, ``lower <= C dq + s <= upper`` with cost
     ``slack_cost/2 ||s||^2`` (flags 1 | 4);
  2. then the same with a trust region ``fallback_trust_scale * eta`` (flags 1 | 4 | 2);
  3. then dq = 0 (flag 1).
Flag 2 alone means the trust region was active.

The backend (``QPSettings.backend``): ProxSuite (the default, as the method asks) or DAQP
(``"daqp"``, a dual active-set solver for small dense QPs), which solves the whole problem at once:
every row and the joint limits as its simple bounds, cold, no working set (its own active set is
one), no multiplier-sign or duality-gap test (an active-set solution is a KKT point up to its
tolerances, ``primal_tol = eps_abs``).  On the 420 step QPs of a G1 demo pass (285 rows, 24 active
at the median, 56 at most): 0.12 ms per QP against 1.09 ms for ProxSuite's working-set loop
(1.4 ProxSuite runs each).  Against the exact minimisers (DAQP at ``primal_tol`` 1e-9) DAQP's
steps lie within 2.6e-5 and ProxSuite's within 1.1e-4, objective at most 6e-6 above (5.7e-4 and
7e-5 until warm solves with a multiplier against a bound the row is not at were redone cold,
:func:`_signs_agree`).  The G1 demo, 6 alternated pairs: 75-96 against 69-82 frames/s (3-32 %
faster, median 17 %), the same bits under other hash seeds.  A DAQP warm start (the previous
problem's active rows, ``sense = 1``) took as many iterations, so the solves are cold.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import daqp
import numpy as np

from umr_pin.errors import ConfigError, InputError
from umr_pin.io.result import FLAG_FALLBACK, FLAG_RELAXED, FLAG_TRUST_REGION
from umr_pin.retarget import proxsuite_build
from umr_pin.retarget.constraints import ConstraintRows

proxqp = proxsuite_build.load()  # its portable build: bitwise repeatable solves (see that module)

log = logging.getLogger(__name__)


#: Row counts of the working-set solver objects (the last one is ``max_rows``).
WORKING_SET_SIZES = (0, 8, 16, 32, 64, 128)

#: Slack variables of a relaxed QP come in multiples of this many (a few reusable solver shapes).
SLACK_PAD = 32

#: Most rows a working-set round adds (the most violated ones; a few usually lift the rest).
WORKING_SET_ADD = 8

#: A working-set row this close to its bound (m or rad) at the solution starts the next problem's set
#: if its multiplier is above WORKING_SET_MULTIPLIER times the largest one (a row at its bound that
#: carries no force is not needed: the sole points of a foot held by its no-slip rows).
WORKING_SET_NEAR = 1e-4
WORKING_SET_MULTIPLIER = 1e-6

#: Largest multiplier tolerated against a bound that is infinite or not active, relative to the
#: largest multiplier; a bound counts as active within MULTIPLIER_NEAR (m or rad; ProxSuite's
#: primal tolerance is eps_abs = 1e-7).
DUAL_SIGN_TOL = 1e-6
MULTIPLIER_NEAR = 1e-6

#: The QP backends (:attr:`QPSettings.backend`).
BACKENDS = ("proxsuite", "daqp")

#: DAQP reads bounds beyond this magnitude as infinite.
DAQP_INF = 1e30
DAQP_OPTIMAL = 1

#: Reference damping mu.
DAMPING = 0.01
#: Reference L2 trust radius on the joint DoFs (radians).
TRUST_RADIUS = 0.4

#: The trust-region damping lambda stops at this multiple of H's largest diagonal entry on the
#: trust DoFs (:meth:`StepQP._trust_solve`).
LAMBDA_CAP = 1e3
#: Most tenfold increases of lambda after the secant search (1e-8 to any cap).
GROW_STEPS = 40


@dataclass(frozen=True)
class QPSettings:
    """Settings of :class:`StepQP`.

    Attributes:
        damping: mu, added to every diagonal entry of J^T J.
        trust_radius: eta, bound on ||dq_T||_2 (``inf`` disables the loop).
        trust_tol: relative tolerance of the trust-region boundary.
        trust_steps: maximum number of extra solves of the lambda search.
        max_rows: fixed number of inequality rows of the QP (rows beyond it are dropped with a warning).
        slack_cost: quadratic cost of the slack of relaxed rows.
        optional_slack_cost: quadratic cost (1/m^2) of the slack of the optional rows when they
            cannot all hold with the hard rows (far above the tracking costs: they give way only
            as far as the hard rows need).
        fallback_trust_scale: trust radius factor of the last fallback.
        eps_abs: ProxSuite absolute tolerance.  1e-6 instead: 3-5 % more frames/s on the G1 demo (2
            alternated pairs) and the same quality over 6 robots x 3 clips, but its steps end up to
            4.4e-4 rad from the exact minimiser (DAQP at 1e-9) instead of 4.1e-5: not taken.
        eps_gap: ProxSuite absolute tolerance on the duality gap (``check_duality_gap``; ``inf``:
            off, ProxSuite's default).  ProxSuite stops on primal and dual residuals alone, and a
            cold solve can meet both with multipliers on rows that are not active: every one of
            50 random minimum-norm QPs (g = 0, 15 rows; the step back inside the rows, the final
            projection's first step) ended "solved" 0.6 mm to 2.6 cm from the minimiser with
            every row slack (the G1 floor rows of a foot 5 cm deep: lifted 7.3 cm, not 4.9).
        eps_gap_rel: its relative part (of the largest term of the gap).  1e-5: ProxSuite
            iterations per solve on the G1 demo 19.0 (19.2 without the test, 21.4 with the
            absolute tolerance alone); 1e-4 (19.6) left one of 20 such test problems 8e-4 from
            its KKT point.
        max_iter: ProxSuite outer iteration limit (a normal warm solve needs ~10).
        max_iter_in: ProxSuite inner iteration limit per outer iteration; with ``max_iter`` it caps
            the cost of a stalled solve (the defaults 1000 / 1500 let one stall take 90 s).
        preconditioner: Ruiz-equilibrate at ``init``.  Off by default: ``update`` keeps the
            preconditioner of the first problem, and after a few dozen frames that stale scaling made
            a warm solve stall at the iteration limit; without it the solves are also faster
            (0.23 vs 0.33 ms median on a recorded G1 sequence).  The cold retry of a failed solve
            always equilibrates.
        feasibility_tol: largest constraint violation accepted from a "solved" QP.
        working_set: solve over the rows a working-set loop finds active instead of all rows
            (:meth:`StepQP._working_set`; same minimiser, fewer rows per solve; ProxSuite only).
        backend: ``"proxsuite"`` (ProxSuite's dense solver, warm-started) or ``"daqp"`` (DAQP's
            dual active-set solver on every row at once: faster and nearer the minimiser, see the
            module's docstring).  ``eps_gap``, ``eps_gap_rel``, ``max_iter``, ``max_iter_in``,
            ``preconditioner`` and ``working_set`` are ProxSuite's; DAQP reads ``eps_abs`` as its
            primal tolerance.
    """

    damping: float = DAMPING
    trust_radius: float = TRUST_RADIUS
    trust_tol: float = 0.02
    trust_steps: int = 10
    max_rows: int = 256
    slack_cost: float = 1000.0
    optional_slack_cost: float = 1e5
    fallback_trust_scale: float = 0.25
    eps_abs: float = 1e-7
    eps_gap: float = 1e-7
    eps_gap_rel: float = 1e-5
    max_iter: int = 200
    max_iter_in: int = 100
    preconditioner: bool = False
    feasibility_tol: float = 1e-5
    working_set: bool = True
    backend: str = "proxsuite"

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"QPSettings.backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        for name in ("damping", "trust_tol", "slack_cost", "optional_slack_cost", "fallback_trust_scale", "eps_abs",
                     "feasibility_tol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"QPSettings.{name} must be a positive finite number, got {v}")
        if not (self.eps_gap > 0 and self.eps_gap_rel >= 0):
            raise ConfigError(f"QPSettings: eps_gap must be > 0 (inf: off) and eps_gap_rel >= 0, got "
                              f"{self.eps_gap}, {self.eps_gap_rel}")
        if not self.trust_radius > 0:
            raise ConfigError(f"QPSettings.trust_radius must be > 0 (inf disables it), got {self.trust_radius}")
        if self.max_rows < 0 or self.trust_steps < 1 or self.max_iter < 1 or self.max_iter_in < 1:
            raise ConfigError("QPSettings: max_rows >= 0 and trust_steps, max_iter, max_iter_in >= 1 are required")


@dataclass(frozen=True)
class StepResult:
    """Outcome of one :meth:`StepQP.solve`.

    Attributes:
        dq: (nv,) the step (zeros when every fallback failed).
        flags: bit flags (1 QP fallback used, 2 trust region hit, 4 constraint relaxed).
        lam: the trust-region damping lambda used (0 when inactive).
        solves: number of QP solves spent.
        status: ProxSuite status name of the accepted solve, or "zero-step".
        slack: (k,) slack of the relaxed rows (empty when not relaxed).
    """

    dq: np.ndarray
    flags: int
    lam: float
    solves: int
    status: str
    slack: np.ndarray


class _Solver:
    """One reusable ProxSuite object for a fixed (n, n_in), with or without a box on the variables."""

    def __init__(self, n: int, n_in: int, settings: QPSettings, stats: dict[str, int], box: bool = True) -> None:
        self.shape = (n, n_in)
        self.box = box
        self.settings = settings
        self.stats = stats
        self._fresh()

    def _fresh(self) -> None:
        """A new ProxSuite object (``init`` alone keeps the previous result as the warm start)."""
        self.qp = proxqp.dense.QP(self.shape[0], 0, self.shape[1], self.box,
                                  dense_backend=proxqp.dense.DenseBackend.PrimalDualLDLT)
        s = self.qp.settings
        s.eps_abs = self.settings.eps_abs
        s.eps_rel = 0.0
        if np.isfinite(self.settings.eps_gap):
            s.check_duality_gap = True
            s.eps_duality_gap_abs = self.settings.eps_gap
            s.eps_duality_gap_rel = self.settings.eps_gap_rel
        s.max_iter = self.settings.max_iter
        s.max_iter_in = self.settings.max_iter_in
        s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        s.verbose = False
        self.initialised = False

    def solve(self, H, g, C, lo, up, lb, ub) -> tuple[np.ndarray, str, bool]:
        """Warm-started solve; a failed warm solve (or one with a multiplier against a bound that is
        infinite or not active, :func:`_signs_agree`) is retried once on a fresh, equilibrated object."""
        warm = self.initialised
        x, status, ok = self._run(H, g, C, lo, up, lb, ub, self.settings.preconditioner, check_signs=warm)
        self.stats["solves"] += 1
        if not ok and warm:
            self.stats["warm_failures"] += 1
            log.debug("StepQP: warm solve ended with %s; retrying cold", status)
            self._fresh()
            x, status, ok = self._run(H, g, C, lo, up, lb, ub, True)
        return x, status, ok

    def multipliers(self) -> np.ndarray:
        """The inequality multipliers of the last solve (its rows, then the box), ProxSuite's signs."""
        return np.asarray(self.qp.results.z, dtype=float)

    def _run(self, H, g, C, lo, up, lb, ub, precondition: bool,
             check_signs: bool = False) -> tuple[np.ndarray, str, bool]:
        box = (lb, ub) if self.box and lb is not None else ()
        if not self.initialised:
            self.qp.init(H, g, None, None, C, lo, up, *box, compute_preconditioner=precondition)
            self.initialised = True
        else:
            self.qp.update(H, g, None, None, C, lo, up, *box)
        self.qp.solve()
        out = self.qp.results.info.status
        status = out.name
        x = np.array(self.qp.results.x, dtype=float)
        ok = out == proxqp.QPSolverOutput.PROXQP_SOLVED and bool(np.isfinite(x).all())
        if ok and check_signs:
            values = np.concatenate([C @ x, x]) if box else C @ x  # the rows' values, then the box's
            if not _signs_agree(self.qp.results.z, values, lo, up, *(box or (None, None))):
                ok, status = False, "PROXQP_SOLVED with a multiplier against a bound it is not at"
                self.stats["sign_failures"] += 1
        if not ok:
            self._fresh()  # a failed run poisons the warm start of the next call
        return x, status, ok


class StepQP:
    """The damped Gauss-Newton step with box, rows and trust region; reuse one per robot and pass.

    Args:
        nv: tangent dimension.
        trust_dofs: (nv,) bool mask (or index array) of the DoFs under the trust region
            (default: every DoF but the first six, i.e. the free-flyer root).
        settings: :class:`QPSettings`.
    """

    def __init__(self, nv: int, trust_dofs: np.ndarray | None = None, settings: QPSettings = QPSettings()) -> None:
        self.nv = int(nv)
        self.settings = settings
        mask = np.zeros(self.nv, dtype=bool)
        if trust_dofs is None:
            mask[6:] = True
        else:
            t = np.asarray(trust_dofs)
            if t.dtype == bool:
                if t.shape != (self.nv,):
                    raise InputError(f"StepQP: trust_dofs mask must be ({self.nv},), got {t.shape}")
                mask = t.copy()
            else:
                mask[t.astype(np.int64)] = True
        self.trust_mask = mask
        self._solvers: dict[tuple[int, int], _Solver] = {}
        self._last_lam = 0.0  # trust-region lambda of the last call: the next call's first guess
        self._ws_hint: np.ndarray | None = None  # working set of the last solve of this problem
        self._ws_keys = np.zeros(0, dtype=np.int64)  # and the keys of its rows
        self._keys = np.zeros(0, dtype=np.int64)  # (block name code << 32) + row id of the stacked rows
        self._row_names: dict[str, int] = {}
        #: diagnostics: QP solves run and warm solves that failed (and were retried cold)
        self.stats = {"solves": 0, "warm_failures": 0, "sign_failures": 0}

    # --- assembly -----------------------------------------------------------------------------
    def _solver(self, n: int, n_in: int, box: bool = True) -> _Solver:
        key = (n, n_in, box)
        if key not in self._solvers:
            self._solvers[key] = _Solver(n, n_in, self.settings, self.stats, box)
        return self._solvers[key]

    def _stack_rows(self, rows: Sequence[ConstraintRows]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, np.ndarray]:
        """(C, lower, upper, relaxable mask) padded to ``max_rows``; the number of real rows; the
        optional-row mask."""
        m = self.settings.max_rows
        C = np.zeros((m, self.nv))
        lo = np.full(m, -np.inf)
        up = np.full(m, np.inf)
        relax = np.zeros(m, dtype=bool)
        optional = np.zeros(m, dtype=bool)
        keys = np.full(m, -1, dtype=np.int64)
        k = 0
        for block in rows:
            if block.A.shape[1:] != (self.nv,):
                raise InputError(f"StepQP: constraint rows {block.name!r} must have {self.nv} columns, "
                                 f"got {block.A.shape}")
            take = min(len(block), m - k)
            if take < len(block):
                log.warning("StepQP: %d rows of %r dropped (max_rows=%d)", len(block) - take, block.name, m)
            C[k:k + take] = block.A[:take]
            lo[k:k + take] = block.lower[:take]
            up[k:k + take] = block.upper[:take]
            relax[k:k + take] = block.relaxable
            optional[k:k + take] = block.optional
            code = self._row_names.setdefault(block.name, len(self._row_names))
            ids = np.arange(take) if block.ids is None else np.asarray(block.ids[:take], dtype=np.int64)
            keys[k:k + take] = (code << 32) + ids
            k += take
        self._keys = keys
        return C, lo, up, relax, k, optional

    def _box_rows(self, C, lo, up, relax, optional, lb, ub):
        """The finite joint-limit bounds as rows ``lb_i <= dq_i <= ub_i`` after the stacked rows
        (hard, key ``("box", i)``), so that the working set carries only the active ones: a
        ProxSuite box holds all 2 nv bounds in every solve."""
        dofs = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
        E = np.zeros((len(dofs), self.nv))
        E[np.arange(len(dofs)), dofs] = 1.0
        code = self._row_names.setdefault("box", len(self._row_names))
        self._keys = np.concatenate([self._keys, (code << 32) + dofs])
        no = np.zeros(len(dofs), dtype=bool)
        return (np.vstack([C, E]), np.concatenate([lo, lb[dofs]]), np.concatenate([up, ub[dofs]]),
                np.concatenate([relax, no]), np.concatenate([optional, no]))

    # --- solving -----------------------------------------------------------------------------
    def solve(self, r: np.ndarray, J: np.ndarray, lb: np.ndarray | None = None, ub: np.ndarray | None = None,
              rows: Sequence[ConstraintRows] = ()) -> StepResult:
        """Solve for dq given residual rows ``r`` (m,), ``J`` (m, nv), bounds (nv,) and constraint rows."""
        r = np.asarray(r, dtype=float).reshape(-1)
        J = np.asarray(J, dtype=float).reshape(len(r), self.nv)
        return self.solve_normal(J.T @ J, J.T @ r, lb, ub, rows)

    def solve_normal(self, JtJ: np.ndarray, Jtr: np.ndarray, lb: np.ndarray | None = None,
                     ub: np.ndarray | None = None, rows: Sequence[ConstraintRows] = ()) -> StepResult:
        """:meth:`solve` from the normal equations ``J^T J`` (nv, nv) and ``J^T r`` (nv,) of the
        residual rows (:func:`umr_pin.retarget.blocks.normal_equations` forms them per joint)."""
        nv = self.nv
        lb = np.full(nv, -np.inf) if lb is None else np.asarray(lb, dtype=float)
        ub = np.full(nv, np.inf) if ub is None else np.asarray(ub, dtype=float)
        if lb.shape != (nv,) or ub.shape != (nv,):
            raise InputError(f"StepQP: lb and ub must be ({nv},), got {lb.shape} and {ub.shape}")
        H = np.array(JtJ, dtype=float, copy=True).reshape(nv, nv)
        H[np.diag_indices(nv)] += self.settings.damping
        g = np.asarray(Jtr, dtype=float).reshape(nv)
        C, lo, up, relax, k, optional = self._stack_rows(rows)
        if self._use_working_set:
            C, lo, up, relax, optional = self._box_rows(C, lo, up, relax, optional, lb, ub)
            lb = ub = None
        eta = self.settings.trust_radius
        # a new problem: its working set starts from the rows (block name, row id) that ended in
        # the last working set (the next iteration or frame of a pass has mostly the same ones)
        # (an all-pairs comparison: the last set has a handful of keys, np.isin sorts both arrays)
        hit = (self._keys[:, None] == self._ws_keys[None, :]).any(axis=1)
        self._ws_hint = np.flatnonzero(hit & (self._keys >= 0))

        res = self._trust_solve(H, g, C, lo, up, lb, ub, eta, slack=None)
        if res is not None:
            return res
        flags = 0
        if optional.any():  # the optional rows soft, then dropped (free rows, same shape)
            log.debug("StepQP: QP failed; retrying with %d optional rows soft", int(optional.sum()))
            res = self._trust_solve(H, g, C, lo, up, lb, ub, eta, slack=optional,
                                    slack_cost=self.settings.optional_slack_cost)
            if res is not None:
                return _with_flags(res, FLAG_RELAXED)
            log.debug("StepQP: retrying without %d optional rows", int(optional.sum()))
            C, lo, up = C.copy(), lo.copy(), up.copy()
            C[optional], lo[optional], up[optional] = 0.0, -np.inf, np.inf
            relax = relax & ~optional
            flags = FLAG_RELAXED
            res = self._trust_solve(H, g, C, lo, up, lb, ub, eta, slack=None)
            if res is not None:
                return _with_flags(res, flags)
        if not relax[:k].any():
            log.warning("StepQP: QP failed (%d rows, none relaxable); keeping dq = 0", k)
            return StepResult(np.zeros(nv), FLAG_FALLBACK | flags, 0.0, 0, "zero-step", np.zeros(0))
        log.info("StepQP: QP failed; retrying with slack on %d relaxable rows", int(relax[:k].sum()))
        res = self._trust_solve(H, g, C, lo, up, lb, ub, eta, slack=relax)
        if res is not None:
            return _with_flags(res, FLAG_FALLBACK | FLAG_RELAXED)
        res = self._trust_solve(H, g, C, lo, up, lb, ub, eta * self.settings.fallback_trust_scale, slack=relax)
        if res is not None:
            return _with_flags(res, FLAG_FALLBACK | FLAG_RELAXED | FLAG_TRUST_REGION)
        log.warning("StepQP: every fallback failed; keeping dq = 0")
        return StepResult(np.zeros(nv), FLAG_FALLBACK, 0.0, 0, "zero-step", np.zeros(0))

    def _one(self, H, g, C, lo, up, lb, ub, lam, slack, slack_cost=None) -> tuple[np.ndarray, np.ndarray, str, bool]:
        """One QP solve with trust damping ``lam`` and a slack on the rows of the mask ``slack``
        (cost ``slack_cost``, default ``settings.slack_cost``); returns (dq, slack values, status, ok)."""
        nv = self.nv
        Hl = H.copy()
        Hl[np.diag_indices(nv)] += lam * self.trust_mask
        if slack is None:
            x, status, ok = self._qp(Hl, g, C, lo, up, lb, ub)
            if ok:
                ok = _violation(C, lo, up, x) <= self.settings.feasibility_tol and \
                    (lb is None or _box_violation(lb, ub, x) <= self.settings.feasibility_tol)
            return x, np.zeros(0), status, ok
        # one slack per row of the mask, their number padded to a multiple of SLACK_PAD (a few
        # reusable solver shapes); the padding slacks are free, decoupled variables that stay 0
        # (fixing them with a [0, 0] box made ProxSuite crawl)
        m = len(lo)
        rows = np.flatnonzero(slack)
        k = len(rows)
        n = nv + SLACK_PAD * max(1, -(-k // SLACK_PAD))
        Hs = np.zeros((n, n))
        Hs[:nv, :nv] = Hl
        Hs[np.arange(nv, n), np.arange(nv, n)] = self.settings.slack_cost if slack_cost is None else slack_cost
        gs = np.concatenate([g, np.zeros(n - nv)])
        Cs = np.zeros((m, n))
        Cs[:, :nv] = C
        Cs[rows, nv + np.arange(k)] = 1.0
        lbs = None if lb is None else np.concatenate([lb, np.full(n - nv, -np.inf)])
        ubs = None if ub is None else np.concatenate([ub, np.full(n - nv, np.inf)])
        x, status, ok = self._qp(Hs, gs, Cs, lo, up, lbs, ubs)
        if ok:
            ok = _violation(Cs, lo, up, x) <= self.settings.feasibility_tol and \
                (lbs is None or _box_violation(lbs, ubs, x) <= self.settings.feasibility_tol)
        return x[:nv], x[nv:nv + k], status, ok

    @property
    def _use_working_set(self) -> bool:
        return self.settings.working_set and self.settings.backend == "proxsuite"

    def _qp(self, H, g, C, lo, up, lb, ub) -> tuple[np.ndarray, str, bool]:
        """min 1/2 x^T H x + g^T x s.t. lo <= C x <= up, lb <= x <= ub (``lb = None``: no box) by the
        settings' backend; returns (x, status, ok)."""
        if self.settings.backend == "daqp":
            return self._daqp(H, g, C, lo, up, lb, ub)
        if self.settings.working_set:
            return self._working_set(H, g, C, lo, up, lb, ub)
        return self._solver(len(g), len(lo), box=lb is not None).solve(H, g, C, lo, up, lb, ub)

    def _daqp(self, H, g, C, lo, up, lb, ub) -> tuple[np.ndarray, str, bool]:
        """The QP by DAQP, cold, on every row with a finite bound (the box as its simple bounds)."""
        rows = np.flatnonzero(np.isfinite(lo) | np.isfinite(up))
        lower, upper = lo[rows], up[rows]
        if lb is not None:
            lower, upper = np.concatenate([lb, lower]), np.concatenate([ub, upper])
        lower = np.maximum(lower, -DAQP_INF)
        upper = np.minimum(upper, DAQP_INF)
        x, _, exitflag, _ = daqp.solve(H, g, np.ascontiguousarray(C[rows]), upper, lower,
                                       np.zeros(len(lower), dtype=np.int32), primal_tol=self.settings.eps_abs)
        self.stats["solves"] += 1
        x = np.asarray(x, dtype=float)
        ok = exitflag == DAQP_OPTIMAL and bool(np.isfinite(x).all())
        return x, "DAQP_OPTIMAL" if ok else f"DAQP exit flag {exitflag}", ok

    def _working_set(self, H, g, C, lo, up, lb, ub) -> tuple[np.ndarray, str, bool]:
        """The QP over the rows that matter: solve with the working set W (box always on), add the
        rows the solution violates (by more than ``eps_abs``; the :data:`WORKING_SET_ADD` most
        violated), repeat.  W starts from the rows of
        the previous call of the same :meth:`solve` (the trust-region search and the fallbacks
        repeat one problem) and is padded to the next of :data:`WORKING_SET_SIZES` so that a few
        reusable, warm-started solver objects serve every size.

        Exact: when the minimiser over W satisfies the other rows it minimises the full problem
        (the cost is strictly convex, so the KKT point is unique).  On the G1 demo about 210 rows
        are stacked per step and median 5 (at most 32) are active at the optimum; 1.4 ProxSuite
        runs per step, mostly with 8-32 rows; Stage II 98-100 instead of 79-82 frames/s (both with
        the multiplier sign check).  A planted foot's free step violates ~60 floor-point rows of
        which ~18 end active: adding all made 64- and 128-row QPs (0.5 and 1 ms per solve against
        0.1-0.3 ms for 8-32 rows); the 8 most violated at a time: 173 -> 103 such solves on the G1
        demo, ProxSuite time 0.30 -> 0.24 s, 5-8 % more frames/s (interleaved runs).  The next
        problem starts from the rows at their bound that carry a multiplier
        (:data:`WORKING_SET_MULTIPLIER`): the sole points of a foot held by its no-slip rows are at
        the floor with no force on them, and starting with all of them (a median of 46 rows, 34 of
        them floor points) made 64-row solves of 20 ProxSuite iterations the common case; without
        them the median is 18 rows, 13 iterations a solve, 965 solves instead of 687 and the time in
        this loop 0.52-0.56 -> 0.41-0.44 s on the G1 demo (best of 5-6 alternated runs; Talos CMU
        131_01 1.05 -> 0.95 s).
        """
        tol = self.settings.eps_abs
        n = len(g)  # nv, or nv + slacks
        bounded = np.isfinite(lo) | np.isfinite(up)
        finite = np.flatnonzero(bounded)
        W = self._ws_hint[bounded[self._ws_hint]] if self._ws_hint is not None else finite[:0]
        inW = np.zeros(len(lo), dtype=bool)
        inW[W] = True
        Cf, lof, upf = C[finite], lo[finite], up[finite]
        sizes = [m for m in WORKING_SET_SIZES if m < len(lo)] + [len(lo)]
        while True:
            m = next(k for k in sizes if k >= len(W))
            Cw = np.zeros((m, n))
            low, upw = np.full(m, -np.inf), np.full(m, np.inf)
            Cw[:len(W)], low[:len(W)], upw[:len(W)] = C[W], lo[W], up[W]
            solver = self._solver(n, m, box=lb is not None)
            x, status, ok = solver.solve(H, g, Cw, low, upw, lb, ub)
            if not ok:
                return x, status, ok
            Cx = Cf @ x
            excess = np.maximum(lof - Cx, Cx - upf)
            viol = excess > tol
            bad = finite[viol]
            keep = ~inW[bad]
            bad, excess = bad[keep], excess[viol][keep]
            if len(bad) > WORKING_SET_ADD:
                bad = bad[np.argsort(-excess)[:WORKING_SET_ADD]]
            if not len(bad) or len(W) >= len(lo):
                # the next problem starts from the rows active here (slack < WORKING_SET_NEAR)
                cw = C[W] @ x
                near = (cw - lo[W] < WORKING_SET_NEAR) | (up[W] - cw < WORKING_SET_NEAR)
                z = np.abs(solver.multipliers()[:len(W)])
                near &= z > WORKING_SET_MULTIPLIER * float(z.max(initial=0.0))
                self._ws_hint, self._ws_keys = W, self._keys[W[near]]
                return x, status, ok
            W = np.concatenate([W, bad])
            inW[bad] = True

    def _trust_solve(self, H, g, C, lo, up, lb, ub, eta, slack, slack_cost=None) -> StepResult | None:
        """The LM search on lambda; ``None`` when a solve fails.

        lambda is capped at ``LAMBDA_CAP`` times the largest diagonal entry of H on the trust DoFs:
        there dq_T is within ~1/LAMBDA_CAP of its limit, the shortest step the rows allow.  When
        even that step is longer than eta the rows need it (a deep floor or collision penetration,
        held feet under a root that jumped): it is taken, flagged as a trust-region step, instead
        of growing lambda without end (iCub CMU 131_03: lambda up to 1e31, ProxSuite at its
        iteration limit on those ill-conditioned QPs, then every fallback repeating the search:
        1.4 s per step, 8 frames/s for the clip).
        """
        tol = self.settings.trust_tol
        dq, s, status, ok = self._one(H, g, C, lo, up, lb, ub, 0.0, slack, slack_cost)
        solves = 1
        if not ok:
            return None
        norm = float(np.linalg.norm(dq[self.trust_mask]))
        eta_ok = eta * (1.0 + 1e-4)  # QP accuracy: a step at the boundary may exceed eta by ~1e-7
        if not np.isfinite(eta) or norm <= eta_ok:
            return StepResult(dq, 0, 0.0, solves, status, s)
        lam_cap = LAMBDA_CAP * max(float(np.max(np.diag(H)[self.trust_mask], initial=0.0)), 1.0)
        # bracket lam_lo (step too long) < lambda* < lam_hi (short enough); secant steps on
        # phi(lam) = 1/||dq_T(lam)|| - 1/eta (nearly linear in lam), bisection in log lam otherwise
        lam_lo, lam_hi, best, at_cap = 0.0, np.inf, None, None
        pts = [(0.0, 1.0 / norm - 1.0 / eta)]
        # first guess: the previous call's lambda (consecutive frames are alike), else ||g_T|| / eta
        # (short enough for an unconstrained QP)
        lam = self._last_lam if self._last_lam > 0 else max(float(np.linalg.norm(g[self.trust_mask])) / eta, 1e-8)
        for _ in range(self.settings.trust_steps):
            lam = min(lam, lam_cap)
            dq_l, s_l, status_l, ok = self._one(H, g, C, lo, up, lb, ub, lam, slack, slack_cost)
            solves += 1
            if not ok:
                return None
            n_l = float(np.linalg.norm(dq_l[self.trust_mask]))
            if n_l <= eta_ok:
                lam_hi, best = lam, (dq_l, s_l, status_l)
                if n_l >= (1.0 - tol) * eta:
                    break
            else:
                lam_lo = lam
                if lam >= lam_cap:
                    at_cap = (dq_l, s_l, status_l)
                    break
            pts.append((lam, 1.0 / max(n_l, 1e-300) - 1.0 / eta))
            (l1, p1), (l2, p2) = pts[-2], pts[-1]
            lam = l2 - p2 * (l2 - l1) / (p2 - p1) if p2 != p1 else np.nan
            if not (lam_lo < lam < lam_hi):
                if not np.isfinite(lam_hi):
                    lam = 10.0 * lam_lo
                else:
                    lam = np.sqrt(lam_lo * lam_hi) if lam_lo > 0 else 0.1 * lam_hi
        for _ in range(GROW_STEPS):  # never short enough: grow lambda until it is, or to the cap
            if best is not None or at_cap is not None:
                break
            lam = min(max(lam, lam_lo, 1e-8) * 10.0, lam_cap)
            dq_l, s_l, status_l, ok = self._one(H, g, C, lo, up, lb, ub, lam, slack, slack_cost)
            solves += 1
            if not ok:
                return None
            if np.linalg.norm(dq_l[self.trust_mask]) <= eta_ok:
                lam_hi, best = lam, (dq_l, s_l, status_l)
            elif lam >= lam_cap:
                at_cap = (dq_l, s_l, status_l)
        if best is None and at_cap is None:
            return None
        if best is None:  # the rows need a step longer than eta: the shortest one they allow
            log.debug("StepQP: the rows need |dq_T| = %.3g > eta = %.3g; taking it",
                      float(np.linalg.norm(at_cap[0][self.trust_mask])), eta)
            if slack is None:
                self._last_lam = 0.0
            return StepResult(at_cap[0], FLAG_TRUST_REGION, float(lam_cap), solves, at_cap[2], at_cap[1])
        if slack is None:
            self._last_lam = float(lam_hi)
        return StepResult(best[0], FLAG_TRUST_REGION, float(lam_hi), solves, best[2], best[1])


def _signs_agree(z, values, lo, up, lb, ub, tol: float = DUAL_SIGN_TOL, near: float = MULTIPLIER_NEAR) -> bool:
    """Whether each multiplier of ``z`` (rows, then box) pushes against a bound that is finite and
    active at the solution: ``values`` are ``C x`` (then ``x`` with a box).

    ProxSuite's convention: z < 0 at an active lower bound, z > 0 at an active upper bound.  A warm
    start that hands a row the multiplier of a row bounded on the other side can end "solved" with
    that multiplier kept (one iteration, small residuals) at a point that is not the minimiser: up
    to 1e-3 rad off, objective 4.5e-4 too high, on a test sequence of related problems, where the
    other side was infinite.  Where it is finite (a held point's no-slip band, 0.67 mm wide at 30
    frames/s; once a joint limit) the multiplier pushed the row against the bound it was not at,
    within the relative duality-gap tolerance: G1 demo steps up to 5.7e-4 away from the minimiser
    (22 such warm solves a run, now redone cold at no cost in speed: the run's joints within
    8.4e-5 rad of DAQP's instead of 8.5e-4).
    """
    z = np.asarray(z, dtype=float)
    lower = lo if lb is None else np.concatenate([lo, lb])
    upper = up if ub is None else np.concatenate([up, ub])
    tol = tol * max(1.0, float(np.abs(z).max(initial=0.0)))
    at_upper, at_lower = upper - values <= near, values - lower <= near  # False at an infinite bound
    return not bool(np.any((z > tol) & ~at_upper) or np.any((z < -tol) & ~at_lower))


def _with_flags(res: StepResult, flags: int) -> StepResult:
    return StepResult(res.dq, res.flags | flags, res.lam, res.solves, res.status, res.slack)


def _violation(C: np.ndarray, lo: np.ndarray, up: np.ndarray, x: np.ndarray) -> float:
    if len(lo) == 0:
        return 0.0
    Cx = C @ x
    return float(max(0.0, np.max(lo - Cx), np.max(Cx - up)))


def _box_violation(lb: np.ndarray, ub: np.ndarray, x: np.ndarray) -> float:
    return float(max(0.0, np.max(lb - x), np.max(x - ub)))
