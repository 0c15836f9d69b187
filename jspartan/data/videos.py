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
Times must be finite, non-negative and strictly increasing; a row that breaks a
rule is refused by line number, before anything is written.
"""

from __future__ import annotations

import csv
import json
import os

import numpy as np

from common.errors import UserError
from jspartan import files
from jspartan.data import dataset as D
from jspartan.options import add_overwrite, int_at_least, nonneg_int
from sims import vocab

COLUMNS = ("phase", "left_verb", "left_target", "right_verb", "right_target")
MAX_SIZE = 4096  # frame size cap of --size (pixels)


def _read_rows(path: str) -> list[dict]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    except (UnicodeDecodeError, csv.Error) as e:
        raise UserError(
            f"annotation file '{path}' is not a text CSV ({type(e).__name__}): export it as "
            "UTF-8 CSV"
        ) from e


def _check_times(path: str, key: str, t: np.ndarray) -> None:
    """Annotation times: finite, >= 0, strictly increasing (whole numbers for frames)."""
    bad = ~np.isfinite(t) | (t < 0)
    if key == "frame":
        bad |= np.isfinite(t) & (t != np.round(t))
    if bad.any():
        n = int(np.argmax(bad)) + 2
        raise UserError(
            f"{path} line {n}: {key} {t[n - 2]} is not a non-negative "
            f"{'whole number' if key == 'frame' else 'number'}: fix the row"
        )
    step = np.diff(t) <= 0
    if step.any():
        n = int(np.argmax(step)) + 3
        raise UserError(
            f"{path} line {n}: {key} {t[n - 2]} does not come after {t[n - 3]}: "
            "list each time once, in increasing order"
        )


def _row_labels(path: str, n: int, r: dict, verbs: dict, targets: dict):
    for col in COLUMNS:
        if r.get(col) is None:
            raise UserError(f"{path} line {n}: column {col} is missing: fill every column")
    try:
        p = int(r["phase"])
    except ValueError:
        raise UserError(f"{path} line {n}: phase {r['phase']!r} is not an integer 0..5") from None
    if not 0 <= p < vocab.N_PHASES:
        raise UserError(f"{path} line {n}: phase {p} is not in 0..{vocab.N_PHASES - 1}")
    v, g = [], []
    for arm in ("left", "right"):
        verb, target = r[f"{arm}_verb"].strip(), r[f"{arm}_target"].strip()
        if verb not in verbs:
            raise UserError(
                f"{path} line {n}: {arm}_verb {verb!r} is not one of {', '.join(vocab.VERBS)}, idle"
            )
        if target not in targets:
            raise UserError(
                f"{path} line {n}: {arm}_target {target!r} is not a name of sims.vocab.TARGETS"
            )
        v.append(verbs[verb])
        g.append(vocab.NULL_TARGET if verbs[verb] == vocab.NULL_VERB else targets[target])
    return p, v, g


def read_annotations(path: str) -> dict:
    """The CSV as arrays: ``time`` (or ``frame``), phase, verb (N, 2), target (N, 2)."""
    if not os.path.isfile(path):
        raise UserError(f"--labels '{path}' not found or not a file: pass the CSV of the video")
    rows = _read_rows(path)
    if not rows:
        raise UserError(f"annotation file '{path}' has no rows: add a header and one row per label")
    cols = set(rows[0])
    if not ({"time_s", "frame"} & cols) or not set(COLUMNS) <= cols:
        raise UserError(
            f"annotation file '{path}' needs columns time_s (or frame), {', '.join(COLUMNS)}; "
            f"it has {', '.join(sorted(str(c) for c in cols))}"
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
        except (TypeError, ValueError):
            raise UserError(f"{path} line {n}: {key} {r[key]!r} is not a number") from None
        p, v, g = _row_labels(path, n, r, verbs, targets)
        ph.append(p)
        vb.append(v)
        tg.append(g)
    _check_times(path, key, np.asarray(t))
    return {
        key: np.asarray(t),
        "phase": np.asarray(ph, np.int8),
        "verb": np.asarray(vb, np.int8),
        "target": np.asarray(tg, np.int8),
    }


def _tool_message(e: Exception) -> str:
    """The one line of a reader's (ffmpeg's) error output that says what went wrong."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    keys = ("error", "invalid", "no such", "not found", "unknown", "moov atom")
    hits = [ln for ln in lines if any(k in ln.lower() for k in keys)]
    return (hits or lines or [type(e).__name__])[-1][:200]


