"""Triplet recognition: per-class average precision as ivtmetrics computes it.

Reference: CAMMA's ``ivtmetrics.Recognition`` (Nwoye et al.), which calls
scikit-learn's ``average_precision_score(average=None)`` per video.

* **AP** is scikit-learn's uninterpolated AP: scores sorted in decreasing
  order, tied scores form one threshold, AP = sum over thresholds of
  (recall step) x (precision at that threshold).
* **Video mode** (``compute_video_AP``): per-class AP in every video, then
  ``nanmean`` over videos, then ``nanmean`` over classes. A class with no
  positive frame in a video is NaN there, so it is dropped from that video's
  average instead of counting as zero.
* **Global mode** (``compute_global_AP``): all frames pooled, one AP per class.
* **Components** (i, v, t, iv, it): per frame, the component's label and
  score are the max over the triplets that contain it (``Disentangle``).
  Component classes are the distinct component ids present in the mapping,
  in increasing order, as ``Disentangle.decompose`` orders them.

The trap this module avoids: since scikit-learn 1.6 ``average_precision_score``
clips the ``-0.0`` it used to return for a class without positives to
``+0.0``, and ivtmetrics detects absent classes only through that ``-0.0``
(``resolve_nan``). With a current scikit-learn, ivtmetrics therefore scores
absent classes as AP 0 and lowers video-wise mAP. Here absence is decided
from the labels, so absent classes are always NaN, as ivtmetrics intends.

The default backend is a vectorised numpy AP (one sort per class and video);
``backend="sklearn"`` calls ``average_precision_score`` itself. Both agree to
rounding (the tests compare them, and compare both with ivtmetrics).
"""

from __future__ import annotations

import warnings

import numpy as np

from jspartan.metrics import _checks as C

COMPONENTS = ("i", "v", "t", "iv", "it", "ivt")


def average_precision(labels, scores) -> np.ndarray:
    """Per-column uninterpolated AP, equal to scikit-learn's.

    Args:
      labels: (N, K) 0/1 ground truth.
      scores: (N, K) finite scores.

    Returns:
      (K,) AP per column; NaN for a column without any positive.
    """
    y = C.as_binary(labels, "labels", 2)
    s = C.as_scores(scores, "scores", 2)
    C.same_shape("labels", y, "scores", s)
    return _ap(y, s)


def _ap(y: np.ndarray, s: np.ndarray) -> np.ndarray:
    n, k = s.shape
    st = np.ascontiguousarray(s.T)
    order = np.argsort(-st, axis=1)
    ss = np.take_along_axis(st, order, axis=1)
    yy = np.take_along_axis(np.ascontiguousarray(y.T), order, axis=1)
    tps = np.cumsum(yy, axis=1, dtype=np.int64)
    # A threshold is the last position of a run of tied scores.
    end = np.ones((k, n), dtype=bool)
    end[:, :-1] = ss[:, :-1] != ss[:, 1:]
    idx = np.flatnonzero(end)
    row, col = np.divmod(idx, n)
    tp_e = tps.ravel()[idx]
    step = np.diff(tp_e, prepend=0)
    first = np.ones(len(idx), dtype=bool)
    first[1:] = row[1:] != row[:-1]
    step[first] = tp_e[first]
    contrib = step * (tp_e / (col + 1.0))
    total = tps[:, -1].astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        ap = np.bincount(row, contrib, minlength=k) / total
    ap[total == 0] = np.nan
    return ap


def _ap_sklearn(y: np.ndarray, s: np.ndarray) -> np.ndarray:
    from sklearn.metrics import average_precision_score

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ap = np.atleast_1d(np.asarray(average_precision_score(y, s, average=None), float))
    ap[y.sum(axis=0) == 0] = np.nan
    return ap


def _component_ids(mapping: np.ndarray, component: str) -> np.ndarray:
    i, v, t = mapping[:, 0], mapping[:, 1], mapping[:, 2]
    nv, nt = int(v.max()) + 1, int(t.max()) + 1
    return {"i": i, "v": v, "t": t, "iv": i * nv + v, "it": i * nt + t}[component]


def _check_mapping(mapping, n_triplets: int) -> np.ndarray:
    m = C.as_labels(mapping, "mapping", ndim=2)
    if m.shape != (n_triplets, 3):
        C.fail("mapping", f"expected shape ({n_triplets}, 3) (instrument, verb, target)")
    if m.min() < 0:
        C.fail("mapping", "component ids must be >= 0")
    return m


