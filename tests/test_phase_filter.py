"""The causal phase filter (``jspartan.models.phase_filter``) and the evaluation set file.

References: the forward filter against brute-force enumeration of every phase path of a
short sequence (the exact posterior of the last state given frames <= t under the same
HMM); the JAX step against the numpy filter; the streaming predictor's ``phase_filtered``
against the filter of its own ``phase`` output; the evaluation set against scoring the
same episodes from their dataset.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from common.errors import UserError
from jspartan.models.phase_filter import PhaseFilter, hysteresis, moving_average


def _random_probs(rng, t, p):
    x = rng.random((t, p)) ** 3
    return x / x.sum(1, keepdims=True)


def test_fit_counts_transitions_with_pseudo_counts():
    f = PhaseFilter.fit(
        [np.array([0, 0, 0, 1, 1, 2]), np.array([0, 1])], 3, pseudo=1.0, divide_prior=True
    )
    # Row 0: pairs 0->0 twice, 0->1 twice; + 1 each: (3, 3, 1) / 7.
    np.testing.assert_allclose(np.exp(f.log_trans[0]), [3 / 7, 3 / 7, 1 / 7])
    np.testing.assert_allclose(np.exp(f.log_init), [3 / 5, 1 / 5, 1 / 5])
    np.testing.assert_allclose(np.exp(f.log_prior), [5 / 11, 4 / 11, 2 / 11])
    with pytest.raises(UserError, match="outside 0..2"):
        PhaseFilter.fit([np.array([0, 3])], 3)
    fwd = PhaseFilter.fit([np.array([0, 1, 0, 1, 2])], 3, backward=False)
    assert np.exp(fwd.log_trans[1, 0]) < 1e-20 and np.exp(fwd.log_trans[1, 1]) > 0.0
    np.testing.assert_allclose(PhaseFilter.fit([np.arange(3)], 3).log_prior, -np.log(3))


def test_forward_filter_equals_enumeration():
    rng = np.random.default_rng(0)
    p, t = 3, 5
    f = PhaseFilter.fit([rng.integers(0, p, 30) for _ in range(3)], p, beta=0.7, divide_prior=True)
    probs = _random_probs(rng, t, p)
    got = f.filter(probs)
    a, pi0 = np.exp(f.log_trans), np.exp(f.log_init)
    e = (probs / np.exp(f.log_prior)) ** 0.7
    for s in range(t):
        post = np.zeros(p)
        for path in itertools.product(range(p), repeat=s + 1):
            w = pi0[path[0]] * e[0, path[0]]
            for k in range(1, s + 1):
                w *= a[path[k - 1], path[k]] * e[k, path[k]]
            post[path[-1]] += w
        np.testing.assert_allclose(got[s], post / post.sum(), rtol=1e-9, err_msg=f"t={s}")


def test_jax_step_equals_numpy_filter_and_restarts():
    rng = np.random.default_rng(1)
    f = PhaseFilter.fit([np.repeat(np.arange(6), 20)], 6)
    probs = _random_probs(rng, 12, 6)
    want = f.filter(probs)
    step = jax.jit(f.step)
    b = f.init_belief(2)
    for t in range(12):
        first = jnp.array([t == 0, t == 0 or t == 7])
        both = jnp.asarray(np.stack([probs[t], probs[t - 7 if t >= 7 else t]]), jnp.float32)
        b = step(b, both, first)
        np.testing.assert_allclose(np.exp(b[0]), want[t], rtol=2e-4, atol=1e-6)
        if t >= 7:  # the second stream restarted at t = 7
            np.testing.assert_allclose(np.exp(b[1]), want[t - 7], rtol=2e-4, atol=1e-6)


def test_filter_removes_flicker_of_ordered_phases():
    """A sequence 0..5 (20 frames each) read by a noisy classifier that flips to a random
    phase on 15 % of frames: the filtered argmax has fewer segments and higher accuracy."""
    from jspartan.metrics import edit_score

    rng = np.random.default_rng(2)
    y = np.repeat(np.arange(6), 20)
    f = PhaseFilter.fit([np.repeat(np.arange(6), n) for n in (15, 20, 25)], 6, beta=0.5)
    raw = y.copy()
    flip = rng.random(len(y)) < 0.15
    raw[flip] = rng.integers(0, 6, flip.sum())
    probs = np.full((len(y), 6), 0.04)
    probs[np.arange(len(y)), raw] = 0.8
    smooth = np.argmax(f.filter(probs), -1)
    assert edit_score(y, smooth) > edit_score(y, raw) + 20
    assert np.mean(smooth == y) >= np.mean(raw == y)
    assert f.to_dict() == PhaseFilter.from_dict(f.to_dict()).to_dict()
    with pytest.raises(UserError, match="not a phase filter"):
        PhaseFilter.from_dict({"beta": 1.0})


def test_alternatives_are_causal():
    rng = np.random.default_rng(3)
    probs = _random_probs(rng, 30, 6)
    ma = moving_average(probs, 4)
    np.testing.assert_allclose(ma[10], probs[7:11].mean(0))
    np.testing.assert_allclose(ma[1], probs[:2].mean(0))
    np.testing.assert_array_equal(
        hysteresis(np.array([0, 1, 0, 1, 1, 1, 2, 2]), 2), [0, 0, 0, 0, 1, 1, 1, 2]
    )
    for k in (1, 3):  # an output never depends on later frames
        raw = rng.integers(0, 6, 30)
        full = hysteresis(raw, k)
        assert all((hysteresis(raw[: t + 1], k) == full[: t + 1]).all() for t in range(30))


def test_streamer_phase_filtered_is_the_filter_of_its_phase_output():
    from jspartan.models import SpartanNet, spartan_tiny_config
    from jspartan.models.testing import random_variables
    from jspartan.streaming import SpartanStreamer

    model = SpartanNet.from_config(spartan_tiny_config())
    f = PhaseFilter.fit([np.repeat(np.arange(6), 3)], 6)
    frames = jnp.asarray(np.random.default_rng(4).random((1, 6, 32, 32, 3)), jnp.float32)
    v = random_variables(model, frames[:, :1])
    streamer = SpartanStreamer(model, phase_filter=f)
    state = streamer.init(v, 1)
    step = streamer.jit_step()
    probs, filt = [], []
    for t in range(6):
        state, out = step(state, frames[:, t])
        probs.append(np.asarray(jax.nn.softmax(out["phase"][0])))
        filt.append(np.asarray(out["phase_filtered"][0]))
    np.testing.assert_allclose(np.stack(filt), f.filter(np.stack(probs)), rtol=1e-4, atol=1e-6)
    with pytest.raises(UserError, match="phase filter of 3 phases"):
        SpartanStreamer(model, phase_filter=PhaseFilter.fit([np.arange(3)], 3))


def test_eval_set_holds_the_scored_frames_and_scores_the_shipped_network(tmp_path, monkeypatch):
    """An evaluation set written from a dataset's test episodes holds exactly the states and
    labels that scoring those episodes from the dataset reads (so the metrics agree), and
    ``jspartan eval`` without --workdir/--data scores the shipped network on it."""
    from jspartan import weights as JW
    from jspartan.config import load_config
    from jspartan.data import dataset as D
    from jspartan.data import evalset
    from jspartan.data import splits as S
    from training import evaluate as E
    from training import pipeline as PL
    from training.synthetic import write_synthetic_dataset

    data = str(tmp_path / "data")
    write_synthetic_dataset(data, n_episodes=6, n_frames=60, users=3)
    cfg = load_config("configs/spartan.py:tiny", ["model.num_filters=4", "train.renderer=splat"])
    model = PL.build_model(cfg)
    h, w = cfg.model.image_size
    x = jnp.zeros((1, cfg.model.long_len, h, w, 3))
    variables = model.init({"params": jax.random.PRNGKey(0), "dropout": jax.random.PRNGKey(1)}, x)
    sp = S.make_split(D.open_dataset(data), "paper", 0)
    pf = E.fit_phase_filter(cfg, data, D.open_dataset(data), sp["train"])
    monkeypatch.setattr(JW, "shipped_path", lambda kind: str(tmp_path / f"{kind}.safetensors"))
    monkeypatch.setattr(JW, "shipped_eval_path", lambda: str(tmp_path / "eval.npz"))
    with pytest.raises(UserError, match="no shipped spartan weights"):
        E.evaluate_shipped(None)
    JW.save(JW.shipped_path("spartan"), variables, cfg, "spartan", {"phase_filter": pf.to_dict()})
    with pytest.raises(UserError, match="no evaluation set"):
        E.evaluate_shipped(None)
    evalset.write(JW.shipped_eval_path(), data, sp["test"])
    es = evalset.read(JW.shipped_eval_path())
    eps, labels, _ = E._episodes(cfg, data, D.open_dataset(data), sp["test"])
    for a, lab, b in zip(eps, labels, es["episodes"]):
        assert a["index"] == b["index"]
        for k in ("ring_pos", "ring_quat", "tip", "grip"):
            np.testing.assert_array_equal(a[k][lab["frames"]], b[k])
        lb = E.label_episode(b, 1, 6, cfg.model.horizon, 1.0)
        for k in ("phase", "verb", "target", "ant"):
            np.testing.assert_array_equal(lab[k], lb[k])
    got = E.evaluate_shipped(None)
    assert got["eval_set"]["episodes"] == sp["test"] and got["test_episodes"] == len(sp["test"])
    assert got["phase_filter"] == pf.to_dict()
    for k in ("phase_accuracy", "phase_accuracy_smoothed", "phase_edit_smoothed", "mAP_ivt"):
        assert got[k] is not None, k
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nope")
    with pytest.raises(UserError, match="not an evaluation set"):
        evalset.read(str(bad))
