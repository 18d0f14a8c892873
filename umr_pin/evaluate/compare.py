"""Comparison of two trajectories of the same robot (ours or other tools'): joints, bodies, metrics.

Alignment: both trajectories are mapped by joint name to the robot's model order, ``B`` is resampled
to ``A``'s frame rate (lerp / slerp, :meth:`Trajectory.resample`); then the rows are matched by the
source frame ids when both files store them (e.g. two retargets of different parts of one clip),
else both are cut to the common duration from their first frames (row t is the time ``t / fps``).

With ``q^A_t``, ``q^B_t`` (T, nq) aligned:

* joint differences ``d_tj = |q^A_tj - q^B_tj|`` (rad/m): mean and max per joint and overall;
* root: position distance (m) and orientation angle ``2 acos |<quat_A, quat_B>|`` (rad);
* bodies: world position distance of every link (BODY frame) by forward kinematics (m):
  mean and max per link and overall;
* the metrics of :class:`umr_pin.evaluate.report.RobotEvaluator` for A and B side by side.
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from umr_pin.evaluate.report import SUMMARY_COLUMNS, RobotEvaluator, metric_value

log = logging.getLogger(__name__)


def _increasing(ids) -> bool:
    return ids is not None and len(ids) > 0 and bool(np.all(np.diff(ids) > 0))


def align(a, b, by: str = "auto"):
    """(A, B) at A's frame rate on common rows.

    ``by="time"``: both from their first frame, cut to the shorter.  ``by="frame_ids"``: the rows
    whose source frame ids (after resampling) appear in both.  ``"auto"`` uses the frame ids when
    both trajectories carry strictly increasing ones that overlap, else time.
    """
    from umr_pin.errors import InputError
    from umr_pin.io.readers import Trajectory

    if by not in ("auto", "time", "frame_ids"):
        raise InputError(f"compare: alignment {by!r} is unknown; expected 'auto', 'time' or 'frame_ids'")
    b = b.resample(a.fps) if b.fps != a.fps else b
    pick = lambda t, rows: Trajectory(t.root_pos[rows], t.root_quat_xyzw[rows], t.joints[rows],
                                      t.joint_names, t.fps, t.source,
                                      None if t.frame_ids is None else t.frame_ids[rows])
    usable = _increasing(a.frame_ids) and _increasing(b.frame_ids)
    if by == "frame_ids" and not usable:
        raise InputError("compare: aligning by frame ids needs both trajectories to store increasing frame ids")
    if usable and by in ("auto", "frame_ids"):
        common, ia, ib = np.intersect1d(a.frame_ids, b.frame_ids, return_indices=True)
        if len(common):
            if len(common) != max(a.n_frames, b.n_frames):
                log.info("comparing the %d rows whose source frames appear in both files", len(common))
            return pick(a, ia), pick(b, ib)
        if by == "frame_ids":
            raise InputError("compare: the two trajectories share no source frame id")
    T = min(a.n_frames, b.n_frames)
    if a.n_frames != b.n_frames:
        log.info("comparing the first %d frames (A has %d, B %d at %g fps)", T, a.n_frames, b.n_frames, a.fps)
    return pick(a, slice(0, T)), pick(b, slice(0, T))


def body_positions(robot, qs: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """(link names, (T, L, 3) world positions of the BODY frames) at configurations ``qs``."""
    model, data = robot.model, robot.model.createData()
    ids = [i for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY]
    out = np.empty((len(qs), len(ids), 3))
    for t, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        out[t] = [data.oMf[i].translation for i in ids]
    return tuple(model.frames[i].name for i in ids), out


def quat_angle(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """(T,) rotation angle (rad) between unit quaternions (T, 4) x,y,z,w of either sign.

    ``|log(R_a^T R_b)|`` through scipy (``2 acos |<qa, qb>|`` loses precision near zero).
    """
    from scipy.spatial.transform import Rotation

    return (Rotation.from_quat(qa).inv() * Rotation.from_quat(qb)).magnitude()


def compare(a, b, robot, evaluator: RobotEvaluator | None = None, source=None, metrics: bool = True,
            by: str = "auto") -> dict:
    """Differences between trajectories ``a`` and ``b`` of ``robot`` (see the module docstring).

    Returns:
        ``frames``, ``fps``, ``joints`` {mean, max, per_joint {name: {mean, max}}, series (T, n)},
        ``root`` {position_mean, position_max, angle_mean, angle_max}, ``bodies`` {mean, max,
        per_link {name: max}}, and with ``metrics`` also ``metrics_a``, ``metrics_b`` (report dicts)
        and ``side_by_side`` {column: [a, b]} in the units of
        :data:`umr_pin.evaluate.report.SUMMARY_COLUMNS` (depths in cm).
    """
    ev = evaluator or RobotEvaluator(robot)
    a, b = align(a, b, by)
    qa, qb = ev.configurations(a), ev.configurations(b)
    d = np.abs(qa[:, 7:] - qb[:, 7:])
    names = robot.joint_names
    out: dict = {"frames": len(qa), "fps": float(a.fps), "a": a.source, "b": b.source}
    out["joints"] = {
        "mean": float(d.mean()), "max": float(d.max()) if d.size else 0.0,
        "per_joint": {n: {"mean": float(d[:, k].mean()), "max": float(d[:, k].max())} for k, n in enumerate(names)},
    }
    dp = np.linalg.norm(qa[:, :3] - qb[:, :3], axis=1)
    ang = quat_angle(qa[:, 3:7], qb[:, 3:7])
    out["root"] = {"position_mean": float(dp.mean()), "position_max": float(dp.max()),
                   "angle_mean": float(ang.mean()), "angle_max": float(ang.max())}
    links, pa = body_positions(robot, qa)
    _, pb = body_positions(robot, qb)
    db = np.linalg.norm(pa - pb, axis=2)
    out["bodies"] = {"mean": float(db.mean()), "max": float(db.max()),
                     "per_link": {n: float(db[:, k].max()) for k, n in enumerate(links)}}
    series = {"joints_a": qa[:, 7:], "joints_b": qb[:, 7:], "joint_diff": d, "body_diff": db.max(axis=1)}
    if metrics:
        ra, rb = ev.evaluate(a, source), ev.evaluate(b, source)
        out["metrics_a"], out["metrics_b"] = ra.metrics, rb.metrics
        out["side_by_side"] = {}
        for col, path, _ in SUMMARY_COLUMNS:  # in the table's units (depths in cm)
            k = 100.0 if col.endswith("_cm") else 1.0
            pair = [metric_value(m, path) for m in (ra.metrics, rb.metrics)]
            if any(v is not None for v in pair):
                out["side_by_side"][col] = [None if v is None else float(v) * k for v in pair]
        series["report_a"], series["report_b"] = ra.series, rb.series
    out["_series"] = series
    return out


def most_different_joints(result: dict, k: int = 4) -> list[str]:
    """The ``k`` joints with the largest max difference in a :func:`compare` result."""
    per = result["joints"]["per_joint"]
    return sorted(per, key=lambda n: per[n]["max"], reverse=True)[:k]


def format_comparison(result: dict) -> str:
    """Text table of a :func:`compare` result: differences, then the metrics of A and B."""
    j, r, bo = result["joints"], result["root"], result["bodies"]
    lines = [f"A: {result['a']}", f"B: {result['b']}", f"frames compared: {result['frames']} at {result['fps']:g} fps",
             f"joint angle difference   mean {j['mean']:.4g} rad   max {j['max']:.4g} rad",
             f"root position difference mean {r['position_mean']:.4g} m     max {r['position_max']:.4g} m",
             f"root angle difference    mean {r['angle_mean']:.4g} rad   max {r['angle_max']:.4g} rad",
             f"body position difference mean {bo['mean']:.4g} m     max {bo['max']:.4g} m",
             "joints that differ most: " + ", ".join(f"{n} ({j['per_joint'][n]['max']:.3g})"
                                                     for n in most_different_joints(result))]
    if "side_by_side" in result:
        fmt = lambda v: "-" if v is None else f"{v:.4g}"
        units = {c: u for c, _, u in SUMMARY_COLUMNS}
        lines.append(f"{'metric':<16}{'A':>12}{'B':>12}  unit")
        for col, (va, vb) in result["side_by_side"].items():
            lines.append(f"{col:<16}{fmt(va):>12}{fmt(vb):>12}  {units[col]}")
    return "\n".join(lines)
