"""SpartanNet: sizes from the paper, causality of every per-step output, padding, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from common.errors import UserError
from jspartan.models import SpartanNet, causal_window, spartan_default_config, spartan_tiny_config
from jspartan.models.testing import random_variables

# The module fixture is built once, on one worker (conftest.py).
pytestmark = pytest.mark.xdist_group("models-spartan")

CFG = spartan_tiny_config()
MODEL = SpartanNet.from_config(CFG)
T = CFG.long_len


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(0)
    frames = jnp.asarray(rng.random((2, T, 32, 32, 3)), jnp.float32)
    v = random_variables(MODEL, frames)
    return frames, v, jax.jit(lambda v, f: MODEL.apply(v, f, return_sequence=True))


def test_paper_sizes_and_backbone_params():
    """Default config = paper (d=256, T=16, Ts=8, C=6, V=4, U=14); the backbone holds
    exactly torchvision resnet18's parameters minus its 513,000-parameter fc head."""
    cfg = spartan_default_config()
    assert (cfg.d_model, cfg.long_len, cfg.short_len) == (256, 16, 8)
    net = SpartanNet.from_config(cfg)
    s = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), jnp.zeros((1, 1, 224, 224, 3))))
    n_backbone = sum(int(np.prod(p.shape)) for p in jax.tree.leaves(s["params"]["resnet"]))
    assert n_backbone == 11_689_512 - 513_000
    assert s["params"]["proj"]["kernel"].shape == (512, 256)
    assert s["params"]["verb_left"]["kernel"].shape == (256, 4)
    assert s["params"]["target_right"]["kernel"].shape == (256, 14)


def test_output_shapes_and_anticipation_range(setup):
    frames, v, fwd = setup
    out = fwd(v, frames * 40.0)  # large inputs push the sigmoid to its ends
    b, c = 2, CFG.num_phases
    assert out["phase"].shape == (b, c) and out["anticipation"].shape == (b, c)
    assert out["verb_left"].shape == (b, 4) and out["target_right"].shape == (b, 14)
    assert out["phase_seq"].shape == (b, T, c)
    assert out["verb_right_seq"].shape == (b, CFG.short_len, 4)
    a = np.asarray(out["anticipation_seq"])
    assert np.all((a >= 0) & (a <= CFG.horizon)) and np.all(np.isfinite(a))
    np.testing.assert_array_equal(out["phase"], out["phase_seq"][:, -1])


@pytest.mark.parametrize("t", [1, T - 2])
def test_causal_perturbing_future_frames(setup, t):
    """Frames after t changed: every per-step output at steps <= t is unchanged,
    while step t+1 does change (so the check can fail)."""
    frames, v, fwd = setup
    noise = jax.random.uniform(jax.random.PRNGKey(3), frames.shape)
    pert = frames.at[:, t + 1 :].set(noise[:, t + 1 :])
    a, b = fwd(v, frames), fwd(v, pert)
    ts = CFG.short_len
    for k in ("phase_seq", "anticipation_seq", "long_tokens"):
        np.testing.assert_allclose(a[k][:, : t + 1], b[k][:, : t + 1], rtol=1e-5, atol=1e-6)
        assert not np.allclose(a[k][:, t + 1], b[k][:, t + 1])
    s = t - (T - ts)  # short branch index of step t
    for k in ("verb_left_seq", "target_right_seq", "short_tokens"):
        if s >= 0:
            np.testing.assert_allclose(a[k][:, : s + 1], b[k][:, : s + 1], rtol=1e-5, atol=1e-6)
        assert not np.allclose(a[k][:, -1], b[k][:, -1])


def test_short_clip_is_edge_padded(setup):
    """A clip of 3 frames gives the output of the T-frame window that repeats frame 0."""
    frames, v, fwd = setup
    short = jax.jit(MODEL.apply)(v, frames[:, :3])
    padded = fwd(v, jax.vmap(lambda f: causal_window(f, 2, T))(frames))
    for k in short:
        np.testing.assert_allclose(short[k], padded[k], rtol=1e-5, atol=1e-5)


