"""Exporters from a result (or any :class:`~umr_pin.io.readers.Trajectory`) to consumer formats.

================== ============================================================================== ====== ========
format             content                                                                        root q default
                                                                                                         fps
================== ============================================================================== ====== ========
``mujoco-npz``     UMR's result keys: ``qpos`` (T, 7+n) [xyz, w x y z, joints], ``fps`` (1,),       wxyz   source
                   ``frame_ids``, ``robot_joint_names``, ``robot_name``, ``robot_xml``,
                   ``source_data``, ``source_format``, ``smpl_scale`` (1,); plus ``joint_names``
                   and ``root_quat_order`` = "wxyz"
``beyondmimic-csv`` headerless CSV rows [x y z, qx qy qz qw, joints] + ``<file>.json`` side file   xyzw   30
``lafan-csv``      the same layout (Unitree LAFAN1 G1 order is the MJCF order)                    xyzw   30
``protomotions-npz`` ``base_frame_pos`` (N,3), ``base_frame_wxyz`` (N,4), ``joint_angles`` (N,n),  wxyz   source
                   ``joint_names``, ``fps``
``gmr-pkl``        pickle of a plain dict ``{fps, root_pos, root_rot (xyzw), dof_pos,               xyzw   source
                   local_body_pos: None, link_body_list: None, joint_names}``
================== ============================================================================== ====== ========

Joint columns are written in the consumer's order: ``joint_order`` (names) when given, else the
hinge/slide joints of ``mjcf`` in document order (MuJoCo's qpos order), else the result's model
order.  Columns are mapped **by name**; a joint missing from either side is an
:class:`~umr_pin.errors.InputError`.  A CSV cannot carry names, so a JSON side file
(``clip.csv.json``: ``joint_names``, ``fps``, ``root_quat_order``, ``columns``) is written next to it.
When ``fps`` differs from the trajectory's, the trajectory is resampled first (lerp / slerp, see
:mod:`umr_pin.io.resample`).  Every file is written atomically.
"""

from __future__ import annotations

import io
import json
import logging
import os
import pickle
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from umr_pin.conventions import qpos_pin_to_mujoco, xyzw_to_wxyz
from umr_pin.errors import InputError
from umr_pin.io.atomic import save_npz, write_bytes, write_text
from umr_pin.io.mjcf_order import mjcf_joint_names
from umr_pin.io.readers import Trajectory, csv_meta_path
from umr_pin.io.result import RetargetResult

log = logging.getLogger(__name__)

#: Frame rate of the CSV formats unless ``fps`` is given (BeyondMimic's input default, LAFAN1-G1's rate).
CSV_FPS = 30.0
#: Significant digits written per CSV value (1e-10 relative, well below the 1e-6 round-trip tolerance).
CSV_DIGITS = 12

FORMATS = ("mujoco-npz", "beyondmimic-csv", "lafan-csv", "protomotions-npz", "gmr-pkl")
_DEFAULT_FPS: dict[str, float | None] = {
    "mujoco-npz": None, "beyondmimic-csv": CSV_FPS, "lafan-csv": CSV_FPS, "protomotions-npz": None, "gmr-pkl": None,
}


def _meta(result: RetargetResult | Trajectory) -> dict[str, object]:
    """Provenance strings of a result (empty strings for a bare trajectory)."""
    if isinstance(result, RetargetResult):
        return {"robot_name": result.robot_id, "robot_xml": result.robot_description,
                "source_data": result.source_path, "source_format": result.source_format, "scale": result.scale}
    return {"robot_name": "", "robot_xml": "", "source_data": result.source, "source_format": "", "scale": 1.0}


def prepare(result: RetargetResult | Trajectory, fps: float | None = None,
            joint_order: Sequence[str] | None = None, mjcf: str | os.PathLike | None = None) -> Trajectory:
    """The trajectory of ``result`` in the consumer's joint order and at ``fps`` (None keeps its rate)."""
    traj = Trajectory.from_result(result) if isinstance(result, RetargetResult) else result
    if joint_order is not None:
        order = tuple(joint_order)
    elif mjcf is not None:
        order = mjcf_joint_names(mjcf)
    else:
        order = traj.joint_names
    if order is None:
        raise InputError(f"{traj.source or 'trajectory'}: has no joint names; pass joint_order or an MJCF")
    traj = traj.to_model_order(order)
    if fps is not None:
        traj = traj.resample(float(fps))
    return traj


