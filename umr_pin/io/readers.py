"""Readers of retargeted trajectories written by umr-pin and by MuJoCo-based tools.

Every reader returns a :class:`Trajectory` in the project's conventions (root quaternion x,y,z,w,
metres, radians).  Formats (``fmt`` of :func:`read_trajectory`):

================== =========================================================================== ======
name               content                                                                     root q
================== =========================================================================== ======
``umr-result``     our own result file (:class:`umr_pin.io.result.RetargetResult`)            xyzw
``umr-npz``        UMR / MuJoCo-layout npz: ``qpos`` (T, 7+n), ``robot_joint_names``, ``fps``  wxyz
``holosoma-npz``   ``qpos`` (T, 7+n[+7 object]), ``fps``; ``joint_names`` and                  wxyz
                   ``root_quat_order`` honoured when present (e.g. the GMR npz of the tests)
``gmr-pkl``        GMR pickle ``{fps, root_pos, root_rot, dof_pos, ...}`` (restricted unpickler) xyzw
``csv``            BeyondMimic / LAFAN1 headerless CSV ``[xyz, qx qy qz qw, joints]``          xyzw
``protomotions-npz`` ``{base_frame_pos, base_frame_wxyz, joint_angles}``                       wxyz
``motion-npz``     trainer npz with body states: holosoma RL export (``joint_pos`` = full qpos)  wxyz
                   or BeyondMimic-style (root = body 0); ``joint_names`` required
================== =========================================================================== ======

Aliases: ``mujoco-npz`` = ``umr-npz``; ``beyondmimic-csv``, ``lafan-csv`` = ``csv`` (the names of
:mod:`umr_pin.io.exporters`).  ``fmt="auto"`` detects the format from the file's content.

When a file carries no joint names (CSV without its ``.json`` side file, GMR pickles, holosoma npz),
the column order is read from an MJCF (``mjcf=``, see :mod:`umr_pin.io.mjcf_order`); without one the
reader raises :class:`~umr_pin.errors.InputError`.  Names stored in the file win over the MJCF.

Pickles run code when loaded; :func:`safe_pickle_load` only rebuilds plain containers, numbers,
strings, ``None`` and numpy arrays / dtypes / scalars, and refuses every other global.  Object arrays
inside npz files are read through the same restricted unpickler, never through ``allow_pickle=True``.
"""

from __future__ import annotations

import io
import json
import logging
import os
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from umr_pin.conventions import ROOT_NQ, wxyz_to_xyzw
from umr_pin.errors import InputError
from umr_pin.io.mjcf_order import mjcf_joint_names
from umr_pin.io.resample import lerp, resampled_times, slerp_xyzw

log = logging.getLogger(__name__)

#: Largest accepted deviation of a root quaternion's norm from 1 (quaternions are then normalised).
QUAT_NORM_TOL = 1e-3
#: Frame rate assumed for a CSV without side file or ``fps=`` (BeyondMimic's and LAFAN1's default).
CSV_DEFAULT_FPS = 30.0
#: Suffix of the JSON side file that carries a CSV's joint names and fps.
CSV_META_SUFFIX = ".json"

FORMATS = ("umr-result", "umr-npz", "holosoma-npz", "gmr-pkl", "csv", "protomotions-npz", "motion-npz")
ALIASES = {"mujoco-npz": "umr-npz", "beyondmimic-csv": "csv", "lafan-csv": "csv"}


