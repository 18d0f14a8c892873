"""Automatic T-pose of any humanoid: arms straight out sideways, legs straight down, standing on z = 0.

The limb chains come from :func:`umr_pin.robot.limbs.find_limbs`.  The root is held at the neutral
placement (upright, facing +x); joints named in the registry ``[tpose]`` table are set as given and
kept fixed; the other joints solve a weighted least-squares problem within their limits:

* arms (side s = +1 left, -1 right, d = s * e_y): with S, E, W, H the shoulder, elbow, wrist and
  hand points at the start configuration q0 (neutral + registry values),
  ``E* = S + |E - S| d``, ``W* = E* + |W - E| d`` (position tasks, metres, the vertical error
  weighted :attr:`TPoseSettings.arm_vertical_weight` times the horizontal one) and the hand at
  shoulder height, ``H*_z = S_z`` (only z: a hand mounted off the forearm line stays so);
* legs (Hip = the last hip joint, see :func:`thigh_top`): the knee and ankle keep their q0
  positions when the q0 leg is already straight (thigh and shin within
  :attr:`TPoseSettings.straight_leg_deg` of -z), else ``K* = Hip - |K - Hip| e_z``,
  ``A* = K* - |A - K| e_z``;
* feet keep their q0 world orientation (flat), residual ``log3(R*^T R)`` (rad) times
  :attr:`TPoseSettings.orientation_weight`; torso and head joints keep their q0 values (upright
  torso, head up: they would otherwise lean to help the arms);
* every free joint is pulled towards its neutral value with :attr:`TPoseSettings.posture_weight`
  (rad), which fixes the redundant rotations (upper-arm yaw, forearm roll, fingers).

The solver is placo (``placo.KinematicsSolver``: soft tasks, hard joint limits, one QP per step) on
the URDF with its geometry stripped (placo then loads in milliseconds and needs no mesh paths).  An
MJCF robot, or a URDF placo cannot read, uses :func:`_solve_dls`: scipy's bounded least squares on
the same residuals with Pinocchio Jacobians (placo only reads URDF, hence the fallback).

Afterwards the robot is moved vertically so its lowest point is at z = 0 (lowest geometry vertex,
or lowest frame origin when the robot has no geometry on its limbs) and :func:`tpose_report`
measures the result; :func:`tpose_configuration` raises :class:`~umr_pin.errors.InputError` when
the pose misses the T-pose tolerances (e.g. the joint limits forbid raising the arms).
"""

from __future__ import annotations

import functools
import itertools
import logging
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from umr_pin.conventions import ROOT_NQ, UP
from umr_pin.errors import InputError
from umr_pin.robot.limbs import Chain, Limbs, find_limbs

log = logging.getLogger(__name__)

_LEFT = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class TPoseSettings:
    """How the automatic T-pose is solved and when it is refused.

    Attributes:
        solver: ``"auto"`` (placo for URDF, else DLS), ``"placo"`` or ``"dls"``.
        iterations: maximum solver steps (placo QP steps; residual evaluations of the fallback).
        step_tolerance: stop when the largest joint step is below this (rad or m; the fallback's
            relative ``xtol``).
        orientation_weight: weight of the foot orientation residuals (per rad).
        arm_vertical_weight: weight of the vertical error of the arm key points relative to the
            horizontal one (an arm whose limits forbid pointing sideways stays horizontal).
        posture_weight: weight pulling free joints to their neutral value (per rad).
        damping: placo regularisation task weight (squared joint step), which keeps its steps small
            in directions the tasks do not constrain.
        straight_leg_deg: a q0 leg whose thigh and shin are within this of -z is kept as it is.
        max_segment_deg: refuse when an upper arm or forearm is further than this from horizontal,
            or a thigh/shin further than this from vertical.
        max_hand_height: refuse when a hand is further than this fraction of the robot height
            from its shoulder's height.
        max_foot_tilt_deg: refuse when a foot is tilted more than this from its neutral orientation.
        min_clearance: refuse when a forearm/hand comes closer than this (m) to the rest of the body.
    """

    solver: str = "auto"
    iterations: int = 100
    step_tolerance: float = 1e-7
    orientation_weight: float = 0.3
    arm_vertical_weight: float = 3.0
    posture_weight: float = 1e-2
    damping: float = 1e-4
    straight_leg_deg: float = 10.0
    max_segment_deg: float = 15.0
    max_hand_height: float = 0.05
    max_foot_tilt_deg: float = 10.0
    min_clearance: float = 0.005

    def __post_init__(self):
        if self.solver not in ("auto", "placo", "dls"):
            raise InputError(f"TPoseSettings.solver = {self.solver!r}; expected 'auto', 'placo' or 'dls'")


