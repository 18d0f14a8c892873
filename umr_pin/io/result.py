"""``RetargetResult``: the self-describing output file of a retarget (``.npz``, no pickles).

Keys (see the "result file" table of the architecture document; add keys freely, rename none without
bumping :data:`FORMAT_VERSION`):

==================== ================= ===========================================================
key                  shape / type      meaning
==================== ================= ===========================================================
format               str               ``"umr-pin/result"``
format_version       int               1
qpos                 (T, nq) float64   Pinocchio layout: root xyz (m), root quaternion x,y,z,w, joints
joint_names          (nq - 7,) str     joints of ``qpos[:, 7:]`` in model order
root_quat_order      str               ``"xyzw"``
fps                  float             frames per second of ``qpos``
frame_ids            (T,) int64        source frame index of each row
robot_id             str               registry id, or the description's file name
robot_description    str               path of the URDF/MJCF as given
robot_hash           str               hash of the description and its meshes
source_path          str               where the motion came from
source_format        str               the source adapter (``bvh``, ``smplx``, ...)
source_hash          str               hash of the source file
correspondence_hash  str               the Stage I cache key used
scale                float             human-to-robot scale
settings_json        str               every solver setting, as JSON
frame_cost           (T,) float64      final objective per frame
frame_flags          (T,) int64        bit flags, see :data:`FLAG_FALLBACK` and friends
extras/<name>        any array         free extra arrays (``extras`` dict)
==================== ================= ===========================================================

Strings are stored as 0-d numpy unicode arrays and string lists as ``<U`` arrays, so the file loads
with ``allow_pickle=False``.  Every joint is assumed to own one configuration entry (revolute or
prismatic), so ``len(joint_names) == nq - 7``.
"""

from __future__ import annotations

import json
import logging
import os
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from umr_pin.conventions import QUAT_ORDER, ROOT_NQ
from umr_pin.errors import InputError
from umr_pin.io.atomic import save_npz

log = logging.getLogger(__name__)

FORMAT = "umr-pin/result"
FORMAT_VERSION = 1
#: Prefix of the keys of :attr:`RetargetResult.extras` inside the npz.
EXTRAS_PREFIX = "extras/"

#: ``frame_flags`` bits (set by :mod:`umr_pin.retarget.qp` and the retargeter; defined here, with the
#: file format they are part of).  1: a step QP failed and a fallback was taken (slack on the
#: relaxable rows, a smaller trust region, or no step), or the source frame was invalid and the
#: previous pose was held; 2: the trust region limited a step (a long step, not a failure);
#: 4: the optional rows (no-slip and slip bounds) or the relaxable rows were softened.
FLAG_FALLBACK = 1
FLAG_TRUST_REGION = 2
FLAG_RELAXED = 4
#: (bit, key, words) of every bit: the key names its count in :func:`flag_counts` (and in a batch
#: summary), the words say it in messages.
FLAGS = ((FLAG_FALLBACK, "fallback", "QP fallback or held frame"),
         (FLAG_TRUST_REGION, "trust_region", "trust region limited a step"),
         (FLAG_RELAXED, "relaxed", "rows relaxed"))


def flag_counts(frame_flags: np.ndarray) -> dict[str, int]:
    """Frames carrying each ``frame_flags`` bit, by the keys of :data:`FLAGS` (a frame may carry several)."""
    flags = np.asarray(frame_flags, dtype=np.int64)
    return {key: int(np.count_nonzero(flags & bit)) for bit, key, _ in FLAGS}


def flags_line(frame_flags: np.ndarray) -> str:
    """One line on the flagged frames, e.g. ``"76 frames flagged (trust region limited a step 76)"``."""
    flagged = int(np.count_nonzero(np.asarray(frame_flags)))
    if not flagged:
        return "no frame flagged"
    counts = flag_counts(frame_flags)
    parts = ", ".join(f"{words} {counts[key]}" for _, key, words in FLAGS if counts[key])
    return f"{flagged} frame{'s' if flagged != 1 else ''} flagged ({parts})"

_STR_KEYS = ("format", "root_quat_order", "robot_id", "robot_description", "robot_hash", "source_path",
             "source_format", "source_hash", "correspondence_hash", "settings_json")
