"""Trained weights as safetensors files, and the ones shipped inside the package.

A weights file holds the variables of one network (``params``, ``batch_stats``,
…) flattened to ``"params/resnet/conv_init/kernel"``-style names, plus
metadata: the format tag, the network ``kind`` and the full config it was
trained with (``config``, JSON), so a loader rebuilds the same network
without any other file. :func:`save` writes atomically (temporary file,
rename); :func:`load` returns exactly the arrays that were saved.

Shipped weights live next to this module (``jspartan/weights/<kind>.safetensors``,
package data): ``spartan`` (the unified SPARTAN network) and ``edskresnet``
(the EdSkResNet kept as the median LOSO model), and ``spartan_eval.npz``, the evaluation
set they are scored on (:mod:`jspartan.data.evalset`: the held-out test episodes of the
dataset the unified network was trained on, 1 Hz states and labels; the ``spartan``
file's ``info`` holds the causal phase filter calibrated on its training episodes,
:mod:`jspartan.models.phase_filter`). ``jspartan eval`` and
``jspartan closed-loop --perception model`` fall back to them when no
workdir is given; :func:`load_shipped` names the fix when they are absent.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import ml_collections
import numpy as np

from common.errors import UserError
from jspartan import files

FORMAT = "jspartan-weights/1"
KINDS = ("spartan", "edskresnet")
# What the shipped files (both networks and the evaluation set) may weigh together.
PACKAGE_LIMIT_BYTES = 25 * 2**20
_SEP = "/"


@dataclass(frozen=True)
class Weights:
    """variables: nested dict of numpy arrays; config: the training config; kind: a KINDS name."""

    variables: dict
    config: ml_collections.ConfigDict
    kind: str
    info: dict


def _flatten(tree: Any, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for k, v in tree.items():
        name = f"{prefix}{_SEP}{k}" if prefix else str(k)
        if _SEP in str(k):
            raise ValueError(f"variable name {k!r} contains {_SEP!r}")
        if hasattr(v, "items"):
            out.update(_flatten(v, name))
        else:
            out[name] = np.ascontiguousarray(np.asarray(v))
    return out


def _unflatten(flat: dict[str, np.ndarray]) -> dict:
    tree: dict = {}
    for name, v in flat.items():
        node = tree
        *parents, leaf = name.split(_SEP)
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = v
    return tree


def save(
    path: str,
    variables: dict,
    config: ml_collections.ConfigDict,
    kind: str,
    info=None,
    storage: str = "exact",
):
    """Writes ``variables`` of a ``kind`` network trained with ``config`` to ``path``.

    ``storage``: ``"exact"`` keeps every array's dtype; ``"float16"`` stores float32
    arrays as float16 (half the file: the shipped weights), which :func:`load` casts back
    to float32 (relative rounding error <= 2**-11 per value; values below 6e-5 lose more).
    """
    from safetensors.numpy import (
        save as st_save,  # optional at import: safetensors, only to write weights
    )

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    meta = {
        "format": FORMAT,
        "kind": kind,
        "config": config.to_json(sort_keys=True),
        "info": json.dumps(info or {}, sort_keys=True),
    }
    flat = _flatten(variables)
    if storage == "float16":
        cast = sorted(k for k, v in flat.items() if v.dtype == np.float32)
        flat = {k: v.astype(np.float16) if k in cast else v for k, v in flat.items()}
        meta["float32_as_float16"] = json.dumps(cast)
    elif storage != "exact":
        raise ValueError(f"storage must be 'exact' or 'float16', got {storage!r}")
    data = st_save(flat, metadata=meta)
    files.atomic_write_bytes(path, data)


def load(path: str) -> Weights:
    """The :class:`Weights` saved at ``path`` (arrays stored as float16 by ``storage=
    "float16"`` come back as float32); a file of another format is refused."""
    from safetensors import safe_open  # only to read weights

    if not os.path.exists(path):
        raise UserError(f"no weights file at '{path}': check the path")
    try:
        with safe_open(path, framework="numpy") as f:
            meta = f.metadata() or {}
            flat = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types for a bad header
        raise UserError(f"'{path}' is not a safetensors file ({e}): check the path") from e
    if meta.get("format") != FORMAT:
        raise UserError(
            f"'{path}' is not a jspartan weights file (format {meta.get('format')!r}): "
            f"write it with jspartan.weights.save"
        )
    for k in json.loads(meta.get("float32_as_float16", "[]")):
        flat[k] = flat[k].astype(np.float32)
    config = ml_collections.ConfigDict(json.loads(meta["config"]))
    return Weights(_unflatten(flat), config, meta["kind"], json.loads(meta.get("info", "{}")))


def shipped_path(kind: str) -> str:
    """Where the package keeps the shipped weights of ``kind``."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), f"{kind}.safetensors")


def shipped_eval_path() -> str:
    """Where the package keeps the shipped evaluation set (:mod:`jspartan.data.evalset`)."""
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "spartan_eval.npz")


def load_shipped(kind: str, hint: str = "") -> Weights:
    """The shipped weights of ``kind``; a one-line UserError naming the fix when absent."""
    path = shipped_path(kind)
    if not os.path.exists(path):
        raise UserError(
            f"no shipped {kind} weights in this install ({path} is missing): "
            + (
                hint
                or "train them with `jspartan results --scale cpu --out DIR` and pass its workdir"
            )
        )
    w = load(path)
    if w.kind != kind:
        raise UserError(f"'{path}' holds {w.kind} weights, not {kind}: reinstall jspartan")
    return w