def component_classes(mapping, component: str) -> np.ndarray:
    """The component classes in the order ``triplet_map`` reports them.

    Args:
      mapping: (K, 3) int, triplet -> (instrument, verb, target).
      component: one of ``COMPONENTS``.

    Returns:
      (n_classes, len(component)) int: each row the component's ids, e.g.
      (instrument, target) for ``"it"``.
    """
    m = C.as_labels(mapping, "mapping", ndim=2)
    if component not in COMPONENTS:
        C.fail("component", f"must be one of {COMPONENTS}, got {component!r}")
    cols = ["ivt".index(c) for c in component]
    if component == "ivt":
        return m
    ids = _component_ids(m, component)
    _, first = np.unique(ids, return_index=True)
    return m[first][:, cols]


def _reduce_component(y, s, mapping, component):
    """Max-pools triplet columns into component columns."""
    ids = _component_ids(mapping, component)
    perm = np.argsort(ids, kind="stable")
    sid = ids[perm]
    starts = np.flatnonzero(np.concatenate([[True], sid[1:] != sid[:-1]]))
    return (
        np.maximum.reduceat(y[:, perm], starts, axis=1),
        np.maximum.reduceat(s[:, perm], starts, axis=1),
    )


def triplet_map(
    labels,
    scores,
    video_ids=None,
    component: str = "ivt",
    mode: str = "video",
    mapping=None,
    backend: str = "numpy",
) -> tuple[np.ndarray, float]:
    """Per-class AP and mean AP for a triplet component (ivtmetrics semantics).

    Args:
      labels: (N, K) 0/1 triplet ground truth, frames of all videos stacked.
      scores: (N, K) finite triplet scores (probabilities or logits).
      video_ids: (N,) video of each frame (each video's frames contiguous);
        None means one video.
      component: "ivt" (full triplet), "i", "v", "t", "iv" or "it".
      mode: "video" (per-video AP, nanmean over videos, then over classes)
        or "global" (all frames pooled).
      mapping: (K, 3) int, triplet -> (instrument, verb, target); required
        for every component but "ivt".
      backend: "numpy" (vectorised) or "sklearn" (``average_precision_score``).

    Returns:
      ``(per_class_ap, mean_ap)``: (n_classes,) AP per component class in the
      order of :func:`component_classes` (NaN for a class never positive) and
      their nanmean.
    """
    y = C.as_binary(labels, "labels", 2)
    s = C.as_scores(scores, "scores", 2)
    C.same_shape("labels", y, "scores", s)
    if component not in COMPONENTS:
        C.fail("component", f"must be one of {COMPONENTS}, got {component!r}")
    if mode not in ("video", "global"):
        C.fail("mode", f"must be 'video' or 'global', got {mode!r}")
    if backend not in ("numpy", "sklearn"):
        C.fail("backend", f"must be 'numpy' or 'sklearn', got {backend!r}")
    if component != "ivt":
        if mapping is None:
            C.fail("mapping", f"is required for component {component!r}")
        y, s = _reduce_component(y, s, _check_mapping(mapping, y.shape[1]), component)
    ap_fn = _ap if backend == "numpy" else _ap_sklearn
    if mode == "global":
        C.video_slices(video_ids, y.shape[0])  # validates video_ids if given
        per_class = ap_fn(y, s)
    else:
        logs = [ap_fn(y[sl], s[sl]) for sl in C.video_slices(video_ids, y.shape[0])]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            per_class = np.nanmean(np.stack(logs), axis=0)
    if np.all(np.isnan(per_class)):
        C.fail("labels", "has no positive frame for any class; mAP is undefined")
    return per_class, float(np.nanmean(per_class))


def triplet_summary(labels, scores, video_ids, mapping, mode: str = "video") -> dict:
    """All component mAPs plus the SPARTAN paper's mAP_vt.

    The SPARTAN paper (Tasks and metrics) reports mAP_v, mAP_t and
    mAP_vt = (mAP_v + mAP_t) / 2, the arithmetic mean of verb and target mAP
    (its Table 4 column "AP_IVT"). ``mAP_ivt`` here is the full-triplet AP.

    Returns:
      dict with mAP_i, mAP_v, mAP_t, mAP_iv, mAP_it, mAP_ivt, mAP_vt (floats).
    """
    out = {}
    for comp in COMPONENTS:
        out[f"mAP_{comp}"] = triplet_map(labels, scores, video_ids, comp, mode, mapping)[1]
    out["mAP_vt"] = 0.5 * (out["mAP_v"] + out["mAP_t"])
    return out


