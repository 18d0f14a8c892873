#!/usr/bin/env bash
# Example batch job: every BVH / SMPL-X npz under a folder retargeted onto the Unitree G1 (29 dof).
# Copy this file, edit the variables, run it.  Re-running it skips every clip whose result is up to date
# (same file bytes, same settings), so it is safe to restart after a crash, a kill or a reboot.
#
#   MOTIONS=~/data/cmu OUT=out/batch/g1 WORKERS=2 scripts/batch_g1.sh
#   EXECUTOR=ray RAY_ADDRESS=auto scripts/batch_g1.sh          # on a Ray cluster (see docs/batch.md)
#   scripts/batch_g1.sh --dry-run                             # extra arguments go to 'umr-pin batch'
set -euo pipefail

ROBOT=g1
MOTIONS=${MOTIONS:-data/motions}           # folder of .bvh / .npz clips
OUT=${OUT:-out/batch/$ROBOT}               # results + batch_summary.json
WORKERS=${WORKERS:-$(nproc)}               # local worker processes (one clip each)
EXECUTOR=${EXECUTOR:-local}                # local | ray
RAY_ADDRESS=${RAY_ADDRESS:-}               # with EXECUTOR=ray: 'auto' or HOST:PORT; empty = local Ray
CONFIG=${CONFIG:-}                         # solver settings TOML (same file as 'umr-pin retarget --config')
STRIDE=${STRIDE:-1}                        # 120 fps mocap -> 30 fps: STRIDE=4
MODE=${MODE:-}                             # sequential | bidirectional (default: the config's, else sequential)
FPS=${FPS:-}                               # resample every result to this frame rate (default: source fps / stride)
CORR=${CORR:-}                             # a Stage I correspondence file (default: built once per robot, cached)
SMPLX_MODEL=${SMPLX_MODEL:-}               # SMPL-X model file/folder, needed for AMASS SMPL-X .npz clips

args=(batch --robot "$ROBOT" --motion-folder "$MOTIONS" --output-root "$OUT"
      --recursive --pattern '*.bvh' --pattern '*.npz'
      --stride "$STRIDE" --executor "$EXECUTOR" --workers "$WORKERS")
[[ -n "$CONFIG" ]] && args+=(--config "$CONFIG")
[[ -n "$MODE" ]] && args+=(--mode "$MODE")
[[ -n "$FPS" ]] && args+=(--fps "$FPS")
[[ -n "$CORR" ]] && args+=(--correspondence "$CORR")
[[ -n "$SMPLX_MODEL" ]] && args+=(--smplx-model "$SMPLX_MODEL")
[[ -n "$RAY_ADDRESS" ]] && args+=(--ray-address "$RAY_ADDRESS")

set +e
umr-pin "${args[@]}" "$@"
rc=$?
set -e
# exit code 1: some clips failed (the others are done); batch_summary.json says which and why.
if [[ $rc -eq 1 ]]; then
  python - "$OUT/batch_summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
for c in s["clips"]:
    if c["status"] == "failed":
        print(f"failed: {c['name']}: {c['error']}", file=sys.stderr)
PY
fi
exit $rc
