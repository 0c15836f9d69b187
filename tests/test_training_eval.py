"""Evaluation: metrics of perfect predictions (hand-known values: accuracy 1,
MAE 0, AP 1, edit 100) and the elapsed-time prior on a fixed schedule (exact)."""

import numpy as np

from jspartan import metrics as M
from jspartan.models.prior import PhasePrior
from sims import vocab
from training.evaluate import compute_metrics


def _episode(n, shift=0):
    phase = np.minimum((np.arange(n) + shift) // 10, 5)
    verb = np.stack([np.arange(n) % 3, np.full(n, vocab.NULL_VERB)], 1)
    target = np.stack(
        [
            np.where(np.arange(n) % 3 == 2, vocab.T_PEG["red"], vocab.T_RING["red"]),
            np.full(n, vocab.NULL_TARGET),
        ],
        1,
    )
    ant = M.anticipation_targets(phase, 6, 2.0, 1.0)
    return {"phase": phase, "verb": verb, "target": target, "ant": ant}


def _perfect(lab):
    eye = lambda x, k: np.eye(k)[x]
    return {
        "phase_probs": eye(lab["phase"], 6),
        "anticipation": lab["ant"],
        "verb_probs": eye(lab["verb"], 4),
        "target_probs": eye(lab["target"], 14),
    }


def test_perfect_predictions_score_perfectly():
    labels = [_episode(70), _episode(65, shift=3)]
    m = compute_metrics(labels, [_perfect(x) for x in labels], 6, 2.0)
    assert m["phase_accuracy"] == 1.0 and m["phase_accuracy_pooled"] == 1.0
    assert m["phase_edit"] == 100.0 and m["phase_jaccard"] == 1.0
    assert m["ant_wMAE"] == 0.0 and m["ant_inMAE"] == 0.0
    for k in ("mAP_v", "mAP_t", "mAP_ivt", "mAP_vt", "mAP_ivt_global"):
        assert abs(m[k] - 1.0) < 1e-12, k
    assert m["test_frames"] == 135


def test_wrong_phase_lowers_accuracy_by_the_wrong_fraction():
    lab = _episode(60)
    pred = _perfect(lab)
    pred["phase_probs"] = pred["phase_probs"].copy()
    pred["phase_probs"][:6] = np.eye(6)[5]  # frames 0-5 (phase 0) predicted as phase 5
    m = compute_metrics([lab], [pred], 6, 2.0)
    assert abs(m["phase_accuracy"] - 54 / 60) < 1e-12


def test_prior_recovers_a_fixed_schedule():
    """Training episodes all follow phase = t // 10 s: the prior predicts it exactly."""
    train = [_episode(60) for _ in range(3)]
    prior = PhasePrior.fit(train, 1.0, 1.0, 6, 4, 14)
    pred = prior.predict(75, 1.0)  # longer than any training episode: last bin repeats
    np.testing.assert_array_equal(pred["phase_probs"].argmax(-1)[:60], train[0]["phase"])
    np.testing.assert_allclose(pred["anticipation"][:60], train[0]["ant"])
    # 10 s bins: the anticipation is the bin mean of the targets (hand-computed).
    coarse = PhasePrior.fit(train, 1.0, 10.0, 6, 4, 14).predict(60, 1.0)
    np.testing.assert_allclose(coarse["anticipation"][13], train[0]["ant"][10:20].mean(0))
    assert (pred["phase_probs"].argmax(-1)[60:] == 5).all()
    np.testing.assert_allclose(pred["verb_probs"].sum(-1), 1.0)
