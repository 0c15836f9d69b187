"""Temporal segmentation metrics: frame accuracy, edit score, F1@k.

References: the MS-TCN evaluation script (``eval.py``, Farha & Gall 2019) and
the ED-TCN metrics (``metrics.py``, Lea et al. 2017). Both agree on the
per-video quantities:

* **Segments** are maximal runs of one label; end indices are exclusive.
  Background classes are removed *after* segmentation, so ``A bg A`` gives
  two ``A`` segments.
* **Edit score** = (1 - Levenshtein(pred labels, true labels) /
  max(len)) * 100 on the segment label sequences.
* **F1@tau**: each predicted segment, in temporal order, takes the true
  segment of the same label with the highest IoU (argmax, first on ties);
  it is a true positive when that IoU >= tau and that true segment was not
  taken before, else a false positive. Unmatched true segments are false
  negatives. F1 = 2PR / (P + R) * 100, 0 when P + R = 0.

They differ in how videos are combined, and both are offered:

* ``mode="pooled"`` (MS-TCN): TP/FP/FN summed over videos, one F1.
* ``mode="video"`` (ED-TCN): F1 per video, then the mean.

Edit score is the per-video mean in both codes; accuracy is pooled over
frames in both (background frames included). One deviation: when both
sequences have no (non-background) segment the references divide 0 by 0;
here edit = 100 (the sequences match) and such a video adds nothing to F1.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jspartan.metrics import _checks as C

DEFAULT_OVERLAPS = (0.1, 0.25, 0.5)


def segments(frames, bg_classes: Sequence[int] = ()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Splits a frame-wise label sequence into segments.

    Args:
      frames: (T,) int labels of one video.
      bg_classes: labels whose segments are dropped.

    Returns:
      ``(labels, starts, ends)``, each (S,) int; ``ends`` exclusive.
    """
    x = C.as_labels(frames, "frames", 1)
    return _segments(x, bg_classes)


def _segments(x: np.ndarray, bg_classes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    change = np.flatnonzero(x[1:] != x[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(x)]])
    labels = x[starts]
    if len(bg_classes):
        keep = ~np.isin(labels, np.asarray(bg_classes))
        labels, starts, ends = labels[keep], starts[keep], ends[keep]
    return labels, starts, ends


def levenshtein(a: np.ndarray, b: np.ndarray) -> int:
    """Edit distance between two label sequences (unit costs).

    The row recurrence D[i, j] = min(D[i-1, j] + 1, D[i-1, j-1] + cost,
    D[i, j-1] + 1) is vectorised: the left-neighbour term is a running
    minimum of (t_k - k) + j, so each row is O(len(b)) numpy work.
    """
    a, b = np.asarray(a), np.asarray(b)
    if len(a) < len(b):
        a, b = b, a
    if len(b) == 0:
        return len(a)
    j = np.arange(len(b) + 1)
    prev = j.copy()
    for i, ai in enumerate(a, start=1):
        t = np.empty(len(b) + 1, np.int64)
        t[0] = i
        t[1:] = np.minimum(prev[1:] + 1, prev[:-1] + (b != ai))
        prev = np.minimum.accumulate(t - j) + j
    return int(prev[-1])


def _edit(p: np.ndarray, y: np.ndarray, bg) -> float:
    pl, yl = _segments(p, bg)[0], _segments(y, bg)[0]
    n = max(len(pl), len(yl))
    return 100.0 if n == 0 else (1.0 - levenshtein(pl, yl) / n) * 100.0


def _tp_fp_fn(p: np.ndarray, y: np.ndarray, overlaps, bg) -> np.ndarray:
    """(len(overlaps), 3) TP, FP, FN counts for one video."""
    pl, ps, pe = _segments(p, bg)
    yl, ys, ye = _segments(y, bg)
    out = np.zeros((len(overlaps), 3))
    if len(yl) == 0:
        out[:, 1] = len(pl)
        return out
    if len(pl) == 0:
        out[:, 2] = len(yl)
        return out
    inter = np.minimum(pe[:, None], ye[None]) - np.maximum(ps[:, None], ys[None])
    union = np.maximum(pe[:, None], ye[None]) - np.minimum(ps[:, None], ys[None])
    iou = inter / union * (pl[:, None] == yl[None])
    best = iou.argmax(axis=1)
    best_iou = iou[np.arange(len(pl)), best]
    for r, tau in enumerate(overlaps):
        # The first qualifying prediction takes its true segment; later ones
        # aiming at the same segment are false positives (reference order).
        tp = len(np.unique(best[best_iou >= tau]))
        out[r] = (tp, len(pl) - tp, len(yl) - tp)
    return out


