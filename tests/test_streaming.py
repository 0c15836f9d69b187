"""Streaming predictors against the full-window forward, at every step incl. warm-up.

Reference: the model's own full-window forward (BatchNorm in inference form,
not folded) on the window ending at each step under the padding rule; the
streamer folds BN and keeps buffers, so agreement checks both.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from common.errors import UserError
from jspartan.models import (
    EdSkResNet,
    SpartanNet,
    causal_window,
    saras_tiny_config,
    spartan_tiny_config,
)
from jspartan.models.testing import random_variables
from jspartan.streaming import SarasStreamer, SpartanStreamer


def _windows(x, steps, length):
    """(B, S, ...) -> (B * S, length, ...): window ending at each step, padding rule."""
    w = jnp.stack(
        [jax.vmap(lambda a, t=t: causal_window(a, t, length))(x) for t in range(steps)], 1
    )
    return w.reshape((-1, length) + x.shape[2:])


def test_spartan_stream_equals_full_window():
    model = SpartanNet.from_config(spartan_tiny_config())
    t_len, steps, b = model.long_len, model.long_len + 3, 2
    frames = jnp.asarray(np.random.default_rng(0).random((b, steps, 32, 32, 3)), jnp.float32)
    v = random_variables(model, frames[:, :1])
    full = jax.jit(model.apply)(v, _windows(frames, steps, t_len))
    streamer = SpartanStreamer(model)
    state = streamer.init(v, b)
    step = streamer.jit_step()  # donates the state
    for t in range(steps):
        state, out = step(state, frames[:, t])
        for k, val in out.items():
            ref = full[k].reshape((b, steps) + full[k].shape[1:])[:, t]
            np.testing.assert_allclose(val, ref, rtol=1e-4, atol=1e-5, err_msg=f"{k} step {t}")
    if hasattr(step, "_cache_size"):  # private jax API: guard against its removal
        assert step._cache_size() == 1  # no recompilation across steps
    np.testing.assert_array_equal(state.count, steps)


@pytest.mark.parametrize(
    "variant,num_filters", [("EdSkResNet", 0), ("kClass", 0), ("sResNet", 0), ("EdSkResNet", 4)]
)
def test_saras_stream_equals_full_window(variant, num_filters):
    cfg = saras_tiny_config(variant)
    cfg.num_filters = num_filters  # a narrower backbone changes the buffered feature width
    model = EdSkResNet.from_config(cfg)
    n = model.seq_len + model.history
    steps, b = n + 2, 2
    rng = np.random.default_rng(1)
    # Sparse changes so that the MHI has both moving and still pixels.
    frames = rng.random((b, steps, 32, 32, 3)) * (rng.random((b, steps, 32, 32, 1)) > 0.5)
    frames = jnp.asarray(frames, jnp.float32)
    kin = jnp.asarray(rng.normal(size=(b, steps, 8)), jnp.float32)
    v = random_variables(model, frames[:, :1], kin[:, :1])
    # The full-window forward over the inputs seen so far (a prefix shorter than the window
    # at the start: its missing steps are marked invalid, as the stream's partly filled buffer).
    ref = np.stack(
        [
            np.asarray(
                model.apply(
                    v, frames[:, max(0, t + 1 - n) : t + 1], kin[:, max(0, t + 1 - n) : t + 1]
                )["probs"][:, -1]
            )
            for t in range(steps)
        ],
        1,
    )
    streamer = SarasStreamer(model)
    state = streamer.init(v, b)
    step = jax.jit(streamer.step)
    for t in range(steps):
        state, out = step(state, frames[:, t], kin[:, t])
        np.testing.assert_allclose(out["probs"], ref[:, t], rtol=1e-4, atol=1e-5, err_msg=f"{t}")
        np.testing.assert_array_equal(out["confidence"], np.max(out["probs"], -1))
    if hasattr(step, "_cache_size"):
        assert step._cache_size() == 1


def test_stream_bad_inputs():
    model = EdSkResNet.from_config(saras_tiny_config())
    f, k = jnp.zeros((2, 1, 32, 32, 3)), jnp.zeros((2, 1, 8))
    streamer = SarasStreamer(model)
    state = streamer.init(random_variables(model, f, k), 2)
    with pytest.raises(UserError, match="kinematics"):
        streamer.step(state, f[:, 0], k[:, 0, :6])
    with pytest.raises(UserError, match="batch 3"):
        streamer.step(state, jnp.zeros((3, 32, 32, 3)), jnp.zeros((3, 8)))
    with pytest.raises(UserError, match="frame .*dtype"):
        streamer.step(state, f[:, 0].astype(jnp.int8), k[:, 0])