def full_mapping(n_instruments: int = 2, n_verbs: int = 3, n_targets: int = 13) -> np.ndarray:
    """Every (instrument, verb, target) combination, instrument-major.

    Returns:
      (n_instruments * n_verbs * n_targets, 3) int; SPARTAN's defaults give
      78 rows, a superset of its 58 observed triplets.
    """
    grid = np.stack(np.meshgrid(
        np.arange(n_instruments), np.arange(n_verbs), np.arange(n_targets), indexing="ij"
    ), axis=-1)
    return grid.reshape(-1, 3)


def arm_scores_to_triplets(verb_scores, target_scores, mapping) -> np.ndarray:
    """Triplet scores from per-arm verb and target probabilities (SPARTAN heads).

    The score of triplet (i, v, t) is P(verb v | arm i) * P(target t | arm i).

    Args:
      verb_scores: (N, n_instruments, n_verbs) per-arm verb probabilities.
      target_scores: (N, n_instruments, n_targets) per-arm target probabilities.
      mapping: (K, 3) int, triplet -> (instrument, verb, target).

    Returns:
      (N, K) triplet scores.
    """
    vs = C.as_scores(verb_scores, "verb_scores", 3)
    ts = C.as_scores(target_scores, "target_scores", 3)
    C.same_len("verb_scores", vs, "target_scores", ts)
    if vs.shape[1] != ts.shape[1]:
        C.fail("target_scores", f"has {ts.shape[1]} arms but 'verb_scores' has {vs.shape[1]}")
    m = C.as_labels(mapping, "mapping", ndim=2)
    if m.shape[1] != 3:
        C.fail("mapping", "expected shape (K, 3) (instrument, verb, target)")
    for col, (name, lim) in enumerate(
        [("instrument", vs.shape[1]), ("verb", vs.shape[2]), ("target", ts.shape[2])]
    ):
        if m[:, col].min() < 0 or m[:, col].max() >= lim:
            C.fail("mapping", f"{name} ids must lie in [0, {lim})")
    return vs[:, m[:, 0], m[:, 1]] * ts[:, m[:, 0], m[:, 2]]


def arm_labels_to_triplets(verbs, targets, mapping, null: int = -1) -> np.ndarray:
    """Multi-hot triplet labels from per-arm verb and target ids.

    Args:
      verbs: (N, n_instruments) int verb id per arm and frame; ``null`` = idle.
      targets: (N, n_instruments) int target id per arm and frame.
      mapping: (K, 3) int, triplet -> (instrument, verb, target).
      null: id marking an idle arm (in either array): no triplet that frame.

    Returns:
      (N, K) int8: triplet k is 1 when its arm does its verb on its target.
    """
    v = C.as_labels(verbs, "verbs", 2)
    t = C.as_labels(targets, "targets", 2)
    C.same_shape("verbs", v, "targets", t)
    m = C.as_labels(mapping, "mapping", ndim=2)
    if m.shape[1] != 3 or m[:, 0].max() >= v.shape[1]:
        C.fail("mapping", f"expected (K, 3) rows with instrument ids < {v.shape[1]}")
    nv, nt = int(max(m[:, 1].max(), v.max())) + 1, int(max(m[:, 2].max(), t.max())) + 1
    key = (m[:, 0] * nv + m[:, 1]) * nt + m[:, 2]
    lut = np.full(v.shape[1] * nv * nt, -1, np.int64)
    lut[key] = np.arange(len(m))
    active = (v != null) & (t != null)
    if np.any(active & ((v < 0) | (t < 0))):
        C.fail("verbs", f"negative ids other than null={null}")
    arm = np.broadcast_to(np.arange(v.shape[1]), v.shape)
    k = np.where(active, lut[((arm * nv + np.maximum(v, 0)) * nt + np.maximum(t, 0))], -1)
    if np.any(active & (k < 0)):
        f, a = np.argwhere(active & (k < 0))[0]
        C.fail("verbs", f"frame {f} arm {a}: <verb {v[f, a]}, target {t[f, a]}> not in mapping")
    out = np.zeros((v.shape[0], len(m)), np.int8)
    rows = np.broadcast_to(np.arange(v.shape[0])[:, None], v.shape)
    out[rows[active], k[active]] = 1
    return out