def _f1(counts: np.ndarray) -> np.ndarray:
    tp, fp, fn = counts[..., 0], counts[..., 1], counts[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        prec, rec = tp / (tp + fp), tp / (tp + fn)
        f1 = 2 * prec * rec / (prec + rec)
    return np.nan_to_num(f1) * 100.0


def _pairs(labels, preds, video_ids):
    ys, y = C.per_video(labels, video_ids, "labels", C.as_labels)
    ps, p = C.per_video(preds, video_ids, "preds", C.as_labels)
    if len(ys) != len(ps):
        C.fail("preds", f"has {len(ps)} videos but 'labels' has {len(ys)}")
    for i, (a, b) in enumerate(zip(ys, ps)):
        if a.shape != b.shape:
            C.fail("preds", f"video {i} has {len(b)} frames but 'labels' has {len(a)}")
    return ys, ps, y, p


def _overlaps(overlaps) -> tuple[float, ...]:
    ov = tuple(float(o) for o in np.atleast_1d(overlaps))
    if not ov or any(not 0.0 < o <= 1.0 for o in ov):
        C.fail("overlaps", f"IoU thresholds must lie in (0, 1], got {overlaps}")
    return ov


def frame_accuracy(labels, preds, video_ids=None) -> float:
    """Share of frames whose predicted label is right, pooled over videos (%)."""
    _, _, y, p = _pairs(labels, preds, video_ids)
    return float(np.mean(y == p) * 100.0)


def edit_score(labels, preds, video_ids=None, bg_classes: Sequence[int] = ()) -> float:
    """Segmental edit score, per video then averaged (0-100).

    Args:
      labels: (N,) int ground truth of all videos stacked, or a list of
        per-video (T_v,) arrays.
      preds: predictions, same layout.
      video_ids: (N,) video of each frame when arrays are stacked.
      bg_classes: labels ignored as background.
    """
    ys, ps, _, _ = _pairs(labels, preds, video_ids)
    return float(np.mean([_edit(p, y, bg_classes) for y, p in zip(ys, ps)]))


def f1_at_k(
    labels,
    preds,
    video_ids=None,
    overlaps=DEFAULT_OVERLAPS,
    bg_classes: Sequence[int] = (),
    mode: str = "pooled",
) -> dict[str, float]:
    """Segmental F1 at IoU thresholds (0-100).

    Args:
      labels, preds, video_ids, bg_classes: as in :func:`edit_score`.
      overlaps: IoU thresholds tau in (0, 1].
      mode: "pooled" (MS-TCN: counts summed over videos) or "video"
        (ED-TCN: F1 per video, then averaged).

    Returns:
      ``{"F1@10": ..., "F1@25": ..., "F1@50": ...}`` (key = round(100 tau)).
    """
    if mode not in ("pooled", "video"):
        C.fail("mode", f"must be 'pooled' or 'video', got {mode!r}")
    ov = _overlaps(overlaps)
    ys, ps, _, _ = _pairs(labels, preds, video_ids)
    counts = np.stack([_tp_fp_fn(p, y, ov, bg_classes) for y, p in zip(ys, ps)])
    f1 = _f1(counts.sum(axis=0)) if mode == "pooled" else _f1(counts).mean(axis=0)
    return {f"F1@{round(o * 100)}": float(v) for o, v in zip(ov, f1)}


def segmentation_scores(
    labels,
    preds,
    video_ids=None,
    overlaps=DEFAULT_OVERLAPS,
    bg_classes: Sequence[int] = (),
    mode: str = "pooled",
) -> dict[str, float]:
    """Accuracy, edit and F1@k in one dict (the MS-TCN / ED-TCN table row)."""
    out = {
        "accuracy": frame_accuracy(labels, preds, video_ids),
        "edit": edit_score(labels, preds, video_ids, bg_classes),
    }
    out.update(f1_at_k(labels, preds, video_ids, overlaps, bg_classes, mode))
    return out
