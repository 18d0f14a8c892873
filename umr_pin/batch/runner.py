"""A batch from start to end: :func:`plan_batch` (discover, hash, name outputs) and :func:`run_batch`.

``run_batch``:
    1. takes an exclusive lock on ``<output_root>/.batch.lock`` (``fcntl.flock``; the kernel drops it when
       the process dies, even by SIGKILL), so two batches never write into one output root;
    2. removes what a killed batch can leave behind: staging files and the temporary files of
       interrupted atomic writes of this batch's outputs and staging files (finished results are
       never touched);
    3. marks every clip whose result is up to date (:mod:`umr_pin.batch.skip`) as skipped, unless
       ``force``;
    4. runs the others on the executor, recording each outcome in ``batch_summary.json`` as it
       arrives (:mod:`umr_pin.batch.summary`), with a tqdm bar over clips.

Restarting a killed batch therefore keeps every clip that finished (its stamped result is on disk)
and recomputes none of them; clips that were in flight start again from scratch.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from umr_pin.batch.discovery import (
    DEFAULT_PATTERNS,
    default_output_root,
    discover_clips,
    output_path_for,
    relative_name,
)
from umr_pin.batch.jobs import (
    DEFAULT_PIPELINE,
    STATUS_FAILED,
    STATUS_PENDING,
    STATUS_SKIPPED,
    BatchContext,
    ClipJob,
    ClipOutcome,
    FrameSelection,
    canonical_json,
    correspondence_key,
    file_sha256,
    settings_hash,
)
from umr_pin.batch.skip import up_to_date
from umr_pin.batch.summary import SUMMARY_NAME, BatchSummary
from umr_pin.batch.worker import load_correspondence, resolve_pipeline, staging_path
from umr_pin.errors import ConfigError, InputError

log = logging.getLogger(__name__)

LOCK_NAME = ".batch.lock"


class Executor(Protocol):
    """Runs jobs and reports each outcome as it completes (:class:`~umr_pin.batch.local.LocalExecutor`,
    :class:`~umr_pin.batch.ray_executor.RayExecutor`)."""

    name: str

    def run(self, jobs: Sequence[ClipJob], context: BatchContext, on_outcome) -> None: ...


@dataclass(frozen=True)
class BatchPlan:
    """Every clip of a batch, hashed and named, and what they share."""

    motion_folder: Path
    output_root: Path
    patterns: tuple[str, ...]
    recursive: bool
    frames: FrameSelection
    settings: dict[str, Any]
    context: BatchContext
    jobs: tuple[ClipJob, ...]
    settings_hash: str = ""
    header_extra: dict[str, Any] = field(default_factory=dict)

    @property
    def summary_path(self) -> Path:
        return self.output_root / SUMMARY_NAME


@dataclass(frozen=True)
class BatchReport:
    """What :func:`run_batch` did: one outcome per clip (sorted by name) and the summary file."""

    outcomes: tuple[ClipOutcome, ...]
    summary_path: Path | None
    dry_run: bool = False

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def exit_code(self) -> int:
        """1 when any clip failed, else 0."""
        return 1 if self.count(STATUS_FAILED) else 0


def robot_description_hash(robot: str) -> str:
    """:attr:`umr_pin.robot.RobotModel.description_hash` of a registry id or description path."""
    from umr_pin.robot import RobotModel

    return RobotModel.load(robot).description_hash


def plan_batch(motion_folder: str | os.PathLike, robot: str, *, output_root: str | os.PathLike | None = None,
               patterns: Sequence[str] = DEFAULT_PATTERNS, recursive: bool = False, limit: int | None = None,
               frames: FrameSelection | None = None, settings: dict[str, Any] | None = None,
               correspondence: str | os.PathLike | None = None, pipeline: str = DEFAULT_PIPELINE,
               robot_hash: str | None = None, progress: bool = True) -> BatchPlan:
    """Discover the clips and build their jobs (input and settings hashes, output paths).

    ``robot_hash`` defaults to the loaded robot's description hash (an unknown robot raises
    :class:`~umr_pin.errors.RobotNotFoundError` here, before any clip runs).

    With the built-in per-clip function: the settings are checked (:func:`umr_pin.batch.pipeline.split_settings`)
    and, without ``correspondence``, the shared one is built or taken from the Stage I cache here, once
    (:func:`shared_correspondence`; ``progress`` shows its training bar).

    Raises:
        InputError: missing folder or correspondence file; ConfigError: two clips map to one output,
        settings that are not plain JSON values, a ``pipeline`` that cannot be imported.
    """
    frames = FrameSelection() if frames is None else frames
    if limit is not None and limit < 1:
        raise ConfigError(f"--limit is {limit}; expected a positive number of clips")
    settings = dict(settings or {})
    canonical_json(settings)  # fail now, not per clip
    resolve_pipeline(pipeline)
    if pipeline == DEFAULT_PIPELINE:
        from umr_pin.batch.pipeline import split_settings

        split_settings(settings)  # unknown keys are a ConfigError before any clip runs
    if correspondence is not None:
        correspondence = Path(correspondence).resolve()
        if not correspondence.is_file():
            raise InputError(f"--correspondence {correspondence} does not exist; expected a correspondence .npz")
        load_correspondence(correspondence)  # a broken file fails once here, not in every worker
    root = Path(default_output_root(robot) if output_root is None else output_root).resolve()
    folder = Path(motion_folder).resolve()
    # the outputs never count as clips, even when the output root lies inside the motion folder
    clips = [p for p in discover_clips(folder, patterns, recursive) if not p.is_relative_to(root)]
    if Path(str(robot)).suffix.lower() in (".urdf", ".xml", ".toml") and Path(str(robot)).is_file():
        robot = str(Path(str(robot)).resolve())  # workers may run elsewhere (another folder, another node)
    if correspondence is None and pipeline == DEFAULT_PIPELINE:
        correspondence = shared_correspondence(clips[:limit], robot, settings, progress=progress)
    context = BatchContext(robot=str(robot), robot_hash=robot_description_hash(robot) if robot_hash is None else robot_hash,
                           correspondence_path=None if correspondence is None else str(correspondence),
                           correspondence_key=correspondence_key(correspondence), pipeline=pipeline)
    s_hash = settings_hash(settings, frames, context)
    jobs: list[ClipJob] = []
    owners: dict[Path, str] = {}
    for path in clips[:limit]:
        name = relative_name(path, folder)
        out = output_path_for(name, root, robot)
        if out in owners:
            raise ConfigError(f"clips {owners[out]!r} and {name!r} would both be written to {out}; "
                              "rename one or run them in separate batches")
        owners[out] = name
        jobs.append(ClipJob(name=name, input_path=str(path), output_path=str(out), robot=str(robot), frames=frames,
                            settings=settings, settings_hash=s_hash, input_hash=file_sha256(path)))
    return BatchPlan(motion_folder=folder, output_root=root, patterns=tuple(patterns), recursive=recursive,
                     frames=frames, settings=settings, context=context, jobs=tuple(jobs), settings_hash=s_hash)


def shared_correspondence(clips: Sequence[Path], robot: str, settings: dict[str, Any],
                          progress: bool = True) -> Path | None:
    """Path of the one Stage I correspondence the Anny-driven clips share (built now or from the cache).

    Anny-driven sources (BVH, demo) all learn on the default Anny template
    (:func:`umr_pin.pipeline.stage1_template`), so one correspondence per robot serves every such clip;
    it is built (or reused from the cache) here, before any clip is dispatched, and its cache file is what
    the workers load.  ``None`` when no clip is Anny-driven: SMPL-X and mesh-sequence clips have their
    own templates and each worker takes its clip's correspondence from the Stage I cache.
    """
    from umr_pin.batch.pipeline import split_settings
    from umr_pin.correspondence.build import build_correspondence, cache_path
    from umr_pin.pipeline import ANNY_FORMATS
    from umr_pin.robot import RobotModel
    from umr_pin.sources.anny_body import AnnyBody
    from umr_pin.sources.load import detect_format

    _, options, _ = split_settings(settings)
    formats = set()
    for clip in clips:
        try:
            formats.add(detect_format(clip) if options.format == "auto" else options.format)
        except InputError:
            pass  # an unreadable clip fails on its own, in its worker
    if not formats & set(ANNY_FORMATS):
        return None
    model = RobotModel.load(robot)
    corr = build_correspondence(model, AnnyBody.load(), progress=progress)
    path = cache_path(model.id, corr.template_hash)
    log.info("Anny-driven clips share the Stage I correspondence %s", path)
    return path


@contextlib.contextmanager
def output_root_lock(root: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``<root>/.batch.lock``; InputError when another batch holds it."""
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"--output-root {root}: another batch is writing there (lock {root / LOCK_NAME})") from None
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def remove_leftovers(root: Path, jobs: Sequence[ClipJob]) -> list[Path]:
    """Delete staging files and interrupted atomic-write temporaries of ``jobs``' outputs and of the summary.

    Only names this batch itself writes are touched (``.<output name>.*``, the atomic-write
    temporaries of a staging file ``..<output name>.staging.npz.*`` and ``.batch_summary.json.*``);
    returns the removed paths.
    """
    patterns = []
    for job in jobs:
        out = Path(job.output_path)
        patterns += [(out.parent, f".{out.name}.*"), (out.parent, f".{staging_path(out).name}.*")]
    patterns.append((root, f".{SUMMARY_NAME}.*"))
    removed = []
    for folder, pattern in patterns:
        if folder.is_dir():
            for p in folder.glob(pattern):
                if p.is_file():
                    p.unlink(missing_ok=True)
                    removed.append(p)
    if removed:
        log.info("removed %d partial files left by an interrupted batch", len(removed))
    return removed


