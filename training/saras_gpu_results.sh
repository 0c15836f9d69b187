#!/usr/bin/env bash
# SARAS Tables I and II on one GPU (the lead runs this in one batched H100 lease).
#
#   bash training/saras_gpu_results.sh [OUT]      (default OUT=runs/saras)
#
# 1. `jspartan train --config configs/saras.py:results`: generates the 15-recording
#    dataset (5 per colour), renders it, and runs leave-one-sample-out training of
#    kClass, ResNet, sResNet, skResNet, EdSkResNet and EdSkResNet look-ahead 0.5 s / 1.0 s
#    (all 15 folds of a row vmapped into one program). Writes OUT/results.json,
#    OUT/confusion.png, OUT/ribbons.png, OUT/models/*.msgpack and OUT/train.log.
#    results.json "seconds": per-row wall time; EdSkResNet's includes its skResNet
#    stage 1 (the full EdSkResNet LOSO run = data_s + seconds.EdSkResNet).
# 2. Online per-step latency at batch 1 of the kept EdSkResNet (SarasStreamer):
#    OUT/latency.json.
# Extra overrides go through SARAS_SET, e.g. SARAS_SET="--set train.steps=800".
set -euo pipefail
OUT=${1:-runs/saras}
mkdir -p "$OUT"
python -c "import jax; print('devices:', jax.devices())"
# shellcheck disable=SC2086
jspartan train --config configs/saras.py:results --workdir "$OUT" ${SARAS_SET:-} 2>&1 | tee "$OUT/train.log"
python - "$OUT" <<'PY'
import json, sys
from jspartan.config import load_config
from training.saras import streaming_latency
out = sys.argv[1]
lat = streaming_latency(load_config("configs/saras.py:results"), out)
json.dump(lat, open(f"{out}/latency.json", "w"), indent=1)
print("latency", lat)
r = json.load(open(f"{out}/results.json"))
print("seconds", r["seconds"])
for name, row in r["rows"].items():
    for sel in ("val_selected", "test_selected"):
        m, s = row[sel]["mean"], row[sel]["std"]
        print(f"{name:>16} {sel:>13}: acc {m['accuracy']:.2f}+-{s['accuracy']:.2f} "
              f"edit {m['edit']:.2f}+-{s['edit']:.2f} F1@10 {m['F1@10']:.2f} F1@50 {m['F1@50']:.2f}")
PY
