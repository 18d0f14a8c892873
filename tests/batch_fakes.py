"""Test doubles for the batch tests: per-clip functions with the ``retarget_clip`` signature.

They read the source with the real readers (:func:`read_source`: the format of
:func:`umr_pin.sources.load.detect_format`, then the file parser without driving a body, so a corrupt
file fails as it would in the real pipeline, in milliseconds) and write a small :class:`RetargetResult` whose ``qpos``
is a function of the source frames.  Test knobs travel in ``settings["fake"]`` (so they also enter the
settings hash): ``log`` (a file each call appends ``<clip name> <pid> <id(correspondence)> <OPENBLAS_NUM_THREADS>`` to), ``sleep`` (seconds),
``work`` (CPU-bound iterations), ``crash_on`` (file name whose worker kills itself).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from umr_pin.io.result import RetargetResult
from umr_pin.sources.load import detect_format

JOINTS = ("j1", "j2")


def read_source(path: Path) -> tuple[int, str]:
    """``(n_frames, format)`` of a source file, parsed by the project's readers (InputError when bad)."""
    fmt = detect_format(path)
    if fmt == "bvh":
        from umr_pin.sources.bvh import read_bvh

        return read_bvh(path).n_frames, fmt
    if fmt == "mesh":
        from umr_pin.sources.mesh_sequence import mesh_sequence_surface_motion

        return mesh_sequence_surface_motion(path).n_frames, fmt
    from umr_pin.sources.smplx import load_smplx_motion

    return load_smplx_motion(path).n_frames, fmt


def _log(settings: dict, input_path: Path, correspondence) -> None:
    log = settings.get("fake", {}).get("log")
    if log:
        fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            threads = os.environ.get("OPENBLAS_NUM_THREADS", "-")
            os.write(fd, f"{input_path.name} {os.getpid()} {id(correspondence)} {threads}\n".encode())
        finally:
            os.close(fd)


def _burn(iterations: int) -> float:
    """CPU-bound work (a fixed number of small matrix products), returns a checksum."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((64, 64)) / 8.0
    acc = np.eye(64)
    for _ in range(iterations):
        acc = np.tanh(acc @ a)
    return float(acc.sum())


def fake_pipeline(input_path, robot, out_path, settings, frames, correspondence) -> dict:
    """Read the source, optionally sleep / burn CPU / crash, and write a 2-joint result of the selected frames."""
    input_path = Path(input_path)
    knobs = settings.get("fake", {})
    if knobs.get("crash_on") == input_path.name:
        os.kill(os.getpid(), signal.SIGKILL)
    n_frames, fmt = read_source(input_path)
    _log(settings, input_path, correspondence)
    ids = frames.indices(n_frames, str(input_path))
    if knobs.get("sleep"):
        time.sleep(float(knobs["sleep"]))
    if knobs.get("work"):
        _burn(int(knobs["work"]))
    qpos = np.zeros((len(ids), 9))
    qpos[:, 6] = 1.0
    qpos[:, 0] = ids
    qpos[:, 7] = 0.0 if correspondence is None else float(np.asarray(correspondence["marker"]).reshape(-1)[0])
    qpos[:, 8] = float(settings.get("gain", 1.0))
    flags = np.zeros(len(ids), dtype=np.int64)
    flags[:1] = 2  # the first frame's step limited by the trust region, as a real first frame often is
    if knobs.get("fallback_on") == input_path.name:
        flags[-1] |= 1  # and a QP fallback on the last frame
    RetargetResult(qpos=qpos, joint_names=JOINTS, fps=30.0, robot_id=str(robot), frame_ids=ids,
                   source_path=str(input_path), source_format=fmt,
                   settings_json="{}", frame_flags=flags).save(out_path)
    return {"frames": len(ids)}


def no_output_pipeline(input_path, robot, out_path, settings, frames, correspondence) -> dict:
    """Returns without writing anything (a broken per-clip function)."""
    return {"frames": 0}


def raising_pipeline(input_path, robot, out_path, settings, frames, correspondence) -> dict:
    """Writes a partial staging file, then fails with an unexpected (non-user) exception."""
    Path(out_path).write_bytes(b"partial")
    raise RuntimeError("a bug in the per-clip function")


def write_bvh_clip(path: Path, n_frames: int = 5) -> Path:
    """A valid 2-joint BVH of ``n_frames`` frames (1 cm units), used as a source clip."""
    lines = ["HIERARCHY", "ROOT Hips", "{", "  OFFSET 0 0 0",
             "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
             "  JOINT Chest", "  {", "    OFFSET 0 10 0", "    CHANNELS 3 Zrotation Xrotation Yrotation",
             "    End Site", "    {", "      OFFSET 0 10 0", "    }", "  }", "}",
             "MOTION", f"Frames: {n_frames}", "Frame Time: 0.0333333"]
    for t in range(n_frames):
        lines.append(" ".join(str(v) for v in (t, 90, 0, 0, 0, 0, 5 * t, 0, 0)))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


TINY_URDF = """<robot name="tiny">
  <link name="base"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l1"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 -0.3"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


def write_tiny_urdf(path: Path) -> Path:
    """A 2-revolute-joint URDF without meshes (loads in milliseconds), used as the batch robot."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(TINY_URDF)
    return path


class Call(NamedTuple):
    """One logged call of :func:`fake_pipeline`."""

    clip: str  # source file name
    pid: int
    correspondence: int  # id() of the correspondence object the call received
    threads: str  # OPENBLAS_NUM_THREADS seen by the worker ("-" when unset)


def read_log(path: Path) -> list[Call]:
    """Every call logged by :func:`fake_pipeline`, in order."""
    if not path.is_file():
        return []
    rows = [line.split() for line in path.read_text().splitlines()]
    return [Call(r[0], int(r[1]), int(r[2]), r[3]) for r in rows]