def _classify(plan: BatchPlan, force: bool) -> tuple[list[ClipJob], list[ClipOutcome]]:
    """(jobs to run, outcomes of every clip: skipped or pending)."""
    to_run, outcomes = [], []
    for job in plan.jobs:
        stored = None if force else up_to_date(job)
        if stored is not None:
            outcomes.append(ClipOutcome(job.name, job.input_path, job.output_path, STATUS_SKIPPED, frames=stored.frames,
                                        flags=stored.flags))
        else:
            to_run.append(job)
            outcomes.append(ClipOutcome(job.name, job.input_path, job.output_path, STATUS_PENDING))
    return to_run, outcomes


def _header(plan: BatchPlan, executor: Executor | None, workers: int | None) -> dict[str, Any]:
    ctx = plan.context
    return {"robot": ctx.robot, "robot_hash": ctx.robot_hash, "motion_folder": str(plan.motion_folder),
            "patterns": list(plan.patterns), "recursive": plan.recursive, "output_root": str(plan.output_root),
            "executor": getattr(executor, "name", None), "workers": workers, "frames": plan.frames.as_dict(),
            "settings_hash": plan.settings_hash, "pipeline": ctx.pipeline,
            "correspondence": ctx.correspondence_path, **plan.header_extra}


def run_batch(plan: BatchPlan, executor: Executor, *, force: bool = False, dry_run: bool = False,
              progress: bool = True) -> BatchReport:
    """Run (or, with ``dry_run``, only classify) every clip of ``plan`` (module docstring).

    A dry run writes nothing: its outcomes are ``skipped`` (result up to date) or ``pending`` (would run).
    """
    if dry_run:
        _, outcomes = _classify(plan, force)
        return BatchReport(tuple(outcomes), None, dry_run=True)
    from tqdm import tqdm

    workers = getattr(executor, "workers", None) or getattr(executor, "num_cpus", None)
    with output_root_lock(plan.output_root):
        remove_leftovers(plan.output_root, plan.jobs)
        to_run, outcomes = _classify(plan, force)
        summary = BatchSummary(plan.summary_path, _header(plan, executor, workers), outcomes)
        summary.write()
        n_skipped = len(plan.jobs) - len(to_run)
        if n_skipped:
            log.info("%d of %d clips are up to date and skipped", n_skipped, len(plan.jobs))
        bar = tqdm(total=len(to_run), unit="clip", desc=f"batch {plan.context.robot}", disable=not progress or not to_run)

        def on_outcome(outcome: ClipOutcome) -> None:
            summary.record(outcome)
            summary.write()
            if outcome.status == STATUS_FAILED:
                log.info("%s failed: %s", outcome.name, outcome.error)
            bar.update(1)
            bar.set_postfix(failed=summary.counts()[STATUS_FAILED], refresh=False)

        try:
            if to_run:
                executor.run(to_run, plan.context, on_outcome)
        finally:
            bar.close()
        summary.write(finished=True)
        return BatchReport(tuple(summary.outcomes), summary.path)
