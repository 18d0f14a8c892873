#!/usr/bin/env bash
# Example batch job: CMU-style BVH clips retargeted onto PAL Talos (example-robot-data), 120 fps -> 30 fps.
# Copy this file, edit the variables, run it; re-running it skips the clips that are up to date.
#
#   MOTIONS=~/data/cmu scripts/batch_talos.sh
#   scripts/batch_talos.sh --limit 4 --dry-run                # extra arguments go to 'umr-pin batch'
set -euo pipefail

ROBOT=talos
MOTIONS=${MOTIONS:-data/cmu}
OUT=${OUT:-out/batch/$ROBOT}
WORKERS=${WORKERS:-$(nproc)}
CONFIG=${CONFIG:-}                         # solver settings TOML; Talos is heavier, e.g. fewer iterations
STRIDE=${STRIDE:-4}                        # CMU mocap is 120 fps
MODE=${MODE:-}                             # sequential | bidirectional (default: the config's, else sequential)
FPS=${FPS:-}                               # resample every result to this frame rate (default: source fps / stride)
CORR=${CORR:-}                             # a Stage I correspondence file (default: built once per robot, cached)

args=(batch --robot "$ROBOT" --motion-folder "$MOTIONS" --output-root "$OUT"
      --recursive --pattern '*.bvh' --stride "$STRIDE" --workers "$WORKERS")
[[ -n "$CONFIG" ]] && args+=(--config "$CONFIG")
[[ -n "$MODE" ]] && args+=(--mode "$MODE")
[[ -n "$FPS" ]] && args+=(--fps "$FPS")
[[ -n "$CORR" ]] && args+=(--correspondence "$CORR")

exec umr-pin "${args[@]}" "$@"