# ============================================================================================ Trajectory
@dataclass(frozen=True)
class Trajectory:
    """A floating-base trajectory in the project's conventions.

    Attributes:
        root_pos: (T, 3) float root positions, metres, world frame (z up).
        root_quat_xyzw: (T, 4) float unit root quaternions, x,y,z,w.
        joints: (T, n) float joint positions (radians / metres).
        joint_names: (n,) names of the ``joints`` columns, or ``None`` when the file had none.
        fps: frames per second.
        source: the file the trajectory was read from (or a description).
        frame_ids: (T,) int source frame index of each row, or ``None`` when unknown.
    """

    root_pos: np.ndarray
    root_quat_xyzw: np.ndarray
    joints: np.ndarray
    joint_names: tuple[str, ...] | None
    fps: float
    source: str = ""
    frame_ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        where = self.source or "trajectory"
        pos = np.asarray(self.root_pos, dtype=float)
        quat = np.asarray(self.root_quat_xyzw, dtype=float)
        jnt = np.asarray(self.joints, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) == 0:
            raise InputError(f"{where}: root positions have shape {pos.shape}; expected (T >= 1, 3)")
        T = len(pos)
        if quat.shape != (T, 4):
            raise InputError(f"{where}: root quaternions have shape {quat.shape}; expected ({T}, 4)")
        if jnt.ndim == 1 and jnt.size == 0:
            jnt = np.zeros((T, 0))
        if jnt.ndim != 2 or jnt.shape[0] != T:
            raise InputError(f"{where}: joint positions have shape {jnt.shape}; expected ({T}, n)")
        for name, arr in (("root positions", pos), ("root quaternions", quat), ("joint positions", jnt)):
            if not np.isfinite(arr).all():
                raise InputError(f"{where}: {name} hold NaN or infinite values")
        norm = np.linalg.norm(quat, axis=1)
        if np.abs(norm - 1.0).max() > QUAT_NORM_TOL:
            k = int(np.argmax(np.abs(norm - 1.0)))
            raise InputError(f"{where}: root quaternion of frame {k} has norm {norm[k]:.6g}; expected unit "
                             "quaternions (check the quaternion order and the root columns)")
        names = None
        if self.joint_names is not None:
            names = tuple(str(n) for n in self.joint_names)
            if len(names) != jnt.shape[1]:
                raise InputError(f"{where}: {len(names)} joint names for {jnt.shape[1]} joint columns")
            if len(set(names)) != len(names):
                raise InputError(f"{where}: joint names hold duplicates; expected unique names")
        fps = float(self.fps)
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"{where}: fps is {self.fps}; expected a positive number")
        ids = None
        if self.frame_ids is not None:
            ids = np.asarray(self.frame_ids).reshape(-1).astype(np.int64)
            if ids.shape != (T,):
                raise InputError(f"{where}: frame ids have shape {ids.shape}; expected ({T},)")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("root_pos", pos)
        set_("root_quat_xyzw", quat / norm[:, None])
        set_("joints", jnt)
        set_("joint_names", names)
        set_("fps", fps)
        set_("frame_ids", ids)

    # ------------------------------------------------------------------------------------ building
    @classmethod
    def from_qpos(cls, qpos: np.ndarray, joint_names: Sequence[str] | None, fps: float, source: str = "",
                  frame_ids: np.ndarray | None = None) -> "Trajectory":
        """From Pinocchio free-flyer configurations (T, 7 + n): root xyz, quaternion x,y,z,w, joints."""
        q = np.asarray(qpos, dtype=float)
        if q.ndim != 2 or q.shape[1] < ROOT_NQ:
            raise InputError(f"{source or 'qpos'}: configurations have shape {q.shape}; expected (T, 7 + n)")
        return cls(q[:, 0:3], q[:, 3:7], q[:, ROOT_NQ:], None if joint_names is None else tuple(joint_names),
                   fps, source, frame_ids)

    @classmethod
    def from_result(cls, result) -> "Trajectory":
        """From a :class:`umr_pin.io.result.RetargetResult`."""
        return cls.from_qpos(result.qpos, result.joint_names, result.fps,
                             source=result.source_path or result.robot_id, frame_ids=result.frame_ids)

    # ------------------------------------------------------------------------------------ views
    @property
    def n_frames(self) -> int:
        return int(len(self.root_pos))

    @property
    def n_joints(self) -> int:
        return int(self.joints.shape[1])

    def qpos(self) -> np.ndarray:
        """(T, 7 + n) Pinocchio configurations: root xyz, quaternion x,y,z,w, joints."""
        return np.concatenate([self.root_pos, self.root_quat_xyzw, self.joints], axis=1)

    def with_joint_names(self, joint_names: Sequence[str]) -> "Trajectory":
        """The same trajectory with its columns named ``joint_names`` (n,)."""
        return Trajectory(self.root_pos, self.root_quat_xyzw, self.joints, tuple(joint_names), self.fps,
                          self.source, self.frame_ids)

    def to_model_order(self, joint_names: Sequence[str]) -> "Trajectory":
        """The trajectory with its joint columns reordered to ``joint_names``, matched by name.

        Raises:
            InputError: the trajectory has no joint names, a requested joint is missing from it, or it has
                joints that ``joint_names`` does not list.
        """
        target = tuple(str(n) for n in joint_names)
        where = self.source or "trajectory"
        if self.joint_names is None:
            raise InputError(f"{where}: has no joint names, so its columns cannot be mapped by name; "
                             "pass an MJCF (mjcf=...) that gives the joint order")
        if len(set(target)) != len(target):
            raise InputError(f"{where}: the requested joint order holds duplicate names")
        index = {n: i for i, n in enumerate(self.joint_names)}
        missing = [n for n in target if n not in index]
        extra = [n for n in self.joint_names if n not in set(target)]
        if missing:
            raise InputError(f"{where}: joints {missing} of the requested order are missing from the trajectory")
        if extra:
            raise InputError(f"{where}: joints {extra} of the trajectory are not in the requested order")
        cols = np.array([index[n] for n in target], dtype=np.int64)
        return Trajectory(self.root_pos, self.root_quat_xyzw, self.joints[:, cols], target, self.fps,
                          self.source, self.frame_ids)

    def resample(self, fps: float) -> "Trajectory":
        """The trajectory at ``fps`` (lerp for positions and joints, slerp for the root, see :mod:`.resample`).

        Frame ids are interpolated and rounded to the nearest source frame.
        """
        if float(fps) == self.fps:
            return self
        times = resampled_times(self.n_frames, self.fps, float(fps))
        ids = None
        if self.frame_ids is not None:
            ids = np.rint(lerp(self.frame_ids.astype(float), self.fps, times)).astype(np.int64)
        return Trajectory(lerp(self.root_pos, self.fps, times), slerp_xyzw(self.root_quat_xyzw, self.fps, times),
                          lerp(self.joints, self.fps, times), self.joint_names, float(fps), self.source, ids)


