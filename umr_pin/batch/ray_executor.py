"""The ``ray`` executor: one Ray task per clip, on a local Ray instance or a cluster.

The shared correspondence is read once by the driver and put in the object store (``ray.put``); every
task receives the same object reference, so it crosses the network once per node, not once per clip.
Tasks call :func:`umr_pin.batch.worker.run_clip`, exactly what a local worker runs, so a Ray batch
writes the same stamped results and summary.  Outcomes are collected with ``ray.wait`` as tasks finish.

On a cluster every node must see the motion folder and the output root at the same paths (a shared
filesystem) and have umr-pin installed; see docs/batch.md.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from umr_pin.batch.jobs import STATUS_FAILED, BatchContext, ClipJob, ClipOutcome
from umr_pin.batch.worker import load_correspondence, run_clip
from umr_pin.errors import ConfigError

log = logging.getLogger(__name__)

OnOutcome = Callable[[ClipOutcome], None]


def _ray_clip(job: ClipJob, context: BatchContext, correspondence: Any) -> ClipOutcome:
    """Body of the Ray task (``correspondence`` arrives resolved from the object store)."""
    return run_clip(job, context, correspondence)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray needs the ray package; install it with: pip install 'umr-pin[ray]'") from None
    return ray


@dataclass(frozen=True)
class RayExecutor:
    """Run clips as Ray tasks.

    Attributes:
        address: ``None`` starts a local Ray instance (with ``num_cpus`` CPUs); ``"auto"`` or
            ``"HOST:PORT"`` / ``"ray://HOST:PORT"`` joins a running cluster.
        num_cpus: CPUs of a local instance (``None``: all of the machine); ignored with an address.
        cpus_per_task: CPUs Ray reserves for each clip.
        max_retries: how often Ray re-runs a clip whose worker process died.
        runtime_env: passed to ``ray.init`` (e.g. ``{"env_vars": {"PYTHONPATH": ...}}`` so the tasks can
            import a ``--pipeline`` module that is not installed).
        dashboard: start the Ray dashboard with a local instance (off: it costs seconds to start).
        If Ray is already initialised in this process, that instance is used and left running.
    """

    address: str | None = None
    num_cpus: int | None = None
    cpus_per_task: float = 1.0
    max_retries: int = 1
    runtime_env: dict[str, Any] | None = field(default=None, hash=False)
    dashboard: bool = False
    name: str = "ray"

    def run(self, jobs: Sequence[ClipJob], context: BatchContext, on_outcome: OnOutcome) -> None:
        """Run every job as a task; call ``on_outcome`` (in the driver) once per job as it completes."""
        ray = _import_ray()
        started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"address": self.address, "log_to_driver": False}
            if self.address is None:
                kwargs["include_dashboard"] = self.dashboard
                if self.num_cpus is not None:
                    kwargs["num_cpus"] = int(self.num_cpus)
            if self.runtime_env is not None:
                kwargs["runtime_env"] = self.runtime_env
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise ConfigError(f"--ray-address {self.address}: cannot connect to a Ray cluster ({exc})") from None
            started = True
        try:
            shared = ray.put(load_correspondence(context.correspondence_path))
            task = ray.remote(num_cpus=self.cpus_per_task, max_retries=self.max_retries)(_ray_clip)
            refs = {task.remote(job, context, shared): job for job in jobs}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    job = refs[ref]
                    try:
                        outcome = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - the task itself died (worker crash, node lost)
                        outcome = ClipOutcome(job.name, job.input_path, job.output_path, STATUS_FAILED,
                                              error=f"{type(exc).__name__}: {' '.join(str(exc).split())[:500]}")
                    on_outcome(outcome)
        finally:
            if started:
                ray.shutdown()
