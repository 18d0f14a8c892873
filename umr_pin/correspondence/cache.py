"""The Stage I cache: a key over everything that changes the answer, stored inside the file.

The reference reuses a correspondence when the file's names match, ignoring robot meshes, T-pose,
N, seeds and training settings (UMR section 6 item 1). Here the key is::

    sha256( FORMAT_VERSION, sorted (name, canonical bytes of value) for every input )

Values are hashed by content: numpy arrays by dtype, shape and bytes (C order); dataclasses as
their field dicts; mappings by sorted key; sequences element-wise; floats by ``repr`` (exact);
strings as UTF-8. A different type gives a different key (``1`` and ``1.0`` differ).

``save_correspondence`` writes an ``.npz`` atomically with the key inside (``cache_key``);
``load_correspondence`` returns ``None`` for a missing or stale file (or raises when ``strict``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from umr_pin.errors import InputError
from umr_pin.io.atomic import save_npz

log = logging.getLogger(__name__)

#: Bump when the meaning or layout of a stored correspondence changes (2: the one Correspondence of
#: :mod:`.correspondence`, joint-frame robot side, quality report).
FORMAT_VERSION = 2
#: Name of the key entry inside the npz.
KEY_FIELD = "cache_key"
FORMAT_FIELD = "format_version"


def _feed(h: hashlib._Hash, value: Any) -> None:
    """Add a type tag and the canonical bytes of ``value`` to the hash."""
    if value is None:
        h.update(b"N")
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"B1" if value else b"B0")
    elif isinstance(value, (int, np.integer)):
        h.update(b"I" + str(int(value)).encode() + b";")
    elif isinstance(value, (float, np.floating)):
        h.update(b"F" + repr(float(value)).encode() + b";")
    elif isinstance(value, str):
        data = value.encode("utf-8")
        h.update(b"S" + str(len(data)).encode() + b":" + data)
    elif isinstance(value, (bytes, bytearray, memoryview)):
        data = bytes(value)
        h.update(b"Y" + str(len(data)).encode() + b":" + data)
    elif isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        if arr.dtype == object:
            _feed(h, arr.tolist())
            return
        h.update(b"A" + arr.dtype.str.encode() + str(arr.shape).encode() + b":")
        h.update(arr.tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(b"D" + type(value).__name__.encode())
        _feed(h, {f.name: getattr(value, f.name) for f in dataclasses.fields(value)})
    elif isinstance(value, Mapping):
        h.update(b"M" + str(len(value)).encode() + b"{")
        for k in sorted(value, key=str):
            _feed(h, str(k))
            _feed(h, value[k])
        h.update(b"}")
    elif isinstance(value, (list, tuple)):
        h.update(b"L" + str(len(value)).encode() + b"[")
        for item in value:
            _feed(h, item)
        h.update(b"]")
    elif isinstance(value, os.PathLike):
        raise InputError(f"cache_key: pass the content hash of {os.fspath(value)!r}, not its path")
    else:
        raise InputError(f"cache_key: cannot hash a value of type {type(value).__name__}; "
                         "expected arrays, numbers, strings, dataclasses, mappings or sequences")


def cache_key(**inputs: Any) -> str:
    """Hex sha256 over :data:`FORMAT_VERSION` and every named input (see module for the encoding).

    Typical inputs: ``template_vertices``, ``template_faces``, ``robot_hash`` (description and mesh
    bytes, hashed by the caller), ``tpose`` (joint values), ``num_points``, sampling settings and seeds,
    ``train_settings`` (:class:`~umr_pin.correspondence.train.TrainSettings`), network version.
    """
    h = hashlib.sha256()
    _feed(h, "umr-pin/correspondence")
    _feed(h, FORMAT_VERSION)
    _feed(h, dict(inputs))
    return h.hexdigest()


def save_correspondence(path: str | os.PathLike, data: Mapping[str, np.ndarray], key: str) -> None:
    """Write ``data`` (name -> array) and ``key`` to ``path`` (.npz) atomically."""
    reserved = {KEY_FIELD, FORMAT_FIELD} & set(data)
    if reserved:
        raise InputError(f"correspondence data may not use the reserved names {sorted(reserved)}")
    save_npz(path, **{k: np.asarray(v) for k, v in data.items()},
             **{KEY_FIELD: np.asarray(key), FORMAT_FIELD: np.asarray(FORMAT_VERSION)})


def load_correspondence(path: str | os.PathLike, expected_key: str,
                        strict: bool = False) -> dict[str, np.ndarray] | None:
    """The arrays stored at ``path`` if its key equals ``expected_key``; else ``None``.

    A missing file returns ``None``. A file that is unreadable, has no key or has another key is stale:
    ``None`` (logged) or, with ``strict``, :class:`~umr_pin.errors.InputError`.
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError) as exc:
        reason = f"cannot be read ({exc})"
    else:
        stored = str(data.pop(KEY_FIELD)) if KEY_FIELD in data else None
        data.pop(FORMAT_FIELD, None)
        if stored == expected_key:
            return data
        reason = "has no cache key" if stored is None else f"was built from other inputs (key {stored[:12]}...)"
    message = f"correspondence cache {path} {reason}; expected key {expected_key[:12]}..."
    if strict:
        raise InputError(message + ", delete it or rebuild")
    log.info("%s; rebuilding", message)
    return None
