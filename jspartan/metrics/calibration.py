"""Confidence calibration: expected calibration error and reliability bins.

The supervisor scales the assistant's velocity by perception confidence, so
a confidence of 0.8 should be right 80% of the time. Following Guo et al.
(2017): equal-width bins B_m = ((m-1)/M, m/M] (the first bin includes 0),
ECE = sum_m |B_m| / N * |acc(B_m) - conf(B_m)|. The binning is that of
scikit-learn's ``calibration_curve(strategy="uniform")``, which the tests
compare against.
"""

from __future__ import annotations

import numpy as np

from jspartan.metrics import _checks as C


def _conf_correct(probs, labels) -> tuple[np.ndarray, np.ndarray]:
    pr = C.as_scores(probs, "probs", None)
    if pr.ndim == 2:
        y = C.as_labels(labels, "labels", 1, n_classes=pr.shape[1])
        C.same_len("probs", pr, "labels", y)
        conf = pr.max(axis=1)
        correct = (pr.argmax(axis=1) == y).astype(np.float64)
    elif pr.ndim == 1:
        y = C.as_binary(labels, "labels", 1)
        C.same_len("probs", pr, "labels", y)
        conf, correct = pr, y.astype(np.float64)
    else:
        C.fail("probs", f"expected (N, C) probabilities or (N,) confidences, got {pr.shape}")
    if conf.min() < 0 or conf.max() > 1:
        C.fail("probs", "confidences must lie in [0, 1] (apply softmax first)")
    return conf, correct


def reliability_bins(probs, labels, n_bins: int = 15) -> dict[str, np.ndarray]:
    """Reliability-diagram bins.

    Args:
      probs: (N, C) class probabilities (confidence = max, prediction =
        argmax), or (N,) confidences of some prediction.
      labels: (N,) true class ids when ``probs`` is (N, C); (N,) 0/1
        correctness of the prediction when ``probs`` is (N,).
      n_bins: number of equal-width bins M.

    Returns:
      dict of (M,) arrays: ``lower``, ``upper`` (bin edges), ``count``,
      ``confidence`` (mean confidence) and ``accuracy`` (share correct);
      the last two are NaN for empty bins.
    """
    if not isinstance(n_bins, int | np.integer) or n_bins < 1:
        C.fail("n_bins", f"must be a positive int, got {n_bins!r}")
    conf, correct = _conf_correct(probs, labels)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.searchsorted(edges[1:-1], conf)  # (lo, hi], first bin [0, hi]
    count = np.bincount(b, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(b, conf, minlength=n_bins) / count
        acc = np.bincount(b, correct, minlength=n_bins) / count
    return {
        "lower": edges[:-1],
        "upper": edges[1:],
        "count": count,
        "confidence": mean_conf,
        "accuracy": acc,
    }


def expected_calibration_error(probs, labels, n_bins: int = 15) -> float:
    """ECE in [0, 1]; arguments as in :func:`reliability_bins`."""
    r = reliability_bins(probs, labels, n_bins)
    keep = r["count"] > 0
    w = r["count"][keep] / r["count"].sum()
    return float(np.sum(w * np.abs(r["accuracy"][keep] - r["confidence"][keep])))
