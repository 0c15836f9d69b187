"""EdSkResNet and ablations: sizes of section III, MHI against its definition, causality."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan.errors import UserError
from jspartan.models import (
    SARAS_VARIANTS,
    EdSkResNet,
    build_saras_model,
    saras_default_config,
    saras_tiny_config,
)
from jspartan.models.mhi import motion_history
from jspartan.models.testing import random_variables


def _inputs(model, n, seed=0):
    rng = np.random.default_rng(seed)
    frames = jnp.asarray(rng.random((2, n, 32, 32, 3)), jnp.float32)
    kin = jnp.asarray(rng.normal(size=(2, n, model.kin_dim)), jnp.float32)
    return frames, kin


def test_paper_sizes():
    """ResNet-34 on 4 channels, 2 s x 8 kinematics -> 512, 1024 features, k=60 ED-TCN
    over 100 steps, 8 actions; the ablations drop the parts Table I says."""
    cfg = saras_default_config()
    net = build_saras_model("EdSkResNet", cfg)
    f = jnp.zeros((1, 1, 224, 224, 3))
    k = jnp.zeros((1, 1, 8))
    p = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), f, k))["params"]
    assert p["resnet"]["conv_init"]["kernel"].shape == (7, 7, 4, 64)
    assert "layer3_5" in p["resnet"]  # ResNet-34: 6 blocks in stage 3
    assert p["kin_dense"]["kernel"].shape == (20 * 8, 512)
    assert p["enc"]["Conv_0"]["kernel"].shape == (60, 1024, 128)
    assert p["classifier"]["kernel"].shape == (128, 8)
    shapes = {
        name: jax.eval_shape(
            lambda name=name: build_saras_model(name, cfg).init(jax.random.PRNGKey(0), f, k)
        )["params"]
        for name in ("kClass", "ResNet", "sResNet", "skResNet")
    }
    assert set(shapes["kClass"]) == {"kin_dense", "classifier"}
    assert shapes["ResNet"]["resnet"]["conv_init"]["kernel"].shape[2] == 3
    assert shapes["sResNet"]["resnet"]["conv_init"]["kernel"].shape[2] == 4
    assert shapes["skResNet"]["classifier"]["kernel"].shape == (1024, 8)
    with pytest.raises(UserError, match="unknown SARAS model .EdResNet."):
        build_saras_model("EdResNet", cfg)


def test_mhi_matches_window_definition():
    """Recursive MHI == the windowed definition max_k moved[t-k] * (L - k) / L, and a
    hand-worked pixel: moves at step 2 only, L = 3 -> 0, 0, 1, 2/3, 1/3, 0."""
    rng = np.random.default_rng(0)
    g = (rng.random((1, 12, 4, 5)) > 0.7).astype(np.float32) * rng.random((1, 12, 4, 5))
    L, thr = 4, 0.05
    got = np.asarray(motion_history(jnp.asarray(g), L, thr))
    moved = np.zeros_like(g, bool)
    moved[:, 1:] = np.abs(g[:, 1:] - g[:, :-1]) > thr
    ref = np.zeros_like(g)
    for t in range(g.shape[1]):
        for k in range(min(L, t + 1)):
            ref[:, t] = np.maximum(ref[:, t], moved[:, t - k] * (L - k) / L)
    np.testing.assert_allclose(got, ref, atol=1e-7)
    pix = np.zeros((1, 6, 1, 1), np.float32)
    pix[:, 2:] = 1.0
    np.testing.assert_allclose(
        np.asarray(motion_history(jnp.asarray(pix), 3, 0.5))[0, :, 0, 0],
        [0, 0, 1, 2 / 3, 1 / 3, 0],
        atol=1e-7,
    )


@pytest.mark.parametrize("variant", SARAS_VARIANTS)
def test_causal_and_newest_step_counts(variant):
    """Perturbing frames and kinematics after t leaves logits at steps <= t unchanged;
    perturbing only the newest step changes the last output (the stride-2 encoder is
    aligned to the window end, so the newest frame is never skipped)."""
    model = EdSkResNet.from_config(saras_tiny_config(variant))
    n = model.seq_len + model.history
    frames, kin = _inputs(model, n)
    v = random_variables(model, frames, kin)
    fwd = jax.jit(lambda f, k: model.apply(v, f, k)["logits"])
    t_in = n - 4  # input index; output index = t_in - history
    t = t_in - model.history
    pf, pk = _inputs(model, n, seed=1)
    a = fwd(frames, kin)
    b = fwd(
        frames.at[:, t_in + 1 :].set(pf[:, t_in + 1 :]),
        kin.at[:, t_in + 1 :].set(pk[:, t_in + 1 :]),
    )
    np.testing.assert_allclose(a[:, : t + 1], b[:, : t + 1], rtol=1e-5, atol=1e-6)
    assert not np.allclose(a[:, t + 1 :], b[:, t + 1 :])
    c = fwd(frames.at[:, -1].set(pf[:, -1]), kin.at[:, -1].set(pk[:, -1]))
    np.testing.assert_allclose(a[:, :-1], c[:, :-1], rtol=1e-5, atol=1e-6)
    assert not np.allclose(a[:, -1], c[:, -1])
    probs = jax.nn.softmax(a, axis=-1)
    assert a.shape == (2, model.seq_len, 8)
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)


def test_bad_inputs_raise_user_error():
    model = EdSkResNet.from_config(saras_tiny_config())
    frames, kin = _inputs(model, 4)
    v = random_variables(model, frames, kin)
    with pytest.raises(UserError, match="kinematics .*kin_dim 8"):
        model.apply(v, frames, kin[..., :7])
    with pytest.raises(UserError, match="kinematics .*shape"):
        model.apply(v, frames, kin[:, :3])
    with pytest.raises(UserError, match="frames .*32x32"):
        model.apply(v, jnp.zeros((2, 4, 16, 32, 3)), kin)
    with pytest.raises(UserError, match="frames .*time steps"):
        model.apply(v, jnp.zeros((2, 40, 32, 32, 3)), jnp.zeros((2, 40, 8)))
    with pytest.raises(UserError, match="even"):
        EdSkResNet.from_config(saras_tiny_config(), seq_len=7).init(
            jax.random.PRNGKey(0), frames, kin
        )
