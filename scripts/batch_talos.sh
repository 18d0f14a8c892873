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

args=(batch --robot "$ROBOT" --motion-folder "$MOTIONS" --output-root "$OUT"
      --recursive --pattern '*.bvh' --stride "$STRIDE" --workers "$WORKERS")
[[ -n "$CONFIG" ]] && args+=(--config "$CONFIG")

exec umr-pin "${args[@]}" "$@"