@dataclass(frozen=True)
class TPoseTargets:
    """What the T-pose solver is asked (world frame, metres; see the module docstring).

    Attributes:
        q0: (nq,) start configuration: neutral root, registry joints set, others neutral.
        positions: (frame name, target (3,), axis weights (3,)) position tasks: the error on
            x, y, z is multiplied by the weights (arms weigh height most; the hand only by height).
        orientations: (frame name, target rotation (3, 3)) orientation tasks.
        fixed: joints not solved and their values: the registry ``[tpose]`` joints, and the torso
            and head joints at their q0 values.
        posture: free joint name -> neutral value.
    """

    q0: np.ndarray
    positions: tuple[tuple[str, np.ndarray, np.ndarray], ...]
    orientations: tuple[tuple[str, np.ndarray], ...]
    fixed: dict[str, float] = field(default_factory=dict)
    posture: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class TPoseResult:
    """A solved T-pose: ``q`` (nq,) on the floor facing +x, and its :func:`tpose_report` dict."""

    q: np.ndarray
    report: dict


# --------------------------------------------------------------------------------- key points
def hand_frame(robot, chain: Chain) -> str | None:
    """The frame that stands for the hand (foot) beyond a chain's end joint, or None.

    The frame attached to the end joint farthest from its origin (e.g. a palm or rubber-hand
    link); else the farthest frame anywhere below the end joint (fingers); None when every such
    frame is within 1 cm of the end joint.
    """
    model = robot.model
    end = model.getJointId(chain.end)
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.neutral())
    o = data.oMi[end].translation
    below = set(_subtree_ids(model, end))
    best, best_d, best_own = None, 0.01, False
    for i, f in enumerate(model.frames):
        if f.parentJoint not in below:
            continue
        own = f.parentJoint == end
        dist = float(np.linalg.norm(data.oMf[i].translation - o))
        if (own and not best_own and dist > 0.01) or (own == best_own and dist > best_d):
            best, best_d, best_own = f.name, dist, own
    return best


def thigh_top(robot, leg: Chain) -> str:
    """The last hip joint above the knee that is at least a quarter of the hip-knee distance away.

    Hip joints are often spread along the pelvis and upper thigh (G1: pitch at the pelvis, yaw
    half-way down); the thigh line that must be vertical runs from the last of them to the knee
    (a joint at the knee itself, as in simple_humanoid, gives no direction and is skipped).
    """
    if leg.middle is None:
        return leg.root
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, robot.neutral())

    def p(n):
        return data.oMi[model.getJointId(n)].translation

    r, k = leg.joints.index(leg.root), leg.joints.index(leg.middle)
    full = np.linalg.norm(p(leg.middle) - p(leg.root))
    for name in reversed(leg.joints[r:k]):
        if np.linalg.norm(p(leg.middle) - p(name)) >= 0.25 * full:
            return name
    return leg.root


def _subtree_ids(model: pin.Model, top: int) -> list[int]:
    return [j for j in range(top, model.njoints) if top in _ancestors(model, j)]


def _ancestors(model: pin.Model, j: int) -> set[int]:
    out = set()
    while j > 0:
        out.add(j)
        j = model.parents[j]
    return out


def _frame(model: pin.Model, name: str) -> int:
    """Frame id by name, preferring the JOINT frame when a joint has the name."""
    if model.existFrame(name, pin.FrameType.JOINT):
        return model.getFrameId(name, pin.FrameType.JOINT)
    return model.getFrameId(name)


def start_configuration(robot) -> np.ndarray:
    """(nq,) neutral configuration with the registry ``[tpose]`` joints set exactly as given.

    A registry value outside the joint limits is kept (and logged at INFO): it is the way to
    T-pose a description whose limits are wrong (simple_humanoid's right shoulder), since
    ``[joint_limits]`` can only narrow the model's limits.  A wrong value (degrees for radians)
    is caught by the T-pose checks of :func:`tpose_configuration`, not here.
    """
    q = robot.configuration(robot.spec.tpose)
    for name, value in robot.spec.tpose.items():
        i = robot.joint_index(name)
        if not robot.lower[i] <= value <= robot.upper[i]:
            log.info("%s: [tpose] %s = %g is outside the joint limits [%g, %g]; used as given",
                        robot.spec.config_path or robot.id, name, value, robot.lower[i], robot.upper[i])
    return q


