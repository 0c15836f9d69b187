"""Workdir bookkeeping: the config guard and Orbax checkpoints.

A workdir belongs to one config: ``config.json`` is written on first use and a
later ``train`` with another config (or another dataset) is refused with a
:class:`~jspartan.errors.UserError` instead of mixing two runs. Checkpoints
are Orbax's: each is written to a temporary directory and renamed when
complete, so a run killed at any moment leaves only whole checkpoints, and
``train`` on the same workdir resumes from the latest.
"""

from __future__ import annotations

import json
import os

import jax
import ml_collections
import orbax.checkpoint as ocp

from jspartan.config import config_fingerprint
from jspartan.data.dataset import atomic_write_bytes
from jspartan.errors import UserError

CONFIG = "config.json"


def dataset_fingerprint(manifest: dict) -> str:
    """Hash of a dataset's config and episode checksums."""
    import hashlib

    key = json.dumps(
        [manifest.get("config"), [e["sha256"] for e in manifest["episodes"]]], sort_keys=True
    )
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def claim_workdir(workdir: str, cfg: ml_collections.ConfigDict, data: str, manifest: dict) -> bool:
    """Writes or checks ``workdir/config.json``; returns True when the workdir is new."""
    if os.path.exists(workdir) and not os.path.isdir(workdir):
        raise UserError(f"--workdir '{workdir}' is a file: choose a directory")
    path = os.path.join(workdir, CONFIG)
    record = {
        "fingerprint": config_fingerprint(cfg),
        "dataset": dataset_fingerprint(manifest),
        "data": os.path.abspath(data),
        "config": json.loads(cfg.to_json(sort_keys=True)),
    }
    if os.path.exists(path):
        with open(path) as f:
            old = json.load(f)
        if old.get("fingerprint") != record["fingerprint"]:
            raise UserError(
                f"workdir '{workdir}' holds a run of another config "
                f"({old.get('config', {}).get('variant')}, model {old.get('config', {}).get('model', {}).get('name')}): "
                "choose a new --workdir or delete it"
            )
        if old.get("dataset") != record["dataset"]:
            raise UserError(
                f"workdir '{workdir}' was trained on another dataset ({old.get('data')}): "
                "pass that --data or choose a new --workdir"
            )
        return False
    # ``data/`` is the dataset `train` generates into a new workdir when --data is omitted.
    extra = (
        [n for n in os.listdir(workdir) if not n.startswith(".") and n != "data"]
        if (os.path.isdir(workdir))
        else []
    )
    if extra:
        raise UserError(f"'{workdir}' exists and is not a jspartan workdir: choose a new --workdir")
    atomic_write_bytes(path, json.dumps(record, indent=1, sort_keys=True).encode())
    return True


def read_workdir(workdir: str) -> dict:
    """The record written by :func:`claim_workdir` (config, dataset, data path)."""
    path = os.path.join(workdir, CONFIG)
    if not os.path.exists(path):
        raise UserError(
            f"'{workdir}' is not a training workdir (no {CONFIG}): run `jspartan train` first"
        )
    with open(path) as f:
        return json.load(f)


def manager(workdir: str, every: int, keep: int) -> ocp.CheckpointManager:
    """A synchronous manager saving every ``every`` steps, keeping the last ``keep``."""
    opts = ocp.CheckpointManagerOptions(
        save_interval_steps=max(1, int(every)),
        max_to_keep=max(1, int(keep)),
        enable_async_checkpointing=False,
        create=True,
    )
    return ocp.CheckpointManager(
        os.path.abspath(os.path.join(workdir, "checkpoints")), options=opts
    )


def save(mgr: ocp.CheckpointManager, step: int, state, force: bool = False) -> bool:
    saved = mgr.save(step, args=ocp.args.StandardSave(state), force=force)
    mgr.wait_until_finished()
    return saved


def restore(mgr: ocp.CheckpointManager, template, step: int | None = None):
    """The checkpoint at ``step`` (latest when None) laid out like ``template``; None if none."""
    step = mgr.latest_step() if step is None else step
    if step is None:
        return None
    abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, template)
    return mgr.restore(step, args=ocp.args.StandardRestore(abstract))
