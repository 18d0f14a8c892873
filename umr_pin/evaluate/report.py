"""``evaluate``: every metric of one clip on the robot's own geometry, its JSON, and batch summaries.

A report holds JSON-safe numbers (``metrics``) and per-frame series (``series``, for plots):

================= =================================================================== ============
metrics key       content                                                             module
================= =================================================================== ============
floor             lowest-vertex floor penetration (exact on the visual meshes)        :mod:`.floor`
self_penetration  hull-based signed distances between non-adjacent links              :mod:`.self_collision`
joint_limits      count and worst violation (rad/m) against the robot's limits, i.e.     :mod:`.limits`
                  the description's intersected with the registry's overrides;
                  ``joint_limits_description``: against the description file alone
smoothness        joint velocity / acceleration / jerk p95 and max                    :mod:`.smoothness`
root_smoothness   root speed / acceleration / jerk p95 and max (m/s ...)              :mod:`.smoothness`
foot_sliding      horizontal speed of the feet's lowest points in contact (m/s)       :mod:`.feet`
contacts          source ground-contact recall / precision (with a source)            :mod:`.source_contacts`
source_foot_      the source's own foot sliding by the same definition, speeds scaled :func:`scaled_sliding`
sliding           to the robot (with a segmented source): the baseline of foot_sliding
planted_sliding   robot foot sliding over the frames where the source foot is planted :mod:`.source_contacts`
                  (in contact, < 5 cm/s scaled): the sliding the retargeting adds;
                  ``source_mean``: the source foot's own speed on those frames
root_path         root path deviation from the scaled source pelvis (with a source)   :mod:`.source_contacts`
fidelity          bound-point position / normal errors and source self-contacts kept    :mod:`.fidelity`
                  (with a correspondence)
================= =================================================================== ============
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from umr_pin.errors import InputError
from umr_pin.evaluate.feet import FootTrack, find_feet, foot_sliding, track_rigid_foot
from umr_pin.evaluate.floor import floor_penetration
from umr_pin.evaluate.geometry import hull_points, joint_placements
from umr_pin.evaluate.limits import limit_violations
from umr_pin.evaluate.self_collision import build_self_checker, self_penetration
from umr_pin.evaluate.smoothness import joint_smoothness, root_smoothness, speed_series
from umr_pin.io.atomic import write_text

log = logging.getLogger(__name__)

REPORT_FORMAT = "umr-pin/evaluation"


@dataclass(frozen=True)
class EvalSettings:
    """Thresholds of the metrics.

    Attributes:
        z_floor: floor height, metres.
        penetration_tol: floor / self penetration deeper than this counts (m).
        limit_tol: joint-limit violations larger than this count (rad or m).
        contact_height: a foot is in contact when its lowest point is below this height (m).
        contact_vz: ... and its vertical speed below this (m/s).
        self_collision: compute self-penetration (coal, ~1-3 ms per frame).
        self_contact_dist: source bound points closer than this are in self-contact (m, robot scale).
        self_contact_keep: ... and the robot keeps the contact when its points are closer than this (m).
        scale: human-to-robot scale for the root path; ``None`` = robot height / source template height.
    """

    z_floor: float = 0.0
    penetration_tol: float = 1e-3
    limit_tol: float = 1e-6
    contact_height: float = 0.05
    contact_vz: float = 0.3
    self_collision: bool = True
    self_contact_dist: float = 0.02
    self_contact_keep: float = 0.03
    scale: float | None = None


@dataclass
class ClipReport:
    """Metrics of one clip (JSON-safe) and their per-frame series ``(T,)`` arrays."""

    metrics: dict
    series: dict[str, np.ndarray] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(json_safe(self.metrics), indent=2, sort_keys=False)

    def write(self, path: str | Path) -> Path:
        """Write the metrics as JSON to ``path`` atomically; returns the path."""
        write_text(path, self.to_json() + "\n")
        return Path(path)


def json_safe(x):
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def _pop_series(d: dict, prefix: str, series: dict) -> dict:
    if "series" in d:
        series[prefix] = np.asarray(d.pop("series"))
    return d


def model_order_qpos(traj, robot) -> np.ndarray:
    """(T, nq) configurations of trajectory ``traj`` with its joints mapped by name to ``robot``'s order.

    Raises:
        InputError: a joint is missing or extra, or unnamed columns do not match the robot's count.
    """
    if traj.joint_names is None:
        if traj.n_joints != robot.n_joints:
            raise InputError(f"{traj.source or 'trajectory'}: has {traj.n_joints} unnamed joint columns but robot "
                             f"'{robot.id}' has {robot.n_joints} joints; expected a file that names its joints")
        log.warning("%s: no joint names; assuming the robot's model order", traj.source)
        return traj.qpos()
    return traj.to_model_order(robot.joint_names).qpos()


def description_limits(robot) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) (n,) joint limits of the description file itself, without the registry's overrides."""
    lo = np.array(robot.model.lowerPositionLimit[7:], dtype=float)
    hi = np.array(robot.model.upperPositionLimit[7:], dtype=float)
    lo[lo < -1e10], hi[hi > 1e10] = -np.inf, np.inf
    return lo, hi