def _clip_free(robot, q: np.ndarray, fixed: dict[str, float]) -> np.ndarray:
    """``robot.clip_joints(q)`` with the fixed joints put back to their given values."""
    out = robot.clip_joints(q)
    for name, value in fixed.items():
        out[ROOT_NQ + robot.joint_index(name)] = value
    return out


def build_targets(robot, limbs: Limbs, settings: TPoseSettings = TPoseSettings()) -> TPoseTargets:
    """The position/orientation tasks of the T-pose of ``robot`` (see the module docstring)."""
    model = robot.model
    q0 = start_configuration(robot)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q0)

    def p(name):
        return np.array(data.oMf[_frame(model, name)].translation)

    positions, orientations = [], []
    for arm in limbs.arms:
        d = arm.side * _LEFT
        keys = [arm.root] + ([arm.middle] if arm.middle else []) + [arm.end]
        hand = hand_frame(robot, arm)
        keys += [hand] if hand else []
        target = p(keys[0])
        for a, b in itertools.pairwise(keys):
            target = target + np.linalg.norm(p(b) - p(a)) * d
            wz = settings.arm_vertical_weight
            # the hand only at shoulder height: its offset from the forearm line (a gripper mounted
            # in front of the wrist) is the robot's own, forcing it onto the line twists the wrist
            weights = np.array([0.0, 0.0, wz] if b == hand else [1.0, 1.0, wz])
            positions.append((b, target, weights))
    for leg in limbs.legs:
        keys = [thigh_top(robot, leg)] + ([leg.middle] if leg.middle else []) + [leg.end]
        pts = [p(k) for k in keys]
        seg = np.diff(pts, axis=0)
        straight = all(_angle_deg(s, -UP) <= settings.straight_leg_deg for s in seg)
        target = pts[0]
        for k, s in zip(keys[1:], seg):
            target = pts[keys.index(k)] if straight else target - np.linalg.norm(s) * UP
            positions.append((k, target, np.ones(3)))
        orientations.append((leg.end_link, np.array(data.oMf[model.getFrameId(leg.end_link)].rotation)))
    fixed = {n: float(q0[ROOT_NQ + robot.joint_index(n)]) for n in robot.spec.tpose}
    for chain in (limbs.torso, limbs.head):  # upright torso, head up: kept at their q0 values
        for n in (chain.joints if chain is not None else ()):
            fixed.setdefault(n, float(q0[ROOT_NQ + robot.joint_index(n)]))
    neutral = robot.neutral()
    posture = {n: float(neutral[ROOT_NQ + i]) for i, n in enumerate(robot.joint_names) if n not in fixed}
    return TPoseTargets(q0=q0, positions=tuple(positions), orientations=tuple(orientations),
                        fixed=fixed, posture=posture)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) between two 3-vectors."""
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-15))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


# ------------------------------------------------------------------------------------- solvers
@functools.lru_cache(maxsize=16)
def _kinematic_urdf(path: str) -> str:
    """The URDF text at ``path`` without <visual>/<collision> elements (placo needs no meshes)."""
    root = ET.parse(path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    return ET.tostring(root, encoding="unicode")


def _solve_placo(robot, targets: TPoseTargets, settings: TPoseSettings) -> tuple[np.ndarray, int]:
    """placo KinematicsSolver on the stripped URDF; returns (q (nq,), steps)."""
    import placo

    desc = robot.spec.description
    pw = placo.RobotWrapper(str(Path(desc).parent), 0, _kinematic_urdf(str(desc)))
    for i, name in enumerate(robot.joint_names):
        lo, hi = robot.lower[i], robot.upper[i]
        if name in targets.fixed:  # masked; widen so a registry value outside the limits stays feasible
            lo, hi = min(lo, targets.fixed[name]), max(hi, targets.fixed[name])
        if np.isfinite(lo) and np.isfinite(hi):
            pw.set_joint_limits(name, float(lo), float(hi))
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion(targets.q0[6], *targets.q0[3:6]).toRotationMatrix()
    T[:3, 3] = targets.q0[:3]
    pw.set_T_world_fbase(T)
    for i, name in enumerate(robot.joint_names):
        pw.set_joint(name, float(targets.q0[ROOT_NQ + i]))
    pw.update_kinematics()
    solver = placo.KinematicsSolver(pw)
    solver.mask_fbase(True)
    solver.enable_joint_limits(True)
    solver.enable_velocity_limits(False)
    for name in targets.fixed:
        solver.mask_dof(name)
    for k, (frame, p, w) in enumerate(targets.positions):
        # placo weights a task's squared error: w_xy^2 on a full task (build_targets gives x and y the
        # same weight), plus a z-only task for the rest of the z weight
        wxy, wz = float(w[0]), float(w[2])
        if wxy > 0:
            solver.add_position_task(frame, np.asarray(p)).configure(f"pos{k}", "soft", wxy ** 2)
        if wz ** 2 > wxy ** 2:
            tz = solver.add_position_task(frame, np.asarray(p))
            tz.mask.set_axises("z")
            tz.configure(f"posz{k}", "soft", wz ** 2 - wxy ** 2)
    for k, (frame, R) in enumerate(targets.orientations):
        solver.add_orientation_task(frame, np.asarray(R)).configure(f"ori{k}", "soft", settings.orientation_weight ** 2)
    if targets.posture:
        posture = solver.add_joints_task()
        posture.set_joints(dict(targets.posture))
        posture.configure("posture", "soft", settings.posture_weight ** 2)
    solver.add_regularization_task(settings.damping)  # small steps where the tasks leave freedom
    names = robot.joint_names
    last = np.array([pw.get_joint(n) for n in names])
    steps = 0
    for steps in range(1, settings.iterations + 1):
        solver.solve(True)
        pw.update_kinematics()
        now = np.array([pw.get_joint(n) for n in names])
        done = np.max(np.abs(now - last)) < settings.step_tolerance
        last = now
        if done:
            break
    q = np.array(targets.q0, dtype=float, copy=True)
    q[ROOT_NQ:] = last
    return _clip_free(robot, q, targets.fixed), steps


def _residual(robot, targets: TPoseTargets, settings: TPoseSettings, q: np.ndarray, data: pin.Data,
              with_jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Stacked weighted residual r and its Jacobian J (rows, nv) of the T-pose tasks at ``q``.

    Position rows ``diag(w) (p_f(q) - p*)`` with J the frame's LOCAL_WORLD_ALIGNED linear Jacobian;
    orientation rows ``w * log3(R*^T R_f(q))`` with J ~ w * the LOCAL angular Jacobian (the
    Jacobian of log3 is taken as identity, exact at the solution); posture rows ``w (q_j - q*_j)``.
    """
    model = robot.model
    if with_jacobian:
        pin.computeJointJacobians(model, data, q)
    else:
        pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    rows, jac = [], []
    for frame, p, w3 in targets.positions:
        fid = _frame(model, frame)
        rows.append(w3 * (data.oMf[fid].translation - p))
        if with_jacobian:
            jac.append(w3[:, None] * pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
    w = settings.orientation_weight
    for frame, R in targets.orientations:
        fid = model.getFrameId(frame)
        rows.append(w * pin.log3(R.T @ data.oMf[fid].rotation))
        if with_jacobian:
            jac.append(w * pin.getFrameJacobian(model, data, fid, pin.LOCAL)[3:])
    if targets.posture:
        idx = np.array([robot.joint_index(n) for n in targets.posture])
        ref = np.array(list(targets.posture.values()))
        rows.append(settings.posture_weight * (q[ROOT_NQ + idx] - ref))
        if with_jacobian:
            Jp = np.zeros((len(idx), model.nv))
            Jp[np.arange(len(idx)), 6 + idx] = settings.posture_weight
            jac.append(Jp)
    r = np.concatenate(rows)
    return r, (np.concatenate(jac, axis=0) if with_jacobian else None)


def _solve_dls(robot, targets: TPoseTargets, settings: TPoseSettings) -> tuple[np.ndarray, int]:
    """Bounded least squares on :func:`_residual` over the free joints (root and fixed joints held).

    ``scipy.optimize.least_squares`` (trust-region reflective, joint limits as bounds, the
    Pinocchio Jacobian of :func:`_residual`): the same problem placo solves, with the limits
    handled exactly instead of by clamping.  Returns (q (nq,), Jacobian evaluations).
    """
    from scipy.optimize import least_squares

    data = robot.model.createData()
    free = np.array([i for i, n in enumerate(robot.joint_names) if n not in targets.fixed], dtype=int)
    base = np.array(targets.q0, dtype=float, copy=True)
    lo, hi = robot.lower[free], robot.upper[free]

    def full(x):
        q = base.copy()
        q[ROOT_NQ + free] = x
        return q

    def fun(x):
        return _residual(robot, targets, settings, full(x), data, with_jacobian=False)[0]

    def jac(x):
        return _residual(robot, targets, settings, full(x), data)[1][:, 6 + free]

    x0 = np.clip(base[ROOT_NQ + free], lo, hi)
    # tr_solver="lsmr": the default dense SVD of scipy's threaded OpenBLAS took 0.1 s per step on a
    # loaded 2-core machine (0.5 ms single-threaded); LSMR on ~100 x 50 costs well under a millisecond
    sol = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0, tr_solver="lsmr",
                        xtol=settings.step_tolerance, ftol=1e-12, gtol=1e-12, max_nfev=settings.iterations)
    return _clip_free(robot, full(sol.x), targets.fixed), int(sol.njev or sol.nfev)


