"""Resume after SIGKILL: `umr-pin batch` killed mid-batch keeps every finished clip and recomputes none."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from batch_fakes import read_log, write_bvh_clip, write_tiny_urdf

N_CLIPS = 8
TESTS = Path(__file__).resolve().parent


def _finished(out: Path) -> dict[str, tuple[int, int]]:
    """Published results: name -> (inode, mtime_ns)."""
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.glob("*_tiny.npz")}


def test_sigkill_mid_batch_then_restart(tmp_path):
    motions = tmp_path / "motions"
    for i in range(N_CLIPS):
        write_bvh_clip(motions / f"clip{i}.bvh", n_frames=3 + i)
    robot = write_tiny_urdf(tmp_path / "tiny.urdf")
    log, out = tmp_path / "calls.log", tmp_path / "out"
    cfg = tmp_path / "batch.toml"
    cfg.write_text(f'[fake]\nlog = "{log}"\nsleep = 0.4\n')
    cmd = [sys.executable, "-m", "umr_pin.cli", "batch", "--robot", str(robot), "--motion-folder", str(motions),
           "--output-root", str(out), "--config", str(cfg), "--pipeline", "batch_fakes:fake_pipeline",
           "--workers", "2", "--quiet"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while len(_finished(out)) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)  # a worker left alive would keep the pipes open
    assert proc.returncode == -signal.SIGKILL
    kept = _finished(out)
    assert 3 <= len(kept) < N_CLIPS, "the batch was not killed mid-way"
    time.sleep(1.0)  # a worker left running would publish its clip within one fake sleep
    assert _finished(out) == kept, "a worker kept writing after its batch was killed"
    interrupted = json.loads((out / "batch_summary.json").read_text())  # valid JSON: written atomically
    assert not interrupted["finished"] and len(interrupted["clips"]) == N_CLIPS
    calls_before = [c.clip for c in read_log(log)]

    done = subprocess.run(cmd, check=False, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "batch_summary.json").read_text())
    assert summary["finished"] and len(summary["clips"]) == N_CLIPS
    status = {Path(c["output_path"]).name: c["status"] for c in summary["clips"]}
    assert {n for n, s in status.items() if s == "skipped"} == set(kept)
    assert all(s == "ok" for n, s in status.items() if n not in kept)
    after = _finished(out)
    assert len(after) == N_CLIPS and {n: after[n] for n in kept} == kept  # finished files untouched
    calls = [c.clip for c in read_log(log)]
    for name in kept:  # computed exactly once, before the kill
        src = name.replace("_tiny.npz", ".bvh")
        assert calls.count(src) == 1 and calls_before.count(src) == 1
    assert {f"clip{i}.bvh" for i in range(N_CLIPS)} <= set(calls)
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".batch.lock"]  # no partial files
