"""Triplet AP against the ivtmetrics package (CAMMA) and scikit-learn.

Compared: ``triplet_map`` per-class AP and mAP vs ``ivtmetrics.Recognition``
``compute_video_AP`` / ``compute_global_AP`` for every component, with the
SPARTAN-sized vocabulary loaded into ivtmetrics' component bank, on random
and adversarial inputs (classes absent from some videos, all-zero scores,
heavy ties, a video without any positive), to 1e-9. ivtmetrics marks absent
classes NaN only through the ``-0.0`` older scikit-learn returned; current
scikit-learn clips it to 0, so for the comparison its
``average_precision_score`` is wrapped to return NaN for classes without
positives, which is what ivtmetrics' ``resolve_nan`` expects. A separate test
pins down what unwrapped ivtmetrics does with the installed scikit-learn.
"""

import warnings
from unittest import mock

import ivtmetrics
import ivtmetrics.recognition as ivt_rec
import numpy as np
import pytest
from sklearn.metrics import average_precision_score

import jspartan.metrics as M
from jspartan.metrics.triplet import _component_ids

MAPPING = M.full_mapping(2, 3, 13)
# A 58-triplet vocabulary like SPARTAN's: a fixed subset of the 78 combinations.
SUBSET = MAPPING[np.sort(np.random.default_rng(7).choice(78, 58, replace=False))]