# ------------------------------------------------------------------------------- measurements
def _body_points(robot, limbs: Limbs, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points of the robot at ``q`` and the Pinocchio joint id owning each.

    Vertices of every link's geometry (``RobotModel.link_geometry``: visual, else collision, else
    skeleton capsules), at most ~2000 per mesh.
    """
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    pts, owner = [], []
    for jid, verts in robot._geometry_meshes:  # (joint id, vertices in the joint frame), cached by RobotModel
        step = max(1, len(verts) // 2000)  # coarse: at most ~2000 vertices per mesh
        v = verts[::step]
        M = data.oMi[jid]
        pts.append(v @ M.rotation.T + M.translation)
        owner.append(np.full(len(v), jid))
    return np.concatenate(pts), np.concatenate(owner)


def _z_range(robot, limbs: Limbs, q: np.ndarray) -> tuple[float, float]:
    """(lowest, highest) z (m) of the robot at ``q`` over every geometry vertex.

    Exact (all vertices, only their z: ``z = v . R[2] + t_z``), unlike the subsampled
    :func:`_body_points` used for the clearance.
    """
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    lo, hi = np.inf, -np.inf
    for jid, verts in robot._geometry_meshes:
        M = data.oMi[jid]
        z = verts @ M.rotation[2] + M.translation[2]
        lo, hi = min(lo, float(z.min())), max(hi, float(z.max()))
    return lo, hi


def _clearance(robot, limbs: Limbs, arm: Chain, pts: np.ndarray, owner: np.ndarray) -> float:
    """Smallest distance (m) from the arm's forearm + hand points to points off that arm."""
    from scipy.spatial import cKDTree

    model = robot.model
    fore = model.getJointId(arm.middle or arm.end)
    arm_top = model.getJointId(arm.joints[0])
    on_fore = np.isin(owner, _subtree_ids(model, fore))
    off_arm = ~np.isin(owner, _subtree_ids(model, arm_top))
    if not on_fore.any() or not off_arm.any():
        return float("inf")
    # the sliding-midpoint tree queries ~30x faster than the balanced one on mesh vertices (measured)
    d, _ = cKDTree(pts[off_arm], balanced_tree=False, compact_nodes=False).query(pts[on_fore], k=1)
    return float(d.min())


