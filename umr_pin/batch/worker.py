"""The worker side of a batch: :func:`run_clip` runs one :class:`ClipJob` and never raises for a bad clip.

Per clip: call the per-clip function (:mod:`umr_pin.batch.pipeline`) with a *staging* output path
(``.<output name>.staging.npz`` next to the output), then stamp the result with the batch hashes and
move it onto the output path atomically (:func:`umr_pin.batch.skip.stamp_and_publish`).  The output
path therefore holds either nothing, an older result, or the whole new stamped result.

Per worker process: :func:`init_worker` (the ``ProcessPoolExecutor`` initializer) loads the shared
correspondence once and asks Linux to kill the worker when the batch process dies (so a SIGKILLed
batch leaves no worker writing behind it).
"""

from __future__ import annotations

import ctypes
import importlib
import logging
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from umr_pin.batch.jobs import (
    STATUS_FAILED,
    STATUS_OK,
    BatchContext,
    ClipJob,
    ClipOutcome,
)
from umr_pin.batch.skip import stamp_and_publish
from umr_pin.errors import ConfigError, InputError, UmrError
from umr_pin.io.result import flag_counts

log = logging.getLogger(__name__)

#: Suffix of the staging file a clip is written to before it is stamped and published.
STAGING_SUFFIX = ".staging.npz"
#: Lines of traceback kept in the summary for an unexpected exception.
TRACEBACK_LINES = 12
_PR_SET_PDEATHSIG = 1

# Per-process state of a worker: the correspondence loaded once by init_worker, keyed by its path.  A module
# variable is the standard way to hand initializer results to the tasks of a ProcessPoolExecutor.
_loaded: dict[str, Any] = {}


def staging_path(output_path: str | os.PathLike) -> Path:
    """``.<name>.staging.npz`` next to ``output_path``."""
    p = Path(output_path)
    return p.with_name(f".{p.name}{STAGING_SUFFIX}")


def resolve_pipeline(spec: str) -> Callable[..., dict]:
    """The function named by ``"module:function"``; ConfigError when it cannot be imported."""
    module, sep, name = spec.partition(":")
    if not sep or not module or not name:
        raise ConfigError(f"--pipeline {spec!r}: expected 'module:function'")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"--pipeline {spec!r}: cannot import it ({exc})") from None
    if not callable(fn):
        raise ConfigError(f"--pipeline {spec!r}: is not a function")
    return fn


def load_correspondence(path: str | os.PathLike | None):
    """The shared correspondence of ``path``; ``None`` when no file is given.

    A Stage I file written by :meth:`~umr_pin.correspondence.correspondence.Correspondence.save` is
    returned as that :class:`Correspondence` (what :func:`umr_pin.batch.pipeline.retarget_clip` takes);
    any other ``.npz`` as its arrays (name -> array, no pickles) for a custom ``--pipeline``.
    """
    if path is None:
        return None
    from umr_pin.correspondence.correspondence import QUALITY_FIELD, Correspondence

    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(f"--correspondence {path}: not a readable .npz file ({exc})") from None
    if QUALITY_FIELD in arrays:
        return Correspondence.load(path)
    return arrays


def _die_with_parent(parent_pid: int | None) -> None:
    """Linux: SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG); no-op elsewhere."""
    if parent_pid is None or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - exotic libc
        return
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def init_worker(context: BatchContext, parent_pid: int | None = None) -> None:
    """ProcessPoolExecutor initializer: parent-death signal, then one correspondence load per worker."""
    _die_with_parent(parent_pid)
    _shared_correspondence(context)


def _shared_correspondence(context: BatchContext) -> Any:
    key = str(context.correspondence_path)
    if key not in _loaded:
        _loaded[key] = load_correspondence(context.correspondence_path)
    return _loaded[key]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_clip(job: ClipJob, context: BatchContext, correspondence: Any = None) -> ClipOutcome:
    """Run ``job`` with the context's per-clip function and publish its result; a failure becomes the outcome.

    ``correspondence``: the shared arrays when the caller already has them (a Ray task gets them from the
    object store); default: the ones :func:`init_worker` loaded in this process.
    """
    t0 = time.perf_counter()
    staging = staging_path(job.output_path)
    try:
        fn = resolve_pipeline(context.pipeline)
        if correspondence is None:
            correspondence = _shared_correspondence(context)
        Path(job.output_path).parent.mkdir(parents=True, exist_ok=True)
        staging.unlink(missing_ok=True)  # only what this call writes may be published
        info = fn(Path(job.input_path), job.robot, staging, dict(job.settings), job.frames, correspondence)
        if not staging.is_file():
            raise RuntimeError(f"the per-clip function {context.pipeline} returned without writing {staging}")
        result = stamp_and_publish(staging, job)
        if isinstance(info, dict) and "frames" in info and int(info["frames"]) != result.n_frames:
            log.warning("%s: the per-clip function reported %s frames, the result holds %d", job.name,
                        info["frames"], result.n_frames)
        return ClipOutcome(job.name, job.input_path, job.output_path, STATUS_OK,
                           seconds=round(time.perf_counter() - t0, 4), frames=result.n_frames,
                           flags=flag_counts(result.frame_flags))
    except Exception as exc:  # one bad clip must never stop the batch: record it and go on
        staging.unlink(missing_ok=True)
        tb = None
        if not isinstance(exc, UmrError):
            tb = "".join(traceback.format_exception(exc)[-TRACEBACK_LINES:]).rstrip()
        log.debug("%s failed", job.name, exc_info=True)
        return ClipOutcome(job.name, job.input_path, job.output_path, STATUS_FAILED,
                           seconds=round(time.perf_counter() - t0, 4), error=_one_line(exc), traceback=tb)
