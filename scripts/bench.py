"""One benchmark and quality report for umr-pin (issue 8): speed, memory, batch scaling, quality.

Run from the repository root::

    python scripts/bench.py --quick      # smoke check, < 2 minutes (small N, short clips)
    python scripts/bench.py              # full report, < 20 minutes

Writes ``bench/results.json`` and ``bench/results.md`` (atomically) with the machine (CPU model,
cores, Python and library versions, BLAS thread variables) and the git commit.  The sections call
the per-area bench scripts (``scripts/bench_correspondence.py``, ``bench_retarget.py``,
``bench_batch.py``); nothing is re-implemented here.  The script measures, it does not assert:
every target is reported as met / not met.

Stage II runs on one core (the BLAS / OpenMP thread variables are set to 1 before numpy is
imported), with the REAL Stage I correspondence of the built-in demo on G1
(:func:`umr_pin.pipeline.correspondence_for`, cached after the first build).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import logging
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SCRIPTS = Path(__file__).resolve().parent
ROOT = SCRIPTS.parent
SHARED_DATA = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(SCRIPTS))
os.environ["PYTHONPATH"] = os.pathsep.join([str(SCRIPTS), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)

log = logging.getLogger("bench")

ROBOTS_FULL = ("g1", "talos", "icub", "gr1t2", "romeo", "simple_humanoid")
TEN_MINUTES_30FPS = 18_000
#: The QP backends the report compares, with their names in the tables.
BACKEND_NAMES = (("proxsuite", "ProxSuite"), ("daqp", "DAQP"))
#: The report's own files, left out of its "dirty tree" test (a run after a run rewrites them).
REPORT_FILES = (":!bench/results.json", ":!bench/results.md")

#: (key, label, unit, comparison, target) of the quality targets; values are per clip and robot.
QUALITY_TARGETS = (
    ("floor_mm", "floor penetration max", "mm", "<=", 2.0),
    ("self_mm", "self-penetration max", "mm", "<=", 5.0),
    ("limit_violations", "joint-limit violations", "", "<=", 0),
    ("sliding_cm_s", "foot sliding in contact (mean)", "cm/s", "<=", 1.0),
    ("planted_cm_s", "foot sliding where the source foot is planted (mean)", "cm/s", "<=", 1.0),
    ("contacts_pct", "source ground contacts kept (recall)", "%", ">=", 95.0),
)


def _met(value, op: str, target) -> bool | None:
    if value is None or not np.isfinite(value):
        return None
    return bool(value <= target) if op == "<=" else bool(value >= target)


# ----------------------------------------------------------------------------- machine
def machine() -> dict:
    """CPU model, cores, load, Python and library versions, BLAS thread variables, git commit."""
    import coal
    import pinocchio
    import torch

    from umr_pin.retarget import proxsuite_build, qp  # noqa: F401  (qp loads ProxSuite's build first)

    import proxsuite

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass

    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return "unknown"

    return {"cpu": cpu, "cores": os.cpu_count(), "cores_available": len(os.sched_getaffinity(0)),
            "load_average": [round(x, 2) for x in os.getloadavg()], "python": platform.python_version(),
            "numpy": np.__version__, "torch": torch.__version__, "pinocchio": pinocchio.__version__,
            "proxsuite": getattr(proxsuite, "__version__", "unknown"),
            "proxsuite_build": proxsuite_build.loaded_build(), "coal": getattr(coal, "__version__", "unknown"),
            "env": {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
            "git_commit": git("rev-parse", "HEAD"), "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no", "--", ".", *REPORT_FILES)),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


# ----------------------------------------------------------------------------- sections
def section_stage1(quick: bool) -> dict:
    """Stage I (``build_correspondence`` Anny -> G1, fresh cache) at N = 4096 (quick: N = 1024, 20 steps)."""
    from bench_correspondence import bench_stage1

    r = bench_stage1("g1", n=1024, steps=20) if quick else bench_stage1("g1", n=4096)
    r["quick_settings"] = quick
    return r


def real_g1_correspondence():
    """(robot, demo motion, the cached trained correspondence of the demo on G1)."""
    from umr_pin.pipeline import correspondence_for
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.demo import demo_motion

    robot = RobotModel.load("g1")
    motion = demo_motion()
    return robot, motion, correspondence_for(robot, motion, progress=False)


def section_stage2(quick: bool, corr) -> dict:
    """Stage II FPS on G1 (sequential and bidirectional, split) and the target computation alone."""
    from bench_retarget import bench_backends, bench_library_time, bench_stage2, bench_targets

    n = 40 if quick else None
    out = {"correspondence": getattr(corr, "key", "?"), "n_frames_limit": n}
    out.update(bench_targets(corr=corr))
    out.update(bench_stage2(n, "sequential", corr=corr))
    out.update(bench_stage2(n, "bidirectional", corr=corr))
    # the QP backends (QPSettings.backend) against each other, in interleaved runs
    out.update(bench_backends(n, corr=corr))
    # the part of a frame spent inside Pinocchio, coal and the QP solver: what a compiled loop keeps
    out.update(bench_library_time(n, corr=corr))
    return out


def memory_child(n_frames: int) -> None:
    """(In a subprocess) a sequential run over the demo looped to ``n_frames``; prints JSON with its peak RSS."""
    from bench_retarget import bench_memory, peak_rss_mb

    _, _, corr = real_g1_correspondence()
    t0 = time.perf_counter()
    r = bench_memory(n_frames, corr=corr)
    r["seconds"] = time.perf_counter() - t0
    r["peak_rss_mb"] = peak_rss_mb()  # not ru_maxrss: Linux carries the bench's own over exec
    sys.stdout.write(json.dumps(r) + "\n")


def start_memory(quick: bool) -> tuple[subprocess.Popen, int]:
    """Start the memory subprocess: a 10-minute 30 fps clip (quick: 1500 frames, one filter window
    and a bit more, extrapolated to 18,000)."""
    n = 1500 if quick else TEN_MINUTES_30FPS
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--memory-child", str(n)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    return proc, n


def section_memory(started: tuple[subprocess.Popen, int]) -> dict:
    """Wait for :func:`start_memory`'s subprocess; its peak RSS and the 10-minute figure."""
    proc, n = started
    out, err = proc.communicate()
    if proc.returncode != 0:
        return {"error": err.strip().splitlines()[-1] if err.strip() else f"exit {proc.returncode}"}
    r = json.loads(out.strip().splitlines()[-1])
    r["frames"] = n
    if n < TEN_MINUTES_30FPS:
        growth = max(r["memory_growth_mb_per_1000_frames"], 0.0)
        r["peak_mb_10min"] = r["peak_rss_mb"] + growth * (TEN_MINUTES_30FPS - n) / 1000.0
        r["extrapolated"] = True
    else:
        r["peak_mb_10min"] = r["peak_rss_mb"]
        r["extrapolated"] = False
    return r


