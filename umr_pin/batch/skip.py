"""Skip-by-hash: is a clip's existing result up to date, and stamping a result with the batch hashes.

A batch stores two extras in every result it writes (:class:`umr_pin.io.result.RetargetResult`
``extras``, saved as ``extras/<name>``): :data:`INPUT_HASH_EXTRA` (sha256 of the source bytes) and
:data:`SETTINGS_HASH_EXTRA` (see :func:`umr_pin.batch.jobs.settings_hash`).  A clip is skipped when its
output exists and both stored values equal the job's; any other file (older settings, another source,
unreadable) is recomputed and replaced.

Only those two small members of the npz and its ``frame_ids`` and ``frame_flags`` are read, so
checking thousands of results is cheap.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from umr_pin.batch.jobs import ClipJob
from umr_pin.io.result import EXTRAS_PREFIX, RetargetResult, flag_counts

log = logging.getLogger(__name__)

INPUT_HASH_EXTRA = "batch_input_hash"
SETTINGS_HASH_EXTRA = "batch_settings_hash"


class Stored(NamedTuple):
    """What a batch reads of an existing result: its two hashes, frame count and flag counts
    (:func:`umr_pin.io.result.flag_counts`)."""

    input_hash: str
    settings_hash: str
    frames: int
    flags: dict[str, int]


def stored_hashes(path: str | os.PathLike) -> Stored | None:
    """The :class:`Stored` fields of a result file; ``None`` when absent or unreadable."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = [EXTRAS_PREFIX + INPUT_HASH_EXTRA, EXTRAS_PREFIX + SETTINGS_HASH_EXTRA]
            if not all(k in data.files for k in keys) or "frame_ids" not in data.files:
                return None
            T = int(data["frame_ids"].shape[0])
            flags = data["frame_flags"] if "frame_flags" in data.files else np.zeros(T, dtype=np.int64)
            return Stored(str(data[keys[0]].reshape(())), str(data[keys[1]].reshape(())), T, flag_counts(flags))
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        log.info("%s: unreadable result (%s); the clip will be recomputed", path, exc)
        return None


def up_to_date(job: ClipJob) -> Stored | None:
    """What :func:`stored_hashes` reads of ``job``'s existing result when it carries the job's input and
    settings hashes, else ``None``."""
    stored = stored_hashes(job.output_path)
    if stored is None:
        return None
    input_hash, settings_hash = stored.input_hash, stored.settings_hash
    if input_hash != job.input_hash or settings_hash != job.settings_hash:
        log.debug("%s: result is stale (input %s, settings %s)", job.output_path,
                  "same" if input_hash == job.input_hash else "changed",
                  "same" if settings_hash == job.settings_hash else "changed")
        return None
    return stored


def stamp_and_publish(staging: str | os.PathLike, job: ClipJob) -> RetargetResult:
    """Add the job's hashes to the result written at ``staging`` and move it onto ``job.output_path`` atomically.

    The staging file is removed afterwards.  Raises :class:`umr_pin.errors.InputError` when the staging
    file is not a valid result.
    """
    result = RetargetResult.load(staging)
    extras = dict(result.extras)
    extras[INPUT_HASH_EXTRA] = np.array(job.input_hash, dtype=np.str_)
    extras[SETTINGS_HASH_EXTRA] = np.array(job.settings_hash, dtype=np.str_)
    result = dataclasses.replace(result, extras=extras)
    result.save(job.output_path)
    Path(staging).unlink(missing_ok=True)
    return result
