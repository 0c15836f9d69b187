"""``jspartan render``: PNG frames of one episode of a dataset, drawn by :mod:`sims.render`.

    jspartan render DIR --episode 3 --out frames/ [--every 10] [--size 256]

Writes ``frame_<tick>.png`` for every ``--every``-th control tick of episode
``--episode`` under the nominal camera and light of its task (SARAS: its plate
orientation's scene). Frames are rendered in fixed-size batches (one compile).
Existing frames are not replaced without ``--overwrite``; each PNG is written
atomically.
"""

from __future__ import annotations

import argparse
import io
import os

import numpy as np

from common.errors import UserError
from jspartan import files

CHUNK = 32  # frames per jitted render call (fixed: one compile)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="dataset directory (made by `jspartan generate`)")
    p.add_argument("--episode", type=int, default=0, help="episode index")
    p.add_argument("--out", required=True, help="folder for the PNG frames")
    p.add_argument("--every", type=int, default=10, help="render every N-th tick (10: 1 per s)")
    p.add_argument("--size", type=int, default=256, help="image height and width in pixels")
    p.add_argument("--overwrite", action="store_true", help="replace frames already in --out")


def frame_name(tick: int) -> str:
    return f"frame_{tick:05d}.png"


def render_frames(ep: dict, task: str, ticks: np.ndarray, size: int) -> np.ndarray:
    """(len(ticks), size, size, 3) uint8 frames of a stored episode at ``ticks``."""
    import jax
    import jax.numpy as jnp

    from sims import render as render_lib
    from sims import saras_scene, saras_task

    scene = None
    if task == "saras":
        scene = saras_scene.render_scene(int(saras_task.scalar(ep["orient"])))
    params = render_lib.nominal_render_params(scene)
    fn = jax.jit(jax.vmap(lambda f: render_lib.render(f, params, size, size, scene=scene)))
    out = []
    for s in range(0, len(ticks), CHUNK):
        idx = ticks[np.arange(s, s + CHUNK).clip(max=len(ticks) - 1)]
        frame = {k: jnp.asarray(ep[k][idx]) for k in ("ring_pos", "ring_quat", "tip", "grip")}
        img = np.asarray(fn(frame))[: min(CHUNK, len(ticks) - s)]
        out.append(np.round(img * 255.0).astype(np.uint8))
    return np.concatenate(out)


def run(args) -> int:
    import imageio.v2 as imageio

    from jspartan.data import dataset

    for opt, v in (("--every", args.every), ("--size", args.size)):
        if v < 1:
            raise UserError(f"{opt}={v}: must be at least 1")
    if args.episode < 0:
        raise UserError(f"--episode={args.episode}: must be a non-negative index")
    files.check_input_dir(args.dir, "dir")
    manifest = dataset.open_dataset(args.dir)
    indices = sorted(e["index"] for e in manifest["episodes"])
    if args.episode not in indices:
        raise UserError(
            f"--episode {args.episode}: the dataset has episodes {indices[0]}..{indices[-1]}"
            if indices
            else f"--episode {args.episode}: the dataset has no episodes"
        )
    ep = dataset.read_episode(args.dir, args.episode)
    ticks = np.arange(0, len(ep["ring_pos"]), args.every)
    names = [frame_name(int(t)) for t in ticks]
    files.check_new_files(args.out, names, "--out", args.overwrite)
    imgs = render_frames(ep, manifest.get("task", "spartan"), ticks, args.size)
    os.makedirs(args.out, exist_ok=True)
    for name, img in zip(names, imgs):
        buf = io.BytesIO()
        imageio.imwrite(buf, img, format="png")
        files.atomic_write_bytes(os.path.join(args.out, name), buf.getvalue())
    print(f"{len(names)} frames of episode {args.episode} in {args.out}")
    return 0
