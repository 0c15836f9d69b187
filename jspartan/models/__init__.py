"""Perception networks: ResNet backbones, the SPARTAN network, EdSkResNet and ablations."""

from jspartan.models._config import DTYPES
from jspartan.models.convert import load_torchvision_weights, torchvision_to_flax
from jspartan.models.fold import fold_batchnorm
from jspartan.models.inputs import causal_window
from jspartan.models.resnet import (
    ResNet,
    ResNet18,
    ResNet34,
    ResNet50,
    ResNetTiny,
    make_backbone,
)
from jspartan.models.saras import VARIANTS as SARAS_VARIANTS
from jspartan.models.saras import EdSkResNet, build_saras_model
from jspartan.models.saras import default_config as saras_default_config
from jspartan.models.saras import tiny_config as saras_tiny_config
from jspartan.models.spartan import SpartanNet
from jspartan.models.spartan import default_config as spartan_default_config
from jspartan.models.spartan import tiny_config as spartan_tiny_config

__all__ = [
    "DTYPES",
    "SARAS_VARIANTS",
    "EdSkResNet",
    "ResNet",
    "ResNet18",
    "ResNet34",
    "ResNet50",
    "ResNetTiny",
    "SpartanNet",
    "build_saras_model",
    "causal_window",
    "fold_batchnorm",
    "load_torchvision_weights",
    "make_backbone",
    "saras_default_config",
    "saras_tiny_config",
    "spartan_default_config",
    "spartan_tiny_config",
    "torchvision_to_flax",
]