class RobotEvaluator:
    """Evaluates trajectories of one robot; the hull points, feet and collision pairs are built once.

    Args:
        robot: a :class:`umr_pin.robot.model.RobotModel`.
        settings: thresholds.
    """

    def __init__(self, robot, settings: EvalSettings = EvalSettings()):
        self.robot = robot
        self.settings = settings
        self.hulls = hull_points(robot)
        self.feet = find_feet(robot, self.hulls)
        self._checker = None

    @property
    def checker(self):
        if self._checker is None:
            self._checker = build_self_checker(self.robot)
        return self._checker

    def configurations(self, traj) -> np.ndarray:
        """(T, nq) configurations of ``traj`` with joints mapped by name to the robot's order."""
        return model_order_qpos(traj, self.robot)

    def foot_tracks(self, qs: np.ndarray, fps: float, placements=None) -> dict[str, FootTrack]:
        """{left, right} lowest-point tracks of the robot's feet (``placements`` = :func:`joint_placements`)."""
        s = self.settings
        R, o = joint_placements(self.robot.model, qs) if placements is None else placements
        out = {}
        for side, j in zip(("left", "right"), self.feet.joints):
            out[side] = track_rigid_foot(self.hulls.local[self.hulls.joint == j], R[:, j], o[:, j], fps,
                                         s.z_floor, s.contact_height, s.contact_vz)
        return out

    def evaluate(self, traj, source=None, correspondence=None) -> ClipReport:
        """Every metric of ``traj`` (a :class:`umr_pin.io.readers.Trajectory`).

        Args:
            traj: the robot trajectory (any reader's output).
            source: optional :class:`umr_pin.sources.motion.SurfaceMotion` it was retargeted from; adds
                ``contacts`` (ground-contact preservation) and ``root_path``.
            correspondence: optional :class:`umr_pin.evaluate.fidelity.PointCorrespondence`; adds
                ``fidelity`` (needs ``source``).
        """
        s, robot = self.settings, self.robot
        qs = self.configurations(traj)
        R, o = joint_placements(robot.model, qs)
        series: dict[str, np.ndarray] = {}
        lowest = self.hulls.lowest_heights(R, o)
        series["lowest_height"] = lowest - s.z_floor
        metrics: dict = {
            "format": REPORT_FORMAT,
            "trajectory": traj.source,
            "robot": robot.id,
            "frames": len(qs),
            "fps": float(traj.fps),
            "settings": asdict(s),
            "floor": floor_penetration(lowest, s.z_floor, s.penetration_tol),
            "joint_limits": _pop_series(limit_violations(qs[:, 7:], robot.lower, robot.upper, robot.joint_names,
                                                         s.limit_tol), "limit_violation", series),
            "joint_limits_description": _pop_series(limit_violations(
                qs[:, 7:], *description_limits(robot), robot.joint_names, s.limit_tol),
                "limit_violation_description", series),
            "smoothness": joint_smoothness(qs[:, 7:], traj.fps, robot.joint_names),
            "root_smoothness": root_smoothness(qs[:, :3], traj.fps),
        }
        series["max_joint_speed"] = speed_series(qs[:, 7:], traj.fps)
        tracks = self.foot_tracks(qs, traj.fps, (R, o))
        metrics["foot_sliding"] = foot_sliding(tracks)
        metrics["foot_sliding"]["links"] = list(self.feet.links)
        for side, tr in tracks.items():
            series[f"{side}_foot_height"] = tr.height
            series[f"{side}_foot_slide"] = np.where(tr.contact, tr.slide_speed, np.nan)
        if s.self_collision:
            metrics["self_penetration"] = _pop_series(
                self_penetration(robot, qs, self.checker, s.penetration_tol), "self_penetration", series)
        if source is not None:
            metrics.update(self._source_metrics(traj, qs, tracks, source, correspondence, series))
        elif correspondence is not None:
            raise InputError("evaluate: a correspondence needs the source motion it refers to (source=...)")
        return ClipReport(json_safe(metrics), series)

    def _scale(self, source, correspondence) -> float:
        """Human-to-robot scale: the setting, else the correspondence's, else robot / template height."""
        if self.settings.scale is not None:
            return float(self.settings.scale)
        if correspondence is not None:
            return float(correspondence.scale)
        tz = np.asarray(source.template)[:, 2]
        h = float(tz.max() - tz.min())
        if h <= 1e-6:
            log.warning("the source template is flat; the root path is compared at scale 1")
            return 1.0
        return self.robot.height / h

    def _source_metrics(self, traj, qs, tracks, source, correspondence, series) -> dict:
        from umr_pin.evaluate.source_contacts import (
            contact_preservation,
            planted_sliding,
            root_path_deviation,
            source_foot_tracks,
            source_frames,
            source_pelvis,
        )

        s = self.settings
        ids = source_frames(len(qs), traj.fps, source, traj.frame_ids)
        out: dict = {}
        scale = self._scale(source, correspondence)
        if source.segments is not None:
            src_tracks = source_foot_tracks(source, ids, traj.fps, s.contact_height, s.contact_vz)
            out["contacts"] = contact_preservation(src_tracks, tracks)
            out["source_foot_sliding"] = scaled_sliding(foot_sliding(src_tracks), scale)
            out["planted_sliding"] = planted_sliding(src_tracks, tracks, scale)
        else:
            out["contacts"] = out["source_foot_sliding"] = out["planted_sliding"] = None
            log.info("source has no segment labels; ground-contact preservation skipped")
        out["root_path"] = _pop_series(root_path_deviation(qs[:, :3], source_pelvis(source, ids), scale),
                                       "root_path_deviation", series)
        if correspondence is not None:
            from umr_pin.evaluate.fidelity import fidelity

            fid = fidelity(self.robot, qs, source, ids, correspondence, s.self_contact_dist, s.self_contact_keep)
            series["self_contacts_kept"] = fid["self_contacts"].pop("kept_share_per_frame")
            out["fidelity"] = _pop_series(fid, "fidelity", series)
        return out