def _read_video(path: str, size: int):
    import imageio.v2 as imageio  # heavy: imageio + ffmpeg, only to decode a video

    try:
        reader = imageio.get_reader(path)
        fps = float(reader.get_meta_data().get("fps", 30.0))
        frames = [_resize(np.asarray(im)[..., :3], size) for im in reader]
        reader.close()
    except Exception as e:  # noqa: BLE001 - imageio and ffmpeg raise many types
        raise UserError(
            f"cannot read video '{path}' ({_tool_message(e)}): convert it to MP4 (H.264) first"
        ) from e
    if not frames:
        raise UserError(f"video '{path}' has no frames: pass another recording")
    if not np.isfinite(fps) or fps <= 0:
        raise UserError(f"video '{path}' reports {fps} fps: re-encode it with a frame rate")
    return np.stack(frames).astype(np.uint8), fps


def _resize(img: np.ndarray, size: int) -> np.ndarray:
    """Centre-crops to a square and resizes (area average, then nearest) to size x size."""
    h, w = img.shape[:2]
    s = min(h, w)
    img = img[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    idx = (np.arange(size) * s / size + s / size / 2).astype(int)
    return img[idx][:, idx]


def _video_manifest(out: str, index: int, overwrite: bool) -> dict | None:
    """The manifest of the video dataset ``out`` (None if new); refuses what cannot be written."""
    files.check_output_dir(out, "--out")
    m = D.read_manifest(out)
    if m is None:
        if os.path.isdir(out) and any(not n.startswith(".") for n in os.listdir(out)):
            raise UserError(
                f"--out '{out}' exists and is not a jspartan dataset: choose an empty or new folder"
            )
        return None
    if m.get("task") != "spartan-video":
        raise UserError(f"--out '{out}' holds a {m.get('task')} dataset: choose another --out")
    if any(e["index"] == index for e in m["episodes"]) and not overwrite:
        raise UserError(
            f"--out '{out}' already holds episode {index}: pick a free --index or pass --overwrite"
        )
    return m


def convert(
    video: str, labels_csv: str, out: str, index: int = 0, size: int = 128, overwrite: bool = False
) -> dict:
    """Writes one recording as episode ``index`` of the video dataset ``out``; returns its entry.

    Everything is checked (the output folder, the CSV, the video) before anything is
    written; an existing episode ``index`` is replaced only with ``overwrite``.
    """
    files.check_input_file(video, "--video")
    m = _video_manifest(out, index, overwrite)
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
    if m is not None and m.get("image_size", size) != size:
        raise UserError(
            f"'{out}' holds {m.get('image_size')}-pixel frames: pass --size {m.get('image_size')} "
            "or use another --out"
        )
    if m is not None and m.get("fps") != fps:
        raise UserError(
            f"'{out}' holds videos at {m.get('fps')} fps, this one is {fps}: use another --out"
        )
    arrays = {
        "frames": frames,
        "phase": ann["phase"][row],
        "verb": ann["verb"][row],
        "target": ann["target"][row],
        "user": np.int32(-1),
    }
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
    p.add_argument("--index", type=nonneg_int, default=0, help="episode index of this recording")
    p.add_argument("--size", type=int_at_least(1), default=128, help="frame size after centre crop")
    add_overwrite(p, "episode of the same --index")


def run(args):
    if args.size > MAX_SIZE:
        raise UserError(f"--size {args.size} is larger than {MAX_SIZE}: choose a smaller size")
    entry = convert(args.video, args.labels, args.out, args.index, args.size, args.overwrite)
    print(json.dumps(entry))
    return 0
