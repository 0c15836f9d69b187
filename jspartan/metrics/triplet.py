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

The default backend is a numpy AP built on ``np.sort`` and binary search;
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
    return _ap(*_rows(y, s))


def _rows(y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) frames-major inputs -> contiguous (K, N) class-major rows."""
    return np.ascontiguousarray(y.T).astype(bool), np.ascontiguousarray(s.T)


def _ap(yt: np.ndarray, st: np.ndarray) -> np.ndarray:
    """AP of each row of (K, n) bool labels and float scores (NaN: no positive)."""
    # AP = mean over positives i of #{pos: s >= s_i} / #{all: s >= s_i}: the
    # precision at the threshold of i's tie group, weighted by the recall
    # step, as scikit-learn sums it. Counting ">=" by binary search on sorted
    # scores needs only np.sort (SIMD, ~4x faster than argsort).
    k, n = st.shape
    all_sorted = np.sort(st, axis=1)
    npos = yt.sum(axis=1)
    ap = np.full(k, np.nan)
    for c in np.flatnonzero(npos):
        p = np.sort(st[c][yt[c]])
        count = n - np.searchsorted(all_sorted[c], p, side="left")
        tps = npos[c] - np.searchsorted(p, p, side="left")
        ap[c] = np.mean(tps / count)
    return ap


def _ap_sklearn(yt: np.ndarray, st: np.ndarray) -> np.ndarray:
    from sklearn.metrics import (
        average_precision_score,  # heavy: scikit-learn, only for the AP metric
    )

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ap = average_precision_score(yt.T.astype(np.int8), st.T, average=None)
    ap = np.atleast_1d(np.asarray(ap, float))
    ap[yt.sum(axis=1) == 0] = np.nan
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


def _reduce_component(yt, st, mapping, component):
    """Max-pools (K, N) triplet rows into (n_classes, N) component rows."""
    ids = _component_ids(mapping, component)
    classes = np.unique(ids)
    yc = np.stack([yt[ids == c].any(axis=0) for c in classes])
    sc = np.stack([st[ids == c].max(axis=0) for c in classes])
    return yc, sc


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
    y, s, slices, m = _check_inputs(labels, scores, video_ids, mapping, mode, backend)
    return _triplet_map(*_rows(y, s), slices, component, mode, m, backend)


def _check_inputs(labels, scores, video_ids, mapping, mode, backend):
    y = C.as_binary(labels, "labels", 2)
    s = C.as_scores(scores, "scores", 2)
    C.same_shape("labels", y, "scores", s)
    if mode not in ("video", "global"):
        C.fail("mode", f"must be 'video' or 'global', got {mode!r}")
    if backend not in ("numpy", "sklearn"):
        C.fail("backend", f"must be 'numpy' or 'sklearn', got {backend!r}")
    slices = C.video_slices(video_ids, y.shape[0])
    m = None if mapping is None else _check_mapping(mapping, y.shape[1])
    return y, s, slices, m


def _triplet_map(yt, st, slices, component, mode, mapping, backend):
    if component not in COMPONENTS:
        C.fail("component", f"must be one of {COMPONENTS}, got {component!r}")
    if component != "ivt":
        if mapping is None:
            C.fail("mapping", f"is required for component {component!r}")
        yt, st = _reduce_component(yt, st, mapping, component)
    ap_fn = _ap if backend == "numpy" else _ap_sklearn
    if mode == "global":
        per_class = ap_fn(yt, st)
    else:
        logs = [ap_fn(yt[:, sl], st[:, sl]) for sl in slices]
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
    if mapping is None:
        C.fail("mapping", "is required for the component mAPs")
    y, s, slices, m = _check_inputs(labels, scores, video_ids, mapping, mode, "numpy")
    yt, st = _rows(y, s)
    out = {}
    for comp in COMPONENTS:
        out[f"mAP_{comp}"] = _triplet_map(yt, st, slices, comp, mode, m, "numpy")[1]
    out["mAP_vt"] = 0.5 * (out["mAP_v"] + out["mAP_t"])
    return out


def full_mapping(n_instruments: int = 2, n_verbs: int = 3, n_targets: int = 13) -> np.ndarray:
    """Every (instrument, verb, target) combination, instrument-major.

    Returns:
      (n_instruments * n_verbs * n_targets, 3) int; SPARTAN's defaults give
      78 rows, a superset of its 58 observed triplets.
    """
    grid = np.stack(
        np.meshgrid(
            np.arange(n_instruments), np.arange(n_verbs), np.arange(n_targets), indexing="ij"
        ),
        axis=-1,
    )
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
    n, n_arms, nv = vs.shape
    nt = ts.shape[2]
    # One flat column gather per factor is much faster than 2-d fancy indexing.
    v = np.take(vs.reshape(n, n_arms * nv), m[:, 0] * nv + m[:, 1], axis=1)
    t = np.take(ts.reshape(n, n_arms * nt), m[:, 0] * nt + m[:, 2], axis=1)
    return v * t


def arm_labels_to_triplets(
    verbs, targets, mapping, null_verb: int = -1, null_target: int = -1
) -> np.ndarray:
    """Multi-hot triplet labels from per-arm verb and target ids.

    Args:
      verbs: (N, n_instruments) int verb id per arm and frame.
      targets: (N, n_instruments) int target id per arm and frame.
      mapping: (K, 3) int, triplet -> (instrument, verb, target).
      null_verb, null_target: ids marking an idle arm (``sims.vocab`` uses
        ``NULL_VERB`` = 3 and ``NULL_TARGET`` = 13); an arm with either is
        idle and has no triplet that frame.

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
    active = (v != null_verb) & (t != null_target)
    if np.any(active & ((v < 0) | (t < 0))):
        C.fail("verbs", "negative verb or target ids other than the null ids")
    arm = np.broadcast_to(np.arange(v.shape[1]), v.shape)
    k = np.where(active, lut[((arm * nv + np.maximum(v, 0)) * nt + np.maximum(t, 0))], -1)
    if np.any(active & (k < 0)):
        f, a = np.argwhere(active & (k < 0))[0]
        C.fail("verbs", f"frame {f} arm {a}: <verb {v[f, a]}, target {t[f, a]}> not in mapping")
    out = np.zeros((v.shape[0], len(m)), np.int8)
    rows = np.broadcast_to(np.arange(v.shape[0])[:, None], v.shape)
    out[rows[active], k[active]] = 1
    return out
