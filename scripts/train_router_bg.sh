#!/usr/bin/env bash
# Train the neural router in the background (`uavplan train router`); rerun the same command to resume from the latest checkpoint.
#
#   scripts/train_router_bg.sh [CONFIG] [OUT_DIR]      (defaults: configs/router.json, out/router_run)
#
# Logs to OUT_DIR/train.log; the process id is in OUT_DIR/train.pid. Refuses to start a second run on
# the same OUT_DIR while the first is alive. Extra environment: NPROC=P trains data-parallel on P
# processes with torchrun (gloo on CPU, nccl on CUDA).
set -euo pipefail
cd "$(dirname "$0")/.."
CONFIG=${1:-configs/router.json}
OUT=${2:-out/router_run}
NPROC=${NPROC:-1}
PYTHON=${PYTHON:-.venv/bin/python}
mkdir -p "$OUT"
if [[ -f "$OUT/train.pid" ]] && kill -0 "$(cat "$OUT/train.pid")" 2>/dev/null; then
    echo "already training in $OUT (pid $(cat "$OUT/train.pid")); tail -f $OUT/train.log" >&2
    exit 1
fi
if [[ "$NPROC" -gt 1 ]]; then
    LAUNCH=("$PYTHON" -m torch.distributed.run --standalone --nproc_per_node "$NPROC")
else
    LAUNCH=("$PYTHON")
fi
echo "=== $(date -Is) start: $CONFIG -> $OUT (nproc $NPROC)" >>"$OUT/train.log"
nohup "${LAUNCH[@]}" -m app.cli train router --config "$CONFIG" --out "$OUT" >>"$OUT/train.log" 2>&1 &
echo $! >"$OUT/train.pid"
echo "training in the background (pid $!): tail -f $OUT/train.log; rerun this script to resume"
