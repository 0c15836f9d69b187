"""SARAS LOSO training: a couple of steps on a tiny synthetic dataset, plus its parts.

References: the kept EdSkResNet evaluated through the model's own full-window
forward (``EdSkResNet.__call__`` on causal windows, i.e. what the streaming
predictor computes) must reproduce the predictions the two-stage trainer
scored; sklearn's row-normalised confusion matrix; hand-worked look-ahead
shifts, fold splits and the edit-before-accuracy selection rule.
"""

import glob
import json
import os

import flax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from common.errors import UserError
from jspartan.config import load_config
from jspartan.data import dataset as D
from jspartan.data.kinematics import kinematics_of
from jspartan.models import EdSkResNet
from jspartan.models.inputs import causal_window
from sims import saras_layout as S
from sims import saras_operator_modes as SOM
from training import saras as TS
from training import saras_data as SD
from training.saras_plots import confusion

# The module fixture is built once, on one worker (conftest.py).
pytestmark = pytest.mark.xdist_group("saras-training")

N_REC, T_LEN = 3, 40


def _synthetic_dataset(root):
    """Three 4 s recordings: tips sweep across the board, actions in 5-frame blocks."""
    entries = []
    for i in range(N_REC):
        t = np.linspace(0, 1, T_LEN, dtype=np.float32)[:, None]
        tip = np.zeros((T_LEN, 2, 4), np.float32)
        tip[:, 0, :3] = np.asarray(S.MS_HOME) + t * np.array([0.02 * (i + 1), 0.03, -0.02])
        tip[:, 1, :3] = np.asarray(S.AS_HOME) - t * np.array([0.03, -0.02 * i, 0.01])
        ring = np.concatenate([S.PARK_XY, np.full((4, 1), 0.0016)], 1).astype(np.float32)
        ring[0] = tip[0, 0, :3] * np.array([1, 1, 0]) + np.array([0, 0, 0.0016])
        action = (np.arange(T_LEN) * 8 // T_LEN).astype(np.int8)
        ep = {
            "ring_pos": np.repeat(ring[None], T_LEN, 0),
            "tip": tip,
            "ring_quat": np.tile(np.array([1.0, 0, 0, 0], np.float32), (T_LEN, 4, 1)),
            "tip_vel": np.zeros_like(tip),
            "grip": np.where(action[:, None] % 2, 0.2, 1.0).repeat(2, 1),
            "held": -np.ones((T_LEN, 2), np.int8),
            "action": action,
            "phase": SOM.PHASE_OF_ACTION[action].astype(np.int8),
            "mode": np.zeros((T_LEN, 2), np.int8),
            "ring": np.int32(0),
            "colour": np.int32(0),
            "orient": np.int32(i % 4),
            "render_seed": np.int64(7 + i),
            "user": np.int32(0),
            "complete": np.bool_(True),
        }
        sha = D.write_episode(root, i, ep)
        entries.append(
            {"index": i, "file": D.episode_name(i), "sha256": sha, "user": 0, "frames": T_LEN}
        )
    D.write_manifest(
        root,
        {
            "format": D.FORMAT_VERSION,
            "task": "saras",
            "config": {},
            "seed": 0,
            "versions": {},
            "episodes": entries,
            "fps": 10.0,
        },
    )


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("saras_train")
    root = str(base / "data")
    _synthetic_dataset(root)
    cfg = load_config(
        "configs/saras.py:tiny",
        [
            f"train.dataset={root}",
            "train.select_on=val",
            "train.variants=('EdSkResNet',)",
            "train.lookahead_s=(0.0, 0.5)",
        ],
    )
    work = str(base / "work")
    return cfg, work, TS.train_and_evaluate(cfg, work, log=lambda *a: None)


def test_results_layout(trained):
    """Two LOSO folds, an EdSkResNet row and a 0.5 s look-ahead row, with the outputs on disk."""
    cfg, work, out = trained
    assert out["folds"] == 2 and out["recordings"] == N_REC
    assert set(out["rows"]) == {"EdSkResNet", "EdSkResNet+0.5s"}
    for row in out["rows"].values():
        for sel in ("val_selected", "test_selected"):
            assert [f["test_recording"] for f in row[sel]["folds"]] == [0, 1]
            assert 0.0 <= row[sel]["mean"]["accuracy"] <= 100.0
    for name in ("results.json", "confusion.png", "ribbons.png", "models/EdSkResNet.msgpack"):
        assert os.path.exists(os.path.join(work, name)), name
    with open(os.path.join(work, "results.json")) as f:
        assert json.load(f)["rows"].keys() == out["rows"].keys()
    cm = np.asarray(out["confusion_EdSkResNet"])
    np.testing.assert_allclose(cm.sum(1), 1.0, atol=1e-3)


def test_kept_model_reproduces_its_scored_predictions(trained):
    """The saved median EdSkResNet, run through EdSkResNet.__call__ on the causal window
    ending at each step (frames + kinematics, the padding rule), predicts what the
    two-stage trainer scored for that fold's test recording."""
    cfg, work, out = trained
    row = out["rows"]["EdSkResNet"]["val_selected"]
    fold = row["median_fold"]
    rec = row["folds"][fold]["test_recording"]
    model = EdSkResNet.from_config(cfg.model, variant="EdSkResNet")
    (cache,) = glob.glob(os.path.join(work, "frames_*.npz"))
    frames = np.load(cache)[f"ep{rec}"]
    ep = D.read_episode(cfg.train.dataset, rec)
    kin = kinematics_of(ep)
    n = model.seq_len + model.history
    fw = jnp.stack([causal_window(frames, t, n) for t in range(T_LEN)])
    kw = jnp.stack([causal_window(kin, t, n) for t in range(T_LEN)])
    shapes = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), fw[:1], kw[:1]))
    with open(os.path.join(work, "models", "EdSkResNet.msgpack"), "rb") as f:
        variables = flax.serialization.from_bytes(
            jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), shapes), f.read()
        )
    pred = np.asarray(jnp.argmax(model.apply(variables, fw, kw)["logits"][:, -1], -1))
    scored = np.asarray(row["test_predictions"][fold])
    assert np.mean(pred == scored) >= 0.95  # argmax near-ties may flip under other batch shapes


