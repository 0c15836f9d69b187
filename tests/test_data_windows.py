"""Windowing: chunk windows against the padding rule's reference ``causal_window``,
sampler labels against the stored episode arrays, and the chunked forward
(each frame embedded once) against the per-window SpartanNet forward."""

import jax
import jax.numpy as jnp
import numpy as np

from jspartan.data import windows as W
from jspartan.models import SpartanNet, causal_window, spartan_tiny_config
from training import pipeline as PL
from training.synthetic import synthetic_episode


def test_episode_window_index_matches_causal_window():
    """Every row equals models.inputs.causal_window (the padding rule's reference)."""
    x = np.arange(7) * 10
    idx = W.episode_window_index(7, 4)
    for t in range(7):
        np.testing.assert_array_equal(x[idx[t]], np.asarray(causal_window(x, t, 4)))


def test_window_index_rows_are_consecutive():
    idx = W.window_index(10, 4)
    assert idx.shape == (7, 4)
    np.testing.assert_array_equal(idx[3], [3, 4, 5, 6])


def _episodes():
    rng = np.random.default_rng(0)
    eps = []
    for i in range(3):
        e = synthetic_episode(rng, 40 + 7 * i, i)
        e = {k: e[k] for k in W.STATE_FIELDS + W.LABEL_FIELDS}
        e["ant"] = np.random.default_rng(i).random((len(e["phase"]), 6)).astype(np.float32)
        eps.append(e)
    return eps


def test_sampler_labels_and_states_come_from_the_sampled_frames():
    """Each prediction position's labels are the episode's at the window's last frame,
    and the last state of that window is the same frame (hand-checked by search)."""
    eps = _episodes()
    s = W.ChunkSampler(eps, batch_size=8, chunk_len=6, long_len=3, fps=10.0, label_hz=1.0, seed=3)
    b = s.batch(5)
    assert b["states"]["tip"].shape == (8, 6, 2, 4)
    assert b["labels"]["phase"].shape == (8, 4) and b["labels"]["ant"].shape == (8, 4, 6)
    for j in range(8):
        # Locate the episode and frames by matching the (unique, noisy) ring positions.
        for p in range(4):
            if b["labels"]["mask"][j, p] == 0:
                continue
            rp = b["states"]["ring_pos"][j, p + 2]
            hits = [
                (ei, f)
                for ei, e in enumerate(eps)
                for f in range(len(e["phase"]))
                if np.array_equal(e["ring_pos"][f], rp)
            ]
            assert len(hits) == 1
            ei, f = hits[0]
            assert b["labels"]["phase"][j, p] == eps[ei]["phase"][f]
            np.testing.assert_array_equal(b["labels"]["ant"][j, p], eps[ei]["ant"][f])
            np.testing.assert_array_equal(b["labels"]["verb"][j, p], eps[ei]["verb"][f])


def test_sampler_is_a_function_of_seed_and_step():
    eps = _episodes()
    a = W.ChunkSampler(eps, 4, 6, 3, 10.0, 1.0, seed=1)
    b = W.ChunkSampler(eps, 4, 6, 3, 10.0, 1.0, seed=1)
    x, y, z = a.batch(7), b.batch(7), b.batch(8)
    np.testing.assert_array_equal(x["states"]["tip"], y["states"]["tip"])
    assert not np.array_equal(x["states"]["tip"], z["states"]["tip"])
    # Label frames: 8 + ... per episode at 1 Hz; an epoch covers them once.
    assert a.label_frames == sum(len(range(0, len(e["phase"]), 10)) for e in eps)
    assert a.steps_per_epoch == int(np.ceil(a.label_frames / (4 * 4)))


def test_chunked_forward_equals_per_window_forward():
    """window_outputs over chunk embeddings == SpartanNet(window frames) for each window."""
    cfg = spartan_tiny_config()
    model = SpartanNet.from_config(cfg)
    t = cfg.long_len
    c = t + 2
    frames = jax.random.uniform(jax.random.PRNGKey(0), (1, c, 32, 32, 3))
    variables = jax.jit(model.init)(jax.random.PRNGKey(1), frames[:, :t])

    @jax.jit
    def chunked(frames):
        emb = model.apply(variables, frames[0], method=model.embed)[None]
        return PL.window_outputs(model, variables, emb, jnp.asarray(W.window_index(c, t)), False)

    out = chunked(frames)
    ref_fn = jax.jit(lambda f: model.apply(variables, f))  # per-window reference forward
    for p in range(c - t + 1):
        ref = ref_fn(frames[:, p : p + t])
        for k in ("phase", "anticipation", "verb_left", "target_right"):
            np.testing.assert_allclose(out[k][0, p], ref[k][0], rtol=2e-5, atol=2e-5)
