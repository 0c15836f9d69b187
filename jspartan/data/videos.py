"""Your own recordings: a video file plus an annotation CSV, as a jspartan episode.

``convert(video, labels_csv, out, index)`` reads the video (any format imageio/ffmpeg
reads), resizes the frames, aligns the annotations and writes
``out/episodes/ep_XXXXX.npz`` plus ``out/manifest.json`` (task ``spartan-video``),
with the same label fields and ids as simulated episodes, so the metrics and the
label tools apply unchanged. ``load_episode(out, index)`` reads one back.

Annotation CSV (one row per annotated time, any rate; header required)::

    time_s,phase,left_verb,left_target,right_verb,right_target
    0.0,0,reach,red_ring,idle,
    1.0,0,grasp,red_ring,reach,left_arm

- ``time_s``: seconds from the video start (or ``frame``: a frame index).
- ``phase``: 0-5 (``sims.vocab.PHASES``).
- ``*_verb``: ``reach``, ``grasp``, ``release`` or ``idle`` (empty = idle).
- ``*_target``: a name of ``sims.vocab.TARGETS`` (``red_ring`` ... ``right_arm``);
  empty when the verb is idle.
Each video frame takes the label of the latest annotation row at or before it
(annotations at 1 Hz, as in SPARTAN, label every frame of the following second).
"""

from __future__ import annotations

import csv
import json
import os

import numpy as np

from jspartan.data import dataset as D
from jspartan.errors import UserError
from sims import vocab

COLUMNS = ("phase", "left_verb", "left_target", "right_verb", "right_target")


def read_annotations(path: str) -> dict:
    """The CSV as arrays: ``time`` (or ``frame``), phase, verb (N, 2), target (N, 2)."""
    if not os.path.exists(path):
        raise UserError(f"annotation file '{path}' not found: pass the CSV next to the video")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise UserError(f"annotation file '{path}' has no rows: add a header and one row per label")
    cols = set(rows[0])
    if not ({"time_s", "frame"} & cols) or not set(COLUMNS) <= cols:
        raise UserError(
            f"annotation file '{path}' needs columns time_s (or frame), {', '.join(COLUMNS)}; "
            f"it has {', '.join(sorted(cols))}"
        )
    verbs = {v: i for i, v in enumerate(vocab.VERBS)} | {
        "idle": vocab.NULL_VERB,
        "": vocab.NULL_VERB,
    }
    targets = {t: i for i, t in enumerate(vocab.TARGETS)} | {"": vocab.NULL_TARGET}
    key = "time_s" if "time_s" in cols else "frame"
    t, ph, vb, tg = [], [], [], []
    for n, r in enumerate(rows, start=2):
        try:
            t.append(float(r[key]))
            p = int(r["phase"])
            v = [verbs[r[f"{a}_verb"].strip()] for a in ("left", "right")]
            g = [targets[r[f"{a}_target"].strip()] for a in ("left", "right")]
        except (KeyError, ValueError) as e:
            raise UserError(
                f"{path} line {n}: bad value ({e}); see the column rules in jspartan.data.videos"
            ) from e
        if not 0 <= p < vocab.N_PHASES:
            raise UserError(f"{path} line {n}: phase {p} is not in 0..{vocab.N_PHASES - 1}")
        g = [vocab.NULL_TARGET if vv == vocab.NULL_VERB else gg for vv, gg in zip(v, g)]
        ph.append(p)
        vb.append(v)
        tg.append(g)
    order = np.argsort(t, kind="stable")
    return {
        key: np.asarray(t)[order],
        "phase": np.asarray(ph, np.int8)[order],
        "verb": np.asarray(vb, np.int8)[order],
        "target": np.asarray(tg, np.int8)[order],
    }


def _read_video(path: str, size: int):
    import imageio.v2 as imageio

    if not os.path.exists(path):
        raise UserError(f"video '{path}' not found")
    try:
        reader = imageio.get_reader(path)
    except Exception as e:  # noqa: BLE001 - imageio raises many types
        raise UserError(f"cannot read video '{path}' ({e}): convert it to MP4 (H.264) first") from e
    fps = float(reader.get_meta_data().get("fps", 30.0))
    frames = []
    for im in reader:
        frames.append(_resize(np.asarray(im)[..., :3], size))
    reader.close()
    if not frames:
        raise UserError(f"video '{path}' has no frames")
    return np.stack(frames).astype(np.uint8), fps


def _resize(img: np.ndarray, size: int) -> np.ndarray:
    """Centre-crops to a square and resizes (area average, then nearest) to size x size."""
    h, w = img.shape[:2]
    s = min(h, w)
    img = img[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    idx = (np.arange(size) * s / size + s / size / 2).astype(int)
    return img[idx][:, idx]


def convert(video: str, labels_csv: str, out: str, index: int = 0, size: int = 128) -> dict:
    """Writes one recording as episode ``index`` of the video dataset ``out``; returns its entry."""
    ann = read_annotations(labels_csv)
    frames, fps = _read_video(video, size)
    n = len(frames)
    t_frame = np.arange(n) / fps if "time_s" in ann else np.arange(n, dtype=float)
    t_ann = ann["time_s"] if "time_s" in ann else ann["frame"]
    row = np.searchsorted(t_ann, t_frame + 1e-9, side="right") - 1
    if row[0] < 0:
        raise UserError(
            f"{labels_csv}: the first annotation starts after the video does; add a row at time 0"
        )
    arrays = {
        "frames": frames,
        "phase": ann["phase"][row],
        "verb": ann["verb"][row],
        "target": ann["target"][row],
        "user": np.int32(-1),
    }
    m = D.read_manifest(out)
    if m is not None and m.get("task") != "spartan-video":
        raise UserError(f"'{out}' holds a {m.get('task')} dataset: choose another --out")
    if m is not None and m.get("fps") != fps:
        raise UserError(
            f"'{out}' holds videos at {m.get('fps')} fps, this one is {fps}: use another --out"
        )
    m = m or {
        "format": D.FORMAT_VERSION,
        "task": "spartan-video",
        "fps": fps,
        "label_hz": fps,
        "image_size": size,
        "vocab": vocab.as_dict(),
        "episodes": [],
    }
    sha = D.write_episode(out, index, arrays)
    entry = {
        "index": index,
        "file": D.episode_name(index),
        "sha256": sha,
        "user": -1,
        "frames": n,
        "source": os.path.abspath(video),
        "labels": os.path.abspath(labels_csv),
    }
    m["episodes"] = sorted(
        [e for e in m["episodes"] if e["index"] != index] + [entry], key=lambda e: e["index"]
    )
    D.write_manifest(out, m)
    return entry


def load_episode(root: str, index: int) -> dict:
    """One converted recording: frames (T, S, S, 3) uint8 and per-frame labels."""
    m = D.open_dataset(root)
    if m.get("task") != "spartan-video":
        raise UserError(f"'{root}' is not a converted video dataset (task {m.get('task')})")
    return D.read_episode(root, index)


def add_arguments(p):
    p.add_argument("--video", required=True, help="video file (MP4, AVI, ...)")
    p.add_argument(
        "--labels", required=True, help="annotation CSV (columns: see jspartan.data.videos)"
    )
    p.add_argument("--out", required=True, help="dataset directory (created or extended)")
    p.add_argument("--index", type=int, default=0, help="episode index of this recording")
    p.add_argument("--size", type=int, default=128, help="frame size after centre crop")


def run(args):
    if args.size <= 0 or args.index < 0:
        raise UserError("--size must be positive and --index non-negative")
    print(json.dumps(convert(args.video, args.labels, args.out, args.index, args.size)))
    return 0