def test_parts_against_hand_worked_cases():
    """Look-ahead shift, LOSO folds with a selection recording, the selection rule,
    and the confusion matrix against sklearn's normalize='true'."""
    from sklearn.metrics import confusion_matrix

    np.testing.assert_array_equal(SD.shifted(np.array([0, 0, 1, 1, 2]), 2), [1, 1, 2, 2, 2])
    tc = load_config("configs/saras.py:tiny", ["train.select_on=val", "train.folds=0"]).train
    assert SD.folds(3, tc) == [(0, 1, [2]), (1, 2, [0]), (2, 0, [1])]
    with pytest.raises(UserError):
        SD.folds(2, tc)
    assert TS._better({"edit": 90.0, "accuracy": 50.0}, {"edit": 80.0, "accuracy": 99.0})
    assert not TS._better({"edit": 80.0, "accuracy": 60.0}, {"edit": 80.0, "accuracy": 61.0})
    by_acc = lambda a, b: TS._better(a, b, "accuracy")  # noqa: E731
    assert not by_acc({"edit": 90.0, "accuracy": 50.0}, {"edit": 80.0, "accuracy": 99.0})
    assert by_acc({"edit": 81.0, "accuracy": 60.0}, {"edit": 80.0, "accuracy": 60.0})
    # Class weights: 1/sqrt(frequency), mean 1 over the frames. Labels 0 x3, 1 x1 (+1 each):
    # frequencies 4/6, 2/6 -> raw 1/sqrt(2/3), 1/sqrt(1/3), divided by their frame mean.
    w = np.asarray(TS.class_weights(np.array([0, 0, 0, 1]), 2, "sqrt_inv"))
    raw = np.array([1 / np.sqrt(4 / 6), 1 / np.sqrt(2 / 6)])
    np.testing.assert_allclose(w, raw / (raw @ [4 / 6, 2 / 6]), rtol=1e-6)
    np.testing.assert_array_equal(TS.class_weights(np.array([0, 1]), 3, "none"), np.ones(3))
    with pytest.raises(UserError, match="class_weight"):
        TS.class_weights(np.array([0]), 2, "inverse")
    # Late-position weights ((t + 1) / L) ** power, mean 1: L = 4, power 1 -> 0.4 .. 1.6.
    np.testing.assert_allclose(TS._late_weights(4, 1.0), [0.4, 0.8, 1.2, 1.6], rtol=1e-6)
    np.testing.assert_allclose(TS._late_weights(3, 0.0), [1.0, 1.0, 1.0])
    rng = np.random.default_rng(0)
    y = [rng.integers(0, 8, 50) for _ in range(3)]
    p = [rng.integers(0, 8, 50) for _ in range(3)]
    ref = confusion_matrix(np.concatenate(y), np.concatenate(p), labels=range(8), normalize="true")
    np.testing.assert_allclose(confusion(y, p), ref, atol=1e-12)