# ============================================================================================ pickles
def _latin1_encode(obj: str, encoding: str = "latin1") -> bytes:
    """``_codecs.encode`` as protocol-2 pickles use it for bytes; only the latin-1 codec is allowed."""
    # compare the name itself: codecs.lookup would import modules named by the file
    if encoding.lower().replace("-", "").replace("_", "") not in ("latin1", "iso88591", "l1") \
            or not isinstance(obj, str):
        raise pickle.UnpicklingError(f"refusing _codecs.encode with codec {encoding!r}")
    return obj.encode("latin1")


try:  # numpy >= 2
    from numpy._core import multiarray as _multiarray, numeric as _numeric
except ImportError:  # numpy 1.26
    from numpy.core import multiarray as _multiarray, numeric as _numeric

_NP_CORE = ("numpy._core.multiarray", "numpy.core.multiarray")
_ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    **{(m, "_reconstruct"): _multiarray._reconstruct for m in _NP_CORE},
    **{(m, "scalar"): _multiarray.scalar for m in _NP_CORE},
    # pickle protocol 5 rebuilds arrays from an out-of-band buffer
    **{(m, "_frombuffer"): _numeric._frombuffer for m in ("numpy._core.numeric", "numpy.core.numeric")},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("collections", "OrderedDict"): dict,
    **{(m, n): f for m in ("builtins", "__builtin__")  # "__builtin__": protocol <= 2 (fix_imports)
       for n, f in (("set", set), ("frozenset", frozenset), ("complex", complex))},
    ("_codecs", "encode"): _latin1_encode,
}


