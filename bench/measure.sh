#!/usr/bin/env bash
# The figures of docs/performance.md in one go (about 15 minutes on a quiet machine):
# memory bandwidth, Frazil against LIGGGHTS on the dense bed and the dilute cloud (1 and
# 2 threads/ranks), the whole 8,000-particle settle, and the scaling series.
#   bench/measure.sh [OUT_DIR]          (needs liggghts + openmpi-bin, and .venv for the inputs)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=${1:-/tmp/frazil-measure}
ENGINE=${FRAZIL_ENGINE:-$ROOT/build/bin/frazil-engine}
PEER=$ROOT/bench/peers/liggghts
PY=${FRAZIL_PEER_PYTHON:-$ROOT/.venv/bin/python}
REPEAT=${REPEAT:-3}
mkdir -p "$OUT"
export FRAZIL_ENGINE=$ENGINE FRAZIL_PEER_PYTHON=$PY
log() { echo "# $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg): $*" | tee -a "$OUT/log.txt"; }

log "bandwidth"
"$ENGINE" bench --bandwidth scale8k --steps 1 --threads 1 2>/dev/null | grep bandwidth | tee -a "$OUT/bandwidth.txt"

log "peer: dense and dilute"
(cd "$PEER" && python3 run.py dense135k dense135k-frictionless dilute135k dilute135k-frictionless \
   --ranks 1 2 --repeat "$REPEAT" --vs-engine) 2>>"$OUT/peer.err" | tee "$OUT/peer.txt"

log "peer: settle8k"
(cd "$PEER" && python3 run.py settle8k --ranks 2 --vs-engine) 2>>"$OUT/peer.err" | tee "$OUT/settle8k.txt"
(cd "$PEER" && "$PY" compare_settle.py work/settle8k-frazil-t2/series.csv work/settle8k-np2/series.csv \
   --plot reference/settle8k_vs_frazil.png) | tee "$OUT/settle8k_compare.txt"

log "scaling series"
"$ENGINE" bench scale8k scale32k scale135k scale500k --threads 1 2 2>>"$OUT/scale.err" | tee "$OUT/scale.txt"
log "done"
