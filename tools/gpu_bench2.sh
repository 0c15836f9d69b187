#!/usr/bin/env bash
# GPU benchmarks, part 2: SPARTAN Table-4 rows (one seed) and SARAS Tables I/II, time-boxed.
# Run on the GPU machine from the repo root after part 1 (reuses /tmp/spartan46 when warm).
set -u
export PYTHONUNBUFFERED=1 JSPARTAN_CACHE_DIR=/tmp/xla MUJOCO_GL=disable  # the device image has no libEGL
source tools/install_wheels.sh || exit 1
mkdir -p /tmp/bin && printf '#!/bin/sh\nexec python3 -m jspartan.cli "$@"\n' > /tmp/bin/jspartan && chmod +x /tmp/bin/jspartan
export PATH=/tmp/bin:$PATH
OUT=${OUT:-/tmp/out}; mkdir -p $OUT /tmp/res
mkdir -p /tmp/res/spartan && { [ -d /tmp/spartan46 ] && ln -sfn /tmp/spartan46 /tmp/res/spartan/data; }
( SEEDS="${SEEDS:-0}" USERS=0 PY=python3 SET="${SET:-}" timeout ${T1:-300} bash training/gpu_results.sh /tmp/res/spartan ) > $OUT/spartan.log 2>&1
echo "spartan rc=$?"; tail -n 15 $OUT/spartan.log
python3 -m training.results /tmp/res/spartan > /dev/null 2>&1; cat /tmp/res/spartan/table.md 2>/dev/null
( timeout ${T2:-250} bash training/saras_gpu_results.sh /tmp/res/saras ) > $OUT/saras.log 2>&1
echo "saras rc=$?"; tail -n 15 $OUT/saras.log
cd /tmp/res && tar czf $OUT/results.tgz --exclude='*/data/*' --exclude='*.msgpack' --exclude='*ckpt*' --exclude='*checkpoints*' --exclude='jax_cache' . 2>/dev/null; ls -la $OUT