class _RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals of :data:`_ALLOWED_GLOBALS` (no code can run)."""

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            pass
        if module == "numpy.dtypes" and name.endswith("DType"):  # numpy >= 2 dtype classes
            cls = getattr(np.dtypes, name, None)
            if isinstance(cls, type) and issubclass(cls, np.dtype):
                return cls
        raise pickle.UnpicklingError(f"refusing to load global {module}.{name}")


def safe_pickle_load(data: bytes | io.BufferedIOBase, source: str = "pickle") -> Any:
    """Unpickle ``data`` allowing only plain containers, numbers, strings, ``None`` and numpy arrays.

    Raises:
        InputError: the pickle references anything else (a class, a function), naming the global, or is
            not a readable pickle.
    """
    fh = io.BytesIO(data) if isinstance(data, (bytes, bytearray)) else data
    try:
        return _RestrictedUnpickler(fh).load()
    except pickle.UnpicklingError as exc:
        raise InputError(f"{source}: unsafe or unreadable pickle ({exc}); only plain containers, numbers, "
                         "strings and numpy arrays are accepted") from None
    except Exception as exc:  # noqa: BLE001 - any failure of a malformed pickle is the file's fault
        raise InputError(f"{source}: not a readable pickle ({type(exc).__name__}: {exc})") from None


# ============================================================================================ npz files
def load_npz_safely(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every array of an npz; object arrays go through :func:`safe_pickle_load` instead of ``allow_pickle``."""
    path = Path(path)
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not an .npz (zip) file")
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for member in zf.namelist():
                if not member.endswith(".npy"):
                    continue
                key = member[: -len(".npy")]
                with zf.open(member) as fh:
                    version = np.lib.format.read_magic(fh)
                    if version == (1, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                    else:
                        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                    if dtype.hasobject:
                        arr = safe_pickle_load(fh, f"{path}: key '{key}'")
                        out[key] = np.asarray(arr)
                        continue
                with zf.open(member) as fh:
                    out[key] = np.lib.format.read_array(fh, allow_pickle=False)
    except InputError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    return out


# ============================================================================================ helpers
def _str(value: Any) -> str:
    return str(np.asarray(value).reshape(-1)[0]) if np.asarray(value).size else ""


def _names(value: Any) -> tuple[str, ...]:
    return tuple(str(n) for n in np.asarray(value).reshape(-1))


def _fps(value: Any, path: Path, key: str = "fps") -> float:
    arr = np.asarray(value)
    if arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
        raise InputError(f"{path}: key '{key}' is {value!r}; expected one number (frames per second)")
    return float(arr.reshape(()))


def _require(d: dict, keys: Sequence[str], path: Path, what: str) -> None:
    for k in keys:
        if k not in d:
            raise InputError(f"{path}: key '{k}' is missing; expected a {what} file")


def _resolve_names(names: tuple[str, ...] | None, n: int, mjcf: str | os.PathLike | None, path: Path
                   ) -> tuple[str, ...]:
    """The joint names of a file: its own when present, else the MJCF's scalar joints, else an error."""
    if names is not None:
        if mjcf is not None:
            log.debug("%s: the file names its joints; the MJCF order is not used to read it", path)
        return names
    if mjcf is None:
        raise InputError(f"{path}: the file has no joint names; pass the robot's MJCF (mjcf=... / --mjcf) "
                         "to give the order of its joint columns")
    names = mjcf_joint_names(mjcf)
    if len(names) != n:
        raise InputError(f"{path}: has {n} joint columns but the MJCF {mjcf} has {len(names)} hinge/slide "
                         "joints; expected the MJCF of the robot that wrote the file")
    return names


def _from_mujoco_qpos(qpos: np.ndarray, names: tuple[str, ...] | None, mjcf, fps: float, path: Path,
                      frame_ids=None, quat_order: str = "wxyz") -> Trajectory:
    """A trajectory from MuJoCo configurations (T, 7 + n [+ 7 object free joint]) with root ``quat_order``."""
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] < ROOT_NQ:
        raise InputError(f"{path}: key 'qpos' has shape {q.shape}; expected (T, 7 + n) MuJoCo configurations")
    n_cols = q.shape[1] - ROOT_NQ
    if names is None and mjcf is not None:
        names = mjcf_joint_names(mjcf)
        if n_cols not in (len(names), len(names) + ROOT_NQ):
            raise InputError(f"{path}: has {n_cols} joint columns but the MJCF {mjcf} has {len(names)} "
                             "hinge/slide joints; expected the MJCF of the robot that wrote the file")
    if names is not None and n_cols == len(names) + ROOT_NQ:  # holosoma appends an object's free joint
        log.info("%s: ignoring the 7 object columns after the %d robot joints", path, len(names))
        q = q[:, : ROOT_NQ + len(names)]
    names = _resolve_names(names, q.shape[1] - ROOT_NQ, mjcf, path)
    if quat_order not in ("wxyz", "xyzw"):
        raise InputError(f"{path}: key 'root_quat_order' is {quat_order!r}; expected 'wxyz' or 'xyzw'")
    quat = wxyz_to_xyzw(q[:, 3:7]) if quat_order == "wxyz" else q[:, 3:7]
    return Trajectory(q[:, 0:3], quat, q[:, ROOT_NQ:], names, fps, str(path), frame_ids)


