"""Loading torchvision ResNet weights from .npz/.safetensors (synthetic state dict).

The state dict is built from torchvision's resnet18 definition (names and
shapes written out here, independently of jspartan's module), its size is
checked against torchvision's 11,689,512 parameters, and the loaded stem
convolution is compared with a numpy NCHW cross-correlation (torch's conv2d).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from safetensors.numpy import save_file

from common.errors import UserError
from jspartan.models import ResNet18, ResNet34, SpartanNet, spartan_tiny_config
from jspartan.models.convert import load_state_dict, load_torchvision_weights, torchvision_to_flax

# The module fixture is built once, on one worker (conftest.py).
pytestmark = pytest.mark.xdist_group("models-convert")


def torchvision_resnet18_state_dict(rng):
    sd = {}

    def conv(name, o, i, k):
        sd[f"{name}.weight"] = rng.normal(size=(o, i, k, k)).astype(np.float32) * 0.1

    def bn(name, c):
        sd[f"{name}.weight"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
        sd[f"{name}.bias"] = rng.normal(size=c).astype(np.float32)
        sd[f"{name}.running_mean"] = rng.normal(size=c).astype(np.float32)
        sd[f"{name}.running_var"] = rng.uniform(0.5, 2, c).astype(np.float32)
        sd[f"{name}.num_batches_tracked"] = np.array(7, np.int64)

    conv("conv1", 64, 3, 7)
    bn("bn1", 64)
    cin = 64
    for s, c in enumerate((64, 128, 256, 512), start=1):
        for b in range(2):
            p = f"layer{s}.{b}"
            conv(f"{p}.conv1", c, cin if b == 0 else c, 3)
            bn(f"{p}.bn1", c)
            conv(f"{p}.conv2", c, c, 3)
            bn(f"{p}.bn2", c)
            if b == 0 and s > 1:
                conv(f"{p}.downsample.0", c, cin, 1)
                bn(f"{p}.downsample.1", c)
        cin = c
    sd["fc.weight"] = rng.normal(size=(1000, 512)).astype(np.float32)
    sd["fc.bias"] = rng.normal(size=1000).astype(np.float32)
    return sd


def _torch_conv2d(x, w, stride, pad):
    """numpy reference of torch.nn.functional.conv2d (NCHW input, OIHW weight)."""
    x = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    o, i, kh, kw = w.shape
    hout = (x.shape[2] - kh) // stride + 1
    wout = (x.shape[3] - kw) // stride + 1
    out = np.zeros((x.shape[0], o, hout, wout))
    for a in range(hout):
        for b in range(wout):
            patch = x[:, :, a * stride : a * stride + kh, b * stride : b * stride + kw]
            out[:, :, a, b] = np.einsum("nihw,oihw->no", patch, w)
    return out


@pytest.fixture(scope="module")
def state_dict():
    return torchvision_resnet18_state_dict(np.random.default_rng(0))


def test_synthetic_dict_is_torchvision_sized(state_dict):
    """Parameters (no running stats) of the synthetic dict = torchvision resnet18's."""
    n = sum(v.size for k, v in state_dict.items() if "running" not in k and "num_batches" not in k)
    assert n == 11_689_512


@pytest.mark.parametrize("ext", ["npz", "safetensors"])
def test_load_fills_every_leaf_and_stem_matches_torch(state_dict, tmp_path, ext):
    """Every model leaf comes from the file; the stem conv output equals torch's conv2d."""
    path = str(tmp_path / f"r18.{ext}")
    if ext == "npz":
        np.savez(path, **state_dict)
    else:
        save_file(state_dict, path)
    assert set(load_state_dict(path)) == set(state_dict)
    model = ResNet18(num_classes=1000)
    x = np.random.default_rng(1).normal(size=(2, 32, 32, 3)).astype(np.float32)
    v0 = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), x))
    v = load_torchvision_weights(v0, path)  # fills every leaf, so v is all numpy
    leaves = jax.tree.leaves(v)
    assert sum(a.size for a in leaves) == sum(
        a.size for k, a in state_dict.items() if "num_batches" not in k
    )
    np.testing.assert_array_equal(v["params"]["fc"]["kernel"], state_dict["fc.weight"].T)
    np.testing.assert_array_equal(
        v["batch_stats"]["layer2_0"]["downsample_bn"]["var"],
        state_dict["layer2.0.downsample.1.running_var"],
    )
    _, inter = model.apply(
        v, x, capture_intermediates=lambda m, _: m.name == "conv_init", mutable=["intermediates"]
    )
    stem = inter["intermediates"]["conv_init"]["__call__"][0]  # (B, 16, 16, 64) NHWC
    ref = _torch_conv2d(x.transpose(0, 3, 1, 2), state_dict["conv1.weight"], 2, 3)
    np.testing.assert_allclose(np.asarray(stem).transpose(0, 3, 1, 2), ref, rtol=1e-4, atol=1e-4)


def test_extra_channels_head_and_prefix(state_dict):
    """Into a 4-channel SpartanNet-style tree under a prefix: the extra channel gets the
    RGB mean, other modules are untouched; a 10-class head is skipped, not failed."""
    tiny = spartan_tiny_config()
    tiny.backbone = "resnet18"
    net = SpartanNet.from_config(tiny)
    shapes = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), jnp.zeros((1, 1, 32, 32, 3))))
    v, skipped = torchvision_to_flax(state_dict, shapes, prefix=("resnet",))
    assert skipped == []
    assert isinstance(v["params"]["resnet"]["layer4_1"]["conv2"]["kernel"], np.ndarray)
    assert isinstance(v["params"]["proj"]["kernel"], jax.ShapeDtypeStruct)
    four = ResNet18(num_classes=10)
    s4 = jax.eval_shape(lambda: four.init(jax.random.PRNGKey(0), jnp.zeros((1, 32, 32, 4))))
    v4, skipped = torchvision_to_flax(state_dict, s4)
    assert sorted(skipped) == ["fc.bias", "fc.weight"]
    k = v4["params"]["conv_init"]["kernel"]
    w = state_dict["conv1.weight"].transpose(2, 3, 1, 0)
    np.testing.assert_allclose(k[:, :, :3], w)
    np.testing.assert_allclose(k[:, :, 3], w.mean(axis=2), rtol=1e-6)


def test_wrong_depth_and_bad_file_raise_user_error(state_dict, tmp_path):
    s34 = jax.eval_shape(
        lambda: ResNet34(num_classes=1000).init(jax.random.PRNGKey(0), jnp.zeros((1, 32, 32, 3)))
    )
    with pytest.raises(UserError, match="layer1.2"):
        torchvision_to_flax(state_dict, s34)
    with pytest.raises(UserError, match="does not exist"):
        load_state_dict(str(tmp_path / "missing.npz"))
    (tmp_path / "w.pth").write_bytes(b"x")
    with pytest.raises(UserError, match="npz"):
        load_state_dict(str(tmp_path / "w.pth"))


def test_the_converter_imports_torch_only_for_a_torch_checkpoint(tmp_path, capsys, monkeypatch):
    """A file that is not .pth/.pt is refused before any torch import (a stand-in torch
    module that raises on use would be reached otherwise)."""
    import sys

    from jspartan.models import convert

    class Poison:
        def __getattr__(self, name):
            raise AssertionError("torch was used")

    monkeypatch.setitem(sys.modules, "torch", Poison())
    src = tmp_path / "w.npz"
    src.write_bytes(b"")
    assert convert.main([str(src), str(tmp_path / "out.npz")]) == 2
    assert "not a .pth/.pt checkpoint" in capsys.readouterr().err