def section_batch(quick: bool) -> dict:
    """1 vs 2 local workers on CPU-bound clips through the real batch machinery.

    Full mode: 16 clips of about 3 s.  With 8 clips of 1.5 s the pool start (about 1 s of spawned
    interpreters importing numpy and umr-pin) was a tenth of the 2-worker wall time and held the
    speed-up at 1.59-1.79x; 16 x 3 s gave 2.05x on the same machine the same hour.
    """
    from bench_batch import bench_workers

    return bench_workers(8, seconds=0.6) if quick else bench_workers(16, seconds=3.0)


def _point_correspondence(corr):
    from umr_pin.evaluate.fidelity import PointCorrespondence

    return PointCorrespondence.from_correspondence(corr)


def _clip_row(metrics: dict) -> dict:
    from umr_pin.evaluate.report import metric_value as mv

    def scaled(path, f):
        v = mv(metrics, path)
        return None if v is None else float(v) * f

    return {"frames": metrics.get("frames"), "fps": metrics.get("fps"),
            "floor_mm": scaled(("floor", "max_depth"), 1e3), "self_mm": scaled(("self_penetration", "max_depth"), 1e3),
            "limit_violations": mv(metrics, ("joint_limits", "count")),
            "limit_violations_description": mv(metrics, ("joint_limits_description", "count")),
            "sliding_cm_s": scaled(("foot_sliding", "mean"), 1e2),
            "source_sliding_cm_s": scaled(("source_foot_sliding", "mean"), 1e2),
            "planted_cm_s": scaled(("planted_sliding", "mean"), 1e2),
            "planted_source_cm_s": scaled(("planted_sliding", "source_mean"), 1e2),
            "contacts_pct": scaled(("contacts", "recall"), 1e2),
            "jerk_p95": mv(metrics, ("smoothness", "jerk", "p95")),
            "root_jerk_p95": mv(metrics, ("root_smoothness", "jerk", "p95")),
            "fidelity_mean_H": mv(metrics, ("fidelity", "position_error_mean")),
            "self_contacts_kept": mv(metrics, ("fidelity", "self_contacts", "recall"))}


