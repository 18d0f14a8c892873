"""``batch_summary.json``: every clip of a batch with its status, rewritten atomically after every clip.

Layout (``format_version`` 1)::

    {
      "format": "umr-pin/batch-summary", "format_version": 1,
      "robot": "g1", "robot_hash": "...", "motion_folder": "...", "patterns": ["*.bvh"],
      "recursive": false, "output_root": "...", "executor": "local", "workers": 2,
      "frames": {"start": 0, "end": null, "stride": 1}, "settings_hash": "...", "pipeline": "...",
      "correspondence": null, "started": "2026-12-12T12:00:00+00:00", "updated": "...",
      "finished": true,
      "counts": {"ok": 3, "failed": 1, "skipped": 2, "pending": 0},
      "clips": [ {"name": "a/b.bvh", "input_path": "...", "output_path": "...", "status": "ok",
                  "seconds": 1.2, "frames": 120,
                  "flags": {"fallback": 0, "trust_region": 3, "relaxed": 0},
                  "error": null, "traceback": null}, ... ]
    }

``clips`` is sorted by name and lists **every** discovered clip, skipped ones included (the reference
leaves those out); ``pending`` marks a clip not finished yet (a summary read during a run, or left by a
killed batch).  ``finished`` is true once the batch has gone through every clip.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from umr_pin.batch.jobs import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_PENDING,
    STATUS_SKIPPED,
    ClipOutcome,
)
from umr_pin.io.atomic import write_text

SUMMARY_NAME = "batch_summary.json"
SUMMARY_FORMAT = "umr-pin/batch-summary"
SUMMARY_FORMAT_VERSION = 1
STATUSES = (STATUS_OK, STATUS_FAILED, STATUS_SKIPPED, STATUS_PENDING)


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


class BatchSummary:
    """The outcomes of a batch, by clip name, and the file they are written to.

    ``header`` holds the top-level fields (robot, folders, settings hash ...); :meth:`record` replaces a
    clip's entry and :meth:`write` rewrites the whole file atomically.
    """

    def __init__(self, path: str | os.PathLike, header: dict[str, Any], outcomes: Iterable[ClipOutcome]) -> None:
        self.path = Path(path)
        self.header = dict(header)
        self.started = _now()
        self._outcomes: dict[str, ClipOutcome] = {}
        self._lines: dict[str, str] = {}  # each clip's JSON, so a rewrite only re-encodes the clip that changed
        for o in outcomes:
            self.record(o)

    def record(self, outcome: ClipOutcome) -> None:
        self._outcomes[outcome.name] = outcome
        self._lines[outcome.name] = json.dumps(outcome.as_dict())

    @property
    def outcomes(self) -> list[ClipOutcome]:
        """Every clip's outcome, sorted by name."""
        return [self._outcomes[k] for k in sorted(self._outcomes)]

    def counts(self) -> dict[str, int]:
        c = Counter(o.status for o in self._outcomes.values())
        return {s: int(c.get(s, 0)) for s in STATUSES}

    def to_dict(self, finished: bool = False, clips: bool = True) -> dict[str, Any]:
        out = {"format": SUMMARY_FORMAT, "format_version": SUMMARY_FORMAT_VERSION, **self.header,
               "started": self.started, "updated": _now(), "finished": bool(finished), "counts": self.counts()}
        if clips:
            out["clips"] = [o.as_dict() for o in self.outcomes]
        return out

    def to_json(self, finished: bool = False) -> str:
        """The file's text: the top-level fields indented, then one line per clip (sorted by name)."""
        head = json.dumps(self.to_dict(finished, clips=False), indent=1)[:-2]  # drop the closing "\n}"
        clips = ",\n  ".join(self._lines[k] for k in sorted(self._lines))
        return f'{head},\n "clips": [\n  {clips}\n ]\n}}\n' if clips else f'{head},\n "clips": []\n}}\n'

    def write(self, finished: bool = False) -> Path:
        """Rewrite the summary file atomically; returns its path."""
        write_text(self.path, self.to_json(finished))
        return self.path


def read_summary(path: str | os.PathLike) -> dict[str, Any]:
    """The decoded ``batch_summary.json`` at ``path``."""
    return json.loads(Path(path).read_text(encoding="utf-8"))
