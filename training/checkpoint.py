"""Workdir bookkeeping: the config guard and Orbax checkpoints.

A workdir belongs to one config: ``config.json`` is written on first use and a
later ``train`` with another config (or another dataset) is refused with a
:class:`~common.errors.UserError` instead of mixing two runs. Checkpoints
are Orbax's: each is written to a temporary directory and renamed when
complete, so a run killed at any moment leaves only whole checkpoints, and
``train`` on the same workdir resumes from the latest. A checkpoint that cannot
be read (a damaged disk, a truncated copy) is reported by name and skipped: the
run resumes from the newest intact one, and training sets the damaged one aside
in ``checkpoints-damaged/`` so that its step can be saved again.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys

import jax
import ml_collections
import orbax.checkpoint as ocp

from common.errors import UserError
from jspartan import files
from jspartan.config import config_fingerprint
from jspartan.files import atomic_write_bytes

CONFIG = "config.json"
CHECKPOINTS = "checkpoints"
DAMAGED = "checkpoints-damaged"


def dataset_fingerprint(manifest: dict) -> str:
    """Hash of a dataset's config and episode checksums."""
    key = json.dumps(
        [manifest.get("config"), [e["sha256"] for e in manifest["episodes"]]], sort_keys=True
    )
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def _record(cfg: ml_collections.ConfigDict, data: str, manifest: dict | None) -> dict:
    return {
        "fingerprint": config_fingerprint(cfg),
        "dataset": None if manifest is None else dataset_fingerprint(manifest),
        "data": os.path.abspath(data),
        "config": json.loads(cfg.to_json(sort_keys=True)),
    }


def _read_json(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            rec = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(
            f"'{path}' is not a readable workdir record ({type(e).__name__}): choose a new --workdir"
        ) from e
    if not isinstance(rec, dict) or not isinstance(rec.get("config"), dict):
        raise UserError(f"'{path}' is not a jspartan workdir record: choose a new --workdir")
    return rec


def check_workdir(
    workdir: str, cfg: ml_collections.ConfigDict, data: str, manifest: dict | None
) -> bool:
    """Checks that ``workdir`` can hold this run, writing nothing; True when it is new.

    ``manifest`` None: the dataset is not known yet (it will be generated in the
    workdir), so only the config is compared.
    """
    files.check_output_dir(workdir, "--workdir")
    path = os.path.join(workdir, CONFIG)
    record = _record(cfg, data, manifest)
    if os.path.exists(path):
        old = _read_json(path)
        if old.get("fingerprint") != record["fingerprint"]:
            oc = old.get("config", {})
            raise UserError(
                f"workdir '{workdir}' holds a run of another config "
                f"({oc.get('variant')}, model {oc.get('model', {}).get('name')}): "
                "choose a new --workdir or delete it"
            )
        if manifest is not None and old.get("dataset") != record["dataset"]:
            raise UserError(
                f"workdir '{workdir}' was trained on another dataset ({old.get('data')}): "
                "pass that --data or choose a new --workdir"
            )
        return False
    # ``data/`` is the dataset `train` generates into a new workdir when --data is omitted.
    extra = (
        [n for n in os.listdir(workdir) if not n.startswith(".") and n != "data"]
        if os.path.isdir(workdir)
        else []
    )
    if extra:
        raise UserError(f"'{workdir}' exists and is not a jspartan workdir: choose a new --workdir")
    return True


def claim_workdir(workdir: str, cfg: ml_collections.ConfigDict, data: str, manifest: dict) -> bool:
    """Writes or checks ``workdir/config.json``; returns True when the workdir is new."""
    if not check_workdir(workdir, cfg, data, manifest):
        return False
    record = _record(cfg, data, manifest)
    atomic_write_bytes(
        os.path.join(workdir, CONFIG), json.dumps(record, indent=1, sort_keys=True).encode()
    )
    return True


def read_workdir(workdir: str) -> dict:
    """The record written by :func:`claim_workdir` (config, dataset, data path)."""
    path = os.path.join(workdir, CONFIG)
    if not os.path.isfile(path):
        raise UserError(
            f"--workdir '{workdir}' is not a training workdir (no {CONFIG}): run `jspartan train` first"
        )
    return _read_json(path)


def has_checkpoint(workdir: str) -> bool:
    """Whether ``workdir/checkpoints`` holds any step (checked before a manager creates it)."""
    folder = os.path.join(workdir, CHECKPOINTS)
    return os.path.isdir(folder) and any(n.isdigit() for n in os.listdir(folder))


def manager(workdir: str, every: int, keep: int) -> ocp.CheckpointManager:
    """A synchronous manager saving every ``every`` steps, keeping the last ``keep``."""
    opts = ocp.CheckpointManagerOptions(
        save_interval_steps=max(1, int(every)),
        max_to_keep=max(1, int(keep)),
        enable_async_checkpointing=False,
        create=True,
    )
    return ocp.CheckpointManager(os.path.abspath(os.path.join(workdir, CHECKPOINTS)), options=opts)


def save(mgr: ocp.CheckpointManager, step: int, state, force: bool = False) -> bool:
    saved = mgr.save(step, args=ocp.args.StandardSave(state), force=force)
    mgr.wait_until_finished()
    return saved


def _set_aside(mgr: ocp.CheckpointManager, step: int) -> str:
    """Moves the damaged checkpoint ``step`` to ``checkpoints-damaged/`` (a free name)."""
    src = os.path.join(str(mgr.directory), str(step))
    dest_dir = os.path.join(os.path.dirname(str(mgr.directory)), DAMAGED)
    os.makedirs(dest_dir, exist_ok=True)
    dest, n = os.path.join(dest_dir, str(step)), 1
    while os.path.exists(dest):
        dest, n = os.path.join(dest_dir, f"{step}.{n}"), n + 1
    os.replace(src, dest)
    mgr.reload()
    return dest


def restore(mgr: ocp.CheckpointManager, template, step: int | None = None, set_aside=False):
    """The checkpoint at ``step`` (newest intact when None) laid out like ``template``.

    Returns None when there is no checkpoint. A checkpoint that fails to restore is
    reported on stderr by name and the next older one is tried; once one restores,
    the damaged newer ones are moved to ``checkpoints-damaged/`` when ``set_aside``.
    When none can be read, a UserError and nothing is moved.
    """
    steps = sorted(mgr.all_steps(), reverse=True) if step is None else [step]
    if not steps:
        return None
    abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, template)
    damaged = []
    for s in steps:
        try:
            state = mgr.restore(s, args=ocp.args.StandardRestore(abstract))
        except Exception as e:  # noqa: BLE001 - Orbax, TensorStore and OS errors alike
            path = os.path.join(str(mgr.directory), str(s))
            print(
                f"jspartan: warning: checkpoint '{path}' cannot be read ({type(e).__name__}): "
                "trying the previous one",
                file=sys.stderr,
            )
            damaged.append(s)
            continue
        for d in damaged if set_aside else []:
            print(f"jspartan: damaged checkpoint moved to {_set_aside(mgr, d)}", file=sys.stderr)
        return state
    raise UserError(
        f"no readable checkpoint in '{mgr.directory}' (tried steps {steps}): delete the folder "
        "to train from scratch"
    )
