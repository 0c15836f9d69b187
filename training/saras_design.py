"""SARAS design experiments: each ED-TCN and image-row design choice against its alternatives.

``python -m training.saras_design --data DIR --workdir WD [--config configs/saras.py:cpu]
[--folds N] [--part frames|tcn|all]`` trains, on the recordings of ``DIR`` (a
``jspartan generate --task saras`` dataset) and the first ``N`` leave-one-sample-out folds:

* ``frames``: the image rows (ResNet, sResNet) with the image pooling and MHI threshold of
  the project before (global average pooling, threshold 0.05) and now (spatial pooling,
  0.12), each alone;
* ``tcn``: the skResNet (``--stage1 kClass``: the kinematics-only network, which needs no
  rendered frames) once, then the temporal stage on its frozen features under each design
  of :data:`TCN_DESIGNS` (the default, the encoder-decoder as first coded, and the default
  with one choice reverted at a time).

It prints one markdown table (validation-selected LOSO means: accuracy, edit, F1@10) and
writes ``WD/design.json``. The tables in docs/RESULTS.md come from this command.
"""

from __future__ import annotations

import argparse
import json
import os
import time

# (name, model overrides, train overrides) of the temporal stage; the first is the default.
TCN_DESIGNS = (
    ("default: residual dilated k=3 x5, validity, noise+drop, late weight", {}, {}),
    (
        "encoder-decoder k=60 as first coded (replacing, step 0 repeated, no noise)",
        {"tcn_type": "ed", "tcn_kernel": 60, "tcn_residual": False, "tcn_valid": False},
        {"tcn_feat_noise": 0.0, "tcn_feat_drop": 0.0, "tcn_late_power": 0.0},
    ),
    (
        "encoder-decoder k=9 (replacing, step 0 repeated, no noise)",
        {"tcn_type": "ed", "tcn_kernel": 9, "tcn_residual": False, "tcn_valid": False},
        {"tcn_feat_noise": 0.0, "tcn_feat_drop": 0.0, "tcn_late_power": 0.0},
    ),
    ("default, not residual (replaces the frame classifier)", {"tcn_residual": False}, {}),
    ("default, step 0 repeated (no validity channel)", {"tcn_valid": False}, {}),
    ("default, no feature noise or dropout", {}, {"tcn_feat_noise": 0.0, "tcn_feat_drop": 0.0}),
    (
        "default, stronger feature noise (1.0, drop 0.3)",
        {},
        {"tcn_feat_noise": 1.0, "tcn_feat_drop": 0.3},
    ),
    ("default, uniform loss over positions", {}, {"tcn_late_power": 0.0}),
    ("default, no class weighting", {}, {"class_weight": "none"}),
    ("default, 3 levels (15 steps of context)", {"tcn_levels": 3}, {}),
    ("default, 7 levels (255 steps)", {"tcn_levels": 7}, {}),
    ("default, lr 3e-4", {}, {"tcn_lr": 3e-4}),
    ("default, cosine schedule", {}, {"tcn_schedule": "cosine"}),
    ("default, accuracy-first selection", {}, {"select_by": "accuracy"}),
    ("default, no reload_best", {}, {"reload_best": False}),
    (
        "default, accuracy-first selection, no reload_best",
        {},
        {"select_by": "accuracy", "reload_best": False},
    ),
)
# (name, variant, model overrides) of the image rows.
FRAME_DESIGNS = (
    ("ResNet, spatial pooling", "ResNet", {}),
    ("ResNet, global average pooling", "ResNet", {"image_pool": "gap"}),
    ("sResNet, spatial pooling, MHI threshold 0.12", "sResNet", {}),
    ("sResNet, global average pooling", "sResNet", {"image_pool": "gap"}),
    ("sResNet, MHI threshold 0.05", "sResNet", {"mhi_threshold": 0.05}),
    ("kClass", "kClass", {}),
)


def _with(cfg, model=None, train=None):
    c = cfg.copy_and_resolve_references()
    for k, v in (model or {}).items():
        setattr(c.model, k, v)
    for k, v in (train or {}).items():
        setattr(c.train, k, v)
    return c


