"""Many clips, one robot: discovery, skip-by-hash, resumable summaries, local and Ray executors.

Typical use (what ``umr-pin batch`` does)::

    plan = plan_batch("motions/", "g1", patterns=["*.bvh"], frames=FrameSelection(stride=2))
    report = run_batch(plan, LocalExecutor(workers=2))
    sys.exit(report.exit_code)

See docs/batch.md.
"""

from umr_pin.batch.config import load_settings
from umr_pin.batch.discovery import (
    DEFAULT_PATTERNS,
    default_output_root,
    discover_clips,
    output_path_for,
)
from umr_pin.batch.jobs import (
    BatchContext,
    ClipJob,
    ClipOutcome,
    FrameSelection,
    file_sha256,
    settings_hash,
)
from umr_pin.batch.local import LocalExecutor
from umr_pin.batch.ray_executor import RayExecutor
from umr_pin.batch.runner import BatchPlan, BatchReport, plan_batch, run_batch
from umr_pin.batch.summary import SUMMARY_NAME, read_summary
from umr_pin.batch.worker import run_clip

__all__ = [
    "DEFAULT_PATTERNS",
    "SUMMARY_NAME",
    "BatchContext",
    "BatchPlan",
    "BatchReport",
    "ClipJob",
    "ClipOutcome",
    "FrameSelection",
    "LocalExecutor",
    "RayExecutor",
    "default_output_root",
    "discover_clips",
    "file_sha256",
    "load_settings",
    "output_path_for",
    "plan_batch",
    "read_summary",
    "run_batch",
    "run_clip",
    "settings_hash",
]
