"""Cross-check of forward kinematics: an MJCF in MuJoCo against our Pinocchio model (extra ``[mujoco]``).

For configurations ``q`` (Pinocchio layout, joints in the model's order) the MJCF is posed by joint
*name* (root quaternion converted to MuJoCo's w,x,y,z), ``mj_kinematics`` gives every body's world
position ``x^mj_b``, and Pinocchio's BODY frame of the same name gives ``x^pin_b``.  The report is

    e_b = max_q | x^mj_b(q) - x^pin_b(q) |      (metres, per body present in both)

and ``agree = max_b e_b <= tol``.  Matching descriptions agree to ~1e-6 m (7e-7 m measured on a
G1 URDF/MJCF pair); different revisions of a robot show their differences here instead.

An MJCF without a free joint has its root body welded to the world: its body positions are then
moved by our root placement, ``x = R_root x^mj + p_root`` (exact when the root body sits at the world
origin, as in an MJCF that MuJoCo writes from a URDF).
"""

from __future__ import annotations

import logging
import os

import numpy as np
import pinocchio as pin

from umr_pin.conventions import quat_xyzw_to_matrix, xyzw_to_wxyz
from umr_pin.errors import InputError

log = logging.getLogger(__name__)

#: Default agreement tolerance, metres.
FK_TOLERANCE = 1e-5


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise InputError("the MuJoCo cross-check needs the optional extra: pip install 'umr-pin[mujoco]'") from None
    return mujoco


def random_configurations(robot, n: int, seed: int = 0) -> np.ndarray:
    """(n, nq) configurations: random root pose and joints uniform within (limits clipped to +-1.5 rad)."""
    rng = np.random.default_rng(seed)
    qs = np.repeat(robot.neutral()[None], n, axis=0)
    lo, hi = np.maximum(robot.lower, -1.5), np.minimum(robot.upper, 1.5)
    qs[:, 7:] = rng.uniform(lo, hi, size=(n, robot.n_joints))
    qs[:, :3] = rng.uniform(-1, 1, size=(n, 3))
    quat = rng.normal(size=(n, 4))
    qs[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return qs


def mujoco_fk_check(robot, mjcf: str | os.PathLike, qs: np.ndarray | None = None, n_random: int = 16,
                    tol: float = FK_TOLERANCE, seed: int = 0) -> dict:
    """Compare body positions of ``mjcf`` (MuJoCo) and ``robot`` (Pinocchio) at configurations ``qs``.

    Args:
        robot: :class:`umr_pin.robot.model.RobotModel`.
        mjcf: the MJCF file.
        qs: (T, nq) configurations in Pinocchio layout; default ``n_random`` random ones.
        tol: agreement tolerance (m).

    Returns:
        ``agree`` (bool), ``max_error`` / ``mean_error`` (m), ``worst_body``, ``per_body`` {name: m},
        ``bodies_compared``, ``joints_only_in_mjcf`` / ``joints_only_in_model`` (names), ``tolerance``,
        ``configurations``, ``free_joint`` (whether the MJCF has one), ``mjcf``.
    """
    mujoco = _mujoco()
    try:
        m = mujoco.MjModel.from_xml_path(str(mjcf))
    except ValueError as exc:
        raise InputError(f"{mjcf}: MuJoCo could not load the MJCF ({str(exc).strip()})") from None
    d = mujoco.MjData(m)
    qs = random_configurations(robot, n_random, seed) if qs is None else np.atleast_2d(np.asarray(qs, dtype=float))
    jt = mujoco.mjtJoint
    kinds = [int(k) for k in m.jnt_type]
    free = [j for j in range(m.njnt) if kinds[j] == int(jt.mjJNT_FREE)]
    scalar = {m.joint(j).name: int(m.jnt_qposadr[j]) for j in range(m.njnt)
              if kinds[j] in (int(jt.mjJNT_HINGE), int(jt.mjJNT_SLIDE))}
    model_joints = set(robot.joint_names)
    only_mjcf = sorted(set(scalar) - model_joints)
    only_model = sorted(model_joints - set(scalar))
    common = [(robot.joint_index(n), adr) for n, adr in scalar.items() if n in model_joints]
    frames = {f.name: i for i, f in enumerate(robot.model.frames) if f.type == pin.FrameType.BODY}
    bodies = [(m.body(b).name, b, frames[m.body(b).name]) for b in range(1, m.nbody) if m.body(b).name in frames]
    if not bodies:
        raise InputError(f"{mjcf}: no MJCF body has the name of a link of {robot.id}; expected the same robot")
    data = robot.model.createData()
    err = np.zeros((len(qs), len(bodies)))
    for t, q in enumerate(qs):
        qpos = m.qpos0.copy()
        if free:
            adr = int(m.jnt_qposadr[free[0]])
            qpos[adr:adr + 3] = q[:3]
            qpos[adr + 3:adr + 7] = xyzw_to_wxyz(q[3:7])
        for k, adr in common:
            qpos[adr] = q[7 + k]
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        x_mj = np.array([d.xpos[b] for _, b, _ in bodies])
        if not free:
            x_mj = x_mj @ quat_xyzw_to_matrix(q[3:7]).T + q[:3]
        pin.framesForwardKinematics(robot.model, data, q)
        x_pin = np.array([data.oMf[f].translation for _, _, f in bodies])
        err[t] = np.linalg.norm(x_mj - x_pin, axis=1)
    per_body = err.max(axis=0)
    worst = int(np.argmax(per_body))
    out = {
        "mjcf": str(mjcf),
        "agree": bool(per_body.max() <= tol and not only_mjcf and not only_model),
        "max_error": float(per_body.max()),
        "mean_error": float(err.mean()),
        "worst_body": bodies[worst][0],
        "per_body": {name: float(e) for (name, _, _), e in zip(bodies, per_body)},
        "bodies_compared": len(bodies),
        "joints_only_in_mjcf": only_mjcf,
        "joints_only_in_model": only_model,
        "free_joint": bool(free),
        "configurations": len(qs),
        "tolerance": float(tol),
    }
    if not out["agree"]:
        log.warning("%s and %s disagree: bodies differ by up to %.3g m (%s); joints only in the MJCF %s, "
                    "only in the model %s", mjcf, robot.id, out["max_error"], out["worst_body"], only_mjcf, only_model)
    return out


def format_check(check: dict) -> str:
    """One line stating whether the MJCF and the model agree, and by how much."""
    verdict = "agree" if check["agree"] else "DIFFER"
    line = (f"MuJoCo FK check ({check['mjcf']}): {verdict}: body positions differ by up to "
            f"{check['max_error']:.3g} m (at {check['worst_body']}, {check['bodies_compared']} bodies, "
            f"tolerance {check['tolerance']:g} m)")
    if check["joints_only_in_mjcf"] or check["joints_only_in_model"]:
        line += f"; joints only in the MJCF: {check['joints_only_in_mjcf']}, only in the model: {check['joints_only_in_model']}"
    return line
