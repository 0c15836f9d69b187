"""Segmentation metrics against the MS-TCN / ED-TCN evaluation code.

Compared: ``edit_score`` and ``f1_at_k`` against a line-by-line port of
MS-TCN's ``eval.py`` (get_labels_start_end_time, levenstein, f_score, the
pooled TP/FP/FN sums) and of ED-TCN's per-video F1 averaging, on random
label sequences with and without background classes; hand-worked examples;
and hypothesis properties (edit = 100 iff segment sequences match, F1@k
non-increasing in k, pooled scores invariant to video order).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jspartan.metrics as M


# --- MS-TCN eval.py, ported verbatim in logic --------------------------------
def _ref_segments(frame_wise_labels, bg_class):
    labels, starts, ends = [], [], []
    last_label = frame_wise_labels[0]
    if frame_wise_labels[0] not in bg_class:
        labels.append(frame_wise_labels[0])
        starts.append(0)
    for i in range(len(frame_wise_labels)):
        if frame_wise_labels[i] != last_label:
            if frame_wise_labels[i] not in bg_class:
                labels.append(frame_wise_labels[i])
                starts.append(i)
            if last_label not in bg_class:
                ends.append(i)
            last_label = frame_wise_labels[i]
    if last_label not in bg_class:
        ends.append(i + 1)
    return labels, starts, ends


def _ref_levenstein(p, y):
    m_row, n_col = len(p), len(y)
    d = np.zeros([m_row + 1, n_col + 1], float)
    for i in range(m_row + 1):
        d[i, 0] = i
    for i in range(n_col + 1):
        d[0, i] = i
    for j in range(1, n_col + 1):
        for i in range(1, m_row + 1):
            if y[j - 1] == p[i - 1]:
                d[i, j] = d[i - 1, j - 1]
            else:
                d[i, j] = min(d[i - 1, j] + 1, d[i, j - 1] + 1, d[i - 1, j - 1] + 1)
    return (1 - d[-1, -1] / max(m_row, n_col)) * 100


def _ref_f_score(recognized, ground_truth, overlap, bg_class):
    p_label, p_start, p_end = _ref_segments(recognized, bg_class)
    y_label, y_start, y_end = _ref_segments(ground_truth, bg_class)
    tp, fp = 0, 0
    hits = np.zeros(len(y_label))
    for j in range(len(p_label)):
        intersection = np.minimum(p_end[j], y_end) - np.maximum(p_start[j], y_start)
        union = np.maximum(p_end[j], y_end) - np.minimum(p_start[j], y_start)
        iou = (1.0 * intersection / union) * np.array(
            [p_label[j] == y_label[x] for x in range(len(y_label))]
        )
        idx = np.array(iou).argmax()
        if iou[idx] >= overlap and not hits[idx]:
            tp += 1
            hits[idx] = 1
        else:
            fp += 1
    fn = len(y_label) - sum(hits)
    return float(tp), float(fp), float(fn)


def _ref_f1(tp, fp, fn):
    with np.errstate(invalid="ignore", divide="ignore"):
        p, r = tp / np.float64(tp + fp), tp / np.float64(tp + fn)
        return float(np.nan_to_num(2.0 * (p * r) / (p + r)) * 100)


def _random_videos(rng, n_videos, n_classes):
    vids = []
    for _ in range(n_videos):
        n = int(rng.integers(5, 60))
        y = np.repeat(rng.integers(0, n_classes, 8), rng.integers(1, 12, 8))[:n]
        p = y.copy()
        flip = rng.random(len(p)) < 0.15
        p[flip] = rng.integers(0, n_classes, flip.sum())
        vids.append((y, p))
    return vids


@pytest.mark.parametrize("bg", [(), (0,), (0, 2)])
def test_matches_mstcn_and_edtcn(bg):
    rng = np.random.default_rng(len(bg))
    vids = _random_videos(rng, 12, 4)
    # Drop videos that are all background in both (the references divide by 0).
    vids = [
        (y, p)
        for y, p in vids
        if len(_ref_segments(list(y), bg)[0]) and len(_ref_segments(list(p), bg)[0])
    ]
    ys, ps = [v[0] for v in vids], [v[1] for v in vids]
    ref_edit = np.mean(
        [
            _ref_levenstein(_ref_segments(list(p), bg)[0], _ref_segments(list(y), bg)[0])
            for y, p in vids
        ]
    )
    assert abs(M.edit_score(ys, ps, bg_classes=bg) - ref_edit) < 1e-9
    pooled = M.f1_at_k(ys, ps, bg_classes=bg, mode="pooled")
    video = M.f1_at_k(ys, ps, bg_classes=bg, mode="video")
    for tau in (0.1, 0.25, 0.5):
        counts = np.array([_ref_f_score(list(p), list(y), tau, bg) for y, p in vids])
        assert abs(pooled[f"F1@{round(tau * 100)}"] - _ref_f1(*counts.sum(axis=0))) < 1e-9
        assert abs(video[f"F1@{round(tau * 100)}"] - np.mean([_ref_f1(*c) for c in counts])) < 1e-9
    # Stacked arrays + video_ids give the same numbers as lists of videos.
    vid = np.repeat(np.arange(len(vids)), [len(y) for y in ys])
    assert M.f1_at_k(np.concatenate(ys), np.concatenate(ps), vid, bg_classes=bg) == pooled
    acc = np.mean(np.concatenate(ys) == np.concatenate(ps)) * 100
    assert abs(M.frame_accuracy(ys, ps) - acc) < 1e-12


def test_hand_worked():
    """GT  A A A B B C C C C C, pred A A B B B C C D C C. GT segments A[0,3) B[3,5)
    C[5,10); pred A[0,2) B[2,5) C[5,7) D[7,8) C[8,10). Edit: pred labels ABCDC vs
    ABC, distance 2 -> (1 - 2/5) * 100 = 60. IoUs: A 2/3, B 2/3, C1 2/5, D 0,
    C2 2/5 (C2 aims at the C already taken by C1). At tau .1/.25: TP 3, FP 2, FN 0
    -> P .6, R 1, F1 75; at tau .5: TP 2 (A, B), FP 3, FN 1 -> P .4, R 2/3, F1 50."""
    y = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 2])
    p = np.array([0, 0, 1, 1, 1, 2, 2, 3, 2, 2])
    assert abs(M.edit_score(y, p) - 60.0) < 1e-12
    f1 = M.f1_at_k(y, p)
    assert (
        abs(f1["F1@10"] - 75) < 1e-9
        and abs(f1["F1@25"] - 75) < 1e-9
        and abs(f1["F1@50"] - 50) < 1e-9
    )
    # Background 3: pred labels ABCC vs ABC: distance 1 -> 75.
    assert abs(M.edit_score(y, p, bg_classes=[3]) - 75.0) < 1e-12
    labels, starts, ends = M.segments(p, bg_classes=[3])
    assert (
        labels.tolist() == [0, 1, 2, 2]
        and starts.tolist() == [0, 2, 5, 8]
        and ends.tolist() == [2, 5, 7, 10]
    )


def test_levenshtein_matches_reference_dp():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = rng.integers(0, 3, rng.integers(0, 9)), rng.integers(0, 3, rng.integers(1, 9))
        d = (1 - _ref_levenstein(list(a), list(b)) / 100) * max(len(a), len(b))
        assert M.levenshtein(a, b) == round(d)


seqs = st.lists(st.integers(0, 3), min_size=1, max_size=30)


def _pair(n):
    seq = st.lists(st.integers(0, 3), min_size=n, max_size=n)
    return st.tuples(seq, seq, st.lists(st.integers(0, 3), max_size=3))


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 30).flatmap(_pair))
def test_edit_100_iff_segments_match(pair):
    a, b, bg = np.array(pair[0]), np.array(pair[1]), tuple(pair[2])
    same = M.segments(a, bg)[0].tolist() == M.segments(b, bg)[0].tolist()
    assert (M.edit_score(a, b, bg_classes=bg) == 100.0) == same


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(seqs, st.integers(0, 10**6)), min_size=1, max_size=4))
def test_f1_monotone_and_pooled_permutation_invariant(videos):
    rng = np.random.default_rng(videos[0][1])
    ys = [np.array(v[0]) for v in videos]
    ps = [np.where(rng.random(len(y)) < 0.3, rng.integers(0, 4, len(y)), y) for y in ys]
    taus = (0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
    for mode in ("pooled", "video"):
        f = list(M.f1_at_k(ys, ps, overlaps=taus, mode=mode).values())
        assert all(f[i] >= f[i + 1] - 1e-12 for i in range(len(f) - 1))
    perm = rng.permutation(len(ys))
    a = M.segmentation_scores(ys, ps)
    b = M.segmentation_scores([ys[i] for i in perm], [ps[i] for i in perm])
    for k in a:
        assert abs(a[k] - b[k]) < 1e-9