def _write_mujoco_npz(traj: Trajectory, path: Path, meta: dict) -> None:
    qpos = qpos_pin_to_mujoco(traj.qpos())
    ids = traj.frame_ids if traj.frame_ids is not None else np.arange(traj.n_frames, dtype=np.int64)
    names = np.array(traj.joint_names, dtype=np.str_)
    save_npz(path, qpos=qpos, fps=np.array([traj.fps]), frame_ids=ids.astype(np.int64),
             robot_joint_names=names, joint_names=names, root_quat_order=np.array("wxyz"),
             robot_name=np.array(str(meta["robot_name"])), robot_xml=np.array(str(meta["robot_xml"])),
             source_data=np.array(str(meta["source_data"])), source_format=np.array(str(meta["source_format"])),
             smpl_scale=np.array([float(meta["scale"])]))


def _write_csv(traj: Trajectory, path: Path, meta: dict) -> None:
    rows = traj.qpos()  # x y z, qx qy qz qw, joints: already the BeyondMimic / LAFAN1 layout
    buf = io.StringIO()
    np.savetxt(buf, rows, delimiter=",", fmt=f"%.{CSV_DIGITS}g")
    write_text(path, buf.getvalue())
    side = {
        "columns": ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *traj.joint_names],
        "joint_names": list(traj.joint_names), "fps": traj.fps, "root_quat_order": "xyzw",
        "robot_name": meta["robot_name"], "source_data": meta["source_data"],
    }
    write_text(csv_meta_path(path), json.dumps(side, indent=1) + "\n")


def _write_protomotions_npz(traj: Trajectory, path: Path, meta: dict) -> None:
    save_npz(path, base_frame_pos=traj.root_pos, base_frame_wxyz=xyzw_to_wxyz(traj.root_quat_xyzw),
             joint_angles=traj.joints, joint_names=np.array(traj.joint_names, dtype=np.str_),
             fps=np.array(traj.fps))


def _write_gmr_pkl(traj: Trajectory, path: Path, meta: dict) -> None:
    data = {"fps": float(traj.fps), "root_pos": np.ascontiguousarray(traj.root_pos),
            "root_rot": np.ascontiguousarray(traj.root_quat_xyzw), "dof_pos": np.ascontiguousarray(traj.joints),
            "local_body_pos": None, "link_body_list": None, "joint_names": list(traj.joint_names)}
    write_bytes(path, pickle.dumps(data, protocol=4))


_WRITERS: dict[str, Callable[[Trajectory, Path, dict], None]] = {
    "mujoco-npz": _write_mujoco_npz,
    "beyondmimic-csv": _write_csv,
    "lafan-csv": _write_csv,
    "protomotions-npz": _write_protomotions_npz,
    "gmr-pkl": _write_gmr_pkl,
}


def export(result: RetargetResult | Trajectory, fmt: str, path: str | os.PathLike, fps: float | None = None,
           joint_order: Sequence[str] | None = None, mjcf: str | os.PathLike | None = None) -> Path:
    """Write ``result`` to ``path`` in the consumer format ``fmt``.

    Args:
        result: a :class:`RetargetResult` or a :class:`Trajectory` with joint names.
        fmt: one of :data:`FORMATS`.
        path: output file (its folder is created).
        fps: output frame rate; default 30 for the CSV formats, else the result's own rate.
        joint_order: joint names in the consumer's column order (wins over ``mjcf``).
        mjcf: MJCF whose hinge/slide joints give the column order (MuJoCo's qpos order).

    Returns:
        The path written.

    Raises:
        InputError: unknown format, or the consumer's joints and the result's joints differ.
    """
    if fmt not in _WRITERS:
        raise InputError(f"unknown export format {fmt!r}; expected one of {list(FORMATS)}")
    path = Path(path)
    rate = fps if fps is not None else _DEFAULT_FPS[fmt]
    traj = prepare(result, rate, joint_order, mjcf)
    meta = _meta(result)
    if mjcf is not None:
        meta["robot_xml"] = str(mjcf)  # UMR's key names the MJCF whose joint order the file follows
    _WRITERS[fmt](traj, path, meta)
    log.info("exported %d frames at %g fps (%d joints) to %s as %s", traj.n_frames, traj.fps, traj.n_joints,
             path, fmt)
    return path