def scaled_sliding(sliding: dict, scale: float) -> dict:
    """:func:`~.feet.foot_sliding` statistics with every speed times ``scale`` (source m/s -> robot m/s).

    The source's own feet measured by the same definition, at the robot's size, are the baseline of
    the robot's ``foot_sliding``: a source foot that skims the floor in swing counts as sliding for
    both.  Contact shares and heights are left in the source's units.
    """
    out = {k: (v * scale if k in ("mean", "median", "p95", "max") else v) for k, v in sliding.items()}
    out["feet"] = {side: {**f, "mean": f["mean"] * scale} for side, f in sliding["feet"].items()}
    out["scale"] = float(scale)
    return out


def evaluate(traj, robot, source=None, correspondence=None, settings: EvalSettings = EvalSettings()) -> ClipReport:
    """Metrics of one trajectory on ``robot`` (see :meth:`RobotEvaluator.evaluate`)."""
    return RobotEvaluator(robot, settings).evaluate(traj, source, correspondence)


#: (column, path into the metrics, unit) of the summary table.
SUMMARY_COLUMNS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("floor_max_cm", ("floor", "max_depth"), "cm"),
    ("floor_share", ("floor", "frame_share"), ""),
    ("self_max_cm", ("self_penetration", "max_depth"), "cm"),
    ("limit_count", ("joint_limits", "count"), ""),
    ("limit_worst", ("joint_limits", "worst"), "rad"),
    ("vel_p95", ("smoothness", "velocity", "p95"), "rad/s"),
    ("acc_p95", ("smoothness", "acceleration", "p95"), "rad/s2"),
    ("jerk_p95", ("smoothness", "jerk", "p95"), "rad/s3"),
    ("root_jerk_p95", ("root_smoothness", "jerk", "p95"), "m/s3"),
    ("slide_mean", ("foot_sliding", "mean"), "m/s"),
    ("planted_slide_mean", ("planted_sliding", "mean"), "m/s"),
    ("planted_source_mean", ("planted_sliding", "source_mean"), "m/s"),
    ("contact_recall", ("contacts", "recall"), ""),
    ("self_contact_recall", ("fidelity", "self_contacts", "recall"), ""),
    ("root_dev_max", ("root_path", "max"), "m"),
    ("fidelity_mean", ("fidelity", "position_error_mean"), "H"),
)