def test_uint8_equals_unit_float(setup):
    frames, v, fwd = setup
    u8 = jnp.round(frames * 255).astype(jnp.uint8)
    a, b = fwd(v, u8), fwd(v, u8.astype(jnp.float32) / 255)
    np.testing.assert_allclose(a["phase"], b["phase"], rtol=1e-5, atol=1e-5)


def test_bf16_compute_float32_params(setup):
    """bf16 compute keeps float32 params and float32 outputs close to the fp32 net's."""
    frames, v, fwd = setup
    net = SpartanNet.from_config(spartan_tiny_config(), dtype=jnp.bfloat16)
    shapes = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), frames))
    assert all(p.dtype == jnp.float32 for p in jax.tree.leaves(shapes["params"]))
    out = jax.jit(net.apply)(v, frames)
    ref = fwd(v, frames)
    assert out["phase"].dtype == jnp.float32
    np.testing.assert_allclose(out["anticipation"], ref["anticipation"], atol=0.15 * CFG.horizon)


def test_train_mode_gradients():
    """Train mode (dropout on) updates every BN running stat; gradients reach the stem."""
    net = SpartanNet.from_config(spartan_tiny_config(), dropout=0.1)
    x = jnp.asarray(np.random.default_rng(1).random((2, T, 32, 32, 3)), jnp.float32)
    v = random_variables(net, x)

    def loss(p):
        out, new = net.apply(
            {"params": p, "batch_stats": v["batch_stats"]},
            x,
            train=True,
            mutable=["batch_stats"],
            rngs={"dropout": jax.random.PRNGKey(1)},
        )
        return jnp.sum(out["phase"] ** 2) + jnp.sum(out["anticipation"]), new

    (val, new), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(v["params"])
    assert np.isfinite(val)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(g))
    assert float(jnp.abs(g["resnet"]["conv_init"]["kernel"]).sum()) > 0
    changed = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), v["batch_stats"], new["batch_stats"])
    assert all(jax.tree.leaves(changed))


@pytest.mark.parametrize(
    "shape,dtype,match",
    [
        ((2, T, 32, 32, 4), jnp.float32, "3 .RGB. channels"),
        ((2, T, 64, 32, 3), jnp.float32, "32x32 images"),
        ((2, T, 32, 32, 3), jnp.int32, "dtype int32"),
        ((2, T + 1, 32, 32, 3), jnp.float32, "1 to 6 time steps"),
        ((T, 32, 32, 3), jnp.float32, "shape"),
    ],
)
def test_bad_input_raises_user_error(setup, shape, dtype, match):
    _, v, _ = setup
    with pytest.raises(UserError, match=r"frames .*" + match):
        MODEL.apply(v, jnp.zeros(shape, dtype))


@pytest.mark.parametrize("value, match", [(255.0, r"values in \[.*, 255\]"), (np.nan, "NaN")])
def test_out_of_range_float_frames_are_refused_eagerly(setup, value, match):
    """0-255 or NaN float frames: refused in an eager call; under jit values are not checked."""
    frames, v, fwd = setup
    bad = frames.at[0, 0, 0, 0, 0].set(value) if np.isnan(value) else frames * value
    with pytest.raises(UserError, match=r"frames must be float in \[0, 1\], got " + match):
        MODEL.apply(v, bad)
    fwd(v, bad)  # traced: no value check


def test_config_embedding_and_unknown_keys():
    """A `model` section embedded in an experiment config builds the net; a typo'd key
    or dtype raises UserError naming it."""
    import ml_collections

    exp = ml_collections.ConfigDict({"model": spartan_tiny_config()})
    exp.model.pretrained = "weights/resnet18.npz"  # read by callers, not a module field
    assert SpartanNet.from_config(exp.model).d_model == CFG.d_model
    bad = spartan_tiny_config()
    bad.d_modle = 8
    with pytest.raises(UserError, match="d_modle"):
        SpartanNet.from_config(bad)
    bad = spartan_tiny_config()
    bad.dtype = "bf16"
    with pytest.raises(UserError, match="model.dtype"):
        SpartanNet.from_config(bad)
