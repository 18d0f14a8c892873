"""Source file -> correspondence -> Stage II -> result: what ``retarget``, ``demo`` and ``batch`` run.

One function per step, so the CLI commands and the batch workers share the same path::

    motion = load_motion(path, SourceOptions(...))             # sources/
    corr = correspondence_for(robot, motion)                    # correspondence/ (cached)
    result = retarget_motion(robot, corr, motion, settings, frames)   # retarget/
    result.save(out)                                            # io/ (atomic)

Stage I template of a source.  Every Anny-driven source (the built-in demo, any BVH) shares Anny's
mesh topology, so the correspondence is learned once on the default Anny template and reused for
every clip and every fitted body shape: the human side is bound to triangles (face + barycentric
weights), which stay valid on any Anny body, and both clouds are height-normalised in Stage I.  Only
the human-to-robot scale depends on the clip's body; :func:`adapt_to_motion` recomputes it from the
clip's own template.  Other sources (SMPL-X, mesh sequences) use their own template.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from umr_pin.errors import ConfigError

log = logging.getLogger(__name__)

#: Source formats whose surface is the Anny body (one Stage I per robot for all of them).
ANNY_FORMATS = ("demo", "bvh", "anny")


@dataclass(frozen=True)
class FrameSelection:
    """Source frames ``start, start + stride, ...`` below ``end`` (``None``: to the last frame).

    The selection of ``umr-pin retarget/batch --start/--end/--stride``; indices are source frame numbers.
    """

    start: int = 0
    end: int | None = None
    stride: int = 1

    def __post_init__(self) -> None:
        if int(self.start) < 0:
            raise ConfigError(f"--start is {self.start}; expected a frame index >= 0")
        if int(self.stride) < 1:
            raise ConfigError(f"--stride is {self.stride}; expected an integer >= 1")
        if self.end is not None and int(self.end) <= int(self.start):
            raise ConfigError(f"--end is {self.end}; expected a frame index greater than --start ({self.start})")

    def indices(self, n_frames: int, source: str = "the clip") -> np.ndarray:
        """(T,) int64 selected frame ids of a clip of ``n_frames`` frames; ConfigError when none is left."""
        stop = n_frames if self.end is None else min(int(self.end), n_frames)
        ids = np.arange(int(self.start), stop, int(self.stride), dtype=np.int64)
        if ids.size == 0:
            raise ConfigError(f"{source}: the frame selection start={self.start} end={self.end} "
                              f"stride={self.stride} leaves no frame of its {n_frames}")
        return ids

    def as_dict(self) -> dict[str, int | None]:
        return {"start": int(self.start), "end": None if self.end is None else int(self.end),
                "stride": int(self.stride)}


def stage1_template(motion):
    """What Stage I learns on for ``motion``: the default Anny body for Anny-driven sources, else the motion."""
    fmt = str((motion.provenance or {}).get("format", ""))
    if fmt in ANNY_FORMATS:
        from umr_pin.sources.anny_body import AnnyBody

        return AnnyBody.load()
    return motion


def adapt_to_motion(corr, motion):
    """``corr`` with its human height and scale taken from ``motion``'s own template (same topology)."""
    from umr_pin.correspondence.canonical import body_height

    h = float(body_height(np.asarray(motion.template, dtype=float)))
    if abs(h - float(corr.human_height)) <= 1e-9 * max(h, 1.0):
        return corr
    return dataclasses.replace(corr, human_height=h, scale=float(corr.robot_height) / h)


def correspondence_for(robot, motion, settings=None, force: bool = False, progress: bool = True,
                       path: str | Path | None = None):
    """The Stage I correspondence for ``motion`` on ``robot`` (cached), adapted to the motion's body.

    Args:
        settings: :class:`~umr_pin.correspondence.train.TrainSettings` (default: the fast schedule).
        force: rebuild the cache.
        path: use this correspondence file instead (its key is checked against the robot).
    """
    from umr_pin.correspondence.build import build_correspondence
    from umr_pin.correspondence.correspondence import Correspondence

    if path is not None:
        corr = Correspondence.load(path)
        corr.check_robot(robot)
    else:
        corr = build_correspondence(robot, stage1_template(motion), settings, force=force, progress=progress)
    return adapt_to_motion(corr, motion)


def retarget_motion(robot, corr, motion, settings=None, frames: FrameSelection = FrameSelection(),
                    progress: bool = True, scene=None, fps: float | None = None, collision_set=None,
                    floor_hull=None, parallel: bool | None = None):
    """Stage II on the selected frames; ``fps`` resamples the result (slerp for the root).

    ``collision_set`` / ``floor_hull``: the robot's prebuilt collision geometry (see
    :class:`~umr_pin.retarget.retargeter.Retargeter`), for callers that retarget many clips.
    ``parallel``: the bidirectional passes side by side (:meth:`Retargeter.run
    <umr_pin.retarget.retargeter.Retargeter.run>`; ``None``: when it helps).

    Returns:
        the :class:`~umr_pin.io.result.RetargetResult` (fps = source fps / stride, or ``fps``).
    """
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.settings import RetargetSettings

    settings = settings or RetargetSettings()
    ids = frames.indices(motion.n_frames, str(motion.provenance.get("path", "the clip")))
    retargeter = Retargeter(robot, corr, settings, scene=scene, collision_set=collision_set,
                            floor_hull=floor_hull)
    result = retargeter.run(motion, ids, progress=progress, parallel=parallel)   # fps = source fps / stride
    if fps is not None:
        result = resample_result(result, fps)
    return result


def resample_result(result, fps: float):
    """``result`` resampled to ``fps`` (lerp joints and root position, slerp root quaternion)."""
    from umr_pin.io.resample import resample_qpos

    if fps <= 0 or not np.isfinite(fps):
        raise ConfigError(f"--fps is {fps}; expected a positive frame rate")
    if abs(fps - result.fps) < 1e-9:
        return result
    q = resample_qpos(np.asarray(result.qpos), result.fps, fps)
    t_src = np.arange(len(result.qpos)) / result.fps
    nearest = np.clip(np.rint(np.arange(len(q)) / fps * result.fps).astype(np.int64), 0, len(t_src) - 1)
    return dataclasses.replace(result, qpos=q, fps=float(fps), frame_ids=np.asarray(result.frame_ids)[nearest],
                               frame_cost=np.asarray(result.frame_cost)[nearest],
                               frame_flags=np.asarray(result.frame_flags)[nearest], extras={})
