"""The one call a batch makes per clip: :func:`retarget_clip` (the real pipeline of :mod:`umr_pin.pipeline`).

Every per-clip function a batch can run (this one, or a user's ``module:function`` given to
``umr-pin batch --pipeline``) has the signature::

    fn(input_path: Path, robot: str, out_path: Path, settings: dict, frames: FrameSelection,
       correspondence: Correspondence | Mapping[str, np.ndarray] | None) -> dict

It writes a :class:`umr_pin.io.result.RetargetResult` to ``out_path`` (the batch moves it to its final
place and stamps the hashes) and returns at least ``{"frames": T}``; further keys are kept for the log.
It raises for a clip that cannot be done; the batch records the error and goes on with the others.

``settings`` is the ``--config`` TOML (the tables of :class:`~umr_pin.retarget.settings.RetargetSettings`,
``--mode`` written into its ``mode`` key) plus two tables the batch command adds, so that they also
enter the settings hash:

* ``source``: :class:`~umr_pin.sources.load.SourceOptions` fields (``format``, ``smplx_model``, ``unit``,
  ``up``);
* ``output``: ``{"fps": F}`` to resample every result (``--fps``).

:func:`split_settings` takes them apart (and is what the batch calls once, before any clip runs, so an
unknown key is a ConfigError up front).

Correspondence per clip: the shared one (built once by the runner, or ``--correspondence``) when the
clip is Anny-driven (BVH, demo: same mesh topology, :func:`umr_pin.pipeline.stage1_template`) or was
built on the clip's own template; otherwise the clip's own one from the Stage I cache
(:func:`umr_pin.pipeline.correspondence_for`).  Either way :func:`umr_pin.pipeline.adapt_to_motion`
takes the human height and scale from the clip's body.

Per worker process, :data:`ROBOTS` keeps the robot model and its collision geometry across clips
(loading G1 and building its convex hulls took 4-5 s of every clip); a worker runs one clip at a time,
so the cached objects are never used by two clips at once.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from collections import OrderedDict

from umr_pin.batch.jobs import FrameSelection
from umr_pin.errors import ConfigError, InputError

log = logging.getLogger(__name__)

#: Tables of the batch settings dict that are not solver settings.
SOURCE_KEY = "source"
OUTPUT_KEY = "output"


def batch_settings(config: Mapping[str, Any], *, config_name: str = "--config", mode: str | None = None,
                   source: Mapping[str, Any] | None = None, fps: float | None = None,
                   check: bool = True) -> dict[str, Any]:
    """The settings dict of a batch: ``config`` (checked against RetargetSettings) + ``mode``/``source``/``fps``.

    Only options that are given are written, so a batch without them hashes like before.  ``check=False``
    (a custom ``--pipeline``, whose settings are its own) merges without checking.

    Raises:
        ConfigError: ``config`` has an unknown key or wrong type (named after ``config_name``), a bad
            mode, source option or fps.
    """
    from umr_pin.retarget.settings import RetargetSettings

    settings = dict(config)
    if check:
        for key in (SOURCE_KEY, OUTPUT_KEY):
            if key in settings:
                raise ConfigError(f"{config_name}: unknown key {key!r}; source and output options are "
                                  "command-line flags (--smplx-model/--unit/--up, --fps)")
        RetargetSettings.from_dict(settings, config_name)
    if mode is not None:
        settings["mode"] = mode
    src = {k: v for k, v in dict(source or {}).items() if v is not None and not (k == "format" and v == "auto")}
    if src:
        settings[SOURCE_KEY] = src
    if fps is not None:
        settings[OUTPUT_KEY] = {"fps": float(fps)}
    if check:
        split_settings(settings)
    return settings


def split_settings(settings: Mapping[str, Any], source: str = "batch settings"):
    """``(RetargetSettings, SourceOptions, fps or None)`` of a batch settings dict (module docstring).

    Raises:
        ConfigError: unknown or mistyped keys (solver, ``source`` or ``output`` table), fps <= 0.
    """
    from umr_pin.retarget.settings import RetargetSettings
    from umr_pin.sources.load import SourceOptions

    data = dict(settings)
    src = dict(data.pop(SOURCE_KEY, {}) or {})
    out = dict(data.pop(OUTPUT_KEY, {}) or {})
    solve = RetargetSettings.from_dict(data, source)
    allowed = ("format", "smplx_model", "unit", "up", "gender", "fps")
    unknown = sorted(set(src) - set(allowed))
    if unknown:
        raise ConfigError(f"{source}: unknown source option(s) {unknown}; expected some of {list(allowed)}")
    try:
        options = SourceOptions(**src)
    except InputError as exc:
        raise ConfigError(str(exc)) from None
    if set(out) - {"fps"}:
        raise ConfigError(f"{source}: unknown output option(s) {sorted(set(out) - {'fps'})}; expected 'fps'")
    fps = out.get("fps")
    if fps is not None:
        fps = float(fps)
        if not fps > 0 or fps == float("inf"):
            raise ConfigError(f"--fps is {fps}; expected a positive frame rate")
    return solve, options, fps


def _uses_shared(corr, motion) -> bool:
    """Whether the shared correspondence applies to ``motion`` (Anny-driven, or built on its template)."""
    from umr_pin.correspondence.build import template_arrays, template_hash
    from umr_pin.pipeline import ANNY_FORMATS

    if str((motion.provenance or {}).get("format", "")) in ANNY_FORMATS:
        return True
    return str(corr.template_hash) == template_hash(*template_arrays(motion))


class RobotCache:
    """The last ``size`` robots of a process with their collision geometry, keyed by id or path.

    ``get(spec)`` -> ``(RobotModel, CollisionSet, floor hull corners)``; the geometry does not depend on
    the clip, the correspondence or the solver settings.
    """

    def __init__(self, size: int = 2):
        self.size = int(size)
        self._items: OrderedDict[str, tuple] = OrderedDict()

    def get(self, spec: str) -> tuple:
        from umr_pin.retarget.retargeter import link_hull_corners
        from umr_pin.robot.collision import CollisionSet
        from umr_pin.robot.model import RobotModel

        key = str(spec)
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        robot = RobotModel.load(spec)
        item = (robot, CollisionSet(robot), link_hull_corners(robot))
        self._items[key] = item
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return item

    def __len__(self) -> int:
        return len(self._items)


#: The robots of this worker process (see the module docstring).
ROBOTS = RobotCache()


def retarget_clip(input_path: str | Path, robot: str, out_path: str | Path, settings: dict[str, Any],
                  frames: FrameSelection, correspondence) -> dict[str, Any]:
    """Retarget one source file onto ``robot`` and write the result to ``out_path`` (module docstring).

    Args:
        input_path: the source file (anything :func:`umr_pin.sources.load.load_motion` opens).
        robot: registry id or URDF/MJCF path.
        out_path: where to write the :class:`~umr_pin.io.result.RetargetResult` (``.npz``).
        settings: the batch settings dict (:func:`batch_settings`).
        frames: source frames to retarget.
        correspondence: the shared :class:`~umr_pin.correspondence.correspondence.Correspondence`, or
            ``None`` (then the clip's own, from the Stage I cache).

    Returns:
        ``{"frames": T, "source_format": ...}``.

    Raises:
        InputError: the source cannot be read, the correspondence does not fit the robot;
        ConfigError: bad settings, the frame selection leaves no frame.
    """
    from umr_pin.correspondence.correspondence import Correspondence
    from umr_pin.pipeline import adapt_to_motion, correspondence_for, retarget_motion
    from umr_pin.sources.load import load_motion

    solve, options, fps = split_settings(settings)
    motion = load_motion(input_path, options)
    selection = frames
    selection.indices(motion.n_frames, str(input_path))  # an empty selection fails before any solver work
    if correspondence is not None and not isinstance(correspondence, Correspondence):
        raise InputError("--correspondence: the file is not a Stage I correspondence written by "
                         "`umr-pin correspondence` (it lacks the Correspondence fields)")
    model, collision_set, floor_hull = ROBOTS.get(robot)
    if correspondence is not None and _uses_shared(correspondence, motion):
        correspondence.check_robot(model)
        corr = adapt_to_motion(correspondence, motion)
    else:
        corr = correspondence_for(model, motion, progress=False)
    # parallel=False: the batch's worker processes fill the cores (a forked backward pass per
    # worker would double the processes and the memory, not the throughput)
    result = retarget_motion(model, corr, motion, solve, selection, progress=False, fps=fps,
                             collision_set=collision_set, floor_hull=floor_hull, parallel=False)
    result.save(out_path)
    fmt = str((motion.provenance or {}).get("format", ""))
    log.debug("%s: %s source, %d frames written to %s", input_path, fmt, len(result.qpos), out_path)
    return {"frames": len(result.qpos), "source_format": fmt}