def section_quality(quick: bool) -> dict:
    """Evaluator metrics per robot and clip (demo + shared CMU BVH clips), each against its target."""
    from umr_pin.evaluate.report import RobotEvaluator
    from umr_pin.io.readers import Trajectory
    from umr_pin.pipeline import FrameSelection, correspondence_for, retarget_motion
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.load import SourceOptions, load_motion

    clips = ["demo"]
    if (SHARED_DATA / "bvh").is_dir():
        clips += [str(p) for p in sorted((SHARED_DATA / "bvh").glob("*.bvh"))]
    robots = ("g1",) if quick else ROBOTS_FULL
    motions = {c: load_motion(c, SourceOptions()) for c in clips}
    rows = []
    for rid in robots:
        t_robot = time.perf_counter()
        robot = RobotModel.load(rid)
        ev = RobotEvaluator(robot)
        for clip, motion in motions.items():
            stride = max(1, round(float(motion.fps) / 30.0))  # every clip retargeted at ~30 fps
            end = stride * (60 if quick else 10**9)
            row = {"robot": rid, "clip": Path(clip).name, "stride": stride}
            try:
                t0 = time.perf_counter()
                corr = correspondence_for(robot, motion, progress=False)
                row["stage1_s"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                res = retarget_motion(robot, corr, motion, frames=FrameSelection(0, min(end, motion.n_frames), stride),
                                      progress=False)
                row["stage2_s"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                rep = ev.evaluate(Trajectory.from_result(res), source=motion, correspondence=_point_correspondence(corr))
                row["evaluate_s"] = time.perf_counter() - t0
                row.update(_clip_row(rep.metrics))
                row["met"] = {k: _met(row.get(k), op, t) for k, _, _, op, t in QUALITY_TARGETS}
            except Exception as exc:  # a bench reports a failing robot and goes on
                log.exception("quality %s / %s failed", rid, clip)
                row["error"] = f"{type(exc).__name__}: {exc}"
            rows.append(row)
            log.info("quality %s %s: %s", rid, row["clip"], {k: row.get(k) for k in ("floor_mm", "self_mm", "error")})
        log.info("quality %s done in %.1f s", rid, time.perf_counter() - t_robot)
    return {"clips": [Path(c).name for c in clips], "robots": list(robots),
            "frames_per_clip_limit": 60 if quick else None, "rows": rows}


def section_reference() -> dict:
    """The same evaluator on the shared GMR retarget of cmu_131_01 onto G1 (30 fps), for comparison."""
    from umr_pin.evaluate.report import RobotEvaluator
    from umr_pin.io.readers import read_trajectory
    from umr_pin.robot.model import RobotModel
    from umr_pin.sources.load import SourceOptions, load_motion

    gmr = SHARED_DATA / "gmr" / "cmu_131_01_g1_h1.75.npz"
    bvh = SHARED_DATA / "bvh" / "cmu_131_01.bvh"
    if not gmr.is_file():
        return {"rows": []}
    robot = RobotModel.load("g1")
    source = load_motion(bvh, SourceOptions()) if bvh.is_file() else None
    rep = RobotEvaluator(robot).evaluate(read_trajectory(gmr), source=source)
    row = {"robot": "g1", "clip": f"GMR {gmr.name}", **_clip_row(rep.metrics)}
    row["met"] = {k: _met(row.get(k), op, t) for k, _, _, op, t in QUALITY_TARGETS}
    return {"rows": [row]}


# ----------------------------------------------------------------------------- report
def _fmt(v, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "met" if v else "NOT met"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{nd}f}"


def _verdict(value, op, target) -> str:
    m = _met(value, op, target)
    return "n/a" if m is None else ("met" if m else "NOT met")


def headline(res: dict) -> list[tuple[str, float | None, str, str, float, float | None]]:
    """(name, value, unit, op, target, ceiling) rows of the speed / memory / batch targets."""
    rows = []
    s1 = res.get("stage1", {})
    if "seconds" in s1:
        sec = s1["seconds"]
        for k in ("sampling", "geodesic", "training", "binding"):
            if k in sec:
                rows.append((f"Stage I {k} (N={s1['n']}, {s1['steps']} steps)", sec[k], "s", "", None, None))
        if s1["n"] == 4096:
            rows.append((f"Stage I total wall (N={s1['n']})", s1.get("wall"), "s", "<=", 30.0, 60.0))
        else:  # the target is for N = 4096: no verdict on the quick run
            rows.append((f"Stage I total wall (N={s1['n']}, quick: no verdict)", s1.get("wall"), "s", "", None, None))
    s2 = res.get("stage2", {})
    if s2:
        rows.append(("Stage II sequential (with source)", s2.get("sequential_fps_with_source"), "FPS", ">=", 600.0, None))
        rows.append(("Stage II sequential (solver only)", s2.get("sequential_fps_without_source"), "FPS", ">=", 600.0, None))
        forked = " (passes side by side, 2 processes)" if s2.get("bidirectional_forked") else " (one process)"
        rows.append(("Stage II bidirectional (with source)" + forked, s2.get("bidirectional_fps_with_source"), "FPS", ">=",
                     300.0, None))
        if s2.get("bidirectional_forked"):
            rows.append(("Stage II bidirectional (with source), one process",
                         s2.get("bidirectional_one_process_fps_with_source"), "FPS", ">=", 300.0, None))
        for mode in ("sequential", "bidirectional"):
            for backend, name in BACKEND_NAMES:
                if f"{mode}_{backend}_interleaved_fps" in s2:
                    rows.append((f"Stage II {mode} (with source), QP backend {name}, interleaved runs",
                                 s2[f"{mode}_{backend}_interleaved_fps"], "FPS", ">=",
                                 600.0 if mode == "sequential" else 300.0, None))
        for backend, name in BACKEND_NAMES:
            lib = s2.get(f"sequential_{backend}_library_total_ms_per_frame")
            if lib:
                rows.append((f"Stage II sequential, QP backend {name}: time inside Pinocchio, coal and the QP solver",
                             lib, "ms/frame", "", None, None))
                rows.append((f"Stage II sequential, QP backend {name}: the most frames/s of a loop with no Python "
                             "(1000 / that time)", 1e3 / lib, "FPS", "", None, None))
        pose_ms = s2.get("sequential_source_vertices_ms_per_frame")
        tgt_fps = s2.get("targets_fps")
        if pose_ms and tgt_fps:
            rows.append(("source posing alone", 1e3 / pose_ms, "FPS", "", None, None))
            rows.append(("targets alone", tgt_fps, "FPS", "", None, None))
            rows.append(("source preprocessing (posing + targets)", 1.0 / (pose_ms / 1e3 + 1.0 / tgt_fps), "FPS", ">=", 1000.0, None))
        rows.append(("overall (preprocessing + Stage II, sequential)", s2.get("sequential_fps_with_source"), "FPS", ">=", 300.0, None))
    mem = res.get("memory", {})
    if "peak_mb_10min" in mem:
        label = "peak RSS, 10-min 30 fps clip" + (f" (EXTRAPOLATED from {mem['frames']} frames)" if mem["extrapolated"] else "")
        rows.append((label, mem["peak_mb_10min"], "MB", "<=", 2048.0, None))
    b = res.get("batch", {})
    if "speedup" in b:
        rows.append(("batch speed-up 2 vs 1 workers", b["speedup"].get("2"), "x", ">=", 1.8, None))
    return rows


def markdown(res: dict) -> str:
    m = res["machine"]
    lines = [f"# umr-pin benchmark ({'quick' if res['quick'] else 'full'} mode)", "",
             f"- commit `{m['git_commit']}`{' (dirty tree)' if m['git_dirty'] else ''}, {m['date']}",
             (f"- CPU: {m['cpu']}, {m['cores']} cores ({m['cores_available']} available), load {m['load_average']} "
              f"at start (the machine is shared)"),
             (f"- Python {m['python']}, numpy {m['numpy']}, torch {m['torch']}, pinocchio {m['pinocchio']}, "
              f"proxsuite {m['proxsuite']} ({m.get('proxsuite_build', 'unknown')}), coal {m['coal']}; threads {m['env']}"),
             f"- wall time of this report: {res.get('seconds', 0):.0f} s", "",
             "## Speed, memory, batch", "", "| measurement | value | unit | target | verdict |", "|---|---|---|---|---|"]
    for name, v, unit, op, target, ceiling in headline(res):
        tgt = "" if target is None else f"{op} {target:g}" + ("" if ceiling is None else f" (ceiling {ceiling:g})")
        verdict = "" if target is None else _verdict(v, op, target)
        if ceiling is not None and verdict == "NOT met" and _met(v, op, ceiling):
            verdict = "NOT met (within ceiling)"
        lines.append(f"| {name} | {_fmt(v, 1)} | {unit} | {tgt} | {verdict} |")
    s2 = res.get("stage2", {})
    split = {k: v for k, v in s2.items() if "_split_" in k}
    if split:
        lines += ["", "Stage II split (ms per frame, one timed run):", "", "| part | sequential | bidirectional |", "|---|---|---|"]
        parts = sorted({k.split("_split_", 1)[1].removesuffix("_ms_per_frame") for k in split})
        for p in parts:
            lines.append(f"| {p} | {_fmt(s2.get(f'sequential_split_{p}_ms_per_frame'))} | "
                         f"{_fmt(s2.get(f'bidirectional_split_{p}_ms_per_frame'))} |")
        lines.append(f"\n{s2.get('sequential_frames', 0):.0f} frames, {s2.get('sequential_selected_points', 0):.0f} "
                     f"selected points, {s2.get('sequential_iterations_per_frame', 0):.2f} iterations per frame, "
                     f"correspondence `{s2.get('correspondence')}`.")
    if any(f"sequential_{b}_library_total_ms_per_frame" in s2 for b, _ in BACKEND_NAMES):
        from bench_retarget import LIBRARIES

        lines += ["", "Time inside the compiled libraries (sequential, ms per frame; the rest of a frame is Python and numpy):",
                  "", "| library | " + " | ".join(f"QP backend {name}" for _, name in BACKEND_NAMES) + " |",
                  "|---|" + "---|" * len(BACKEND_NAMES)]
        for part in (*LIBRARIES, "total", "run"):
            label = {"coal": "coal (Pinocchio's distance functions)", "total": "**total**",
                     "run": "the whole timed run"}.get(part, part)
            lines.append(f"| {label} | " + " | ".join(_fmt(s2.get(f"sequential_{b}_library_{part}_ms_per_frame"))
                                                    for b, _ in BACKEND_NAMES) + " |")
    q = dict(res.get("quality", {}))
    if q.get("rows"):
        q["rows"] = q["rows"] + res.get("reference", {}).get("rows", [])
        lines += ["", "## Quality (evaluator metrics per robot and clip)", "",
                  "Targets: " + ", ".join(f"{lab} {op} {t:g} {u}".strip() for _, lab, u, op, t in QUALITY_TARGETS) + ".", "",
                  ("| robot | clip | frames | floor mm | self mm | limit viol. (URDF's own) | sliding cm/s (source) | planted cm/s (source) | contacts % "
                   "| jerk p95 rad/s3 | root jerk p95 m/s3 | fidelity (H) | targets met |"),
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in q["rows"]:
            if "error" in r:
                lines.append(f"| {r['robot']} | {r['clip']} | error: {r['error'][:80]} | | | | | | | | | | |")
                continue
            met = r["met"]
            failed = [k for k, v in met.items() if v is False]
            verdict = "all" if not failed and all(v is not None for v in met.values()) else (
                "NOT: " + ", ".join(failed) if failed else "n/a: " + ", ".join(k for k, v in met.items() if v is None))
            lines.append(f"| {r['robot']} | {r['clip']} | {r['frames']} | {_fmt(r['floor_mm'])} | {_fmt(r['self_mm'])} | "
                         f"{_fmt(r['limit_violations'])} ({_fmt(r.get('limit_violations_description'))}) | "
                         f"{_fmt(r['sliding_cm_s'])} ({_fmt(r.get('source_sliding_cm_s'))}) | "
                         f"{_fmt(r.get('planted_cm_s'))} ({_fmt(r.get('planted_source_cm_s'))}) | "
                         f"{_fmt(r['contacts_pct'], 1)} | "
                         f"{_fmt(r['jerk_p95'], 0)} | {_fmt(r.get('root_jerk_p95'), 0)} | "
                         f"{_fmt(r['fidelity_mean_H'], 4)} | {verdict} |")
        ok = [r for r in q["rows"] if "error" not in r and not r["clip"].startswith("GMR")]
        lines.append("")
        for key, lab, unit, op, t in QUALITY_TARGETS:
            n_met = sum(1 for r in ok if r["met"][key])
            lines.append(f"- {lab} {op} {t:g} {unit}: met on {n_met} / {len(ok)} clip-robot pairs")
            src = [r.get("source_sliding_cm_s") for r in ok if r["met"][key] is False]
            src = [v for v in src if v is not None and np.isfinite(v)]
            if key == "sliding_cm_s" and src:
                # the reason, from the data: the source itself, by the same definition
                lines.append(f"  (the sources' own feet, by the same definition and at the robot's scale, measure "
                             f"{min(src):.1f}-{max(src):.1f} cm/s on those pairs: a foot below the contact height "
                             "counts as in contact, swing included: a retarget that follows its source inherits "
                             "that; the planted-foot row below is the sliding the retarget adds)")
        if res.get("reference", {}).get("rows"):
            lines.append("\nThe GMR row is the shared GMR retarget (MuJoCo IK, not umr-pin) scored by the same evaluator,"
                         " for comparison; it is not counted above. Its limit violations are against the limits umr-pin"
                         " retargets the robot with (the registry's overrides of the URDF, the UMR reference's), and in"
                         " parentheses against the URDF's own, which GMR keeps.")
        if q.get("frames_per_clip_limit"):
            lines.append(f"\n(quick mode: first {q['frames_per_clip_limit']} frames of each clip at ~30 fps, G1 only)")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke check (< 2 minutes): small N, short clips, G1 only")
    ap.add_argument("--out-dir", default=str(ROOT / "bench"), help="folder of results.json / results.md")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: stage1,stage2,memory,batch,quality")
    ap.add_argument("--render", metavar="JSON", default=None,
                    help="only rewrite results.md (in --out-dir) from an existing results.json")
    ap.add_argument("--memory-child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    for noisy in ("umr_pin", "trimesh"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    if args.memory_child is not None:
        memory_child(args.memory_child)
        return 0

    from umr_pin.io.atomic import write_text

    if args.render is not None:
        write_text(Path(args.out_dir) / "results.md", markdown(json.loads(Path(args.render).read_text())))
        return 0
    skip = {s for s in args.skip.split(",") if s}
    out_dir = Path(args.out_dir)
    res: dict = {"quick": args.quick, "machine": machine(), "section_seconds": {}}
    t_all = time.perf_counter()

    def run(name: str, fn) -> None:
        if name in skip:
            return
        log.info("section %s ...", name)
        t0 = time.perf_counter()
        try:
            res[name] = fn()
        except Exception as exc:  # a bench records the failure and goes on
            log.exception("section %s failed", name)
            res[name] = {"error": f"{type(exc).__name__}: {exc}"}
        res["section_seconds"][name] = round(time.perf_counter() - t0, 1)
        log.info("section %s: %.1f s", name, res["section_seconds"][name])

    run("stage1", lambda: section_stage1(args.quick))
    if "stage2" not in skip:
        _, _, corr = real_g1_correspondence()
        run("stage2", lambda: section_stage2(args.quick, corr))
    run("batch", lambda: section_batch(args.quick))
    # The memory run (minutes in full mode) overlaps the quality section: neither is a speed figure
    # (the quality rows' seconds are indicative only), and the timed sections above ran alone.
    started = None if "memory" in skip else start_memory(args.quick)
    run("quality", lambda: section_quality(args.quick))
    if started is not None:
        run("memory", lambda: section_memory(started))
    if "quality" not in skip:
        run("reference", section_reference)
    res["seconds"] = time.perf_counter() - t_all

    from umr_pin.evaluate.report import json_safe

    write_text(out_dir / "results.json", json.dumps(json_safe(res), indent=2) + "\n")
    md = markdown(res)
    write_text(out_dir / "results.md", md)
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
