"""Phase recognition and anticipation metrics.

Compared: pooled per-phase precision/recall/Jaccard against scikit-learn's
``precision_recall_fscore_support`` and ``jaccard_score``; video-wise scores
against per-video scikit-learn results with absent phases set to NaN and
nanmean (the Cholec80 script's rule); anticipation targets on a hand-worked
sequence; the MAEs against a port of Rivoir et al.'s evaluation loop
(``test_scores``: per class masks on pooled frames, then mean over classes).
"""

import warnings

import numpy as np
from sklearn.metrics import jaccard_score, precision_recall_fscore_support

import jspartan.metrics as M


def _data(rng, n_videos=5, n_phases=4):
    ys, ps = [], []
    for v in range(n_videos):
        n = int(rng.integers(10, 40))
        y = rng.integers(0, n_phases - (v == 0), n)  # video 0 lacks the last phase
        p = np.where(rng.random(n) < 0.7, y, rng.integers(0, n_phases, n))
        ys.append(y), ps.append(p)
    return ys, ps


def test_phase_metrics_vs_sklearn():
    rng = np.random.default_rng(0)
    ys, ps = _data(rng)
    y, p = np.concatenate(ys), np.concatenate(ps)
    vid = np.repeat(np.arange(len(ys)), [len(a) for a in ys])
    r = M.phase_metrics(y, p, 4, vid, mode="pooled")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prec, rec, _, _ = precision_recall_fscore_support(
            y, p, labels=range(4), zero_division=np.nan
        )
        jac = jaccard_score(y, p, labels=range(4), average=None)
    np.testing.assert_allclose(r["precision_per_phase"], prec, atol=1e-12)
    np.testing.assert_allclose(r["recall_per_phase"], rec, atol=1e-12)
    np.testing.assert_allclose(r["jaccard_per_phase"], jac, atol=1e-12)
    assert abs(r["accuracy"] - np.mean(y == p)) < 1e-12

    per = {"precision": [], "recall": [], "jaccard": []}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for a, b in zip(ys, ps):
            pr, rc, _, _ = precision_recall_fscore_support(
                a, b, labels=range(4), zero_division=np.nan
            )
            jc = jaccard_score(a, b, labels=range(4), average=None, zero_division=0)
            absent = np.bincount(a, minlength=4) == 0
            for k, v in zip(per, (pr, rc, jc)):
                v = v.astype(float)
                v[absent] = np.nan
                per[k].append(v)
        rv = M.phase_metrics(ys, ps, 4, mode="video")
        for k in per:
            ref = np.nanmean(np.stack(per[k]), axis=0)
            np.testing.assert_allclose(rv[f"{k}_per_phase"], ref, atol=1e-12)
            assert abs(rv[k] - np.nanmean(ref)) < 1e-12
    accs = [np.mean(a == b) for a, b in zip(ys, ps)]
    assert abs(rv["accuracy"] - np.mean(accs)) < 1e-12
    assert abs(M.phase_accuracy(ys, ps, mode="video") - np.mean(accs)) < 1e-12
    assert abs(M.phase_accuracy(y, p, vid) - np.mean(y == p)) < 1e-12


def test_anticipation_targets_hand_worked():
    """fps 1, H = 3 s = 0.05 min; phases 0 0 1 1 1 0 2 over 7 frames. Phase 1
    starts at frame 2: frames 0, 1 are 2 and 1 s away; after its last frame it
    never returns -> H. Phase 2 starts at frame 6: frame 3 is 3 s away = H."""
    t = M.anticipation_targets([0, 0, 1, 1, 1, 0, 2], 3, 0.05, 1)
    sec = t * 60
    np.testing.assert_allclose(sec[:, 0], [0, 0, 3, 2, 1, 0, 3])
    np.testing.assert_allclose(sec[:, 1], [2, 1, 0, 0, 0, 3, 3])
    np.testing.assert_allclose(sec[:, 2], [3, 3, 3, 3, 2, 1, 0])
    assert np.sum(t == 0.05) == 8  # exact, so the out-of-horizon test is exact


def _ref_rivoir(prediction, target, horizon):
    """Port of Rivoir et al.'s test_scores loop (rows = classes, columns = frames)."""
    res = {k: [] for k in ("wMAE", "oMAE", "inMAE", "pMAE", "eMAE", "dMAE", "mMAE")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for y, t in zip(prediction, target):
            outside_horizon = t == horizon
            inside_horizon = (t < horizon) & (t > 0)
            anticipating = (y > horizon * 0.1) & (y < horizon * 0.9)
            distant = (t > horizon * 0.9) & (t < horizon)
            e_ant = (t < horizon * 0.1) & (t > 0)
            m_ant = (t > horizon * 0.1) & (t < horizon * 0.9)
            res["wMAE"].append(
                np.mean(
                    [
                        np.abs(y[outside_horizon] - t[outside_horizon]).mean(),
                        np.abs(y[inside_horizon] - t[inside_horizon]).mean(),
                    ]
                )
            )
            res["oMAE"].append(np.abs(y[outside_horizon] - t[outside_horizon]).mean())
            res["inMAE"].append(np.abs(y[inside_horizon] - t[inside_horizon]).mean())
            res["pMAE"].append(np.abs(y[anticipating] - t[anticipating]).mean())
            res["eMAE"].append(np.abs(y[e_ant] - t[e_ant]).mean())
            res["dMAE"].append(np.abs(y[distant] - t[distant]).mean())
            res["mMAE"].append(np.abs(y[m_ant] - t[m_ant]).mean())
    return {k: np.mean(v) for k, v in res.items()}


def test_anticipation_mae_vs_rivoir():
    rng = np.random.default_rng(1)
    h, fps = 0.5, 2
    tg = []
    for _ in range(4):
        y = np.repeat(rng.permutation(4), rng.integers(20, 80, 4))
        tg.append(M.anticipation_targets(y, 4, h, fps))
    t = np.concatenate(tg)
    p = np.clip(t + rng.normal(0, 0.1, t.shape), 0, h)
    ours = M.anticipation_mae(t, p, h)
    ref = _ref_rivoir(p.T, t.T, h)
    for k, v in ref.items():
        assert abs(ours[k] - v) < 1e-12, k
    assert (
        ours["per_phase"]["n_in"].sum() + ours["per_phase"]["n_out"].sum() + (t == 0).sum()
        == t.size
    )
