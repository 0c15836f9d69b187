"""``jspartan train --config configs/<task>.py[:variant] --workdir W [--data DIR]``.

Dispatches on ``cfg.task``: ``spartan`` runs :func:`training.spartan.train_and_evaluate`,
``saras`` runs ``training.saras.train_and_evaluate(cfg, workdir)``. Re-running on
the same workdir resumes from its last checkpoint; a workdir of another
config is refused.
"""

from __future__ import annotations

import importlib
import json
import os

from common.errors import UserError
from jspartan.config import load_config

# A command module: `jspartan` imports it to build the parser, so jax and the computing
# modules (heavy: seconds to import) are imported inside the functions that run the
# command, and `--help` stays fast.

TRAINERS = {"spartan": "training.spartan", "saras": "training.saras"}


def add_arguments(p) -> None:
    p.add_argument(
        "--config", default="spartan", help="configs/<task>.py[:variant] or spartan[:variant]"
    )
    p.add_argument("--workdir", required=True, help="checkpoints, logs and eval.json go here")
    p.add_argument(
        "--data",
        default=None,
        help="dataset directory (SPARTAN; default: generate one in WORKDIR/data)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override, e.g. --set train.seed=1 (repeatable)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the final metrics as JSON")


def check_spartan_run(cfg, workdir: str, data: str | None) -> None:
    """Every check of a SPARTAN run that can fail on the user's input, before anything is written."""
    from jspartan.data import dataset as D
    from jspartan.data import splits as S
    from training import checkpoint as ckpt

    manifest = None
    if data is not None:
        manifest = D.open_dataset(data)
        if manifest.get("task") != "spartan":
            raise UserError(
                f"--data '{data}' is a {manifest.get('task')} dataset: pass a SPARTAN one"
            )
        tc = cfg.train  # a split the dataset cannot give
        S.make_split(manifest, tc.split, tc.split_seed, n_users_out=tc.n_users_out)
    ckpt.check_workdir(workdir, cfg, data or os.path.join(workdir, "data"), manifest)


def run(args) -> int:
    cfg = load_config(args.config, args.set)
    task = cfg.get("task")
    if task not in TRAINERS:
        raise UserError(
            f"config '{args.config}' has task '{task}': `jspartan train` knows "
            f"{', '.join(TRAINERS)}"
        )
    mod = importlib.import_module(TRAINERS[task])
    if task == "spartan":
        check_spartan_run(cfg, args.workdir, args.data)
        result = mod.train_and_evaluate(cfg, args.workdir, args.data, progress=not args.quiet)
    else:
        if args.data is not None:
            raise UserError("--data is for SPARTAN configs; SARAS configs name their data")
        result = mod.train_and_evaluate(cfg, args.workdir)
    if args.json:
        print(json.dumps(result, sort_keys=True, default=str))
    elif isinstance(result, dict):
        keys = ("phase_accuracy", "ant_wMAE", "mAP_vt", "mAP_ivt")
        print("  ".join(f"{k}={result[k]:.4f}" for k in keys if isinstance(result.get(k), float)))
    return 0
