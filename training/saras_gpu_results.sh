#!/usr/bin/env bash
# SARAS Tables I and II and the closed loop on one GPU:  bash training/saras_gpu_results.sh [OUT]
#
# 1. `jspartan results --scale full --tasks saras,closed_loop` (training/results_cli.py):
#    the 15-recording dataset (5 per colour), leave-one-sample-out training of kClass,
#    ResNet, sResNet (OUT/saras/frame_rows) and skResNet, EdSkResNet and its look-ahead
#    0.5 s / 1.0 s rows (OUT/saras/edsk; all 15 folds of a row vmapped into one program),
#    the closed loop with the kept EdSkResNet, oracle and noisy perception; OUT/results.json,
#    OUT/tables.md, OUT/plots/ (confusion, ribbons, Fig. 8).
# 2. Online per-step latency at batch 1 of the kept EdSkResNet (SarasStreamer):
#    OUT/latency.json.
set -euo pipefail
OUT=${1:-runs/saras}
python -c "import jax; print('devices:', jax.devices())"
python -m jspartan.cli results --scale full --tasks saras,closed_loop --out "$OUT"
python - "$OUT" <<'PY'
import json, sys
from jspartan.config import load_config
from training.saras import streaming_latency
out = sys.argv[1]
lat = streaming_latency(load_config("configs/saras.py:default"), f"{out}/saras/edsk")
json.dump(lat, open(f"{out}/latency.json", "w"), indent=1)
print("latency", lat)
PY
