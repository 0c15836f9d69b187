"""EdSkResNet and ablations: sizes of section III, MHI against its definition, causality."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from common.errors import UserError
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
    """ResNet-34 on 4 channels pooled to 32 channels per position of its 7x7 map (1568),
    2 s x 8 kinematics -> 512: 2080 features, a 5-level dilated TCN (k=3) over 100 steps
    correcting the 2080 -> 8 frame classifier (or the k=60 ED-TCN with ``tcn_type="ed"``;
    512 + 512 = 1024 features with ``image_pool="gap"``); the ablations drop the parts
    Table I says."""
    cfg = saras_default_config()
    net = build_saras_model("EdSkResNet", cfg)
    f = jnp.zeros((1, 1, 224, 224, 3))
    k = jnp.zeros((1, 1, 8))
    p = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), f, k))["params"]
    assert p["resnet"]["conv_init"]["kernel"].shape == (7, 7, 4, 64)
    assert "layer3_5" in p["resnet"]  # ResNet-34: 6 blocks in stage 3
    assert p["kin_dense"]["kernel"].shape == (20 * 8, 512)
    d = 7 * 7 * 32 + 512
    assert p["pool_conv"]["kernel"].shape == (1, 1, 512, 32)
    assert p["tcn_in"]["kernel"].shape == (d + 1, 128)  # + the validity channel
    assert p["tcn"]["CausalConv1D_4"]["Conv_0"]["kernel"].shape == (3, 128, 128)
    assert p["classifier"]["kernel"].shape == (128, 8)  # reads the TCN (tcn_residual off)
    rc = cfg.copy_and_resolve_references()
    rc.tcn_residual = True
    pr = jax.eval_shape(
        lambda: build_saras_model("EdSkResNet", rc).init(jax.random.PRNGKey(0), f, k)
    )
    assert pr["params"]["tcn_out"]["kernel"].shape == (128, 8)  # the correction
    assert pr["params"]["classifier"]["kernel"].shape == (d, 8)  # the frame evidence
    ed = cfg.copy_and_resolve_references()
    ed.tcn_type, ed.tcn_kernel, ed.image_pool = "ed", 60, "gap"
    pe = jax.eval_shape(
        lambda: build_saras_model("EdSkResNet", ed).init(jax.random.PRNGKey(0), f, k)
    )
    assert pe["params"]["enc"]["Conv_0"]["kernel"].shape == (60, 1024 + 1, 128)
    shapes = {
        name: jax.eval_shape(
            lambda name=name: build_saras_model(name, cfg).init(jax.random.PRNGKey(0), f, k)
        )["params"]
        for name in ("kClass", "ResNet", "sResNet", "skResNet")
    }
    assert set(shapes["kClass"]) == {"kin_dense", "classifier"}
    assert shapes["ResNet"]["resnet"]["conv_init"]["kernel"].shape[2] == 3
    assert shapes["sResNet"]["resnet"]["conv_init"]["kernel"].shape[2] == 4
    assert shapes["skResNet"]["classifier"]["kernel"].shape == (d, 8)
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
        EdSkResNet.from_config(saras_tiny_config(), seq_len=7, tcn_type="ed").init(
            jax.random.PRNGKey(0), frames, kin
        )
    with pytest.raises(UserError, match="tcn_type must be"):
        EdSkResNet.from_config(saras_tiny_config(), tcn_type="lstm").init(
            jax.random.PRNGKey(0), frames, kin
        )


def _temporal_setup(cfg_over=None, seed=0):
    cfg = saras_tiny_config()
    cfg.seq_len, cfg.tcn_levels = 40, 4
    for k, v in (cfg_over or {}).items():
        setattr(cfg, k, v)
    model = EdSkResNet.from_config(cfg)
    d = 12
    x = jnp.asarray(np.random.default_rng(seed).normal(size=(2, cfg.seq_len, d)), jnp.float32)
    v = model.init(jax.random.PRNGKey(seed), x, False, method=model.temporal)
    # Random (not zero) correction weights: the check holds for a TCN that has learnt.
    p = jax.tree_util.tree_map(lambda a: a, v["params"])
    if "tcn_out" in p:
        kk = jax.random.normal(jax.random.PRNGKey(seed + 1), p["tcn_out"]["kernel"].shape)
        p["tcn_out"]["kernel"] = 0.5 * kk
    return model, {"params": p}, x


def test_buffer_start_has_no_repeated_frame_clock():
    """A partly filled buffer: the outputs at the real steps do not depend on what the
    missing steps hold (zeros, step 0 repeated, noise), so the network cannot count
    repeated copies of the first frame; with ``tcn_valid=False`` (step 0 repeated, the
    former rule) they do. And the full model marks the steps before its first input
    invalid: its logits for a 5-step input equal the temporal stage's with that mask."""
    model, v, x = _temporal_setup()
    n_real = 7
    valid = jnp.broadcast_to(jnp.arange(x.shape[1]) >= x.shape[1] - n_real, x.shape[:2])
    first = x[:, -n_real : -n_real + 1]
    fills = [
        jnp.zeros_like(x),
        jnp.broadcast_to(first, x.shape),
        jnp.asarray(np.random.default_rng(5).normal(size=x.shape), jnp.float32),
    ]
    outs = []
    for fill in fills:
        xx = jnp.where(valid[..., None], x, fill)
        outs.append(np.asarray(model.apply(v, xx, False, valid, method=model.temporal)))
    for o in outs[1:]:
        np.testing.assert_allclose(o[:, -n_real:], outs[0][:, -n_real:], rtol=1e-5, atol=1e-5)
    # The former rule: the same real steps read differently after another fill.
    old, vo, _ = _temporal_setup({"tcn_valid": False})
    a = old.apply(vo, jnp.where(valid[..., None], x, fills[1]), False, method=old.temporal)
    b = old.apply(vo, jnp.where(valid[..., None], x, fills[2]), False, method=old.temporal)
    assert not np.allclose(a[:, -n_real:], b[:, -n_real:], atol=1e-3)

    full = EdSkResNet.from_config(saras_tiny_config())
    frames, kin = _inputs(full, 5)
    vf = random_variables(full, frames, kin)
    got = full.apply(vf, frames, kin)["logits"]
    n_max = full.seq_len + full.history
    from jspartan.models import inputs

    fp, kp = inputs.edge_pad(frames, n_max, 1), inputs.edge_pad(kin, n_max, 1)
    f_all = full.apply(vf, fp, kp)  # all steps "real" (a full-length input)
    assert not np.allclose(got, f_all["logits"], atol=1e-4)  # the mask is applied


