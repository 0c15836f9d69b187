"""ResNet backbones: parameter counts against torchvision, BN folding against the unfused net."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan.models import ResNet18, ResNet34, ResNet50, ResNetTiny, fold_batchnorm, make_backbone
from jspartan.models.testing import random_variables


def _n_params(model, shape=(1, 64, 64, 3)):
    v = jax.eval_shape(lambda: model.init(jax.random.PRNGKey(0), jnp.zeros(shape)))
    return sum(int(np.prod(p.shape)) for p in jax.tree.leaves(v["params"])), v


@pytest.mark.parametrize(
    "ctor,expected",
    [(ResNet18, 11_689_512), (ResNet34, 21_797_672), (ResNet50, 25_557_032)],
)
def test_param_count_equals_torchvision(ctor, expected):
    """Trainable parameters (not BN running stats) with the 1000-class head equal
    torchvision's ``sum(p.numel() for p in model.parameters())``."""
    n, v = _n_params(ctor(num_classes=1000))
    assert n == expected
    assert "batch_stats" in v  # running stats exist but are not counted


def test_input_channels_and_no_pool_shapes():
    """Any input channel count changes only the stem kernel; no-pool returns the
    stride-32 map with C_b = 512 (ResNet-18) / 2048 (ResNet-50) as in the paper."""
    n3, v3 = _n_params(ResNet18(num_classes=1000))
    n4, v4 = _n_params(ResNet18(num_classes=1000), (1, 64, 64, 4))
    assert v4["params"]["conv_init"]["kernel"].shape == (7, 7, 4, 64)
    assert n4 - n3 == 7 * 7 * 64
    for name, cb in (("resnet18", 512), ("resnet50", 2048)):
        net = make_backbone(name)
        out = jax.eval_shape(
            lambda net=net: net.init_with_output(jax.random.PRNGKey(0), jnp.zeros((2, 64, 96, 3)))
        )[0]
        assert out.shape == (2, 2, 3, cb)
        assert net.out_features == cb


def test_folded_batchnorm_matches_inference_batchnorm():
    """The fused (BN folded into conv) network reproduces the unfused network in
    inference mode, with non-trivial running statistics."""
    rng = np.random.default_rng(0)
    net = ResNetTiny(num_classes=5)
    x = jnp.asarray(rng.normal(size=(3, 32, 32, 3)), jnp.float32)
    v = random_variables(net, x)  # running stats far from (0, 1)
    ref = net.apply(v, x)
    folded = fold_batchnorm(v)
    assert "batch_stats" not in folded
    out = ResNetTiny(num_classes=5, fused=True).apply(folded, x)
    np.testing.assert_allclose(out, ref, rtol=1e-4, atol=1e-4)