_REQUIRED_KEYS = ("format", "format_version", "qpos", "joint_names", "root_quat_order", "fps", "frame_ids",
                  "robot_id", "robot_description", "robot_hash", "source_path", "source_format", "source_hash",
                  "correspondence_hash", "scale", "settings_json", "frame_cost", "frame_flags")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class RetargetResult:
    """A retargeted trajectory and everything needed to know where it came from.

    Attributes:
        qpos: (T, nq) float64 Pinocchio configurations: ``[x, y, z, qx, qy, qz, qw, joints...]``,
            metres and radians, world frame z up.
        joint_names: (nq - 7,) names of the joints of ``qpos[:, 7:]``, model order.
        fps: frames per second.
        robot_id: registry id, or the description file's name.
        frame_ids: (T,) int source frame index of each row (default ``0 .. T-1``).
        frame_cost: (T,) float final objective per frame (default zeros).
        frame_flags: (T,) int bit flags per frame (default zeros).
        extras: further named arrays saved under ``extras/<name>``.
        The other attributes are the provenance strings and numbers of the module table.
    """

    qpos: np.ndarray
    joint_names: tuple[str, ...]
    fps: float
    robot_id: str
    frame_ids: np.ndarray | None = None
    robot_description: str = ""
    robot_hash: str = ""
    source_path: str = ""
    source_format: str = ""
    source_hash: str = ""
    correspondence_hash: str = ""
    scale: float = 1.0
    settings_json: str = "{}"
    frame_cost: np.ndarray | None = None
    frame_flags: np.ndarray | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    format: str = FORMAT
    format_version: int = FORMAT_VERSION
    root_quat_order: str = QUAT_ORDER

    def __post_init__(self) -> None:
        self._validate("RetargetResult")

    # ----------------------------------------------------------------------------------- validation
    def _validate(self, where: str) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        if self.format != FORMAT:
            raise InputError(f"{where}: key 'format' is {self.format!r}; expected {FORMAT!r}")
        if int(self.format_version) > FORMAT_VERSION:
            raise InputError(f"{where}: key 'format_version' is {self.format_version}, newer than the "
                             f"supported {FORMAT_VERSION}; upgrade umr-pin to read it")
        if int(self.format_version) < 1:
            raise InputError(f"{where}: key 'format_version' is {self.format_version}; expected >= 1")
        set_("format_version", int(self.format_version))
        if self.root_quat_order != QUAT_ORDER:
            raise InputError(f"{where}: key 'root_quat_order' is {self.root_quat_order!r}; expected {QUAT_ORDER!r}")
        q = np.asarray(self.qpos, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] < ROOT_NQ or q.shape[0] == 0:
            raise InputError(f"{where}: key 'qpos' has shape {q.shape}; expected (T >= 1, nq >= {ROOT_NQ})")
        if not np.isfinite(q).all():
            raise InputError(f"{where}: key 'qpos' holds NaN or infinite values")
        T, nq = q.shape
        names = tuple(str(n) for n in np.asarray(self.joint_names, dtype=str).reshape(-1))
        if len(names) != nq - ROOT_NQ:
            raise InputError(f"{where}: key 'joint_names' has {len(names)} names; expected nq - 7 = {nq - ROOT_NQ}")
        if len(set(names)) != len(names):
            raise InputError(f"{where}: key 'joint_names' holds duplicate names; expected unique joint names")
        fps = float(self.fps)
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"{where}: key 'fps' is {self.fps}; expected a positive number")
        ids = np.arange(T, dtype=np.int64) if self.frame_ids is None else np.asarray(self.frame_ids)
        cost = np.zeros(T) if self.frame_cost is None else np.asarray(self.frame_cost, dtype=np.float64)
        flags = np.zeros(T, dtype=np.int64) if self.frame_flags is None else np.asarray(self.frame_flags)
        for key, arr in (("frame_ids", ids), ("frame_cost", cost), ("frame_flags", flags)):
            if arr.shape != (T,):
                raise InputError(f"{where}: key '{key}' has shape {arr.shape}; expected ({T},) like qpos")
        for key, arr in (("frame_ids", ids), ("frame_flags", flags)):
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                if not np.array_equal(arr, np.round(arr)):
                    raise InputError(f"{where}: key '{key}' holds non-integer values; expected integers")
        set_("qpos", _readonly(q))
        set_("joint_names", names)
        set_("fps", fps)
        set_("frame_ids", _readonly(ids.astype(np.int64)))
        set_("frame_cost", _readonly(cost))
        set_("frame_flags", _readonly(flags.astype(np.int64)))
        set_("scale", float(self.scale))
        for key in _STR_KEYS:
            value = getattr(self, key)
            if not isinstance(value, str):
                raise InputError(f"{where}: key '{key}' is a {type(value).__name__}; expected a string")
        try:
            json.loads(self.settings_json)
        except json.JSONDecodeError:
            raise InputError(f"{where}: key 'settings_json' is not valid JSON") from None
        extras = {}
        for k, v in dict(self.extras).items():
            arr = np.asarray(v)
            if arr.dtype == object:
                raise InputError(f"{where}: extra '{k}' is an object array; expected a numeric or string array")
            extras[str(k)] = _readonly(arr)
        set_("extras", extras)

    # ----------------------------------------------------------------------------------- accessors
    @property
    def n_frames(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def root_pos(self) -> np.ndarray:
        """(T, 3) root positions, metres, world frame."""
        return self.qpos[:, 0:3]

    @property
    def root_quat_xyzw(self) -> np.ndarray:
        """(T, 4) root orientations, quaternion x,y,z,w."""
        return self.qpos[:, 3:7]

    @property
    def joints(self) -> np.ndarray:
        """(T, nq - 7) joint positions (radians or metres) in :attr:`joint_names` order."""
        return self.qpos[:, ROOT_NQ:]

    @property
    def settings(self) -> dict:
        """The solver settings decoded from :attr:`settings_json`."""
        return json.loads(self.settings_json)

    # ----------------------------------------------------------------------------------- file i/o
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Every key of the file as numpy arrays (strings as unicode arrays, no object arrays)."""
        out: dict[str, np.ndarray] = {k: np.array(getattr(self, k), dtype=np.str_) for k in _STR_KEYS}
        out.update(
            format_version=np.array(self.format_version, dtype=np.int64),
            qpos=self.qpos,
            joint_names=np.array(self.joint_names, dtype=np.str_).reshape(-1),
            fps=np.array(self.fps, dtype=np.float64),
            frame_ids=self.frame_ids,
            scale=np.array(self.scale, dtype=np.float64),
            frame_cost=self.frame_cost,
            frame_flags=self.frame_flags,
        )
        for k, v in self.extras.items():
            out[EXTRAS_PREFIX + k] = v
        return out

    def save(self, path: str | os.PathLike, compressed: bool = True) -> Path:
        """Write the result to ``path`` (``.npz``) atomically; returns the path."""
        path = Path(path)
        save_npz(path, compressed=compressed, **self.to_arrays())
        log.debug("wrote result %s (%d frames, nq %d)", path, self.n_frames, self.qpos.shape[1])
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "RetargetResult":
        """Read and validate a result file.

        Raises:
            InputError: the file is not an npz, a key is missing, ``format`` is not ``"umr-pin/result"``,
                ``format_version`` is newer than this code, or shapes disagree; the message names the key.
        """
        path = Path(path)
        arrays = _load_npz(path)
        if "format" in arrays and _scalar_str(arrays["format"]) != FORMAT:
            raise InputError(f"{path}: key 'format' is {_scalar_str(arrays['format'])!r}; expected {FORMAT!r}")
        for key in _REQUIRED_KEYS:
            if key not in arrays:
                raise InputError(f"{path}: key '{key}' is missing; expected a umr-pin result file")
        version = arrays["format_version"]
        if version.shape != () or not np.issubdtype(version.dtype, np.integer):
            raise InputError(f"{path}: key 'format_version' must be an integer scalar, got {version!r}")
        if int(version) > FORMAT_VERSION:
            raise InputError(f"{path}: key 'format_version' is {int(version)}, newer than the supported "
                             f"{FORMAT_VERSION}; upgrade umr-pin to read it")
        kwargs: dict[str, Any] = {}
        for key in _STR_KEYS:
            kwargs[key] = _scalar_str(arrays[key], path, key)
        for key in ("fps", "scale"):
            if arrays[key].size != 1:
                raise InputError(f"{path}: key '{key}' has shape {arrays[key].shape}; expected a scalar")
            kwargs[key] = float(arrays[key].reshape(()))
        names = arrays["joint_names"]
        if names.ndim != 1 or names.dtype.kind != "U":
            raise InputError(f"{path}: key 'joint_names' must be a 1-D string array, got {names.dtype} {names.shape}")
        kwargs.update(format_version=int(version), qpos=arrays["qpos"], joint_names=tuple(names.tolist()),
                      frame_ids=arrays["frame_ids"], frame_cost=arrays["frame_cost"],
                      frame_flags=arrays["frame_flags"])
        extras = {}
        for key, arr in arrays.items():
            if key.startswith(EXTRAS_PREFIX):
                extras[key[len(EXTRAS_PREFIX):]] = arr
            elif key not in _REQUIRED_KEYS:
                log.debug("%s: keeping unknown key %r as an extra", path, key)
                extras[key] = arr
        kwargs["extras"] = extras
        result = cls.__new__(cls)
        for f in fields(cls):
            object.__setattr__(result, f.name, kwargs.get(f.name, f.default))
        result._validate(str(path))
        return result


def _scalar_str(arr: np.ndarray, path: Path | None = None, key: str = "") -> str:
    if arr.dtype.kind != "U" or arr.size != 1:
        where = f"{path}: key '{key}'" if path is not None else "a string key"
        raise InputError(f"{where} has dtype {arr.dtype} and shape {arr.shape}; expected one string")
    return str(arr.reshape(()))


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an npz, loaded without pickles; InputError when the file is not a readable npz."""
    if not path.is_file():
        raise InputError(f"{path}: result file not found")
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not an .npz (zip) file; expected a umr-pin result file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npz file ({exc})") from None
    except ValueError as exc:  # object arrays need pickles, which a result file never holds
        raise InputError(f"{path}: holds pickled (object) arrays; a umr-pin result file has none ({exc})") from None
