"""batch_summary.json (umr_pin.batch.summary): content, order, replacement, atomic rewrite."""

from __future__ import annotations

import json

from umr_pin.batch.jobs import ClipOutcome
from umr_pin.batch.summary import SUMMARY_FORMAT, BatchSummary, read_summary


def _o(name, status, **kw):
    return ClipOutcome(name, f"/in/{name}", f"/out/{name}.npz", status, **kw)


def test_every_clip_is_listed_sorted_and_replaced_on_record(tmp_path):
    s = BatchSummary(tmp_path / "batch_summary.json", {"robot": "g1", "workers": 2},
                     [_o("b.bvh", "pending"), _o("a.bvh", "skipped", frames=7), _o("c/d.bvh", "pending")])
    s.write()
    first = read_summary(s.path)
    assert first["format"] == SUMMARY_FORMAT and first["robot"] == "g1" and not first["finished"]
    assert [c["name"] for c in first["clips"]] == ["a.bvh", "b.bvh", "c/d.bvh"]
    assert first["counts"] == {"ok": 0, "failed": 0, "skipped": 1, "pending": 2}

    flags = {"fallback": 0, "trust_region": 2, "relaxed": 0}
    s.record(_o("b.bvh", "ok", seconds=1.5, frames=10, flags=flags))
    s.record(_o("c/d.bvh", "failed", seconds=0.1, error='InputError: c/d.bvh: bad "x"\nline', traceback="tb"))
    s.write(finished=True)
    last = read_summary(s.path)
    assert last["finished"] and last["counts"] == {"ok": 1, "failed": 1, "skipped": 1, "pending": 0}
    clips = {c["name"]: c for c in last["clips"]}
    assert clips["b.bvh"] == {"name": "b.bvh", "input_path": "/in/b.bvh", "output_path": "/out/b.bvh.npz",
                              "status": "ok", "seconds": 1.5, "frames": 10, "flags": flags, "error": None,
                              "traceback": None}
    assert clips["c/d.bvh"]["error"] == 'InputError: c/d.bvh: bad "x"\nline'  # escaped, still one JSON value
    assert clips["a.bvh"]["frames"] == 7
    assert {k: v for k, v in last.items() if k != "updated"} == \
        {k: v for k, v in s.to_dict(finished=True).items() if k != "updated"}


def test_empty_batch_and_no_temporary_files_left(tmp_path):
    s = BatchSummary(tmp_path / "batch_summary.json", {}, [])
    s.write(finished=True)
    assert json.loads(s.path.read_text())["clips"] == []
    assert [p.name for p in tmp_path.iterdir()] == ["batch_summary.json"]
