"""``jspartan bench train``: training step throughput and the two-stage schedule's time.

Times the jitted step of :mod:`training.spartan` (render with augmentation,
backbone over every chunk frame once, temporal branches over the windows,
AdamW update) on synthetic episodes of the stored format, after a warm-up
step that holds the compilation. Reports steps/s, backbone frames/s,
windows/s, the render share (render-only jit on the same chunks), and the
wall time the full schedule of the config would take on the default
46-episode dataset (41 training episodes of ``--episode-min`` minutes).

With ``train.cache_draws`` > 0 the step reads uint8 frames (the frame cache
of :mod:`training.frame_cache`) and the render time is reported beside it as
the one-off cost of filling the cache. GPU: ``jspartan bench train --json`` (default config: ResNet-18, 128x128,
bf16, batch 16 chunks of 32 frames). CPU check: ``jspartan bench train --quick --json``.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
import optax

from jspartan.config import load_config
from jspartan.data import windows as W
from jspartan.metrics import anticipation_targets
from training import pipeline as PL
from training import spartan as T
from training.synthetic import synthetic_episode
from training.train_state import init_state


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="configs/spartan.py", help="configs/spartan.py[:variant]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--steps", type=int, default=20, help="timed steps")
    p.add_argument("--episode-min", type=float, default=6.0, help="episode length for the estimate")
    p.add_argument("--quick", action="store_true", help="tiny config, 3 steps (CPU check)")
    p.add_argument("--json", action="store_true")


def _episodes(cfg, n: int = 4, frames: int = 600) -> list:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        e = synthetic_episode(rng, frames, i)
        ep = {k: e[k].astype(np.float32) for k in W.STATE_FIELDS}
        ep.update({k: e[k].astype(np.int32) for k in W.LABEL_FIELDS})
        ep["ant"] = anticipation_targets(ep["phase"], 6, cfg.model.horizon, 10.0).astype(np.float32)
        out.append(ep)
    return out


def bench(cfg, steps: int, episode_min: float) -> dict:
    tc, mc = cfg.train, cfg.model
    sampler = W.ChunkSampler(_episodes(cfg), tc.batch_size, tc.chunk_len, mc.long_len, 10.0, 1.0)
    model = PL.build_model(cfg)
    mesh = T.data_mesh()
    repl = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data"))
    sched, s1, _ = T.schedule(tc, 100)
    tx = optax.adamw(sched, weight_decay=tc.weight_decay)
    state = jax.device_put(init_state(model, cfg, jax.random.PRNGKey(0), tx), repl)
    step = jax.jit(
        T.make_train_step(model, cfg, tx, sched, s1),
        in_shardings=(repl, shard, repl),
        out_shardings=(repl, repl),
        donate_argnums=0,
    )
    key = jax.random.PRNGKey(1)
    batches = [sampler.batch(i) for i in range(steps + 1)]
    h, w = mc.image_size
    cached = int(tc.cache_draws) > 0
    if cached:  # frames read from the frame cache: the step does not render
        rng = np.random.default_rng(0)
        shape = (tc.batch_size, tc.chunk_len, h, w, 3)
        batches = [
            {"labels": b["labels"], "frames": rng.integers(0, 256, shape, np.uint8)}
            for b in batches
        ]
    t0 = time.perf_counter()
    state, m = step(state, batches[0], key)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for b in batches[1:]:
        state, m = step(state, b, key)
    jax.block_until_ready((state, m))
    sec = (time.perf_counter() - t0) / steps
    rend = jax.jit(lambda s, k: PL.render_batch(s, k, h, w, tc.augment, tc.renderer))
    states = [sampler.batch(i)["states"] for i in range(steps + 1)]
    jax.block_until_ready(rend(states[0], key))
    t0 = time.perf_counter()
    for st in states[1:]:
        img = rend(st, key)
    jax.block_until_ready(img)
    render_sec = (time.perf_counter() - t0) / steps
    frames = tc.batch_size * tc.chunk_len
    windows = tc.batch_size * sampler.n_pred
    label_frames = 41 * int(episode_min * 60)  # 1 Hz frames of the paper's 41 train episodes
    spe = int(np.ceil(label_frames / windows))
    total = int(round((tc.stage1_epochs + tc.stage2_epochs) * spe))
    return {
        "config": cfg.variant,
        "model": mc.name,
        "backbone": mc.backbone,
        "image": list(mc.image_size),
        "dtype": PL.compute_dtype(mc.dtype),
        "renderer": tc.renderer,
        "batch_chunks": tc.batch_size,
        "chunk_len": tc.chunk_len,
        "devices": int(mesh.devices.size),
        "device": jax.devices()[0].device_kind,
        "compile_s": round(compile_s, 2),
        "step_ms": round(1e3 * sec, 2),
        "steps_per_s": round(1 / sec, 2),
        "frames_per_s": round(frames / sec, 1),
        "windows_per_s": round(windows / sec, 1),
        "frame_cache": cached,
        "render_ms": round(1e3 * render_sec, 2),  # rendering one batch's frames
        "render_ms_per_frame": round(1e3 * render_sec / frames, 3),
        "render_share": round(render_sec / sec, 3),  # of a step (0 in the step when cached)
        "schedule_steps_46ep": total,
        "schedule_s_46ep": round(total * sec + compile_s, 1),
        # cached: every label-rate frame of the 46 episodes rendered once per draw
        "cache_render_s_46ep": round(
            cached * 46 * int(episode_min * 60) * int(tc.cache_draws) * render_sec / frames, 1
        ),
    }


def run(args) -> int:
    spec, sets, steps = args.config, list(args.set), args.steps
    if args.quick:
        spec, steps = "configs/spartan.py:tiny", 3
    cfg = load_config(spec, sets, task="spartan")
    res = bench(cfg, steps, args.episode_min)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>20s}  {v}")
    return 0