def _elevation_deg(v: np.ndarray) -> float:
    """Signed angle (deg) of a vector above the horizontal plane."""
    return float(np.degrees(np.arcsin(np.clip(v[2] / (np.linalg.norm(v) + 1e-15), -1.0, 1.0))))


def tpose_report(robot, q: np.ndarray | None = None, limbs: Limbs | None = None,
                 settings: TPoseSettings = TPoseSettings()) -> dict:
    """Measurements of a T-pose ``q`` (default ``robot.tpose``), all in degrees and metres.

    Returns a dict with ``height_m`` (z extent of ``RobotModel.link_geometry``, skeleton capsules for
    a robot without real geometry), ``lowest_z``, ``geometry`` ("mesh" or "skeleton"), ``torso_tilt_deg`` / ``head_tilt_deg`` (end-link z axis vs its neutral one) and
    one entry per limb:

    * arms: ``upper_elevation_deg`` / ``fore_elevation_deg`` (shoulder->elbow, elbow->wrist angle
      above horizontal), ``upper_lateral_deg`` / ``fore_lateral_deg`` (angle to side * y),
      ``hand_height_error`` (hand z - shoulder z, fraction of the height), ``clearance_m``;
    * legs: ``thigh_deg`` / ``shin_deg`` (last hip joint->knee, knee->ankle angle to -z), ``foot_tilt_deg``
      (foot z axis vs its neutral one), ``foot_lowest_z``.
    """
    q = robot.tpose if q is None else np.asarray(q, dtype=float)
    limbs = find_limbs(robot) if limbs is None else limbs
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    ref = model.createData()
    pin.framesForwardKinematics(model, ref, robot.neutral())

    def p(name):
        return np.array(data.oMf[_frame(model, name)].translation)

    def tilt(link):
        fid = model.getFrameId(link)
        R = data.oMf[fid].rotation @ ref.oMf[fid].rotation.T
        return _angle_deg(R @ UP, UP)

    pts, owner = _body_points(robot, limbs, q)
    z_lo, z_hi = _z_range(robot, limbs, q)
    height = z_hi - z_lo
    out = {"geometry": "skeleton" if robot.link_geometry.geometry_poor else "mesh", "height_m": height,
           "lowest_z": z_lo}
    for arm in limbs.arms:
        d = arm.side * _LEFT
        S, W = p(arm.root), p(arm.end)
        E = p(arm.middle) if arm.middle else 0.5 * (S + W)
        hand = hand_frame(robot, arm)
        Hp = p(hand) if hand else W
        out[arm.name] = {
            "upper_elevation_deg": _elevation_deg(E - S), "fore_elevation_deg": _elevation_deg(W - E),
            "upper_lateral_deg": _angle_deg(E - S, d), "fore_lateral_deg": _angle_deg(W - E, d),
            "hand_height_error": float((Hp[2] - S[2]) / height),
            "clearance_m": _clearance(robot, limbs, arm, pts, owner),
        }
    for leg in limbs.legs:
        Hh, A = p(thigh_top(robot, leg)), p(leg.end)
        K = p(leg.middle) if leg.middle else 0.5 * (Hh + A)
        foot = np.isin(owner, _subtree_ids(model, model.getJointId(leg.end)))
        out[leg.name] = {
            "thigh_deg": _angle_deg(K - Hh, -UP), "shin_deg": _angle_deg(A - K, -UP),
            "foot_tilt_deg": tilt(leg.end_link),
            "foot_lowest_z": float(pts[foot, 2].min()) if foot.any() else float(A[2]),
        }
    out["torso_tilt_deg"] = tilt(limbs.torso.end_link)
    out["head_tilt_deg"] = tilt(limbs.head.end_link) if limbs.head is not None else 0.0
    return out