def _nan_ap(y_true, y_score, average=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ap = np.asarray(average_precision_score(y_true, y_score, average=None), float)
    return np.where(np.asarray(y_true).sum(axis=0) == 0, np.nan, ap)


def _recognition(mapping, videos):
    k = len(mapping)
    bank = np.column_stack(
        [
            np.arange(k),
            mapping[:, 0],
            mapping[:, 1],
            mapping[:, 2],
            _component_ids(mapping, "iv"),
            _component_ids(mapping, "it"),
        ]
    )
    rec = ivtmetrics.Recognition(num_class=k)
    rec.bank = bank  # ivtmetrics hard-codes CholecT50's map; give it ours
    for y, s in videos:
        rec.update(y, s)
        rec.video_end()
    return rec


def _videos(rng, k, kind):
    out = []
    for v in range(6):
        n = int(rng.integers(3, 25))
        y = (rng.random((n, k)) < 0.08).astype(int)
        s = rng.random((n, k))
        if kind == "ties":
            s = np.round(s, 1)
        elif kind == "zeros":
            s = np.zeros((n, k)) if v % 2 == 0 else np.round(s, 1)
        elif kind == "absent":
            y[:, rng.choice(k, k // 2, replace=False)] = 0
            if v == 0:
                y[:] = 0  # a video without any positive
        out.append((y, s))
    return out


@pytest.mark.parametrize("kind", ["random", "ties", "zeros", "absent"])
@pytest.mark.parametrize("mapping", [MAPPING, SUBSET], ids=["78", "58"])
def test_matches_ivtmetrics(kind, mapping):
    rng = np.random.default_rng(hash(kind) % 1000)
    videos = _videos(rng, len(mapping), kind)
    rec = _recognition(mapping, videos)
    y = np.concatenate([v[0] for v in videos])
    s = np.concatenate([v[1] for v in videos])
    vid = np.repeat(np.arange(len(videos)), [len(v[0]) for v in videos])
    with mock.patch.object(ivt_rec, "average_precision_score", _nan_ap):
        for comp in M.COMPONENTS:
            for mode in ("video", "global"):
                ref = rec.compute_video_AP(comp) if mode == "video" else rec.compute_global_AP(comp)
                for backend in ("numpy", "sklearn"):
                    ap, m = M.triplet_map(y, s, vid, comp, mode, mapping, backend=backend)
                    assert ap.shape == ref["AP"].shape
                    np.testing.assert_array_equal(np.isnan(ap), np.isnan(ref["AP"]))
                    np.testing.assert_allclose(ap, ref["AP"], rtol=0, atol=1e-9)
                    assert abs(m - ref["mAP"]) < 1e-9, (comp, mode, backend)


def test_unwrapped_ivtmetrics_scores_absent_classes_as_zero():
    """The trap: with scikit-learn >= 1.6, ivtmetrics counts absent classes as AP 0."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        probe = average_precision_score(
            np.array([[0, 1], [0, 0]]), np.array([[0.1, 0.2], [0.3, 0.4]]), average=None
        )
    if np.signbit(probe[0]):
        pytest.skip("this scikit-learn still returns -0.0, so ivtmetrics gets NaN right")
    rng = np.random.default_rng(3)
    videos = _videos(rng, len(MAPPING), "absent")
    rec = _recognition(MAPPING, videos)
    ref = rec.compute_video_AP("ivt")
    per_video = [M.average_precision(y, s) for y, s in videos]
    as_zero = np.nanmean(np.nan_to_num(np.stack(per_video), nan=0.0), axis=0)
    np.testing.assert_allclose(ref["AP"], as_zero, atol=1e-9)
    vid = np.repeat(np.arange(len(videos)), [len(v[0]) for v in videos])
    ours = M.triplet_map(
        np.concatenate([v[0] for v in videos]), np.concatenate([v[1] for v in videos]), vid
    )[1]
    assert ours > ref["mAP"]  # dropping absent classes, not zeroing them


def test_average_precision_hand_worked():
    """Scores [.9, .8, .8, .1], labels [1, 0, 1, 0]: thresholds .9 (P=1, R=.5),
    .8 (P=2/3, R=1) -> AP = .5 * 1 + .5 * 2/3 = 5/6; an all-negative column is NaN."""
    y = np.array([[1, 0], [0, 0], [1, 0], [0, 0]])
    s = np.array([[0.9, 0.1], [0.8, 0.2], [0.8, 0.3], [0.1, 0.4]])
    ap = M.average_precision(y, s)
    assert abs(ap[0] - 5 / 6) < 1e-15 and np.isnan(ap[1])


def test_arm_conversions_and_summary():
    """Hand-worked: left arm grasps target 4 (verb 1), right arm idle; the score of
    triplet (i, v, t) is P(v | arm i) * P(t | arm i); mAP_vt = (mAP_v + mAP_t) / 2."""
    k = MAPPING.tolist().index([0, 1, 4])
    lab = M.arm_labels_to_triplets([[1, -1]], [[4, -1]], MAPPING)
    assert lab.sum() == 1 and lab[0, k] == 1
    # sims.vocab style nulls: verb 3, target 13 (the last ids)
    lab2 = M.arm_labels_to_triplets([[1, 3]], [[4, 13]], MAPPING, null_verb=3, null_target=13)
    np.testing.assert_array_equal(lab, lab2)
    vs = np.full((1, 2, 3), 1 / 3)
    ts = np.full((1, 2, 13), 1 / 13)
    vs[0, 0] = [0.2, 0.7, 0.1]
    sc = M.arm_scores_to_triplets(vs, ts, MAPPING)
    assert abs(sc[0, k] - 0.7 / 13) < 1e-15
    assert abs(sc[0, MAPPING.tolist().index([1, 2, 0])] - 1 / 39) < 1e-15
    with pytest.raises(ValueError, match="verbs"):
        M.arm_labels_to_triplets([[1, -1]], [[4, -1]], SUBSET[SUBSET[:, 0] == 1])
    rng = np.random.default_rng(0)
    y = (rng.random((40, 78)) < 0.2).astype(int)
    s = rng.random((40, 78))
    vid = np.repeat([0, 1], 20)
    summ = M.triplet_summary(y, s, vid, MAPPING)
    assert summ["mAP_vt"] == 0.5 * (summ["mAP_v"] + summ["mAP_t"])
    assert summ["mAP_ivt"] == M.triplet_map(y, s, vid)[1]
    assert M.component_classes(MAPPING, "it").shape == (26, 2)
