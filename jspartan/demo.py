"""``jspartan demo``: the whole pipeline on an embedded default, for a new user.

Stages (each writes under ``--out``, default ``jspartan-demo/``), reported in
``report.md``:

1. generate a small SPARTAN dataset (batched MJX rollouts) and print its stats;
2. a contact sheet PNG of one episode (jittable renderer) and an MP4 of it
   (MuJoCo's OpenGL renderer, 30 fps interpolated);
3. further stages (training, evaluation, SARAS, the closed loop) run when
   their subsystems are installed (see ``STAGES``).

On a machine where JAX sees a GPU the same command uses the full-size
defaults; ``--quick`` keeps everything tiny (the CI smoke test).
"""

from __future__ import annotations

import json
import os
import time

import jax
import numpy as np

from jspartan.config import load_config
from jspartan.errors import UserError


def add_arguments(p):
    p.add_argument("--out", default="jspartan-demo", help="output directory")
    p.add_argument("--quick", action="store_true", help="tiny sizes (smoke test, ~1-2 min on CPU)")
    p.add_argument("--full", action="store_true", help="full-size defaults even without a GPU")


def _variant(args) -> str:
    if args.quick:
        return "tiny"
    if args.full or jax.devices()[0].platform != "cpu":
        return "default"
    return "demo"


def contact_sheet(root: str, index: int, path: str, n: int = 12, size: int = 128) -> None:
    """A grid of ``n`` rendered frames spread over episode ``index`` with phase and labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jspartan.data import dataset as D
    from sims import render as RD
    from sims import vocab

    ep = D.read_episode(root, index)
    t_idx = np.linspace(0, len(ep["phase"]) - 1, n).astype(int)
    frames = {k: jax.numpy.asarray(ep[k][t_idx]) for k in ("ring_pos", "ring_quat", "tip", "grip")}
    params = RD.nominal_render_params()
    imgs = jax.jit(jax.vmap(lambda f: RD.render(f, params, size, size)))(frames)
    imgs = np.asarray(imgs)
    cols = 4
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3.2 * rows))
    fps = 10.0
    for ax, img, t in zip(axes.ravel(), imgs, t_idx):
        ax.imshow(img)
        ax.set_axis_off()
        lab = []
        for arm, name in ((0, "L"), (1, "R")):
            v, g = int(ep["verb"][t, arm]), int(ep["target"][t, arm])
            lab.append(f"{name}: " + ("idle" if v == vocab.NULL_VERB else f"{vocab.VERBS[v]} {vocab.TARGETS[g]}"))
        ax.set_title(f"t={t / fps:.1f}s phase {int(ep['phase'][t])}\n" + "\n".join(lab), fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def stage_dataset(args, out, report):
    from jspartan.data.stats import dataset_stats
    from sims.export_video import render_video_mujoco
    from sims.generate import generate

    cfg = load_config(f"spartan:{_variant(args)}")
    data = os.path.join(out, "spartan-data")
    t0 = time.time()
    summary = generate(cfg, data, progress=True)
    stats = dataset_stats(data)
    print(json.dumps({k: stats[k] for k in ("episodes", "frames", "duration_s_mean", "distinct_triplets")}))
    sheet = os.path.join(out, "contact_sheet.png")
    contact_sheet(data, 0, sheet)
    from jspartan.data import dataset as D

    ep = D.read_episode(data, 0)
    seconds = min(len(ep["phase"]), 300 if not args.quick else 30)
    frames = {k: ep[k][:seconds] for k in ("ring_pos", "ring_quat", "tip", "grip")}
    video = os.path.join(out, "episode0.mp4")
    w, h = (360, 288) if not args.quick else (180, 144)
    render_video_mujoco(frames, video, width=w, height=h, fps=30)
    report.append("## SPARTAN dataset\n")
    report.append(f"`jspartan generate --config configs/spartan.py:{_variant(args)} --out {data}` "
                  f"({summary['generated']} episodes generated in {time.time() - t0:.0f} s on {summary['device']}).\n")
    report.append("| statistic | value |\n|---|---|")
    for k in ("episodes", "users", "frames", "duration_s_mean", "phases_in_order", "distinct_triplets",
              "triplet_duration_s_p5", "triplet_duration_s_p95"):
        v = stats[k]
        report.append(f"| {k} | {v:.3g} |" if isinstance(v, float) else f"| {k} | {v} |")
    for k, v in stats["complexity"].items():
        report.append(f"| complexity.{k} | {v:.3g} |" if isinstance(v, float) else f"| complexity.{k} | {v} |")
    report.append(f"\n![contact sheet](contact_sheet.png)\n\nVideo of episode 0: [episode0.mp4](episode0.mp4)\n")
    return {"spartan_data": data, "spartan_cfg": cfg}


STAGES = [("dataset", stage_dataset)]


def run(args):
    out = args.out
    if os.path.exists(out) and not os.path.isdir(out):
        raise UserError(f"--out '{out}' is a file: choose a directory")
    os.makedirs(out, exist_ok=True)
    report = [f"# jspartan demo report\n\nDevice: {jax.devices()[0].device_kind} "
              f"({jax.devices()[0].platform}), variant `{_variant(args)}`, {time.strftime('%Y-%m-%d %H:%M')}.\n"]
    ctx = {}
    t0 = time.time()
    for name, fn in STAGES:
        print(f"== demo stage: {name}", flush=True)
        ctx.update(fn(args, out, report) or {})
    report.append(f"\nTotal demo time: {time.time() - t0:.0f} s.\n")
    from jspartan.data.dataset import atomic_write_bytes

    atomic_write_bytes(os.path.join(out, "report.md"), "\n".join(report).encode())
    print(f"report: {os.path.join(out, 'report.md')}")
    return 0
