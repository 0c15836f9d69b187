"""SARAS recordings as training arrays: loading, kinematics, LOSO folds, index tables.

The data half of :mod:`training.saras`: recordings rendered once under their
own randomised light and camera (cached in ``WORKDIR``), the motion history
image and kinematic windows of every frame, the leave-one-sample-out folds and
the padded frame-index tables the vmapped fold trainers gather from.
"""

from __future__ import annotations

import hashlib
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from common.errors import UserError
from jspartan.data import dataset as D
from jspartan.data.generate import generate
from jspartan.data.kinematics import kinematics_of
from jspartan.models.mhi import grayscale, motion_history
from sims import saras_task as T


# ----------------------------------------------------------------------------- data
def load_recordings(cfg, workdir: str) -> list[dict]:
    """Episodes of the config's dataset with rendered frames (cached in ``workdir``)."""
    root = cfg.train.dataset or os.path.join(workdir, "data")
    if D.read_manifest(root) is None or not cfg.train.dataset:
        generate(cfg, root, progress=False)
    m = D.open_dataset(root)
    if m.get("task") != "saras":
        raise UserError(
            f"dataset '{root}' is a {m.get('task')} dataset: point train.dataset at a saras one"
        )
    h, w = (int(v) for v in cfg.model.image_size)
    key = json.dumps(
        [[e["sha256"] for e in m["episodes"]], cfg.render.to_dict(), h, w], sort_keys=True
    )
    cache = os.path.join(workdir, f"frames_{hashlib.sha256(key.encode()).hexdigest()[:12]}.npz")
    cached = dict(np.load(cache)) if os.path.exists(cache) else {}
    recs = []
    for e in m["episodes"]:
        ep = D.read_episode(root, e["index"])
        name = f"ep{e['index']}"
        if name not in cached:
            cached[name] = T.render_episode(ep, cfg.render, h, w)
        recs.append(
            {
                "frames": cached[name],
                "kin": kinematics_of(ep),
                "action": ep["action"].astype(np.int32),
                "index": e["index"],
                "colour": int(T.scalar(ep["colour"])),
            }
        )
    if not os.path.exists(cache):  # temporary name + rename: a killed run leaves no half file
        os.makedirs(workdir, exist_ok=True)
        tmp = cache + ".tmp.npz"
        np.savez(tmp, **cached)
        os.replace(tmp, cache)
    return recs


def stack_recordings(recs, mcfg):
    """Flattened device arrays over all frames plus per-recording offsets."""
    lens = np.array([len(r["action"]) for r in recs])
    start = np.concatenate([[0], np.cumsum(lens)[:-1]])
    lk, lm = int(mcfg.kin_window), int(mcfg.mhi_window)
    thr = float(mcfg.mhi_threshold)
    mhi_fn = jax.jit(
        lambda f: motion_history(grayscale(f.astype(jnp.float32) / 255.0)[None], lm, thr)[0]
    )
    mhis, kwin = [], []
    for r in recs:
        mhis.append(np.asarray(mhi_fn(jnp.asarray(r["frames"]))).astype(np.float16))
        t = np.arange(len(r["kin"]))[:, None] - lk + 1 + np.arange(lk)
        kwin.append(r["kin"][np.clip(t, 0, None)])
    return {
        "frames": jnp.asarray(np.concatenate([r["frames"] for r in recs])),
        "mhi": jnp.asarray(np.concatenate(mhis)),
        "kin": jnp.asarray(np.concatenate(kwin)),
        "label": jnp.asarray(np.concatenate([r["action"] for r in recs])),
        "start": start,
        "lens": lens,
    }


def folds(n_rec: int, tcfg):
    """(test rec, selection rec, training recs) per fold."""
    k = int(tcfg.folds) or n_rec
    if tcfg.select_on not in ("val", "test"):
        raise UserError(f"train.select_on must be 'val' or 'test', got {tcfg.select_on!r}")
    if tcfg.select_on == "val" and n_rec < 3:
        raise UserError("train.select_on='val' needs >= 3 recordings: add episodes or use 'test'")
    out = []
    for f in range(min(k, n_rec)):
        val = (f + 1) % n_rec if tcfg.select_on == "val" else f
        out.append((f, val, [r for r in range(n_rec) if r not in (f, val)]))
    return out


def index_table(rows, data):
    """Padded frame-index table (F, N) plus lengths (F,) of each fold's row of recordings."""
    idx = [
        np.concatenate(
            [np.arange(data["start"][r], data["start"][r] + data["lens"][r]) for r in row]
        )
        for row in rows
    ]
    n = max(len(i) for i in idx)
    return jnp.asarray(np.stack([np.resize(i, n) for i in idx])), jnp.asarray([len(i) for i in idx])


def eval_table(folds, data):
    """(F, 2, Tmax) frame indices of each fold's [test, selection] recording, padded."""
    tmax = int(data["lens"].max())
    tab = np.zeros((len(folds), 2, tmax), np.int32)
    for f, (te, va, _) in enumerate(folds):
        for j, r in enumerate((te, va)):
            tab[f, j] = data["start"][r] + np.minimum(np.arange(tmax), data["lens"][r] - 1)
    return tab


def shifted(labels: np.ndarray, shift: int) -> np.ndarray:
    """Look-ahead targets: ``labels[min(t + shift, T - 1)]``."""
    return labels[np.minimum(np.arange(len(labels)) + shift, len(labels) - 1)]