def tpose_self_collisions(robot, q: np.ndarray | None = None, collision_set=None) -> list[tuple[str, str, float]]:
    """Link pairs that overlap at ``q`` (default ``robot.tpose``) but not in the neutral pose.

    The exact check with :class:`umr_pin.robot.collision.CollisionSet` (convex hulls, coal signed
    distances; pairs touching in the neutral pose and adjacent links are not checked).  It is not
    part of :func:`tpose_configuration` because building the hulls costs 0.2-3 s per robot, more
    than the T-pose itself; the solver's own check is the vertex clearance of the forearms and
    hands in :func:`tpose_report`.

    Args:
        collision_set: a ``CollisionSet(robot, q_reference=robot.neutral())`` to reuse (built if None).

    Returns:
        [(link_a, link_b, signed distance (m, < 0))], deepest first.
    """
    from umr_pin.robot.collision import CollisionSet

    q = robot.tpose if q is None else np.asarray(q, dtype=float)
    cs = CollisionSet(robot, q_reference=robot.neutral()) if collision_set is None else collision_set
    sd = cs.self_distances(q, threshold=0.0)
    out = [(cs.objects[a].link_name, cs.objects[b].link_name, float(phi))
           for (a, b), phi in zip(sd.pairs, sd.phi) if phi < 0.0]
    return sorted(out, key=lambda t: t[2])