def _row(sel, folds, truths, data, seconds):
    from training.saras import _summary

    m = _summary(sel, folds, truths, data)["val_selected"]["mean"]
    return {k: float(m[k]) for k in ("accuracy", "edit", "F1@10")} | {"seconds": seconds}


def main(argv=None) -> int:
    from common.errors import UserError
    from jspartan.config import load_config
    from jspartan.data import dataset as D
    from training import saras as TS
    from training.saras_data import folds as make_folds
    from training.saras_data import load_recordings, stack_recordings

    p = argparse.ArgumentParser(prog="python -m training.saras_design", description=__doc__)
    p.add_argument("--data", required=True, help="a SARAS dataset directory")
    p.add_argument("--workdir", required=True, help="frame cache and design.json go here")
    p.add_argument("--config", default="configs/saras.py:cpu")
    p.add_argument("--folds", type=int, default=5, help="first N LOSO folds (0: all)")
    p.add_argument("--part", choices=("frames", "tcn", "all"), default="all")
    p.add_argument(
        "--designs",
        default="",
        help="comma-separated indices into TCN_DESIGNS to run, in that order (default: all)",
    )
    p.add_argument(
        "--stage1",
        choices=("skResNet", "kClass"),
        default="skResNet",
        help="frame network under the temporal designs (kClass: kinematics only, no images)",
    )
    a = p.parse_args(argv)
    if D.read_manifest(a.data) is None:
        raise UserError(f"--data '{a.data}' is not a dataset: make one with `jspartan generate`")
    cfg = load_config(a.config, [])
    cfg.train.dataset, cfg.train.folds = a.data, a.folds
    os.makedirs(a.workdir, exist_ok=True)
    recs = load_recordings(cfg, a.workdir)
    truths = [r["action"] for r in recs]
    folds = make_folds(len(recs), cfg.train)
    out, lines = {"folds": len(folds), "config": a.config, "rows": {}}, []
    stacks = {}

    def data_for(c):
        thr = float(c.model.mhi_threshold)
        if thr not in stacks:
            stacks[thr] = stack_recordings(recs, c.model)
        return stacks[thr]

    def report(name, row):
        out["rows"][name] = row
        line = f"| {name} | {row['accuracy']:.1f} | {row['edit']:.1f} | {row['F1@10']:.1f} |"
        lines.append(line)
        print(line, flush=True)

    quiet = lambda *_: None  # noqa: E731
    if a.part in ("frames", "all"):
        for name, variant, over in FRAME_DESIGNS:
            c = _with(cfg, over)
            t0 = time.time()
            sel, _, _ = TS.train_frame_model(variant, c, data_for(c), folds, truths, quiet)
            report(name, _row(sel, folds, truths, data_for(c), time.time() - t0))
    if a.part in ("tcn", "all"):
        data = data_for(cfg)
        t0 = time.time()
        sel, stage1, model1 = TS.train_frame_model(a.stage1, cfg, data, folds, truths, quiet)
        report(f"{a.stage1} (stage 1)", _row(sel, folds, truths, data, time.time() - t0))
        feats = TS.stage1_features(cfg, data, stage1, model1)
        pick = [int(i) for i in a.designs.split(",") if i.strip()] or range(len(TCN_DESIGNS))
        for name, mo, tr in (TCN_DESIGNS[i] for i in pick):
            c = _with(cfg, mo, tr)
            t0 = time.time()
            sel, _ = TS.train_tcn(c, data, folds, truths, stage1, model1, 0, quiet, feats)
            report(name, _row(sel, folds, truths, data, time.time() - t0))
    with open(os.path.join(a.workdir, "design.json"), "w") as f:
        json.dump(out, f, indent=1)
    print("\n| design | accuracy | edit | F1@10 |\n|---|---|---|---|\n" + "\n".join(lines))
    return 0


if __name__ == "__main__":
    import sys

    from common.errors import UserError

    try:
        sys.exit(main())
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
