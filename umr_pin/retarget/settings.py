"""``RetargetSettings``: every Stage II setting in one frozen tree, read from TOML, written as JSON.

Layout (TOML tables = nested dataclasses; every key optional, unknown keys are a ConfigError)::

    mode = "sequential"            # or "bidirectional"
    [targets]     TargetSettings      (scale centre, normal mode, chunk size)
    [selection]   SelectionSettings   (seed, uniform-mode point count)
    [contacts]    ContactSettings     (ground contact / anchors / self-contact maps and costs)
    [smoothness]  SmoothnessSettings  (velocity / acceleration costs, root weights)
    [constraints] ConstraintSettings  (floor points, floor collision, self-collision)
    [solver]      SolverSettings      (iterations; [solver.qp] QPSettings)
    [dp]          DPSettings          (bidirectional Viterbi)
    [filter]      FilterSettings      (trajectory filter; ``enabled`` lives in [postprocess])
    [postprocess] PostprocessSettings (filter on/off, final projection)

Costs are quadratic weights: every residual row is scaled by sqrt(cost) (architecture "Weights").
Defaults are the reference's (``umr-reference.md`` section 2) unless a docstring says otherwise.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

from umr_pin.errors import ConfigError
from umr_pin.retarget.dp import DPSettings
from umr_pin.retarget.filter import FilterSettings
from umr_pin.retarget.qp import QPSettings
from umr_pin.retarget.step import SolverSettings

MODES = ("sequential", "bidirectional")


@dataclass(frozen=True)
class TargetSettings:
    """How human points become robot-sized targets.

    Attributes:
        scale_about: ``"floor_under_pelvis"`` (default; scale about the floor point under the
            source pelvis at the first frame, so the floor stays at z = 0 and the clip starts where
            the source starts) or ``"origin"`` (the reference: about the world origin).
        normal_mode: ``"tpose_offset"`` (reference: the robot's own T-pose normal rotated with the
            human triangle's frame) or ``"direct"`` (the human triangle normal).
        chunk_size: frames of posed vertices held at once (memory bound: chunk x V x 3 floats).
    """

    scale_about: str = "floor_under_pelvis"
    normal_mode: str = "tpose_offset"
    chunk_size: int = 128

    def __post_init__(self) -> None:
        if self.scale_about not in ("floor_under_pelvis", "origin"):
            raise ConfigError(f"targets.scale_about must be 'floor_under_pelvis' or 'origin', got {self.scale_about!r}")
        if self.normal_mode not in ("tpose_offset", "direct"):
            raise ConfigError(f"targets.normal_mode must be 'tpose_offset' or 'direct', got {self.normal_mode!r}")
        if self.chunk_size < 1:
            raise ConfigError(f"targets.chunk_size must be >= 1, got {self.chunk_size}")


@dataclass(frozen=True)
class SelectionSettings:
    """The selected set I.

    Attributes:
        seed: seed of the per-segment uniform draws (reference 0) and of the FPS start.
        uniform_points: |I| of the uniform mode for unsegmented sources (reference 456).
        leg_normal_scale: factor on the normal cost of the UpLeg and Leg segments (reference 1;
            default 0).  Why: the scaled human's proportions rarely match the robot's (G1: T-pose
            hips 0.83 m high, the scaled demo source's 0.71 m), so thigh/shin normals copied from
            the human contradict the leg points: on the G1 demo the swing foot points stayed 4.6-5.2 cm
            below their targets (robot feet lifted 0-2.8 cm while the scaled source lifted 4-8 cm);
            with the leg normals off the converged per-frame optimum is 0.9 cm below, and the ankle
            frames lift 3.2-5.8 cm per step (reference settings: 1.7-3.7 cm).  Foot, torso and arm
            normals keep their costs.
    """

    seed: int = 0
    uniform_points: int = 456
    leg_normal_scale: float = 0.0

    def __post_init__(self) -> None:
        if self.uniform_points < 1:
            raise ConfigError(f"selection.uniform_points must be >= 1, got {self.uniform_points}")
        if not self.leg_normal_scale >= 0:
            raise ConfigError(f"selection.leg_normal_scale must be >= 0, got {self.leg_normal_scale}")


@dataclass(frozen=True)
class ContactSettings:
    """Contact maps from the source (robot-scaled metres) and their costs.

    Attributes:
        tau: contact distance tau_c (m), ground and self.
        snap: heights below it snap to 0 (m).
        max_ground: at most this many ground-contact (and anchor) points.
        strength_floor: lower clip of the contact strength clip((tau - h_rel)/tau, floor, 1).
        ground_cost: cost of a contact height row, times strength^2 (reference row scale 10 s).
        anchors: enable the no-slip anchors.
        anchor_cost: cost of an anchor row, times strength^2 (reference row scale 5 s, i.e. 25;
            default 800).  Why: at 25 the foot point tracking (cost 10 on 30 points following the
            source) drags the planted foot; on the G1 demo (leg normals off) the robot's foot slid
            0.067 m/s mean (median 0.054) over the frames where the source foot is locked; 400: 0.028
            (0.019), 1600: 0.015 (0.009) but 1.2 mm self-penetration.  With 800 and leg normals off
            the evaluator's foot sliding on the G1 demo is mean 0.204 m/s, median 0.021 (reference
            settings: 0.283, median 0.091); swing lift is unchanged (anchors release when the
            source point lifts).
        anchor_height: a point within this height (m) of the frame's lowest source point is
            planted when it is also slow (:mod:`umr_pin.retarget.contacts`); < 0 restores the
            reference rule (only points snapped to the floor).  Measured (G1, robot foot sliding
            over the frames where the source foot is planted, evaluator ``planted_sliding``):
            cmu_131_01 0.169 -> 0.053 m/s mean at 0.02, the demo 0.020 -> 0.012 m/s (reference
            settings: 0.079).  Default 0.05, the evaluator's contact height: at 0.02 a foot planted
            4-5 cm above the other one (BVH bodies) had no anchor at all (Talos cmu_131_01: 9 of
            28 planted frames of the left foot, 0.28 m/s there); 0.05 took Talos 10.0 -> 6.3 cm/s on
            cmu_131_01, 12.4 -> 8.0 on cmu_131_03, G1 5.5 -> 4.6 and 3.6 -> 3.0, fidelity unchanged
            (before the no-slip rows).  ``anchor_speed`` 0.1 / 0.15 / 0.3 gave the same on both
            clips; 0.3 pinned the slowly sliding feet of the known-answer test clip (2.4 cm point
            error, 0.36 mm at 0.1).
        anchor_speed: planted points move slower than this (m/s, scaled source, horizontal);
            ``inf`` disables the test (reference).
        anchor_drift: an anchor is renewed once its source point has moved this far (m,
            horizontal) since the anchor was set (:class:`~umr_pin.retarget.ground.AnchorTracker`);
            ``inf``: never (reference).
        no_slip: also bound the horizontal speed of the anchored points, and of the hull corners
            of their links that touch the floor, by HARD rows of the step QP
            (:class:`~umr_pin.retarget.ground.NoSlipRows`; not in the reference, whose soft anchors
            are the only no-slip term).  Measured (planted sliding, anchor_height 0.05): Talos
            cmu_131_01 6.3 -> 3.7 cm/s, cmu_131_03 8.0 -> 3.8; G1 4.6 -> 4.3 and 3.0 -> 3.1; about
            5 % slower.  What remains is mostly lift-off / touch-down frames and the trajectory
            filter (G1 cmu_131_01 without the filter: 2.8 cm/s).  At most 16 held points per frame
            (half for the correspondence points, half for the hull corners, shared evenly by the
            links); a QP that cannot meet them with the floor and collision rows drops them first.
        no_slip_speed: that bound (m/s): a held point moves at most ``no_slip_speed / fps``
            horizontally from the previous frame's pose.
        no_slip_points: at most this many held points per link (fewer when many links are held).
        pivots: on a link with points planted by height but none slower than ``anchor_speed`` (a
            foot turning on its ball), hold the floor point its planted points turn about
            (:mod:`umr_pin.retarget.pivot`) with the no-slip rows (needs ``no_slip``; not in the
            reference).  Measured, 7 robots x CMU 131_01 and 131_03: planted sliding 1.85 -> 1.31
            cm/s mean (<= 1 cm/s on 5 of 14 clips, was 2), fidelity x1.004 (simple_humanoid CMU
            131_03 +5 %), jerk p95 x1.02, contacts and clearances unchanged; the demo (no fast
            turn) is the same bits.
        pivot_speed: that point is held when it moves slower than this (m/s, scaled source).
        pivot_reach: ... and lies within this distance (m, horizontal) of a planted point.
        slip_margin: on a link with points planted by height but none anchored (a foot lifting,
            landing or turning) and no such link below it, bound the horizontal step of up to
            ``no_slip_points`` of those points by hard rows (optional, like the no-slip rows): each
            moves at most its source point's speed plus this margin (m/s) from the warm start
            (needs ``no_slip``); ``inf``: off (not in the reference).  Why: the anchors and pivots
            hold only slow points, so at a lift-off the robot foot was free to catch up with its
            targets at any speed: CMU 131_01, Romeo's right foot (hip yaw limited to 15 degrees, it
            stood 50 degrees off the source's toe-out) turned 31 degrees in the frame it lifted,
            its lowest point moving 1.7 m/s against the source's 0.18, and two such frames made
            91 % of its planted sliding.  Measured, 6 robots x 3 clips (demo, CMU 131_01, 131_03)
            against off: planted sliding CMU 1.36 -> 0.89 cm/s mean (<= 1 cm/s on 5 -> 9 of 12;
            Romeo 131_01 3.69 -> 0.94), demo 0.30 -> 0.32, jerk p95 -2.2 %, surface fidelity +1.2 %,
            contacts kept the same but simple_humanoid CMU 131_03 (a hop; its swing foot hovers at
            the evaluator's 5 cm contact height) 93.2 -> 91.1 %, floor, self and limits within the
            same bounds, the same time.  Bounding every such link, the shin above a foot too: 0.91
            cm/s (7 of 12); and with every link bounded, margin 0.05: 0.88 cm/s, fidelity +1.9 %; 0.2: 0.97,
            Talos CMU 131_01 contacts 97.5 -> 93.2 %; bounding only points within 1-2 cm of the
            floor on the robot: 1.01-1.14 cm/s, no better contacts; one band per link (its fastest
            low point's speed): 1.02; two points per link: 1.01; bounds only where the source point
            moves slower than 0.3 m/s: 0.96 (6 of 12; simple_humanoid 131_03 contacts 91.4 %); the
            bounded links' floor-touching hull corners bounded too (2 or 4 a link): 0.88-0.89
            (8 of 12; Talos 131_01 1.28-1.31).
        self_contact: enable self-contact pairs (forced off for unsegmented sources).
        self_topk: at most this many pairs under ``tau`` (threshold_global_topk).
        self_rank_min: weight of the farthest per-segment-pair closest pair (ranks fall 1 -> it).
        self_cost: cost of a pair row, times the pair weight (reference 500).
        touch_eps: source distance (m) under which a pair is two-sided (pulled into contact).
    """

    tau: float = 0.1
    snap: float = 0.005
    max_ground: int = 128
    strength_floor: float = 0.05
    ground_cost: float = 100.0
    anchors: bool = True
    anchor_cost: float = 800.0
    anchor_height: float = 0.05
    anchor_speed: float = 0.1
    anchor_drift: float = 0.02
    no_slip: bool = True
    no_slip_speed: float = 0.01
    no_slip_points: int = 4
    pivots: bool = True
    pivot_speed: float = 0.1
    pivot_reach: float = 0.03
    slip_margin: float = 0.1
    self_contact: bool = True
    self_topk: int = 256
    self_rank_min: float = 0.1
    self_cost: float = 500.0
    touch_eps: float = 0.01

    def __post_init__(self) -> None:
        for name in ("anchor_speed", "anchor_drift", "pivot_speed"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"contacts.{name} must be > 0, got {getattr(self, name)}")
        for name in ("tau", "ground_cost", "anchor_cost", "self_cost"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"contacts.{name} must be >= 0, got {getattr(self, name)}")
        if not self.tau > 0:
            raise ConfigError(f"contacts.tau must be > 0, got {self.tau}")
        if not self.slip_margin >= 0:
            raise ConfigError(f"contacts.slip_margin must be >= 0 (inf: off), got {self.slip_margin}")
        if not self.pivot_reach >= 0:
            raise ConfigError(f"contacts.pivot_reach must be >= 0, got {self.pivot_reach}")
        if not (self.no_slip_speed >= 0 and self.no_slip_points >= 1):
            raise ConfigError(f"contacts.no_slip_speed must be >= 0 and no_slip_points >= 1, got "
                              f"{self.no_slip_speed}, {self.no_slip_points}")


@dataclass(frozen=True)
class SmoothnessSettings:
    """Temporal smoothness over joints AND root (the reference regularises joints only).

    Attributes:
        velocity_cost, acceleration_cost: reference 1.0 and 0.5.
        root_translation, root_rotation: per-DoF weight of the root (m, rad) relative to joints.
    """

    velocity_cost: float = 1.0
    acceleration_cost: float = 0.5
    root_translation: float = 1.0
    root_rotation: float = 1.0


@dataclass(frozen=True)
class ConstraintSettings:
    """Hard rows of the step QP.

    Attributes:
        z_floor: floor height (m).
        floor_points: lowest bound surface points stay above the floor (all correspondence points).
        floor_band, floor_max_rows: candidates below z_floor + band, at most this many.
        floor_collision: CollisionSet objects stay above the floor.
        floor_margin: clearance of the collision objects (m).
        self_collision: non-adjacent CollisionSet pairs keep apart.
        self_margin: signed-distance margin (m; reference -0.001, default 0).  Why: the
            linearised rows overshoot the margin by ~0.2 mm, so -0.001 gave 1.22 mm on the G1 demo
            (hip against torso, 1.2 % of frames; over the evaluator's 1 mm tolerance); 0 gives
            0.07 mm with the same tracking and foot sliding.
        collision_threshold: candidate distance of collision rows (m).  0.05 (the reference: 0.1):
            over 7 robots x 3 clips the same floor and self penetration, fidelity, contacts and
            sliding as 0.1, with 43 instead of 84 self pairs computed per query on the G1 demo (13
            instead of 50 rows) and 4-6 % more frames/s; 0.03 let one clip reach 1.36 mm.
        collision_max_rows: at most this many rows per collision block.
    """

    z_floor: float = 0.0
    floor_points: bool = True
    floor_band: float = 0.05
    floor_max_rows: int = 128
    floor_collision: bool = True
    floor_margin: float = 0.0
    self_collision: bool = True
    self_margin: float = 0.0
    collision_threshold: float = 0.05
    collision_max_rows: int = 64


@dataclass(frozen=True)
class PostprocessSettings:
    """After the passes.

    Attributes:
        filter: run the LQR trajectory filter (:mod:`umr_pin.retarget.filter`).
        project: re-solve the frames the filter pushed through the floor / into self-collision
            (a minimum-change projection under the hard rows).
        project_tol: violation (m) that triggers the re-solve of a frame.
        project_iters: Gauss-Newton iterations of one projection re-solve.
        contact_lock: after the filter, hold the feet the passes held with no-slip rows
            (:meth:`~umr_pin.retarget.retargeter.Retargeter.lock_contacts`).
        lock_speed: horizontal speed bound (m/s) of those held points in the contact lock.
        lock_iters: Gauss-Newton iterations of one contact-lock re-solve.  1: the filtered pose is
            millimetres from the locked one; measured against 3 (G1 demo and cmu_131_03, Talos
            cmu_131_01, simple_humanoid cmu_131_03): planted sliding 0.52 / 3.09 / 2.79 / 3.16 vs
            0.53 / 3.06 / 2.67 / 3.11 cm/s, the same contacts and floor, the lock a third cheaper.
        filter_hold_cost: cost (1/m^2, against the filter's unit cost per rad^2 or m^2 of change)
            of a held point's horizontal step between consecutive frames, inside the trajectory
            filter (:meth:`~umr_pin.retarget.retargeter.Retargeter.filter_rows`); 0: the columns
            are filtered alone and the contact lock restores the feet.
        filter_keep_cost: cost (1/m^2) of a change, by the filter, of the geometry the hard rows
            of the passes were close to: heights of the floor points lower than
            ``filter_keep_band`` above the floor, distances of the self-collision pairs within
            ``filter_keep_band`` of the self margin (kept where clear, pulled back to the bound
            where the pass left them violated).  1e5: planted sliding CMU 1.96 cm/s over 7 robots
            x 3 clips, jerk p95 x1.11 against the plain filter; 1e4: 2.02, x1.07; 1e3: 2.08,
            x1.04 and self-penetration up to 0.93 mm.
        filter_keep_band: metres.
    """

    filter: bool = True
    project: bool = True
    project_tol: float = 5e-4
    project_iters: int = 3
    contact_lock: bool = True
    lock_speed: float = 0.01
    lock_iters: int = 1
    filter_hold_cost: float = 1e5
    filter_keep_cost: float = 1e5
    filter_keep_band: float = 0.01

    def __post_init__(self) -> None:
        for name in ("lock_speed", "filter_hold_cost", "filter_keep_cost", "filter_keep_band"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"postprocess.{name} must be finite and >= 0, got {v}")
        if not (self.project_tol >= 0 and self.project_iters >= 1 and self.lock_iters >= 1):
            raise ConfigError(f"postprocess: project_tol >= 0, project_iters >= 1 and lock_iters >= 1 are "
                              f"required, got {self.project_tol}, {self.project_iters}, {self.lock_iters}")


def _default_solver() -> SolverSettings:
    # 1-3 steps per later frame with early stop (the reference takes exactly one).  cost_tol 3e-2
    # (stop when a step changes the frame cost by < 3 %): over 7 robots x 3 clips (demo, CMU
    # 131_01, 131_03) 1.64 instead of 1.93 iterations per frame with cost_tol 1e-2, the same
    # surface fidelity (mean ratio 1.000), floor / self penetration and limits, planted sliding demo
    # 0.84 vs 0.81 cm/s and CMU 2.94 vs 3.06, jerk p95 -5 %; G1 demo 2-4 % faster (a later
    # iteration reuses the frame's geometry rows: the first one carries most of a frame's cost).
    # 1e-1: 1.35 iterations, a 2.6 mm self-penetration on one clip.  One step per frame (the
    # reference): planted sliding 3.6 instead of 0.9 cm/s on the GR2T2 demo, fidelity 4 % worse.
    # (cost_tol 1e-2 against 1e-3 earlier: 1.8 vs 2.3 iterations on the G1 demo, 28 % faster.)
    # hold_tol 1 mm: no early stop while a held point is dragged more than 1 mm out of its no-slip
    # band by the (nonlinear) step; GR2T2 demo planted sliding 2.35 -> 0.86 cm/s, G1 demo 1.78
    # iterations per frame as before (0.1 mm: 1.94 iterations, no better on the CMU clips).
    # feasibility_tol 1 mm, at most 2 steps: the pass's own output (what step() streams) ended
    # frames up to 9.6 mm into the floor and 91 mm into a self pair (43 frames beyond 5 mm over 7
    # robots x 3 clips, 405 beyond 0.5 mm); with the test, the re-read after trust-region steps and
    # the QP's duality-gap test, 0.98 mm at most (134 beyond 0.5 mm), 1.65 instead of 1.64 steps a
    # frame; the final trajectory as good or better: projected frames 6.9 -> 3.1 a clip, source
    # contacts kept 97.8 -> 98.1 %, planted sliding demo 0.21 -> 0.24 and CMU 1.89 -> 1.85 cm/s,
    # the same jerk and mean fidelity (iCub's CMU clips 2-4 % worse, Talos and Romeo 1-3 % better).
    return SolverSettings(iters=3, first_iters=15, step_tol=1e-4, cost_tol=3e-2, hold_tol=1e-3,
                          feasibility_tol=1e-3, feasibility_iters=2, qp=QPSettings())


@dataclass(frozen=True)
class RetargetSettings:
    """Every Stage II setting (see the module docstring for the layout)."""

    mode: str = "sequential"
    targets: TargetSettings = field(default_factory=TargetSettings)
    selection: SelectionSettings = field(default_factory=SelectionSettings)
    contacts: ContactSettings = field(default_factory=ContactSettings)
    smoothness: SmoothnessSettings = field(default_factory=SmoothnessSettings)
    constraints: ConstraintSettings = field(default_factory=ConstraintSettings)
    solver: SolverSettings = field(default_factory=_default_solver)
    dp: DPSettings = field(default_factory=DPSettings)
    filter: FilterSettings = field(default_factory=FilterSettings)
    postprocess: PostprocessSettings = field(default_factory=PostprocessSettings)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"mode must be one of {MODES}, got {self.mode!r}")

    # ------------------------------------------------------------------------------------------ io
    @classmethod
    def from_dict(cls, data: dict, source: str = "settings") -> RetargetSettings:
        """Build from nested dicts (TOML tables); unknown keys and wrong types raise ConfigError."""
        return _build(cls, data, source, "", cls())

    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> RetargetSettings:
        """Read a TOML file (see the module docstring); a missing file or bad key is a ConfigError."""
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{p}: settings file not found; expected a TOML file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
        return cls.from_dict(data, str(p))

    def to_dict(self) -> dict:
        return _to_plain(self)

    def to_json(self) -> str:
        """Every setting as JSON (sorted keys; ``inf`` written as the string ``"inf"``)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    def to_toml(self) -> str:
        """Every setting as a TOML file that :meth:`from_toml` reads back to these settings.

        Unset optional values (``None``) are written as comments; the meaning and unit of each key
        is in the docstring of its dataclass.  ``docs/settings.toml`` is this for the defaults.
        """
        lines: list[str] = []
        _toml_table(self, "", lines)
        return "\n".join(lines).strip() + "\n"


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return ("inf" if v > 0 else "-inf") if v in (float("inf"), float("-inf")) else repr(v)
    if isinstance(v, (int, str)):
        return json.dumps(v)
    if isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
        return "[" + ", ".join(_toml_value(x) for x in (v.tolist() if hasattr(v, "tolist") else v)) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(obj, name: str, lines: list[str]) -> None:
    """Scalars of dataclass ``obj`` under ``[name]``, then its nested dataclasses as sub-tables."""
    fields = dataclasses.fields(obj)
    if name:
        lines += ["", f"[{name}]"]
    for f in fields:
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            continue
        lines.append(f"# {f.name} = (unset)" if v is None else f"{f.name} = {_toml_value(v)}")
    for f in fields:
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            _toml_table(v, f"{name}.{f.name}" if name else f.name, lines)


def _to_plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, float) and obj in (float("inf"), float("-inf")):
        return "inf" if obj > 0 else "-inf"
    return obj


def _build(cls, data, source: str, prefix: str, base):
    """``base`` with the keys of ``data`` replaced (nested tables recursively).

    A table starts from the PARENT's default of that field (``RetargetSettings().solver`` takes 3
    iterations, the bare ``SolverSettings()`` 1), so a file that sets one key of a table keeps the
    other defaults of docs/settings.toml.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: [{prefix.rstrip('.')}] must be a table")
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls) if not f.name.startswith("_")}
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{source}: unknown key '{prefix}{key}'; expected one of {sorted(names)}")
        tp = hints[key]
        if dataclasses.is_dataclass(tp):
            kwargs[key] = _build(tp, value, source, f"{prefix}{key}.", getattr(base, key))
            continue
        kwargs[key] = _coerce(value, tp, source, prefix + key)
    try:
        return dataclasses.replace(base, **kwargs)
    except ConfigError as exc:  # a dataclass's own check: say which file and table
        raise ConfigError(f"{source}: [{prefix.rstrip('.') or 'root'}] {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: invalid [{prefix.rstrip('.') or 'root'}] settings ({exc})") from None


def _coerce(value, tp, source: str, key: str):
    if value == "inf":
        value = float("inf")
    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{key}' must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{key}' must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: '{key}' must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{key}' must be a string, got {value!r}")
        return value
    if origin is typing.Union or str(tp).startswith("numpy") or "ndarray" in str(tp):
        import numpy as np  # optional arrays (DPSettings.dof_weights)

        return None if value is None else np.asarray(value, dtype=float)
    return value
