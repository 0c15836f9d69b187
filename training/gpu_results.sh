#!/usr/bin/env bash
# SPARTAN results table (3 rows x 3 seeds) on one GPU:  training/gpu_results.sh OUT
#
#   OUT/bench_train.json      step throughput + schedule estimate (BENCH=0 skips it)
#   OUT/data/                 the default 46-episode dataset (jspartan generate)
#   OUT/runs/<row>_s<seed>/   workdirs: checkpoints, metrics.csv, tb/, eval.json
#   OUT/results.json, OUT/table.md, OUT/plots/*.png   (python -m training.results OUT)
#   OUT/timings.txt           wall seconds of every stage
#
# Env: SEEDS ("0 1 2"), ROWS ("prior frame_only spartan"), CONFIG (configs/spartan.py),
# USERS (1: also a leave-users-out run), SET (extra "--set k=v ..." for every run, e.g. SET="--set train.stage1_epochs=8").
# Re-running the same command resumes: finished episodes and runs are kept.
set -euo pipefail
OUT=${1:?usage: training/gpu_results.sh OUT}
SEEDS=${SEEDS:-"0 1 2"}
ROWS=${ROWS:-"prior frame_only spartan"}
CONFIG=${CONFIG:-configs/spartan.py}
SET=${SET:-}
PY=${PY:-python}
JS="$PY -m jspartan.cli"
mkdir -p "$OUT/runs"
# Seeds 1 and 2 (and a resumed run) reuse the compiled programs of seed 0.
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$OUT/jax_cache}
export JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=1
T=$OUT/timings.txt
stamp() { echo "$1 $(( $(date +%s) - $2 ))" | tee -a "$T"; }

t=$(date +%s)
$PY -c "import jax; print(jax.devices())" | tee -a "$T"
if [ "${BENCH:-1}" = 1 ]; then
  $JS bench train --config "$CONFIG" --json $SET | tee "$OUT/bench_train.json"
  stamp bench "$t"
fi
t=$(date +%s)
$JS generate --task spartan --config "$CONFIG" --out "$OUT/data" --quiet
stamp generate "$t"
for seed in $SEEDS; do
  for row in $ROWS; do
    t=$(date +%s)
    $JS train --config "$CONFIG" --workdir "$OUT/runs/${row}_s${seed}" --data "$OUT/data" \
      --set model.name="$row" --set train.seed="$seed" $SET --quiet
    stamp "train_${row}_s${seed}" "$t"
  done
done
# Leave-users-out: the unified network trained without 2 held-out users (USERS=0 skips).
if [ "${USERS:-1}" = 1 ]; then
  t=$(date +%s)
  $JS train --config "$CONFIG" --workdir "$OUT/users/spartan_s0" --data "$OUT/data" \
    --set train.split=users --set train.seed=0 $SET --quiet --json > "$OUT/users_spartan_s0.json"
  stamp train_users_spartan_s0 "$t"
fi
$PY -m training.results "$OUT"
