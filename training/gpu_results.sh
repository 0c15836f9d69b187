#!/usr/bin/env bash
# SPARTAN results table (3 rows x 3 seeds + leave users out) on one GPU:  training/gpu_results.sh OUT
#
# The sequence is `jspartan results --scale full --tasks spartan` (training/results_cli.py):
#   OUT/bench_train.json            step throughput + schedule estimate (BENCH=0 skips it)
#   OUT/results/spartan/data/       the default 46-episode dataset
#   OUT/results/spartan/runs/<row>_s<seed>/ workdirs: checkpoints, metrics.csv, tb/, eval.json
#   OUT/results/spartan/users/spartan_s0/   the leave-users-out run
#   OUT/results/{results.json,tables.md,plots/*.png,stages/*.json} (wall seconds per stage)
#
# Env: CONFIG (configs/spartan.py) for the bench, PY (python). Re-running the same command
# resumes: finished stages are skipped, a killed training run resumes from its checkpoint.
set -euo pipefail
OUT=${1:?usage: training/gpu_results.sh OUT}
CONFIG=${CONFIG:-configs/spartan.py}
PY=${PY:-python}
mkdir -p "$OUT"
# Seeds 1 and 2 (and a resumed run) reuse the compiled programs of seed 0.
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$OUT/jax_cache}
export JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=1
$PY -c "import jax; print(jax.devices())"
if [ "${BENCH:-1}" = 1 ] && [ ! -s "$OUT/bench_train.json" ]; then
  $PY -m jspartan.cli bench train --config "$CONFIG" --json > "$OUT/bench_train.json.tmp"
  mv "$OUT/bench_train.json.tmp" "$OUT/bench_train.json"
fi
# bench_train.json and jax_cache/ are this script's own files next to the results.
$PY -m jspartan.cli results --scale full --tasks spartan --out "$OUT/results"