def metric_value(metrics: dict, path: Sequence[str]):
    """The number at ``path`` in a metrics dict, or ``None`` when absent."""
    x = metrics
    for k in path:
        if not isinstance(x, dict) or x.get(k) is None:
            return None
        x = x[k]
    return x


def summarize(reports: Sequence[ClipReport | dict]) -> dict:
    """Batch summary: one row per clip and the mean / max of each column over the clips.

    Returns:
        ``{"columns": [...], "units": {column: unit}, "rows": [{"clip": ..., column: value}],
        "mean": {...}, "max": {...}}`` with depths in cm (columns ending ``_cm``), the other values
        in the units of :data:`SUMMARY_COLUMNS` ("" for counts and shares).
    """
    rows = []
    for r in reports:
        m = r.metrics if isinstance(r, ClipReport) else r
        row = {"clip": Path(str(m.get("trajectory", ""))).name}
        for col, path, _ in SUMMARY_COLUMNS:
            v = metric_value(m, path)
            row[col] = None if v is None else float(v) * (100.0 if col.endswith("_cm") else 1.0)
        rows.append(row)
    cols = [c for c, _, _ in SUMMARY_COLUMNS if any(row[c] is not None for row in rows)]
    agg = {"mean": {}, "max": {}}
    for c in cols:
        vals = np.array([row[c] for row in rows if row[c] is not None], dtype=float)
        vals = vals[np.isfinite(vals)]
        agg["mean"][c] = float(vals.mean()) if vals.size else None
        agg["max"][c] = float(vals.max()) if vals.size else None
    units = {c: u for c, _, u in SUMMARY_COLUMNS if c in cols}
    return {"columns": cols, "units": units, "rows": [{k: row[k] for k in ("clip", *cols)} for row in rows], **agg}


def format_table(summary: dict) -> str:
    """A fixed-width text table of :func:`summarize`'s output: a header, the units, a row per clip."""
    cols = summary["columns"]
    units = summary.get("units", {})
    width = max([len("clip")] + [len(r["clip"]) for r in summary["rows"]] + [4])
    fmt = lambda v: "-" if v is None else f"{v:.4g}"
    w = {c: max(12, len(c)) for c in cols}  # every column as wide as its name: values under their names
    lines = ["  ".join([f"{'clip':<{width}}"] + [f"{c:>{w[c]}}" for c in cols]),
             "  ".join([f"{'':<{width}}"] + [f"{'(' + units[c] + ')' if units.get(c) else '':>{w[c]}}" for c in cols])]
    for row in summary["rows"] + [dict(clip="MEAN", **summary["mean"]), dict(clip="MAX", **summary["max"])]:
        lines.append("  ".join([f"{row['clip']:<{width}}"] + [f"{fmt(row.get(c)):>{w[c]}}" for c in cols]))
    return "\n".join(lines)