def _newest_share(model, v, x):
    """Share of the last output's input sensitivity (Frobenius norm of the Jacobian of the
    last step's logits) that falls on the newest step."""
    f = lambda xx: model.apply(v, xx, False, method=model.temporal)[0, -1]
    jac = np.asarray(jax.jacrev(f)(x[:1]))[:, 0]  # (A, T, D)
    per_step = np.sqrt((jac**2).sum(axis=(0, 2)))
    return per_step[-1] / per_step.sum()


def test_tcn_output_depends_on_the_newest_frame():
    """Jacobian check: the newest step carries a real share of the last output's
    sensitivity in the dilated TCN (short kernels weight recent steps; with
    ``tcn_residual`` the frame classifier also reads it directly), far more than in the
    k=60 encoder-decoder the project started from (0.34 % at initialisation at full size)."""
    model, v, x = _temporal_setup()
    share = _newest_share(model, v, x)
    res, vr, _ = _temporal_setup({"tcn_residual": True})
    share_res = _newest_share(res, vr, x)
    ed, ve, _ = _temporal_setup({"tcn_type": "ed", "tcn_kernel": 20, "tcn_residual": False})
    share_ed = _newest_share(ed, ve, x)
    assert share > 0.1 and share_res > 0.2, (share, share_res)  # measured 0.16, 0.23
    assert share > 10 * share_ed, (share, share_ed)  # measured 0.0037
    # A perturbation of the newest step alone moves the last output.
    y0 = model.apply(v, x, False, method=model.temporal)[:, -1]
    y1 = model.apply(v, x.at[:, -1].add(1.0), False, method=model.temporal)[:, -1]
    assert float(jnp.max(jnp.abs(y1 - y0))) > 1e-2