# ============================================================================================ readers
def read_umr_result(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """Our own result file (root x,y,z,w, joints in model order, names stored)."""
    from umr_pin.io.result import RetargetResult

    result = RetargetResult.load(path)
    traj = Trajectory.from_result(result)
    return Trajectory(traj.root_pos, traj.root_quat_xyzw, traj.joints, traj.joint_names, traj.fps, str(path),
                      traj.frame_ids)


def read_umr_npz(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """UMR's result npz (and our ``mujoco-npz`` export): ``qpos`` w,x,y,z root, ``robot_joint_names``, ``fps``."""
    path = Path(path)
    d = load_npz_safely(path)
    _require(d, ("qpos", "fps"), path, "UMR result npz")
    names = _names(d["robot_joint_names"]) if "robot_joint_names" in d else (
        _names(d["joint_names"]) if "joint_names" in d else None)
    order = _str(d["root_quat_order"]) if "root_quat_order" in d else "wxyz"
    return _from_mujoco_qpos(d["qpos"], names, mjcf, _fps(d["fps"], path), path, d.get("frame_ids"), order)


def read_holosoma_npz(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """holosoma's retarget npz: ``qpos`` (T, 7 + n [+ 7 object]) with w,x,y,z root and ``fps``.

    ``joint_names`` and ``root_quat_order`` are used when the file has them.
    """
    path = Path(path)
    d = load_npz_safely(path)
    _require(d, ("qpos",), path, "MuJoCo qpos npz")
    names = _names(d["joint_names"]) if "joint_names" in d else None
    order = _str(d["root_quat_order"]) if "root_quat_order" in d else "wxyz"
    if "fps" in d:
        rate = _fps(d["fps"], path)
    elif fps is not None:
        rate = float(fps)
    else:
        raise InputError(f"{path}: key 'fps' is missing; pass fps= (--fps) to give the frame rate")
    return _from_mujoco_qpos(d["qpos"], names, mjcf, rate, path, d.get("frame_ids"), order)


def read_motion_npz(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """Trainer npz with body states (holosoma RL export, BeyondMimic-style): ``joint_pos``, ``body_pos_w``, ...

    holosoma's ``joint_pos`` is the full MuJoCo qpos (T, 7 + n) with a w,x,y,z root while ``joint_names``
    (n,) excludes the root.  A BeyondMimic-style ``joint_pos`` (T, n) holds only the joints; the root is
    then body 0 of ``body_pos_w`` / ``body_quat_w`` (w,x,y,z), the articulation's root body.  The joints
    of these files are in the simulator's articulation order, so ``joint_names`` must be stored: an MJCF
    order would silently be wrong for them.
    """
    path = Path(path)
    d = load_npz_safely(path)
    _require(d, ("joint_pos", "fps"), path, "trainer motion npz")
    if "joint_names" not in d:
        raise InputError(f"{path}: key 'joint_names' is missing; a trainer npz lists its joints in the "
                         "simulator's articulation order, so read the CSV or npz it was made from instead")
    names = _names(d["joint_names"])
    jp = np.asarray(d["joint_pos"], dtype=float)
    rate = _fps(d["fps"], path)
    if jp.ndim == 2 and jp.shape[1] in (len(names) + ROOT_NQ, len(names) + 2 * ROOT_NQ):
        return _from_mujoco_qpos(jp, names, None, rate, path)
    if jp.ndim == 2 and jp.shape[1] == len(names):
        _require(d, ("body_pos_w", "body_quat_w"), path, "trainer motion npz")
        return Trajectory(d["body_pos_w"][:, 0], wxyz_to_xyzw(d["body_quat_w"][:, 0]), jp, names, rate, str(path))
    raise InputError(f"{path}: key 'joint_pos' has shape {jp.shape}; expected (T, {len(names)}) or "
                     f"(T, {len(names) + ROOT_NQ}) for the {len(names)} joint names")


def read_protomotions_npz(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """ProtoMotions' input npz ``{base_frame_pos (N,3), base_frame_wxyz (N,4), joint_angles (N,dof)}``."""
    path = Path(path)
    d = load_npz_safely(path)
    _require(d, ("base_frame_pos", "base_frame_wxyz", "joint_angles"), path, "ProtoMotions npz")
    jnt = np.asarray(d["joint_angles"], dtype=float)
    names = _resolve_names(_names(d["joint_names"]) if "joint_names" in d else None,
                           jnt.shape[1] if jnt.ndim == 2 else -1, mjcf, path)
    if "fps" in d:
        rate = _fps(d["fps"], path)
    elif fps is not None:
        rate = float(fps)
    else:
        raise InputError(f"{path}: key 'fps' is missing; pass fps= (--fps) to give the frame rate")
    return Trajectory(d["base_frame_pos"], wxyz_to_xyzw(d["base_frame_wxyz"]), jnt, names, rate, str(path))


def read_gmr_pkl(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """GMR's pickle ``{fps, root_pos (T,3), root_rot (T,4) x,y,z,w, dof_pos (T,n), ...}``, restricted unpickler."""
    path = Path(path)
    with open(path, "rb") as fh:
        d = safe_pickle_load(fh, str(path))
    if not isinstance(d, dict):
        raise InputError(f"{path}: the pickle holds a {type(d).__name__}; expected GMR's dict of arrays")
    _require(d, ("root_pos", "root_rot", "dof_pos"), path, "GMR pickle")
    if "fps" in d:
        rate = _fps(d["fps"], path)
    elif fps is not None:
        rate = float(fps)
    else:
        raise InputError(f"{path}: key 'fps' is missing; pass fps= (--fps) to give the frame rate")
    dof = np.asarray(d["dof_pos"], dtype=float)
    names = _resolve_names(_names(d["joint_names"]) if d.get("joint_names") is not None else None,
                           dof.shape[1] if dof.ndim == 2 else -1, mjcf, path)
    return Trajectory(d["root_pos"], d["root_rot"], dof, names, rate, str(path))


def csv_meta_path(path: str | os.PathLike) -> Path:
    """The JSON side file next to a CSV export (``clip.csv`` -> ``clip.csv.json``)."""
    path = Path(path)
    return path.with_name(path.name + CSV_META_SUFFIX)


def read_csv(path: str | os.PathLike, mjcf=None, fps=None) -> Trajectory:
    """BeyondMimic / LAFAN1 headerless CSV: ``[x, y, z, qx, qy, qz, qw, joints...]`` per row.

    Joint names and fps come from the side file :func:`csv_meta_path` when present, else from ``mjcf``
    and ``fps`` (default :data:`CSV_DEFAULT_FPS`).
    """
    path = Path(path)
    try:
        rows = np.loadtxt(path, delimiter=",", dtype=float, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a headerless numeric CSV ({exc}); expected one frame per row") from None
    if rows.shape[0] == 0 or rows.shape[1] < ROOT_NQ:
        raise InputError(f"{path}: CSV has shape {rows.shape}; expected rows of [xyz, qx qy qz qw, joints]")
    names = None
    rate = None
    meta_path = csv_meta_path(path)
    if meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{meta_path}: side file is not valid JSON ({exc})") from None
        if meta.get("root_quat_order", "xyzw") != "xyzw":
            raise InputError(f"{meta_path}: key 'root_quat_order' is {meta['root_quat_order']!r}; expected 'xyzw'")
        names = tuple(meta["joint_names"]) if meta.get("joint_names") is not None else None
        rate = float(meta["fps"]) if meta.get("fps") is not None else None
    if rate is None:
        rate = float(fps) if fps is not None else CSV_DEFAULT_FPS
        if fps is None:
            log.info("%s: no fps given, assuming %g fps", path, rate)
    names = _resolve_names(names, rows.shape[1] - ROOT_NQ, mjcf, path)
    return Trajectory(rows[:, 0:3], rows[:, 3:7], rows[:, ROOT_NQ:], names, rate, str(path))


_READERS: dict[str, Callable[..., Trajectory]] = {
    "umr-result": read_umr_result,
    "umr-npz": read_umr_npz,
    "holosoma-npz": read_holosoma_npz,
    "gmr-pkl": read_gmr_pkl,
    "csv": read_csv,
    "protomotions-npz": read_protomotions_npz,
    "motion-npz": read_motion_npz,
}


def detect_format(path: str | os.PathLike) -> str:
    """The reader format of a file, from its content (zip members, pickle opcode, text)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: trajectory file not found")
    with open(path, "rb") as fh:
        head = fh.read(2)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            keys = {m[: -len(".npy")] for m in zf.namelist() if m.endswith(".npy")}
        if "format" in keys:
            fmt = _str(load_npz_safely(path)["format"]) if "format" in keys else ""
            if fmt == "umr-pin/result":
                return "umr-result"
            raise InputError(f"{path}: key 'format' is {fmt!r}; expected 'umr-pin/result' or a known npz layout")
        if {"base_frame_pos", "base_frame_wxyz", "joint_angles"} <= keys:
            return "protomotions-npz"
        if {"joint_pos", "body_pos_w"} <= keys:
            return "motion-npz"
        if "qpos" in keys and "robot_joint_names" in keys:
            return "umr-npz"
        if "qpos" in keys:
            return "holosoma-npz"
        raise InputError(f"{path}: npz with keys {sorted(keys)} is not a known trajectory layout; expected "
                         "'qpos' (UMR/holosoma), 'base_frame_pos' (ProtoMotions), 'joint_pos' + 'body_pos_w' (trainer npz) "
                         "or a umr-pin result")
    if head[:1] == b"\x80" or path.suffix.lower() in (".pkl", ".pickle"):
        return "gmr-pkl"
    return "csv"


def read_trajectory(path: str | os.PathLike, fmt: str = "auto", mjcf: str | os.PathLike | None = None,
                    fps: float | None = None) -> Trajectory:
    """Read a retargeted trajectory written by umr-pin or a MuJoCo-based tool.

    Args:
        path: the file.
        fmt: one of :data:`FORMATS` (or an alias of :data:`ALIASES`), or ``"auto"`` to detect it.
        mjcf: the robot's MJCF, used for the joint order when the file names no joints.
        fps: the frame rate, used only when the file does not store one.

    Returns:
        The trajectory, root quaternion x,y,z,w, joints in the file's column order with their names.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: trajectory file not found")
    name = detect_format(path) if fmt == "auto" else ALIASES.get(fmt, fmt)
    if name not in _READERS:
        raise InputError(f"unknown trajectory format {fmt!r}; expected 'auto' or one of "
                         f"{sorted(set(FORMATS) | set(ALIASES))}")
    log.debug("reading %s as %s", path, name)
    return _READERS[name](path, mjcf=mjcf, fps=fps)
