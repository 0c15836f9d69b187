"""``jspartan bench model``: streaming latency, backbone throughput, training step speed.

Three figures, all on the default JAX device:

* ``streaming``: per-frame latency of :class:`jspartan.streaming.SpartanStreamer`
  (``jit_step``, batch 1, BatchNorm folded, ``--dtype`` compute), median and
  90th percentile of ``--iters`` calls, each blocked until its outputs are ready, and
  its split into ``host_ms`` (until the call returns) and ``wait_ms`` (until the
  outputs are ready: the device's work), :func:`latency`.
* ``saras_streaming``: the same for :class:`jspartan.streaming.SarasStreamer`
  (EdSkResNet: ResNet-34 on RGB + MHI, kinematics, 100-step ED-TCN).
* ``backbone``: inference throughput of the ResNet (pooled features) at
  ``--batch`` uint8 frames already on the device, BN folded ("fused") and, for
  comparison, with inference BatchNorm ("unfused").
* ``train``: SpartanNet training steps (forward + backward + AdamW, BN in train
  mode, ``--dtype`` compute with float32 params) on ``--train-clips`` clips of T frames.

Weights are random (numpy-drawn, :mod:`jspartan.models.testing`): speed does not
depend on their values, and compiling ``model.init`` would dominate ``--quick``.
``--quick`` uses the tiny test network at 32x32 with small batches (CPU, < 1 min).
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from common.errors import UserError
from jspartan.bench.timing import timed
from jspartan.models.testing import random_variables


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="tiny sizes on CPU (< 1 min)")
    p.add_argument("--backbone", default="resnet18", help="resnet18 | resnet34 | resnet50")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--batch", type=int, default=1024, help="backbone throughput batch")
    p.add_argument("--train-clips", type=int, default=8, help="clips per training step")
    p.add_argument(
        "--dtype",
        default=None,
        choices=["bfloat16", "float32"],
        help="compute dtype (default bfloat16; float32 with --quick, CPUs lack fast bf16)",
    )
    p.add_argument("--iters", type=int, default=100, help="timed calls per figure")
    p.add_argument(
        "--skip", default="", help="comma list of figures to skip: streaming,backbone,train"
    )


def _model_config(args):
    from jspartan.models.spartan import default_config, tiny_config

    cfg = tiny_config() if args.quick else default_config()
    if not args.quick:
        cfg.backbone = args.backbone
        cfg.image_size = (args.image_size, args.image_size)
    cfg.dtype = args.dtype
    cfg.dropout = 0.0
    return cfg


def bench_streaming(args, key) -> dict:
    from jspartan.models.spartan import SpartanNet
    from jspartan.streaming import SpartanStreamer

    cfg = _model_config(args)
    model = SpartanNet.from_config(cfg)
    h, w = cfg.image_size
    variables = random_variables(model, jnp.zeros((1, 1, h, w, 3), jnp.uint8))
    streamer = SpartanStreamer(model)
    state = streamer.init(variables, 1)
    step = streamer.jit_step()
    frames = list(jax.random.randint(key, (8, 1, h, w, 3), 0, 256).astype(jnp.uint8))
    box = {"state": state, "i": 0}

    def call():
        box["state"], out = step(box["state"], frames[box["i"] % 8])
        box["i"] += 1
        return out

    return {
        "backbone": cfg.backbone,
        "image_size": h,
        "batch": 1,
        **latency(call, args.iters),
        "target_ms": 1.5,
    }


def latency(call, iters: int) -> dict:
    """Per-frame latency of ``call`` (a streaming step on frames already on the device),
    each call blocked until its outputs are ready, and its split: ``host_ms`` until the
    call returns (Python, argument handling, dispatch; JAX runs the step asynchronously)
    and ``wait_ms`` from there until the outputs are ready (the device's work, plus any
    host work the runtime does while waiting). Medians over ``iters`` calls."""
    for _ in range(2):
        jax.block_until_ready(call())
    total, host = [], []
    for _ in range(iters):
        t0 = time.perf_counter()
        out = call()
        t1 = time.perf_counter()
        jax.block_until_ready(out)
        t2 = time.perf_counter()
        total.append(t2 - t0)
        host.append(t1 - t0)
    ts, hs = np.asarray(total) * 1e3, np.asarray(host) * 1e3
    return {
        "median_ms": float(np.median(ts)),
        "p90_ms": float(np.percentile(ts, 90)),
        "min_ms": float(np.min(ts)),
        "host_ms": float(np.median(hs)),
        "wait_ms": float(np.median(ts - hs)),
    }


def bench_saras(args, key) -> dict:
    from jspartan.models.saras import EdSkResNet, default_config, tiny_config
    from jspartan.streaming import SarasStreamer

    cfg = tiny_config() if args.quick else default_config()
    if not args.quick:
        cfg.image_size = (args.image_size, args.image_size)
    cfg.dtype, cfg.dropout = args.dtype, 0.0
    model = EdSkResNet.from_config(cfg)
    h, w = cfg.image_size
    f0, k0 = jnp.zeros((1, 1, h, w, 3), jnp.uint8), jnp.zeros((1, 1, cfg.kin_dim))
    variables = random_variables(model, f0, k0)
    streamer = SarasStreamer(model)
    step = streamer.jit_step()
    frames = list(jax.random.randint(key, (8, 1, h, w, 3), 0, 256).astype(jnp.uint8))
    kin = list(jax.random.normal(key, (8, 1, cfg.kin_dim)))
    box = {"state": streamer.init(variables, 1), "i": 0}

    def call():
        i = box["i"] % 8
        box["state"], out = step(box["state"], frames[i], kin[i])
        box["i"] += 1
        return out

    return {
        "model": cfg.variant,
        "backbone": cfg.backbone,
        "image_size": h,
        "seq_len": cfg.seq_len,
        "batch": 1,
        **latency(call, args.iters),
    }


def bench_backbone(args, key) -> dict:
    from jspartan.models import DTYPES, inputs
    from jspartan.models.fold import fold_batchnorm
    from jspartan.models.resnet import make_backbone

    cfg = _model_config(args)
    dtype = DTYPES[args.dtype]
    h, w = cfg.image_size
    batch = 16 if args.quick else args.batch
    x = jax.random.randint(key, (batch, h, w, 3), 0, 256).astype(jnp.uint8)
    out = {"backbone": cfg.backbone, "image_size": h, "batch": batch, "dtype": args.dtype}
    plain = make_backbone(cfg.backbone, dtype=dtype)
    variables = random_variables(plain, jnp.zeros((1, h, w, 3)))
    for name, fused in (("fused", True), ("unfused", False)):
        net = make_backbone(cfg.backbone, dtype=dtype, fused=fused)
        v = fold_batchnorm(variables) if fused else variables

        @jax.jit
        def fwd(v, x, net=net):
            y = net.apply(v, inputs.normalize_rgb(inputs.to_unit(x)))
            return jnp.mean(y, axis=(1, 2))

        t = timed(
            lambda v=v, fwd=fwd: fwd(v, x), reps=max(3, args.iters // 5), warmup=2, block_each=False
        ).times[0]
        out[f"{name}_frames_per_s"] = batch / t
    out["target_frames_per_s"] = 70000
    return out


def bench_train(args, key) -> dict:
    import optax

    from jspartan.models.spartan import SpartanNet

    cfg = _model_config(args)
    model = SpartanNet.from_config(cfg)
    h, w = cfg.image_size
    b, t = (2 if args.quick else args.train_clips), cfg.long_len
    k1, k2 = jax.random.split(key)
    frames = jax.random.randint(k1, (b, t, h, w, 3), 0, 256).astype(jnp.uint8)
    labels = {
        "phase": jax.random.randint(k2, (b,), 0, cfg.num_phases),
        "anticipation": jnp.full((b, cfg.num_phases), cfg.horizon / 2),
        "verb": jnp.zeros((b,), jnp.int32),
        "target": jnp.zeros((b,), jnp.int32),
    }
    variables = random_variables(model, frames[:1])
    tx = optax.adamw(1e-4, weight_decay=2e-4)
    opt = tx.init(variables["params"])

    def loss_fn(params, stats):
        out, new = model.apply(
            {"params": params, "batch_stats": stats}, frames, train=True, mutable=["batch_stats"]
        )
        ce = optax.softmax_cross_entropy_with_integer_labels
        loss = ce(out["phase"], labels["phase"]).mean()
        loss += jnp.mean((out["anticipation"] - labels["anticipation"]) ** 2)
        for arm in ("left", "right"):
            loss += ce(out[f"verb_{arm}"], labels["verb"]).mean()
            loss += ce(out[f"target_{arm}"], labels["target"]).mean()
        return loss, new["batch_stats"]

    @functools.partial(jax.jit, donate_argnums=(0, 1, 2))
    def train_step(params, stats, opt):
        (loss, stats), g = jax.value_and_grad(loss_fn, has_aux=True)(params, stats)
        upd, opt = tx.update(g, opt, params)
        return optax.apply_updates(params, upd), stats, opt, loss

    box = {"s": (variables["params"], variables["batch_stats"], opt)}

    def call():
        p, s, o, loss = train_step(*box["s"])
        box["s"] = (p, s, o)
        return loss

    sec = timed(call, reps=max(3, args.iters // 10), warmup=2, block_each=False).times[0]
    return {
        "backbone": cfg.backbone,
        "image_size": h,
        "clips": b,
        "frames_per_clip": t,
        "dtype": args.dtype,
        "param_dtype": "float32",
        "step_ms": sec * 1e3,
        "frames_per_s": b * t / sec,
    }


_FIGURES = {
    "streaming": bench_streaming,
    "saras_streaming": bench_saras,
    "backbone": bench_backbone,
    "train": bench_train,
}


def run(args) -> int:
    skip = {s for s in args.skip.split(",") if s}
    unknown = skip - set(_FIGURES)
    if unknown:
        raise UserError(f"--skip knows {', '.join(_FIGURES)}; got {sorted(unknown)}")
    if args.iters < 1 or args.batch < 1 or args.train_clips < 1:
        raise UserError("--iters, --batch and --train-clips must be positive")
    if args.dtype is None:
        args.dtype = "float32" if args.quick else "bfloat16"
    key = jax.random.PRNGKey(0)
    dev = jax.devices()[0]
    result = {
        "target": "model",
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "jax": jax.__version__,
        "quick": bool(args.quick),
    }
    for name, fn in _FIGURES.items():
        if name not in skip:
            result[name] = fn(args, key)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0
