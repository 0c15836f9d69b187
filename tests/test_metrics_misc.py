"""Complexity, calibration, bad inputs and the bench entry point.

Compared: ``complexity`` on a hand-worked two-episode example; calibration
bins against scikit-learn's ``calibration_curve(strategy="uniform")`` and a
hand-worked ECE; every bad input raises ``ValueError`` naming the argument;
``jspartan bench metrics --quick --json`` runs and reports every group.
"""

import json

import numpy as np
import pytest
from sklearn.calibration import calibration_curve

import jspartan.metrics as M
from jspartan import cli


def test_complexity_hand_worked():
    """Episode 1: phases 0 0 0 1, left 5 5 6 -1, right -1 5 -1 7.
    Episode 2: phases 1 1, left 7 7, right 7 8.
    Active arm-frames: phase 0: 5, 5, 6, 5 -> counts {5: 3, 6: 1};
    phase 1: 7, 7, 7, 7, 8 -> {7: 4, 8: 1}. n = 9.
    H(A|P) = 4/9 H(3/4, 1/4) + 5/9 H(4/5, 1/5); top-1 = (3 + 4) / 9;
    V_0 = {5, 6}, V_1 = {7, 8} -> Jaccard 0. Joint states: (5,-1), (5,5),
    (6,-1), (-1,7), (7,7), (7,8) -> 6. Both active in 3 of 6 frames."""

    def h(*q):
        q = np.array(q)
        return -(q * np.log2(q)).sum()

    r = M.complexity(
        [np.array([0, 0, 0, 1]), np.array([1, 1])],
        [np.array([5, 5, 6, -1]), np.array([7, 7])],
        [np.array([-1, 5, -1, 7]), np.array([7, 8])],
        null_action=-1,
    )
    assert abs(r["cond_entropy_bits"] - (4 / 9 * h(0.75, 0.25) + 5 / 9 * h(0.8, 0.2))) < 1e-12
    assert abs(r["top1_coverage"] - 7 / 9) < 1e-12
    assert r["phase_jaccard"] == 0.0
    assert r["joint_states"] == 6
    assert abs(r["both_active_frac"] - 0.5) < 1e-12
    assert abs(r["action_entropy_bits"] - h(3 / 9, 1 / 9, 4 / 9, 1 / 9)) < 1e-12
    assert r["n_actions"] == 4 and r["n_frames"] == 6


def test_calibration_vs_sklearn():
    rng = np.random.default_rng(0)
    conf = rng.random(500)
    correct = (rng.random(500) < conf**1.5).astype(int)
    r = M.reliability_bins(conf, correct, n_bins=10)
    prob_true, prob_pred = calibration_curve(correct, conf, n_bins=10, strategy="uniform")
    keep = r["count"] > 0
    np.testing.assert_allclose(r["accuracy"][keep], prob_true, atol=1e-12)
    np.testing.assert_allclose(r["confidence"][keep], prob_pred, atol=1e-12)
    ece = np.sum(r["count"][keep] / 500 * np.abs(prob_true - prob_pred))
    assert abs(M.expected_calibration_error(conf, correct, 10) - ece) < 1e-12


def test_ece_hand_worked():
    """Two bins (.5 edge). (N,) confidences .9 right, .8 wrong, .3 right, .4 wrong:
    bin (.5, 1]: conf .85, acc .5; bin [0, .5]: conf .35, acc .5 -> ECE = .5 * .35
    + .5 * .15 = .25. (N, C) probs with max .9 R, .8 W, .7 R, .6 W: one bin,
    conf .75, acc .5 -> ECE .25."""
    conf = np.array([0.9, 0.8, 0.3, 0.4])
    correct = np.array([1, 0, 1, 0])
    assert abs(M.expected_calibration_error(conf, correct, n_bins=2) - 0.25) < 1e-12
    probs = np.array([[0.9, 0.1], [0.8, 0.2], [0.3, 0.7], [0.4, 0.6]])
    labels = np.array([0, 1, 1, 0])
    r = M.reliability_bins(probs, labels, n_bins=2)
    assert r["count"].tolist() == [0, 4] and abs(r["confidence"][1] - 0.75) < 1e-12
    assert abs(M.expected_calibration_error(probs, labels, n_bins=2) - 0.25) < 1e-12


GOOD = dict(y=np.array([0, 1, 1, 2]), p=np.array([0, 1, 2, 2]))


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: M.phase_accuracy([0, 1, 2], [0, 1]), "preds"),
        (lambda: M.phase_metrics([0, 1, 7], [0, 1, 1], 3), "labels"),
        (lambda: M.phase_metrics([], [], 3), "labels"),
        (lambda: M.phase_metrics([0, 1.5], [0, 1], 3), "labels"),
        (lambda: M.anticipation_targets([0, 1], 2, 0.01, 1), "horizon_min"),
        (lambda: M.anticipation_mae(np.zeros((3, 2)), np.full((3, 2), np.nan), 1.0), "preds"),
        (lambda: M.anticipation_mae(np.full((3, 2), 2.0), np.zeros((3, 2)), 1.0), "targets"),
        (lambda: M.triplet_map(np.eye(3), np.full((3, 3), np.nan)), "scores"),
        (lambda: M.triplet_map(np.eye(3), np.eye(4)), "scores"),
        (lambda: M.triplet_map(np.eye(3) * 2, np.eye(3)), "labels"),
        (lambda: M.triplet_map(np.zeros((3, 3)), np.eye(3)), "labels"),
        (lambda: M.triplet_map(np.eye(3), np.eye(3), component="v"), "mapping"),
        (lambda: M.triplet_map(np.eye(3), np.eye(3), video_ids=[0, 1]), "video_ids"),
        (lambda: M.triplet_map(np.eye(3), np.eye(3), video_ids=[0, 1, 0]), "video_ids"),
        (lambda: M.triplet_map(np.eye(3), np.eye(3), mode="frame"), "mode"),
        (lambda: M.edit_score([GOOD["y"]], [GOOD["p"][:3]]), "preds"),
        (lambda: M.f1_at_k(GOOD["y"], GOOD["p"], overlaps=(0.0,)), "overlaps"),
        (lambda: M.edit_score([], []), "labels"),
        (
            lambda: M.complexity([np.zeros(3, int)], [np.zeros(2, int)], [np.zeros(3, int)], -1),
            "left_actions[0]",
        ),
        (lambda: M.complexity([], [], [], -1), "phases"),
        (lambda: M.expected_calibration_error(np.array([0.5, np.nan]), [1, 0]), "probs"),
        (lambda: M.expected_calibration_error(np.array([0.5, 1.5]), [1, 0]), "probs"),
        (lambda: M.expected_calibration_error(np.array([[0.5, 0.5]]), [3]), "labels"),
    ],
)
def test_bad_input_raises_naming_argument(call, name):
    with pytest.raises(ValueError, match=f"'{name}'".replace("[", r"\[").replace("]", r"\]")):
        call()


def test_bench_quick(capsys):
    assert cli.main(["bench", "metrics", "--quick", "--json", "--fps", "1,5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["fps"] for r in out["results"]] == [1.0, 5.0]
    groups = {"phase", "anticipation", "triplet", "segmentation", "complexity", "calibration"}
    assert set(out["results"][0]["seconds"]) == groups
    assert out["results"][0]["frames"] == 4 * 60
