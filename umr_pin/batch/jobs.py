"""What one clip of a batch is: :class:`FrameSelection`, :class:`ClipJob`, :class:`BatchContext`, :class:`ClipOutcome`.

A batch turns every discovered source file into one :class:`ClipJob`.  A job is self-contained and
picklable (plain strings, numbers and a settings dict), so it can travel to a local worker process or a
Ray task unchanged.  What every clip shares (robot, correspondence, the per-clip function) travels once
per worker in a :class:`BatchContext`.

Hashes (hex sha256)
    * input hash: the bytes of the source file (:func:`file_sha256`);
    * settings hash (:func:`settings_hash`): canonical JSON (sorted keys, no spaces) of the solver
      settings, the frame selection, the robot description hash, the correspondence key, the per-clip
      function and :data:`BATCH_FORMAT_VERSION` / the result ``FORMAT_VERSION``.
    A result whose stored hashes equal both is up to date (:mod:`umr_pin.batch.skip`).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from umr_pin.errors import ConfigError
from umr_pin.io.result import FORMAT_VERSION as RESULT_FORMAT_VERSION
from umr_pin.pipeline import FrameSelection

#: Version of the batch bookkeeping (hash recipe, summary layout); part of every settings hash.
BATCH_FORMAT_VERSION = 1
#: Dotted path of the per-clip function a batch runs unless told otherwise.
DEFAULT_PIPELINE = "umr_pin.batch.pipeline:retarget_clip"
#: Clip statuses of the summary.
STATUS_OK, STATUS_FAILED, STATUS_SKIPPED, STATUS_PENDING = "ok", "failed", "skipped", "pending"

_CHUNK = 1 << 20


@dataclass(frozen=True)
class ClipJob:
    """One source file to retarget.

    Attributes:
        name: the clip's path relative to the motion folder, with ``/`` (summary key, sort key).
        input_path: absolute path of the source file.
        output_path: absolute path of the result ``.npz``.
        robot: registry id or description path, as given.
        frames: frame selection.
        settings: solver settings (plain JSON-able dict, e.g. from ``--config FILE.toml``).
        settings_hash: see the module docstring.
        input_hash: sha256 of the source file's bytes.
    """

    name: str
    input_path: str
    output_path: str
    robot: str
    frames: FrameSelection = field(default_factory=FrameSelection)
    settings: dict[str, Any] = field(default_factory=dict)
    settings_hash: str = ""
    input_hash: str = ""


@dataclass(frozen=True)
class BatchContext:
    """What every clip of a batch shares; sent once to each worker.

    Attributes:
        robot: registry id or URDF/MJCF path.
        robot_hash: :attr:`umr_pin.robot.RobotModel.description_hash` of that robot.
        correspondence_path: the Stage I correspondence ``.npz`` shared by all clips, or ``None``.
        correspondence_key: its cache key (``cache_key`` stored in the file, else the file's sha256).
        pipeline: ``"module:function"`` of the per-clip function, called as
            ``fn(input_path, robot, out_path, settings, frames, correspondence) -> dict``.
    """

    robot: str
    robot_hash: str = ""
    correspondence_path: str | None = None
    correspondence_key: str = ""
    pipeline: str = DEFAULT_PIPELINE


@dataclass(frozen=True)
class ClipOutcome:
    """What happened to one clip (one entry of ``batch_summary.json``).

    Attributes:
        name, input_path, output_path: as in the :class:`ClipJob`.
        status: ``ok``, ``failed``, ``skipped`` (result up to date) or ``pending`` (not finished yet).
        seconds: wall time of the clip in its worker (0 when skipped).
        frames: number of frames of the result (``None`` when unknown).
        flags: frames of the result carrying each ``frame_flags`` bit, by name
            (:func:`umr_pin.io.result.flag_counts`; ``None`` when unknown), so that a batch's clips with
            QP fallbacks can be found without opening every result.
        error: one line ``Type: message`` for a failed clip, else ``None``.
        traceback: the last lines of the traceback of an unexpected exception, else ``None``.
    """

    name: str
    input_path: str
    output_path: str
    status: str
    seconds: float = 0.0
    frames: int | None = None
    flags: dict[str, int] | None = None
    error: str | None = None
    traceback: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}  # asdict deep-copies: 10x slower


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no spaces; ConfigError for values JSON cannot hold."""
    try:
        return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"batch settings must be plain JSON values (numbers, strings, lists, tables): {exc}") from None


def settings_hash(settings: dict[str, Any], frames: FrameSelection, context: BatchContext) -> str:
    """Hex sha256 of everything besides the source bytes that changes a clip's result (module docstring)."""
    payload = {
        "batch_format_version": BATCH_FORMAT_VERSION,
        "result_format_version": RESULT_FORMAT_VERSION,
        "settings": settings,
        "frames": frames.as_dict(),
        "robot_hash": context.robot_hash,
        "correspondence_key": context.correspondence_key,
        "pipeline": context.pipeline,
    }
    return hashlib.sha256(canonical_json(payload).encode("utf-8")).hexdigest()


def correspondence_key(path: str | os.PathLike | None) -> str:
    """The cache key stored in a correspondence ``.npz`` (``cache_key``), else the file's sha256; "" for none."""
    if path is None:
        return ""
    from umr_pin.correspondence.cache import KEY_FIELD

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if KEY_FIELD in data.files:
                return str(data[KEY_FIELD].reshape(()))
    except (OSError, ValueError, EOFError):
        pass  # not an npz we can read: fall back to the bytes; loading it in the workers will report it
    return file_sha256(path)