def tpose_problems(report: dict, limbs: Limbs, settings: TPoseSettings = TPoseSettings()) -> list[str]:
    """Human-readable list of the tolerances a :func:`tpose_report` misses (empty when it is a T-pose)."""
    bad = []
    for arm in limbs.arms:
        r = report[arm.name]
        for seg in ("upper", "fore"):
            if abs(r[f"{seg}_elevation_deg"]) > settings.max_segment_deg:
                bad.append(f"{arm.name} {seg}arm is {r[f'{seg}_elevation_deg']:+.0f} deg from horizontal")
            elif r[f"{seg}_lateral_deg"] > 45.0:
                bad.append(f"{arm.name} {seg}arm points {r[f'{seg}_lateral_deg']:.0f} deg away from sideways")
        if abs(r["hand_height_error"]) > settings.max_hand_height:
            bad.append(f"{arm.name} hand is {100 * r['hand_height_error']:+.0f} % of the height from shoulder height")
        if r["clearance_m"] < settings.min_clearance:
            bad.append(f"{arm.name} forearm/hand touches the body ({1000 * r['clearance_m']:.0f} mm)")
    for leg in limbs.legs:
        r = report[leg.name]
        for seg in ("thigh", "shin"):
            if r[f"{seg}_deg"] > settings.max_segment_deg:
                bad.append(f"{leg.name} {seg} is {r[f'{seg}_deg']:.0f} deg from vertical")
        if r["foot_tilt_deg"] > settings.max_foot_tilt_deg:
            bad.append(f"{leg.name} foot is tilted {r['foot_tilt_deg']:.0f} deg")
    return bad


# ------------------------------------------------------------------------------------- public
def solve_tpose(robot, settings: TPoseSettings = TPoseSettings()) -> TPoseResult:
    """Solve the T-pose of ``robot`` and measure it (no tolerance check; see :func:`tpose_configuration`).

    The report gets ``solver``, ``steps``, ``seconds`` and ``residual`` (norm of the weighted task
    residual at the solution) on top of the :func:`tpose_report` entries.
    """
    t0 = time.perf_counter()
    limbs = find_limbs(robot)
    targets = build_targets(robot, limbs, settings)
    kind = settings.solver
    if kind == "auto":
        kind = "placo" if robot.spec.format == "urdf" else "dls"
    if kind == "placo":
        try:
            q, steps = _solve_placo(robot, targets, settings)
        except (RuntimeError, ValueError, ImportError) as e:  # placo cannot read this URDF
            log.warning("%s: placo could not solve the T-pose (%s); using damped least squares", robot.id, e)
            kind = "dls"
    if kind == "dls":
        q, steps = _solve_dls(robot, targets, settings)
    r, _ = _residual(robot, targets, settings, q, robot.model.createData(), with_jacobian=False)
    q = _on_floor(robot, limbs, q)
    report = tpose_report(robot, q, limbs, settings)
    report.update(solver=kind, steps=steps, seconds=time.perf_counter() - t0, residual=float(np.linalg.norm(r)))
    return TPoseResult(q=q, report=report)


def _on_floor(robot, limbs: Limbs, q: np.ndarray) -> np.ndarray:
    """Copy of ``q`` moved vertically so the lowest body point (see :func:`_z_range`) is at z = 0."""
    out = np.array(q, dtype=float, copy=True)
    out[2] -= _z_range(robot, limbs, out)[0]
    return out


def tpose_configuration(robot, settings: TPoseSettings = TPoseSettings()) -> np.ndarray:
    """(nq,) T-pose of ``robot`` standing on z = 0, facing +x (what ``RobotModel.tpose`` returns).

    Raises:
        InputError: naming the robot's config when no T-pose within the tolerances of
            :class:`TPoseSettings` is reachable within the joint limits.
    """
    res = solve_tpose(robot, settings)
    limbs = find_limbs(robot)
    bad = tpose_problems(res.report, limbs, settings)
    rep = res.report
    log.info("T-pose of %s: %s, %d steps, %.2f s, residual %.3g; arms elevation L %.1f/%.1f R %.1f/%.1f deg",
             robot.id, rep["solver"], rep["steps"], rep["seconds"], rep["residual"],
             rep["left_arm"]["upper_elevation_deg"], rep["left_arm"]["fore_elevation_deg"],
             rep["right_arm"]["upper_elevation_deg"], rep["right_arm"]["fore_elevation_deg"])
    if bad:
        src = robot.spec.config_path or robot.spec.description
        raise InputError(f"{src}: no T-pose is reachable within the joint limits: {'; '.join(bad)} "
                         "(check [joint_limits] and [tpose] for the joints of these limbs)")
    return res.q
