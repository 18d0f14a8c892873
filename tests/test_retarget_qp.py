"""StepQP: known answers (unconstrained, box, rows, trust region), reuse, padding and fallbacks.

The tests of what the step is (its known answers and fallbacks) run on both backends
(``backend``); those of how ProxSuite gets there (working set, solver reuse) on ProxSuite."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from umr_pin.errors import ConfigError
from umr_pin.retarget.constraints import ConstraintRows
from umr_pin.retarget.qp import (
    BACKENDS,
    WORKING_SET_SIZES,
    FLAG_FALLBACK,
    FLAG_RELAXED,
    FLAG_TRUST_REGION,
    QPSettings,
    StepQP,
)

NV = 35
NO_TRUST = QPSettings(trust_radius=np.inf, max_rows=40)


@pytest.fixture(params=BACKENDS)
def backend(request) -> str:
    return request.param


def on(backend: str, settings: QPSettings = NO_TRUST) -> QPSettings:
    """``settings`` with the QP backend ``backend``."""
    return dataclasses.replace(settings, backend=backend)


def problem(rng, m=120, scale=1.0):
    return rng.normal(size=m) * scale, rng.normal(size=(m, NV))


def lm_reference(r, J, mask, eta, mu=0.01):
    """Exact trust-region step without constraints: bisection on lambda with dense solves."""
    H, g = J.T @ J + mu * np.eye(NV), J.T @ r
    lo, hi = 0.0, 1e8
    for _ in range(200):
        lam = 0.5 * (lo + hi)
        d = -np.linalg.solve(H + lam * np.diag(mask.astype(float)), g)
        lo, hi = (lam, hi) if np.linalg.norm(d[mask]) > eta else (lo, lam)
    return d


def test_unconstrained_and_box(backend, rng):
    r, J = problem(rng)
    qp = StepQP(NV, settings=on(backend))
    res = qp.solve(r, J)
    np.testing.assert_allclose(res.dq, -np.linalg.solve(J.T @ J + 0.01 * np.eye(NV), J.T @ r), atol=1e-8)
    assert res.flags == 0 and res.lam == 0.0
    lb, ub = -0.05 * np.ones(NV), 0.05 * np.ones(NV)
    lb[:6], ub[:6] = -np.inf, np.inf
    res = qp.solve(r, J, lb, ub)
    A = np.vstack([J, 0.1 * np.eye(NV)])
    ref = lsq_linear(A, np.concatenate([-r, np.zeros(NV)]), bounds=(lb, ub), tol=1e-12).x
    np.testing.assert_allclose(res.dq, ref, atol=1e-6)
    assert np.any(np.isclose(np.abs(res.dq[6:]), 0.05))  # some bounds are active


def test_inequality_rows_match_slsqp(backend, rng):
    r, J = problem(rng, scale=0.3)
    C = rng.normal(size=(10, NV))
    rows = [ConstraintRows(C[:6], np.full(6, 0.2), np.full(6, np.inf), "a"),
            ConstraintRows(C[6:], np.full(4, -np.inf), np.full(4, -0.1), "b")]
    res = StepQP(NV, settings=on(backend)).solve(r, J, rows=rows)
    H, g = J.T @ J + 0.01 * np.eye(NV), J.T @ r
    cons = [{"type": "ineq", "fun": lambda x: C[:6] @ x - 0.2, "jac": lambda x: C[:6]},
            {"type": "ineq", "fun": lambda x: -0.1 - C[6:] @ x, "jac": lambda x: -C[6:]}]
    ref = minimize(lambda x: 0.5 * x @ H @ x + g @ x, np.zeros(NV), jac=lambda x: H @ x + g,
                   constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 500}).x
    np.testing.assert_allclose(res.dq, ref, atol=1e-5)
    assert min(rows[0].violation(res.dq), rows[1].violation(res.dq)) <= 1e-6


def test_minimum_norm_step_back_inside_rows_meets_the_kkt_conditions(backend, rng):
    """min 1/2 ||dq||^2 (the final projection's first step: g = 0) under rows A dq >= b along one
    direction (a foot's floor heights).  ProxSuite's residual tests alone accepted multipliers on
    rows left slack: all of 50 such problems ended "solved" 0.6 mm - 2.6 cm from the minimiser with
    no row active.  KKT: feasible, H dq = A_act^T lam with lam >= 0 on the active rows."""
    H = (1.0 + 0.01) * np.eye(NV)  # the unit keep cost and the damping mu
    for _ in range(20):
        A = 0.1 * rng.normal(size=(15, NV))
        A[:, 2] += 1.0
        b = rng.uniform(-0.05, 0.05, 15)
        dq = StepQP(NV, settings=on(backend)).solve_normal(np.eye(NV), np.zeros(NV),
                                                         rows=[ConstraintRows(A, b, np.full(15, np.inf))]).dq
        slack = A @ dq - b
        assert slack.min() > -1e-6
        act = slack < 1e-5  # the gap tolerance (1e-7) over a small multiplier: slack ~1e-6
        assert act.any()  # b has positive entries: dq = 0 is infeasible, so some row binds
        lam, *_ = np.linalg.lstsq(A[act].T, H @ dq, rcond=None)
        np.testing.assert_allclose(A[act].T @ lam, H @ dq, atol=1e-6)
        assert lam.min() > -1e-6


def test_degenerate_rows_and_a_box_give_the_kkt_point(backend, rng):
    """40 rows in a 3-dimensional span (the floor heights of one foot's sole points depend on its
    vertical velocity and two tilt rates only), 20 of them tight at a feasible point, and a box:
    the step is the minimiser (SLSQP's) although its active rows are linearly dependent."""
    lb, ub = np.full(NV, -0.3), np.full(NV, 0.3)
    lb[:6], ub[:6] = -np.inf, np.inf
    for _ in range(3):
        r, J = problem(rng, scale=2.0)
        A = rng.normal(size=(40, 3)) @ rng.normal(size=(3, NV))
        x0 = rng.uniform(-0.05, 0.05, NV)
        lower = A @ x0
        lower[20:] -= rng.uniform(0.0, 0.02, 20)
        rows = [ConstraintRows(A, lower, np.full(40, np.inf), "floor", ids=np.arange(40))]
        got = StepQP(NV, settings=on(backend)).solve(r, J, lb, ub, rows)
        H, g = J.T @ J + 0.01 * np.eye(NV), J.T @ r
        ref = minimize(lambda x: 0.5 * x @ H @ x + g @ x, x0, jac=lambda x: H @ x + g, method="SLSQP",
                       bounds=list(zip(np.where(np.isinf(lb), None, lb), np.where(np.isinf(ub), None, ub))),
                       constraints=[{"type": "ineq", "fun": lambda x: A @ x - lower, "jac": lambda x: A}],
                       options={"ftol": 1e-15, "maxiter": 1000}).x
        assert got.flags == 0 and rows[0].violation(got.dq) <= 1e-6
        assert np.all(got.dq >= lb - 1e-7) and np.all(got.dq <= ub + 1e-7)
        np.testing.assert_allclose(got.dq, ref, atol=1e-5)


def test_trust_region_is_the_lm_solution(backend, rng):
    r, J = problem(rng, scale=3.0)
    qp = StepQP(NV, settings=on(backend, QPSettings(max_rows=8)))
    res = qp.solve(r, J)
    norm = np.linalg.norm(res.dq[6:])
    assert res.flags == FLAG_TRUST_REGION and 0.4 * 0.98 <= norm <= 0.4 + 1e-9
    assert np.linalg.norm(res.dq[:6]) > 0  # the root is outside the trust region
    ref = lm_reference(r, J, qp.trust_mask, 0.4)
    np.testing.assert_allclose(res.dq, ref, atol=0.02 * 0.4)
    assert res.solves <= 8


def test_solver_reuse_gives_cold_answers(rng):
    full = QPSettings(max_rows=16, working_set=False)
    qp = StepQP(NV, settings=full)
    lb, ub = -0.2 * np.ones(NV), 0.2 * np.ones(NV)
    for _ in range(5):
        r, J = problem(rng, scale=0.5)
        rows = [ConstraintRows(rng.normal(size=(3, NV)), np.full(3, -0.05), np.full(3, np.inf), "f")]
        warm = qp.solve(r, J, lb, ub, rows)
        cold = StepQP(NV, settings=full).solve(r, J, lb, ub, rows)
        np.testing.assert_allclose(warm.dq, cold.dq, atol=1e-5)
    assert len(qp._solvers) == 1  # one ProxSuite object for the fixed shape


def test_working_set_gives_the_full_qp_answer_with_fewer_rows(rng):
    """A sequence of related problems (rows keep their names and ids, as floor rows from frame to
    frame): the working-set solves equal cold solves over every row, and run smaller QPs."""
    ws = StepQP(NV, settings=QPSettings(max_rows=200, trust_radius=np.inf))  # no lambda search: exact answers
    C0 = rng.normal(size=(150, NV))
    sizes = set()
    for k in range(6):
        r, J = problem(rng, scale=2.0)
        C = C0 + 0.05 * rng.normal(size=C0.shape)
        rows = [ConstraintRows(C[:100], np.full(100, -0.05), np.full(100, np.inf), "floor", ids=np.arange(100)),
                ConstraintRows(C[100:], np.full(50, -np.inf), np.full(50, 0.08), "pairs", ids=np.arange(50) + 7)]
        got = ws.solve(r, J, -0.3 * np.ones(NV), 0.3 * np.ones(NV), rows)
        ref = StepQP(NV, settings=QPSettings(max_rows=200, trust_radius=np.inf, working_set=False)).solve(
            r, J, -0.3 * np.ones(NV), 0.3 * np.ones(NV), rows)
        np.testing.assert_allclose(got.dq, ref.dq, atol=1e-5)
        assert got.flags == ref.flags and max(b.violation(got.dq) for b in rows) <= 1e-6
        active = sum(int(np.sum(np.isclose(b.A @ got.dq, b.lower, atol=1e-7) | np.isclose(b.A @ got.dq, b.upper,
                                                                                             atol=1e-7)))
                     for b in rows)
        assert active >= 1  # the rows matter: the unconstrained step violates some
        sizes |= {n_in for _, n_in, _ in ws._solvers}
    # the joint limits ride in the working set as rows (no ProxSuite box) after the 200 stacked rows
    assert not any(box for _, _, box in ws._solvers)
    assert min(sizes) < 150 and all(n in (*WORKING_SET_SIZES, 200 + NV) for n in sizes)



def test_working_set_adds_the_most_violated_rows_first(rng):
    """100 nested rows x_10 >= 1 - 0.001 i (a foot's floor points: all violated by the free step,
    one binding): the working set takes the most violated few, not all 100, and gets the answer."""
    r, J = problem(rng, scale=0.1)
    A = np.zeros((100, NV))
    A[:, 10] = 1.0
    rows = [ConstraintRows(A, 1.0 - 0.001 * np.arange(100), np.full(100, np.inf), "floor", ids=np.arange(100))]
    qp = StepQP(NV, settings=QPSettings(max_rows=128, trust_radius=np.inf))
    got = qp.solve(r, J, rows=rows)
    ref = StepQP(NV, settings=QPSettings(max_rows=128, trust_radius=np.inf, working_set=False)).solve(r, J, rows=rows)
    np.testing.assert_allclose(got.dq, ref.dq, atol=1e-6)
    assert abs(got.dq[10] - 1.0) < 1e-6
    assert max(n_in for _, n_in, _ in qp._solvers) == WORKING_SET_SIZES[1]  # 8 rows at most, no 128-row QP


def test_next_working_set_starts_from_the_rows_that_carry_a_multiplier(monkeypatch):
    """min 1/2 |dq - a|^2 + mu/2 |dq|^2 (free optimum p = a / (1 + mu)) under dq_11 <= p_11 - 0.1
    (binding) and dq_10 + dq_11 <= p_10 + p_11 - 0.1: the free step violates both, the answer
    (p_10, p_11 - 0.1) is at both bounds, and only the first pushes (the second's multiplier is 0,
    as on the sole points of a foot that its no-slip rows hold): only the first starts the next
    problem's working set."""
    a = np.linspace(0.1, 0.5, NV)
    p = a / (1.0 + 0.01)
    A = np.zeros((2, NV))
    A[0, 11] = A[1, 10] = A[1, 11] = 1.0
    rows = [ConstraintRows(A, np.full(2, -np.inf), np.array([p[11] - 0.1, p[10] + p[11] - 0.1]), "floor",
                           ids=np.array([3, 4]))]

    def next_start() -> list[int]:
        qp = StepQP(NV, settings=QPSettings(max_rows=8, trust_radius=np.inf))
        got = qp.solve(-a, np.eye(NV), rows=rows)
        np.testing.assert_allclose(got.dq, np.r_[p[:11], p[11] - 0.1, p[12:]], atol=1e-6)
        return sorted((qp._ws_keys & 0xFFFFFFFF).tolist())  # the row ids

    assert next_start() == [3]
    monkeypatch.setattr("umr_pin.retarget.qp.WORKING_SET_MULTIPLIER", -1.0)  # every row at its bound
    assert next_start() == [3, 4]


def test_infeasible_rows_fall_back_to_slack(backend, rng):
    r, J = problem(rng, scale=0.1)
    e0 = np.zeros((1, NV))
    e0[0, 10] = 1.0
    rows = [ConstraintRows(np.vstack([e0, e0]), np.array([0.3, -np.inf]), np.array([np.inf, 0.1]), "clash")]
    res = StepQP(NV, settings=on(backend)).solve(r, J, rows=rows)
    assert res.flags & FLAG_FALLBACK and res.flags & FLAG_RELAXED
    assert np.all(np.isfinite(res.dq)) and 0.1 - 1e-3 <= res.dq[10] <= 0.3 + 1e-3
    assert res.slack.shape == (2,) and np.abs(res.slack).max() > 0.05


def test_optional_rows_give_way_only_as_far_as_the_hard_rows_need(backend, rng):
    r, J = problem(rng, scale=0.1)
    e = np.zeros((1, NV))
    e[0, 10] = 1.0
    hard = ConstraintRows(e, np.array([0.3]), np.array([np.inf]), "floor")
    # two optional rows: one clashes with the hard row, the other holds dq[11] 0.1 away from where
    # the hard row alone puts it (compatible with the hard row)
    dropped = StepQP(NV, settings=on(backend)).solve(r, J, rows=[hard])
    c = dropped.dq[11] + 0.1
    f = np.zeros((1, NV))
    f[0, 11] = 1.0
    wish = ConstraintRows(np.vstack([e, f]), np.array([-0.01, c - 0.01]), np.array([0.01, c + 0.01]), "no_slip",
                          optional=True)
    res = StepQP(NV, settings=on(backend)).solve(r, J, rows=[hard, wish])
    assert res.flags == FLAG_RELAXED and not res.flags & FLAG_FALLBACK  # no slack on the hard rows
    assert res.dq[10] >= 0.3 - 1e-6  # the hard row holds; the clashing wish gives way ...
    assert res.dq[10] <= 0.3 + 1e-3  # ... only as far as it must
    assert abs(res.dq[11] - c) <= 0.01 + 1e-3  # and the compatible wish still holds (dropping lost it)
    # compatible optional rows are kept
    ok = ConstraintRows(e, np.array([0.3]), np.array([0.31]), "no_slip", optional=True)
    res = StepQP(NV, settings=on(backend)).solve(r, J, rows=[hard, ok])
    assert res.flags == 0 and 0.3 - 1e-6 <= res.dq[10] <= 0.31 + 1e-6


def test_unrelaxable_infeasible_gives_zero_step(backend, rng):
    r, J = problem(rng, scale=0.1)
    e0 = np.zeros((2, NV))
    e0[:, 10] = 1.0
    rows = [ConstraintRows(e0, np.array([0.3, -np.inf]), np.array([np.inf, 0.1]), "hard", relaxable=False)]
    res = StepQP(NV, settings=on(backend)).solve(r, J, rows=rows)
    assert res.flags == FLAG_FALLBACK and not res.dq.any()


def test_too_many_rows_are_dropped_not_fatal(backend, rng, caplog):
    r, J = problem(rng, scale=0.1)
    rows = [ConstraintRows(np.zeros((50, NV)), np.full(50, -1.0), np.full(50, np.inf), "many")]
    res = StepQP(NV, settings=on(backend)).solve(r, J, rows=rows)
    assert res.flags == 0 and "dropped" in caplog.text


def test_settings_validation():
    with pytest.raises(ConfigError, match="damping"):
        QPSettings(damping=-1.0)
    with pytest.raises(ConfigError, match="eps_gap"):
        QPSettings(eps_gap=0.0)
    with pytest.raises(ConfigError, match="backend must be one of proxsuite, daqp"):
        QPSettings(backend="osqp")


def test_alternating_row_sets_never_fall_back(g1_urdf):
    # G1 floor rows, then the same step without rows, repeatedly: a warm start carried over from the
    # problem with active rows made ProxSuite report the box-only problem as primal infeasible
    # (reproduced with these seeds); the solver must retry cold instead of returning dq = 0
    import pinocchio as pin

    from umr_pin.retarget.blocks import stack_residuals
    from umr_pin.retarget.constraints import FloorPoints, JointLimits
    from umr_pin.retarget.points import BoundPoints
    from umr_pin.retarget.tracking import PointTracking

    model = pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())
    data = model.createData()
    lb, ub = None, None
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        pts = BoundPoints(rng.integers(1, model.njoints, 400), rng.normal(size=(400, 3)) * 0.06,
                          rng.normal(size=(400, 3)))
        q = pin.neutral(model)
        q[2] = 0.76
        kin = pts.evaluate(model, data, q)
        _, J = stack_residuals([PointTracking(pts, np.arange(400), kin.positions)], model, data, q, kin)
        rows = [FloorPoints(pts).rows(model, data, q, kin)]
        lb, ub = JointLimits.from_model(model).bounds(model, q)
        qp = StepQP(model.nv)
        for _ in range(6):
            target = np.zeros(model.nv)
            target[6:] = rng.normal(size=model.nv - 6) * 0.5
            r = -J @ target + rng.normal(size=len(J)) * 0.01
            for rw in (rows, []):
                res = qp.solve(r, J, lb, ub, rw)
                assert not res.flags & FLAG_FALLBACK
                assert np.linalg.norm(res.dq[6:]) <= 0.4 * (1 + 1e-4)
                if rw:
                    assert rw[0].violation(res.dq) <= 1e-5


def test_rows_that_need_a_longer_step_than_the_trust_radius_get_the_shortest_one(rng):
    """Hard rows dq_10 >= 0.5, dq_11 >= 0.3 on trust DoFs (eta 0.4): no lambda meets the cone.
    The step is the shortest the rows allow (|dq_T| -> 0.583, the joints' share of it on
    dq_10, dq_11 only), flagged as a trust-region step, in a bounded number of solves (the
    search once grew lambda to 1e31 and ran ProxSuite to its iteration limit)."""
    r, J = problem(rng, scale=2.0)
    A = np.zeros((2, NV))
    A[0, 10] = A[1, 11] = 1.0
    rows = [ConstraintRows(A, np.array([0.5, 0.3]), np.full(2, np.inf), "floor")]
    qp = StepQP(NV, settings=QPSettings(max_rows=8))
    res = qp.solve(r, J, rows=rows)
    assert res.flags == FLAG_TRUST_REGION and res.solves < 30
    assert rows[0].violation(res.dq) <= 1e-6
    t = res.dq[6:]
    assert np.linalg.norm(t) == pytest.approx(np.hypot(0.5, 0.3), rel=1e-2)
    assert np.abs(np.delete(t, [4, 5])).max() < 1e-2  # the other joints barely move
    assert np.isfinite(res.lam) and res.lam > 0


def test_trust_region_with_rows_matches_the_cone_problem(rng):
    # the LM loop under box + rows against SLSQP on the cone-constrained problem itself
    r, J = problem(rng, scale=2.0)
    C = rng.normal(size=(6, NV))
    rows = [ConstraintRows(C, np.full(6, -0.05), np.full(6, np.inf), "c")]
    lb, ub = -0.15 * np.ones(NV), 0.15 * np.ones(NV)
    lb[:6], ub[:6] = -np.inf, np.inf
    qp = StepQP(NV, settings=QPSettings(max_rows=8, trust_tol=0.005))
    res = qp.solve(r, J, lb, ub, rows)
    assert res.flags == FLAG_TRUST_REGION
    H, g = J.T @ J + 0.01 * np.eye(NV), J.T @ r
    f = lambda x: 0.5 * x @ H @ x + g @ x
    cons = [{"type": "ineq", "fun": lambda x: C @ x + 0.05, "jac": lambda x: C},
            {"type": "ineq", "fun": lambda x: 0.16 - x[6:] @ x[6:],
             "jac": lambda x: np.r_[np.zeros(6), -2 * x[6:]]}]
    ref = minimize(f, np.zeros(NV), jac=lambda x: H @ x + g, bounds=list(zip(lb, ub)), constraints=cons,
                   method="SLSQP", options={"ftol": 1e-14, "maxiter": 1000}).x
    assert np.linalg.norm(res.dq[6:]) <= 0.4 * (1 + 1e-4)
    assert rows[0].violation(res.dq) <= 1e-5
    # within the 0.5 % boundary tolerance the objective is the cone optimum's
    assert f(res.dq) <= f(ref) + 0.005 * abs(f(ref))
    np.testing.assert_allclose(res.dq, ref, atol=2e-3)


def test_multipliers_against_infinite_or_inactive_bounds_are_caught():
    from umr_pin.retarget.qp import _signs_agree

    inf = np.inf
    lo, up = np.array([0.0, -inf]), np.array([inf, 1.0])
    lb, ub = np.array([-1.0]), np.array([inf])
    at = np.array([0.0, 1.0, -1.0])  # every row and the box entry at its finite bound
    assert _signs_agree(np.array([-2.0, 3.0, -0.5]), at, lo, up, lb, ub)  # each pushes against it
    assert not _signs_agree(np.array([2.0, 3.0, 0.0]), at, lo, up, lb, ub)  # row 0 pushes against +inf
    assert not _signs_agree(np.array([0.0, -3.0, 0.0]), at, lo, up, lb, ub)  # row 1 against -inf
    assert not _signs_agree(np.array([0.0, 0.0, 1.0]), at, lo, up, lb, ub)  # the box entry against +inf
    assert _signs_agree(np.array([1e-9, 0.0, 0.0]), at, lo, up, lb, ub)  # below the relative tolerance
    assert _signs_agree(np.array([-2.0, 3.0]), at[:2], lo, up, None, None)  # no box: rows only
    assert not _signs_agree(np.array([2.0, 0.0]), at[:2], lo, up, None, None)
    # a band (a held point's no-slip rows): the multiplier must push against the side the row is at
    blo, bup = np.array([-3e-4]), np.array([3e-4])
    assert _signs_agree(np.array([-1.0]), np.array([-3e-4]), blo, bup, None, None)  # at lower, pushing up
    assert not _signs_agree(np.array([1.0]), np.array([-3e-4]), blo, bup, None, None)  # at lower, "upper" sign
    assert not _signs_agree(np.array([-1.0]), np.array([0.0]), blo, bup, None, None)  # inside the band
    assert _signs_agree(np.array([-1.0]), np.array([-3e-4 + 5e-7]), blo, bup, None, None)  # within MULTIPLIER_NEAR
    # a row that is not at its bound: its multiplier pushes against nothing
    assert not _signs_agree(np.array([-2.0, 0.0]), np.array([0.5, 0.0]), lo, up, None, None)