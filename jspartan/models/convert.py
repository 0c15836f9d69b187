"""ImageNet weights from a torchvision ResNet state dict stored as .npz or .safetensors.

torch is not a dependency. Export the weights once on any machine with torch::

    python -m jspartan.models.convert resnet18.pth resnet18.npz      # needs torch
    # or, by hand:
    #   sd = torchvision.models.resnet18(weights="IMAGENET1K_V1").state_dict()
    #   numpy.savez("resnet18.npz", **{k: v.numpy() for k, v in sd.items()})

and load them into any model holding a jspartan ResNet::

    variables = load_torchvision_weights(variables, "resnet18.npz", prefix=("backbone",))

Mapping (torchvision -> Flax, NCHW/OIHW -> NHWC/HWIO):
``conv1.weight (O,I,kh,kw)`` -> ``conv_init/kernel (kh,kw,I,O)``; ``bn1.weight/bias`` ->
``bn_init/scale/bias``; ``running_mean/var`` -> ``batch_stats .../mean/var``;
``layerS.B.convK`` -> ``layerS_B/convK``; ``downsample.0/1`` -> ``downsample_conv/bn``;
``fc.weight (O,I)`` -> ``fc/kernel (I,O)``. When the model's first conv has more input
channels than the weights (RGB + MHI), the extra channels get the mean of the RGB
filters, the usual way to extend ImageNet weights to extra channels.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from flax import traverse_util

from common.errors import UserError


def load_state_dict(path: str) -> dict[str, np.ndarray]:
    """Reads a state dict saved as ``.npz`` or ``.safetensors`` into numpy arrays."""
    if not os.path.exists(path):
        raise UserError(
            f"weights file '{path}' does not exist: pass the exported .npz/.safetensors"
        )
    if path.endswith(".npz"):
        with np.load(path) as f:
            return {k: np.asarray(f[k]) for k in f.files}
    if path.endswith(".safetensors"):
        from safetensors.numpy import load_file  # only to read a checkpoint file

        return dict(load_file(path))
    raise UserError(
        f"weights file '{path}' is neither .npz nor .safetensors: export it with "
        "`python -m jspartan.models.convert in.pth out.npz`"
    )


def _torch_name(module_path: Sequence[str]) -> str:
    """Flax module path inside a ResNet -> torchvision module name."""
    parts = []
    for p in module_path:
        if p == "conv_init":
            parts.append("conv1")
        elif p == "bn_init":
            parts.append("bn1")
        elif p.startswith("layer") and "_" in p:
            parts.append(p.replace("_", "."))
        elif p == "downsample_conv":
            parts.append("downsample.0")
        elif p == "downsample_bn":
            parts.append("downsample.1")
        else:
            parts.append(p)
    return ".".join(parts)


_LEAF = {
    ("params", "kernel"): "weight",
    ("params", "scale"): "weight",
    ("params", "bias"): "bias",
    ("batch_stats", "mean"): "running_mean",
    ("batch_stats", "var"): "running_var",
}


def _convert_leaf(key: str, src: np.ndarray, dst_shape: tuple[int, ...]) -> np.ndarray:
    if src.ndim == 4:  # conv OIHW -> HWIO
        w = np.transpose(src, (2, 3, 1, 0))
        c_in = dst_shape[2]
        if w.shape[2] < c_in:
            extra = np.repeat(w.mean(axis=2, keepdims=True), c_in - w.shape[2], axis=2)
            w = np.concatenate([w, extra], axis=2)
        elif w.shape[2] > c_in:
            raise UserError(
                f"weights '{key}' expect {w.shape[2]} input channels but the model has {c_in}: "
                "use a model with at least as many input channels"
            )
        return w
    if src.ndim == 2:  # linear (O, I) -> (I, O)
        return src.T
    return src


def torchvision_to_flax(
    state_dict: Mapping[str, np.ndarray],
    variables: Mapping[str, Any],
    prefix: Sequence[str] = (),
) -> tuple[dict, list[str]]:
    """Fills the ResNet found at ``prefix`` in ``variables`` with a torchvision state dict.

    Args:
      state_dict: torchvision names -> arrays (``num_batches_tracked`` is ignored).
      variables: ``{"params", "batch_stats"}`` from ``model.init``; only the
        ResNet subtree under ``prefix`` is replaced.
      prefix: module path of the ResNet inside the model, e.g. ``("backbone",)``.

    Returns:
      (new variables, names of model leaves kept at their init value: only the
      ``fc`` head when the model has another number of classes).

    Raises:
      UserError: a weight the model needs is missing or has another shape.
    """
    flat = traverse_util.flatten_dict(variables)
    skipped: list[str] = []
    n = len(prefix)
    for path, value in list(flat.items()):
        col, rest = path[0], path[1:]
        if tuple(rest[:n]) != tuple(prefix) or (col, rest[-1]) not in _LEAF:
            continue
        key = _torch_name(rest[n:-1]) + "." + _LEAF[(col, rest[-1])]
        shape = tuple(value.shape)
        if key not in state_dict:
            if key.startswith("fc."):
                skipped.append(key)
                continue
            raise UserError(
                f"weights file has no '{key}': it is not a torchvision ResNet of this depth"
            )
        new = _convert_leaf(key, np.asarray(state_dict[key]), shape)
        if new.shape != shape:
            if key.startswith("fc."):
                skipped.append(key)  # another number of classes: keep the fresh head
                continue
            raise UserError(
                f"weights '{key}' have shape {new.shape} but the model needs {shape}: "
                "pick the matching depth (resnet18/34/50)"
            )
        flat[path] = np.asarray(new, dtype=value.dtype)
    return traverse_util.unflatten_dict(flat), skipped


def load_torchvision_weights(
    variables: Mapping[str, Any], path: str, prefix: Sequence[str] = ()
) -> dict:
    """Loads ``path`` (.npz/.safetensors torchvision state dict) into ``variables``."""
    new, _ = torchvision_to_flax(load_state_dict(path), variables, prefix)
    return new


def main(argv: list[str] | None = None) -> int:
    """``python -m jspartan.models.convert IN.pth OUT.{npz,safetensors}`` (needs torch)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(main.__doc__, file=sys.stderr)
        return 2
    src, dst = argv
    if not src.endswith((".pth", ".pt")):
        print(
            f"convert: {src!r} is not a .pth/.pt checkpoint; .npz and .safetensors weights "
            "need no conversion (load_torchvision_weights reads them)",
            file=sys.stderr,
        )
        return 2
    try:
        import torch  # optional: PyTorch, only for .pth checkpoints
    except ImportError:
        print(
            "convert: torch is needed to read a .pth file; install it here or export "
            "elsewhere with numpy.savez",
            file=sys.stderr,
        )
        return 2
    sd = torch.load(src, map_location="cpu")
    sd = sd.get("state_dict", sd)
    arrays = {k: v.detach().cpu().numpy() for k, v in sd.items() if hasattr(v, "numpy")}
    if dst.endswith(".safetensors"):
        from safetensors.numpy import save_file  # only to write converted weights

        save_file(arrays, dst)
    else:
        np.savez(dst, **arrays)
    print(f"wrote {len(arrays)} arrays to {dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
