"""Phase recognition: frame accuracy and per-phase precision, recall, Jaccard.

Conventions follow the Cholec80 evaluation script (Twinanda et al., the
MATLAB ``Evaluate.m``/``Main.m`` used by TeCNO, Trans-SVNet and others),
without its "relaxed boundary":

* per video and phase: precision = TP / #predicted, recall = TP / #true,
  Jaccard = TP / |pred union true|;
* a phase absent from a video's ground truth is NaN for that video (all
  three scores), and a phase never predicted has precision 0/0 = NaN;
* ``mode="video"``: per-phase scores are the nanmean over videos, the
  reported score their nanmean over phases, and accuracy the mean (and
  std) of per-video accuracies -- how the Cholec80 literature reports;
* ``mode="pooled"``: all frames in one confusion matrix, the same rules.
"""

from __future__ import annotations

import warnings

import numpy as np

from jspartan.metrics import _checks as C


def _confusion(y: np.ndarray, p: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(y * n + p, minlength=n * n).reshape(n, n)


def _scores(cm: np.ndarray) -> dict[str, np.ndarray]:
    tp = np.diag(cm).astype(np.float64)
    n_true, n_pred = cm.sum(axis=1), cm.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        prec = tp / n_pred
        rec = tp / n_true
        jac = tp / (n_true + n_pred - tp)
    absent = n_true == 0
    for a in (prec, rec, jac):
        a[absent] = np.nan
    return {"precision": prec, "recall": rec, "jaccard": jac}


def _nanmean(a, axis=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(a, axis=axis)


def _inputs(labels, preds, n_phases, video_ids):
    if n_phases is not None and (not isinstance(n_phases, int | np.integer) or n_phases < 1):
        C.fail("n_phases", f"must be a positive int, got {n_phases!r}")
    ys, y = C.per_video(labels, video_ids, "labels", C.as_labels, n_classes=n_phases)
    ps, p = C.per_video(preds, video_ids, "preds", C.as_labels, n_classes=n_phases)
    if len(ys) != len(ps) or any(a.shape != b.shape for a, b in zip(ys, ps)):
        C.fail("preds", "must have the same videos and frame counts as 'labels'")
    return ys, ps, y, p


def phase_accuracy(labels, preds, video_ids=None, mode: str = "pooled") -> float:
    """Frame-wise phase accuracy in [0, 1].

    Args:
      labels: (N,) int true phase per frame (videos stacked), or a list of
        per-video arrays.
      preds: predicted phases, same layout.
      video_ids: (N,) video of each frame when arrays are stacked.
      mode: "pooled" (over all frames) or "video" (mean of per-video accuracy).
    """
    if mode not in ("pooled", "video"):
        C.fail("mode", f"must be 'pooled' or 'video', got {mode!r}")
    ys, ps, y, p = _inputs(labels, preds, None, video_ids)
    if mode == "pooled":
        return float(np.mean(y == p))
    return float(np.mean([np.mean(a == b) for a, b in zip(ys, ps)]))


def phase_metrics(labels, preds, n_phases: int, video_ids=None, mode: str = "video") -> dict:
    """Accuracy and per-phase precision, recall and Jaccard (all in [0, 1]).

    Args:
      labels, preds, video_ids: as in :func:`phase_accuracy`.
      n_phases: number of phases C; labels must lie in [0, C).
      mode: "video" (per video, then averaged) or "pooled".

    Returns:
      dict: ``accuracy``, ``accuracy_std`` (over videos; 0 when pooled),
      ``precision``, ``recall``, ``jaccard`` (means over phases) and
      ``precision_per_phase``, ``recall_per_phase``, ``jaccard_per_phase``
      ((C,) arrays, NaN for a phase never in the ground truth).
    """
    if mode not in ("pooled", "video"):
        C.fail("mode", f"must be 'pooled' or 'video', got {mode!r}")
    ys, ps, y, p = _inputs(labels, preds, n_phases, video_ids)
    if mode == "pooled":
        per = _scores(_confusion(y, p, n_phases))
        acc, std = float(np.mean(y == p)), 0.0
    else:
        vids = [_scores(_confusion(a, b, n_phases)) for a, b in zip(ys, ps)]
        per = {k: _nanmean(np.stack([v[k] for v in vids]), axis=0) for k in vids[0]}
        accs = np.array([np.mean(a == b) for a, b in zip(ys, ps)])
        acc, std = float(accs.mean()), float(accs.std())
    out = {"accuracy": acc, "accuracy_std": std}
    for k, v in per.items():
        out[k] = float(_nanmean(v))
        out[f"{k}_per_phase"] = v
    return out
