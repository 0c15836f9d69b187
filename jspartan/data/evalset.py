"""A small evaluation set in one file: the 1 Hz states and labels of a few episodes.

Evaluation reads an episode at its label rate only (:mod:`training.evaluate`: frames
0, s, 2s, ... rendered with the nominal camera), so those frames' stored states
(``ring_pos``, ``ring_quat``, ``tip``, ``grip``) and labels (``phase``, ``verb``,
``target``) are all a network's score needs: about 70 kB per six-minute episode,
against ~1 MB for the 10 Hz episode file. The package ships one
(``jspartan/weights/spartan_eval.npz``: the default dataset's paper-split test episodes,
held out from the shipped network's training), which ``jspartan eval`` without
``--workdir``/``--data`` and ``jspartan demo`` render and score.

File: one ``.npz`` with ``ep{k}_{field}`` arrays for k = 0..n-1 and ``meta`` (JSON:
format tag, source episode indices and users, label rate, the source dataset's config
digest). Scoring an episode from it gives exactly the metrics of scoring it from its
dataset (``tests/test_evalset.py``).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
import zlib

import numpy as np

from common.errors import UserError
from jspartan import files
from jspartan.data import dataset as D
from jspartan.data.labels import label_stride
from jspartan.data.windows import LABEL_FIELDS, STATE_FIELDS, label_frames

FORMAT = "jspartan-evalset/1"


def write(path: str, root: str, indices) -> dict:
    """Writes the 1 Hz frames of dataset ``root``'s episodes ``indices`` to ``path``;
    returns the metadata stored with them."""
    manifest = D.read_manifest(root)  # any listed episodes: the dataset may be partial
    if manifest is None:
        raise UserError(f"'{root}' is not a jspartan dataset (no manifest.json): check the path")
    by_index = {int(e["index"]): e for e in manifest["episodes"]}
    missing = [int(i) for i in indices if int(i) not in by_index]
    if missing or not len(indices):
        raise UserError(f"dataset '{root}' has no episodes {missing or list(indices)}: pick others")
    fps, label_hz = float(manifest["fps"]), float(manifest["label_hz"])
    stride = label_stride(fps, label_hz)
    arrays = {}
    for k, i in enumerate(indices):
        ep = D.read_episode(root, int(i))
        idx = label_frames(len(ep["phase"]), stride)
        arrays.update({f"ep{k}_{f}": np.asarray(ep[f][idx], np.float32) for f in STATE_FIELDS})
        arrays.update({f"ep{k}_{f}": np.asarray(ep[f][idx], np.int16) for f in LABEL_FIELDS})
    config = json.dumps(manifest.get("config"), sort_keys=True)
    meta = {
        "format": FORMAT,
        "source": os.path.basename(os.path.normpath(root)),
        "episodes": [int(i) for i in indices],
        "users": [int(by_index[int(i)]["user"]) for i in indices],
        "label_hz": label_hz,
        "config_sha256": hashlib.sha256(config.encode()).hexdigest(),
    }
    _save(path, meta, arrays)
    return meta


def _save(path: str, meta: dict, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    files.atomic_write_bytes(path, buf.getvalue())


def write_subset(path: str, es: dict, n_episodes: int, n_frames: int) -> None:
    """Writes the first ``n_frames`` frames of the first ``n_episodes`` episodes of a
    :func:`read` result ``es`` as an evaluation set (a quick check of the scoring path)."""
    eps = es["episodes"][:n_episodes]
    arrays = {}
    for k, ep in enumerate(eps):
        arrays.update({f"ep{k}_{f}": ep[f][:n_frames] for f in STATE_FIELDS + LABEL_FIELDS})
    meta = dict(es["meta"], episodes=[e["index"] for e in eps])
    meta["users"] = es["meta"]["users"][:n_episodes]
    _save(path, meta, arrays)


def read(path: str) -> dict:
    """``{"meta": dict, "episodes": [dict of arrays + "index"]}`` of an evaluation set file;
    a missing or foreign file is a one-line UserError."""
    if not os.path.isfile(path):
        raise UserError(f"no evaluation set at '{path}': check the path or reinstall jspartan")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(str(data.pop("meta")))
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        raise UserError(
            f"'{path}' is not an evaluation set ({type(e).__name__}): check the path"
        ) from e
    if meta.get("format") != FORMAT:
        raise UserError(
            f"'{path}' is not a jspartan evaluation set (format {meta.get('format')!r}): "
            "write it with jspartan.data.evalset.write"
        )
    episodes = []
    for k, i in enumerate(meta["episodes"]):
        ep = {f: data[f"ep{k}_{f}"].astype(np.float32) for f in STATE_FIELDS}
        ep.update({f: data[f"ep{k}_{f}"].astype(np.int32) for f in LABEL_FIELDS})
        ep["index"] = int(i)
        episodes.append(ep)
    return {"meta": meta, "episodes": episodes}
